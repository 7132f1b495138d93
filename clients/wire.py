"""The enact wire format, version 1: keys, ids, frames, the per-kind contracts, validation.

docs/protocol.md describes the same for other languages. This module is the one place where the
format is written down in code; the services (simulator, agent, control plane) and the clients
(robot SDK, REST client) all import it, and it imports nothing of theirs: numpy only, OpenCV only
for png/jpeg bodies. It opens no Zenoh session; `zenoh_options` says how every enact session is
configured, and the caller applies it.

Every message is one Zenoh sample whose payload is a *frame*:

    <JSON header, UTF-8, one line> [ b"\\n" <binary body> ]

The header always carries `schema` (1), `seq` (the publisher's counter: it must grow from one
message to the next on a key, or the agent drops the message as `stale_seq`), `stamp` (UNIX
seconds) and `robot`. Sensor frames describe their array with `dtype`, `shape` and `encoding`: `raw` (body is
the C-order little-endian array), `png`/`jpeg` (body is the encoded image) or `json` (no body,
the array is in `values`). Motor and event frames are header-only.

Protocol version 2 adds one frame, the *step frame* (`steps_key`, header `schema` 2): a step's event
and all its sensor samples in one message, the samples' bodies one after the other. A robot speaks
either version (or both, on their own keys); the agent reads both.

Decoding never raises anything but `Rejected`, whose `reason` is one of `REASONS` (a failure
nobody foresaw, e.g. inside OpenCV, becomes `decode_error`); services count rejections per reason
and robot and never pass a rejected message on.

A task kind's contract (`Contract`: its `StreamSpec`s, `MotorSpec`, reward range and event info
fields) is data of this module too, so that a robot written against docs/protocol.md, the agent
that validates its messages and the generated tables of that document agree by construction.
"""

from __future__ import annotations

import functools
import json
import math
import re
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

import numpy as np

SCHEMA = 1
STEP_SCHEMA = 2  # protocol version 2: a step frame carries the event and its samples in one message
PREFIX = "enact/v1"  # the key space's major version: v2 adds a key, it breaks none
PROTOCOLS = (1, 2)
MAX_STEP_SAMPLES = 16  # streams in one step frame

REASONS = (
    "oversized",
    "bad_json",
    "bad_header",
    "bad_version",
    "bad_robot_id",
    "unknown_robot",
    "unknown_stream",
    "missing_stream",
    "bad_encoding",
    "bad_dtype",
    "bad_shape",
    "non_finite",
    "bad_values",
    "bad_reward",
    "stale_seq",
    "stale_episode",
    "decode_error",
    "bad_command",
    "overloaded",
)
DTYPES = ("uint8", "int32", "int64", "float32", "float64")
_WIRE_DTYPES = {name: np.dtype(name).newbyteorder("<") for name in DTYPES}  # the body is little-endian
_DTYPE_NAMES = {np.dtype(name).newbyteorder(order): name for name in DTYPES for order in "<>="}  # either byte order
ENCODINGS = ("raw", "png", "jpeg", "json")
EVENT_TYPES = ("episode_start", "step", "episode_end")


# --- key space -------------------------------------------------------------------------------


def sensor_key(robot: str, stream: str) -> str:
    return f"{PREFIX}/robots/{robot}/sensors/{stream}"


def motor_key(robot: str) -> str:
    return f"{PREFIX}/robots/{robot}/motor"


def events_key(robot: str) -> str:
    return f"{PREFIX}/robots/{robot}/events"


def steps_key(robot: str) -> str:
    """Protocol version 2: one message per step, the event with its sensor samples (a step frame)."""
    return f"{PREFIX}/robots/{robot}/steps"


def robot_token_key(robot: str) -> str:
    return f"{PREFIX}/alive/robots/{robot}"


def agent_token_key(agent: str) -> str:
    return f"{PREFIX}/alive/agents/{agent}"


def sim_token_key(sim: str) -> str:
    return f"{PREFIX}/alive/sims/{sim}"


def agent_rpc_key(agent: str, method: str) -> str:
    return f"{PREFIX}/agents/{agent}/rpc/{method}"


def sim_rpc_key(sim: str, method: str) -> str:
    return f"{PREFIX}/sims/{sim}/rpc/{method}"


