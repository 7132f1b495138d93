"""The service commands of `enact`: run the services and the benchmarks.

`experiments/cli.py` adds the experiment and data-set commands on top and is the `enact` entry
point, so that this layer never imports the experiments.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Annotated, Optional

import typer

from services.settings import Settings

app = typer.Typer(help="enact: action-driven perception as an embodied-agent service.", no_args_is_help=True)
bench_app = typer.Typer(help="Benchmarks (figures go to docs/results.md).", no_args_is_help=True)
app.add_typer(bench_app, name="bench")

Connect = Annotated[Optional[list[str]], typer.Option("--connect", help="Zenoh endpoint to connect to (repeatable); default ENACT_ZENOH_CONNECT")]
Listen = Annotated[Optional[list[str]], typer.Option("--listen", help="Zenoh endpoint to listen on (repeatable); default ENACT_ZENOH_LISTEN, else a free loopback port (printed at start)")]
UpListen = Annotated[Optional[list[str]], typer.Option("--listen", help="Zenoh endpoint robots connect to (repeatable); default ENACT_ZENOH_LISTEN, else tcp/127.0.0.1:7447 (loopback only)")]

UP_LISTEN = "tcp/127.0.0.1:7447"  # the documented way in of `enact up`: Zenoh's usual port, this machine only
Mode = Annotated[Optional[str], typer.Option("--mode", help="Zenoh mode: peer, client or router; default ENACT_ZENOH_MODE")]
CheckpointDir = Annotated[Optional[Path], typer.Option("--checkpoint-dir", help="default ENACT_CHECKPOINT_DIR")]


def _settings(**overrides: object) -> Settings:
    settings = Settings().with_overrides(**overrides)
    logging.basicConfig(level=settings.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # one line per progress poll is noise
    return settings


def _listening(settings: Settings) -> tuple[Settings, str]:
    """The settings with the endpoints this service will listen on made explicit, and a line saying
    where others connect: a free loopback port is picked here, not by Zenoh, so that it can be printed."""
    from services.bus import listen_endpoints

    listen = listen_endpoints(settings)
    settings = settings.with_overrides(zenoh_listen=listen)
    where = (f"Zenoh {settings.zenoh_mode} listening on {', '.join(listen)}" if listen
             else f"Zenoh client of {', '.join(settings.zenoh_connect) or 'nobody'}")
    return settings, where


def _wait_for_signal() -> None:
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    while not stop.wait(0.5):
        pass


def _exit_closed(code: int = 0) -> None:
    """End a service process whose session is closed and whose files are written, skipping the
    interpreter's finalization: a Zenoh thread that calls into Python while the interpreter shuts
    down aborts the process ("FATAL: exception not rethrown", exit -6), which would make a clean
    stop look like a crash."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


@app.command()
def up(
    host: Annotated[Optional[str], typer.Option(help="API host; default ENACT_API_HOST or 127.0.0.1")] = None,
    port: Annotated[Optional[int], typer.Option(help="API port; default ENACT_API_PORT or 8000")] = None,
    task: Annotated[Optional[str], typer.Option(help="Task kind started at boot; 'none' for none")] = None,
    robot_id: Annotated[Optional[str], typer.Option(help="Robot id of the default task")] = None,
    scenario: Annotated[str, typer.Option(help="Docking scenario of the default task")] = "simple",
    fresh: Annotated[bool, typer.Option(help="Resume nothing: neither the tasks in the checkpoint directory "
                                             "nor the default task from its latest checkpoint")] = False,
    preset: Annotated[Optional[str], typer.Option(help="Preset of the default task: thesis or enact "
                                                       "(default enact; a resumed task keeps its own)")] = None,
    checkpoint_dir: CheckpointDir = None,
    connect: Connect = None,
    listen: UpListen = None,
) -> None:
    """All services in one process (what `make run` starts); Ctrl-C checkpoints and stops.

    Robots connect to the printed Zenoh endpoint (client mode, or a peer with it as its only
    connect endpoint); nothing else is needed."""
    from services.console import run_embedded
    from services.tasks.presets import PRESET_NAMES

    if preset is not None and preset not in PRESET_NAMES:
        raise typer.BadParameter(f"preset must be one of {PRESET_NAMES}, got {preset!r}")
    from services.api.access import AccessError, check_settings

    settings = _settings(api_host=host, api_port=port, default_task=task, robot_id=robot_id,
                         checkpoint_dir=checkpoint_dir, zenoh_connect=connect, zenoh_listen=listen)
    try:
        check_settings(settings)
    except AccessError as exc:
        raise typer.BadParameter(str(exc)) from None
    if not settings.zenoh_listen:
        settings = settings.with_overrides(zenoh_listen=[UP_LISTEN])
    if fresh:
        settings = settings.with_overrides(resume_tasks="none")
    run_embedded(settings, scenario=scenario, fresh=fresh, preset=preset)


