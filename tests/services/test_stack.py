"""The embedded stack end to end: simulator, agent and control plane over real Zenoh sessions."""

from __future__ import annotations

import re

import numpy as np
import pytest
import httpx
from safetensors.numpy import load_file

from services.bus import free_tcp_port
from services.settings import Settings
from services.stack import Stack
from tests.conftest import wait_until


def create_docking(client, robot="nao-t", **extra):
    response = client.post("/tasks", json={"kind": "docking", "robot_id": robot, "params": {"scenario": "simple"}, **extra})
    assert response.status_code == 201, response.text
    return response.json()


def task_state(client, task_id):
    response = client.get(f"/tasks/{task_id}")
    assert response.status_code == 200, response.text
    return response.json()


def test_docking_task_lifecycle_over_http(client, stack):
    task = create_docking(client)
    assert task["simulated_by"] == stack.settings.sim_id and task["state"] == "learning"
    tid = task["id"]

    wait_until(lambda: task_state(client, tid)["steps"] >= 30, what="steps to rise")
    assert [t["id"] for t in client.get("/tasks").json()] == [tid]
    robots = client.get("/robots").json()
    assert robots == [{"robot_id": "nao-t", "simulated": True, "world": robots[0]["world"], "task_id": tid}]

    stopped = client.post(f"/tasks/{tid}/stop").json()
    assert stopped["state"] == "stopped"
    first = client.post(f"/tasks/{tid}/checkpoints")
    assert first.status_code == 201, first.text
    steps_then = first.json()["step"]
    wait_until(lambda: task_state(client, tid)["steps"] >= steps_then + 10, what="acting while stopped")
    second = client.post(f"/tasks/{tid}/checkpoints").json()
    weights = [load_file(stack.settings.checkpoint_dir / f"{c['id']}.safetensors") for c in (first.json(), second)]
    for key in ("W", "Q"):
        np.testing.assert_array_equal(weights[0][key], weights[1][key], err_msg="learning off froze nothing")

    listed = [c["id"] for c in client.get("/checkpoints").json()]
    assert first.json()["id"] in listed and second["id"] in listed

    resumed = client.post(f"/tasks/{tid}/resume").json()
    assert resumed["state"] == "learning"
    restored = client.post(f"/tasks/{tid}/restore", json={"checkpoint_id": first.json()["id"]})
    assert restored.status_code == 200, restored.text
    assert restored.json()["restored_from"] == first.json()["id"]
    steps_before = restored.json()["steps"]
    wait_until(lambda: task_state(client, tid)["steps"] >= steps_before + 10, what="learning after restore")

    metrics = client.get("/metrics").text
    assert re.search(rf'^enact_task_steps_total{{[^}}]*task="{tid}"[^}}]*}} \d+$', metrics, re.M)
    assert "enact_http_requests_total" in metrics
    # every answered step is in the latency histogram: every learned step but an episode's last was answered
    # (all three counts from one /metrics answer, one snapshot of the task: it keeps learning meanwhile)
    def counted(name: str) -> int:
        return int(re.search(rf'^{name}{{[^}}]*task="{tid}"[^}}]*}} (\d+)(\.0)?$', metrics, re.M).group(1))

    answered = counted("enact_task_step_latency_seconds_count")
    steps, episodes = counted("enact_task_steps_total"), counted("enact_task_episodes_total")
    assert steps > 0 and answered >= steps - episodes, (answered, steps, episodes)
    assert task_state(client, tid)["step_latency"]["count"] >= answered
    health = client.get("/healthz").json()
    assert health["status"] == "ok" and health["agents"] == ["agent-1"] and health["sims"] == ["sim-1"]

    deleted = client.delete(f"/tasks/{tid}")
    assert deleted.status_code == 200
    wait_until(lambda: client.get("/robots").json() == [], what="robot despawned")


