"""The agent's step assembly: joins, duplicates, reordering, episode kinds and their bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import BaseModel

from clients.wire import Contract, Event, MotorSpec, Rejected, SensorSample, StreamSpec
from services.tasks.agent_runtime import Task
from services.tasks.kind import AgentSide, TaskKind


class RecordingLearner:
    """Counts calls; acts 1 always."""

    def __init__(self) -> None:
        self.learning = True
        self.calls: list[tuple] = []

    def begin_episode(self, obs):
        self.calls.append(("begin", float(obs[0])))
        return 1

    def step(self, reward, obs, terminated, truncated):
        self.calls.append(("step", reward, float(obs[0]), terminated, truncated))
        return None if terminated or truncated else 1

    def abort_episode(self):
        self.calls.append(("abort",))

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass

    def hyperparameters(self):
        return {}


class ToySettings(BaseModel):
    eval_episodes: int = 2
    train_episodes: int | None = None


CONTRACT = Contract("test", (StreamSpec("a", (1,), ("float32",)), StreamSpec("b", (1,), ("float32",))),
                    MotorSpec(2), reward=(-1.0, 1.0))
KIND = TaskKind(name="test", contract=CONTRACT, settings=ToySettings, make_agent=None, make_robot=None)


def add(samples):
    return samples["a"] + samples["b"]


def make_task(observation=add, **settings) -> Task:
    return Task("t", KIND, "r", ToySettings(**settings), 0, AgentSide(RecordingLearner(), observation, CONTRACT.motor))


def play(task: Task, episode: int, success: bool, evaluation: bool = False) -> None:
    """One two-step episode: start, then a terminal step."""
    for part in (event("episode_start", episode, 0, evaluation=evaluation), sample("a", episode, 0),
                 sample("b", episode, 0), event("step", episode, 1, reward=float(success), terminated=True,
                                                success=success), sample("a", episode, 1), sample("b", episode, 1)):
        task.offer_sensor(part) if isinstance(part, SensorSample) else task.offer_event(part)


def sample(stream, episode, step, value=1.0):
    return SensorSample("r", stream, episode, step, np.array([value], np.float32))


def event(kind, episode, step, reward=0.0, terminated=False, truncated=False, success=False, evaluation=False):
    return Event("r", kind, episode, step, reward, terminated, truncated, {"success": success}, evaluation=evaluation)


def test_a_step_completes_only_with_its_event_and_all_streams_in_any_order():
    task = make_task()
    assert task.offer_sensor(sample("b", 0, 0, 2.0)) is None
    assert task.offer_event(event("episode_start", 0, 0)) is None
    motor = task.offer_sensor(sample("a", 0, 0, 1.0))
    assert motor == {"episode": 0, "step": 0, "body": {"action": 1}}
    assert task.learner.calls == [("begin", 3.0)]


def test_a_repeated_step_gets_the_same_answer_and_is_not_learned_twice():
    task = make_task()
    task.offer_event(event("episode_start", 0, 0))
    task.offer_sensor(sample("a", 0, 0))
    first = task.offer_sensor(sample("b", 0, 0))
    again = task.offer_event(event("episode_start", 0, 0))
    assert again == first and len(task.learner.calls) == 1


def test_stale_parts_are_ignored_and_terminal_steps_are_booked():
    task = make_task()
    for part in (event("episode_start", 0, 0), sample("a", 0, 0), sample("b", 0, 0)):
        task.offer_sensor(part) if isinstance(part, SensorSample) else task.offer_event(part)
    task.offer_event(event("step", 0, 1, reward=1.0, terminated=True, success=True))
    task.offer_sensor(sample("a", 0, 1))
    assert task.offer_sensor(sample("b", 0, 1)) is None  # episode over: no command
    assert task.offer_sensor(sample("a", 0, 0)) is None  # late part of a passed step
    assert (task.counts["steps"], task.counts["episodes"], task.counts["successes"]) == (1, 1, 1)
    assert task.metrics()["training_success_rate"] == 1.0 and task.metrics()["greedy_success_rate"] is None


def test_a_new_episode_before_the_old_one_ended_truncates_it():
    task = make_task()
    for part in (event("episode_start", 0, 0), sample("a", 0, 0), sample("b", 0, 0)):
        task.offer_sensor(part) if isinstance(part, SensorSample) else task.offer_event(part)
    for part in (event("episode_start", 1, 0), sample("a", 1, 0), sample("b", 1, 0)):
        task.offer_sensor(part) if isinstance(part, SensorSample) else task.offer_event(part)
    assert [c[0] for c in task.learner.calls] == ["begin", "abort", "begin"]
    assert task.counts["truncated_episodes"] == 1 and task.counts["episodes"] == 1


def test_losing_the_robot_truncates_and_a_later_episode_starts_cleanly():
    task = make_task()
    for part in (event("episode_start", 4, 0), sample("a", 4, 0), sample("b", 4, 0)):
        task.offer_sensor(part) if isinstance(part, SensorSample) else task.offer_event(part)
    task.robot_lost()
    assert task.counts["lost_episodes"] == 1 and not task.episode_open
    # a restarted simulator may count episodes from 0 again
    for part in (event("episode_start", 0, 0), sample("a", 0, 0)):
        task.offer_sensor(part) if isinstance(part, SensorSample) else task.offer_event(part)
    assert task.offer_sensor(sample("b", 0, 0)) is not None


def test_pending_partial_steps_are_bounded():
    task = make_task()
    for step in range(100):
        task.offer_sensor(sample("a", 0, step))
    assert len(task._pending) <= 9


def test_drop_counter_caps_robot_labels():
    from services.bus import DropCounter

    counter = DropCounter("test")
    for i in range(DropCounter.MAX_ROBOT_LABELS + 50):
        counter.drop("unknown_robot", f"ghost-{i}", "x")
    robots = {row["robot"] for row in counter.as_list()}
    assert len(robots) == DropCounter.MAX_ROBOT_LABELS + 1 and "_other" in robots
    assert sum(row["count"] for row in counter.as_list()) == DropCounter.MAX_ROBOT_LABELS + 50


def test_a_step_whose_values_are_refused_is_not_taken_and_can_be_resent():
    def picky(samples):
        if samples["a"][0] < 0:
            raise ValueError("negative")
        return samples["a"] + samples["b"]

    task = make_task(observation=picky)
    task.offer_event(event("episode_start", 0, 0))
    task.offer_sensor(sample("b", 0, 0))
    with pytest.raises(ValueError):
        task.offer_sensor(sample("a", 0, 0, -1.0))
    assert task.learner.calls == [] and task._last_key is None
    task.offer_event(event("episode_start", 0, 0))
    task.offer_sensor(sample("b", 0, 0))
    assert task.offer_sensor(sample("a", 0, 0, 1.0)) is not None


def test_a_restarted_robot_counting_from_zero_is_followed():
    task = make_task()
    for episode in (7, 8):
        for part in (event("episode_start", episode, 0), sample("a", episode, 0), sample("b", episode, 0)):
            task.offer_sensor(part) if isinstance(part, SensorSample) else task.offer_event(part)
    # late messages of the old life arrive after the robot was lost, then it restarts at episode 0
    task.robot_lost()
    task.offer_event(event("episode_start", 9, 0))
    task.offer_sensor(sample("a", 9, 0))
    task.offer_sensor(sample("b", 9, 0))
    task.offer_event(event("episode_start", 0, 0))
    task.offer_sensor(sample("a", 0, 0))
    assert task.offer_sensor(sample("b", 0, 0)) == {"episode": 0, "step": 0, "body": {"action": 1}}


def test_evaluation_episodes_learn_nothing_and_make_the_greedy_rate_apart_from_the_training_rate():
    task = make_task()
    learning_seen = []
    original = task.learner.begin_episode

    def spy(obs):
        learning_seen.append(task.learner.learning)
        return original(obs)

    task.learner.begin_episode = spy
    play(task, 0, success=False)
    play(task, 1, success=True, evaluation=True)
    play(task, 2, success=True, evaluation=True)
    play(task, 3, success=False, evaluation=True)
    assert learning_seen == [True, False, False, False]
    assert task.learner.learning  # back on after the evaluation episode
    m = task.metrics()
    assert (m["training_episodes"], m["evaluation_episodes"], m["evaluation_successes"]) == (1, 3, 2)
    assert m["training_success_rate"] == 0.0
    assert m["greedy_success_rate"] == 0.5 and m["greedy_window"] == 2  # the last eval_episodes = 2
    assert [e["kind"] for e in task.episodes()] == ["training", "evaluation", "evaluation", "evaluation"]
    assert task.episodes(start=3) == [task.episodes()[3]]


def test_with_learning_off_every_episode_is_an_evaluation_episode():
    task = make_task()
    task.set_learning(False)
    play(task, 0, success=True)
    assert task.counts["evaluation_episodes"] == 1 and task.counts["training_episodes"] == 0
    assert task.metrics()["greedy_success_rate"] == 1.0 and not task.learner.learning


def test_train_episodes_turns_learning_off_after_that_many_training_episodes():
    task = make_task(train_episodes=2)
    play(task, 0, success=True, evaluation=True)  # evaluation episodes do not count
    play(task, 1, success=True)
    assert task.learning_on and not task.trained
    play(task, 2, success=False)
    assert not task.learning_on and task.trained and not task.learner.learning
    play(task, 3, success=True)
    assert task.counts["training_episodes"] == 2 and task.counts["evaluation_episodes"] == 2


def test_a_reward_outside_the_kinds_range_is_rejected_before_it_reaches_the_learner():
    task = make_task()
    task.offer_event(event("episode_start", 0, 0))
    task.offer_sensor(sample("a", 0, 0))
    task.offer_sensor(sample("b", 0, 0))
    with pytest.raises(Rejected) as info:
        task.offer_event(event("step", 0, 1, reward=1e300, terminated=True))
    assert info.value.reason == "bad_reward" and len(task.learner.calls) == 1


def test_restoring_with_counters_carries_every_count_on():
    task = make_task()
    play(task, 0, success=True)
    record = {"id": "ck-1", "metrics": {**task.counts}}
    fresh = make_task()
    fresh.restored_from(record, counters=True)
    assert fresh.counts == task.counts and fresh.restored == "ck-1"
    other = make_task()
    other.restored_from(record)
    assert other.counts["episodes"] == 0


def feed(task: Task, *parts) -> list:
    return [task.offer_sensor(p) if isinstance(p, SensorSample) else task.offer_event(p) for p in parts]


def test_a_terminal_step_without_samples_is_learned_from_its_event_alone():
    task = make_task()
    feed(task, event("episode_start", 0, 0), sample("a", 0, 0, 1.0), sample("b", 0, 0, 2.0))
    # the robot sends the terminal step's event and no camera: its episode_end says none will come
    feed(task, event("step", 0, 1, reward=-1.0, terminated=True), event("episode_end", 0, 1, reward=-1.0,
                                                                         terminated=True))
    assert task.learner.calls[-1] == ("step", -1.0, 3.0, True, False)  # the last observation stands in
    assert (task.counts["steps"], task.counts["failed_episodes"], task.counts["truncated_episodes"]) == (1, 1, 0)
    # and the same when the next episode_start is what shows it
    feed(task, event("step", 1, 0), event("episode_start", 1, 0), sample("a", 1, 0), sample("b", 1, 0))
    feed(task, event("step", 1, 1, reward=1.0, terminated=True, success=True), event("episode_start", 2, 0))
    assert task.counts["successes"] == 1 and task.counts["steps"] == 2
    late = feed(task, sample("a", 1, 1), sample("b", 1, 1))  # its samples after all: not learned twice
    assert late == [None, None] and task.counts["steps"] == 2


def test_successful_failed_and_truncated_endings_are_counted_apart():
    task = make_task()
    play(task, 0, success=True)
    play(task, 1, success=False)  # terminated without success
    feed(task, event("episode_start", 2, 0), sample("a", 2, 0), sample("b", 2, 0),
         event("step", 2, 1, truncated=True), sample("a", 2, 1), sample("b", 2, 1))
    c = task.counts
    assert (c["successes"], c["failed_episodes"], c["truncated_episodes"], c["episodes"]) == (1, 1, 1, 3)
    assert [e["outcome"] for e in task.episodes()] == ["success", "failed", "truncated"]


def test_steps_of_an_episode_declared_lost_are_stale_until_the_next_episode_start():
    task = make_task()
    feed(task, event("episode_start", 3, 0), sample("a", 3, 0), sample("b", 3, 0))
    task.robot_lost()
    task.robot_returned()  # the robot froze past its lease and came back: its episode is over for us
    for part in (event("step", 3, 1, reward=1.0, terminated=True), sample("a", 3, 1),
                 event("episode_end", 3, 1)):
        with pytest.raises(Rejected) as info:
            feed(task, part)
        assert info.value.reason == "stale_episode"
    assert task.counts["episodes"] == 1 and task.counts["lost_episodes"] == 1, "counted once, as lost"
    assert feed(task, event("episode_start", 4, 0), sample("a", 4, 0), sample("b", 4, 0))[-1] is not None
    feed(task, event("step", 4, 1, reward=1.0, terminated=True, success=True), sample("a", 4, 1), sample("b", 4, 1))
    assert task.counts["successes"] == 1


def test_seq_must_grow_per_key_except_at_an_episode_start():
    task = make_task()
    task.check_seq("events", 5)
    task.check_seq("a", 3)  # another key has its own counter
    for key, seq in (("events", 5), ("events", 4), ("a", 3)):
        with pytest.raises(Rejected) as info:
            task.check_seq(key, seq)
        assert info.value.reason == "stale_seq"
    task.check_seq("events", 9)  # gaps are fine
    task.check_seq("events", 1, episode_start=True)  # a restarted robot
    task.check_seq("a", 1)  # its other keys start over too


class ArrayLearner(RecordingLearner):
    """A learner with weights that a step can poison: it adds the reward to w, and a reward of -1
    (in range: the contract cannot catch it) overflows them, as a runaway update would."""

    def __init__(self) -> None:
        super().__init__()
        self.w = np.zeros(2)

    def step(self, reward, obs, terminated, truncated):
        if self.learning:
            self.w = self.w * np.inf if reward == -1.0 else self.w + reward
        return super().step(reward, obs, terminated, truncated)

    def weights_finite(self):
        return bool(np.isfinite(self.w).all())

    def state_dict(self):
        return {"w": self.w.copy()}

    def load_state_dict(self, state):
        self.w = np.asarray(state["w"]).copy()


def test_a_non_finite_weight_stops_learning_restores_the_last_good_ones_and_keeps_acting():
    task = Task("t", KIND, "r", ToySettings(), 0, AgentSide(ArrayLearner(), add, CONTRACT.motor))
    play(task, 0, success=True)  # w = [1, 1]: the last good state
    feed(task, event("episode_start", 1, 0), sample("a", 1, 0), sample("b", 1, 0))
    motor = feed(task, event("step", 1, 1, reward=-1.0), sample("a", 1, 1), sample("b", 1, 1))[-1]
    assert motor == {"episode": 1, "step": 1, "body": {"action": 1}}, "the robot is still driven"
    np.testing.assert_array_equal(task.learner.w, [1.0, 1.0])
    status = task.status({}, True)
    assert status["state"] == "diverged" and status["divergences"] == 1 and not task.learner.learning
    assert task.counts["truncated_episodes"] == 1  # the poisoned episode's learning part
    feed(task, event("step", 1, 2, reward=1.0, terminated=True, success=True), sample("a", 1, 2), sample("b", 1, 2))
    np.testing.assert_array_equal(task.learner.w, [1.0, 1.0])  # learning is off
    assert task.counts["evaluation_episodes"] == 1  # the rest ran with the test policy
    task.set_learning(True)
    assert task.status({}, True)["state"] == "learning"


def test_a_preprocessing_failure_is_the_steps_fault_not_a_crash():
    def brittle(samples):
        raise RuntimeError("an image no one foresaw")  # e.g. a cv2.error

    task = make_task(observation=brittle)
    task.offer_event(event("episode_start", 0, 0))
    task.offer_sensor(sample("a", 0, 0))
    with pytest.raises(ValueError, match="preprocessing refused"):  # the service counts it as bad_values
        task.offer_sensor(sample("b", 0, 0))
    assert task.learner.calls == []


def play_values(task: Task, episode: int, values: tuple[float, float]) -> None:
    """A two-step episode whose observations are values[0] (start) and values[1] (terminal step)."""
    for part in (event("episode_start", episode, 0), sample("a", episode, 0, values[0]), sample("b", episode, 0, 0.0),
                 event("step", episode, 1, terminated=True), sample("a", episode, 1, values[1]),
                 sample("b", episode, 1, 0.0)):
        task.offer_sensor(part) if isinstance(part, SensorSample) else task.offer_event(part)


def test_episodes_whose_every_input_is_all_zero_are_counted_and_warned_about_once():
    hint = "is the landmark's colour in target_color?"
    task = Task("t", KIND, "r", ToySettings(), 0, AgentSide(RecordingLearner(), add, CONTRACT.motor,
                                                            zero_input_hint=hint))
    play_values(task, 0, (1.0, 0.0))  # saw something at the start: not blind
    play_values(task, 1, (0.0, 1.0))  # saw something at the end
    status = task.status({}, robot_alive=True)
    assert (status["zero_input_episodes"], status["warnings"]) == (0, [])
    for episode in range(2, 5):
        play_values(task, episode, (0.0, 0.0))  # blind for the whole episode
    status = task.status({}, robot_alive=True)
    assert status["episodes"] == 5 and status["zero_input_episodes"] == 3
    assert status["warnings"] == [f"input all zero for a whole episode (3 of 5 episodes): {hint}"]
    # a lost episode that saw nothing counts too; one entry, however many
    for part in (event("episode_start", 5, 0), sample("a", 5, 0, 0.0), sample("b", 5, 0, 0.0)):
        task.offer_sensor(part) if isinstance(part, SensorSample) else task.offer_event(part)
    task.robot_lost()
    assert task.zero_input_episodes == 4 and len(task.status({}, robot_alive=False)["warnings"]) == 1


def test_a_kind_without_a_zero_input_hint_never_warns():
    task = make_task()
    for episode in range(3):
        play_values(task, episode, (0.0, 0.0))
    status = task.status({}, robot_alive=True)
    assert (status["episodes"], status["zero_input_episodes"], status["warnings"]) == (3, 0, [])
