"""One solve, end to end: check the request, run an arm, post-process, certify, and report.
Every path this returns has passed the certified check (planning/certify.py: the continuous
motion, not sampled states) against the scene version it is labelled with."""

from __future__ import annotations

import itertools
import logging
import math
import time
from typing import Any

import numpy as np

from metaplanner.constants import CERTIFY_MAX_STATES, DENSE_FACTOR, MAX_REJECTIONS
from metaplanner.planning import certify
from metaplanner.planning.arms import ArmSpec, Planner, RoadmapPlanner
from metaplanner.planning.cancel import CancelToken, Stop
from metaplanner.planning.postprocess import shortcut_kept
from metaplanner.planning.results import PlanResult, RawSolve, Status
from metaplanner.planning.world import World

__all__ = ["DENSE_FACTOR", "check_request", "path_joins", "prepare", "solve"]

log = logging.getLogger(__name__)


def check_request(world: World, start: Any, goal: Any) -> tuple[Status, str] | None:
    """The statuses a request can get before any planning: wrong shape / NaN, out of the
    joint limits, start or goal in collision. None when planning may start."""
    robot = world.robot
    for name, q in (("start", start), ("goal", goal)):
        try:
            arr = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            return Status.INVALID_REQUEST, f"{name}: expected a list of {robot.dof} numbers"
        if arr.shape != (robot.dof,):
            return (
                Status.INVALID_REQUEST,
                f"{name}: expected {robot.dof} values, got shape {list(arr.shape)}",
            )
        if not np.all(np.isfinite(arr)):
            return Status.INVALID_REQUEST, f"{name}: values must be finite"
        if not robot.in_bounds(arr):
            k = int(np.flatnonzero((arr < robot.lower - 1e-12) | (arr > robot.upper + 1e-12))[0])
            return (
                Status.OUT_OF_BOUNDS,
                f"{name}: joint {robot.joint_names[k]!r} = {arr[k]:.6g} outside [{robot.lower[k]:.6g}, {robot.upper[k]:.6g}]",
            )
    free = world.validity(np.array([start, goal], dtype=float), stop_at_first=False)
    if not free[0]:
        return Status.START_IN_COLLISION, "start configuration is in collision"
    if not free[1]:
        return Status.GOAL_IN_COLLISION, "goal configuration is in collision"
    return None


def path_joins(path: np.ndarray, start: Any, goal: Any) -> bool:
    """The path starts at start and ends at goal (np.allclose's tolerances; np.allclose
    itself costs about 50 us a call, a tenth of a trivial solve's fixed cost)."""
    ends = np.array([path[0], path[-1]], dtype=float)
    want = np.array([start, goal], dtype=float)
    return bool(np.all(np.abs(ends - want) <= 1e-8 + 1e-5 * np.abs(want)))


def prepare(world: World, spec: ArmSpec, params: dict[str, Any] | None = None) -> Planner:
    """A planner for the arm, bound to the world (a roadmap arm's map persists in it)."""
    return spec.make(world, spec.params(params))


def _certified(
    world: World, path: np.ndarray, rng: np.random.Generator, simplify: bool
) -> np.ndarray | None:
    """The path to return, proved free (planning/certify.py), or None. With `simplify`, the
    shortcut path: proved whole within a quick budget (certify.quick_budget), else shortcut
    by shortcut, each tried within its quick budget, then the stretch of the planner's path
    it stands for, then both within the full budget. A shortcut that grazes an obstacle
    (dfl-door-many: 0.02 mm past a pillar) took 4,672 states to prove where the stretch it
    replaced took about a hundred."""
    if not simplify:
        return path if certify.path_free(world, path) else None
    p, kept = shortcut_kept(world, path, rng)
    short = p[kept]
    if len(short) < 2:  # one state: nothing to fall back to
        return short if certify.path_free(world, short) else None
    if certify.path_free(world, short, certify.quick_budget(world, short)):
        return short
    out = [p[:1]]
    for i, j in itertools.pairwise(kept):
        pieces = [p[[i, j]]] + ([p[i : j + 1]] if j > i + 1 else [])
        tries = [(q, certify.quick_budget(world, q)) for q in pieces]
        tries += [(q, CERTIFY_MAX_STATES) for q in pieces]
        piece = next((q for q, budget in tries if certify.path_free(world, q, budget)), None)
        if piece is None:
            return None
        out.append(piece[1:])
    return np.concatenate(out)