ALL_SENSORS = f"{PREFIX}/robots/*/sensors/*"
ALL_EVENTS = f"{PREFIX}/robots/*/events"
ALL_STEPS = f"{PREFIX}/robots/*/steps"
ALL_MOTOR = f"{PREFIX}/robots/*/motor"
ALIVE_ROBOTS = f"{PREFIX}/alive/robots/*"
ALIVE_AGENTS = f"{PREFIX}/alive/agents/*"
ALIVE_SIMS = f"{PREFIX}/alive/sims/*"


def zenoh_options(mode: str = "peer", listen: Iterable[str] = (), connect: Iterable[str] = ()) -> dict[str, Any]:
    """The Zenoh configuration of every enact session, as key -> JSON value (apply each with
    `zenoh.Config.insert_json5(key, json.dumps(value))`).

    Deployments name their peers or router explicitly, so multicast scouting is off. A peer or
    router that is given nowhere to listen listens on a free loopback port.
    """
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"mode must be 'peer', 'client' or 'router', got {mode!r}")
    listen, connect = list(listen), list(connect)
    options: dict[str, Any] = {"mode": mode, "scouting/multicast/enabled": False}
    if listen or mode != "client":
        options["listen/endpoints"] = listen or ["tcp/127.0.0.1:0"]
    if connect:
        options["connect/endpoints"] = connect
    return options


_ASCII_ID = re.compile(r"[A-Za-z0-9._-]{1,64}")


def valid_id(name: str) -> bool:
    """Robot, agent and task ids are one key chunk: no '/', no wildcards, no '$', 1-64 chars
    (letters and digits, '-', '_', '.')."""
    if not isinstance(name, str):
        return False
    if name.isascii():  # the common case, in one regex (an ASCII character is alphanumeric iff [A-Za-z0-9])
        return _ASCII_ID.fullmatch(name) is not None
    return 0 < len(name) <= 64 and all(ch.isalnum() or ch in "-_." for ch in name)


def last_chunk(key: str, index: int = -1) -> str:
    return str(key).split("/")[index]


# --- errors ----------------------------------------------------------------------------------


class Rejected(Exception):
    """A message that must be dropped. `reason` is one of REASONS."""

    def __init__(self, reason: str, detail: str):
        assert reason in REASONS, reason
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


# --- frames ----------------------------------------------------------------------------------


@dataclass
class Sequencer:
    """Per-publisher sequence numbers: one Sequencer for all of a robot's keys keeps each key's
    numbers growing, which is all the agent checks. `Sequencer(n)` starts after n."""

    next_seq: int = 0

    def __call__(self) -> int:
        self.next_seq += 1
        return self.next_seq


def _frame(header: dict[str, Any], body: bytes = b"") -> bytes:
    line = _encode_json(header).encode()
    return line + b"\n" + body if body else line


def split_frame(payload: bytes, max_bytes: int, schema: int = SCHEMA) -> tuple[dict[str, Any], bytes | memoryview]:
    """Parse the header line and check the common fields (`schema`: the one this kind of frame
    carries, 1, or 2 for a step frame). The body is a view into `payload`, not a copy (a camera
    frame is 57 KB). Raises Rejected."""
    if len(payload) > max_bytes:
        raise Rejected("oversized", f"{len(payload)} bytes > limit {max_bytes}")
    newline = payload.find(b"\n")
    line, body = (payload, b"") if newline < 0 else (payload[:newline], memoryview(payload)[newline + 1:])
    try:
        header = _decode_json(line.decode("utf-8"))  # the header is UTF-8 (docs/protocol.md)
    except (ValueError, UnicodeDecodeError) as exc:
        raise Rejected("bad_json", f"header is not JSON: {exc}") from None
    except RecursionError:  # e.g. [[[[...]]]] 100,000 deep: the parser gives up, so do we
        raise Rejected("bad_json", "header is nested too deeply") from None
    if not isinstance(header, dict):
        raise Rejected("bad_json", "header is not a JSON object")
    if header.get("schema") != schema:
        raise Rejected("bad_version", f"schema {header.get('schema')!r}, this kind of frame is schema {schema}")
    for name, kind in (("seq", int), ("stamp", (int, float)), ("robot", str)):
        if not isinstance(header.get(name), kind) or isinstance(header.get(name), bool):
            raise Rejected("bad_header", f"field {name!r} missing or not {getattr(kind, '__name__', 'number')}")
    return header, body