def test_robot_that_vanishes_truncates_the_episode_and_the_task_goes_on(client, stack):
    task = create_docking(client, robot="nao-v")
    tid = task["id"]
    wait_until(lambda: task_state(client, tid)["steps"] >= 5, what="first steps")
    # take the robot away mid-episode (its liveliness token goes with it) ...
    stack.sim.call("robots.despawn", {"robot_id": "nao-v"})
    state = wait_until(lambda: (s := task_state(client, tid))["lost_episodes"] == 1 and s, what="episode truncated")
    assert state["robot_alive"] is False and state["truncated_episodes"] >= 1
    # ... and bring it back: the same task keeps learning
    stack.sim.call("robots.spawn", {"robot_id": "nao-v", "kind": "docking", "settings": task["settings"]})
    wait_until(lambda: task_state(client, tid)["steps"] >= state["steps"] + 10, what="steps after return")


def test_a_blue_landmark_warns_in_get_tasks_unless_target_color_is_blue(client, stack):
    """The simulated robot's landmark is blue: with the default (red) target_color every episode's
    input is all zero, GET /tasks/{id} counts them and warns once; with a blue target_color, none."""
    blue = {"scenario": "simple", "landmark_color": [0.04, 0.04, 0.9], "max_steps": 3}
    ids = {}
    for robot, params in (("nao-blind", blue), ("nao-blue", {**blue, "target_color": {"hue_min": 228, "hue_max": 252}})):
        response = client.post("/tasks", json={"kind": "docking", "robot_id": robot, "params": params})
        assert response.status_code == 201, response.text
        ids[robot] = response.json()["id"]
    blind = wait_until(lambda: (s := task_state(client, ids["nao-blind"]))["episodes"] >= 3 and s, what="episodes")
    assert blind["zero_input_episodes"] == blind["episodes"]  # one snapshot: every episode was blind
    assert len(blind["warnings"]) == 1 and "is the landmark's colour in target_color?" in blind["warnings"][0]
    assert blind["settings"]["target_color"]["hue_min"] == 348.0
    seeing = wait_until(lambda: (s := task_state(client, ids["nao-blue"]))["episodes"] >= 3 and s, what="episodes")
    assert (seeing["zero_input_episodes"], seeing["warnings"]) == (0, [])
    assert seeing["settings"]["target_color"]["hue_min"] == 228.0


def test_realtime_mode_steps_at_the_control_rate(client, stack):
    import time

    stack.settings.control_hz = 10.0
    task = create_docking(client, robot="nao-rt", mode="realtime")
    wait_until(lambda: task_state(client, task["id"])["steps"] >= 5, what="real-time steps")
    world = lambda: stack.sim.call("robots.list", {})[0]  # noqa: E731
    assert world()["mode"] == "realtime"
    start_steps, started = world()["steps"], time.monotonic()
    time.sleep(3.0)
    rate = (world()["steps"] - start_steps) / (time.monotonic() - started)
    assert 6.0 <= rate <= 11.0  # the set 10 Hz, never faster; a lockstep world here runs at hundreds


@pytest.fixture(scope="module")
def one_stack_client(tmp_path_factory):
    """One stack for the requests refused before any task is made (each case its own stack took ~2 s)."""
    settings = Settings(api_port=free_tcp_port(), checkpoint_dir=tmp_path_factory.mktemp("checkpoints"),
                        rpc_timeout_s=3.0, zenoh_connect=[], zenoh_listen=[])
    running = Stack(settings).start()
    try:
        with httpx.Client(base_url=running.base_url, timeout=30, headers={"X-Enact": "1"}) as http:
            yield http
            assert http.get("/tasks").json() == []  # nothing was made by a refused request
    finally:
        running.close(checkpoint=False)


