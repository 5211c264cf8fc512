"""What a worker does with each job: its scene replica, its collision world, the background
roadmap it may hold, and one typed Result per job (race/wire.py). The worker process's loop
(race/worker.py) feeds it; the tests drive it directly, in process.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import msgspec
import numpy as np

from metaplanner.constants import CERTIFY_MAX_STATES
from metaplanner.model.scene import Mutation, MutationOp, Scene
from metaplanner.model.schema import mutation_from_spec, obstacle_from_spec
from metaplanner.planning import certify
from metaplanner.planning.cancel import CancelToken, Stop
from metaplanner.planning.prm.graph import load_index
from metaplanner.planning.prm.repair import affected, displacement_bound
from metaplanner.planning.results import PlanResult, Status
from metaplanner.planning.solving import solve
from metaplanner.planning.world import World
from metaplanner.race.environment import RaceEnvironment
from metaplanner.race.wire import (
    ROADMAP_NOT_READY,
    ROADMAP_REPAIRING,
    GrowthReport,
    Init,
    Job,
    JobKind,
    Result,
    RoadmapGrow,
    RoadmapInfo,
    RoadmapLearn,
    RoadmapQuery,
    RoadmapRetune,
    SceneApplied,
    SceneUpdate,
    Solve,
    SolveReport,
)

log = logging.getLogger(__name__)

#: The World calls a cancelled solve job stops at (planning/world.py's checks).
_CHECKS = (
    "is_valid",
    "validity",
    "first_invalid",
    "all_valid",
    "check_motion",
    "check_motions",
    "check_path_dense",
)


class JobCancelled(Exception):
    """Raised by a cancelled job's world at its next check: unwinds the planner at once."""


class CancellableWorld:
    """The collision world as a solve job sees it. A planner polls its cancel token once per
    iteration, but one iteration can hold many checks (a connect step of a bidirectional tree,
    OMPL's extensions, the shortcut and the certified check after a path is found); this
    world refuses every check once the token is tripped, so a loser stops within one check
    (or one batch of the certified check). Used for single-query solves and for a roadmap
    query's own checks (its start and goal, the path's shortcut and proof): a roadmap query
    changes the map only by dropping an edge its proof refused, whole, and by marking valid
    the unknown edges of its path once their batch checked free; growth, repair and
    kept paths stop at their own batch boundaries, so the map is never left half-updated."""

    def __init__(self, world: World, token: CancelToken) -> None:
        self._world = world
        for name in _CHECKS:
            fn = getattr(world, name, None)
            if fn is not None:
                setattr(self, name, _guarded(fn, token))
        own = getattr(world, "certifier", None)
        if own is not None:  # certify.path_free asks the world for its certifier
            self.certifier = lambda: _GuardedCertifier(own(), token)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)


class _GuardedCertifier:
    """The world's certifier, stopping between batches once the token is tripped: a refused
    path's proof ran 200-420 ms after its race was won (vishard10, BiRRT-vis and the roadmap
    query), holding the core the next race's job waited for."""

    def __init__(self, certifier: Any, token: CancelToken) -> None:
        self._certifier, self._token = certifier, token

    def path_free(self, path: np.ndarray, max_states: int = CERTIFY_MAX_STATES) -> bool:
        token = self._token
        if token.cancelled:
            raise JobCancelled
        ok = self._certifier.path_free(path, max_states, lambda: token.cancelled)
        if token.cancelled:
            raise JobCancelled
        return ok

    def __getattr__(self, name: str) -> Any:
        return getattr(self._certifier, name)


def _guarded(fn: Any, token: CancelToken) -> Any:
    def check(*args: Any, **kwargs: Any) -> Any:
        if token.cancelled:
            raise JobCancelled
        return fn(*args, **kwargs)

    return check


