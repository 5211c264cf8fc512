"""Schemas of every message of the daemon's API (msgspec), and the validation that turns a
payload into a typed request or an `Invalid` naming the field.

Every struct is frozen and rejects unknown fields. Requests may carry `"api": 1` (any other
value is rejected); replies and published messages always carry it. Payloads are JSON,
at most `MAX_PAYLOAD_BYTES` and nested at most `MAX_JSON_DEPTH` deep (checked on the raw
bytes before anything parses them); NaN and infinities are rejected (they are not JSON, and a
number that overflows a double is "out of range"); every number of a shape or pose is bounded
by model/schema.py. Nothing is pickled or evaluated.
The key space and examples are in the README's API section.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Literal, TypeVar

import msgspec
import numpy as np

from metaplanner import constants as C

# The API's limits live in constants.py (service section); re-exported here for its users.
from metaplanner.constants import API_VERSION as API_VERSION
from metaplanner.constants import DEFAULT_DEADLINE_MS as DEFAULT_DEADLINE_MS
from metaplanner.constants import DEFAULT_TRIGGER_DEADLINE_MS as DEFAULT_TRIGGER_DEADLINE_MS
from metaplanner.constants import MAX_DEADLINE_MS as MAX_DEADLINE_MS
from metaplanner.constants import MAX_DOF as MAX_DOF
from metaplanner.constants import MAX_ID_CHARS as MAX_ID_CHARS
from metaplanner.constants import MAX_PAYLOAD_BYTES as MAX_PAYLOAD_BYTES
from metaplanner.model.robot import Robot
from metaplanner.model.scene import Mutation, Obstacle
from metaplanner.model.schema import (
    Id,
    MutationSpec,
    ObstacleSpec,
    ShapeSpec,
    Struct,
    mutation_from_spec,
    obstacle_to_spec,
    split_error,
    type_at,
)
from metaplanner.planning.results import Status
from metaplanner.policies.allocation import FixedPolicy, RrtPrmPolicy, make_policy

ApiVersion = Literal[1]
Configuration = Annotated[list[float], msgspec.Meta(min_length=1, max_length=MAX_DOF)]
DeadlineMs = Annotated[float, msgspec.Meta(gt=0.0, le=MAX_DEADLINE_MS)]


class Invalid(Exception):
    """A message that cannot be served: the status to reply with and a message that names
    the field (e.g. "start[1]: must be finite")."""

    def __init__(self, message: str, status: Status = Status.INVALID_REQUEST) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


class _Message(Struct, kw_only=True):
    api: ApiVersion = API_VERSION


class _Reply(Struct, kw_only=True):
    """Base of replies and published messages: `api` is always present."""

    api: ApiVersion


# -- requests --------------------------------------------------------------------------------
class PlanRequestMsg(_Message):
    """`<ns>/plan` query. deadline_ms: planning budget [ms], default 1000."""

    start: Configuration
    goal: Configuration
    deadline_ms: DeadlineMs | None = None
    id: Id = ""
    policy: Annotated[str, msgspec.Meta(min_length=1, max_length=200)] | None = None


class TriggerMsg(_Message):
    """`<ns>/trigger` put: the door controller's current start and goal (SamPP section 5)."""

    start: Configuration
    goal: Configuration
    id: Id = ""
    deadline_ms: DeadlineMs | None = None


class SceneOpMsg(MutationSpec, kw_only=True):
    """One scene mutation (model.schema.MutationSpec), optionally carrying "api"."""

    api: ApiVersion = API_VERSION


SceneUpdateMsg = (
    SceneOpMsg | Annotated[list[SceneOpMsg], msgspec.Meta(max_length=C.MAX_UPDATE_MUTATIONS)]
)


class EmptyRequestMsg(_Message):
    """`<ns>/scene` and `<ns>/stats` queries: no payload, `{}` or `{"api": 1}`."""


# -- tracked obstacles and guidance (issue 11; service/observations.py, service/guidance.py) --
Coordinate = Annotated[float, msgspec.Meta(ge=-C.MAX_COORD_M, le=C.MAX_COORD_M)]


