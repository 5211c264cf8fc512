"""The one typed protocol between the supervisor and its workers, the same over a local pipe
(race/pool.py) and over Zenoh to a worker on another host (adapters/zenoh/workers.py).

Every message is a frozen msgspec Struct in one of two tagged unions (the tag is the field
"type"): `ToWorker` (init, the four job kinds, cancel, scene update, shutdown) and `FromWorker`
(ready, fatal, scene applied, result). Frames are MessagePack. Each side decodes a frame once, at
its edge, into exactly one of these structs; an unknown tag, an unknown field, a missing field or
a value of the wrong type is a `ProtocolError` that names the field, which the reader logs and
skips (it never ends the reader). Nothing here pickles or evaluates. Scene contents travel as
model.schema's ObstacleSpec / MutationSpec, the schema the API and the files use.

The JSON `encode` and `API_VERSION` at the bottom belong to the client API, not to this protocol:
they stay only until their importers (service/, adapters/zenoh/client.py) use
service/messages.py's.
"""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

import msgspec
import numpy as np

from metaplanner.constants import (
    WIRE_MAX_ABS_VALUE,
    WIRE_MAX_BUDGET_MS,
    WIRE_MAX_DOF,
    WIRE_MAX_PATH_STATES,
    WIRE_MAX_TEXT,
)
from metaplanner.model.scene import Mutation, Obstacle
from metaplanner.model.schema import (
    MutationSpec,
    ObstacleSpec,
    mutation_from_spec,
    mutation_to_spec,
    obstacle_from_spec,
    obstacle_to_spec,
)
from metaplanner.planning.results import Status

#: A value of an arm parameter (planning/params.py allows no other types; the arm's parameter
#: set checks its range).
ParamValue = bool | int | float
ParamValues = dict[str, ParamValue]
#: Bounded numbers: NaN and infinities fail the bounds, so none reaches numpy, FCL or a deadline.
Finite = Annotated[float, msgspec.Meta(ge=-WIRE_MAX_ABS_VALUE, le=WIRE_MAX_ABS_VALUE)]
Millis = Annotated[float, msgspec.Meta(ge=0.0, le=WIRE_MAX_BUDGET_MS)]
Budget = Annotated[float, msgspec.Meta(gt=0.0, le=WIRE_MAX_BUDGET_MS)]
Vector = Annotated[list[Finite], msgspec.Meta(max_length=WIRE_MAX_DOF)]
States = Annotated[list[Vector], msgspec.Meta(max_length=WIRE_MAX_PATH_STATES)]
Count = Annotated[int, msgspec.Meta(ge=0)]
Seed = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]
Text = Annotated[str, msgspec.Meta(max_length=WIRE_MAX_TEXT)]


class ProtocolError(ValueError):
    """A frame that is not one of the protocol's messages (the text names the field)."""


class _Message(msgspec.Struct, frozen=True, forbid_unknown_fields=True, tag_field="type"):
    """Base of every message: immutable, unknown fields refused, tagged by "type"."""


# -- supervisor -> worker --------------------------------------------------------------------
class Init(_Message, tag="init"):
    """The first message a worker gets: what to load and the scene replica to start from.
    scenario: the supervisor's name or file; scenario_name: the built-in or file name a worker
    on another host falls back to when that file is not there."""

    worker: Count
    scenario: Text
    scenario_name: Text
    obstacles: list[ObstacleSpec]
    scene_version: int
    roadmap_arm: Text
    roadmap_params: ParamValues = {}


class _Query(_Message):
    """A start and a goal to connect within budget_ms, with a seed of the job's own."""

    job: Text
    arm: Text
    start: Vector
    goal: Vector
    budget_ms: Budget
    seed: Seed


class Solve(_Query, tag="solve"):
    """One single-query run of `arm` (a fresh planner; params override its defaults)."""

    params: ParamValues = {}


class RoadmapQuery(_Query, tag="roadmap_query"):
    """A query on the worker's background roadmap (roadmap arm `arm`)."""


class RoadmapGrow(_Message, tag="roadmap_grow"):
    """Build, repair or grow the background roadmap for at most budget_ms. A grow draws at
    most the samples that keep the map within max_vertices (None: no limit): the supervisor's
    view of the map can lag the worker's (a report from before a scene change), so the limit
    is held where the map is."""

    job: Text
    arm: Text
    budget_ms: Budget
    samples: Annotated[int, msgspec.Meta(ge=1, le=1_000_000)]
    seed: Seed
    max_vertices: Annotated[int, msgspec.Meta(ge=1, le=100_000_000)] | None = None


class RoadmapRetune(_Message, tag="roadmap_retune"):
    """New roadmap parameters (the PRM tuner's); the map is kept."""

    job: Text
    arm: Text
    params: ParamValues


class RoadmapLearn(_Message, tag="roadmap_learn"):
    """A path another arm found for a query the map missed: the map keeps it."""

    job: Text
    arm: Text
    path: States


class Cancel(_Message, tag="cancel"):
    job: Text


class SceneUpdate(_Message, tag="scene"):
    """Mutations to apply in order; `version` is the supervisor's version after them."""

    mutations: list[MutationSpec]
    version: int


class Shutdown(_Message, tag="shutdown"):
    pass


Job = Solve | RoadmapQuery | RoadmapGrow | RoadmapRetune | RoadmapLearn
ToWorker = (
    Init
    | Solve
    | RoadmapQuery
    | RoadmapGrow
    | RoadmapRetune
    | RoadmapLearn
    | Cancel
    | SceneUpdate
    | Shutdown
)
JobKind = Literal["solve", "roadmap_query", "roadmap_grow", "roadmap_retune", "roadmap_learn"]


