"""One camera frame, from the robot's publish to the motor command it gets back, passes through at most
six of our files (issue 12): the callback's hand-off, the agent service, the wire format, the task's
step assembly, the preprocessing and the docking network."""

from __future__ import annotations

import queue
import sys
from pathlib import Path

import numpy as np
import zenoh

from clients import wire
from services.bus import zenoh_config
from tests.conftest import wait_until

ROOT = Path(__file__).resolve().parents[2]


def test_a_camera_frame_passes_through_at_most_six_of_our_files(client, stack):
    session = zenoh.open(zenoh_config("peer", [], [stack.endpoints["agent"], stack.endpoints["api"]]))
    replies: queue.SimpleQueue = queue.SimpleQueue()
    token = session.liveliness().declare_token(wire.robot_token_key("frame-1"))
    motor = session.declare_subscriber(wire.motor_key("frame-1"), lambda s: replies.put(s.payload.to_bytes()))
    frame = np.zeros((120, 160, 3), np.uint8)
    frame[55:75, 70:90] = (230, 10, 10)

    def step(k: int) -> None:
        kind = "episode_start" if k == 0 else "step"
        session.put(wire.events_key("frame-1"), wire.encode_event(wire.Event("frame-1", kind, 0, k), seq=2 * k + 1))
        session.put(wire.sensor_key("frame-1", "camera"),
                    wire.encode_sensor("frame-1", "camera", frame, seq=2 * k + 2, episode=0, step=k))
        command = wire.decode_motor(replies.get(timeout=10), robot="frame-1", max_bytes=1 << 20)
        assert (command.episode, command.step) == (0, k)

    files: set[str] = set()

    def record(frame_, event, _arg):
        if event == "call":
            path = frame_.f_code.co_filename
            if path.startswith(str(ROOT)) and "/.venv/" not in path and "/tests/" not in path:  # not the harness
                files.add(str(Path(path).relative_to(ROOT)))

    try:
        wait_until(lambda: "frame-1" in [r["robot_id"] for r in client.get("/robots").json()], what="robot alive")
        task = client.post("/tasks", json={"kind": "docking", "robot_id": "frame-1", "preset": "enact"}).json()
        assert task["simulated_by"] is None and task["settings"]["mirror"]  # the preset's learner, mirror included
        step(0)
        stack.agent.inbox.run_on_worker(lambda: sys.setprofile(record), 5, "profile on")
        step(1)
        stack.agent.inbox.run_on_worker(lambda: sys.setprofile(None), 5, "profile off")
    finally:
        token.undeclare()
        motor.undeclare()
        session.close()
    files.add("services/bus.py")  # the Zenoh callback that queues the sample runs on Zenoh's thread
    assert "sim/preprocess.py" in files and "agent/docking.py" in files  # the frame was preprocessed and learned
    assert files == {"services/bus.py", "services/agent_service.py", "clients/wire.py",
                     "services/tasks/agent_runtime.py", "sim/preprocess.py", "agent/docking.py"}
