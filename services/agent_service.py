"""The agent service: one online learner per task, driven by a robot's Zenoh streams.

Reads   enact/v1/robots/*/sensors/*      sensor frames (validated against the task kind's streams)
        enact/v1/robots/*/events         episode_start / step (reward, terminated, truncated) / episode_end
        enact/v1/robots/*/steps          step frames (protocol version 2): an event with its samples
        enact/v1/alive/robots/*          liveliness: a robot that vanishes mid-episode truncates it
Writes  enact/v1/robots/<robot>/motor    one command per observation step
        enact/v1/alive/agents/<agent>    its own liveliness token
        <checkpoint_dir>/episodes/<task>.jsonl   every finished episode (services/episode_log.py)
Serves  enact/v1/agents/<agent>/rpc/<method>   tasks.create|list|get|view|stop|resume|delete|restore|adopt,
        checkpoints.create|list, classify, status, tasks.categories  (JSON in, {"ok", "result"|"status","error"} out)

All learning happens on one worker thread fed by the Zenoh callbacks, so learners need no locks and
a checkpoint always sees a consistent learner. What could hold that thread for long runs beside it:

* tasks.create only checks the request and reserves the task (state `starting`); a builder thread
  makes the learner (views, a trained RNNPB, a checkpoint to load) and hands it to the worker.
* classify of a series runs on a classify thread, on a copy of the classifier, bounded in time
  (ENACT_CLASSIFY_TIME_LIMIT_S) and in waiting requests (ENACT_CLASSIFY_QUEUE; more get 429).
* storing a category (POST /tasks/{id}/examples, or a robot's labelled trials) runs on a thread of
  its own, on a copy; the worker adopts the result (`_category_job`).

Every RPC must carry the shared secret (ENACT_RPC_SECRET) in its attachment when one is set; a call
without it, or with a wrong one, is refused (403) and counted (`rpc_refused` in status).
"""

from __future__ import annotations

import copy
import logging
import queue
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Any, Callable

import zenoh

from clients import wire
from clients.wire import Rejected, RpcError
from services.bus import DropCounter, Inbox, caller_allowed, query_body
from services.checkpoints import CheckpointCapError, CheckpointError, CheckpointStore
from services.episode_log import EpisodeLogWriter, log_directory
from services.settings import Settings
from services.settings_models import SettingsError, resolve
from services.tasks import KIND_NAMES, get_kind, warm_up_kinds
from services.tasks.agent_runtime import COUNTERS, Task
from services.tasks.labelled import SERIES_KEY as LABELLED_SERIES_KEY
from services.tasks.presets import UnknownPreset, resolve_settings

log = logging.getLogger("enact.agent")
INVALID_ROBOT = "_invalid"  # the robot label of drops whose key names no valid robot id


def recorded_settings(kind, record: dict[str, Any]) -> dict[str, Any]:
    """The settings a checkpoint was trained with. A checkpoint written before settings were recorded
    has `params` instead: the fields the settings model still has are kept, the others are logged."""
    if "settings" in record:
        return dict(record["settings"])
    params = dict(record.get("params") or {})
    known = {k: v for k, v in params.items() if k in kind.settings.model_fields}
    if set(params) - set(known):
        log.warning("checkpoint %s: params %s are no longer settings of %s and are ignored",
                    record.get("id"), sorted(set(params) - set(known)), kind.name)
    return known


@dataclass
class StartingTask:
    """A task reserved by tasks.create whose learner the builder thread is making (state `starting`),
    or whose making failed (state `failed`, with the error; DELETE removes it)."""

    id: str
    kind: Any
    robot_id: str
    settings: Any
    seed: int
    preset: dict[str, Any]
    learning_on: bool
    mode: str
    source: dict[str, Any] | None
    resuming: bool
    simulated: bool = False  # a simulator spawned its world (resumed with the task)
    adopted: bool = False  # taken over from a dead agent (tasks.adopt): a checkpoint records the new owner
    created: float = field(default_factory=time.time)
    error: RpcError | None = None
    cancelled: bool = False
    # the tasks.create query, answered once the task is made or at `reply_by`, whichever comes first:
    # a quick build answers with the made task, as it is at that moment, and saves the caller a poll
    reply: tuple[Any, str] | None = None
    reply_by: float = 0.0

    def _counts(self) -> dict[str, int]:
        """A task resumed from a checkpoint shows that checkpoint's counters while it is made, not 0s."""
        counts = {name: 0 for name in COUNTERS}
        if self.resuming and self.source is not None:
            saved = (self.source.get("task_state") or {}).get("counts") or {}
            counts.update({k: v for k, v in saved.items() if k in counts and isinstance(v, int)})
        return counts

    def status(self, robot_alive: bool) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind.name, "robot_id": self.robot_id,
                "preset": self.preset.get("name"), "preset_entry": self.preset.get("entry"),
                "settings": self.settings.model_dump(mode="json"), "seed": self.seed,
                "state": "starting" if self.error is None else "failed",
                "error": None if self.error is None else {"status": self.error.status, "detail": self.error.message},
                "mode": self.mode, "divergence": None, "robot_alive": robot_alive, "created": self.created,
                "last_step_at": None, "restored_from": None, "dropped": {}, "zero_input_episodes": 0,
                "warnings": [], "greedy_history": [], **self._counts(),
                "training_success_rate": None, "training_window": 0, "greedy_success_rate": None,
                "greedy_window": 0, "warming_up": False,
                "episode_offsets": {"warmup": 0, "training": 0, "evaluation": 0}}