def _decoder(decode: Callable[..., Any]) -> Callable[..., Any]:
    """Make `decode` raise nothing but Rejected: a robot's bytes must never reach a service's
    exception handler, which would log a traceback per message (100 junk frames, 2,000 lines)."""

    @functools.wraps(decode)
    def guarded(*args: Any, **kwargs: Any) -> Any:
        try:
            return decode(*args, **kwargs)
        except Rejected:
            raise
        except RecursionError:
            raise Rejected("bad_json", "nested too deeply") from None
        except Exception as exc:  # noqa: BLE001 - anything else is still the message's fault
            raise Rejected("decode_error", f"{type(exc).__name__}: {exc}") from None

    return guarded


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON")


# One encoder and one decoder for every frame: json.dumps / json.loads with options build a new
# one per call (~5 us of a step's budget).
_encode_json = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
_decode_json = json.JSONDecoder(parse_constant=_refuse_constant).decode


def _int_field(header: dict[str, Any], name: str) -> int:
    value = header.get(name)
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise Rejected("bad_header", f"field {name!r} missing or not a non-negative integer")
    return value


# sensors


@dataclass
class SensorSample:
    robot: str
    stream: str
    episode: int
    step: int
    array: np.ndarray
    seq: int = 0
    stamp: float = 0.0


def _sensor_fields(array: np.ndarray, encoding: str) -> tuple[dict[str, Any], bytes]:
    """A sample's array fields (dtype, shape, encoding, and values for json) and its body."""
    name = _DTYPE_NAMES.get(array.dtype)  # (dtype.name costs ~8 us a call)
    if name is None:
        raise ValueError(f"dtype {array.dtype} is not one of {DTYPES}")
    fields: dict[str, Any] = {"dtype": name, "shape": list(array.shape), "encoding": encoding}
    if encoding == "raw":
        return fields, np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("<")).tobytes()
    if encoding == "json":
        fields["values"] = array.tolist()
        return fields, b""
    if encoding in ("png", "jpeg"):
        import cv2

        bgr = array[..., ::-1] if array.ndim == 3 else array
        ok, buf = cv2.imencode(".png" if encoding == "png" else ".jpg", np.ascontiguousarray(bgr))
        if not ok:
            raise ValueError(f"cannot encode as {encoding}")
        return fields, buf.tobytes()
    raise ValueError(f"encoding {encoding!r} is not one of {ENCODINGS}")


def encode_sensor(
    robot: str,
    stream: str,
    array: np.ndarray,
    *,
    seq: int,
    episode: int,
    step: int,
    encoding: str = "raw",
    stamp: float | None = None,
) -> bytes:
    fields, body = _sensor_fields(np.asarray(array), encoding)
    header = {
        "schema": SCHEMA,
        "seq": seq,
        "stamp": time.time() if stamp is None else stamp,
        "robot": robot,
        "stream": stream,
        "episode": episode,
        "step": step,
        **fields,
    }
    return _frame(header, body)


@_decoder
def decode_sensor(payload: bytes, *, robot: str, stream: str, max_bytes: int) -> SensorSample:
    """Decode a sensor frame received on sensor_key(robot, stream). Raises Rejected."""
    header, body = split_frame(payload, max_bytes)
    if header["robot"] != robot or header.get("stream") != stream:
        raise Rejected("bad_header", "robot/stream in the header differ from the key")
    episode, step = _int_field(header, "episode"), _int_field(header, "step")
    array = _sensor_array(header, body)
    return SensorSample(robot, stream, episode, step, array, header["seq"], float(header["stamp"]))


def _sensor_array(fields: dict[str, Any], body: bytes) -> np.ndarray:
    """The array that a sample's fields (dtype, shape, encoding, values) and body describe."""
    dtype, shape, encoding = fields.get("dtype"), fields.get("shape"), fields.get("encoding", "raw")
    if dtype not in DTYPES:
        raise Rejected("bad_dtype", f"dtype {dtype!r} is not one of {DTYPES}")
    if (
        not isinstance(shape, list)
        or len(shape) > 4
        or not all(isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= 1 << 16 for n in shape)
    ):
        raise Rejected("bad_shape", f"shape {shape!r} is not a list of at most 4 sizes")
    count = math.prod(shape)
    if encoding == "raw":
        wire_dtype = _WIRE_DTYPES[dtype]
        expected = count * wire_dtype.itemsize
        if len(body) != expected:
            raise Rejected("bad_shape", f"body has {len(body)} bytes, shape {shape} of {dtype} needs {expected}")
        array = np.frombuffer(body, dtype=wire_dtype).reshape(shape)
    elif encoding == "json":
        try:
            array = np.asarray(fields.get("values"), dtype=dtype)
        except (TypeError, ValueError, OverflowError):
            raise Rejected("bad_dtype", f"values are not {dtype} numbers") from None
        if list(array.shape) != shape:
            raise Rejected("bad_shape", f"values have shape {list(array.shape)}, header says {shape}")
    elif encoding in ("png", "jpeg"):
        array = _decode_image(body, dtype, shape)
    else:
        raise Rejected("bad_encoding", f"encoding {encoding!r} is not one of {ENCODINGS}")
    if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        raise Rejected("non_finite", "array contains NaN or inf")
    return array