@pytest.mark.parametrize(
    "body, status, words",
    [
        ({"kind": "juggling", "robot_id": "r"}, 422, "kind"),
        ({"kind": "docking", "robot_id": "a/b"}, 422, "robot_id"),
        ({"kind": "docking", "robot_id": "r", "params": {"scenario": "moon"}}, 422, "scenario"),
        ({"kind": "docking", "robot_id": "r", "params": {"speed": 3}}, 422, "extra_forbidden"),
        ({"kind": "docking", "robot_id": "r", "params": {"lr_q": True}}, 422, "lr_q"),
        ({"kind": "docking", "robot_id": "r", "preset": "fastest"}, 422, "preset"),
        ({"kind": "reaching", "robot_id": "r", "params": {"lr_q": 0.1}}, 422, "lr_q"),
        ({"kind": "docking", "robot_id": "r", "seed": -1}, 422, "seed"),
        ({"kind": "docking", "robot_id": "r", "bogus": 1}, 422, "bogus"),
        ({"kind": "docking", "robot_id": "r", "checkpoint_id": "nope"}, 404, "nope"),
    ],
)
def test_invalid_task_requests_are_4xx_with_a_reason(one_stack_client, body, status, words):
    response = one_stack_client.post("/tasks", json=body)
    assert response.status_code == status, response.text
    assert words in response.text


def test_other_invalid_requests(client):
    assert client.post("/tasks", content=b"{broken", headers={"content-type": "application/json"}).status_code == 422
    assert client.get("/tasks/none-such").status_code == 404
    assert client.post("/tasks/none-such/stop").status_code == 404
    assert client.post("/tasks/none-such/restore", json={"checkpoint_id": "x"}).status_code == 404
    task = create_docking(client, robot="nao-x")
    assert client.post("/tasks", json={"kind": "docking", "robot_id": "nao-x"}).status_code == 409
    bad = client.post(f"/tasks/{task['id']}/restore", json={"checkpoint_id": "../../etc"})
    assert bad.status_code == 422
    missing = client.post(f"/tasks/{task['id']}/restore", json={"checkpoint_id": "missing-1"})
    assert missing.status_code == 404 and "missing-1" in missing.text
    assert client.post(f"/tasks/{task['id']}/restore", json={}).status_code == 422
    metrics = client.get("/metrics").text
    assert 'status="404"' in metrics and 'status="422"' in metrics


def test_a_bad_param_is_a_422_that_names_its_path_and_range(client):
    response = client.post("/tasks", json={"kind": "docking", "robot_id": "r", "params": {"lr_final": 1.5}})
    assert response.status_code == 422
    (error,) = response.json()["errors"]
    assert error["loc"] == ["body", "docking", "params", "lr_final"] and "1" in error["msg"]


def test_a_cross_field_error_found_by_the_agent_is_a_422_with_the_field_too(client, stack):
    # the overrides pass the API's check field by field; the merged settings fail on the agent
    response = client.post("/tasks", json={"kind": "categorization", "robot_id": "r3",
                                           "params": {"model": "quick", "distance": "imagery"}})
    assert response.status_code == 422 and "quick" in response.text


def test_post_tasks_picks_the_preset_and_reports_both_success_rates(client):
    task = create_docking(client, robot="nao-p", preset="thesis")
    assert (task["preset"], task["preset_entry"]) == ("thesis", "simple")
    assert task["settings"]["beta_a_train"] == 2.0 and task["greedy_success_rate"] is None
    default = client.post("/tasks", json={"kind": "docking", "robot_id": "nao-q", "params": {"scenario": "complex"}})
    assert default.status_code == 201, default.text
    body = default.json()
    assert (body["preset"], body["preset_entry"]) == ("enact", "complex") and body["settings"]["n_features"] == 36
    assert {"training_success_rate", "greedy_success_rate", "greedy_window", "warming_up"} <= set(body)
    presets = client.get("/presets").json()
    assert {(p["kind"], p["preset"], p["entry"]) for p in presets} >= {
        ("docking", "enact", "complex"), ("docking", "thesis", "simple"), ("reaching", "enact", "default"),
        ("categorization", "thesis", "default")}
    assert all(p["figure"] and p["command"] for p in presets)


