"""`enact bench runtime`: the sensor->motor round trip through the agent service, across processes.

The agent runs in a child process (`enact agent`), exactly as deployed. This process plays the
robots: it publishes a docking step (event + a 160x120 RGB camera frame, the size the simulator
sends) and waits for the motor command. The agent decodes, validates, preprocesses the frame and
runs a learning SARSA step before it answers, so the figure includes the network step. No
rendering happens: the frame is a recorded one.

A bare Zenoh echo (a child process that republishes what it receives, through the same
callback->queue->thread hand-off) runs side by side as the baseline, so that the overhead of the
agent is a ratio measured on the same machine in the same run.

`protocol` picks the robots' wire protocol: 1 (an event and a camera sample per step, two
messages), 2 (one step frame per step, docs/protocol.md) or both, measured in the same run against
the same agent in alternating blocks (ABBA), so that their ratio is fair on a busy machine. The
robots encode with `clients.wire`, exactly as the SDK does; the SDK itself (`RobotLink`, lockstep,
one robot) is timed as well.
"""

from __future__ import annotations

import json
import os
import platform
import queue
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from clients import wire
from services.bus import alive_names, free_tcp_port, rpc_one, zenoh_config

FRAME = (120, 160, 3)
EPISODE_STEPS = 25


def _frame(rng: np.random.Generator) -> np.ndarray:
    frame = rng.integers(0, 80, size=FRAME, dtype=np.uint8)
    frame[40:80, 60:100, 0] = 220  # a red blob, so the preprocessing has something to threshold
    return frame


class FakeRobot:
    """One robot's side of the docking protocol, in lockstep with the agent."""

    def __init__(self, session: zenoh.Session, robot: str, frame: np.ndarray, replies: queue.SimpleQueue,
                 protocol: int = 1) -> None:
        self.robot, self.frame, self.protocol = robot, frame, protocol
        self.events = session.declare_publisher(wire.events_key(robot) if protocol == 1 else wire.steps_key(robot))
        self.camera = session.declare_publisher(wire.sensor_key(robot, "camera"))
        self.token = session.liveliness().declare_token(wire.robot_token_key(robot))
        self.sub = session.declare_subscriber(wire.motor_key(robot), lambda s: replies.put((robot, time.perf_counter())))
        self.episode, self.step, self.seq = 0, 0, 0
        self.sent_at = 0.0

    def _put(self, event: wire.Event) -> None:
        self.seq += 1  # every message gets a fresh seq, or the agent drops it as stale_seq
        if self.protocol == 2:  # one step frame: the event with its camera sample
            self.events.put(wire.encode_step(event, {"camera": self.frame}, seq=self.seq))
            return
        self.events.put(wire.encode_event(event, seq=self.seq))
        self.camera.put(wire.encode_sensor(self.robot, "camera", self.frame, seq=self.seq,
                                           episode=self.episode, step=self.step))

    def send(self) -> None:
        kind = "episode_start" if self.step == 0 else "step"
        self.sent_at = time.perf_counter()
        self._put(wire.Event(self.robot, kind, self.episode, self.step))

    def advance(self) -> None:
        self.step += 1
        if self.step >= EPISODE_STEPS:  # the agent gets a truncation at the time limit, like the sim's
            self._put(wire.Event(self.robot, "step", self.episode, self.step, 0.0, False, True))
            self.episode, self.step = self.episode + 1, 0

    def close(self) -> None:
        self.sub.undeclare()
        self.token.undeclare()
        self.events.undeclare()
        self.camera.undeclare()


