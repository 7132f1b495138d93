"""`enact experiment docking --preset NAME`: the preset fills settings and protocol; flags still win."""

from __future__ import annotations

from experiments.docking.cli import resolve_run
from services.tasks.docking.settings import DockingSettings
from services.tasks.presets import load_presets


def test_preset_fills_settings_and_protocol_and_flags_win():
    presets = load_presets("docking")
    settings, protocol, preset = resolve_run({"scenario": "complex", "lr_w": 0.5})
    for key, value in presets["enact"]["complex"]["settings"].items():
        assert getattr(settings, key) == (0.5 if key == "lr_w" else value)
    assert preset["name"] == "enact" and protocol.trials("complex") == (2000, 725)
    settings, protocol, _ = resolve_run({"scenario": "simple", "train_trials": 5})
    assert settings.beta_a_train == 10.0 and protocol.select_best == 200 and protocol.train_trials == 5
    settings, protocol, preset = resolve_run({"scenario": "complex", "turn_actions": True})
    assert preset["entry"] == "complex-turns" and settings.turn_step == 0.03 and protocol.train_trials == 4000
    settings, protocol, preset = resolve_run({"scenario": "complex", "preset": "thesis"})
    assert settings == DockingSettings(scenario="complex") and protocol.select_best == 0
