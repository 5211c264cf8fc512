"""Motion checks, backend-independent: SamPP's rule (section 3.2) on top of the compiled
collision core (planning/collision), the dense re-check every returned path must pass, and
the hand-off of the pairs the core cannot settle to an exact backend.

A collision backend derives from `MotionChecker` and implements only its exact narrow phase
for those pairs (`_exact_obstacle`, `_exact_self`) and the bookkeeping of its own obstacle
objects, feeding the core through `_set_obstacle` / `_delete_obstacle`.

* A motion a -> b is checked at `metric.check_fractions(a, b)` (SamPP: steps whose cost stays
  below the minimum cost are skipped; the same states from either end), in raked order
  (middle first, VAMP), stopping at the first collision; a is assumed valid.
* The dense re-check steps every joint at resolution / factor, no skipping.
* The core's broad phase (each robot shape's oriented box against a tree of the obstacles'
  boxes) and its exact primitive tests run per state with no Python; a state is handed to
  the backend only when a pair is undecided (cylinders, between their outer and inner
  capsules).
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from metaplanner.constants import DENSE_FACTOR
from metaplanner.model.geometry import Shape
from metaplanner.model.metric import Metric
from metaplanner.model.robot import Robot
from metaplanner.planning.collision.order import raked_fill

if TYPE_CHECKING:
    from metaplanner.planning.certify import PaddedCertifier


@lru_cache(maxsize=256)
def raked_order(n: int) -> np.ndarray:
    """Indices 0..n-1 in bisection order: a motion's collision is found early when checks
    are spread along it (VAMP's raked checking)."""
    out = np.zeros(n, dtype=np.int64)
    raked_fill(n, out, np.zeros((max(n, 1), 2), dtype=np.int64))
    out.setflags(write=False)
    return out


def shape_sphere(shape: Shape) -> tuple[np.ndarray, float]:
    """Bounding sphere (centre in the shape frame, radius); a mesh's is centred on its box."""
    if shape.kind == "mesh":
        v = np.asarray(shape.vertices, dtype=float)
        c = 0.5 * (v.min(axis=0) + v.max(axis=0))
        return c, float(np.max(np.linalg.norm(v - c, axis=1)))
    return np.zeros(3), shape.bounding_radius()


class MotionChecker:
    """The World protocol's checks (planning/world.py) for a robot among obstacles, on the
    compiled core plus a backend's exact narrow phase. Counts state and motion checks."""

    def __init__(self, robot: Robot, self_collision: bool | None = None) -> None:
        from metaplanner.planning.collision.core import CollisionCore  # numba: only if used
        from metaplanner.planning.collision.tables import shape_box

        self.robot = robot
        self.metric = Metric.of(robot)
        self.self_collision = robot.self_collision if self_collision is None else self_collision
        self.state_checks = 0
        self.motion_checks = 0
        placed = [(pi, pl) for pi, part in enumerate(robot.parts) for pl in part.geometry]
        self.shapes = [pl.shape for _, pl in placed]
        self._gpart = np.array([pi for pi, _ in placed], dtype=int)
        self._glocal = (
            np.stack([pl.pose.matrix() for _, pl in placed]) if placed else np.zeros((0, 4, 4))
        )
        spheres = [shape_sphere(s) for s in self.shapes]
        self._gshape_centre = np.array([c for c, _ in spheres]).reshape(-1, 3)
        self._gradius = np.array([r for _, r in spheres])
        boxes = [shape_box(s) for s in self.shapes]
        self._gbox_centre = np.array([c for c, _ in boxes]).reshape(-1, 3)
        self._gbox_half = np.array([h for _, h in boxes]).reshape(-1, 3)
        adjacent = robot.adjacent_pairs()
        gp = self._gpart.tolist()
        self.self_pairs = [
            (i, j)
            for i in range(len(gp))
            for j in range(i + 1, len(gp))
            if gp[i] != gp[j] and (gp[i], gp[j]) not in adjacent and (gp[j], gp[i]) not in adjacent
        ]
        self.core = CollisionCore(robot, self.self_pairs if self.self_collision else [])
        self._lo, self._hi = robot.lower, robot.upper
        self._certifier: PaddedCertifier | None = None

    def certifier(self) -> PaddedCertifier:
        """The certified check of this world's paths (planning/certify.py), made once: its
        padded copies of the core follow this core's obstacles."""
        if self._certifier is None:
            from metaplanner.planning.certify import PaddedCertifier

            self._certifier = PaddedCertifier(self, self.core)
        return self._certifier

    # -- the backend's part ------------------------------------------------------------------
    def _exact_obstacle(self, gi: int, pose: np.ndarray, oid: str) -> bool:
        """Exact narrow phase: robot shape gi at world pose (4, 4) touches obstacle oid."""
        raise NotImplementedError

    def _exact_self(self, gi: int, pose_i: np.ndarray, gj: int, pose_j: np.ndarray) -> bool:
        """Exact narrow phase: robot shapes gi and gj at their world poses touch."""
        raise NotImplementedError

    def _set_obstacle(self, oid: str, shape: Shape, matrix: np.ndarray) -> None:
        self.core.set_obstacle(oid, shape, matrix)

    def _delete_obstacle(self, oid: str) -> None:
        self.core.delete_obstacle(oid)

    # -- poses and bounding volumes ----------------------------------------------------------
    def reset_counters(self) -> None:
        self.state_checks = 0
        self.motion_checks = 0

    def geometry_poses(self, q: np.ndarray) -> np.ndarray:
        """(N, dof) -> (N, G, 4, 4) world poses of every robot collision shape."""
        t = self.robot.fk(q)
        return t[:, self._gpart] @ self._glocal

    def shape_spheres(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounding spheres of every robot shape: (N, G, 3) world centres and (G,) radii."""
        poses = self.geometry_poses(np.atleast_2d(q))
        return _placed(poses, self._gshape_centre), self._gradius

    def shape_gaps(self, q: np.ndarray, volumes: np.ndarray) -> np.ndarray:
        """(N, dof), (V, VOL_ROW: collision/kernels.py) -> (N,) per state, the smallest over robot shapes and volumes
        of a lower bound of their distance: the largest of sphere to sphere, the robot's
        sphere to the volume's box and the volume's sphere to the robot's oriented box (a
        box is much tighter than the sphere for a flat shape: a door's panel). Compiled
        (kernels.volume_gaps): on vishard10's 17 shapes the same bounds in numpy took 34 ms
        for a 3,000-vertex map, every scene change, on the map's core."""
        if len(volumes) == 0:
            return np.full(len(np.atleast_2d(q)), np.inf)
        return self.core.volume_gaps(
            q,
            (self._gshape_centre, self._gradius),
            (self._gbox_centre, self._gbox_half),
            volumes,
        )

    # -- undecided pairs ---------------------------------------------------------------------
    def _settle(self, q: np.ndarray) -> bool:
        """Validity of a state the core left UNDECIDED: its undecided pairs through the exact
        backend (every pair when more were undecided than the core records)."""
        from metaplanner.planning.collision.core import FREE, UNDECIDED, UNDECIDED_CAP

        q = np.array(q, dtype=float)
        code, n_und = self.core.state(q)
        if code != UNDECIDED:
            return code == FREE
        poses = self.core.shape_poses(q)
        if n_und >= UNDECIDED_CAP:
            pairs = [(g, oid) for g in range(len(self.shapes)) for oid in self.core.row_ids]
            pairs += [(i, -1 - j) for i, j in self.core.self_pairs]
        else:
            pairs = [
                (int(g), self.core.obstacle_id(int(r)) if r >= 0 else int(r))
                for g, r in self.core.undecided[:n_und]
            ]
        for g, other in pairs:
            if isinstance(other, str):
                hit = self._exact_obstacle(g, poses[g], other)
            else:
                j = -1 - other
                hit = self._exact_self(g, poses[g], j, poses[j])
            if hit:
                return False
        return True

    # -- state checks ------------------------------------------------------------------------
    def validity(
        self, q: np.ndarray, order: np.ndarray | None = None, stop_at_first: bool = True
    ) -> np.ndarray:
        """Validity of each row of q (N, dof), evaluated in `order` (default: row order).
        With stop_at_first, rows after the first invalid one (in that order) stay False and
        are not counted as checked."""
        from metaplanner.planning.collision.core import FREE, HIT, UNDECIDED

        q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
        n = len(q)
        idx = np.arange(n) if order is None else np.ascontiguousarray(order, dtype=np.int64)
        codes = np.full(n, HIT, dtype=np.int64)  # rows never checked read as invalid
        if not stop_at_first:
            self.core.scan_states(q, idx, 0, False, codes)
            self.state_checks += len(idx)
            for i in np.flatnonzero(codes == UNDECIDED):
                codes[i] = FREE if self._settle(q[i]) else HIT
            return codes == FREE
        pos = 0
        while pos < len(idx):
            end, _ = self.core.scan_states(q, idx, pos, True, codes)
            self.state_checks += min(end + 1, len(idx)) - pos
            if end >= len(idx):
                break
            i = idx[end]
            if codes[i] == UNDECIDED:
                codes[i] = FREE if self._settle(q[i]) else HIT
            if codes[i] == HIT:
                break
            pos = end + 1
        return codes == FREE

    def in_bounds(self, q: np.ndarray) -> bool:
        """Every row within the joint limits (the robot's 1e-12 tolerance)."""
        q = np.asarray(q, dtype=float)
        return bool(((q - self._lo) * (self._hi - q) >= -1e-12 * (1.0 + np.abs(q))).all())

    def is_valid(self, q: np.ndarray) -> bool:
        """One configuration, bounds included."""
        q = np.asarray(q, dtype=float)
        if q.shape != self._lo.shape or not self.in_bounds(q):
            return False
        return bool(self.validity(q[None, :])[0])

    def first_invalid(self, q: np.ndarray) -> int:
        """Index of the first invalid row of q in row order, or len(q) when all are valid."""
        ok = self.validity(q)
        bad = np.flatnonzero(~ok)
        return int(bad[0]) if len(bad) else len(q)

    def all_valid(self, q: np.ndarray) -> bool:
        """All rows valid; checked in raked order so a collision is found early."""
        if len(q) == 0:
            return True
        return bool(self.validity(q, order=raked_order(len(q))).all())

    # -- motion checks -----------------------------------------------------------------------
    def _scan(self, a: np.ndarray, b: np.ndarray, raked: bool) -> tuple[int, int]:
        """(position of the first invalid check state of a -> b in scan order, or m; m)."""
        from metaplanner.planning.collision.core import FREE, HIT

        a = np.ascontiguousarray(a, dtype=float)
        b = np.ascontiguousarray(b, dtype=float)
        pos = 0
        while True:
            end, code, m = self.core.scan_motion(a, b, raked, pos)
            self.state_checks += min(end + 1, m) - pos
            if code == FREE:
                return m, m
            if code == HIT or not self._settle(self.core.last_state):
                return end, m
            pos = end + 1

    def check_motion(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Straight motion a -> b (a assumed valid) with SamPP's discretisation rule."""
        self.motion_checks += 1
        end, m = self._scan(a, b, True)
        return end >= m

    def valid_prefix(self, a: np.ndarray, b: np.ndarray) -> float:
        """How far the straight motion a -> b is valid: the fraction of the last check state
        (SamPP's rule, scanned from a) before the first invalid one; 1.0 when all are valid,
        0.0 when the first is not. a is assumed valid. Counted as state checks only."""
        end, m = self._scan(a, b, False)
        return 1.0 if end >= m else end / m

    def check_motions(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Many straight motions a[i] -> b[i] at once (SamPP's rule, as check_motion), in one
        compiled pass. (M,) bool."""
        from metaplanner.planning.collision.core import FREE, UNDECIDED

        a = np.ascontiguousarray(np.atleast_2d(a), dtype=float)
        b = np.ascontiguousarray(np.atleast_2d(b), dtype=float)
        self.motion_checks += len(a)
        codes = np.zeros(len(a), dtype=np.int64)
        self.state_checks += self.core.scan_motions(a, b, codes)
        for k in np.flatnonzero(codes == UNDECIDED):
            end, m = self._scan(a[k], b[k], True)
            codes[k] = FREE if end >= m else UNDECIDED
        return codes == FREE

    def check_path_dense(self, path: np.ndarray, factor: float = DENSE_FACTOR) -> bool:
        """Every state of the path and every step at resolution / factor between them, with no
        skipping: the re-validation a returned path must pass. One compiled pass."""
        from metaplanner.planning.collision.core import FREE, HIT

        path = np.ascontiguousarray(np.atleast_2d(path), dtype=float)
        if len(path) == 0 or path.shape[1] != self.robot.dof or not self.in_bounds(path):
            return False
        pos = 0
        while True:
            end, code = self.core.scan_dense(path, float(factor), pos)
            self.state_checks += end + (code != FREE) - pos
            if code == FREE:
                return True
            state = path[0] if end == 0 else self.core.last_state
            if code == HIT or not self._settle(state):
                return False
            pos = end + 1


def _placed(poses: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(N, G, 3) world positions of each shape's local point (G, 3) under poses (N, G, 4, 4)."""
    return (poses[:, :, :3, :3] @ local[:, :, None])[..., 0] + poses[:, :, :3, 3]