@app.command()
def sim(
    sim_id: Annotated[Optional[str], typer.Option(help="default ENACT_SIM_ID")] = None,
    sim_mode: Annotated[Optional[str], typer.Option(help="lockstep or realtime; default ENACT_SIM_MODE")] = None,
    connect: Connect = None, listen: Listen = None, mode: Mode = None,
) -> None:
    """The simulator service alone."""
    from services.bus import open_session
    from services.sim_service import SimService

    settings = _settings(sim_id=sim_id, sim_mode=sim_mode, zenoh_connect=connect, zenoh_listen=listen, zenoh_mode=mode)
    settings, where = _listening(settings)
    session = open_session(settings)
    service = SimService(settings, session).start()
    typer.echo(f"simulator {settings.sim_id} up ({settings.sim_mode}); {where}; Ctrl-C to stop")
    _wait_for_signal()
    service.stop()
    session.close()
    _exit_closed()


@app.command()
def agent(
    agent_id: Annotated[Optional[str], typer.Option(help="default ENACT_AGENT_ID")] = None,
    checkpoint_dir: CheckpointDir = None,
    connect: Connect = None, listen: Listen = None, mode: Mode = None,
) -> None:
    """The agent service alone; Ctrl-C checkpoints every task and stops."""
    from services.agent_service import AgentService
    from services.bus import open_session

    settings = _settings(agent_id=agent_id, checkpoint_dir=checkpoint_dir, zenoh_connect=connect,
                         zenoh_listen=listen, zenoh_mode=mode)
    settings, where = _listening(settings)
    session = open_session(settings)
    service = AgentService(settings, session).start()
    typer.echo(f"agent {settings.agent_id} up; {where}; checkpoints in {settings.checkpoint_dir}; Ctrl-C to stop")
    if service.resumed:
        typer.echo(f"resumed from {settings.checkpoint_dir}: tasks {', '.join(service.resumed)}")
    _wait_for_signal()
    for record in service.stop(checkpoint=True):
        typer.echo(f"checkpoint {record['id']}")
    session.close()
    _exit_closed()


@app.command()
def api(
    host: Annotated[Optional[str], typer.Option(help="default ENACT_API_HOST")] = None,
    port: Annotated[Optional[int], typer.Option(help="default ENACT_API_PORT")] = None,
    connect: Connect = None, listen: Listen = None, mode: Mode = None,
) -> None:
    """The control plane alone (OpenAPI at /docs)."""
    import uvicorn

    from services.api.app import create_app

    from services.api.access import AccessError, check_settings

    settings = _settings(api_host=host, api_port=port, zenoh_connect=connect, zenoh_listen=listen, zenoh_mode=mode)
    try:
        check_settings(settings)
    except AccessError as exc:
        raise typer.BadParameter(str(exc)) from None
    from services.stack import bind_api_socket

    try:  # bound before anything else: a taken port is an exit with a reason, not a process left running
        sock = bind_api_socket(settings.api_host, settings.api_port)
    except RuntimeError as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(2) from None
    settings, where = _listening(settings)
    typer.echo(f"control plane on http://{settings.api_host}:{settings.api_port}; {where}")
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host=settings.api_host, port=settings.api_port,
                                           log_level="info", timeout_graceful_shutdown=2))  # (a dashboard stream never ends)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:  # uvicorn re-raises the SIGINT it shut down on (as uvicorn.run, exit 0)
        pass
    _exit_closed()  # the app's lifespan has closed its session