class ObservationMsg(Struct, kw_only=True):
    """One sighting of a tracked obstacle: position [m], sigma [m] (per-axis standard deviation
    of the position), stamp [s] (the sender's clock), shape (required for a new id)."""

    id: Annotated[str, msgspec.Meta(min_length=1, max_length=MAX_ID_CHARS)]
    position: tuple[Coordinate, Coordinate, Coordinate]
    sigma: Annotated[float, msgspec.Meta(gt=0.0, le=C.MAX_SIGMA_M)]
    stamp: Annotated[float, msgspec.Meta(ge=-C.MAX_STAMP_S, le=C.MAX_STAMP_S)]
    shape: ShapeSpec | None = None


class ObservationsMsg(_Message):
    """`<ns>/observations` put: noisy observations of tracked obstacles."""

    observations: Annotated[
        list[ObservationMsg], msgspec.Meta(min_length=1, max_length=C.MAX_OBSERVATIONS)
    ]


class GuidanceRequestMsg(_Message):
    """`<ns>/guidance` query: the door's current configuration."""

    q: Configuration


# -- replies and published messages ----------------------------------------------------------
StatusName = Literal[
    "solved", "timeout", "infeasible", "invalid_request", "start_in_collision",
    "goal_in_collision", "out_of_bounds", "internal_error", "busy",
]  # fmt: skip


class PlanReplyMsg(_Reply, omit_defaults=True):
    """Reply to `<ns>/plan`. time_ms: from the start of the race to the reply [ms]; tried:
    what each core ran for this query ({arm, worker}). daemon_ms: from the daemon's handler
    receiving the query to its reply [ms]; the rest of a client's round trip is the transport
    and the client's own process (so a late reply tells where it was late)."""

    status: StatusName
    path: list[list[float]]
    planner: str | None
    time_ms: float
    scene_version: int
    id: str
    error: str | None = None
    tried: list[dict[str, Any]] = msgspec.field(default_factory=list)
    daemon_ms: float | None = None


class RobotMsg(Struct):
    name: str
    dof: int
    joint_names: list[str]
    lower: list[float]
    upper: list[float]


class SceneReplyMsg(_Reply):
    """Reply to `<ns>/scene`."""

    scenario: str
    robot: RobotMsg
    start: list[float]
    goal: list[float]
    obstacles: list[ObstacleSpec]
    scene_version: int


class SceneUpdateReplyMsg(_Reply, omit_defaults=True):
    """Reply to a `<ns>/scene/update` query (the acknowledged form of the put)."""

    status: Literal["applied", "invalid_request", "internal_error", "busy"]
    scene_version: int
    error: str | None = None


class PathMsg(_Reply):
    """Published on `<ns>/path`. reason: "trigger" (a new start / goal) or "scene_change"
    (the previous path collides with the new scene). time_ms: planning time [ms];
    latency_ms: from the trigger's (or scene change's) arrival to publication [ms]."""

    path: list[list[float]]
    planner: str | None
    scene_version: int
    trigger_id: str
    time_ms: float
    latency_ms: float
    reason: Literal["trigger", "scene_change"]
    force: list[float]  # the guidance force at the trigger's start [N or N m per joint]


class GuidanceReplyMsg(_Reply, omit_defaults=True):
    """Reply to `<ns>/guidance`. force: one value per joint [N or N m], zero unless ok;
    path_scene_version: the scene version the path was validated against (null without a
    path); distance_to_path: weighted-L1 distance from q to the path (null without one)."""

    status: Literal["ok", "no_path", "invalid_request", "internal_error", "busy"]
    force: list[float]
    path_scene_version: int | None
    distance_to_path: float | None
    error: str | None = None


class ErrorReplyMsg(_Reply):
    """Reply to a `<ns>/scene` or `<ns>/stats` query that could not be served."""

    status: Literal["invalid_request", "internal_error", "busy"]
    error: str


class StatsReplyMsg(_Reply):
    """Reply to `<ns>/stats` (see the README's API section for the fields)."""

    scenario: str
    policy: str
    scene_version: int
    arms: dict[str, Any]
    allocation: dict[str, Any]
    prm: dict[str, Any]
    workers: list[dict[str, Any]]
    counters: dict[str, Any]
    triggers: dict[str, Any]
    supervisor: dict[str, Any]
    recent_errors: list[dict[str, Any]]
    tracks: dict[str, Any]  # tracked obstacles (service/observations.py)
    guidance: dict[str, Any]  # the guidance key's configuration and counters


