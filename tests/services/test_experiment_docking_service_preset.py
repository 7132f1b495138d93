"""`enact experiment docking-service --preset`: a preset becomes task params the docking kind accepts."""

from __future__ import annotations

import pytest

from services.experiments.docking import PRESETS
from services.experiments.docking_service import preset_params
from services.tasks.docking import check_params


def test_every_preset_maps_onto_valid_docking_task_params():
    assert preset_params(None) == {}
    for name in PRESETS:
        params = preset_params(name)
        assert params == {k: v for k, v in PRESETS[name].items() if k not in ("stop_when_perfect", "probe_trials")}
        for scenario in ("simple", "complex"):
            checked = check_params({"scenario": scenario, **params})
            assert all(checked[key] == value for key, value in params.items())
    with pytest.raises(ValueError, match="unknown preset"):
        preset_params("fastest")