RobotConnect = Annotated[Optional[list[str]], typer.Option("--connect", help="Zenoh endpoint to connect to (repeatable); default ENACT_ZENOH_CONNECT, else tcp/127.0.0.1:7447 (what `enact up` listens on)")]
RobotMode = Annotated[str, typer.Option("--mode", help="Zenoh mode of this session: client (through a router, e.g. `enact up`'s) or peer")]


def _robot_session(connect: Optional[list[str]], mode: str):
    """A session like a robot's: client (or peer) of the given endpoints, else of `enact up`'s."""
    from services.bus import credentials, zenoh_config

    if mode not in ("client", "peer"):
        raise typer.BadParameter(f"--mode must be client or peer, got {mode!r}")
    import zenoh

    settings = _settings(zenoh_connect=connect)
    return zenoh.open(zenoh_config(mode, [], settings.zenoh_connect or [UP_LISTEN], **credentials(settings)))


@app.command()
def record(
    robot_id: Annotated[str, typer.Option("--robot-id", help="The robot whose sensor, event and motor messages are recorded")],
    out: Annotated[Path, typer.Option("--out", help="The MCAP file to write")],
    seconds: Annotated[Optional[float], typer.Option(help="Stop after this long; default: at Ctrl-C")] = None,
    episodes: Annotated[Optional[int], typer.Option(help="Stop once this many episodes have ended (episode_end events)")] = None,
    connect: RobotConnect = None,
    mode: RobotMode = "client",
) -> None:
    """Record every message on a robot's keys to MCAP, each as it was on the wire (docs/protocol.md, Recording)."""
    import time

    from clients.wire import valid_id
    from services.recording import Recorder, robot_keys

    if not valid_id(robot_id):
        raise typer.BadParameter(f"invalid robot id {robot_id!r}")
    if (seconds is not None and seconds <= 0) or (episodes is not None and episodes < 1):
        raise typer.BadParameter("--seconds must be > 0 and --episodes >= 1")
    session = _robot_session(connect, mode)
    recorder = Recorder(session, robot_id, out)
    typer.echo(f"recording {robot_keys(robot_id)} to {out}; "
               f"{'Ctrl-C' if seconds is None and episodes is None else 'Ctrl-C or the limit'} stops")
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    deadline = None if seconds is None else time.monotonic() + seconds
    while not stop.is_set():
        if deadline is not None and time.monotonic() >= deadline:
            break
        if episodes is not None and recorder.wait_for_episodes(episodes, timeout=0.1):
            break
        if episodes is None:
            stop.wait(0.1)
    counts = recorder.close()
    session.close()
    typer.echo(f"wrote {out}: {counts['sensors']} sensor, {counts['events']} event, {counts['motor']} motor"
               f" messages ({counts['other']} other); {recorder.episode_ends} episodes ended")


@app.command()
def replay(
    file: Annotated[Path, typer.Argument(help="An MCAP file written by `enact record`", exists=True, dir_okay=False)],
    robot_id: Annotated[str, typer.Option("--robot-id", help="The robot id to replay as (sensors and events re-keyed to it)")],
    lockstep: Annotated[bool, typer.Option("--lockstep/--realtime", help="Wait for each motor reply before the next step, or replay at the recorded pace")] = True,
    speed: Annotated[float, typer.Option(help="Real-time mode: pace factor (2: twice as fast)")] = 1.0,
    timeout: Annotated[float, typer.Option(help="Lockstep: seconds to wait for the answer to a step the recording shows answered")] = 10.0,
    resend: Annotated[float, typer.Option(help="Lockstep: publish an unanswered step again after this many seconds")] = 1.0,
    check: Annotated[bool, typer.Option(help="Exit 1 unless every recorded motor command came back the same")] = False,
    out: Annotated[Optional[Path], typer.Option(help="Write the summary, every command that came back included, as JSON")] = None,
    connect: RobotConnect = None,
    mode: RobotMode = "client",
) -> None:
    """Stream a recording as a robot would and compare the motor commands with the recorded ones."""
    import json

    from clients.wire import valid_id
    from services.recording import Replayer, read_recording

    if not valid_id(robot_id):
        raise typer.BadParameter(f"invalid robot id {robot_id!r}")
    if speed <= 0 or timeout <= 0 or resend <= 0:
        raise typer.BadParameter("--speed, --timeout and --resend must be > 0")
    meta, messages = read_recording(file)
    session = _robot_session(connect, mode)
    try:
        result = Replayer(session, messages, robot_id, resend=resend, timeout=timeout).run(lockstep, speed)
    finally:
        session.close()
    summary = {"file": str(file), "recorded_robot": meta.get("robot_id"), **result.summary()}
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(summary))
    typer.echo(f"replayed {meta.get('robot_id')} as {robot_id} ({result.mode}): {result.sent} messages, "
               f"{result.steps} steps; {len(result.commands)} commands back, {result.as_recorded} of "
               f"{len(result.recorded)} recorded ones as recorded, {len(result.differ)} differ, "
               f"{len(result.missing)} missing"
               + (f"; the recording lacks {len(result.gaps)} steps (lost while recording, first "
                  f"{list(result.gaps[0])}), so the commands after them need not repeat" if result.gaps else ""))
    if check and (result.differ or result.missing):
        raise typer.Exit(1)