def job_kind(job: Job) -> JobKind:
    """A job message's kind is its tag."""
    return job.__struct_config__.tag  # type: ignore[return-value]


# -- worker -> supervisor --------------------------------------------------------------------
class Ready(_Message, tag="ready"):
    worker: Count
    pid: int | None
    scene_version: int


class Fatal(_Message, tag="fatal"):
    """The worker cannot go on (it could not start, or a scene update failed); it then ends."""

    message: Text


#: A roadmap query's message when the worker's map is not built yet (status infeasible): not
#: a failure to connect (the PRM tuner ignores it).
ROADMAP_NOT_READY = "roadmap not ready"
#: Ends a roadmap query's miss while parts of the map near a scene change still await their
#: re-check (queries skip them): the miss may be the repair's, not the parameters' (the PRM
#: tuner ignores it; the path a solve then finds is kept all the same).
ROADMAP_REPAIRING = " (parts of the map near a scene change await their re-check)"


class SceneApplied(_Message, tag="scene_applied"):
    """A scene update applied; marked: roadmap vertices and edges to re-check."""

    version: int
    marked_vertices: Count = 0
    marked_edges: Count = 0


class RoadmapInfo(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The background roadmap's size and readiness (sent with every roadmap job's result).
    ready: built, so it answers queries; repairing: vertices and edges near a scene change
    await their re-check, and queries skip them until then (the rest of the map is valid in
    the replica's scene)."""

    vertices: Count = 0
    edges: Count = 0
    components: Count = 0
    ready: bool = False
    repairing: bool = False
    memory_bytes: Count = 0
    params: ParamValues = {}


class SolveReport(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A solve or roadmap query (planning.results.PlanResult's figures); `path` is empty
    unless the status is solved. Lengths are None when there is no path."""

    path: States
    solve_time_ms: Millis
    total_time_ms: Millis
    postprocess_time_ms: Millis
    build_time_ms: Millis | None
    query_time_ms: Millis | None
    state_checks: Count
    motion_checks: Count
    path_length_norm: Finite | None
    rejected_paths: Count
    seed: Seed


class GrowthReport(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One background roadmap job: which stage ran and what it did."""

    stage: Literal["build", "grow", "repair", "retune", "learn"]
    solve_time_ms: Millis = 0.0
    stop_reason: Text = ""
    repair_ms: Millis | None = None
    vertices_dropped: Count = 0
    edges_dropped: Count = 0


class Result(_Message, tag="result"):
    """Exactly one per job, whatever happened to it (solved, failed, cancelled before or while
    it ran). worker_ms: from the job's start to its end on the worker; queued_ms: from its
    arrival at the worker to its start. scene_version: the replica's version it ran against."""

    job: Text
    kind: JobKind
    status: Status
    arm: Text = ""
    message: Text = ""
    worker_ms: Millis = 0.0
    queued_ms: Millis = 0.0
    scene_version: int = -1
    solve: SolveReport | None = None
    growth: GrowthReport | None = None
    roadmap: RoadmapInfo | None = None


FromWorker = Ready | Fatal | SceneApplied | Result


# -- framing ---------------------------------------------------------------------------------
def _plain(obj: Any) -> Any:
    """numpy scalars and arrays as the numbers and lists they hold."""
    if isinstance(obj, np.generic | np.ndarray):
        return obj.tolist()
    raise NotImplementedError(f"cannot send a {type(obj).__name__} to a worker")


_encoder = msgspec.msgpack.Encoder(enc_hook=_plain)
_to_worker = msgspec.msgpack.Decoder(ToWorker)
_from_worker = msgspec.msgpack.Decoder(FromWorker)


def pack(msg: ToWorker | FromWorker) -> bytes:
    """One frame (MessagePack)."""
    return _encoder.encode(msg)


def unpack_to_worker(data: bytes) -> ToWorker:
    """A frame the worker reads; ProtocolError if it is not a ToWorker message."""
    return _unpack(_to_worker, data)


def unpack_from_worker(data: bytes) -> FromWorker:
    """A frame the supervisor reads; ProtocolError if it is not a FromWorker message."""
    return _unpack(_from_worker, data)


def _unpack(decoder: msgspec.msgpack.Decoder, data: bytes) -> Any:
    try:
        return decoder.decode(data)
    except msgspec.DecodeError as e:  # ValidationError included: it names the field
        raise ProtocolError(str(e)) from None


# -- scene contents as plain data (the service and the dashboard use these) ---------------------
def obstacle_to_data(o: Obstacle) -> dict[str, Any]:
    return msgspec.to_builtins(obstacle_to_spec(o))


def obstacle_from_data(d: Any) -> Obstacle:
    return obstacle_from_spec(msgspec.convert(d, ObstacleSpec))


def mutation_to_data(m: Mutation) -> dict[str, Any]:
    return msgspec.to_builtins(mutation_to_spec(m))


def mutation_from_data(d: Any) -> Mutation:
    return mutation_from_spec(msgspec.convert(d, MutationSpec))


# -- the client API's JSON (moving to service/messages.py; not part of the worker protocol) -----
#: Version of the client API carried in every API message as "api".
API_VERSION = 1


def encode(msg: dict[str, Any]) -> bytes:
    """An API message as compact JSON (no NaN)."""
    return json.dumps(msg, allow_nan=False, separators=(",", ":")).encode()
