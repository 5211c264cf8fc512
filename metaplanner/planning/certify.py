"""Certified path safety (issue 12 item 3): a proof that the continuous motion along a path is
free, not only the states a dense re-check samples.

The guarantee. A path is a sequence of straight motions in configuration space. For each
part j and independent joint k, `part_displacement_bounds` gives L_jk [m per rad or m]: no
point of part j's shapes moves faster than L_jk per unit of joint k, in any configuration
(rotations: the largest distance of a moved point from the joint's axis; translations: 1;
dependent joints add the slope of their table times their own bound, and rotations about
parallel axes add as vectors, so a coupler that counter-rotates a link cancels its turn).
Along a straight motion a -> b every robot point therefore travels at most
D(a, b) = max_j sum_k L_jk |b_k - a_k|. With c(q) the
robot's clearance at q: if c(a) + c(b) > D(a, b) + 2 * CERTIFY_MARGIN_M, then at every
fraction t each robot point stays more than CERTIFY_MARGIN_M away from every obstacle (it is
within t*D of where it was at a, so at least c(a) - t*D away, and within (1-t)*D of where it
is at b, so at least c(b) - (1-t)*D away; the larger of the two exceeds the margin). Self-collision pairs move relative to each other by at most 2*D,
so the world's clearance counts half their distance. A motion whose ends fail the test is
bisected at its midpoint until every piece passes; a state found invalid, a piece shorter
than the margin that still fails, or more than CERTIFY_MAX_STATES states, refuse the path.

The World supplies `clearance(q)`: per state, a lower bound on the distance from the robot to
every obstacle (and half the distance between self-collision pairs), 0 when it collides. It
may be any lower bound (bounding spheres far away, exact FCL distance near), so the proof
holds whatever the backend, up to the backend's distance accuracy (FCL's GJK tolerance,
1e-6 m, is below the margin).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np

from metaplanner.constants import (
    CERTIFY_LEVELS,
    CERTIFY_MARGIN_M,
    CERTIFY_MAX_STATES,
    CERTIFY_QUICK_FACTOR,
    CERTIFY_SCAN_CHUNK,
    CERTIFY_START_FACTOR,
    DENSE_FACTOR,
)
from metaplanner.model.metric import Metric
from metaplanner.model.robot import JointType, Robot, dh_matrix

if TYPE_CHECKING:
    from metaplanner.planning.collision.core import CollisionCore


class ClearanceWorld(Protocol):
    robot: Robot
    metric: Metric

    def clearance(self, q: np.ndarray, enough: float | np.ndarray = ...) -> np.ndarray: ...


def _shape_reach(robot: Robot, i: int, frame: np.ndarray | None = None) -> float:
    """Largest distance from part i's frame origin to a point of its own shapes; with `frame`
    (4, 4), after that transform of the part's frame (its constant DH: from its joint axis)."""
    c = np.eye(4) if frame is None else frame
    return max(
        (
            float(np.linalg.norm(c[:3, :3] @ pl.pose.position + c[:3, 3]))
            + pl.shape.bounding_radius()
            for pl in robot.parts[i].geometry
        ),
        default=0.0,
    )


def _own_reach(robot: Robot, i: int) -> float:
    """Largest distance from part i's joint axis origin (its parent frame's origin) to a
    point of its own shapes: |C x| for C its constant transform (the joint's rotation about
    that origin does not change it), plus the slide of a prismatic joint."""
    p = robot.parts[i]
    return _slide(robot, i) + _shape_reach(robot, i, dh_matrix(p.a, p.d, p.alpha, p.theta))


def _slide(robot: Robot, i: int) -> float:
    """Largest |translation| part i's own prismatic joint adds (0: rotational or rigid)."""
    p = robot.parts[i]
    return _joint_range(robot, i) if p.type != JointType.RIGID and not p.type.rotational else 0.0


def _joint_range(robot: Robot, i: int) -> float:
    """Largest |joint value| part i's joint can take (a dependent joint: its table's values)."""
    p = robot.parts[i]
    if p.type.dependent:
        return max(abs(y) for _, y in p.table)
    return max(abs(p.min), abs(p.max))


def _offset(robot: Robot, i: int) -> float:
    """Largest |translation| from part i's parent frame to its own frame, any joint value
    (T = Rz(theta + v) Tz(d + v) Tx(a) Rx(alpha))."""
    p = robot.parts[i]
    return abs(p.a) + abs(p.d) + _slide(robot, i)


def displacement_bounds(robot: Robot) -> np.ndarray:
    """(dof,) L_k: the fastest any point of any robot shape moves per unit of joint k [m/rad or
    m/m], over every configuration (the largest of part_displacement_bounds' rows)."""
    return part_displacement_bounds(robot).max(axis=0, initial=0.0)


