"""The background roadmap (SamPP 4.5): the PRM that worker slot 0 keeps between queries.

While no race runs, slot 0 grows it in jobs of a bounded budget (build first, then growth up
to a size limit). Once built it is ready, and stays so through scene changes: the worker marks
what a change may touch unknown and answers queries from the rest, valid in the new scene, at
once (a dynamic roadmap); its growth jobs re-check the unknown part (the repair) before they
grow it again. The old rule, not ready until repaired, kept the map of a door whose pillar
moves every 10 queries out of most races (race-bench's switching streams, rrt+prm: p95 on
scara-door 3.5 -> 2.9 ms, p50 on vishard10-two-walls 3.6 -> 2.4 ms). A race may also give a
core to growth (the policy's roadmap_grow job), or query the map once it is ready. A path
another arm found for a query the map could not connect is sent to the map's worker to keep
(`learn`: the pieces it crosses join). The PRM tuner watches the queries' outcomes and
retunes the roadmap's parameters on the worker, which keeps its map, and the map's target
size here: while a ready map is below it, a core that a failed roadmap query freed grows the
map (the policy's refill; a busy client's closed loop leaves no idle time to grow it in).
What the worker reports last is `info`.

Events emitted here: prm_retune {old, new, reason}.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import msgspec
import numpy as np

from metaplanner.constants import (
    TUNER_CONN_DIST_FACTOR,
    TUNER_INITIAL_STATES_RANGE,
    TUNER_MAX_CONN_NUMB_RANGE,
    TUNER_QUERY_CONN_NUMB_RANGE,
    TUNER_RECENT_QUERIES,
    TUNER_TARGET_VERTICES_RANGE,
)
from metaplanner.planning.arms import ArmRegistry
from metaplanner.planning.prm.query import OUT_OF_REACH
from metaplanner.planning.results import Status
from metaplanner.policies.base import Job
from metaplanner.policies.prm_tuner import PrmTuner, QueryOutcome, TuningChange
from metaplanner.race import wire
from metaplanner.race.events import Observers
from metaplanner.race.roadmap_outlook import RoadmapOutlook
from metaplanner.race.slots import ROADMAP_SLOT, JobRun, Slots
from metaplanner.race.wire import ROADMAP_NOT_READY, ROADMAP_REPAIRING

_EMPTY: dict[str, Any] = {"vertices": 0, "edges": 0, "components": 0, "ready": False}


class Background:
    """arm: the roadmap arm (None: no roadmap is kept). params: the supervisor's overrides of
    the arm's parameters (configured, then tuned)."""

    def __init__(
        self,
        arm: str | None,
        params: dict[str, Any],
        registry: ArmRegistry,
        *,
        tune: bool,
        keep_paths: bool = True,
        chunk_ms: float,
        samples: int,
        max_vertices: int,
        slots: Slots,
        observers: Observers,
        rng: np.random.Generator,
    ) -> None:
        self.arm = arm
        self.params = dict(params)
        self.info: dict[str, Any] = dict(_EMPTY)
        self.scene_version = 0  # the supervisor's: a report of another version is no repair
        self.stale_reports = 0
        self.chunk_ms, self.samples, self.max_vertices = chunk_ms, samples, max_vertices
        self._slots, self._obs, self._rng = slots, observers, rng
        self.outlook = RoadmapOutlook(chunk_ms)
        self.tuner: PrmTuner | None = None
        # the size a ready map grows to in race time (the tuner's; 0 without one: idle time only)
        self.target_vertices = 0
        #: what the tuner was told: [connected, told] before its first change and after, and
        #: the latest outcomes (True: connected)
        self.query_outcomes = {"before_tuning": [0, 0], "after_tuning": [0, 0]}
        self.recent_outcomes: deque[bool] = deque(maxlen=TUNER_RECENT_QUERIES)
        self.keep_paths = keep_paths
        self.paths_learned = 0  # paths of other arms sent for the map to keep
        #: the map's worker's acknowledgement of the latest scene update it applied
        self.last_change: dict[str, int] | None = None
        if arm and tune:
            self.tuner = _make_tuner(registry.get(arm).params(self.params).as_dict(), max_vertices)
            self.target_vertices = int(self.tuner.params["target_vertices"])

    @property
    def ready(self) -> bool:
        """Built: a query is answered (from the part no scene change since has touched)."""
        return bool(self.info.get("ready"))

    @property
    def repairing(self) -> bool:
        """Parts near a scene change await their re-check, or no report of the current scene
        version has said otherwise yet."""
        return bool(self.info.get("repairing"))

    # -- jobs ------------------------------------------------------------------------------
    def grow(self, slot: int, race: Any = None) -> JobRun:
        """Send one growth job (build, repair or grow, as the worker's map needs)."""
        assert self.arm is not None
        arm, chunk, samples, limit = self.arm, self.chunk_ms, self.samples, self.max_vertices
        seed = int(self._rng.integers(2**31))
        return self._slots.send_job(
            slot,
            Job("roadmap_grow", arm),
            race,
            lambda jid: wire.RoadmapGrow(
                job=jid, arm=arm, budget_ms=chunk, samples=samples, seed=seed, max_vertices=limit
            ),
        )

    def learn(self, path: list[list[float]]) -> None:
        """A path another arm found for a query the map missed: the map's worker keeps it
        (race/jobs.py checks its states and motions on its own scene) unless keep_paths is
        off. The size limit bounds growth, not these: a kept path is a handful of states
        where the map failed, and the one way to join pieces of a map at its limit."""
        if not self.keep_paths:
            return
        self._to_map(lambda jid, arm: wire.RoadmapLearn(job=jid, arm=arm, path=path))
        self.paths_learned += 1

    def _to_map(self, message: Callable[[str, str], wire.Job]) -> None:
        """A job for the map's worker that answers no query (a kept path, new parameters)."""
        assert self.arm is not None
        arm = self.arm
        self._slots.send_job(
            ROADMAP_SLOT, Job("roadmap_grow", arm), None, lambda jid: message(jid, arm)
        )

    def keep_growing(self, slot: int) -> None:
        """A race gave slot a growth job: a growth job already running there goes on; anything
        else there is cancelled first."""
        s = self._slots[slot]
        if s.running is None or s.running.job.kind != "roadmap_grow":
            self._slots.cancel_slot(slot)
            self.grow(slot)

    def schedule_idle(self) -> None:
        """No race runs: give the roadmap's worker a growth job if it is idle and the map
        wants one (not built, being repaired, or below its size limit)."""
        if self.arm and self._slots.idle(ROADMAP_SLOT) and self._wants_work():
            self.grow(ROADMAP_SLOT)

    def _wants_work(self) -> bool:
        vertices = int(self.info.get("vertices", 0))
        return not self.ready or self.repairing or vertices < self.max_vertices

    @property
    def wants_growth(self) -> bool:
        """A ready map being repaired or below its target size (and the size limit): worth a
        core in race time."""
        target = min(self.target_vertices, self.max_vertices)
        small = int(self.info.get("vertices", 0)) < target
        return bool(self.arm) and self.ready and (self.repairing or small)

    # -- reports ---------------------------------------------------------------------------
    def report(self, result: wire.Result) -> None:
        """A roadmap job's result carries the map's size, readiness and repair, valid for the
        scene version the worker's replica had (result.scene_version): a report from before
        the latest scene change (a job that ran while the update was on its way) says nothing
        of the repair the change needs, so the map counts as being repaired. (Whether it is
        built holds across scenes; a job sent now runs after the update on the worker.)"""
        if result.roadmap is None:
            return
        info = msgspec.structs.asdict(result.roadmap)
        info["scene_version"] = result.scene_version
        if result.scene_version != self.scene_version:
            info["repairing"] = True
            self.stale_reports += 1
        info["stale_reports"] = self.stale_reports
        self.info = info
        growth_ms = result.worker_ms if result.kind == "roadmap_grow" else 0.0
        self.outlook.reported(growth_ms, info["ready"])

    def scene_changed(self, version: int) -> None:
        self.scene_version = version
        if self.arm:
            self.info = {**self.info, "repairing": True}  # until a report of this version

    def scene_applied(self, msg: wire.SceneApplied) -> None:
        """The map's worker applied a scene update: its version and the vertices and edges
        it marked unknown (how much of the map the change hides until the repair)."""
        self.last_change = {
            "scene_version": msg.version,
            "marked_vertices": msg.marked_vertices,
            "marked_edges": msg.marked_edges,
        }

    def worker_lost(self) -> None:
        self.info = dict(_EMPTY)
        self.outlook.worker_lost()

    def observe_query(self, status: Status, query_ms: float, message: str = "") -> None:
        """A roadmap query of a race ended (not cancelled): the tuner may retune. Connected:
        solved; a failure to connect: `infeasible` from the query itself (not "roadmap not
        ready", nor a miss while the map awaited its repair), told here only once another job
        of its race found a path (race/races.py); anything else (a timeout, a refused path)
        says nothing of the parameters. Counted with the tuner off too (all before its first
        change): what the map connects."""
        if status == Status.SOLVED:
            connected = True
        elif self.is_miss(status, message) and ROADMAP_REPAIRING not in message:
            connected = False
        else:
            return
        tuned = self.tuner is not None and bool(self.tuner.history)
        row = self.query_outcomes["after_tuning" if tuned else "before_tuning"]
        row[0] += connected
        row[1] += 1
        self.recent_outcomes.append(connected)
        if self.tuner is None:
            return
        info = self.info
        change = self.tuner.observe(
            QueryOutcome(
                connected,
                query_ms,
                int(info.get("vertices", 0)),
                max(1, int(info.get("components", 1))),
                out_of_reach=OUT_OF_REACH in message,
            )
        )
        if change is not None:
            self._retune(change)

    @staticmethod
    def is_miss(status: Status, message: str) -> bool:
        """A roadmap query that answered and could not connect start and goal (not a map that
        was not ready for the scene)."""
        return status == Status.INFEASIBLE and message != ROADMAP_NOT_READY

    def _retune(self, change: TuningChange) -> None:
        """Send the tuner's new parameters to the roadmap's worker (it keeps its map); the
        target size is the supervisor's own."""
        assert self.arm is not None
        old = self.in_force()
        new = {k: v for k, v in change.new.items() if k != "target_vertices"}
        self.target_vertices = int(change.new.get("target_vertices", self.target_vertices))
        self.params.update(new)
        self._obs.emit("prm_retune", old=old, new=self.in_force(), reason=change.reason)
        if all(change.old.get(k) == v for k, v in new.items()):  # the target alone changed
            return
        self._to_map(lambda jid, arm: wire.RoadmapRetune(job=jid, arm=arm, params=new))

    def in_force(self) -> dict[str, Any]:
        """The worker's parameter overrides, and the target size when a tuner sets one."""
        extra = {"target_vertices": self.target_vertices} if self.tuner else {}
        return {**self.params, **extra}

    def snapshot(self) -> dict[str, Any]:
        return {
            "roadmap": dict(self.info),
            "prm_params": dict(self.params),
            "prm_target_vertices": self.target_vertices if self.tuner else None,
            "prm_queries": {
                **{k: list(v) for k, v in self.query_outcomes.items()},
                "recent": [sum(self.recent_outcomes), len(self.recent_outcomes)],
                "paths_learned": self.paths_learned,
            },
            "prm_tuning": [c.as_dict() for c in self.tuner.history] if self.tuner else [],
            "roadmap_outlook": self.outlook.snapshot() if self.arm else None,
            "roadmap_change": dict(self.last_change) if self.last_change else None,
        }