def _cv2() -> Any:
    """OpenCV, with its own stderr logging off: it would print two lines per undecodable image,
    beside the one warning per reason and robot that the services log."""
    import cv2

    global _CV2_QUIET
    if not _CV2_QUIET:
        try:
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
        except AttributeError:  # builds without the logging module
            pass
        _CV2_QUIET = True
    return cv2


_CV2_QUIET = False


def _decode_image(body: bytes, dtype: str, shape: list[int]) -> np.ndarray:
    cv2 = _cv2()

    if dtype != "uint8" or len(shape) not in (2, 3):
        raise Rejected("bad_encoding", "png/jpeg frames must be uint8 (H,W) or (H,W,3)")
    if not body:  # cv2.imdecode raises cv2.error on an empty buffer instead of returning None
        raise Rejected("bad_encoding", "png/jpeg frame without a body")
    try:
        image = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise Rejected("bad_encoding", f"body is not a decodable image: {str(exc).strip()[:200]}") from None
    if image is None:
        raise Rejected("bad_encoding", "body is not a decodable image")
    if image.ndim == 3:
        image = image[..., ::-1]
    if list(image.shape) != shape:
        raise Rejected("bad_shape", f"image is {list(image.shape)}, header says {shape}")
    return np.ascontiguousarray(image)


# motor commands


@dataclass
class MotorCommand:
    robot: str
    episode: int
    step: int  # the observation step this command answers
    body: dict[str, Any] = field(default_factory=dict)  # e.g. {"action": 2}
    seq: int = 0


def encode_motor(robot: str, *, seq: int, episode: int, step: int, task: str, body: dict[str, Any]) -> bytes:
    header = {"schema": SCHEMA, "seq": seq, "stamp": time.time(), "robot": robot, "task": task,
              "episode": episode, "step": step, **body}
    return _frame(header)


_MOTOR_HEADER = {"schema", "seq", "stamp", "robot", "task", "episode", "step"}


@_decoder
def decode_motor(payload: bytes, *, robot: str, max_bytes: int) -> MotorCommand:
    header, _ = split_frame(payload, max_bytes)
    if header["robot"] != robot:
        raise Rejected("bad_header", "robot in the header differs from the key")
    episode, step = _int_field(header, "episode"), _int_field(header, "step")
    body = {k: v for k, v in header.items() if k not in _MOTOR_HEADER}
    return MotorCommand(robot, episode, step, body, header["seq"])


# events


@dataclass
class Event:
    robot: str
    type: str
    episode: int
    step: int
    reward: float = 0.0
    terminated: bool = False
    truncated: bool = False
    info: dict[str, Any] = field(default_factory=dict)
    seq: int = 0
    evaluation: bool = False  # episode_start only: test the policy, learn nothing in this episode
    # step only: the `step` of the motor frame whose command the robot executed to reach this step
    # (real-time robots); None: the one answering step - 1 (lockstep)
    executed: int | None = None


def encode_event(event: Event, *, seq: int) -> bytes:
    return _frame(_event_header(event, seq, SCHEMA))


def _event_header(event: Event, seq: int, schema: int) -> dict[str, Any]:
    header = {
        "schema": schema, "seq": seq, "stamp": time.time(), "robot": event.robot, "type": event.type,
        "episode": event.episode, "step": event.step, "reward": float(event.reward),
        "terminated": bool(event.terminated), "truncated": bool(event.truncated), "info": event.info,
    }
    if event.evaluation:
        header["evaluation"] = True
    if event.executed is not None:
        header["executed"] = int(event.executed)
    return header


@_decoder
def decode_event(payload: bytes, *, robot: str, max_bytes: int) -> Event:
    header, _ = split_frame(payload, max_bytes)
    return _event_of(header, robot)


