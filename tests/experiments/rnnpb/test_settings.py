"""The protocols of the Ch. 5 commands (experiments/rnnpb/settings.py): defaults, ranges, the flags made from them."""

from pathlib import Path

import pytest
import typer
from pydantic import ValidationError

from experiments import CommandGroups
from experiments.rnnpb import register
from experiments.rnnpb.settings import (
    AdaptiveProtocol,
    BricksDatasetProtocol,
    CategorizeCheckProtocol,
    CategorizeProtocol,
    RotatingEightProtocol,
)

# command -> (protocol, its defaults, the flags the command has)
COMMANDS = {
    ("experiment", "rnnpb-adaptive"): (AdaptiveProtocol, {
        "runs": 100, "seed": 0, "max_steps": 300_000, "timing_runs": 20, "classical_timing_runs": 5,
        "base_rate": None, "pb_rate_scale": 5.0, "classical_rate": None, "out": Path("results")}),
    ("experiment", "rotating-eight"): (RotatingEightProtocol, {
        "runs": 5, "seed": 0, "max_steps": 100_000, "closed_loop": True, "pb_rate_scale": 5.0,
        "out": Path("results")}),
    ("dataset", "bricks"): (BricksDatasetProtocol, {
        "trials_per_category": 10, "seed": 0, "out": Path("results/bricks-dataset.npz")}),
    ("experiment", "categorize"): (CategorizeProtocol, {
        "dataset": Path("results/bricks-dataset.npz"), "dataset_seed": 0, "test_seed": None, "seed": 0,
        "max_epochs": 300_000, "out": Path("results"), "noise_repeats": 20, "save_classifier": None,
        "baselines": True, "exp2_rule": "imagined_observed_mahalanobis"}),
    ("experiment", "categorize-check"): (CategorizeCheckProtocol, {
        "dataset": Path("results/bricks-dataset.npz"), "model": None, "preset": "enact"}),
}


def _commands():
    groups = CommandGroups(experiment=typer.Typer(), dataset=typer.Typer())
    groups.dataset.command("placeholder")(lambda: None)  # two commands: a group, as under `enact dataset`
    register(groups)
    return {group: typer.main.get_command(getattr(groups, group)).commands for group in ("experiment", "dataset")}


@pytest.mark.parametrize("command", list(COMMANDS), ids=lambda c: c[1])
def test_each_command_has_one_flag_per_protocol_field_and_its_defaults(command):
    model, defaults = COMMANDS[command]
    given = {"exp": 1} if model is CategorizeProtocol else {}
    assert model(**given).model_dump() == {**given, **defaults}
    params = _commands()[command[0]][command[1]].params
    flags = {opt for p in params for opt in p.opts if opt != "--help"}
    expected = {"--" + name.replace("_", "-") for name in model.model_fields}
    if "closed_loop" in model.model_fields:
        assert "--no-closed-loop" in {opt for p in params for opt in p.secondary_opts}
    assert flags == expected
    assert all(p.default is None for p in params if p.name != "help")  # not given: the protocol's default
    for name, info in model.model_fields.items():
        assert info.description, name


def test_the_protocols_refuse_bad_and_unknown_values():
    with pytest.raises(ValidationError, match="exp"):
        CategorizeProtocol()
    with pytest.raises(ValidationError, match="--save-classifier needs --exp 1"):
        CategorizeProtocol(exp=3, save_classifier=Path("c.safetensors"))
    assert CategorizeProtocol(exp=1, save_classifier=Path("c.safetensors")).save_classifier == Path("c.safetensors")
    with pytest.raises(ValidationError, match="base_rate"):
        AdaptiveProtocol(base_rate=0.0)
    with pytest.raises(ValidationError, match="pb_rate_scale"):
        RotatingEightProtocol(pb_rate_scale=float("inf"))
    with pytest.raises(ValidationError, match="preset"):
        CategorizeCheckProtocol(preset="fancy")
    with pytest.raises(ValidationError, match="noise"):
        CategorizeProtocol(exp=3, noise=0.1)  # extra fields are refused
    protocol = BricksDatasetProtocol()
    with pytest.raises(ValidationError):
        protocol.seed = 1  # frozen: what was recorded is what ran


def test_a_base_rate_sets_the_adaptive_start_and_the_classical_rates():
    from experiments.rnnpb.benchmarks import adaptive_configs

    adaptive, classical = adaptive_configs(AdaptiveProtocol(base_rate=0.04, pb_rate_scale=3.0))
    assert (adaptive.eta_initial, adaptive.classical_learning_rate, adaptive.classical_pb_rate) == (0.04,) * 3
    assert adaptive.adaptive and not classical.adaptive and classical.pb_rate_scale == adaptive.pb_rate_scale == 3.0
    _, tuned = adaptive_configs(AdaptiveProtocol(base_rate=0.04, classical_rate=0.002))
    assert (tuned.eta_initial, tuned.classical_learning_rate, tuned.classical_pb_rate) == (0.04, 0.002, 0.002)
    default, _ = adaptive_configs(AdaptiveProtocol())
    assert default.eta_initial == 0.01 and default.convergence_mse == 1e-4 and (default.n_input, default.n_pb) == (1, 1)