class WorkerState:
    """Everything one worker owns. `run` turns one job into one Result; `apply_scene` keeps
    the replica in step with the supervisor's scene."""

    def __init__(self, init: Init, env: RaceEnvironment) -> None:
        self.index = init.worker
        self.env = env
        self.scenario = env.scenario
        self.scene = Scene(
            [obstacle_from_spec(o) for o in init.obstacles], version=init.scene_version
        )
        self.world: World = env.world_for(self.scene)
        self.registry = env.registry
        self.roadmap_arm = init.roadmap_arm
        self.roadmap_params: dict[str, Any] = dict(init.roadmap_params)
        self.roadmap: Any = None
        self.roadmap_started = False
        self._repair_bound: float | None = None
        self.pending_repair = False
        self.changed_ids: set[str] = set()  # added or moved since the roadmap was last valid
        # the repair's world (only the changed obstacles), built once and kept in step
        self._probe_scene = Scene()
        self._probe_world: World | None = None

    def warm_up(self) -> None:
        """Exercise the collision world once (caches, compiled kernels, the path certifier's
        displacement bounds), build the repair's world and load the roadmap's KD-tree module
        before "ready", so no job pays for them: building the certifier alone made the first
        plan on dfl-door-narrow 27 ms where the next took 1.2, and the map's first build spent
        50-100 ms importing scipy where its cancel could not act."""
        start = np.asarray(self.scenario.start, dtype=float)
        goal = np.asarray(self.scenario.goal, dtype=float)
        self.world.validity(np.stack([start, goal]), stop_at_first=False)
        near = self.world.metric.interpolate(start, goal, np.array([0.01]))[0]
        self.world.check_motion(start, near)
        certify.path_free(self.world, np.stack([start, near]))
        self.world.reset_counters()
        if self.roadmap_arm:
            self._probe()
            load_index()

    # -- scene -----------------------------------------------------------------------------
    def apply_scene(self, msg: SceneUpdate) -> SceneApplied:
        """Apply mutations in order; mark what the roadmap must re-check. Only obstacles that
        were added or moved can invalidate what was valid, so only their new poses count."""
        muts = [mutation_from_spec(m) for m in msg.mutations]
        self.scene.apply(muts)
        for m in muts:
            if m.op.value in ("upsert", "move"):
                self.changed_ids.add(m.id)
        changed = [self.scene.get(i) for i in sorted(self.changed_ids) if i in self.scene]
        self.changed_ids = {o.id for o in changed}
        marked = (0, 0)
        if self.roadmap is not None and self.roadmap.vertex_count and changed:
            if self._repair_bound is None:
                self._repair_bound = displacement_bound(self.world)
            moved = {m.id for m in muts}
            vm, em = affected(
                self.world,
                self.roadmap.vertices(),
                self.roadmap.edges(),
                self.roadmap.edge_costs(),
                [o for o in changed if o.id in moved],
                self._repair_bound,
            )
            marked = self.roadmap.invalidate(vm, em)
            self.pending_repair = True
        if msg.version != self.scene.version:
            log.error(
                "worker %d: scene version %d, supervisor expected %d",
                self.index,
                self.scene.version,
                msg.version,
            )
        return SceneApplied(self.scene.version, int(marked[0]), int(marked[1]))

    def _probe(self) -> World:
        """A collision world with only the changed obstacles: the roadmap's repair checks
        against these alone. Built once and brought in step with the changes: a new world
        costs 115 ms on the doors (their robot's 29,744-face mesh becomes an FCL BVH), and a
        repair job built it before its first cancellable step, so after every scene change
        the map's core ignored the next races' cancels for that long."""
        if self._probe_world is None:
            self._probe_world = self.env.world_for(self._probe_scene)
        want = {i: self.scene.get(i) for i in self.changed_ids if i in self.scene}
        have = {o.id: o for o in self._probe_scene.obstacles()}
        muts = [Mutation(MutationOp.REMOVE, i) for i in sorted(have.keys() - want.keys())]
        muts += [
            Mutation(MutationOp.UPSERT, i, o.shape, o.pose)
            for i, o in sorted(want.items())
            if (h := have.get(i)) is None or h.shape is not o.shape or h.pose != o.pose
        ]  # shapes by identity: two meshes of one kind and source compare equal
        if muts:
            self._probe_scene.apply(muts)
        return self._probe_world

    # -- jobs ------------------------------------------------------------------------------
    def _roadmap(self) -> Any:
        if self.roadmap is None:
            spec = self.registry.get(self.roadmap_arm)
            self.roadmap = spec.make(self.world, spec.params(self.roadmap_params))
        return self.roadmap

    def roadmap_info(self) -> RoadmapInfo:
        rm = self.roadmap
        if rm is None:
            return RoadmapInfo()
        return RoadmapInfo(
            vertices=int(rm.vertex_count),
            edges=int(rm.edge_count),
            components=int(rm.component_count),
            ready=bool(rm.built),
            repairing=self.pending_repair,
            memory_bytes=int(rm.memory_bytes()),
            params=rm.params.as_dict(),
        )

    def run(self, job: Job, token: CancelToken) -> Result:
        """One job, one Result (worker_ms filled in; queued_ms is the loop's)."""
        t0 = time.perf_counter()
        if isinstance(job, Solve):
            out = self._solve(job, token)
        elif isinstance(job, RoadmapQuery):
            out = self._query(job, token)
        elif isinstance(job, RoadmapGrow):
            out = self._grow(job, token)
        elif isinstance(job, RoadmapLearn):
            out = self._learn(job)
        else:
            out = self._retune(job)
        return _with(out, worker_ms=(time.perf_counter() - t0) * 1000)

    def _solve(self, job: Solve, token: CancelToken) -> Result:
        spec = self.registry.get(job.arm)
        world: Any = CancellableWorld(self.world, token)
        try:
            r = solve(
                world,
                spec,
                np.asarray(job.start, dtype=float),
                np.asarray(job.goal, dtype=float),
                params=dict(job.params) or None,
                seed=job.seed,
                budget_ms=job.budget_ms,
                cancel=token,
            )
        except JobCancelled:
            return self._no_path(
                job.job, "solve", Status.CANCELLED, f"{spec.name}: cancelled", spec.name
            )
        return _plan_result(job, "solve", r)

    def _query(self, job: RoadmapQuery, token: CancelToken) -> Result:
        planner = self._roadmap()
        spec = self.registry.get(self.roadmap_arm)
        kind: JobKind = "roadmap_query"
        if not planner.built:  # (awaiting its repair, it answers from what is valid)
            out = self._no_path(job.job, kind, Status.INFEASIBLE, ROADMAP_NOT_READY, spec.name)
        else:
            try:
                r = solve(
                    CancellableWorld(self.world, token),
                    spec,
                    np.asarray(job.start, dtype=float),
                    np.asarray(job.goal, dtype=float),
                    seed=job.seed,
                    budget_ms=job.budget_ms,
                    cancel=token,
                    planner=planner,
                )
                out = _plan_result(job, kind, r)
                if self.pending_repair and out.status == Status.INFEASIBLE:
                    out = _with(out, message=(out.message + ROADMAP_REPAIRING)[:1000])
            except JobCancelled:
                out = self._no_path(
                    job.job, kind, Status.CANCELLED, f"{spec.name}: cancelled", spec.name
                )
        return _with(out, roadmap=self.roadmap_info())

    def _no_path(
        self, job_id: str, kind: JobKind, status: Status, message: str, arm: str
    ) -> Result:
        """A job's end without a solve (cancelled, or a map not ready), on this scene."""
        return Result(
            job=job_id,
            kind=kind,
            status=status,
            arm=arm,
            message=message,
            scene_version=self.scene.version,
        )

    def _grow(self, job: RoadmapGrow, token: CancelToken) -> Result:
        rm = self._roadmap()
        stop = Stop(job.budget_ms / 1000.0, token)
        rng = np.random.default_rng(job.seed)
        t0 = time.perf_counter()
        if self.pending_repair:
            rep = rm.recheck(stop=stop, world=self._probe())
            self.pending_repair = not rep.complete
            if not self.pending_repair:
                self.changed_ids.clear()
            status = Status.SOLVED if rep.complete else (stop.reason() or Status.TIMEOUT)
            growth = GrowthReport(
                stage="repair",
                repair_ms=rep.recheck_time_ms,
                vertices_dropped=rep.vertices_dropped,
                edges_dropped=rep.edges_dropped,
            )
        elif not rm.built:
            report = rm.resume(rng, stop) if self.roadmap_started else rm.build(rng, stop)
            self.roadmap_started = True
            status, growth = report.status, GrowthReport("build", stop_reason=report.stop_reason)
        else:
            room = job.samples if job.max_vertices is None else job.max_vertices - rm.vertex_count
            report = rm.grow(rng, stop, max(0, min(job.samples, room)))
            status, growth = report.status, GrowthReport("grow", stop_reason=report.stop_reason)
        growth = _with(growth, solve_time_ms=(time.perf_counter() - t0) * 1000)
        return Result(
            job=job.job,
            kind="roadmap_grow",
            status=status,
            arm=self.roadmap_arm,
            scene_version=self.scene.version,
            growth=growth,
            roadmap=self.roadmap_info(),
        )

    def _learn(self, job: RoadmapLearn) -> Result:
        """A path for the map to keep, checked on this replica's scene; only on a built map (a
        build in progress keeps its own order of vertices and pairs). A map awaiting its
        repair keeps it too: what it adds is checked against the whole scene, so valid at
        once, and that is when a path is most worth keeping (the scene just changed)."""
        rm = self.roadmap
        stage = GrowthReport("learn", stop_reason="roadmap not ready: path not kept")
        if rm is not None and rm.built:
            report = rm.learn_path(np.asarray(job.path, dtype=float))
            stage = GrowthReport("learn", solve_time_ms=report.build_time_ms,
                                 stop_reason=report.stop_reason)  # fmt: skip
        return self._map_result(job.job, "roadmap_learn", stage)

    def _retune(self, job: RoadmapRetune) -> Result:
        """New roadmap parameters (from the PRM tuner): the map is kept and grows on with them."""
        self.roadmap_params.update(job.params)
        if self.roadmap is not None:
            spec = self.registry.get(self.roadmap_arm)
            self.roadmap.params = spec.params(self.roadmap_params)
        return self._map_result(job.job, "roadmap_retune", GrowthReport("retune"))

    def _map_result(self, job: str, kind: JobKind, growth: GrowthReport) -> Result:
        """What a job that changes the map without answering a query reports."""
        return Result(
            job=job,
            kind=kind,
            status=Status.SOLVED,
            arm=self.roadmap_arm,
            scene_version=self.scene.version,
            growth=growth,
            roadmap=self.roadmap_info(),
        )


def _plan_result(job: Solve | RoadmapQuery, kind: JobKind, r: PlanResult) -> Result:
    return Result(
        job=job.job,
        kind=kind,
        status=r.status,
        arm=r.arm,
        message=r.message,
        scene_version=r.scene_version,
        solve=SolveReport(
            path=r.path.tolist() if r.solved else [],
            solve_time_ms=r.solve_time_ms,
            total_time_ms=r.total_time_ms,
            postprocess_time_ms=r.postprocess_time_ms,
            build_time_ms=r.build_time_ms,
            query_time_ms=r.query_time_ms,
            state_checks=r.state_checks,
            motion_checks=r.motion_checks,
            path_length_norm=r.path_length_norm if np.isfinite(r.path_length_norm) else None,
            rejected_paths=r.rejected_paths,
            seed=r.seed,
        ),
    )


def _with(msg: Any, **changes: Any) -> Any:
    """A copy of a frozen struct with some fields changed."""
    return msgspec.structs.replace(msg, **changes)
