"""Documented maximums of the task params, enforced by the settings models (issue 15, part 2): a value
past one is refused before any learner is built, and the largest allowed learner stays small."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from services.settings_models import SettingsError, overrides_model, resolve
from services.tasks import all_kinds
from services.tasks.categorization.settings import CategorizationSettings
from services.tasks.docking.settings import MAX_WARMUP_VIEWS, DockingSettings
from services.tasks.reaching.settings import ReachingSettings

KINDS = {kind.name: kind for kind in all_kinds()}


@pytest.mark.parametrize("model, field, over", [
    (DockingSettings, "n_features", 1025),
    (DockingSettings, "warmup_episodes", 100_001),
    (DockingSettings, "max_steps", 1001),
    (DockingSettings, "eval_episodes", 1_000_001),
    (DockingSettings, "test_seed", 2**53 + 1),
    (ReachingSettings, "size", 9),
    (CategorizationSettings, "prototype_epochs", 10_001),
])
def test_a_param_past_its_maximum_is_refused_by_the_model_and_by_the_rest_params(model, field, over):
    with pytest.raises(ValidationError):
        model(**{field: over})
    with pytest.raises(ValidationError):  # POST /tasks params: a 422 that names the field
        overrides_model(model).model_validate({field: over})


@pytest.mark.parametrize("nested, at_max", [
    ({"unified": {"beta_action_test": 1.1e6}}, {"unified": {"beta_action_test": 1e6}}),
    ({"unified": {"w_rate": 101.0}}, {"unified": {"w_rate": 100.0}}),
    ({"unified": {"init_scale": 11.0}}, {"unified": {"init_scale": 10.0}}),
    ({"unified": {"rates": {"eta_max": 101.0}}}, {"unified": {"rates": {"eta_max": 100.0}}}),
    ({"unified": {"rates": {"xi_up": 11.0}}}, {"unified": {"rates": {"xi_up": 10.0}}}),
    ({"cubic": {"beta_action_train": 1.1e6}}, {"cubic": {"beta_action_train": 1e6}}),
    ({"cubic": {"init_scale": 11.0}}, {"cubic": {"init_scale": 10.0}}),
])
def test_the_reaching_learner_s_rates_and_temperatures_have_maximums(nested, at_max):
    with pytest.raises(SettingsError):
        resolve(ReachingSettings, nested)
    resolve(ReachingSettings, at_max)  # the maximum itself is allowed


def test_the_warm_up_keeps_a_bounded_number_of_views_and_bounded_k_means_work():
    at_most = MAX_WARMUP_VIEWS // 26  # 26 views an episode at the default max_steps 25
    DockingSettings(warmup_episodes=at_most)
    with pytest.raises(ValidationError, match="20,000"):
        DockingSettings(warmup_episodes=at_most + 1)
    with pytest.raises(ValidationError, match="20,000"):
        DockingSettings(warmup_episodes=20, max_steps=1000)
    with pytest.raises(ValidationError, match="5,000,000"):
        DockingSettings(warmup_episodes=250, n_features=1024)
    DockingSettings(warmup_episodes=250, scenario="complex")  # the presets' warm-up: 6,500 views x 36 units
    DockingSettings(warmup_episodes=200, max_steps=24, n_features=1000)  # 5,000 views x 1,000: the maximum itself
    with pytest.raises(ValidationError, match="5,005,000"):
        DockingSettings(warmup_episodes=200, max_steps=24, n_features=1001)


def test_the_largest_docking_learner_s_checkpoint_is_a_few_megabytes():
    settings = DockingSettings(n_features=1024)
    learner = KINDS["docking"].make_agent(settings, 0).learner
    arrays = learner.state_dict()
    weights = sum(np.asarray(a).nbytes for a in arrays.values() if isinstance(a, np.ndarray))
    # views at most 20,000 x 320 float32 on top
    assert weights + MAX_WARMUP_VIEWS * 320 * 4 < 32 * 2**20, weights
