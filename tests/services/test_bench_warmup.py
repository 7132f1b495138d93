"""`enact bench warmup` (services/bench_reliability.py): each size is timed and marked allowed or
refused by the settings' own bounds."""

import json

from services import bench_reliability
from services.tasks.docking import settings as docking_settings


def test_each_size_is_timed_and_marked_by_the_settings_bounds(tmp_path, monkeypatch):
    monkeypatch.setattr(docking_settings, "MAX_WARMUP_WORK", 200)
    out = tmp_path / "bench-warmup.json"
    result = bench_reliability.run_warmup_bench(sizes=((40, 5), (50, 5)), repeats=2, out=out)
    rows = json.loads(out.read_text())["sizes"]
    assert rows == result["sizes"]
    assert [(r["views"], r["units"], r["work"], r["allowed"]) for r in rows] == [(40, 5, 200, True), (50, 5, 250, False)]
    assert result["max_warmup_work"] == 200