def _empty(world: World) -> np.ndarray:
    return np.zeros((0, world.robot.dof))


def solve(
    world: World,
    spec: ArmSpec,
    start: Any,
    goal: Any,
    *,
    params: dict[str, Any] | None = None,
    seed: int = 0,
    budget_ms: float = 1000.0,
    cancel: CancelToken | None = None,
    planner: Planner | None = None,
    simplify: bool = True,
) -> PlanResult:
    """Solve one query with one arm. A roadmap arm builds its map first (unless `planner` is a
    roadmap already built), and reports the processing and query stages apart."""
    t0 = time.perf_counter()
    s0, m0 = world.state_checks, world.motion_checks
    rng = np.random.default_rng(seed)
    build_ms: float | None = None
    query_ms: float | None = None
    rejected = 0
    raw_norm = math.nan

    def result(
        status: Status, path: np.ndarray, solve_ms: float, post_ms: float, msg: str = ""
    ) -> PlanResult:
        wl1 = world.metric.path_length(path) if len(path) else math.nan
        return PlanResult(
            status=status,
            arm=spec.name,
            seed=seed,
            path=path,
            solve_time_ms=solve_ms,
            total_time_ms=(time.perf_counter() - t0) * 1000,
            postprocess_time_ms=post_ms,
            build_time_ms=build_ms,
            query_time_ms=query_ms,
            state_checks=world.state_checks - s0,
            motion_checks=world.motion_checks - m0,
            path_length_wl1=wl1,
            path_length_norm=world.metric.normalised(wl1) if len(path) else math.nan,
            raw_path_length_norm=raw_norm,
            scene_version=world.scene_version,
            rejected_paths=rejected,
            message=msg,
        )

    bad = check_request(world, start, goal)
    if bad is not None:
        return result(bad[0], _empty(world), 0.0, 0.0, bad[1])
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    stop = Stop(budget_ms / 1000.0, cancel)
    if planner is None:
        planner = prepare(world, spec, params)
    solve_ms = post_ms = 0.0
    while True:
        ts = time.perf_counter()
        raw: RawSolve
        if spec.multi_query and isinstance(planner, RoadmapPlanner):
            if build_ms is None and not getattr(planner, "built", False):
                report = planner.resume(rng, stop)  # keeps a map an earlier stop cut short
                build_ms = (time.perf_counter() - ts) * 1000
                if (
                    report.status in (Status.TIMEOUT, Status.CANCELLED)
                    and stop.reason() is not None
                ):
                    solve_ms += build_ms
                    return result(
                        report.status,
                        _empty(world),
                        solve_ms,
                        post_ms,
                        f"roadmap build stopped: {report.stop_reason}",
                    )
            tq = time.perf_counter()
            raw = planner.query(start, goal, rng, stop)
            query_ms = (query_ms or 0.0) + (time.perf_counter() - tq) * 1000
        else:
            raw = planner.solve(start, goal, rng, stop)
        solve_ms += (time.perf_counter() - ts) * 1000
        if raw.status != Status.SOLVED or raw.path is None:
            return result(raw.status, _empty(world), solve_ms, post_ms, raw.message)
        tp = time.perf_counter()
        path = np.asarray(raw.path, dtype=float)
        raw_norm = world.metric.normalised(world.metric.path_length(path))
        chosen = _certified(world, path, rng, simplify) if path_joins(path, start, goal) else None
        post_ms += (time.perf_counter() - tp) * 1000
        if chosen is not None:
            return result(Status.SOLVED, chosen, solve_ms, post_ms, raw.message)
        rejected += 1
        log.info("%s: path refused by the certified check (%d)", spec.name, rejected)
        reject = getattr(planner, "reject_motion", None)
        if reject is not None:  # a roadmap: drop the edges that failed, or it returns them again
            for a, b in itertools.pairwise(path):
                if not certify.path_free(world, np.array([a, b])):
                    reject(a, b)
        if rejected >= MAX_REJECTIONS or stop.reason() is not None:
            return result(
                stop.reason() or Status.TIMEOUT,
                _empty(world),
                solve_ms,
                post_ms,
                f"{rejected} path(s) refused by the certified check (the arm's motion checks sample states; the certified check proves the motion between them)",
            )
