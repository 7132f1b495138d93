"""`enact bench runtime` end to end, small: the agent in its own process, robots over Zenoh."""

from __future__ import annotations

import json

from services.bench import run_runtime_bench


def test_the_runtime_bench_measures_every_path_without_drops(tmp_path):
    out = tmp_path / "bench.json"
    result = run_runtime_bench(rounds=60, seconds=0.6, robot_counts=[2], out=out, protocols=(2,), sdk_robots=(2,))
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    figures = result["protocols"]["2"]
    # two ABBA blocks of rounds / 2 steps each: every step was answered
    assert figures["round_trip"]["n"] == 60 and [b["n"] for b in figures["sdk"]["blocks"]] == [30, 30]
    assert [row["drops"] for row in figures["throughput"]] == [0]  # the agent dropped none of the robots' steps
    pooled = figures["sdk"]["pooled"][0]
    # each SDK robot of the pool was served (a starved one would stop at 0), in both ABBA blocks
    assert len(pooled["steps_per_robot"]) == 2 and all(min(block) > 0 for block in pooled["steps_per_robot"])
    # both learner paths did the same work: every block's task learned the same transitions
    learned = result["learner_paths"]["steps_learned"]
    assert learned["compiled"] == learned["reference"] > 0
