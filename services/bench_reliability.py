"""Benchmarks of issue 15's bus-side guarantees (docs/reliability.md).

`enact bench wedge`: `enact up` in a child process, exactly as `make run` starts it; this process
declares 1,000 robot liveliness tokens on its Zenoh endpoint, creates 300 tasks over HTTP, polls
/healthz all along (its latency: before, during and after), then sends SIGINT and times the exit.

`enact bench classify`: the embedded stack with a docking task (a simulated robot, lockstep) and a
categorization task; a child process hammers POST /classify, first with extreme values
(1.797e308 ...: a clean 422), then with valid series (a recognition each, on the agent's classify
thread). The docking task's learning steps/s in each phase are set side by side with the phases
without load before and after, in the same run.

`enact bench warmup`: the docking warm-up's spherical k-means (`agent.docking.view_prototypes`, the
call the agent makes when its last warm-up look ends) timed at the sizes the settings allow and
refuse. The views are synthetic and all distinct (a tenth of the 320 pixels lit, as a landmark
mask), the worst case: real looks repeat views, and repeats are merged before the k-means.
"""

from __future__ import annotations

import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import numpy as np

MACHINE = f"{platform.machine()}, {os.cpu_count()} cores, {platform.platform()}"


def _stats(seconds: list[float]) -> dict[str, Any]:
    if not seconds:
        return {"n": 0}
    ms = np.asarray(seconds) * 1e3
    return {"n": int(ms.size), "p50_ms": round(float(np.percentile(ms, 50)), 1),
            "p99_ms": round(float(np.percentile(ms, 99)), 1), "max_ms": round(float(ms.max()), 1)}


