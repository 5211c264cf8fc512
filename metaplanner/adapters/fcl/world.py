"""The collision world's exact backend on python-fcl.

The compiled core (metaplanner.planning.collision, driven by planning/motion.py) settles
every pair it can in closed form; FCL answers the few it cannot (pairs involving a cylinder
between its outer and inner capsules) and `colliding_obstacles`. This module keeps an FCL
object per robot shape and per obstacle, in step with the scene.
"""

from __future__ import annotations

import fcl
import numpy as np

from metaplanner.model.geometry import Shape
from metaplanner.model.robot import Robot
from metaplanner.model.scene import Mutation, Obstacle, Scene
from metaplanner.planning.motion import MotionChecker, shape_sphere


def fcl_geometry(shape: Shape) -> fcl.CollisionGeometry:
    if shape.kind == "sphere":
        return fcl.Sphere(shape.radius)
    if shape.kind == "box":
        return fcl.Box(*shape.size)
    if shape.kind == "cylinder":
        return fcl.Cylinder(shape.radius, shape.length)
    if shape.kind == "capsule":
        return fcl.Capsule(shape.radius, shape.length)
    assert shape.vertices is not None and shape.faces is not None
    m = fcl.BVHModel()
    m.beginModel(len(shape.vertices), len(shape.faces))
    m.addSubModel(np.asarray(shape.vertices, dtype=float), np.asarray(shape.faces, dtype=np.int32))
    m.endModel()
    return m


#: The robot's FCL geometry by shape (identity, the shape kept alive beside it): a door's
#: 29,744-face mesh takes 94 ms to become a BVH, and every world of that robot would build it
#: again. Read-only during queries, so worlds share it (a CollisionObject holds a reference).
_ROBOT_GEOMETRY: dict[int, tuple[Shape, fcl.CollisionGeometry]] = {}
#: Entries kept at most (a process plans for a handful of robots).
_ROBOT_GEOMETRY_MAX = 256


def robot_geometry(shape: Shape) -> fcl.CollisionGeometry:
    """The FCL geometry of a robot shape, built once per shape object."""
    hit = _ROBOT_GEOMETRY.get(id(shape))
    if hit is not None and hit[0] is shape:
        return hit[1]
    if len(_ROBOT_GEOMETRY) >= _ROBOT_GEOMETRY_MAX:
        _ROBOT_GEOMETRY.pop(next(iter(_ROBOT_GEOMETRY)))
    geom = fcl_geometry(shape)
    _ROBOT_GEOMETRY[id(shape)] = (shape, geom)
    return geom


def _tf(m: np.ndarray) -> fcl.Transform:
    return fcl.Transform(m[:3, :3], m[:3, 3])