@app.command()
def plot(
    task_id: Annotated[str, typer.Argument(help="The task whose episode log to draw")],
    checkpoint_dir: CheckpointDir = None,
    out: Annotated[Optional[Path], typer.Option(help="The PNG to write; default <task_id>.png here")] = None,
    window: Annotated[int, typer.Option(help="Episodes per moving average")] = 20,
) -> None:
    """Draw a task's learning curves from its episode log (<checkpoint-dir>/episodes/<task_id>.jsonl):
    success rate of training and of evaluation episodes, return and steps per episode."""
    from services.episode_log import EpisodeLogError, log_directory, plot_log, read_log

    if window < 1:
        typer.echo("error: --window must be at least 1", err=True)
        raise typer.Exit(2)
    directory = log_directory(Settings().with_overrides(checkpoint_dir=checkpoint_dir).checkpoint_dir)
    try:
        episode_log = read_log(directory, task_id)
        written = plot_log(episode_log, window, out if out is not None else Path(f"{task_id}.png"))
    except EpisodeLogError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    except OSError as exc:  # an unreadable log, an unwritable --out
        typer.echo(f"error: {exc.strerror or type(exc).__name__}: {exc.filename}", err=True)
        raise typer.Exit(2) from None
    if episode_log.corrupt:
        typer.echo(f"skipped {episode_log.corrupt} corrupt line(s) of the log", err=True)
    typer.echo(str(written))


@bench_app.command("runtime")
def bench_runtime(
    rounds: Annotated[int, typer.Option(help="Round trips for the latency figure")] = 2000,
    seconds: Annotated[float, typer.Option(help="Duration of each throughput run")] = 5.0,
    robots: Annotated[str, typer.Option(help="Robot counts for the throughput runs")] = "1,8,32",
    out: Annotated[Path, typer.Option(help="Where the JSON goes")] = Path("results/bench-runtime.json"),
    protocol: Annotated[str, typer.Option(help="The robots' wire protocol: 1, 2 or both (side by side, one run)")] = "both",
    sdk_robots: Annotated[str, typer.Option(help="Robot counts for the pooled SDK runs (a RobotLink and a thread "
                                                 "each; empty: none)")] = "8",
) -> None:
    """Sensor->motor round trip through the agent service across two processes, and steps/s."""
    from services.bench import run_runtime_bench

    protocols = {"1": (1,), "2": (2,), "both": (1, 2)}.get(protocol)
    if protocols is None:
        raise typer.BadParameter("must be 1, 2 or both", param_hint="--protocol")
    counts = [int(n) for n in robots.split(",") if n.strip()]
    pools = tuple(int(n) for n in sdk_robots.split(",") if n.strip())
    run_runtime_bench(rounds=rounds, seconds=seconds, robot_counts=counts, out=out, protocols=protocols, sdk_robots=pools)