# -- decoding --------------------------------------------------------------------------------
T = TypeVar("T")


def _valid_fields(tp: Any, loc: str) -> str:
    st = type_at(tp, loc)
    if isinstance(st, tuple):  # a shape: the fields of each kind
        return "; ".join(
            f"kind {s.__struct_config__.tag!r}: {', '.join(s.__struct_fields__)}" for s in st
        )
    if isinstance(st, type) and issubclass(st, msgspec.Struct):
        return ", ".join(st.__struct_fields__)
    return "see the README's API section"


def _json_path(loc: str) -> str:
    """msgspec's "$.start[0]" -> "start[0]"; "$" -> "payload"."""
    p = loc.removeprefix("$").removeprefix(".")
    return p or "payload"


def _explain(e: msgspec.ValidationError, tp: Any) -> str:
    msg, loc = split_error(e)
    if msg.startswith("Object contains unknown field"):
        return (
            f"{_json_path(loc)}: {msg[0].lower()}{msg[1:]}; valid fields: {_valid_fields(tp, loc)}"
        )
    path = loc.removeprefix("$").removeprefix(".")
    named = re.match(r"^([A-Za-z_]\w*(?:\[\d+\])*): ", msg)
    if named:  # a ValueError from __post_init__ names its field relative to the struct
        field = f"{path}.{named.group(1)}" if path else named.group(1)
        return f"{field}: {msg[named.end() :]}"
    if path == "api":
        return f"api: must be {API_VERSION} (this daemon speaks API version {API_VERSION})"
    return f"{path or 'payload'}: {msg[0].lower()}{msg[1:]}" if msg else (path or "payload")


def _non_finite_path(obj: Any, path: str = "") -> str | None:
    if isinstance(obj, float) and not math.isfinite(obj):
        return path or "payload"
    if isinstance(obj, dict):
        for k, v in obj.items():
            p = _non_finite_path(v, f"{path}.{k}" if path else str(k))
            if p:
                return p
    if isinstance(obj, list):
        for i, v in enumerate(obj):
            p = _non_finite_path(v, f"{path}[{i}]")
            if p:
                return p
    return None


def payload_bytes(payload: bytes | bytearray | memoryview | str | None) -> bytes:
    if payload is None:
        return b""
    if isinstance(payload, str):
        return payload.encode()
    return bytes(payload)


#: A payload that failed validation is parsed again by Python's json (which accepts NaN
#: literals) to name a non-finite field or read its id only up to this size [bytes]: that
#: parser holds the GIL, about 1 ms per 10 kB of huge numbers, in a transport callback.
REPARSE_BYTES = 64 * 1024
_OPEN = np.zeros(256, dtype=np.int8)
_OPEN[[ord("["), ord("{")]] = 1
_OPEN[[ord("]"), ord("}")]] = -1


def json_depth(data: bytes) -> int:
    """Deepest nesting of arrays and objects in a JSON text, from its bytes alone (brackets
    inside strings do not count; for text that is not JSON, an upper bound of sorts). In
    numpy only: it runs in a transport callback, where a regex over a 120 kB hostile payload
    held the GIL for 20 ms; this takes a few ms, mostly outside the GIL, and never recurses."""
    opens = data.count(b"[") + data.count(b"{")
    if opens <= 1:
        return opens
    b = np.frombuffer(data, dtype=np.uint8)
    steps = _OPEN[b]
    if b'"' in data:
        steps[_in_strings(b, b"\\" in data)] = 0
    return int(np.cumsum(steps, dtype=np.int32).max(initial=0))


def _in_strings(b: np.ndarray, backslashes: bool) -> np.ndarray:
    """Where the bytes of a JSON text are inside a string: a quote toggles unless an odd run
    of backslashes precedes it."""
    quotes = np.flatnonzero(b == ord('"'))
    if backslashes:
        plain = np.where(b != ord("\\"), np.arange(b.size, dtype=np.int32), -1)
        last_plain = np.maximum.accumulate(plain)
        before = np.maximum(quotes - 1, 0)
        run = np.where(quotes > 0, before - last_plain[before], 0)
        quotes = quotes[run % 2 == 0]
    toggles = np.zeros(b.size, dtype=np.int8)
    toggles[quotes] = 1
    return (np.cumsum(toggles, dtype=np.int32) & 1).astype(bool)