def part_displacement_bounds(robot: Robot) -> np.ndarray:
    """(parts, dof): row j bounds how fast any point of part j's own shapes moves per unit of
    each joint, over every configuration (rows of parts without shapes are 0). Per part, so a
    motion's travel is the largest over the parts of its own sum (a tip that moves fast with
    one joint and a link that moves fast with another do not add up)."""
    n = len(robot.parts)
    parents = [robot.part_index(p.parent) if p.parent is not None else -1 for p in robot.parts]
    dof_of_id = {p.id: k for k, p in zip(_dof_indices(robot), robot.parts, strict=True) if k >= 0}
    bounds = np.zeros((n, robot.dof))
    for j in range(n):
        if not robot.parts[j].geometry:
            continue
        chain = [j]
        while parents[chain[-1]] >= 0:
            chain.append(parents[chain[-1]])
        chain.reverse()
        movers: dict[int, list[int]] = {}  # joint -> positions in the chain of the parts it moves
        for t, m in enumerate(chain):
            p = robot.parts[m]
            if p.type == JointType.RIGID:
                continue
            k = dof_of_id[p.id] if p.type.independent else dof_of_id[p.refjoint]  # type: ignore[index]
            movers.setdefault(k, []).append(t)
        for k, ts in movers.items():
            bounds[j, k] = _joint_bound(robot, chain, ts, k)
    _base_bounds(robot, parents, bounds)
    return bounds


def _joint_bound(robot: Robot, chain: list[int], ts: list[int], k: int) -> float:
    """How fast any point of the chain's last part moves per unit of joint k, which drives
    the chain's parts at positions ts (its own joint, slope 1, and its dependent joints, the
    slopes of their tables). A rotation of rate s about an axis through o moves p at
    s |p - o|; rotations about parallel axes (no twist between them) add as vectors,
    s1 u x (p - o1) + s2 u x (p - o2) = u x ((s1 + s2)(p - o1) + s2 (o1 - o2)), so a link
    whose coupler counter-rotates it (a parallelogram linkage: the DFL door's stages) moves
    its subtree at the link's length per rad, not at the sum of the two rotations' reaches."""
    parts = robot.parts
    off = [_offset(robot, m) for m in chain]
    # joint t's axis origin to any point of the last part's shapes: the offsets on the way,
    # and the last part's own constant transform applied to its shapes exactly
    to_end = [sum(off[t:-1]) + _own_reach(robot, chain[-1]) for t in range(len(chain))]
    slopes = _slopes(robot, [chain[t] for t in ts], k)  # (members, segments of joint k)
    peak = np.abs(slopes).max(axis=1)
    total = 0.0
    run: list[tuple[int, float, int]] = []  # (position, sign of its axis, row in slopes)

    def close() -> float:
        if not run:
            return 0.0
        t1 = run[0][0]
        grouped = float(np.abs(sum(sign * slopes[r] for _, sign, r in run)).max()) * to_end[t1]
        grouped += sum(peak[r] * sum(off[t1:t]) for t, _, r in run)
        apart = sum(peak[r] * to_end[t] for t, _, r in run)
        return min(grouped, apart)

    for r, t in enumerate(ts):
        if not parts[chain[t]].type.rotational:
            total += float(peak[r])  # a slide moves every point of its subtree at its rate
            continue
        if run:
            alphas = [parts[chain[m]].alpha for m in range(run[0][0], t)]
            if all(abs(math.sin(a)) < 1e-12 for a in alphas):
                run.append(
                    (t, float(np.prod([math.copysign(1.0, math.cos(a)) for a in alphas])), r)
                )
                continue
            total += close()
            run = []
        run.append((t, 1.0, r))
    return total + close()


def _slopes(robot: Robot, members: list[int], k: int) -> np.ndarray:
    """(members, segments): d(joint value)/d(joint k) of each member part on each segment
    between the breakpoints of their tables within joint k's limits (1 for joint k's own
    part; np.interp, as the robot's joint values, is flat outside a table)."""
    lo, hi = float(robot.lower[k]), float(robot.upper[k])
    xs = {lo, hi}
    for m in members:
        xs.update(x for x, _ in robot.parts[m].table if lo < x < hi)
    edges = np.array(sorted(xs))
    mids = 0.5 * (edges[:-1] + edges[1:]) if len(edges) > 1 else np.array([lo])
    out = np.ones((len(members), len(mids)))
    for r, m in enumerate(members):
        p = robot.parts[m]
        if not p.type.dependent:
            continue
        tx = np.array([x for x, _ in p.table])
        ty = np.array([y for _, y in p.table])
        seg = np.clip(np.searchsorted(tx, mids, side="right") - 1, 0, len(tx) - 2)
        inside = (mids >= tx[0]) & (mids <= tx[-1])
        out[r] = np.where(inside, (ty[seg + 1] - ty[seg]) / (tx[seg + 1] - tx[seg]), 0.0)
    return out


