"""The collision core's Python face: one robot, its obstacles by id, the packed tables, the
scratch buffers and thin calls into the kernels. Knows nothing of the World protocol (that
is planning/motion.py) nor of any exact backend (undecided pairs are handed back)."""

from __future__ import annotations

import numpy as np

from metaplanner.model.geometry import Shape
from metaplanner.model.robot import Robot
from metaplanner.planning.collision import kernels as K
from metaplanner.planning.collision.jitcache import refresh_kernels
from metaplanner.planning.collision.prims import FREE, HIT, UNDECIDED
from metaplanner.planning.collision.tables import (
    G_BOXC,
    G_BOXH,
    G_KIND,
    G_PARAM,
    O_BOXC,
    O_BOXH,
    O_KIND,
    O_PARAM,
    ROB_SHAPE0,
    ROB_SHAPES,
    mesh_key,
    mesh_table,
    obstacle_row,
    pad_rows,
    robot_table,
    scene_table,
)

__all__ = ["FREE", "HIT", "UNDECIDED", "UNDECIDED_CAP", "CollisionCore"]

UNDECIDED_CAP = K.UNDECIDED_CAP


class CollisionCore:
    """Batched, compiled validity for one robot among obstacles. Not thread-safe (one set of
    scratch buffers). A padded copy (`padded`) grows every convex shape, the robot's and the
    obstacles', by its pad (tables.pad_rows): FREE then proves a clearance
    (planning/certify.py)."""

    def __init__(self, robot: Robot, self_pairs: list[tuple[int, int]]) -> None:
        refresh_kernels()
        self.robot = robot
        self.self_pairs = list(self_pairs)
        self._robot_meshes = [
            pl.shape for part in robot.parts for pl in part.geometry if pl.shape.kind == "mesh"
        ]
        self.msh, roots = mesh_table(self._robot_meshes)
        self._mesh_keys = set(roots)
        self.rob = robot_table(robot, self.self_pairs, roots)
        self.pad = 0.0
        self._roots = roots
        self._scratch()
        self._obstacles: dict[str, tuple[Shape, np.ndarray]] = {}
        #: each obstacle's unpadded table row, kept until it changes: building the 400 rows of
        #: scara-door-many took 2.8 ms of a refresh's 3.1, on every core (the world's and each
        #: padded one) after every change of one obstacle
        self._rows: dict[str, np.ndarray] = {}
        self.row_ids: list[str] = []  # scene table row - 1 -> obstacle id
        self.scn, _ = scene_table(np.zeros((0, 32)))
        self._dirty = False
        self.generation = 0  # counts obstacle changes (a padded copy follows them)

    def _scratch(self) -> None:
        robot = self.robot
        n_shapes = sum(len(p.geometry) for p in robot.parts)
        self.buf = np.zeros(K.float_scratch(len(robot.parts), n_shapes, robot.dof))
        self.ibuf = np.zeros(K.IBUF, dtype=np.int64)
        off = 16 * len(robot.parts) + 16 * n_shapes
        self.last_state = self.buf[off : off + robot.dof]  # the state a motion scan stopped at
        self.undecided = self.ibuf[2 * K.STACK : 2 * K.STACK + 2 * K.UNDECIDED_CAP].reshape(-1, 2)

    def copy(self) -> CollisionCore:
        """A copy with its own scratch buffers that shares the tables (another thread may
        check states with it; call `follow` to take this core's obstacles again)."""
        c = object.__new__(CollisionCore)
        c.__dict__.update(self.__dict__)
        c._scratch()
        c.generation = -1
        c.follow(self)
        return c

    def padded(self, pad: float) -> CollisionCore:
        """A copy with every convex shape grown by `pad` [m], its own scratch buffers, this
        core's meshes and obstacles (call `follow` before each use to keep them)."""
        c = self.copy()
        c.pad = float(pad)
        c.rob = self.rob.copy()
        g0, n = int(c.rob[0, ROB_SHAPE0]), int(c.rob[0, ROB_SHAPES])
        pad_rows(c.rob[g0 : g0 + n], G_KIND, G_PARAM, G_BOXC, G_BOXH, c.pad)
        c._dirty = True  # its obstacles are padded when their table is built
        return c

    # -- obstacles ---------------------------------------------------------------------------
    def set_obstacle(self, oid: str, shape: Shape, matrix: np.ndarray) -> None:
        self._obstacles[oid] = (shape, np.asarray(matrix, dtype=float))
        self._rows.pop(oid, None)
        self._dirty = True
        self.generation += 1

    def delete_obstacle(self, oid: str) -> None:
        del self._obstacles[oid]
        self._rows.pop(oid, None)
        self._dirty = True
        self.generation += 1

    def follow(self, other: CollisionCore) -> None:
        """Take other's obstacles and share its mesh table (a padded core mirrors its world's
        core; meshes are never padded, so the tables, distance fields included, agree)."""
        other.refresh()
        self.msh, self._roots, self._mesh_keys = other.msh, other._roots, other._mesh_keys
        if self.generation != other.generation:
            self._obstacles = dict(other._obstacles)
            self._rows = dict(other._rows)  # (other's are complete: refreshed above)
            self._dirty = True
            self.generation = other.generation

    def obstacle_kinds(self) -> set[str]:
        return {shape.kind for shape, _ in self._obstacles.values()}

    def refresh(self) -> None:
        """Rebuild the scene table (and the mesh table when obstacle meshes changed) after
        obstacles were set or deleted."""
        if not self._dirty:
            return
        meshes = [s for s, _ in self._obstacles.values() if s.kind == "mesh"]
        keys = {mesh_key(s) for s in meshes} | set(self._roots)
        if keys != self._mesh_keys:
            self.msh, roots = mesh_table(self._robot_meshes + meshes)
            self._roots, self._mesh_keys = roots, set(roots)
            self._rows = {}  # (a mesh obstacle's row holds its place in the mesh table)
        ids = list(self._obstacles)
        rows = np.zeros((len(ids), 32))
        for k, oid in enumerate(ids):
            row = self._rows.get(oid)
            if row is None:
                shape, matrix = self._obstacles[oid]
                root = self._roots[mesh_key(shape)] if shape.kind == "mesh" else -1
                row = self._rows[oid] = obstacle_row(shape, matrix, root)
            rows[k] = row
        if self.pad > 0.0:
            pad_rows(rows, O_KIND, O_PARAM, O_BOXC, O_BOXH, self.pad)
        self.scn, order = scene_table(rows)
        self.row_ids = [ids[i] for i in order]
        self._dirty = False

    def obstacle_id(self, row: int) -> str:
        """The id of the obstacle at a scene-table row (as reported in undecided pairs)."""
        return self.row_ids[row - 1]

    # -- kernels -----------------------------------------------------------------------------
    def shape_poses(self, q: np.ndarray) -> np.ndarray:
        """(G, 4, 4) world poses of the robot shapes for one configuration (a copy)."""
        return K.poses_of(np.ascontiguousarray(q, dtype=float), self.rob, self.buf).copy()

    def state(self, q: np.ndarray) -> tuple[int, int]:
        """(code, undecided pairs) of one configuration; the pairs are in `undecided`."""
        self.refresh()
        return K.state_code(q, self.rob, self.scn, self.msh, self.buf, self.ibuf)

    def scan_states(
        self, q: np.ndarray, order: np.ndarray, pos: int, stop_first: bool, codes: np.ndarray
    ) -> tuple[int, int]:
        self.refresh()
        return K.scan_states(
            q, order, pos, stop_first, codes, self.rob, self.scn, self.msh, self.buf, self.ibuf
        )

    def scan_motion(
        self, a: np.ndarray, b: np.ndarray, raked: bool, pos: int
    ) -> tuple[int, int, int]:
        self.refresh()
        return K.scan_motion(a, b, raked, pos, self.rob, self.scn, self.msh, self.buf, self.ibuf)

    def scan_motions(self, a: np.ndarray, b: np.ndarray, codes: np.ndarray) -> int:
        self.refresh()
        return K.scan_motions(a, b, codes, self.rob, self.scn, self.msh, self.buf, self.ibuf)

    def scan_dense(self, path: np.ndarray, factor: float, pos: int) -> tuple[int, int]:
        self.refresh()
        return K.scan_dense(path, factor, pos, self.rob, self.scn, self.msh, self.buf, self.ibuf)

    def volume_gaps(
        self,
        q: np.ndarray,
        spheres: tuple[np.ndarray, np.ndarray],
        boxes: tuple[np.ndarray, np.ndarray],
        volumes: np.ndarray,
    ) -> np.ndarray:
        """(N,) per state, a lower bound of the distance between the robot's shapes (their
        local bounding spheres: centres, radii; boxes: centres, half extents) and the volumes
        (rows of K.VOL_ROW floats): kernels.volume_gaps."""
        q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
        out = np.empty(len(q))
        if len(q):
            K.volume_gaps(q, *spheres, *boxes, np.ascontiguousarray(volumes, float), out, self.rob)
        return out