@bench_app.command("flood")
def bench_flood(
    seconds: Annotated[float, typer.Option(help="Duration of each run (without and with the flood)")] = 20.0,
    hz: Annotated[float, typer.Option(help="Control rate of each calm robot")] = 20.0,
    calm: Annotated[int, typer.Option(help="Calm robots")] = 2,
    times: Annotated[float, typer.Option(help="The flood, in multiples of the agent's capacity")] = 10.0,
    out: Annotated[Path, typer.Option(help="Where the JSON goes")] = Path("results/bench-flood.json"),
) -> None:
    """One robot floods the agent at TIMES its capacity: the calm robots' steps/s without and with it."""
    import json

    from services.bench_flood import run_flood_bench

    result = run_flood_bench(seconds=seconds, hz=hz, calm=calm, times=times)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    typer.echo(f"agent capacity {result['agent_capacity_steps_per_s']} steps/s; flood "
               f"{result['flooded']['flood_sent_steps_per_s']} steps/s ({result['flood_over_capacity']}x)")
    for robot, ratio in result["calm_rate_ratio"].items():
        typer.echo(f"{robot}: {result['alone']['calm_steps_per_s'][robot]} -> "
                   f"{result['flooded']['calm_steps_per_s'][robot]} steps/s ({ratio:.1%} of its rate)")
    typer.echo(f"status RPC during the flood: median {result['flooded']['status_rpc_ms_median']} ms, "
               f"max {result['flooded']['status_rpc_ms_max']} ms; drops {result['flooded']['drops']}")


@bench_app.command("wedge")
def bench_wedge(
    tokens: Annotated[int, typer.Option(help="Robot liveliness tokens declared from outside")] = 1000,
    tasks: Annotated[int, typer.Option(help="Tasks created over HTTP")] = 300,
    workers: Annotated[int, typer.Option(help="Concurrent POST /tasks clients")] = 4,
    out: Annotated[Path, typer.Option(help="Where the JSON goes")] = Path("results/bench-wedge.json"),
) -> None:
    """`enact up` with many robot tokens and tasks: /healthz latency throughout, and the time SIGINT takes."""
    from services.bench_reliability import run_wedge_bench

    run_wedge_bench(tokens=tokens, tasks=tasks, workers=workers, out=out)


@bench_app.command("classify")
def bench_classify(
    seconds: Annotated[float, typer.Option(help="Seconds per phase (idle, extreme, idle, valid, idle)")] = 20.0,
    threads: Annotated[int, typer.Option(help="Concurrent /classify clients of the hammering process")] = 4,
    out: Annotated[Path, typer.Option(help="Where the JSON goes")] = Path("results/bench-classify.json"),
) -> None:
    """A docking task's learning steps/s while POST /classify is hammered (extreme values, then valid series)."""
    from services.bench_reliability import run_classify_bench

    run_classify_bench(seconds=seconds, threads=threads, out=out)


@bench_app.command("warmup")
def bench_warmup(
    repeats: Annotated[int, typer.Option(min=1, help="Timings per size (the median is reported)")] = 3,
    out: Annotated[Path, typer.Option(help="Where the JSON goes")] = Path("results/bench-warmup.json"),
) -> None:
    """The docking warm-up's k-means, timed at the view and unit counts the settings allow and refuse."""
    from services.bench_reliability import run_warmup_bench

    run_warmup_bench(repeats=repeats, out=out)


@bench_app.command("learning")
def bench_learning(
    minutes: Annotated[float, typer.Option(help="Longest run")] = 15.0,
    target: Annotated[float, typer.Option(help="Greedy success rate to reach (over 20 evaluation episodes)")] = 0.95,
    scenario: Annotated[str, typer.Option(help="Docking scenario of the task")] = "simple",
    preset: Annotated[Optional[str], typer.Option(help="Preset (default: the services' default, enact)")] = None,
    seed: Annotated[int, typer.Option(help="Task seed")] = 0,
    sample_seconds: Annotated[float, typer.Option(help="Seconds between GET /tasks samples")] = 5.0,
    out: Annotated[Path, typer.Option(help="Where the JSON goes")] = Path("results/bench-learning.json"),
) -> None:
    """The default task of `make run` through the embedded stack: when does its greedy success reach the target?"""
    from services.bench_learning import run_learning_bench

    if scenario not in ("simple", "complex") or not 0 < target <= 1 or minutes <= 0 or sample_seconds <= 0:
        raise typer.BadParameter("scenario simple|complex, target in (0, 1], minutes and sample_seconds > 0")
    result = run_learning_bench(minutes, target, scenario, preset, seed, sample_seconds, out, typer.echo)
    reached = result["seconds_to_target"]
    typer.echo(f"greedy success {'reached ' + str(target) + ' after ' + str(reached) + ' s' if reached else 'never reached ' + str(target)}"
               f" (preset {result['preset']}/{result['preset_entry']}); wrote {out}")


