"""Malformed messages from a robot never reach the learner, never crash the agent, and are counted."""

from __future__ import annotations

import json
import logging
import queue

import numpy as np
import pytest
import zenoh

from clients import wire
from services.bus import zenoh_config
from tests.conftest import wait_until

ROBOT = "ext-1"


@pytest.fixture
def robot(stack, client):
    """An external robot on its own Zenoh session, with a docking task bound to it."""
    session = zenoh.open(zenoh_config("peer", [], [stack.endpoints["agent"], stack.endpoints["api"]]))
    token = session.liveliness().declare_token(wire.robot_token_key(ROBOT))
    motor: queue.SimpleQueue = queue.SimpleQueue()
    sub = session.declare_subscriber(wire.motor_key(ROBOT), lambda s: motor.put(s.payload.to_bytes()))
    wait_until(lambda: ROBOT in [r["robot_id"] for r in client.get("/robots").json()], what="robot visible")
    response = client.post("/tasks", json={"kind": "docking", "robot_id": ROBOT})
    assert response.status_code == 201 and response.json()["simulated_by"] is None, response.text
    yield session, motor, response.json()["id"]
    sub.undeclare()
    token.undeclare()
    session.close()


def frame(header: dict, body: bytes = b"") -> bytes:
    return json.dumps(header).encode() + (b"\n" + body if body else b"")


# Zenoh's default for put is to drop under congestion: behind the 5 MiB message the transport
# could drop the next ones, and the test would read that as the agent losing them.
BLOCK = zenoh.CongestionControl.BLOCK
# Every message on a key needs a larger seq than the last one accepted there, or it is dropped as
# stale_seq: the first good step counts from 1, the junk from 1,000, the good step after it from 100,000.
SEQ, LATE = wire.Sequencer(1000), wire.Sequencer(100_000)
EARLY = wire.Sequencer()


def good_step(session, episode, step, kind="episode_start", reward=0.0, done=False, seq=EARLY):
    event = wire.Event(ROBOT, kind, episode, step, reward, done, False, {"success": done})
    session.put(wire.events_key(ROBOT), wire.encode_event(event, seq=seq()), congestion_control=BLOCK)
    frame_ = np.full((120, 160, 3), 40, np.uint8)
    session.put(wire.sensor_key(ROBOT, "camera"),
                wire.encode_sensor(ROBOT, "camera", frame_, seq=seq(), episode=episode, step=step),
                congestion_control=BLOCK)


def camera(**overrides):
    header = {"schema": 1, "seq": SEQ(), "stamp": 1.0, "robot": ROBOT, "stream": "camera", "episode": 0, "step": 1,
              "dtype": "uint8", "shape": [120, 160, 3], "encoding": "raw"}
    header.update(overrides)
    return header


GOOD_BODY = bytes(120 * 160 * 3)
BAD_MESSAGES = {
    "bad_json": (wire.sensor_key(ROBOT, "camera"), b"\x00\xffnot json"),
    "bad_version": (wire.sensor_key(ROBOT, "camera"), frame(camera(schema=99), GOOD_BODY)),
    "bad_header": (wire.events_key(ROBOT), frame({"schema": 1, "seq": 1, "stamp": 0, "robot": ROBOT, "type": "boom",
                                                  "episode": 0, "step": 1})),
    "bad_shape": (wire.sensor_key(ROBOT, "camera"), frame(camera(shape=[10, 10]), bytes(100))),
    "bad_dtype": (wire.sensor_key(ROBOT, "camera"), frame(camera(dtype="float32", shape=[2, 2, 3]),
                                                         np.zeros((2, 2, 3), np.float32).tobytes())),
    "non_finite": (wire.sensor_key(ROBOT, "camera"), frame(camera(dtype="float32", shape=[1, 1, 3]),
                                                          np.array([np.nan, 0, 0], np.float32).tobytes())),
    "oversized": (wire.sensor_key(ROBOT, "camera"), frame(camera(), bytes(5 * 1024 * 1024))),
    "unknown_stream": (wire.sensor_key(ROBOT, "sonar"), frame(camera(stream="sonar", shape=[1, 1, 3]), bytes(3))),
    "unknown_robot": (wire.sensor_key("ghost", "camera"), frame(camera(robot="ghost"), GOOD_BODY)),
    "bad_encoding": (wire.sensor_key(ROBOT, "camera"), frame(camera(encoding="png"), b"garbage")),
    "bad_robot_id": (wire.sensor_key("x" * 65, "camera"), frame(camera(robot="x" * 65), GOOD_BODY)),
    "bad_reward": (wire.events_key(ROBOT), b'{"schema":1,"seq":900,"stamp":0,"robot":"ext-1","type":"step",'
                                           b'"episode":0,"step":1,"reward":1e999}'),
    "stale_seq": (wire.events_key(ROBOT), frame({"schema": 1, "seq": 1, "stamp": 0, "robot": ROBOT, "type": "step",
                                                 "episode": 0, "step": 1, "reward": 0.0})),
    "decode_error": (wire.sensor_key(ROBOT, "camera"), frame(camera(stamp=10 ** 400), GOOD_BODY)),
}
# more junk of the same reasons, each of which once escaped the counters or landed elsewhere
MORE_JUNK = [
    ("bad_json", wire.events_key(ROBOT), b'{"schema":1,"info":' + b"[" * 100_000 + b"]" * 100_000 + b"}"),
    ("bad_encoding", wire.sensor_key(ROBOT, "camera"), frame(camera(encoding="png"))),  # png without a body
    ("bad_header", wire.events_key(ROBOT), frame({"schema": 1, "seq": 901, "stamp": 0, "robot": ROBOT,
                                                  "type": "step", "episode": 0, "step": 1})),  # no reward
    ("bad_header", wire.events_key(ROBOT), frame({"schema": 1, "seq": 902, "stamp": 0, "robot": ROBOT,
                                                  "type": "episode_start", "episode": 0, "step": 3})),
]


