"""The protocols of the Ch. 5 commands: one settings model per command, every flag generated from it.

    enact experiment rnnpb-adaptive     AdaptiveProtocol        (Table 5.2, experiments/rnnpb/benchmarks.py)
    enact experiment rotating-eight     RotatingEightProtocol   (Table 5.1, Fig. 5.3-5.4)
    enact dataset bricks                BricksDatasetProtocol   (Sec. 5.3.1, experiments/rnnpb/dataset.py)
    enact experiment categorize         CategorizeProtocol      (Sec. 5.4.2-5.4.4, experiments/rnnpb/categorization.py)
    enact experiment categorize-check   CategorizeCheckProtocol (experiments/rnnpb/classifier.py)

A flag that is not given takes the field's default; a value out of range is a usage error that
names the field (services/settings_models.py). Each results JSON records its protocol under
"protocol". The RNNPB's own hyper-parameters are `agent.rnnpb.RNNPBConfig`; the fields here that
override some of them (`base_rate`, `classical_rate`, `pb_rate_scale`) keep within its ranges.
Importing this module loads no torch (registration must keep `enact --help` fast).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, model_validator

from agent.rnnpb.continual import DEFAULT_REPLAY
from experiments.rnnpb.dataset import DEFAULT_DATASET
from experiments.rnnpb.rules import DEFAULT_EXP2_RULE, EXP2_CANDIDATES
from services.tasks.presets import DEFAULT_PRESET, PRESET_NAMES

SEED_MAX = 2**31 - 1
# The per-weight rates of the modified Rprop stay within [eta_min, eta_max] (Eq. 5.5; Sec. 5.2.6:
# 1e-12 and 50, RNNPBConfig's defaults), so a start rate must lie there too.
ETA_MIN, ETA_MAX = 1e-12, 50.0
PB_RATE_SCALE_MAX = 100.0
DEV_RECORDING_OFFSET = 1000  # the dev test recording of training recording s is recording s + 1000

_CONFIG = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class AdaptiveProtocol(BaseModel):
    """`enact experiment rnnpb-adaptive`: the adaptive and the classical RNNPB store sin and sinc
    (Eq. 5.9-5.10; 1 input, 1 PB unit, convergence MSE 1e-4, Sec. 5.2.5) from the same initial
    weights in `runs` runs each (Table 5.2)."""

    model_config = _CONFIG

    runs: int = Field(100, ge=2, le=100_000, description="training runs per algorithm, 2..100000 (Welch's t-test "
                      "needs two per sample; Table 5.2: 1000)")
    seed: int = Field(0, ge=0, le=SEED_MAX, description="run r starts from the initial weights of seed + r, the same "
                      "for both algorithms, >= 0")
    max_steps: int = Field(300_000, ge=1, le=10**8, description="steps (one full-batch BPTT pass plus one update, "
                           "docs/rnnpb.md) after which a run that has not reached MSE 1e-4 stops unconverged, >= 1")
    timing_runs: int = Field(20, ge=0, le=100_000, description="of the adaptive runs, the first this many are also "
                             "trained one at a time with RNNPB.train to time them (wall seconds), >= 0")
    classical_timing_runs: int = Field(5, ge=0, le=100_000, description="of the classical runs, the first this many "
                                       "are also trained one at a time to time them, >= 0")
    base_rate: Optional[float] = Field(None, ge=ETA_MIN, le=ETA_MAX, description="one rate for both algorithms: the "
                                       "adaptive start rate eta_initial (Eq. 5.5) and the classical constant weight "
                                       f"and PB rates, {ETA_MIN:g}..{ETA_MAX:g}; none: RNNPBConfig's 0.01")
    pb_rate_scale: float = Field(5.0, gt=0, le=PB_RATE_SCALE_MAX, description="k of Eq. 5.3, gamma_i = k |sum_t "
                                 f"delta^PB_i,t| / T, in (0, {PB_RATE_SCALE_MAX:g}]; 5 gives |PB| ~ 0.6, Table "
                                 "5.2's 0.59")
    classical_rate: Optional[float] = Field(None, gt=0, le=ETA_MAX, description="the classical constant weight and "
                                            f"PB rates alone, in (0, {ETA_MAX:g}]; none: the base rate")
    out: Path = Field(Path("results"), description="folder of rnnpb-adaptive.json and its PNG figures")


class RotatingEightProtocol(BaseModel):
    """`enact experiment rotating-eight`: Table 5.1's network (2-32-2, 1 PB unit, convergence MSE
    3e-4) stores the figure eights of theta = 90 and 180 deg (Eq. 5.8) and meets unseen rotations."""

    model_config = _CONFIG

    runs: int = Field(5, ge=1, le=10_000, description="independent networks, seeds seed .. seed + runs - 1, >= 1")
    seed: int = Field(0, ge=0, le=SEED_MAX, description="the first network's seed (its initial weights and the "
                      "de-noising noise), >= 0")
    max_steps: int = Field(100_000, ge=1, le=10**8, description="storage steps after which a network that has not "
                           "reached MSE 3e-4 stops unconverged, >= 1")
    closed_loop: bool = Field(True, description="train in closed loop, on the fed-back outputs (beyond the thesis: "
                              "open-loop training drifts in retrieval, docs/rnnpb.md); --no-closed-loop: open loop, "
                              "the thesis's way")
    pb_rate_scale: float = Field(5.0, gt=0, le=PB_RATE_SCALE_MAX, description="k of Eq. 5.3, in "
                                 f"(0, {PB_RATE_SCALE_MAX:g}] (docs/rnnpb.md)")
    out: Path = Field(Path("results"), description="folder of rotating-eight.json and its PNG figures")


class BricksDatasetProtocol(BaseModel):
    """`enact dataset bricks`: trials of the eight bricks on the simulated Nao (Sec. 5.3.1)."""

    model_config = _CONFIG

    trials_per_category: int = Field(10, ge=1, le=1000, description="trials of each of the 8 bricks, 1..1000 "
                                     "(Sec. 5.3.1: 10, 80 trials in all)")
    seed: int = Field(0, ge=0, le=SEED_MAX, description="trial i is recorded with env.reset(seed=seed * 1000000 + "
                      "i), >= 0")
    out: Path = Field(DEFAULT_DATASET, description="the .npz file written (format: docs/bricks.md)")


class CategorizeProtocol(BaseModel):
    """`enact experiment categorize --exp 1|2|3`: brick categorization with the RNNPB (Sec. 5.4.2-5.4.4)."""

    model_config = _CONFIG

    exp: int = Field(..., ge=1, le=3, description="required: 1 all eight prototypes stored (Sec. 5.4.2), 2 only "
                     "the light circle and the heavy triangle (Sec. 5.4.3), 3 noise on Exp. 2's network (Sec. 5.4.4)")
    dataset: Path = Field(DEFAULT_DATASET, description="the training recording (.npz, `enact dataset bricks`): "
                          "everything a rule fits comes from it (the stored prototypes, centres, weights, "
                          "covariances, the baselines); a missing file is recorded first with --dataset-seed")
    dataset_seed: int = Field(0, ge=0, le=SEED_MAX, description="seed of the training recording, when it has to be "
                              "recorded (10 trials per brick)")
    test_seed: Optional[int] = Field(None, ge=0, le=SEED_MAX, description="Exp. 1 and 2 classify the trials of "
                                     "a held-out recording of this seed (recorded next to the training one if "
                                     "missing); none: of the dev recording, seed dataset_seed + 1000, the one "
                                     "rules may be chosen on")
    seed: int = Field(0, ge=0, le=SEED_MAX, description="seeds the RNNPB's initial weights, the baselines and "
                      "Exp. 3's noise, >= 0")
    max_epochs: int = Field(300_000, ge=1, le=10**8, description="cap on RNNPB storage epochs (steps), >= 1; the "
                            "criterion is MSE 1e-6 in Exp. 1, 1e-5 in Exp. 2 and 3")
    out: Path = Field(Path("results"), description="folder of categorize-exp<N>.json, the figures and the networks")
    noise_repeats: int = Field(20, ge=1, le=10_000, description="Exp. 3: noisy series per trained prototype and "
                               "noise level, >= 1")
    save_classifier: Optional[Path] = Field(None, description="Exp. 1 only: also write the slim classifier file "
                                            "(+ JSON) that a categorization task loads by default")
    exp2_rule: Literal[tuple(EXP2_CANDIDATES)] = Field(DEFAULT_EXP2_RULE, description="Exp. 2: the "  # type: ignore[valid-type]
                                                        "rule reported as ours (`ours_error_rate`), closed-loop "
                                                        "recognition; every candidate's error is in `methods` "
                                                        "(docs/notes/2026-12-25-exp2-rule.md)")
    baselines: bool = Field(True, strict=True, description="Exp. 1 and 2: also train and test the MLP and SVC "
                            "baselines (swept and on the prototypes; most of a run's time); --no-baselines when "
                            "only the RNNPB's rules are compared")

    @model_validator(mode="after")
    def _classifier_is_exp_1(self) -> "CategorizeProtocol":
        if self.save_classifier is not None and self.exp != 1:
            raise ValueError("--save-classifier needs --exp 1 (the classifier is the Exp. 1 network)")
        if self.test_seed is not None and self.test_seed == self.dataset_seed:
            raise ValueError("the test recording must not be the training recording (test_seed = dataset_seed)")
        return self

    @property
    def test_set(self) -> str:
        return "dev" if self.test_seed is None else "heldout"

    @property
    def test_dataset_seed(self) -> int:
        """The seed of the recording whose trials Exp. 1 and 2 classify."""
        return self.dataset_seed + DEV_RECORDING_OFFSET if self.test_seed is None else self.test_seed

    @property
    def test_dataset(self) -> Path:
        return self.dataset.parent / f"bricks-dataset-seed{self.test_dataset_seed}.npz"


class CategorizeCheckProtocol(BaseModel):
    """`enact experiment categorize-check`: a categorization task's classifier on a recorded data set."""

    model_config = _CONFIG

    dataset: Path = Field(DEFAULT_DATASET, description="a recorded brick data set (`enact dataset bricks`)")
    model: Optional[str] = Field(None, min_length=1, description="as a task's `model` setting: 'shipped', 'quick' "
                                 "or the id of a stored classifier (ENACT_MODEL_DIR/<id>.safetensors); none: the "
                                 "shipped classifier")
    preset: Literal[PRESET_NAMES] = Field(DEFAULT_PRESET, description="the task's preset "  # type: ignore[valid-type]
                                          "(services/tasks/presets/categorization.toml): thesis (open-loop "
                                          "recognition, Euclidean PB distance, Sec. 5.4.2) or enact (the "
                                          "classifier file's own rule)")