class AgentService:
    def __init__(self, settings: Settings, session: zenoh.Session) -> None:
        self.settings = settings
        self.session = session
        self.agent_id = settings.agent_id
        self.store = CheckpointStore(settings.checkpoint_dir, max_bytes_per_task=settings.max_checkpoint_bytes_per_task,
                                     max_bytes_total=settings.max_checkpoint_bytes_total)
        # every finished episode, one JSON line per task beside the checkpoints (enact plot)
        self.episode_log = EpisodeLogWriter(log_directory(settings.checkpoint_dir), settings.episode_log_max_bytes)
        self.resumed: list[str] = []  # ids of the tasks resumed from the checkpoint directory at start
        self.drops = DropCounter("agent")
        self._arrived = time.monotonic()  # when the message being handled reached the inbox (latency)
        self._episodes_logged: dict[str, int] = {}  # task id -> its episode count when its log was last written
        self.tasks: dict[str, Task] = {}
        self.by_robot: dict[str, Task] = {}
        self.starting: dict[str, StartingTask] = {}  # reserved by tasks.create, learner not made yet (or failed)
        self.rpc_refused = 0  # RPCs without the shared secret, or with a wrong one
        self._secret = settings.rpc_secret.get_secret_value() if settings.rpc_secret is not None else None
        self._builds: queue.SimpleQueue = queue.SimpleQueue()  # StartingTask to make, on the builder thread
        self._classify_jobs: queue.Queue = queue.Queue(maxsize=settings.classify_queue)
        self._category_jobs: dict[str, Task] = {}  # task id -> its task, while a category job of it runs
        self.alive_robots: set[str] = set()
        self.inbox = Inbox()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._seq = wire.Sequencer()
        self._running = False
        self._stopped = False
        self._last_autosave = time.monotonic()
        self._written: dict[str, float] = {}  # task id -> `created` of the last checkpoint this agent wrote of it
        self._methods: dict[str, Callable[[dict[str, Any]], Any]] = {
            "tasks.create": self._create, "tasks.list": self._list, "tasks.get": self._get,
            "tasks.stop": self._stop, "tasks.resume": self._resume, "tasks.delete": self._delete,
            "tasks.restore": self._restore, "tasks.episodes": self._episodes, "checkpoints.create": self._checkpoint,
            "checkpoints.list": self._checkpoints, "classify": self._classify, "status": self._status,
            "tasks.view": lambda body: self._task(body).view(),
            "tasks.categories": self._categories, "tasks.adopt": self._adopt,
        }

    # --- lifecycle -------------------------------------------------------------------------

    def start(self) -> "AgentService":
        warm_up_kinds()  # before the agent is announced, not on a robot's first step
        s = self.session
        backlog = self.settings.max_backlog_per_robot  # per robot, served in turn (services/bus.Inbox)
        self._declared = [
            s.declare_subscriber(wire.ALL_SENSORS, self.inbox.robot_handler("sensor", backlog, self._overloaded)),
            s.declare_subscriber(wire.ALL_EVENTS, self.inbox.robot_handler("event", backlog, self._overloaded)),
            s.declare_subscriber(wire.ALL_STEPS, self.inbox.robot_handler("step", backlog, self._overloaded)),
            s.liveliness().declare_subscriber(wire.ALIVE_ROBOTS, self.inbox.sample_handler("alive"), history=True),
            s.declare_queryable(wire.agent_rpc_key(self.agent_id, "*"), self.inbox.query_handler("rpc")),
        ]
        self._token = s.liveliness().declare_token(wire.agent_token_key(self.agent_id))
        self._resume_all()  # before the worker runs: nothing else touches the tasks yet
        self._running = True
        if self._secret is None:
            log.warning("agent %s: ENACT_RPC_SECRET is not set, so any Zenoh peer can call its RPCs", self.agent_id)
        self._thread = threading.Thread(target=self._run, name=f"agent-{self.agent_id}", daemon=True)
        self._thread.start()
        # daemon threads: a build or a recognition in progress never holds up the process's exit
        threading.Thread(target=self._build_loop, name=f"agent-{self.agent_id}-build", daemon=True).start()
        threading.Thread(target=self._classify_loop, name=f"agent-{self.agent_id}-classify", daemon=True).start()
        return self

    def _resume_all(self) -> None:
        """Every task with a checkpoint in the directory goes on where its newest good checkpoint
        left it: id, robot, settings, seed, mode, counters, learning on or off. A damaged newest
        checkpoint is skipped with a warning (the store's latest_good). Not resumed: deleted tasks,
        other agents' tasks (resume_tasks=own), and a task whose robot a newer task already has."""
        if self.settings.resume_tasks == "none":
            return
        for path in self.store.sweep():
            log.info("removed %s, left by an interrupted checkpoint write", path)
        for task_id in self.store.task_ids():
            if self.store.retired(task_id) or task_id in self.tasks:
                continue
            record = self.store.latest_good(task_id=task_id)
            if record is None:
                log.warning("task %s: no readable checkpoint is left; it is not resumed", task_id)
                continue
            owner = record.get("agent_id")
            if self.settings.resume_tasks == "own" and owner not in (None, self.agent_id):
                continue
            if record.get("robot_id") in self.by_robot:
                log.warning("task %s is not resumed: robot %s runs task %s, checkpointed more recently", task_id,
                            record.get("robot_id"), self.by_robot[record["robot_id"]].id)
                continue
            try:
                status = self._create({"kind": record.get("kind"), "robot_id": record.get("robot_id"),
                                       "task_id": task_id, "resume": "latest"}, source=record)
            except (RpcError, SettingsError, CheckpointError, OSError, ValueError, TypeError, KeyError) as exc:
                log.error("task %s could not be resumed from %s: %s", task_id, record["id"], exc)
                continue
            self.resumed.append(task_id)
            log.info("task %s resumed from %s: %d steps, %d episodes, %d successes, learning %s", task_id,
                     record["id"], status["steps"], status["episodes"], status["successes"],
                     "on" if status["state"] == "learning" else "off")

    STOP_WAIT_S = 3.0  # the stack's shutdown ends within 5 s in every state: checkpoints not written by then are logged

    def stop(self, checkpoint: bool = True) -> list[dict[str, Any]]:
        """Stop the worker; with `checkpoint`, write one checkpoint per task first. Returns them.
        A second call does nothing (a stack's close after an explicit stop). It returns within
        STOP_WAIT_S even when the worker is busy: what is written by then is returned."""
        if self._stopped:
            return []
        self._stopped = True
        done = threading.Event()
        written: list[dict[str, Any]] = []

        deadline = time.monotonic() + self.STOP_WAIT_S

        def finish() -> None:
            if checkpoint:
                # the most learning at risk first; every task is written, even one that never stepped,
                # so that a restart brings it back (its id, settings and learning switch)
                for task in sorted(self.tasks.values(), key=lambda t: -t.counts["steps"]):
                    if time.monotonic() > deadline:
                        log.error("shutdown: no time left to checkpoint task %s", task.id)
                        continue
                    try:
                        written.append(self._write_checkpoint(task, reason="shutdown"))
                        self.store.prune(task.id, self.settings.keep_autosaves)
                    except (OSError, CheckpointError) as exc:
                        log.error("checkpoint of task %s failed: %s", task.id, exc)
            self._running = False
            done.set()

        if self._running:
            self.inbox.put(("call", "", finish, None))
            if not done.wait(timeout=max(0.0, deadline - time.monotonic())):
                log.error("shutdown: the agent's worker did not finish within %.0f s", self.STOP_WAIT_S)
                self._running = False
        self._builds.put(None)
        try:
            self._classify_jobs.put_nowait(None)
        except queue.Full:
            pass
        for item in self._declared:
            item.undeclare()
        self._token.undeclare()
        for pub in self._publishers.values():
            pub.undeclare()
        return written

    def call(self, method: str, body: dict[str, Any] | None = None, timeout: float = 30.0) -> Any:
        """Run an RPC method on the worker thread from in-process code."""
        return self.inbox.run_on_worker(lambda: self._dispatch(method, body or {}), timeout, f"agent ({method})")

    # --- worker ----------------------------------------------------------------------------

    def _run(self) -> None:
        handlers = {"sensor": self._on_sensor, "event": self._on_event, "step": self._on_step, "alive": self._on_alive,
                    "rpc": self._on_rpc, "call": lambda key, fn, kind: fn()}
        while self._running:
            waiting = any(p.reply is not None for p in self.starting.values())
            item = self.inbox.get(timeout=0.05 if waiting else 0.5)
            if waiting:
                self._answer_waiting()
            if item is not None:
                tag, key, payload, kind, *arrived = item
                self._arrived = arrived[0] if arrived else time.monotonic()
                try:
                    handlers[tag](key, payload, kind)
                except Exception:  # a bug must not take the service down; it is logged loudly
                    log.exception("agent: unexpected error handling %s on %s", tag, key)
                try:
                    self._log_episodes(tag, key)
                except Exception:  # noqa: BLE001  a log must never stop learning
                    log.exception("agent: writing the episode log after %s on %s failed", tag, key)
            if self.settings.autosave_seconds > 0 and time.monotonic() - self._last_autosave > self.settings.autosave_seconds:
                self._last_autosave = time.monotonic()
                self._autosave()

    def _log_episodes(self, tag: str, key: str) -> None:
        """On the worker, after each message: append the episodes it finished to the episode logs.
        A robot's message touches its own task only; an RPC or a call may touch any. Most messages
        finish no episode, and the log is not even looked at for them."""
        if tag in ("sensor", "event", "step", "alive"):
            task = self.by_robot.get(self._robot_of(key) if tag != "alive" else wire.last_chunk(key))
            tasks = [] if task is None else [task]
        else:
            tasks = list(self.tasks.values())
        for task in tasks:
            if self._episodes_logged.get(task.id) != task.counts["episodes"]:
                self._episodes_logged[task.id] = task.counts["episodes"]
                self.episode_log.write(task)
        if tag not in ("sensor", "event", "step", "alive") and set(self._episodes_logged) - set(self.tasks):
            for gone in set(self._episodes_logged) - set(self.tasks):
                del self._episodes_logged[gone]
            self.episode_log.forget(self.tasks)

    def _autosave(self) -> None:
        """On the worker: a checkpoint of every task, after giving up those another agent adopted."""
        self._give_up_adopted()
        for task in list(self.tasks.values()):
            try:
                self._write_checkpoint(task, reason="autosave")
                self.store.prune(task.id, self.settings.keep_autosaves)
            except (OSError, CheckpointError) as exc:  # a full disk must not stop learning; say so loudly
                log.error("autosave of task %s failed: %s", task.id, exc)

    def _give_up_adopted(self) -> list[str]:
        """A task whose newest checkpoint names another agent and is newer than the last one this
        agent wrote of it was adopted by that agent (this one was taken for dead: a partition, a long
        stall). Two agents must not drive one robot, so this one lets the task go (not deleted: its
        checkpoints stay the adopter's) before it writes over them. A task resumed from another
        agent's checkpoints (resume_tasks=all, a renamed agent) and not written since is kept."""
        newest: dict[str, dict[str, Any]] = {}
        for record in self.store.list():  # oldest first: the newest of each task wins
            newest[record.get("task_id")] = record
        given_up = []
        for task in list(self.tasks.values()):
            record = newest.get(task.id) or {}
            owner = record.get("agent_id")
            if owner in (None, self.agent_id) or task.id not in self._written \
                    or record.get("created", 0.0) <= self._written[task.id]:
                continue
            log.warning("task %s was adopted by agent %s (its newest checkpoint); agent %s lets it go",
                        task.id, owner, self.agent_id)
            del self.tasks[task.id]
            self._written.pop(task.id, None)
            self.by_robot.pop(task.robot_id, None)
            pub = self._publishers.pop(task.robot_id, None)
            if pub is not None:
                pub.undeclare()
            given_up.append(task.id)
        return given_up

    def _overloaded(self, robot: str) -> None:
        """A Zenoh thread: the robot had max_backlog_per_robot messages waiting; the oldest went."""
        self.drops.drop("overloaded", robot if wire.valid_id(robot) else INVALID_ROBOT,
                        f"more than {self.settings.max_backlog_per_robot} messages waiting for the agent; "
                        "the oldest was dropped")

    def _robot_of(self, key: str) -> str:
        parts = key.split("/")  # enact/v1/robots/<robot>/...
        return parts[3] if len(parts) > 3 else ""

    def _task_of(self, robot: str) -> Task | None:
        """The robot's task; None, with the drop counted, for an invalid id or a robot without one."""
        if not wire.valid_id(robot):  # a made-up key chunk: one label for all, so /metrics stays bounded
            self.drops.drop("bad_robot_id", INVALID_ROBOT, f"{robot[:80]!r} is not a valid robot id")
            return None
        task = self.by_robot.get(robot)
        if task is None:
            if any(p.robot_id == robot and p.error is None for p in self.starting.values()):
                self.drops.drop("task_starting", robot, "the robot's task is still being made")
            else:
                self.drops.drop("unknown_robot", robot, f"no task on agent {self.agent_id} for this robot")
        return task

    def _on_sensor(self, key: str, payload: bytes, _kind: Any) -> None:
        robot, stream = self._robot_of(key), wire.last_chunk(key)
        task = self._task_of(robot)
        if task is None:
            return
        try:
            sample = wire.decode_sensor(payload, robot=robot, stream=stream, max_bytes=self.settings.max_payload_bytes)
            spec = task.kind.contract.stream(stream)
            if spec is None:
                raise Rejected("unknown_stream", f"{task.kind.name} tasks read "
                                                 f"{[s.name for s in task.kind.contract.streams]}")
            task.check_seq(f"sensors/{stream}", sample.seq)  # after unknown_stream: only the kind's keys are remembered
            spec.check(sample.array)
            motor = task.offer_sensor(sample)
        except Rejected as exc:
            return self._drop(task, exc)
        except ValueError as exc:  # the task kind or learner refused the step's values
            return self._drop(task, Rejected("bad_values", str(exc)))
        self._publish_motor(task, motor)
        self._learn_labelled(task)

    def _on_event(self, key: str, payload: bytes, _kind: Any) -> None:
        robot = self._robot_of(key)
        task = self._task_of(robot)
        if task is None:
            return
        try:
            event = wire.decode_event(payload, robot=robot, max_bytes=self.settings.max_payload_bytes)
            task.check_seq("events", event.seq, episode_start=event.type == "episode_start")
            motor = task.offer_event(event)
        except Rejected as exc:
            return self._drop(task, exc)
        except ValueError as exc:
            return self._drop(task, Rejected("bad_values", str(exc)))
        self._publish_motor(task, motor)
        self._learn_labelled(task)

    def _on_step(self, key: str, payload: bytes, _kind: Any) -> None:
        """A step frame (protocol version 2): checked as its event and each of its samples would be
        on their own keys, then handed to the task at once."""
        robot = self._robot_of(key)
        task = self._task_of(robot)
        if task is None:
            return
        try:
            frame = wire.decode_step(payload, robot=robot, max_bytes=self.settings.max_payload_bytes)
            event, contract = frame.event, task.kind.contract
            for sample in frame.samples:
                if contract.stream(sample.stream) is None:
                    raise Rejected("unknown_stream", f"{task.kind.name} tasks read {[s.name for s in contract.streams]}")
            ends = event.type == "step" and (event.terminated or event.truncated)
            missing = [s.name for s in contract.streams if s.name not in {x.stream for x in frame.samples}]
            if missing and event.type != "episode_end" and not ends:  # a terminal step may come without them
                raise Rejected("missing_stream", f"a {event.type} frame of a {task.kind.name} task needs {missing}")
            for sample in frame.samples:
                contract.stream(sample.stream).check(sample.array)
            task.check_seq("steps", event.seq, episode_start=event.type == "episode_start")
            motor = task.offer_step(event, {sample.stream: sample.array for sample in frame.samples})
        except Rejected as exc:
            return self._drop(task, exc)
        except ValueError as exc:
            return self._drop(task, Rejected("bad_values", str(exc)))
        self._publish_motor(task, motor)
        self._learn_labelled(task)

    def _drop(self, task: Task, exc: Rejected) -> None:
        self.drops.drop(exc.reason, task.robot_id, exc.detail)

    def _publish_motor(self, task: Task, motor: dict[str, Any] | None) -> None:
        if task.trained:  # its train_episodes are done: keep the weights of exactly that moment
            task.trained = False
            try:
                self._write_checkpoint(task, reason="trained")
            except (OSError, CheckpointError) as exc:
                log.error("checkpoint of trained task %s failed: %s", task.id, exc)
        if motor is None:
            return
        pub = self._publishers.get(task.robot_id)
        if pub is not None:
            pub.put(wire.encode_motor(task.robot_id, seq=self._seq(), task=task.id, **motor))
            task.latency.observe(time.monotonic() - self._arrived)

    def _on_alive(self, key: str, _payload: bytes, kind: Any) -> None:
        robot = wire.last_chunk(key)
        if kind == zenoh.SampleKind.DELETE:
            self.alive_robots.discard(robot)
            task = self.by_robot.get(robot)
            if task is not None:
                task.robot_lost()
        else:
            if robot in self.alive_robots:
                # the same token seen again (directly and through the router): nothing came back, and
                # resetting now would drop the event that waits for its sensor sample
                return
            self.alive_robots.add(robot)
            task = self.by_robot.get(robot)
            if task is not None:
                task.robot_returned()

    def _on_rpc(self, key: str, query: zenoh.Query, _kind: Any) -> None:
        method = wire.last_chunk(key)
        reply_key = wire.agent_rpc_key(self.agent_id, method if "*" not in method else "any")
        try:
            if not caller_allowed(query, self._secret):
                self.rpc_refused += 1
                if self.rpc_refused == 1:
                    log.warning("agent %s refused an RPC (%s) without the shared secret; further ones are only "
                                "counted", self.agent_id, method[:64])
                raise RpcError(403, "this RPC needs the control plane's shared secret (ENACT_RPC_SECRET)",
                               "forbidden")
            if method not in self._methods:
                raise RpcError(404, f"unknown method {method!r}")
            body = query_body(query)
            if method == "classify" and body.get("series") is not None:
                return self._classify_later(body, query, reply_key)  # replies from the classify thread
            result = self._dispatch(method, body)
            pending = self.starting.get(result.get("id")) if method == "tasks.create" else None
            wait = body.get("reply_within_s") if isinstance(body.get("reply_within_s"), (int, float)) else 0.0
            if pending is not None and pending.error is None and wait > 0:
                pending.reply = (query, reply_key)  # answered by _install, or by _answer_waiting at reply_by
                pending.reply_by = time.monotonic() + min(float(wait), self.CREATE_REPLY_WAIT_S)
                return None
            payload = wire.rpc_reply(result)
        except RpcError as exc:
            payload = wire.rpc_reply(error=exc)
        self._reply(query, reply_key, payload)

    @staticmethod
    def _reply(query: zenoh.Query, key: str, payload: bytes) -> None:
        try:
            query.reply(key, payload)
        finally:
            query.drop()

    def _dispatch(self, method: str, body: dict[str, Any]) -> Any:
        try:
            return self._methods[method](body)
        except Exception as exc:  # noqa: BLE001  mapped to a status below, or raised again
            self._dispatch_error(exc)

    @staticmethod
    def _dispatch_error(exc: Exception) -> None:
        """Raise `exc` as the RpcError a client gets for it (or raise it unchanged: a bug)."""
        try:
            raise exc
        except RpcError:
            raise
        except SettingsError as exc:
            raise RpcError(422, str(exc), detail=exc.errors) from None
        except (ValueError, TypeError, KeyError) as exc:  # UnknownPreset among them
            raise RpcError(422, str(exc)) from None
        except (CheckpointError, FileNotFoundError) as exc:
            # an OSError names its file: the client gets no path of this machine
            message = "no such file" if getattr(exc, "filename", None) else str(exc)
            raise RpcError(404 if isinstance(exc, FileNotFoundError) else 409, message) from None

    # --- RPC methods -----------------------------------------------------------------------

    def _task(self, body: dict[str, Any]) -> Task:
        task_id = body.get("task_id")
        if task_id in self.starting:
            pending = self.starting[task_id]
            what = "is still starting" if pending.error is None else f"failed to start: {pending.error.message}"
            raise RpcError(409, f"task {task_id!r} {what}", code="task_starting")
        if task_id not in self.tasks:
            raise RpcError(404, f"no task {task_id!r} on agent {self.agent_id}", code="no_task")
        return self.tasks[task_id]

    def _adopt(self, body: dict[str, Any]) -> dict[str, Any]:
        """tasks.adopt {from_agent, task_ids?}: take up a dead agent's tasks from the shared checkpoint
        directory, each from its newest good checkpoint, with its id and counters. Only tasks whose
        newest checkpoint names `from_agent` as owner are taken (a task another agent adopted, or
        one deleted, is left), and none whose robot this agent already drives."""
        from_agent, wanted = body.get("from_agent"), body.get("task_ids")
        if not wire.valid_id(from_agent):
            raise RpcError(422, "from_agent (an agent id) is required")
        if from_agent == self.agent_id:
            raise RpcError(409, f"agent {self.agent_id} cannot adopt its own tasks")
        if wanted is not None and not (isinstance(wanted, list) and all(wire.valid_id(t) for t in wanted)):
            raise RpcError(422, "task_ids must be a list of task ids")
        adopted: list[str] = []
        skipped: dict[str, str] = {}
        for task_id in (wanted if wanted is not None else self.store.task_ids()):
            here, retired = task_id in self.tasks or task_id in self.starting, self.store.retired(task_id)
            if here or retired:
                if wanted is not None:  # named: say why; found by the scan: not the dead agent's to give
                    skipped[task_id] = "already on this agent" if here else "deleted"
                continue
            record = self.store.latest_good(task_id=task_id)
            if record is None or record.get("agent_id") != from_agent:
                if wanted is not None:
                    skipped[task_id] = "no good checkpoint of it" if record is None else \
                        f"its newest checkpoint is owned by {record.get('agent_id')!r}"
                continue
            if record.get("robot_id") in self.by_robot or any(p.robot_id == record.get("robot_id")
                                                               for p in self.starting.values()):
                skipped[task_id] = f"robot {record.get('robot_id')!r} already has a task here"
                continue
            try:
                self._create({"kind": record.get("kind"), "robot_id": record.get("robot_id"),
                              "task_id": task_id, "resume": "latest"}, source=record, adopted=True)
            except (RpcError, SettingsError, CheckpointError, OSError, ValueError, TypeError, KeyError) as exc:
                log.error("task %s could not be adopted from %s: %s", task_id, record["id"], exc)
                skipped[task_id] = str(exc)
                continue
            adopted.append(task_id)
        if adopted:
            log.warning("agent %s adopted tasks %s of agent %s", self.agent_id, adopted, from_agent)
        return {"agent_id": self.agent_id, "from_agent": from_agent, "adopted": adopted, "skipped": skipped}

    def _create(self, body: dict[str, Any], source: dict[str, Any] | None = None,
                adopted: bool = False) -> dict[str, Any]:
        """tasks.create; `source` (in-process only): the checkpoint record a restart resumes from;
        `adopted`: taken over from another agent (tasks.adopt)."""
        name, robot = body.get("kind"), body.get("robot_id")
        if name not in KIND_NAMES:
            raise RpcError(422, f"unknown task kind {name!r}; known kinds: {list(KIND_NAMES)}")
        if not wire.valid_id(robot):
            raise RpcError(422, "robot_id must be 1-64 characters of letters, digits, '-', '_' or '.'")
        running = self.by_robot.get(robot)
        if running is not None and body.get("resume") == "latest" and running.restored is not None \
                and running.kind.name == name and not body.get("checkpoint_id") and body.get("task_id") in (None, running.id):
            running.simulated = running.simulated or bool(body.get("simulated"))  # (a world is spawned for it now)
            return self._task_status(running)  # resumed at start already: `resume latest` asks for just that
        if running is not None:
            raise RpcError(409, f"robot {robot!r} already runs task {running.id}")
        for pending in self.starting.values():
            if pending.robot_id == robot:
                raise RpcError(409, f"robot {robot!r} already has task {pending.id} ({pending.status(False)['state']})")
        if len(self.tasks) + len(self.starting) >= self.settings.max_tasks:
            raise RpcError(429, f"agent {self.agent_id} holds {self.settings.max_tasks} tasks, its limit "
                                "(ENACT_MAX_TASKS); delete one first", "too_many_tasks")
        kind = get_kind(name)
        if source is not None:
            pass
        elif body.get("checkpoint_id"):
            source = self.store.meta(body["checkpoint_id"])
        elif body.get("resume") == "latest":  # the newest good one: a damaged one is skipped with a warning
            source = self.store.latest_good(kind=name, robot_id=robot)
        if source is not None and source.get("kind") != name:
            raise RpcError(409, f"checkpoint {source['id']!r} is a {source.get('kind')} checkpoint, not {name}")
        if source is not None and body.get("preset") is None and not body.get("params"):
            # a resumed task keeps the settings it was trained with unless the request names others
            settings, preset = resolve(kind.settings, recorded_settings(kind, source)), source.get("preset") or {}
        else:
            settings, preset = resolve_settings(kind, body.get("preset"), body.get("params"))
        resuming = source is not None and body.get("resume") == "latest"  # the same task goes on: id and counts
        seed = body.get("seed", source.get("seed", 0) if resuming else 0)
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise RpcError(422, "seed must be an integer")
        task_id = body.get("task_id") or (source["task_id"] if resuming else None) or f"{name[:4]}-{uuid.uuid4().hex[:8]}"
        if not wire.valid_id(task_id) or task_id in self.tasks or task_id in self.starting:
            raise RpcError(409, f"task id {task_id!r} is invalid or taken")
        mode = body.get("mode") or (source.get("mode") if resuming else None) or "lockstep"
        if mode not in ("lockstep", "realtime"):
            raise RpcError(422, "mode must be 'lockstep' or 'realtime'")
        learning = body.get("learning")
        if learning is None:  # a resumed task learns, or not, as it did; a new one learns
            learning = bool(source.get("learning", True)) if resuming else True
        pending = StartingTask(task_id, kind, robot, settings, seed,
                               {k: preset.get(k) for k in ("name", "entry", "figure", "command")},
                               bool(learning), mode, source, resuming,
                               simulated=bool(body.get("simulated", source.get("simulated", False) if resuming else False)),
                               adopted=adopted)
        self.starting[task_id] = pending
        if not self._running:  # not started (a test drives it by hand): made here, at once
            task, error = self._build(pending)
            if error is not None:
                del self.starting[task_id]
                raise error
            self._install(pending, task, None)
            return self._get({"task_id": task_id})
        self._builds.put(pending)
        return pending.status(robot in self.alive_robots)

    def _build_loop(self) -> None:
        """The builder thread: make each reserved task's learner, then hand it to the worker."""
        while True:
            pending = self._builds.get()
            if pending is None:
                return
            if pending.cancelled:
                continue
            task, error = self._build(pending)
            self.inbox.put(("call", "", lambda p=pending, t=task, e=error: self._install(p, t, e), None))

    def _build(self, pending: StartingTask) -> tuple[Task | None, RpcError | None]:
        """Make the reserved task's learner (and load its checkpoint): (task, None) or (None, error)."""
        try:
            task = Task(pending.id, pending.kind, pending.robot_id, pending.settings, pending.seed,
                        pending.kind.make_agent(pending.settings, pending.seed), preset=pending.preset,
                        learning_on=pending.learning_on, mode=pending.mode, simulated=pending.simulated)
            if pending.source is not None:
                self._load_checkpoint(task, pending.source["id"], counters=pending.resuming)
            return task, None
        except RpcError as exc:
            return None, exc
        except Exception as exc:  # noqa: BLE001  the same mapping as an RPC's (422, 404, 409)
            try:
                self._dispatch_error(exc)
            except RpcError as mapped:
                return None, mapped
            except Exception:  # a bug: say so in the task's state and the log
                log.exception("agent: making task %s failed", pending.id)
            return None, RpcError(500, f"making the task failed: {type(exc).__name__}")

    # tasks.create with `reply_within_s` (the control plane sends half its RPC timeout) answers once
    # the task is made, or after that long (at most this) with the task `starting`
    CREATE_REPLY_WAIT_S = 1.0

    def _answer_create(self, pending: StartingTask, status: dict[str, Any]) -> None:
        if pending.reply is not None:
            query, key = pending.reply
            pending.reply = None
            try:
                self._reply(query, key, wire.rpc_reply(status))
            except Exception:  # noqa: BLE001  the querier may be gone
                log.debug("tasks.create reply could not be sent", exc_info=True)

    def _answer_waiting(self) -> None:
        """On the worker: answer the tasks.create queries whose task is not made by their reply_by."""
        now = time.monotonic()
        for pending in list(self.starting.values()):
            if pending.reply is not None and now >= pending.reply_by:
                self._answer_create(pending, pending.status(pending.robot_id in self.alive_robots))

    def _install(self, pending: StartingTask, task: Task | None, error: RpcError | None) -> None:
        """On the worker: the made task starts learning, or its reservation records why it failed."""
        if pending.cancelled or self.starting.get(pending.id) is not pending:
            return  # deleted while it was being made
        if error is not None or task is None:
            pending.error = error or RpcError(500, "making the task failed")
            log.warning("task %s for robot %s failed to start: %s", pending.id, pending.robot_id, pending.error.message)
            self._answer_create(pending, pending.status(pending.robot_id in self.alive_robots))
            return
        del self.starting[pending.id]
        try:
            self.store.unretire(task.id)  # a task of this id runs again: resume it after a restart
        except OSError as exc:
            log.error("task %s: its retirement marker could not be removed: %s", task.id, exc)
        self.tasks[task.id] = task
        self.by_robot[task.robot_id] = task
        self._publishers[task.robot_id] = self.session.declare_publisher(wire.motor_key(task.robot_id))
        if pending.adopted:
            # the task's newest checkpoint names this agent from now on: the dead agent, if it comes
            # back with resume_tasks=own, finds the task owned by another and leaves it
            try:
                self._write_checkpoint(task, reason="adopted")
            except (OSError, CheckpointError) as exc:
                log.error("task %s adopted, but its owner checkpoint failed: %s", task.id, exc)
        self._answer_create(pending, self._task_status(task))  # as it is now, before any step
        self._learn_labelled(task)  # labelled trials a resumed task's checkpoint kept waiting
        log.info("task %s (%s, preset %s) created for robot %s", task.id, task.kind.name, task.preset.get("name"),
                 task.robot_id)

    def _task_status(self, task: Task) -> dict[str, Any]:
        status = task.status(self.drops.for_robot(task.robot_id), task.robot_id in self.alive_robots)
        c = task.counts  # where a simulated robot of this task picks up its episode schedule
        warmup = c["warmup_episodes"]
        if hasattr(task.learner, "warmup_left"):  # a learner restored after its warm-up needs no looks
            warmup = max(warmup, int(getattr(task.settings, "warmup_episodes", 0)) - task.learner.warmup_left)
        status["episode_offsets"] = {"warmup": warmup, "training": c["training_episodes"],
                                     "evaluation": c["evaluation_episodes"]}
        return status

    def _list(self, _body: dict[str, Any]) -> list[dict[str, Any]]:
        return ([self._task_status(t) for t in self.tasks.values()]
                + [p.status(p.robot_id in self.alive_robots) for p in self.starting.values()])

    def _get(self, body: dict[str, Any]) -> dict[str, Any]:
        pending = self.starting.get(body.get("task_id"))
        if pending is not None:
            return pending.status(pending.robot_id in self.alive_robots)
        return self._task_status(self._task(body))

    def _episodes(self, body: dict[str, Any]) -> list[dict[str, Any]]:
        start, limit = body.get("start", 0), body.get("limit", 1000)
        if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in (start, limit)):
            raise RpcError(422, "start and limit must be integers >= 0")
        return self._task(body).episodes(start, min(limit, 10_000))

    def _stop(self, body: dict[str, Any]) -> dict[str, Any]:
        return self._set_learning(body, False)

    def _resume(self, body: dict[str, Any]) -> dict[str, Any]:
        return self._set_learning(body, True)

    def _set_learning(self, body: dict[str, Any], on: bool) -> dict[str, Any]:
        pending = self.starting.get(body.get("task_id"))
        if pending is not None and pending.error is None:  # it starts as asked
            pending.learning_on = on
        else:
            self._task(body).set_learning(on)
        return self._get(body)

    def _delete(self, body: dict[str, Any]) -> dict[str, Any]:
        pending = self.starting.get(body.get("task_id"))
        if pending is not None:  # starting (the builder's result is dropped) or failed
            status = pending.status(pending.robot_id in self.alive_robots)
            self._answer_create(pending, status)
            pending.cancelled = True
            del self.starting[pending.id]
            return status
        task = self._task(body)
        status = self._get(body)
        del self.tasks[task.id]
        self.by_robot.pop(task.robot_id, None)
        try:
            self.store.retire(task.id)  # deleted on purpose: not resumed at the next start
        except OSError as exc:
            log.error("task %s deleted, but its retirement could not be recorded: %s", task.id, exc)
        pub = self._publishers.pop(task.robot_id, None)
        if pub is not None:
            pub.undeclare()
        return status

    def _write_checkpoint(self, task: Task, reason: str = "request", keep: bool = False) -> dict[str, Any]:
        # Non-finite weights are never written: a task found so diverges here, with its last good
        # weights restored, and those are written (the store refuses NaN as a last resort).
        task.check_finite()
        meta = {"kind": task.kind.name, "robot_id": task.robot_id, "preset": task.preset,
                "settings": task.settings.model_dump(mode="json"), "seed": task.seed,
                "step": task.counts["steps"], "episodes": task.counts["episodes"], "metrics": task.metrics(),
                "hyperparameters": task.learner.hyperparameters(), "learning": task.learning_on,
                "mode": task.mode, "simulated": task.simulated, "task_state": task.task_state(),
                "reason": reason, "agent_id": self.agent_id}
        arrays = task.learner.state_dict()
        waiting = task.labelled.state()[1]
        if waiting is not None:
            arrays = {**arrays, LABELLED_SERIES_KEY: waiting}
        record = self.store.save(task.id, arrays, meta, keep=keep)
        self._written[task.id] = record.get("created", 0.0)
        return record

    def _checkpoint(self, body: dict[str, Any]) -> dict[str, Any]:
        keep = body.get("keep", False)
        if not isinstance(keep, bool):
            raise RpcError(422, "keep must be true or false")
        try:
            return self._write_checkpoint(self._task(body), keep=keep)
        except CheckpointCapError as exc:
            raise RpcError(507, str(exc)) from None
        except OSError as exc:
            raise RpcError(507, f"could not write the checkpoint: {exc.strerror or type(exc).__name__}") from None

    def _checkpoints(self, _body: dict[str, Any]) -> list[dict[str, Any]]:
        return self.store.catalog()

    def _load_checkpoint(self, task: Task, checkpoint_id: str, counters: bool = False) -> dict[str, Any]:
        record, arrays = self.store.load(checkpoint_id)
        labelled_series = arrays.pop(LABELLED_SERIES_KEY, None)  # the task's, not the learner's
        if record.get("kind") != task.kind.name:
            raise RpcError(409, f"checkpoint {checkpoint_id!r} is a {record.get('kind')} checkpoint, "
                                f"task {task.id} is {task.kind.name}")
        try:
            task.learner.load_state_dict(arrays)
        except ValueError as exc:
            raise RpcError(409, f"checkpoint {checkpoint_id!r} does not fit this task: {exc}") from None
        task.restored_from(record, counters, labelled_series)
        return record

    def _restore(self, body: dict[str, Any]) -> dict[str, Any]:
        task = self._task(body)
        if not isinstance(body.get("checkpoint_id"), str):
            raise RpcError(422, "checkpoint_id (a string) is required")
        self._load_checkpoint(task, body["checkpoint_id"])
        return self._get(body)

    def _classify(self, body: dict[str, Any]) -> dict[str, Any]:
        candidates = [t for t in self.tasks.values() if t.kind.classify is not None]
        if body.get("robot_id") is not None:
            candidates = [t for t in candidates if t.robot_id == body["robot_id"]]
            if not candidates:
                raise RpcError(404, f"no categorization task for robot {body['robot_id']!r} on this agent")
        if body.get("task_id") is not None:
            candidates = [t for t in candidates if t.id == body["task_id"]]
        if not candidates:
            raise RpcError(409, "no categorization task runs on this agent; create one with POST /tasks")
        task = candidates[0]
        return {"task_id": task.id,
                **task.kind.classify(task.learner, {**body, "time_limit_s": self.settings.classify_time_limit_s})}

    def _classify_later(self, body: dict[str, Any], query: zenoh.Query, reply_key: str) -> None:
        """classify of a series: the task is picked here, on the worker, and the recognition runs on
        the classify thread on a copy of the classifier, so that learning never waits for it."""
        try:
            candidates = [t for t in self.tasks.values() if t.kind.classify is not None]
            if body.get("task_id") is not None:
                candidates = [t for t in candidates if t.id == body["task_id"]]
            if not candidates:
                raise RpcError(409, "no categorization task runs on this agent; create one with POST /tasks")
            task = candidates[0]
            check = getattr(task.kind, "check_classify", None)
            if check is not None:
                self._dispatch_error_guard(lambda: check(body))  # range and shape: a 422 before any work
            job = (task.id, task.kind.classify, copy.deepcopy(task.learner), body, query, reply_key, task.learner)
            try:
                self._classify_jobs.put_nowait(job)
            except queue.Full:
                raise RpcError(429, f"{self.settings.classify_queue} classify requests are waiting on agent "
                                    f"{self.agent_id}; try again later", "busy") from None
        except RpcError as exc:
            self._reply(query, reply_key, wire.rpc_reply(error=exc))

    def _dispatch_error_guard(self, fn: Callable[[], Any]) -> Any:
        try:
            return fn()
        except Exception as exc:  # noqa: BLE001
            self._dispatch_error(exc)

    def _classify_loop(self) -> None:
        """The classify thread: one recognition at a time, each bounded in time, and resting after
        each so that it works at most ENACT_CLASSIFY_DUTY of the time (the queue then fills: 429)."""
        limit = self.settings.classify_time_limit_s
        while True:
            job = self._classify_jobs.get()
            if job is None:
                return
            task_id, classify, learner, body, query, reply_key, original = job
            started = time.monotonic()
            try:
                # the copy answers; a novel trial is pooled (provisional categories) by the task's own
                # classifier, on the worker, where everything that changes a learner runs
                answer = self._dispatch_error_guard(lambda: classify(learner, {**body, "time_limit_s": limit, "pool": False}))
                if answer.get("novel") and body.get("series") is not None and hasattr(original, "pool_novel"):
                    answer["provisional"] = self.inbox.run_on_worker(
                        lambda: original.pool_novel(body["series"], answer), 5.0, "agent (pool a novel trial)")
                payload = wire.rpc_reply({"task_id": task_id, **answer})
            except RpcError as exc:
                payload = wire.rpc_reply(error=exc)
            except Exception:  # a bug: answered and logged, the thread goes on
                log.exception("agent: classify failed")
                payload = wire.rpc_reply(error=RpcError(500, "classify failed (logged)"))
            try:
                self._reply(query, reply_key, payload)
            except Exception:  # noqa: BLE001  the querier may be gone (its timeout passed)
                log.debug("classify reply could not be sent", exc_info=True)
            # rest in proportion to the work done: at most ENACT_CLASSIFY_DUTY of the time recognising
            duty, worked = self.settings.classify_duty, min(time.monotonic() - started, limit)
            time.sleep(worked * (1.0 - duty) / duty)

    def _categories(self, body: dict[str, Any]) -> dict[str, Any]:
        """tasks.categories: categories learned online (POST /tasks/{id}/examples, GET .../categories,
        naming a provisional one), with the robot's labelled trials waiting (`labelled`)."""
        task = self._task(body)
        answer = self._category_job(task, body)
        return {"task_id": task.id, **answer, "labelled": task.labelled.summary()}

    def _category_job(self, task: Task, body: dict[str, Any]) -> dict[str, Any]:
        """The one way a category is learned, for REST and for a robot's labelled trials alike: the
        kind checks the request here; the slow storage runs on its own thread and its result is
        adopted back on this worker thread, after which the next label's labelled trials start."""
        if task.kind.categories is None:
            raise RpcError(409, f"task {task.id} ({task.kind.name}) does not learn categories")
        answer, job = task.kind.categories(task.learner, body)
        if job is not None:
            self._category_jobs[task.id] = task

            def adopt_then_next(adopt: Callable[[], Any]) -> None:
                try:
                    adopt()
                finally:
                    if self._category_jobs.get(task.id) is task:
                        del self._category_jobs[task.id]
                    task.labelled.done()
                if self.tasks.get(task.id) is task:
                    self._learn_labelled(task)

            def work() -> None:
                adopt = job()
                if getattr(adopt, "error", None):
                    log.error("task %s: learning category %r failed: %s", task.id, answer.get("accepted"), adopt.error)
                self.inbox.put(("call", "", lambda: adopt_then_next(adopt), None))

            threading.Thread(target=work, name=f"categories-{task.id}", daemon=True).start()
        return answer

    def _learn_labelled(self, task: Task) -> None:
        """On the worker: when the task's classifier is learning no category, the robot's labelled
        trials of the oldest label waiting go to the job POST /tasks/{id}/examples starts
        (services/tasks/labelled.py). A batch the classifier refuses is dropped (`refused`)."""
        while task.labelled.waiting and task.id not in self._category_jobs:
            label, series = task.labelled.next_batch()
            try:
                self._dispatch_error_guard(lambda: self._category_job(
                    task, {"action": "add", "label": label, "series": series}))
            except RpcError as exc:
                if exc.status == 409 and "still being learned" in exc.message:
                    return  # (a job this agent did not start, e.g. before a restore): tried again on its adoption
                log.warning("task %s: the classifier refused the %d labelled trials of %r: %s", task.id,
                            len(series), label, exc.message)
                task.labelled.refuse(label, exc.message)
                continue
            except Exception:  # a bug: logged once per batch, and the batch goes (no retry on every message)
                log.exception("task %s: starting the job of the labelled trials of %r failed", task.id, label)
                task.labelled.refuse(label, "starting their job failed (logged)")
                continue
            task.labelled.started(label)

    def _status(self, _body: dict[str, Any]) -> dict[str, Any]:
        return {"agent_id": self.agent_id, "tasks": self._list({}), "drops": self.drops.as_list(),
                "alive_robots": sorted(self.alive_robots), "rpc_refused": self.rpc_refused,
                "max_tasks": self.settings.max_tasks}