def _base_bounds(robot: Robot, parents: list[int], bounds: np.ndarray) -> None:
    """The base joints' columns: everything after a base joint moves with it (a rotation
    at the reach of the whole robot from its axis, a slide at 1)."""
    n = len(robot.parts)
    children: list[list[int]] = [[] for _ in range(n)]
    for i, pi in enumerate(parents):
        if pi >= 0:
            children[pi].append(i)
    reach = [0.0] * n  # from part i's frame origin to any point of its subtree's shapes
    for i in reversed(range(n)):  # parents come first, so children are done before them
        reach[i] = max(
            [_shape_reach(robot, i)] + [_offset(robot, c) + reach[c] for c in children[i]]
        )
    roots = [i for i in range(n) if parents[i] < 0]
    whole = max([_offset(robot, i) + reach[i] for i in roots], default=0.0)
    shaped = [i for i in range(n) if robot.parts[i].geometry]
    for k in reversed(range(len(robot.base))):
        b = robot.base[k]
        if b.type.rotational:
            bounds[shaped, k] = whole
        else:
            bounds[shaped, k] = 1.0
            whole += max(abs(b.min), abs(b.max))


def _dof_indices(robot: Robot) -> list[int]:
    """The configuration index of each part's own joint (-1: rigid or dependent)."""
    k = len(robot.base)
    out = []
    for p in robot.parts:
        if p.type.independent:
            out.append(k)
            k += 1
        else:
            out.append(-1)
    return out


def path_free(
    world: ClearanceWorld, path: np.ndarray, max_states: int = CERTIFY_MAX_STATES
) -> bool:
    """The certified check of `path` in `world`: the world's own certifier when it keeps one
    (MotionChecker.certifier: the padded check on its compiled core, made once per world;
    a wrapper such as a job's cancellable world hands over the world's), else the exact
    one (Certifier). False also when the proof would take more than `max_states` states."""
    own = getattr(world, "certifier", None)
    cert = own() if own is not None else Certifier(world)
    return cert.path_free(path, max_states)


def quick_budget(world: ClearanceWorld, path: np.ndarray) -> int:
    """States within which the proof of a path that keeps some clearance ends:
    CERTIFY_QUICK_FACTOR times its dense states (every joint at most resolution /
    DENSE_FACTOR per step). A path that needs more grazes an obstacle somewhere, and each
    halving of its clearance there doubles the states (solving tries another path first)."""
    path = np.atleast_2d(path)
    steps = np.abs(world.metric.diff(path[:-1], path[1:])) / world.metric.resolutions
    dense = float(np.ceil(steps.max(axis=1, initial=0.0) * DENSE_FACTOR).sum()) + len(path)
    return int(CERTIFY_QUICK_FACTOR * dense)