def _spawn(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "ENACT_LOG_LEVEL": "WARNING"}
    return subprocess.Popen([sys.executable, "-m", *args], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _wait_alive(session: zenoh.Session, selector: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if alive_names(session, selector, 1.0):  # a bounded handler, never the default channel
            return
        time.sleep(0.1)
    raise RuntimeError(f"{selector} did not come up within {timeout} s")


def _percentiles(samples: list[float]) -> dict[str, float]:
    us = np.asarray(samples) * 1e6
    return {"p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)),
            "mean_us": float(us.mean()), "n": int(us.size)}


def _latency(robot: FakeRobot, replies: queue.SimpleQueue, rounds: int) -> list[float]:
    samples = []
    for _ in range(rounds):
        robot.send()
        _, received = replies.get(timeout=10)
        samples.append(received - robot.sent_at)
        robot.advance()
    return samples


def _throughput(robots: list[FakeRobot], replies: queue.SimpleQueue, seconds: float) -> float:
    by_id = {r.robot: r for r in robots}
    for robot in robots:
        robot.send()
    done, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        robot_id, _ = replies.get(timeout=10)
        done += 1
        robot = by_id[robot_id]
        robot.advance()
        robot.send()
    elapsed = time.perf_counter() - start
    while True:  # drain the replies still in flight
        try:
            replies.get(timeout=0.5)
        except queue.Empty:
            break
    return done / elapsed


def _sdk_round_trip(endpoint: str, frame: np.ndarray, protocol: int, rpc, rounds: int) -> dict[str, Any]:
    """One robot through the SDK (RobotLink, lockstep): the time of each `step()` call, which
    publishes the step and waits for its command; steps/s is their rate back to back."""
    from clients.robot import RobotLink

    robot_id = f"bench-sdk-v{protocol}"
    with RobotLink(robot_id, connect=[endpoint], mode="peer", protocol=protocol, timeout=10) as robot:
        _wait_alive(robot.session, wire.agent_token_key("bench-agent"))
        task = rpc("tasks.create", {"kind": "docking", "robot_id": robot_id})
        samples: list[float] = []
        try:
            for warm_up in (True, False):
                robot.begin({"camera": frame})
                done, start = 0, time.perf_counter()
                while done < (200 if warm_up else rounds):
                    sent = time.perf_counter()
                    truncated = robot.step_index + 1 >= EPISODE_STEPS
                    command = robot.step({"camera": frame}, 0.0, truncated=truncated)
                    if not warm_up:
                        samples.append(time.perf_counter() - sent)
                    done += 1
                    if command is None:
                        robot.begin({"camera": frame})
                elapsed = time.perf_counter() - start
        finally:
            rpc("tasks.delete", {"task_id": task["id"]})
    stats = _percentiles(samples)
    stats["steps_per_s"] = rounds / elapsed
    return stats


def _sdk_pool(endpoint: str, frame: np.ndarray, protocol: int, rpc, robots: int, seconds: float) -> dict[str, Any]:
    """`robots` robots through the SDK at once: one RobotLink (its own Zenoh session) per robot, each
    on a thread of its own in lockstep, as a robot program would run it; pooled steps/s over
    `seconds` after a warm-up."""
    import threading

    from clients.robot import RobotLink

    links = [RobotLink(f"bench-sdkpool-v{protocol}-{robots}-{i}", connect=[endpoint], mode="peer", protocol=protocol,
                       timeout=10) for i in range(robots)]
    counts = [0] * robots
    measuring, stop = threading.Event(), threading.Event()
    errors: list[BaseException] = []

    def drive(index: int, robot: RobotLink) -> None:
        try:
            robot.begin({"camera": frame})
            while not stop.is_set():
                truncated = robot.step_index + 1 >= EPISODE_STEPS
                if robot.step({"camera": frame}, 0.0, truncated=truncated) is None:
                    robot.begin({"camera": frame})
                if measuring.is_set():
                    counts[index] += 1
        except BaseException as exc:  # noqa: BLE001 - reported below, after the other threads stop
            errors.append(exc)

    tasks = []
    try:
        _wait_alive(links[0].session, wire.agent_token_key("bench-agent"))
        tasks = [rpc("tasks.create", {"kind": "docking", "robot_id": link.robot_id}) for link in links]
        threads = [threading.Thread(target=drive, args=(i, link), daemon=True) for i, link in enumerate(links)]
        for thread in threads:
            thread.start()
        time.sleep(min(1.0, seconds / 2))  # warm-up
        measuring.set()
        start = time.perf_counter()
        time.sleep(seconds)
        done, elapsed = sum(counts), time.perf_counter() - start
        stop.set()
        for thread in threads:
            thread.join(timeout=15)
        if errors:
            raise RuntimeError(f"an SDK robot failed: {errors[0]!r}")
    finally:
        for task in tasks:
            rpc("tasks.delete", {"task_id": task["id"]})
        for link in links:
            link.close()
    return {"robots": robots, "steps_per_s": done / elapsed, "steps_per_robot": list(counts)}


class _NoSession:
    """What AgentService asks of a session outside start(): publishers, here ones that keep nothing."""

    def declare_publisher(self, _key: str) -> Any:
        return type("Publisher", (), {"put": lambda self, payload: None, "undeclare": lambda self: None})()


def _in_process(frame: np.ndarray, protocols: list[int], steps: int, pairs: int = 5,
                learner_paths: bool = False) -> dict[Any, dict[str, float]]:
    """The cost of each protocol without Zenoh: µs per step for a robot to encode a step, and for an
    agent (AgentService's handlers, called as its worker calls them, learning included) to decode,
    validate, join and learn it and encode the command. `pairs` x ABBA blocks of `steps` each, a
    fresh task per block; the median and the minimum of the blocks (the minimum is the least
    disturbed by other jobs on a shared machine).

    With `learner_paths`, the first protocol is measured again with the docking learner on its
    numpy reference path (`DockingAgent.compiled = False`) in the same ABBA blocks, under the key
    "reference": the compiled kernels' share of the step, side by side."""
    import tempfile

    from services.agent_service import AgentService
    from services.settings import Settings
    from services.tasks import warm_up_kinds

    warm_up_kinds()  # AgentService.start() does this; it is not started here

    agent = AgentService(Settings(checkpoint_dir=Path(tempfile.mkdtemp(prefix="enact-bench-")), zenoh_connect=[],
                                  zenoh_listen=[]), _NoSession())  # type: ignore[arg-type]
    variants: list[Any] = [*protocols, "reference"] if learner_paths else list(protocols)
    timings: dict[Any, dict[str, list[float]]] = {v: {"encode_us": [], "decode_us": [], "agent_us": []} for v in variants}
    learned = {v: 0 for v in variants}  # transitions the tasks learned: the same work on every path
    decoders = {agent._on_step: lambda key, payload: wire.decode_step(payload, robot=wire.last_chunk(key, 3), max_bytes=1 << 22),
                agent._on_event: lambda key, payload: wire.decode_event(payload, robot=wire.last_chunk(key, 3), max_bytes=1 << 22),
                agent._on_sensor: lambda key, payload: wire.decode_sensor(payload, robot=wire.last_chunk(key, 3), stream="camera",
                                                                          max_bytes=1 << 22)}
    for block, variant in enumerate((variants + variants[::-1]) * pairs):
        protocol = protocols[0] if variant == "reference" else variant
        robot = f"bench-inproc-{variant}-{block}"
        agent._create({"kind": "docking", "robot_id": robot})
        agent.by_robot[robot].side.learner.compiled = variant != "reference"
        seq, episode, step = wire.Sequencer(), 0, 0
        messages: list[tuple[Any, str, bytes]] = []
        started = time.perf_counter()
        for _ in range(steps):
            end = step + 1 >= EPISODE_STEPS
            event = wire.Event(robot, "episode_start" if step == 0 else "step", episode, step, 0.0, False, end)
            if protocol == 2:
                messages.append((agent._on_step, wire.steps_key(robot), wire.encode_step(event, {"camera": frame}, seq=seq())))
            else:
                messages.append((agent._on_event, wire.events_key(robot), wire.encode_event(event, seq=seq())))
                messages.append((agent._on_sensor, wire.sensor_key(robot, "camera"), wire.encode_sensor(
                    robot, "camera", frame, seq=seq(), episode=episode, step=step)))
            episode, step = (episode + 1, 0) if end else (episode, step + 1)
        timings[variant]["encode_us"].append((time.perf_counter() - started) / steps * 1e6)
        started = time.perf_counter()
        for handler, key, payload in messages:  # the wire format alone: what the agent's handlers do first
            decoders[handler](key, payload)
        timings[variant]["decode_us"].append((time.perf_counter() - started) / steps * 1e6)
        started = time.perf_counter()
        for handler, key, payload in messages:
            handler(key, payload, None)
        timings[variant]["agent_us"].append((time.perf_counter() - started) / steps * 1e6)
        learned[variant] += agent.by_robot[robot].counts["steps"]
        if agent.drops.as_list():
            raise RuntimeError(f"the in-process agent dropped messages: {agent.drops.as_list()}")
    return {p: {**{name: float(np.median(values)) for name, values in t.items()},
                **{f"{name}_min": float(np.min(values)) for name, values in t.items()},
                "steps_learned": learned[p]} for p, t in timings.items()}


def _echo_baseline(session: zenoh.Session, endpoint_port: int, frame: np.ndarray, rounds: int) -> list[float]:
    replies: queue.SimpleQueue = queue.SimpleQueue()
    sub = session.declare_subscriber("enact/bench/pong", lambda s: replies.put(time.perf_counter()))
    pub = session.declare_publisher("enact/bench/ping")
    payload = wire.encode_sensor("bench", "camera", frame, seq=1, episode=0, step=0)
    for _ in range(50):
        pub.put(payload)
        try:
            replies.get(timeout=5)
            break
        except queue.Empty:
            continue
    samples = []
    for _ in range(rounds):
        sent = time.perf_counter()
        pub.put(payload)
        samples.append(replies.get(timeout=10) - sent)
    sub.undeclare()
    pub.undeclare()
    return samples


def echo_main(endpoint: str) -> None:
    """Child process of the baseline: republish every ping as a pong, via a queue and a thread."""
    session = zenoh.open(zenoh_config("peer", [endpoint], []))
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    session.declare_subscriber("enact/bench/ping", lambda s: inbox.put(s.payload.to_bytes()))
    pub = session.declare_publisher("enact/bench/pong")
    while True:
        data = inbox.get()
        pub.put(data[:64])  # the answer is small, like a motor command


def run_runtime_bench(rounds: int, seconds: float, robot_counts: list[int], out: Path,
                      protocols: tuple[int, ...] = (1, 2), sdk_robots: tuple[int, ...] = (8,)) -> dict[str, Any]:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    agent_port, echo_port = free_tcp_port(), free_tcp_port()
    agent_ep, echo_ep = f"tcp/127.0.0.1:{agent_port}", f"tcp/127.0.0.1:{echo_port}"
    checkpoint_dir = Path(os.environ.get("TMPDIR", "/tmp")) / f"enact-bench-{os.getpid()}"
    agent = _spawn(["services.cli", "agent", "--agent-id", "bench-agent", "--listen", agent_ep,
                    "--checkpoint-dir", str(checkpoint_dir)])
    echo = _spawn(["services.bench", echo_ep])
    session = zenoh.open(zenoh_config("peer", [], [agent_ep, echo_ep]))
    rng = np.random.default_rng(0)
    frame = _frame(rng)
    protocols = list(protocols)
    result: dict[str, Any] = {"machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.platform()}",
                              "load_average": list(os.getloadavg()), "protocols_measured": protocols,
                              "observation": {"stream": "camera", "dtype": "uint8", "shape": list(FRAME),
                                              "bytes": int(np.prod(FRAME))}}
    try:
        _wait_alive(session, wire.agent_token_key("bench-agent"))
        result["echo_baseline"] = _percentiles(_echo_baseline(session, echo_port, frame, rounds))

        replies: queue.SimpleQueue = queue.SimpleQueue()
        call = lambda method, body: rpc_one(session, wire.agent_rpc_key("bench-agent", method), body, 10.0)  # noqa: E731

        def rpc(method: str, body: dict[str, Any]) -> Any:
            answer = call(method, body)
            if method == "tasks.create":  # the agent reserves it and makes the learner apart: wait for it
                deadline = time.monotonic() + 60
                while answer["state"] == "starting" and time.monotonic() < deadline:
                    time.sleep(0.02)
                    answer = call("tasks.get", {"task_id": answer["id"]})
            return answer

        def drops() -> int:
            return sum(d["count"] for d in rpc("status", {})["drops"] if d["reason"] != "unknown_robot")

        # ABBA: v1, v2, v2, v1 (or one protocol twice); each figure is the pool of its two blocks
        order = protocols + protocols[::-1]
        latency: dict[int, list[float]] = {p: [] for p in protocols}
        for block, protocol in enumerate(order):
            robot = FakeRobot(session, f"bench-lat-v{protocol}-{block}", frame, replies, protocol)
            task = rpc("tasks.create", {"kind": "docking", "robot_id": robot.robot})
            _latency(robot, replies, 200)  # warm-up
            latency[protocol] += _latency(robot, replies, max(1, rounds // 2))
            robot.close()
            rpc("tasks.delete", {"task_id": task["id"]})
        rates: dict[tuple[int, int], list[float]] = {}
        dropped: dict[tuple[int, int], int] = {}
        for count in robot_counts:
            for block, protocol in enumerate(order):
                robots = [FakeRobot(session, f"bench-{count}-v{protocol}-{block}-{i}", frame, replies, protocol)
                          for i in range(count)]
                tasks = [rpc("tasks.create", {"kind": "docking", "robot_id": r.robot}) for r in robots]
                before = drops()
                _throughput(robots, replies, min(1.0, seconds / 2))  # warm-up
                rates.setdefault((count, protocol), []).append(_throughput(robots, replies, seconds / 2))
                dropped[(count, protocol)] = dropped.get((count, protocol), 0) + drops() - before
                for r, t in zip(robots, tasks):
                    r.close()
                    rpc("tasks.delete", {"task_id": t["id"]})
        sdk: dict[int, list[dict[str, Any]]] = {p: [] for p in protocols}
        sdk_pools: dict[tuple[int, int], list[float]] = {}
        sdk_pool_steps: dict[tuple[int, int], list[list[int]]] = {}
        for protocol in order:
            sdk[protocol].append(_sdk_round_trip(agent_ep, frame, protocol, rpc, max(1, rounds // 2)))
            for count in sdk_robots:
                pool = _sdk_pool(agent_ep, frame, protocol, rpc, count, seconds / 2)
                sdk_pools.setdefault((count, protocol), []).append(pool["steps_per_s"])
                sdk_pool_steps.setdefault((count, protocol), []).append(pool["steps_per_robot"])

        in_process = _in_process(frame, protocols, max(50, rounds // 10), learner_paths=True)
        reference = in_process["reference"]
        result["learner_paths"] = {
            "protocol": protocols[0], "compiled_agent_us": in_process[protocols[0]]["agent_us"],
            "reference_agent_us": reference["agent_us"],
            "compiled_over_reference": in_process[protocols[0]]["agent_us"] / reference["agent_us"],
            "compiled_over_reference_min": in_process[protocols[0]]["agent_us_min"] / reference["agent_us_min"],
            "steps_learned": {"compiled": in_process[protocols[0]]["steps_learned"],
                              "reference": reference["steps_learned"]}}
        result["protocols"] = {}
        for protocol in protocols:
            trip = _percentiles(latency[protocol])
            trip["over_echo_p50"] = trip["p50_us"] / result["echo_baseline"]["p50_us"]
            blocks = sdk[protocol]
            result["protocols"][str(protocol)] = {
                "messages_per_step": 2 if protocol == 1 else 1,
                "in_process": in_process[protocol],
                "round_trip": trip,
                "throughput": [{"robots": count, "steps_per_s": float(np.mean(rates[(count, protocol)])),
                                "blocks": rates[(count, protocol)], "drops": dropped[(count, protocol)]}
                               for count in robot_counts],
                "sdk": {"p50_us": float(np.mean([b["p50_us"] for b in blocks])),
                        "p99_us": float(np.mean([b["p99_us"] for b in blocks])),
                        "steps_per_s": float(np.mean([b["steps_per_s"] for b in blocks])), "blocks": blocks,
                        "pooled": [{"robots": count, "steps_per_s": float(np.mean(sdk_pools[(count, protocol)])),
                                    "blocks": sdk_pools[(count, protocol)],
                                    "steps_per_robot": sdk_pool_steps[(count, protocol)]} for count in sdk_robots]},
            }
        first = result["protocols"][str(protocols[0])]
        result["round_trip"], result["throughput"] = first["round_trip"], first["throughput"]  # (as before v2)
        if len(protocols) == 2:
            one, two = result["protocols"]["1"], result["protocols"]["2"]
            result["v2_over_v1"] = {
                "round_trip_p50": two["round_trip"]["p50_us"] / one["round_trip"]["p50_us"],
                "round_trip_p99": two["round_trip"]["p99_us"] / one["round_trip"]["p99_us"],
                "sdk_p50": two["sdk"]["p50_us"] / one["sdk"]["p50_us"],
                "in_process_agent": two["in_process"]["agent_us"] / one["in_process"]["agent_us"],
                "in_process_agent_min": two["in_process"]["agent_us_min"] / one["in_process"]["agent_us_min"],
                "in_process_encode": two["in_process"]["encode_us"] / one["in_process"]["encode_us"],
                "in_process_decode": two["in_process"]["decode_us"] / one["in_process"]["decode_us"],
                **{f"steps_per_s_{row1['robots']}": row2["steps_per_s"] / row1["steps_per_s"]
                   for row1, row2 in zip(one["throughput"], two["throughput"])},
            }
    finally:
        session.close()
        for child in (agent, echo):
            child.terminate()
            try:
                child.wait(timeout=20)
            except subprocess.TimeoutExpired:
                child.kill()

    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    table = Table(title=f"enact bench runtime ({result['machine']}; load {result['load_average'][0]:.1f})")
    table.add_column("measure")
    for protocol in protocols:
        table.add_column(f"protocol v{protocol}", justify="right")
    echo_stats = result["echo_baseline"]
    rows = [result["protocols"][str(p)] for p in protocols]
    table.add_row("bare Zenoh echo p50 / p99", *[f"{echo_stats['p50_us']:.0f} / {echo_stats['p99_us']:.0f} µs"] * len(rows))
    table.add_row("messages per step", *[str(r["messages_per_step"]) for r in rows])
    table.add_row("sensor→motor via agent p50 / p99", *[f"{r['round_trip']['p50_us']:.0f} / {r['round_trip']['p99_us']:.0f} µs" for r in rows])
    table.add_row("agent p50 / echo p50", *[f"{r['round_trip']['over_echo_p50']:.2f}×" for r in rows])
    table.add_row("SDK step() p50 / p99 (1 robot)", *[f"{r['sdk']['p50_us']:.0f} / {r['sdk']['p99_us']:.0f} µs" for r in rows])
    table.add_row("in process, µs/step: encode / decode / agent handles, median", *[
        f"{r['in_process']['encode_us']:.0f} / {r['in_process']['decode_us']:.0f} / {r['in_process']['agent_us']:.0f}"
        for r in rows])
    table.add_row("  the same, minimum of 10 blocks", *[
        f"{r['in_process']['encode_us_min']:.0f} / {r['in_process']['decode_us_min']:.0f} / "
        f"{r['in_process']['agent_us_min']:.0f}" for r in rows])
    paths = result["learner_paths"]
    table.add_row(f"  agent handles, docking learner compiled / numpy reference (v{paths['protocol']})",
                  *[f"{paths['compiled_agent_us']:.0f} / {paths['reference_agent_us']:.0f} µs "
                    f"({paths['compiled_over_reference']:.2f})"] * len(rows))
    table.add_row("SDK steps/s (1 robot)", *[f"{r['sdk']['steps_per_s']:,.0f}" for r in rows])
    for i, count in enumerate(sdk_robots):
        table.add_row(f"SDK steps/s, {count} robots pooled (a RobotLink and a thread each)",
                      *[f"{r['sdk']['pooled'][i]['steps_per_s']:,.0f}" for r in rows])
    for i, count in enumerate(robot_counts):
        table.add_row(f"steps/s, {count} robots", *[f"{r['throughput'][i]['steps_per_s']:,.0f}" for r in rows])
    console.print(table)
    if "v2_over_v1" in result:
        console.print("v2 / v1: " + ", ".join(f"{k} {v:.2f}" for k, v in result["v2_over_v1"].items()))
    console.print(f"written to {out}")
    return result


if __name__ == "__main__":
    echo_main(sys.argv[1])
