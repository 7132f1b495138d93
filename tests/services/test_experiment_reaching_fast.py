import json

import typer
from typer.testing import CliRunner

from services.experiments import CommandGroups
from services.experiments.reaching import register


def _app():
    app, experiment = typer.Typer(), typer.Typer()
    app.add_typer(experiment, name="experiment")
    register(CommandGroups(experiment=experiment, dataset=typer.Typer()))
    return app


def test_reaching_fast_writes_json(tmp_path):
    for arch, size, weights in (("cubic", 3, 2_025), ("unified", 2, 225)):
        result = CliRunner().invoke(_app(), ["experiment", "reaching-fast", "--arch", arch, "--size", str(size),
                                             "--runs", "2", "--out", str(tmp_path)])
        assert result.exit_code == 0, result.output
        record = json.loads((tmp_path / f"reaching-{arch}-{size}x{size}-numba.json").read_text())
        assert record["weights"] == weights and record["converged_runs"] == 2 and record["error_rate"] == 0.0
        assert record["wall_seconds_per_run"] > 0 and len(record["iterations"]) == 2


def test_reaching_fast_rejects_bad_input(tmp_path):
    for args in (["--arch", "unsupervised"], ["--size", "9"], ["--threads", "0"]):
        result = CliRunner().invoke(_app(), ["experiment", "reaching-fast", *args, "--out", str(tmp_path)])
        assert result.exit_code != 0 and "Invalid value" in result.output