def _make_tuner(defaults: dict[str, Any], max_vertices: int) -> PrmTuner:
    """The tuner over the roadmap parameters it knows, within constants' ranges (widened to
    take a configured value outside them: the operator's choice is a valid start). The target
    size starts at its floor (below any built map: no growth in race time until queries fail
    to connect) and stops at the background's size limit."""
    tunable = {
        k: defaults[k]
        for k in ("query_conn_numb", "max_conn_dist", "max_conn_numb", "initial_states")
        if k in defaults
    }
    lo, hi = TUNER_TARGET_VERTICES_RANGE
    tunable["target_vertices"] = lo
    dist = tunable.get("max_conn_dist", 1.0)
    bounds = {
        "query_conn_numb": TUNER_QUERY_CONN_NUMB_RANGE,
        "initial_states": TUNER_INITIAL_STATES_RANGE,
        "max_conn_numb": TUNER_MAX_CONN_NUMB_RANGE,
        "max_conn_dist": (max(1.0, dist / TUNER_CONN_DIST_FACTOR), dist * TUNER_CONN_DIST_FACTOR),
        "target_vertices": (lo, max(lo, min(hi, max_vertices))),
    }
    return PrmTuner(
        tunable, {k: (min(bounds[k][0], v), max(bounds[k][1], v)) for k, v in tunable.items()}
    )