class Certifier:
    """The certified check of one world's paths (bounds computed once per robot)."""

    def __init__(self, world: ClearanceWorld) -> None:
        self.world = world
        rows = part_displacement_bounds(world.robot)
        self.part_bounds = rows[np.any(rows > 0.0, axis=1)].T  # (dof, moving parts)
        self.states = 0  # clearance evaluations of the last path (its cost)
        self.start_factor = CERTIFY_START_FACTOR

    def travel(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(M,) the bound D on any robot point's travel along each motion a[i] -> b[i]."""
        steps = np.abs(self.world.metric.diff(a, b)) @ self.part_bounds
        return steps.max(axis=-1, initial=0.0)

    def path_free(
        self,
        path: np.ndarray,
        max_states: int = CERTIFY_MAX_STATES,
        cancelled: Callable[[], bool] = lambda: False,
    ) -> bool:
        """The continuous motion along `path` is free with CERTIFY_MARGIN_M to spare (module
        docstring); False also when it cannot be proved within `max_states` states, or when
        `cancelled()` turns true (checked between batches: a job's loser stops)."""
        path = np.atleast_2d(np.asarray(path, dtype=float))
        w, metric = self.world, self.world.metric
        if len(path) == 0 or not all(w.robot.in_bounds(p) for p in path):
            return False
        # start from the dense states (every joint at most one resolution per step): most
        # pieces then pass at once, and the clearance calls come in few batches
        pieces = [path[:1]] + [
            metric.interpolate(a, b, metric.dense_fractions(a, b, self.start_factor))
            for a, b in itertools.pairwise(path)
        ]
        q = np.concatenate(pieces)
        margin = 2.0 * CERTIFY_MARGIN_M
        c = w.clearance(q, enough=self._enough(self.travel(q[:-1], q[1:]), margin))
        self.states = len(q)
        if np.any(c <= 0.0):
            return False
        return self._bisect(q[:-1], q[1:], c[:-1], c[1:], max_states, cancelled)

    def _bisect(
        self,
        a: np.ndarray,
        b: np.ndarray,
        ca: np.ndarray,
        cb: np.ndarray,
        max_states: int,
        cancelled: Callable[[], bool] = lambda: False,
    ) -> bool:
        """Split every motion whose ends' clearances do not cover its travel at its midpoint
        until all do (module docstring)."""
        w, metric = self.world, self.world.metric
        margin = 2.0 * CERTIFY_MARGIN_M
        while len(a):
            if cancelled():
                return False
            d = self.travel(a, b)
            bad = ca + cb <= d + margin
            if not bad.any():
                return True
            a, b, ca, cb, d = a[bad], b[bad], ca[bad], cb[bad], d[bad]
            if np.any(d <= CERTIFY_MARGIN_M) or self.states + len(a) > max_states:
                return False  # grazing: closer than the margin, or too close to prove
            mid = metric.wrap(a + 0.5 * metric.diff(a, b))
            cm = w.clearance(mid, enough=0.5 * d + margin)
            self.states += len(mid)
            if np.any(cm <= 0.0):
                return False
            a, b = np.concatenate([a, mid]), np.concatenate([mid, b])
            ca, cb = np.concatenate([ca, cm]), np.concatenate([cm, cb])
        return True

    @staticmethod
    def _enough(travel: np.ndarray, margin: float) -> np.ndarray:
        """Per state, a clearance that settles both its pieces whatever its neighbours have
        (half of the larger adjacent travel plus the margin): the world may stop refining a
        state's bound there, which keeps exact (mesh) distances to the states near contact."""
        if len(travel) == 0:
            return np.full(1, margin)
        t = np.concatenate([[0.0], travel, [0.0]])
        return 0.5 * np.maximum(t[:-1], t[1:]) + margin


class PaddedCertifier:
    """The certified check on the compiled core: the same proof as Certifier's, with a
    padded check in place of a distance. A state that is FREE with every convex shape grown
    by a pad p (CollisionCore.padded(p)) has a clearance of at least p from an obstacle when one
    of the pair is a mesh (meshes are not grown), 2p when neither is; a self pair likewise.
    A motion with travel D (displacement_bounds) whose two ends pass with world clearance
    above D/2 and self clearance above D (the pair's relative travel is 2D) is free.

    Level k checks each motion at steps of travel D_k = D_0 / 4^k (D_0: one dense step with
    every joint moving, about the dense re-check's cost) with the pad that proves them; the
    steps it cannot prove go to level k + 1. A step left after CERTIFY_LEVELS levels comes
    within about CERTIFY_MARGIN_M of an obstacle: the path is refused (that close, an exact
    proof would take thousands of FCL distances, seconds on a mesh). A
    scene with a mesh against a mesh (no side can be grown) goes to the exact Certifier
    whole."""

    def __init__(self, world: ClearanceWorld, core: CollisionCore) -> None:
        self.world = world
        self.core = core
        self.exact = Certifier(world)
        metric = world.metric
        self.d0 = float(self.exact.travel(np.zeros(world.robot.dof), metric.resolutions))
        self.d0 /= DENSE_FACTOR
        self._levels: dict[int, CollisionCore] = {}
        kinds = [pl.shape.kind for part in world.robot.parts for pl in part.geometry]
        self._robot_mesh = "mesh" in kinds
        self._robot_convex = any(k != "mesh" for k in kinds)
        self._self_grown = min(
            ((kinds[i] != "mesh") + (kinds[j] != "mesh") for i, j in core.self_pairs),
            default=None,
        )  # pads per self pair, the fewest: None without self pairs
        self.states = 0  # compiled state checks of the last path (its cost)
        self.exact_states = 0  # FCL clearances of the last path (a mesh against a mesh)
        self._grown: int | None = None
        self._grown_at = -1  # the core's obstacle generation _grown was found for

    def _world_grown(self) -> int | None:
        """Pads between a robot shape and an obstacle, the fewest (None: no obstacles); found
        again only when the obstacles changed (a pass over every obstacle per path)."""
        if self._grown_at != self.core.generation:
            self._grown, self._grown_at = self._find_world_grown(), self.core.generation
        return self._grown

    def _find_world_grown(self) -> int | None:
        obstacles = self.core.obstacle_kinds()
        if not obstacles:
            return None
        obstacle_mesh, obstacle_convex = "mesh" in obstacles, any(k != "mesh" for k in obstacles)
        pairs = []
        if self._robot_convex:
            pairs += [2] * obstacle_convex + [1] * obstacle_mesh
        if self._robot_mesh:
            pairs += [1] * obstacle_convex + [0] * obstacle_mesh
        return min(pairs, default=None)

    def _pad(self, travel: float, world_grown: int | None) -> float:
        """The pad that proves motions of this travel (world clearance > D/2, self > D)."""
        need = 0.0
        if world_grown is not None:
            need = max(need, (0.5 * travel + CERTIFY_MARGIN_M) / world_grown)
        if self._self_grown is not None:
            need = max(need, (travel + CERTIFY_MARGIN_M) / self._self_grown)
        return max(need, CERTIFY_MARGIN_M)

    def _level(self, k: int, pad: float) -> CollisionCore:
        core = self._levels.get(k)
        if core is None or core.pad != pad:
            core = self._levels[k] = self.core.padded(pad)
        core.follow(self.core)
        return core

    def path_free(
        self,
        path: np.ndarray,
        max_states: int = CERTIFY_MAX_STATES,
        cancelled: Callable[[], bool] = lambda: False,
    ) -> bool:
        """The continuous motion along `path` is free (class docstring); False also when it
        cannot be proved within `max_states` states, or when `cancelled()` turns true
        (checked between batches of CERTIFY_SCAN_CHUNK states: a refused path was hundreds of
        ms of scans that a cancelled job's core spent after its race was won)."""
        from metaplanner.planning.collision.core import FREE

        path = np.atleast_2d(np.asarray(path, dtype=float))
        w, metric = self.world, self.world.metric
        self.states = self.exact_states = 0
        if (
            len(path) == 0
            or path.shape[1] != w.robot.dof
            or not np.isfinite(path).all()
            or not all(w.robot.in_bounds(p) for p in path)
        ):
            return False
        if len(path) == 1:
            return bool(w.is_valid(path[0]))
        grown = self._world_grown()
        if grown == 0 or self._self_grown == 0:
            ok = self.exact.path_free(path, max_states, cancelled)
            self.exact_states = self.exact.states
            return ok
        a, b = path[:-1], path[1:]
        for k in range(CERTIFY_LEVELS):
            step = self.d0 / 4.0**k
            core = self._level(k, self._pad(step, grown))
            d = metric.diff(a, b)
            n = np.maximum(1, np.ceil(self.exact.travel(a, b) / step)).astype(np.int64)
            if self.states + int(n.sum() + len(n)) > max_states:
                return False
            piece = np.repeat(np.arange(len(a)), n + 1)
            first = np.concatenate([[0], np.cumsum(n + 1)[:-1]])
            j = np.arange(len(piece)) - first[piece]
            q = np.ascontiguousarray(metric.wrap(a[piece] + (j / n[piece])[:, None] * d[piece]))
            codes = np.zeros(len(q), dtype=np.int64)
            for i in range(0, len(q), CERTIFY_SCAN_CHUNK):
                if cancelled():
                    return False
                part = q[i : i + CERTIFY_SCAN_CHUNK]
                core.scan_states(part, np.arange(len(part)), 0, False, codes[i : i + len(part)])
            self.states += len(q)
            ok = codes == FREE
            if k < CERTIFY_LEVELS - 1 and self._hits(q[~ok]):
                return False  # a state collides as it is: no finer level can prove the path
            last = np.zeros(len(q), dtype=bool)
            last[first + n] = True  # a piece's last state starts no step
            starts = np.flatnonzero(~last)
            bad = starts[~(ok[starts] & ok[starts + 1])]
            if len(bad) == 0:
                return True
            a, b = q[bad], q[bad + 1]
        return False

    def _hits(self, q: np.ndarray) -> bool:
        """Any of these states collides with the unpadded obstacles (a proven hit): without
        this a colliding path was refined through every level up to CERTIFY_MAX_STATES states
        (0.13 s on scara-door, seconds on a loaded machine, on the supervisor's thread)."""
        from metaplanner.planning.collision.core import HIT

        if len(q) == 0:
            return False
        codes = np.zeros(len(q), dtype=np.int64)
        self.core.scan_states(np.ascontiguousarray(q), np.arange(len(q)), 0, False, codes)
        self.states += len(q)
        return bool(np.any(codes == HIT))