class CollisionWorld(MotionChecker):
    """Validity of robot configurations in a scene. Counts state and motion checks."""

    def __init__(self, robot: Robot, scene: Scene, self_collision: bool | None = None) -> None:
        super().__init__(robot, self_collision)
        self.scene = scene
        self._robot_objs = [
            fcl.CollisionObject(robot_geometry(s), fcl.Transform()) for s in self.shapes
        ]
        self._objs: dict[str, fcl.CollisionObject] = {}
        self._request = fcl.CollisionRequest()
        for o in scene.obstacles():
            self._insert(o)
        scene.subscribe(self._on_mutation)

    # -- scene replica ---------------------------------------------------------------------
    @property
    def scene_version(self) -> int:
        return self.scene.version

    def bounding_sphere(self, o: Obstacle) -> tuple[np.ndarray, float]:
        """World centre and radius of a sphere around an obstacle."""
        c, r = shape_sphere(o.shape)
        return (o.pose.matrix() @ np.append(c, 1.0))[:3], r

    def _insert(self, o: Obstacle) -> None:
        matrix = o.pose.matrix()
        self._objs[o.id] = fcl.CollisionObject(fcl_geometry(o.shape), _tf(matrix))
        self._set_obstacle(o.id, o.shape, matrix)

    def _on_mutation(self, m: Mutation, old: Obstacle | None, new: Obstacle | None) -> None:
        if new is None:
            del self._objs[m.id]
            self._delete_obstacle(m.id)
        elif (
            old is None
            or old.shape != new.shape
            or (new.shape.kind == "mesh" and old.shape is not new.shape)
        ):
            self._insert(new)
        else:  # same shape, new pose: move the FCL object in place
            matrix = new.pose.matrix()
            self._objs[m.id].setTransform(_tf(matrix))
            self._set_obstacle(m.id, new.shape, matrix)

    # -- exact narrow phase ----------------------------------------------------------------
    def _exact_obstacle(self, gi: int, pose: np.ndarray, oid: str) -> bool:
        obj = self._robot_objs[gi]
        obj.setTransform(_tf(pose))
        return bool(fcl.collide(obj, self._objs[oid], self._request, fcl.CollisionResult()))

    def _exact_self(self, gi: int, pose_i: np.ndarray, gj: int, pose_j: np.ndarray) -> bool:
        oi, oj = self._robot_objs[gi], self._robot_objs[gj]
        oi.setTransform(_tf(pose_i))
        oj.setTransform(_tf(pose_j))
        return bool(fcl.collide(oi, oj, self._request, fcl.CollisionResult()))

    def colliding_obstacles(self, q: np.ndarray) -> list[str]:
        """Ids of every obstacle that the configuration touches (for messages and tests)."""
        poses = self.geometry_poses(np.asarray(q, dtype=float)[None, :])[0]
        hits: set[str] = set()
        for gi, robj in enumerate(self._robot_objs):
            robj.setTransform(_tf(poses[gi]))
            for oid, obj in self._objs.items():
                if fcl.collide(robj, obj, self._request, fcl.CollisionResult()):
                    hits.add(oid)
        return sorted(hits)

    # -- clearance (the certified path check, planning/certify.py) ----------------------------
    def clearance(self, q: np.ndarray, enough: float | np.ndarray = np.inf) -> np.ndarray:
        """(N, dof) -> (N,) a lower bound on each state's clearance [m]: the distance from the
        robot's shapes to every obstacle, and half the distance between self-collision pairs
        (they approach each other at up to twice a point's speed); 0 for an invalid state.
        Pairs are taken nearest bounding spheres first; exact FCL distances only until the
        next pair's sphere bound reaches the nearest distance found (or `enough`)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        need = np.broadcast_to(np.asarray(enough, dtype=float), (len(q),))
        valid = self.validity(q, stop_at_first=False)
        poses = self.geometry_poses(q)
        spheres = [shape_sphere(s) for s in self.shapes]
        obstacles = [(self._objs[o.id], *self.bounding_sphere(o)) for o in self.scene.obstacles()]
        pairs = self.self_pairs if self.self_collision else []
        out = np.zeros(len(q))
        for s in np.flatnonzero(valid):
            centres = [(poses[s, gi] @ np.append(c, 1.0))[:3] for gi, (c, _) in enumerate(spheres)]
            cand: list[tuple[float, float, fcl.CollisionObject, fcl.CollisionObject]] = []
            for gi, robj in enumerate(self._robot_objs):
                for obj, oc, orad in obstacles:
                    lb = float(np.linalg.norm(centres[gi] - oc)) - spheres[gi][1] - orad
                    cand.append((lb, 1.0, robj, obj))
            for i, j in pairs:
                lb = float(np.linalg.norm(centres[i] - centres[j])) - spheres[i][1] - spheres[j][1]
                cand.append((0.5 * lb, 0.5, self._robot_objs[i], self._robot_objs[j]))
            best = np.inf
            placed: set[int] = set()
            for lb, w, a, b in sorted(cand, key=lambda c: c[0]):
                if lb >= min(best, need[s]):
                    best = min(best, lb)
                    break
                for gi, robj in enumerate(self._robot_objs):
                    if (robj is a or robj is b) and gi not in placed:
                        robj.setTransform(_tf(poses[s, gi]))
                        placed.add(gi)
                d = fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult())
                best = min(best, w * max(float(d), 0.0))
            out[s] = best
        return out