@bench_app.command("restarts")
def bench_restarts(
    kills: Annotated[int, typer.Option(help="SIGKILLs of the agent process")] = 100,
    seed: Annotated[int, typer.Option(help="Seed of the kill times")] = 16,
    min_s: Annotated[float, typer.Option(help="Shortest run before a kill (after the tasks are back)")] = 0.05,
    max_s: Annotated[float, typer.Option(help="Longest run before a kill")] = 3.0,
    out: Annotated[Path, typer.Option(help="Where the JSON goes")] = Path("results/bench-restarts.json"),
) -> None:
    """Kill an agent process (SIGKILL) at random points, many times: does every task come back whole?"""
    from services.bench_restarts import run_restarts_bench

    result = run_restarts_bench(kills=kills, seed=seed, min_s=min_s, max_s=max_s, out=out, echo=typer.echo)
    raise typer.Exit(1 if result["failures"] else 0)


@bench_app.command("fuzz-api")
def bench_fuzz_api(
    max_examples: Annotated[int, typer.Option(help="schemathesis examples per operation and phase")] = 100,
    phases: Annotated[str, typer.Option(help="schemathesis phases")] = "examples,coverage,fuzzing,stateful",
    checks: Annotated[str, typer.Option(help="schemathesis checks")] = "all",
    seed: Annotated[int, typer.Option(help="schemathesis seed")] = 0,
    with_sim: Annotated[bool, typer.Option(help="run a simulator too, as make run does (POST /tasks then spawns "
                                                "worlds); without one, simulate=true is a 503")] = True,
    exclude_path: Annotated[Optional[list[str]], typer.Option(help="operations' paths to leave out")] = None,
    out: Annotated[Path, typer.Option(help="Where the JSON goes")] = Path("results/fuzz-api.json"),
) -> None:
    """schemathesis over the control plane's OpenAPI document against a fresh embedded stack: every
    phase (the stateful one included) and every check; exits 1 on any failure."""
    from services.bench_fuzz import run_fuzz_api

    result = run_fuzz_api(max_examples=max_examples, phases=phases, checks=checks, seed=seed, with_sim=with_sim,
                          exclude_paths=tuple(exclude_path or ()), out=out, echo=typer.echo)
    if result["exit_code"] != 0:
        typer.echo(result["output_tail"])
        raise typer.Exit(1)


@bench_app.command("dashboard")
def bench_dashboard(
    seconds: Annotated[float, typer.Option(help="Seconds per phase (page closed, then open)")] = 30.0,
    rounds: Annotated[int, typer.Option(help="Closed/open pairs")] = 3,
    scenario: Annotated[str, typer.Option(help="Docking scenario of the task")] = "complex",
    preset: Annotated[Optional[str], typer.Option(help="Preset of the task (default: the default preset)")] = None,
    client: Annotated[str, typer.Option(help="browser (headless Chromium on the page) or sse (a stream reader)")] = "browser",
    warmup_seconds: Annotated[float, typer.Option(help="Seconds of learning before the first phase")] = 10.0,
    out: Annotated[Path, typer.Option(help="Where the JSON goes")] = Path("results/bench-dashboard.json"),
) -> None:
    """Learning steps/s with the dashboard open and closed, phases alternating (goal: within 10 %)."""
    from services.bench_dashboard import run_dashboard_bench

    if client not in ("browser", "sse"):
        raise typer.BadParameter("--client is browser or sse")
    run_dashboard_bench(seconds=seconds, rounds=rounds, scenario=scenario, preset=preset, client=client,
                        warmup_seconds=warmup_seconds, out=out, echo=typer.echo)


