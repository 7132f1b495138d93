"""The ladder from the thesis's rule to ours for Exp. 1 and 2: `enact experiment categorize-ladder`.

One `enact experiment categorize --exp E` run per data-set seed s (0 .. seeds - 1; the network's
seed is s too): it trains on the recording of seed s and classifies the held-out recording of seed
test_seed + s, which no rule was chosen on. The rungs need no runs of their own: every run
classifies the held-out trials by every recognition mode and distance (its `methods` table, all
fitted on the training recording), so a rung is one cell of that table, from the thesis's
open-loop nearest-PB rule, one deviation at a time, to ours. The MLP and SVC baselines, their
hyper-parameters swept by cross-validation on every training trial, and the thesis's baselines on
the 8 prototypes only, come from the same runs.

Without --test-seed each data set is tested on its dev recording (seed s + 1000) instead: the
table rules may be chosen on (docs/notes/2026-12-25-exp2-rule.md); --no-baselines skips the MLP and
SVC, which take most of a run's time.

A run already in <out>/exp<E>-s<s>/ with the same protocol is reused. Writes
<out>/categorize-ladder-exp<E>-heldout<N>.json and .md (-dev.json and .md on the dev recordings).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field

from experiments.rnnpb.rules import DEFAULT_EXP2_RULE, EXP2_CANDIDATES
from experiments.rnnpb.settings import DEFAULT_DATASET, SEED_MAX, CategorizeProtocol

# (recognition mode, distance, what the rung adds), thesis first; ours (--exp2-rule) is the last rung, or a
# rung after these (rungs()).
RUNGS = {
    1: [("open_loop", "pb_distance", "the thesis's rule: open-loop recognition, nearest stored prototype's PB"),
        ("closed_loop", "pb_distance", "closed-loop recognition"),
        ("closed_loop", "imagery", "imagery distance: the series each prototype's PB generates against the trial's"),
        ("closed_loop", "imagery_weighted", "weighted by the inverse spread of the training trials' imagery (ours)")],
    2: [("open_loop", "pb_distance", "the thesis's rule: open-loop recognition, nearest centroid PB of the "
                                     "training trials"),
        ("closed_loop", "pb_distance", "closed-loop recognition"),
        ("closed_loop", "imagery", "imagery distance: the series each centroid PB generates against the trial's"),
        ("closed_loop", "imagery_weighted", "weighted by the inverse spread of the training trials' imagery"),
        ("closed_loop", "imagined_centroid_weighted", "centres: each category's mean imagined series instead"),
        ("closed_loop", "imagined_centroid_mahalanobis", "Mahalanobis distance to the mean imagined series "
                                                         "(Ledoit-Wolf covariance of the training trials; ours "
                                                         "until 2026-12-25)")],
}
BASELINES = [("mlp_error_rate", "MLP, every training trial, swept by cross-validation"),
             ("svc_error_rate", "SVC (RBF), every training trial, swept by cross-validation"),
             ("mlp_prototypes_error_rate", "MLP on the 8 prototypes only (the thesis's baseline)"),
             ("svc_prototypes_error_rate", "SVC on the 8 prototypes only")]


class CategorizeLadderProtocol(BaseModel):
    """`enact experiment categorize-ladder`."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    exp: int = Field(..., ge=1, le=2, description="required: Exp. 1 (all eight prototypes stored) or Exp. 2 (two)")
    test_seed: Optional[int] = Field(None, ge=0, le=SEED_MAX - 100, description="data set s is tested on the "
                                     "held-out recording of seed test_seed + s; none: on its dev recording (seed "
                                     "s + 1000), the one rules may be chosen on")
    seeds: int = Field(5, ge=1, le=100, description="data-set seeds 0 .. seeds - 1 (the network's seed is the data set's)")
    datasets: Path = Field(DEFAULT_DATASET.parent, description="folder of the recordings: bricks-dataset.npz "
                           "(seed 0) and bricks-dataset-seed<s>.npz, recorded where missing")
    max_epochs: int = Field(300_000, ge=1, le=10**8, description="cap on RNNPB storage epochs, as `categorize`")
    out: Path = Field(Path("results/categorize-ladder"), description="output directory")
    baselines: bool = Field(True, strict=True, description="also the MLP and SVC baselines (most of a run's time)")
    exp2_rule: Literal[tuple(EXP2_CANDIDATES)] = Field(DEFAULT_EXP2_RULE, description="Exp. 2: ours, the last "  # type: ignore[valid-type]
                                                        "rung (as `categorize --exp2-rule`); every candidate "
                                                        "rule gets a row")

    @property
    def test_set(self) -> str:
        return "dev" if self.test_seed is None else "heldout"

    @property
    def name(self) -> str:
        return f"categorize-ladder-exp{self.exp}-" + ("dev" if self.test_seed is None else f"heldout{self.test_seed}")


def rungs(ladder: CategorizeLadderProtocol) -> list[tuple[str, str, str]]:
    """The ladder's rungs: RUNGS, and in Exp. 2 a last one for ours when --exp2-rule is not the last rung's."""
    if ladder.exp != 2 or ladder.exp2_rule == RUNGS[2][-1][1]:
        return RUNGS[ladder.exp]
    return RUNGS[2] + [("closed_loop", ladder.exp2_rule, f"ours: {EXP2_CANDIDATES[ladder.exp2_rule]}")]


def training_recording(folder: Path, seed: int) -> Path:
    return folder / (DEFAULT_DATASET.name if seed == 0 else f"bricks-dataset-seed{seed}.npz")