def _check_bytes(data: bytes) -> None:
    """What is refused before any parser sees the bytes: the size, the nesting depth, and a
    payload of many huge numbers (each costs the parser's slow path)."""
    if len(data) > MAX_PAYLOAD_BYTES:
        raise Invalid(
            f"payload: {len(data)} bytes exceeds the limit of {MAX_PAYLOAD_BYTES} bytes (1 MiB)"
        )
    opens = data.count(b"[") + data.count(b"{")
    if opens > C.MAX_JSON_DEPTH and json_depth(data) > C.MAX_JSON_DEPTH:
        raise Invalid(
            f"payload: nested deeper than {C.MAX_JSON_DEPTH} levels of arrays and objects"
        )
    if data.count(b"e") + data.count(b"E") > C.MAX_HUGE_NUMBERS:
        huge = huge_numbers(data)
        if huge > C.MAX_HUGE_NUMBERS:
            raise Invalid(
                f"payload: {huge} numbers of magnitude 1e100 or more (at most "
                f"{C.MAX_HUGE_NUMBERS}; no field of the API takes one)"
            )


def huge_numbers(data: bytes) -> int:
    """How many numbers outside strings are written with a decimal exponent of +100 or more
    (a digit or point, e or E, an optional +, then three digits not led by 0, or four)."""
    b = np.frombuffer(data, dtype=np.uint8)
    n = b.size
    e = np.flatnonzero((b | 0x20) == ord("e"))
    e = e[(e > 0) & (e < n - 4)]
    before = b[e - 1]
    e = e[(before - ord("0") <= 9) | (before == ord("."))]
    j = e + 1 + (b[e + 1] == ord("+"))
    digit = [b[np.minimum(j + k, n - 1)] - ord("0") <= 9 for k in range(4)]
    three = digit[0] & digit[1] & digit[2]
    e = e[three & ((b[j] != ord("0")) | digit[3])]
    if e.size and b'"' in data:
        e = e[~_in_strings(b, b"\\" in data)[e]]
    return int(e.size)


def decode(payload: bytes | None, tp: type[T], *, allow_empty: bool = False) -> T:
    """Parse and validate one payload as `tp`; raises Invalid naming the field. Size and
    nesting depth are checked before any parser sees the bytes."""
    data = payload_bytes(payload)
    _check_bytes(data)
    if not data.strip():
        if allow_empty:
            data = b"{}"
        else:
            raise Invalid("payload: empty; expected a JSON object (see the README's API section)")
    try:
        return msgspec.json.decode(data, type=tp)
    except msgspec.ValidationError as e:
        raise Invalid(_explain(e, tp)) from None
    except msgspec.DecodeError as e:
        raise Invalid(_not_json(data, e)) from None


def _not_json(data: bytes, e: Exception) -> str:
    """Say where a NaN / Infinity is, when that is what made the payload invalid JSON."""
    where = _non_finite_path(_lenient(data))
    if where:
        return f"{where}: must be finite (NaN and Infinity are not JSON numbers)"
    return f"payload: not valid JSON ({e})"


def _lenient(data: bytes) -> Any:
    """The payload through Python's json, which accepts NaN literals, for an error message or
    an id: None when it does not parse or is over REPARSE_BYTES (that parser holds the GIL)."""
    if len(data) > REPARSE_BYTES:
        return None
    try:
        return json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None


class _RequestId(msgspec.Struct):
    id: Any = None


def request_id(payload: bytes | None) -> str:
    """The "id" of a request that failed validation, if one can be read (for the reply):
    msgspec reads it and skips the rest; only a payload that is not strict JSON (a NaN
    literal) and at most REPARSE_BYTES long is parsed again by Python's json."""
    data = payload_bytes(payload)
    try:
        _check_bytes(data)
        rid = msgspec.json.decode(data, type=_RequestId).id if data else None
    except msgspec.DecodeError:
        obj = _lenient(data)
        rid = obj.get("id") if isinstance(obj, dict) else None
    except (Invalid, msgspec.ValidationError):
        return ""
    return rid if isinstance(rid, str) and len(rid) <= MAX_ID_CHARS else ""