class _HealthPoller:
    """GET /healthz every `interval` s on its own thread; latencies by phase."""

    def __init__(self, base_url: str, interval: float = 0.05) -> None:
        self.base_url, self.interval = base_url, interval
        self.phase = "before"
        self.samples: dict[str, list[float]] = {}
        self.failures: dict[str, int] = {}
        self.robots_seen: dict[str, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> "_HealthPoller":
        self._thread.start()
        return self

    def _run(self) -> None:
        with httpx.Client(base_url=self.base_url, timeout=30) as http:
            while not self._stop.is_set():
                phase, start = self.phase, time.perf_counter()
                try:
                    response = http.get("/healthz")
                    ok = response.status_code == 200
                    if ok:
                        self.robots_seen[phase] = len(response.json()["robots"])
                except httpx.HTTPError:
                    ok = False
                if ok:
                    self.samples.setdefault(phase, []).append(time.perf_counter() - start)
                else:
                    self.failures[phase] = self.failures.get(phase, 0) + 1
                self._stop.wait(self.interval)

    def stop(self) -> dict[str, Any]:
        self._stop.set()
        self._thread.join(timeout=60)
        return {phase: {**_stats(values), "failures": self.failures.get(phase, 0),
                        "robots_seen": self.robots_seen.get(phase)} for phase, values in self.samples.items()}


def run_wedge_bench(tokens: int = 1000, tasks: int = 300, workers: int = 4,
                    out: Path = Path("results/bench-wedge.json")) -> dict[str, Any]:
    import zenoh

    from clients import wire
    from services.bus import free_tcp_port, zenoh_config

    api_port, zenoh_port = free_tcp_port(), free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{zenoh_port}"
    base_url = f"http://127.0.0.1:{api_port}"
    workdir = Path(tempfile.mkdtemp(prefix="enact-wedge-"))
    env = {**os.environ, "ENACT_LOG_LEVEL": "WARNING", "ENACT_CHECKPOINT_DIR": str(workdir / "checkpoints"),
           "ENACT_MAX_TASKS": str(tasks + 10)}
    env.pop("ENACT_ZENOH_LISTEN", None)
    process = subprocess.Popen([sys.executable, "-m", "services.cli", "up", "--task", "none", "--port", str(api_port),
                                "--listen", endpoint], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    result: dict[str, Any] = {"machine": MACHINE, "tokens": tokens, "tasks": tasks, "workers": workers}
    session = None
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(f"{base_url}/healthz", timeout=5).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or process.poll() is not None:
                raise RuntimeError("enact up did not come up")
            time.sleep(0.2)
        poller = _HealthPoller(base_url).start()
        time.sleep(2.0)
        session = zenoh.open(zenoh_config("client", [], [endpoint]))
        poller.phase = "tokens"
        declared = [session.liveliness().declare_token(wire.robot_token_key(f"tok-{i}")) for i in range(tokens)]
        time.sleep(3.0)
        poller.phase = "creating"

        def create(i: int) -> int:
            with httpx.Client(base_url=base_url, timeout=60) as http:
                return http.post("/tasks", json={"kind": "docking", "robot_id": f"tok-{i}", "simulate": False}).status_code

        started = time.perf_counter()
        with ThreadPoolExecutor(workers) as pool:
            codes = list(pool.map(create, range(tasks)))
        result["create_seconds"] = round(time.perf_counter() - started, 1)
        result["create_codes"] = {str(c): codes.count(c) for c in sorted(set(codes))}
        poller.phase = "after"
        time.sleep(3.0)
        listed = httpx.get(f"{base_url}/tasks", timeout=60).json()
        result["tasks_listed"] = len(listed)
        result["healthz"] = poller.stop()
        for token in declared:
            token.undeclare()
        started = time.perf_counter()
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=60)
            result["sigint_exit_seconds"] = round(time.perf_counter() - started, 2)
        except subprocess.TimeoutExpired:
            result["sigint_exit_seconds"] = None
        result["exit_code"] = process.returncode
        result["checkpoints_written_at_sigint"] = len(list((workdir / "checkpoints").glob("*.safetensors")))
    finally:
        if session is not None:
            session.close()
        if process.poll() is None:
            process.kill()
            process.wait()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return result


# --- classify under load -------------------------------------------------------------------------

EXTREME_SERIES = [[1.797e308] * 14, [-1.797e308] * 14]
VALID_SERIES = [[float(v) for v in np.linspace(-0.5, 0.5, 14)], [float(v) for v in np.linspace(0.5, -0.5, 14)]]


def hammer_main(base_url: str, which: str, seconds: float, threads: int) -> None:
    """The child process: POST /classify as fast as `threads` clients go, for `seconds`; prints counts."""
    series = EXTREME_SERIES if which == "extreme" else VALID_SERIES
    counts: dict[str, int] = {}
    lock = threading.Lock()
    end = time.monotonic() + seconds

    def run() -> None:
        with httpx.Client(base_url=base_url, timeout=30) as http:
            while time.monotonic() < end:
                try:
                    code = str(http.post("/classify", json={"series": series}).status_code)
                except httpx.HTTPError:
                    code = "error"
                with lock:
                    counts[code] = counts.get(code, 0) + 1

    workers = [threading.Thread(target=run) for _ in range(threads)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    print(json.dumps(counts), flush=True)


def run_classify_bench(seconds: float = 20.0, threads: int = 4, out: Path = Path("results/bench-classify.json")
                       ) -> dict[str, Any]:
    from services.bus import free_tcp_port
    from services.settings import Settings
    from services.stack import Stack

    workdir = Path(tempfile.mkdtemp(prefix="enact-classify-"))
    settings = Settings(api_port=free_tcp_port(), checkpoint_dir=workdir / "checkpoints", zenoh_connect=[],
                        zenoh_listen=[], log_level="WARNING")
    stack = Stack(settings).start()
    result: dict[str, Any] = {"machine": MACHINE, "seconds_per_phase": seconds, "client_threads": threads,
                              "phases": []}
    try:
        with httpx.Client(base_url=stack.base_url, timeout=60) as http:
            dock = http.post("/tasks", json={"kind": "docking", "robot_id": "bench-dock"}).raise_for_status().json()
            http.post("/tasks", json={"kind": "categorization", "robot_id": "bench-feel", "simulate": False}
                      ).raise_for_status()
            steps = lambda: http.get(f"/tasks/{dock['id']}").json()["steps"]  # noqa: E731
            deadline = time.monotonic() + 60
            while steps() < 50 and time.monotonic() < deadline:
                time.sleep(0.2)
            for phase in ("idle", "extreme", "idle", "valid", "idle"):
                child = None
                if phase != "idle":
                    child = subprocess.Popen([sys.executable, "-m", "services.bench_reliability", "hammer",
                                              stack.base_url, phase, str(seconds), str(threads)],
                                             stdout=subprocess.PIPE, text=True)
                    time.sleep(1.0)  # the child's imports; the window below is all under load
                first, start, cpu = steps(), time.perf_counter(), time.process_time()
                time.sleep(seconds - (1.0 if child else 0.0))
                last, elapsed = steps(), time.perf_counter() - start
                # the stack's process: how much of a core it used (the machine may give it less than it wants)
                row: dict[str, Any] = {"phase": phase, "steps_per_s": round((last - first) / elapsed, 1),
                                       "stack_cpu_share": round((time.process_time() - cpu) / elapsed, 2)}
                if child is not None:
                    import resource

                    before = resource.getrusage(resource.RUSAGE_CHILDREN)
                    output, _ = child.communicate(timeout=120)
                    after = resource.getrusage(resource.RUSAGE_CHILDREN)
                    row["classify_answers"] = json.loads(output.strip().splitlines()[-1])
                    row["hammer_cpu_share"] = round((after.ru_utime + after.ru_stime - before.ru_utime
                                                     - before.ru_stime) / seconds, 2)
                result["phases"].append(row)
                print(json.dumps(row), flush=True)
    finally:
        stack.close(checkpoint=False)
    idle = [r["steps_per_s"] for r in result["phases"] if r["phase"] == "idle"]
    baseline = sum(idle) / len(idle)
    result["idle_steps_per_s"] = round(baseline, 1)
    for row in result["phases"]:
        row["of_idle"] = round(row["steps_per_s"] / baseline, 3) if baseline else None
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return result


WARMUP_BENCH_SIZES = ((6_500, 36), (7_540, 288), (15_080, 288), (7_540, 576), (8_580, 576), (20_000, 250), (20_000, 1_024))


def run_warmup_bench(sizes: tuple[tuple[int, int], ...] = WARMUP_BENCH_SIZES, repeats: int = 3,
                     out: Path = Path("results/bench-warmup.json")) -> dict[str, Any]:
    from agent.docking import view_prototypes
    from services.tasks.docking import settings

    rng = np.random.default_rng(0)
    result: dict[str, Any] = {"machine": MACHINE, "max_warmup_views": settings.MAX_WARMUP_VIEWS,
                              "max_warmup_work": settings.MAX_WARMUP_WORK, "repeats": repeats, "sizes": []}
    for views_count, units in sizes:
        views = rng.random((views_count, 320)) * (rng.random((views_count, 320)) < 0.1)
        seconds = []
        for repeat in range(repeats):
            start = time.perf_counter()
            view_prototypes(views, units, np.random.default_rng(repeat))
            seconds.append(time.perf_counter() - start)
        row = {"views": views_count, "units": units, "work": views_count * units,
               "allowed": settings.warmup_bound_problem(views_count, units) is None,
               "median_s": round(float(np.median(seconds)), 2), "max_s": round(max(seconds), 2)}
        result["sizes"].append(row)
        print(json.dumps(row), flush=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__" and len(sys.argv) == 6 and sys.argv[1] == "hammer":
    hammer_main(sys.argv[2], sys.argv[3], float(sys.argv[4]), int(sys.argv[5]))