@bench_app.command("soak")
def bench_soak(
    minutes: Annotated[float, typer.Option(help="How long the stack runs")] = 30.0,
    kind: Annotated[str, typer.Option(help="Task kind the robots run: one, several comma-separated, or 'all' "
                                           "(every kind at once)")] = "reaching",
    params: Annotated[str, typer.Option(help="Task params as JSON: the kind's, or {kind: {...}} for several")] = "{}",
    robots: Annotated[int, typer.Option(help="Simulated robots per kind, one task each")] = 4,
    sample_seconds: Annotated[float, typer.Option(help="Seconds between memory samples")] = 5.0,
    autosave_seconds: Annotated[float, typer.Option(help="ENACT_AUTOSAVE_SECONDS of the agent")] = 10.0,
    keep_autosaves: Annotated[int, typer.Option(help="ENACT_KEEP_AUTOSAVES of the agent")] = 3,
    junk_hz: Annotated[float, typer.Option(help="Malformed messages per second (0: none)")] = 50.0,
    sim_mode: Annotated[str, typer.Option(help="lockstep (as fast as it goes) or realtime")] = "lockstep",
    control_hz: Annotated[float, typer.Option(help="Steps per second per robot in realtime mode")] = 10.0,
    out: Annotated[Path, typer.Option(help="Where the JSON goes")] = Path("results/bench-soak.json"),
) -> None:
    """The deployed stack (three processes) for a long run: memory growth, checkpoints, bad input."""
    import json

    from rich.console import Console
    from rich.table import Table

    from services.bench_soak import run_soak

    try:
        task_params = json.loads(params)
    except ValueError as exc:
        raise typer.BadParameter(f"--params must be JSON: {exc}") from None
    if not isinstance(task_params, dict):
        raise typer.BadParameter("--params must be a JSON object")
    try:
        result = run_soak(minutes=minutes, kind=kind, params=task_params, robots=robots, sample_seconds=sample_seconds,
                          autosave_seconds=autosave_seconds, keep_autosaves=keep_autosaves, junk_hz=junk_hz, out=out,
                          sim_mode=sim_mode, control_hz=control_hz)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    table = Table(title=f"enact bench soak: {result['kind']} x {robots}, {sim_mode}, {minutes:g} min "
                        f"({result['machine']})")
    for column in ("process", "RSS start MiB", "RSS end MiB", "max MiB", "MiB / 100k steps", "MiB / hour"):
        table.add_column(column, justify="right")
    for name, m in result["memory"].items():
        table.add_row(name, f"{m['rss_mib_start']:.1f}", f"{m['rss_mib_end']:.1f}", f"{m['rss_mib_max']:.1f}",
                      f"{m['growth_mib_per_100k_steps']:+.2f}", f"{m['growth_mib_per_hour']:+.2f}")
    console = Console()
    console.print(table)
    finals = result["final_checkpoints"]
    console.print(f"steps {result['steps']:,} ({result['steps_per_s']:,.0f}/s), episodes {result['episodes']:,}; "
                  f"checkpoint files at most {result['checkpoint_files_max']} "
                  f"({result['checkpoint_mib_max']:.2f} MiB); junk sent {result['junk_sent']:,}, "
                  f"dropped {result['dropped']}; steps by kind {result['kind_steps']}; tasks diverged or failed "
                  f"{result['tasks_diverged_or_failed']}; shutdown checkpoints load and cover the run: "
                  f"{all(f and f['covers_run'] for f in finals.values())}; exit codes {result['exit_codes']}")
    for path in result["files"]:
        console.print(f"  wrote {path}")


@bench_app.command("labelled")
def bench_labelled(
    trials: Annotated[int, typer.Option(min=1, help="Labelled trials an SDK robot sends, per rule")] = 30,
    out: Annotated[Path, typer.Option(help="Where the JSON goes")] = Path("results/bench-labelled.json"),
) -> None:
    """A robot's labelled trials over Zenoh: how many keep their 14th sample, under the rule the other
    kinds use for a terminal step without samples and under the categorization kind's."""
    import json

    from services.bench_labelled import run_labelled_bench

    result = run_labelled_bench(trials=trials)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    for rule, r in result["rules"].items():
        typer.echo(f"{rule}: {r['labelled_kept']} of {trials} labelled trials kept, {r['incomplete_trial']} cut to "
                   f"13 samples (incomplete_trial); message drops {r['message_drops']}; {r['seconds']} s")
    typer.echo(f"wrote {out}")


if __name__ == "__main__":  # pragma: no cover  (the services' own subprocesses: python -m services.cli)
    app()