def run_protocols(ladder: CategorizeLadderProtocol) -> list[CategorizeProtocol]:
    return [CategorizeProtocol(exp=ladder.exp, dataset=training_recording(ladder.datasets, s), dataset_seed=s,
                               test_seed=None if ladder.test_seed is None else ladder.test_seed + s, seed=s,
                               max_epochs=ladder.max_epochs, baselines=ladder.baselines, exp2_rule=ladder.exp2_rule,
                               out=ladder.out / f"exp{ladder.exp}-s{s}") for s in range(ladder.seeds)]


def recorded_run(protocol: CategorizeProtocol) -> dict[str, Any] | None:
    """The JSON of this very run in its folder (same experiment, seeds, epochs and baselines), or None."""
    path = protocol.out / (f"categorize-exp{protocol.exp}.json" if protocol.test_seed is None
                           else f"categorize-exp{protocol.exp}-heldout{protocol.test_seed}.json")
    try:
        recorded = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    have = recorded.get("protocol", {})
    same = all(have.get(k) == getattr(protocol, k) for k in ("exp", "dataset_seed", "test_seed", "seed", "max_epochs"))
    same = same and have.get("baselines", True) == protocol.baselines
    same = same and (protocol.exp != 2 or have.get("exp2_rule", DEFAULT_EXP2_RULE) == protocol.exp2_rule)
    return recorded if same and recorded.get("dataset_meta", {}).get("seed") == protocol.dataset_seed else None


def run_ladder(ladder: CategorizeLadderProtocol, echo=print) -> dict[str, Any]:
    from experiments.rnnpb.categorization import run

    runs = []
    for protocol in run_protocols(ladder):
        recorded = recorded_run(protocol)
        if recorded is None:
            recorded = run(protocol, echo)
        else:
            echo(f"data set {protocol.dataset_seed}: reused {protocol.out}")
        runs.append(recorded)
    summary = summarize(ladder, runs)
    ladder.out.mkdir(parents=True, exist_ok=True)
    name = ladder.name
    (ladder.out / f"{name}.json").write_text(json.dumps(summary, indent=2))
    (ladder.out / f"{name}.md").write_text(summary["table"])
    summary["json"] = str(ladder.out / f"{name}.json")
    return summary


def summarize(ladder: CategorizeLadderProtocol, runs: list[dict[str, Any]]) -> dict[str, Any]:
    trials = [len(r["trial_labels"]) for r in runs]  # the held-out trials classified
    rows = []
    for index, (mode, rule, adds) in enumerate(rungs(ladder)):
        rows.append({"rung": index, "mode": mode, "rule": rule, "adds": adds,
                     "error_rates": [r["methods"][mode][rule] for r in runs]})
    for rule, what in (EXP2_CANDIDATES.items() if ladder.exp == 2 and all(rule in runs[0]["methods"]["closed_loop"]
                                                                         for rule in EXP2_CANDIDATES) else ()):
        rows.append({"rung": None, "candidate": rule, "adds": f"candidate {what}",
                     "error_rates": [r["methods"]["closed_loop"][rule] for r in runs]})
    for key, what in BASELINES if ladder.baselines else ():
        rows.append({"rung": None, "baseline": key, "adds": what, "error_rates": [r[key] for r in runs]})
    for row in rows:
        row["errors"] = [round(rate * n) for rate, n in zip(row["error_rates"], trials)]
        row["mean_error_rate"] = sum(row["error_rates"]) / len(runs)
    ours = f"{rungs(ladder)[-1][0]}/{rungs(ladder)[-1][1]}"
    assert all(r.get("ours_rule", "closed_loop/imagery_weighted") == ours for r in runs), "ours is the last rung"
    header = ("| rung | adds | " + " | ".join(f"data set {s}" for s in range(ladder.seeds)) + " | mean |\n"
              + "|---|---|" + "---|" * ladder.seeds + "---|\n")
    body = "".join(f"| {row['rung'] if row['rung'] is not None else 'candidate' if 'candidate' in row else 'baseline'}"
                   f" | {row['adds']} | "
                   + " | ".join(f"{e}/{n}" for e, n in zip(row["errors"], trials))
                   + f" | {100 * row['mean_error_rate']:.2f} % |\n" for row in rows)
    protocols = run_protocols(ladder)
    return {"experiment": "categorize-ladder", "exp": ladder.exp, "test_set": ladder.test_set,
            "test_seeds": [p.test_dataset_seed for p in protocols], "dataset_seeds": list(range(ladder.seeds)),
            "protocol": ladder.model_dump(mode="json"), "rungs": rows, "ours_rule": ours,
            "commands": [f"enact experiment categorize --exp {ladder.exp} --seed {p.seed} --dataset-seed {p.dataset_seed} "
                         f"--dataset {p.dataset}" + ("" if p.test_seed is None else f" --test-seed {p.test_seed}")
                         + ("" if p.baselines else " --no-baselines")
                         + ("" if p.exp != 2 or p.exp2_rule == DEFAULT_EXP2_RULE else f" --exp2-rule {p.exp2_rule}")
                         for p in protocols],
            "table": header + body}


def register(groups) -> None:
    import typer

    from services.settings_models import model_command, resolve

    def command(given: dict[str, Any]) -> None:
        summary = run_ladder(resolve(CategorizeLadderProtocol, given), typer.echo)
        typer.echo(summary["table"])
        typer.echo(f"  wrote {summary['json']}")

    model_command(groups.experiment, "categorize-ladder", [CategorizeLadderProtocol], command,
                  "Exp. 1 or 2 over several data sets on held-out recordings: the thesis's rule, one deviation "
                  "a rung, ours, and the swept MLP and SVC baselines.")