def test_classify_validates_its_body(client):
    for body in ({}, {"series": [[0.0] * 14]}, {"series": [[0.0] * 13, [0.0] * 14]},
                 {"series": [[0.0] * 14, [0.0] * 14], "robot_id": "r"}):
        response = client.post("/classify", json=body)
        assert response.status_code == 422, (body, response.text)
    nan = b'{"series": [[NaN, 0,0,0,0,0,0,0,0,0,0,0,0,0], [0,0,0,0,0,0,0,0,0,0,0,0,0,0]]}'
    response = client.post("/classify", content=nan, headers={"content-type": "application/json"})
    assert response.status_code == 422


def test_autosave_writes_and_prunes_checkpoints(client, stack):
    stack.settings.autosave_seconds = 0.3
    stack.settings.keep_autosaves = 2
    create_docking(client, robot="nao-a")
    autosaves = lambda: [c for c in client.get("/checkpoints").json() if c["reason"] == "autosave"]  # noqa: E731
    wait_until(lambda: len(autosaves()) >= 2, what="autosaves")
    first = autosaves()[0]["id"]
    wait_until(lambda: first not in [c["id"] for c in autosaves()], what="the oldest autosave pruned")
    assert len(autosaves()) <= 2


def test_openapi_documents_every_route(client):
    spec = client.get("/openapi.json").json()
    for path in ("/tasks", "/tasks/{task_id}", "/tasks/{task_id}/stop", "/tasks/{task_id}/resume",
                 "/tasks/{task_id}/checkpoints", "/tasks/{task_id}/restore", "/tasks/{task_id}/episodes",
                 "/tasks/{task_id}/view", "/checkpoints", "/classify", "/presets", "/robots", "/healthz", "/metrics"):
        assert path in spec["paths"], path
    assert client.get("/docs").status_code == 200
    # POST /tasks: one body per kind, told apart by `kind`, every param with its range and description
    body = spec["paths"]["/tasks"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert set(body["discriminator"]["mapping"]) == {"docking", "reaching", "categorization", "gaze"}
    params = spec["components"]["schemas"]["DockingSettingsParams"]["properties"]
    lr_final = next(option for option in params["lr_final"]["anyOf"] if option.get("type") == "number")
    assert (lr_final["minimum"], lr_final["maximum"]) == (0, 1) and "fraction" in params["lr_final"]["description"]


def test_a_task_whose_learner_takes_longer_than_the_rpc_timeout_is_still_created(tmp_path, monkeypatch):
    """Building a learner may outlast rpc_timeout_s (a quick categorization classifier trains at
    creation); the request must not fail with 503 for a task the agent then creates."""
    import time

    import httpx

    from services.settings import Settings
    from services.stack import Stack
    from services.tasks import docking

    real_make_agent = docking.make_agent

    def slow_make_agent(settings, seed):
        time.sleep(0.6)  # longer than the 0.2 s RPC timeout below
        return real_make_agent(settings, seed)

    import dataclasses

    monkeypatch.setattr(docking, "KIND", dataclasses.replace(docking.KIND, make_agent=slow_make_agent))
    settings = Settings(api_port=free_tcp_port(), checkpoint_dir=tmp_path / "checkpoints", rpc_timeout_s=0.2,
                        zenoh_connect=[], zenoh_listen=[])
    stack = Stack(settings).start()
    try:
        with httpx.Client(base_url=stack.base_url, timeout=30) as http:
            response = http.post("/tasks", json={"kind": "docking", "robot_id": "slow-1", "params": {}})
            assert response.status_code == 201, response.text
            listed = http.get("/tasks").json()
            assert [t["id"] for t in listed] == [response.json()["id"]]  # exactly one, not an orphan
    finally:
        stack.close(checkpoint=False)