class ContinualProtocol(BaseModel):
    """`enact experiment continual`: categories added one at a time to an RNNPB (issue 16; thesis
    Ch. 5-6): the light circle and the heavy triangle first (Exp. 2's pair), then the other six, one
    per step, each from the training recording's trials; accuracy on every category seen so far is
    measured after each step on the dev recording and on the test recording."""

    model_config = _CONFIG

    dataset: Path = Field(DEFAULT_DATASET, description="the training recording (.npz): the labelled sequences "
                          "each step adds; recorded first with --dataset-seed if missing")
    dataset_seed: int = Field(0, ge=0, le=SEED_MAX, description="seed of the training recording, when it has to be "
                              "recorded (10 trials per brick)")
    test_seed: Optional[int] = Field(None, ge=0, le=SEED_MAX, description="report on the held-out recording of "
                                     "this seed (issue 13: 2139865046 + dataset seed); none: on the dev recording "
                                     "(dataset seed + 1000), the one every choice here is made on")
    seed: int = Field(0, ge=0, le=SEED_MAX, description="seeds the RNNPB's initial weights, >= 0")
    replay: Literal["prototypes", "imagery"] = Field(DEFAULT_REPLAY, description="what is rehearsed beside a new "
                                                    "category: the stored prototypes, or the series imagined from "
                                                    "the stored PBs (sensorimotor imagery); the other is reported "
                                                    "beside it")
    epochs_per_category: int = Field(20_000, ge=1, le=10**7, description="cap on the storage passes of one "
                                     "addition (continual learner; the convergence criterion is MSE 1e-6)")
    naive_epochs: tuple[int, ...] = Field((30, 100, 300, 20_000), min_length=1, description="naive fine-tuning's "
                                          "caps on the storage passes of one addition, swept; the best on the dev "
                                          "recording is reported (JSON list)")
    joint_epochs: Optional[int] = Field(None, ge=1, le=10**8, description="cap on joint training's passes over "
                                        "all eight at once; none: 7 x epochs_per_category, the continual "
                                        "learner's whole budget")
    out: Path = Field(Path("results"), description="folder of continual.json and continual.png")
    figure: Optional[Path] = Field(None, description="also write the figure here (e.g. docs/figures/continual.png)")

    @model_validator(mode="after")
    def _distinct_recordings(self) -> "ContinualProtocol":
        if self.test_seed is not None and self.test_seed in (self.dataset_seed, self.dataset_seed + DEV_RECORDING_OFFSET):
            raise ValueError("the test recording must be neither the training nor the dev recording")
        if any(e < 1 for e in self.naive_epochs):
            raise ValueError("naive_epochs must all be >= 1")
        return self

    @property
    def dev_dataset(self) -> Path:
        return self.dataset.parent / f"bricks-dataset-seed{self.dataset_seed + DEV_RECORDING_OFFSET}.npz"

    @property
    def test_dataset(self) -> Path:
        seed = self.dataset_seed + DEV_RECORDING_OFFSET if self.test_seed is None else self.test_seed
        return self.dataset.parent / f"bricks-dataset-seed{seed}.npz"