def test_every_bad_message_is_dropped_counted_and_harmless(stack, client, robot, caplog):
    session, motor, task_id = robot
    caplog.set_level(logging.WARNING)
    good_step(session, 0, 0)
    first = wire.decode_motor(motor.get(timeout=10), robot=ROBOT, max_bytes=1 << 20)
    assert (first.episode, first.step) == (0, 0) and 0 <= first.body["action"] < 4

    for reason, (key, payload) in BAD_MESSAGES.items():
        session.put(key, payload, congestion_control=BLOCK)
    for reason, key, payload in MORE_JUNK:
        session.put(key, payload, congestion_control=BLOCK)
    # the last message is good again: the agent is alive and answers it
    good_step(session, 0, 1, kind="step", seq=LATE)
    answer = wire.decode_motor(motor.get(timeout=10), robot=ROBOT, max_bytes=1 << 20)
    assert (answer.episode, answer.step) == (0, 1)

    state = client.get(f"/tasks/{task_id}").json()
    expected = set(BAD_MESSAGES) - {"unknown_robot", "bad_robot_id"}  # those are counted for other labels
    assert set(state["dropped"]) == expected, state["dropped"]
    extra = {reason: sum(1 for r, _, _ in MORE_JUNK if r == reason) for reason, _, _ in MORE_JUNK}
    for reason in expected:
        assert state["dropped"][reason] == 1 + extra.get(reason, 0), (reason, state["dropped"])
    assert state["steps"] == 1, "no bad message counted as a learning step"
    tracebacks = [r.getMessage() for r in caplog.records if r.exc_info]
    assert not tracebacks, f"junk must be counted, not logged with a traceback: {tracebacks}"
    drop_lines = [r.getMessage() for r in caplog.records if "dropped a message" in r.getMessage()]
    for reason in BAD_MESSAGES:  # MORE_JUNK repeats reasons of the same robot: still one line each
        assert sum(f": {reason} (" in line for line in drop_lines) == 1, (reason, drop_lines)
    metrics = client.get("/metrics").text
    for reason in BAD_MESSAGES:
        assert f'reason="{reason}"' in metrics, reason
    assert 'reason="bad_robot_id",robot="_invalid"' in metrics


def test_a_bad_motor_command_is_counted_by_the_simulator(stack, client):
    response = client.post("/tasks", json={"kind": "docking", "robot_id": "nao-m"})
    assert response.status_code == 201
    session = zenoh.open(zenoh_config("peer", [], [stack.endpoints["sim"]]))
    try:
        session.put(wire.motor_key("nao-m"), wire.encode_motor("nao-m", seq=1, episode=0, step=0, task="x",
                                                               body={"action": 17}))
        session.put(wire.motor_key("nao-m"), b"][")
        wait_until(lambda: {d["reason"] for d in stack.sim.call("status", {})["drops"]} >= {"bad_command", "bad_json"},
                   what="sim drop counts")
    finally:
        session.close()
    assert 'service="sim"' in client.get("/metrics").text