def _event_of(header: dict[str, Any], robot: str) -> Event:
    """The event that a split header describes (an event frame's, or a step frame's). Raises Rejected."""
    if header["robot"] != robot:
        raise Rejected("bad_header", "robot in the header differs from the key")
    kind = header.get("type")
    if kind not in EVENT_TYPES:
        raise Rejected("bad_header", f"event type {kind!r} is not one of {EVENT_TYPES}")
    episode, step = _int_field(header, "episode"), _int_field(header, "step")
    if kind == "episode_start" and step != 0:
        raise Rejected("bad_header", f"episode_start must be at step 0, got step {step}")
    if kind == "step" and "reward" not in header:  # a step's outcome without its reward: learn nothing
        raise Rejected("bad_header", "field 'reward' is required on step events")
    reward = header.get("reward", 0.0)
    if not isinstance(reward, (int, float)) or isinstance(reward, bool):
        raise Rejected("bad_header", "reward is not a number")
    try:
        reward = float(reward)
    except OverflowError:  # an integer of 400 digits is valid JSON too
        reward = math.inf
    if not math.isfinite(reward):  # 1e999 is valid JSON and parses to inf
        raise Rejected("bad_reward", f"reward {reward!r} is not finite")
    flags = [header.get(name, False) for name in ("terminated", "truncated")]
    if not all(isinstance(flag, bool) for flag in flags):
        raise Rejected("bad_header", "terminated/truncated must be booleans")
    info = header.get("info", {})
    if not isinstance(info, dict):
        raise Rejected("bad_header", "info must be an object")
    if not isinstance(info.get("success", False), bool):  # bool("no") would read as a success
        raise Rejected("bad_header", "info.success must be a boolean")
    evaluation = header.get("evaluation", False)
    if not isinstance(evaluation, bool):
        raise Rejected("bad_header", "evaluation must be a boolean")
    executed = None
    if kind == "step" and header.get("executed") is not None:
        executed = _int_field(header, "executed")
        if executed >= step:
            raise Rejected("bad_header", f"executed {executed} must name an earlier step than {step}")
    return Event(robot, kind, episode, step, reward, flags[0], flags[1], info, header["seq"], evaluation, executed)


# step frames (protocol version 2)


@dataclass
class StepFrame:
    """One step in one message: the event and the samples of its step, each tagged like it."""

    event: Event
    samples: list[SensorSample]


def encode_step(event: Event, sensors: Mapping[str, np.ndarray], *, seq: int,
                encoding: Mapping[str, str] | None = None) -> bytes:
    """A step frame: the event's header fields, `sensors` (one entry per sample: stream, dtype, shape,
    encoding, bytes, and values for json) and the samples' bodies, one after the other in that
    order. An episode_end carries no samples; a step that ends the episode may carry none."""
    header = _event_header(event, seq, STEP_SCHEMA)
    entries, bodies = [], []
    for stream, array in sensors.items():
        fields, body = _sensor_fields(np.asarray(array), (encoding or {}).get(stream, "raw"))
        entries.append({"stream": stream, **fields, "bytes": len(body)})
        bodies.append(body)
    header["sensors"] = entries
    line = _encode_json(header).encode()
    return b"".join([line, b"\n", *bodies])


@_decoder
def decode_step(payload: bytes, *, robot: str, max_bytes: int) -> StepFrame:
    """Decode a step frame received on steps_key(robot). Raises Rejected."""
    header, body = split_frame(payload, max_bytes, schema=STEP_SCHEMA)
    event = _event_of(header, robot)
    entries = header.get("sensors")
    if not isinstance(entries, list) or len(entries) > MAX_STEP_SAMPLES:
        raise Rejected("bad_header", f"field 'sensors' missing or not a list of at most {MAX_STEP_SAMPLES} samples")
    if event.type == "episode_end" and entries:
        raise Rejected("bad_header", "an episode_end carries no samples")
    sizes, names = [], set()
    for entry in entries:
        if not isinstance(entry, dict) or not valid_id(entry.get("stream")):
            raise Rejected("bad_header", "each sample needs a 'stream' name of 1-64 letters, digits, '-', '_', '.'")
        if entry["stream"] in names:
            raise Rejected("bad_header", f"stream {entry['stream']!r} appears twice in one step")
        names.add(entry["stream"])
        sizes.append(_int_field(entry, "bytes"))
        if entry.get("encoding") == "json" and sizes[-1]:
            raise Rejected("bad_header", "a json sample has no body: its 'bytes' is 0")
    if sum(sizes) != len(body):
        raise Rejected("bad_shape", f"body has {len(body)} bytes, the samples' 'bytes' add up to {sum(sizes)}")
    samples, offset = [], 0
    view = memoryview(body)
    for entry, size in zip(entries, sizes):
        array = _sensor_array(entry, view[offset:offset + size])  # no copy: the array reads the payload
        offset += size
        samples.append(SensorSample(robot, entry["stream"], event.episode, event.step, array, event.seq,
                                    float(header["stamp"])))
    return StepFrame(event, samples)