# -- checks that need the robot --------------------------------------------------------------
def check_configuration(robot: Robot, name: str, q: Sequence[float]) -> tuple[float, ...]:
    """Dimension, finiteness and joint limits of one configuration; raises Invalid with
    status invalid_request or out_of_bounds, naming the field and the joint."""
    if len(q) != robot.dof:
        raise Invalid(
            f"{name}: expected {robot.dof} values (joints {', '.join(robot.joint_names)}), got {len(q)}"
        )
    _, bad = _first_non_finite(q)
    if bad is not None:
        raise Invalid(f"{name}[{bad}]: must be finite")
    arr = np.asarray(q, dtype=float)
    out = np.flatnonzero((arr < robot.lower - 1e-12) | (arr > robot.upper + 1e-12))
    if len(out):
        k = int(out[0])
        raise Invalid(
            f"{name}[{k}]: joint {robot.joint_names[k]!r} = {arr[k]:.6g} outside [{robot.lower[k]:.6g}, {robot.upper[k]:.6g}]",
            Status.OUT_OF_BOUNDS,
        )
    return tuple(float(v) for v in arr)


def _first_non_finite(q: Sequence[float]) -> tuple[float, int | None]:
    for i, v in enumerate(q):
        if not math.isfinite(v):
            return v, i
    return 0.0, None


def check_policy(spec: str, arms: Sequence[str], roadmap_arm: str | None) -> None:
    """A request's `policy` against the daemon's portfolio, before any race: the form must
    parse and every arm it names must be one of the single-query arms the daemon races (issue
    12 finding 2: `fixed:NoSuchArm` used to wait out its whole deadline). Raises Invalid."""
    try:
        policy = make_policy(spec)
    except ValueError as e:
        raise Invalid(f"policy: {e}") from None
    named = (
        policy.arms
        if isinstance(policy, FixedPolicy)
        else (policy.rrt_arm,)
        if isinstance(policy, RrtPrmPolicy)
        else ()
    )
    missing = [a for a in named if a not in arms]
    if missing:
        roadmap = (
            f"; {roadmap_arm} is the background roadmap arm, not a single-query arm"
            if roadmap_arm in missing
            else ""
        )
        raise Invalid(
            f"policy: {spec!r} names arm(s) this daemon does not race: {', '.join(missing)}; "
            f"its single-query arms: {', '.join(arms) or '(none)'}{roadmap}"
        )


# -- conversions -----------------------------------------------------------------------------
def mutations_from_msg(msg: SceneOpMsg | list[SceneOpMsg]) -> list[Mutation]:
    """Typed mutations, in order; raises Invalid naming the operation's index."""
    ops = msg if isinstance(msg, list) else [msg]
    if not ops:
        raise Invalid("payload: an empty list; expected at least one mutation")
    out: list[Mutation] = []
    for i, op in enumerate(ops):
        where = f"[{i}]" if isinstance(msg, list) else ""
        try:
            out.append(mutation_from_spec(op))
        except ValueError as e:
            raise Invalid(f"{where or 'payload'}: {e}") from None
    return out


def encode(msg: Any) -> bytes:
    """The API's JSON (compact, UTF-8) of plain data; NaN or infinity anywhere raises
    ValueError (JSON has no such numbers, and msgspec would write null)."""
    return json.dumps(msg, allow_nan=False, separators=(",", ":")).encode()


def to_bytes(msg: msgspec.Struct) -> bytes:
    """Encode a reply; NaN or infinity anywhere is an error (never silently null)."""
    return encode(msgspec.to_builtins(msg))


def obstacle_to_msg(o: Obstacle) -> dict[str, Any]:
    """An obstacle as the API shows it ({id, shape, pose}, model.schema.ObstacleSpec)."""
    return msgspec.to_builtins(obstacle_to_spec(o))


@dataclass(frozen=True)
class Checked:
    """A request's start and goal after the robot checks."""

    start: tuple[float, ...]
    goal: tuple[float, ...]


def check_query(robot: Robot, start: Sequence[float], goal: Sequence[float]) -> Checked:
    return Checked(
        check_configuration(robot, "start", start), check_configuration(robot, "goal", goal)
    )