# --- contracts: what a task kind's robot and agent send each other ------------------------------


@dataclass(frozen=True)
class StreamSpec:
    """One sensor stream of a task kind: its name, array shape and the dtypes it may arrive in.

    `shape` entries that are None accept any length on that axis.
    """

    name: str
    shape: tuple[int | None, ...]
    dtypes: tuple[str, ...]
    description: str = ""

    def __post_init__(self) -> None:
        # dtype objects compare and hash cheaply; dtype.name is a slow property on the hot path
        object.__setattr__(self, "_accepted", frozenset(np.dtype(d).newbyteorder("=") for d in self.dtypes))

    def check(self, array: np.ndarray) -> None:
        """Rejected (bad_dtype, bad_shape, non_finite) unless `array` fits this stream."""
        if array.dtype.newbyteorder("=") not in self._accepted:
            raise Rejected("bad_dtype", f"{self.name}: dtype {array.dtype.name}, expected one of {self.dtypes}")
        if len(array.shape) != len(self.shape) or any(
            want is not None and got != want for got, want in zip(array.shape, self.shape)
        ):
            raise Rejected("bad_shape", f"{self.name}: shape {list(array.shape)}, expected {list(self.shape)}")
        if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
            raise Rejected("non_finite", f"{self.name}: contains NaN or inf")


@dataclass(frozen=True)
class MotorSpec:
    """The command fields of a task kind's motor frames: one integer `field` in 0..count-1.

    `names` names the values (index = value) where they have names; a world may accept fewer
    values than `count` (docking without turn actions takes 0..3).
    """

    count: int
    field: str = "action"
    names: tuple[str, ...] = ()
    description: str = ""

    def body(self, action: int) -> dict[str, Any]:
        """The command fields for a learner's action."""
        return {self.field: int(action)}

    def action(self, body: Mapping[str, Any]) -> int:
        """The action a motor frame's fields name; ValueError (a `bad_command`) if none fits."""
        value = body.get(self.field)
        if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)) or not 0 <= value < self.count:
            raise ValueError(f"{self.field} must be an integer in 0..{self.count - 1}, got {value!r}")
        return int(value)


@dataclass(frozen=True)
class InfoField:
    """A field of a step event's `info` object: what a robot may report about an outcome."""

    name: str
    type: str
    description: str
    read_by_agent: bool = False


@dataclass(frozen=True)
class Contract:
    """What the robot side and the agent side of one task kind send each other, as data.

    The robot publishes one sample of every stream in `streams` per step, tagged (episode, step),
    with an event whose `reward` lies in `reward` (inclusive); the agent answers with a motor frame
    whose fields `motor` describes. docs/protocol.md's per-kind tables are generated from this.
    """

    kind: str
    streams: tuple[StreamSpec, ...]
    motor: MotorSpec
    reward: tuple[float, float]
    info: tuple[InfoField, ...] = ()
    description: str = ""
    sees: str = ""  # what the agent's preprocessing makes of the streams: the learner's input

    def stream(self, name: str) -> StreamSpec | None:
        for spec in self.streams:
            if spec.name == name:
                return spec
        return None

    def check_reward(self, reward: float) -> None:
        """Rejected (bad_reward) unless the reward lies in this kind's range."""
        low, high = self.reward
        if not low <= reward <= high:
            raise Rejected("bad_reward", f"reward {reward!r} outside this kind's range [{low:g}, {high:g}]")


# --- RPC (control plane <-> services over Zenoh queryables) ------------------------------------


class RpcError(Exception):
    """An RPC that the callee refused; `status` follows HTTP (404, 409, 422, 501...)."""

    def __init__(self, status: int, message: str, code: str | None = None, detail: Any = None):
        super().__init__(message)
        self.status = status
        self.message = message
        self.code = code  # machine-readable refinement, e.g. "no_task" for a fan-out miss
        self.detail = detail  # structured detail, e.g. the field errors of a 422


def rpc_reply(result: Any = None, error: RpcError | None = None) -> bytes:
    if error is not None:
        return json.dumps({"ok": False, "status": error.status, "error": error.message, "code": error.code,
                           "detail": error.detail}, default=_json_default).encode()
    return json.dumps({"ok": True, "result": result}, default=_json_default).encode()


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
