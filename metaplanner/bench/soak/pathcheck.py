"""The soak's independent dense path check: every solved or published path against the scene
version it is labelled with, with an interpolation of its own (every joint moving at most a
quarter of the robot's resolution per step, finer than the planner's dense check) and plain
pairwise fcl.collide per robot shape and obstacle: no broad phase, no bounding spheres, none of
the planner's collision code. The soak keeps the scene of every version (SceneMirror) so a path
is checked against the scene it claims, not the current one."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import fcl
import numpy as np

from metaplanner.adapters.fcl.world import fcl_geometry
from metaplanner.model.geometry import Shape
from metaplanner.model.robot import Robot
from metaplanner.model.scene import Mutation, Obstacle, Scene

#: Interpolation step as a fraction of the robot's per-joint resolution (the planner's own
#: dense re-check uses a half).
CHECK_FACTOR = 4.0
#: An obstacle with an extent or position beyond this [m] is not handed to libfcl (it crashes
#: on absurd magnitudes): a path labelled with such a scene is counted unverifiable instead.
SANE_EXTENT_M = 1e5


class SceneMirror:
    """The scene at every version of one daemon instance, from the same mutations in the
    same order (the soak's scene writer is the only writer)."""

    def __init__(self, scene: Scene) -> None:
        self._initial = scene
        self.reset()

    def reset(self) -> None:
        """A new daemon instance: back to the scenario's scene at version 0."""
        self.scene = Scene(list(self._initial.obstacles()))
        self.versions: dict[int, tuple[Obstacle, ...]] = {
            self.scene.version: tuple(self.scene.obstacles())
        }

    def applied(self, mutations: list[Mutation], version: int) -> bool:
        """The daemon applied `mutations` as `version`; False if the mirror disagrees (that
        version is then unknown)."""
        try:
            mine = self.scene.apply(mutations)
        except Exception:
            return False
        if mine != version:
            return False
        self.versions[version] = tuple(self.scene.obstacles())
        return True


@dataclass
class CheckCounts:
    checked: int = 0
    colliding: int = 0
    unknown_version: int = 0  # unverifiable: no mirror of the scene version it is labelled with
    absurd_scene: int = 0  # unverifiable: its scene holds an obstacle libfcl cannot take
    states: int = 0
    pairs: int = 0  # fcl.collide calls (the bounding-sphere pass skips disjoint pairs)

    @property
    def unverifiable(self) -> int:
        return self.unknown_version + self.absurd_scene


class PathChecker:
    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.counts = CheckCounts()
        self._geoms = [
            (
                i,
                g.pose.matrix(),
                fcl.CollisionObject(fcl_geometry(g.shape), fcl.Transform()),
                bounding_radius(g.shape),
            )
            for i, part in enumerate(robot.parts)
            for g in part.geometry
        ]
        #: by the identities of a version's obstacles (the mirror keeps them alive): the FCL
        #: objects, their centres and bounding radii; None when one is absurd
        self._obstacles: dict[tuple[int, ...], tuple[list, np.ndarray, np.ndarray] | None] = {}
        self.colliding: list[dict] = []

    def check(self, path: np.ndarray | list, obstacles: tuple[Obstacle, ...] | None) -> None:
        if obstacles is None:
            self.counts.unknown_version += 1
            return
        found = self._fcl_obstacles(obstacles)
        if found is None:
            self.counts.absurd_scene += 1
            return
        objs, centres, radii = found
        states = self._interpolate(np.asarray(path, dtype=float))
        self.counts.checked += 1
        self.counts.states += len(states)
        req = fcl.CollisionRequest()
        frames = self.robot.fk(states)
        for part_i, local, obj, r in self._geoms:
            world = frames[:, part_i] @ local  # (states, 4, 4)
            # pairs whose bounding spheres overlap (a conservative pass: it only skips pairs
            # that cannot touch); each of those is decided by fcl.collide
            gap = np.linalg.norm(world[:, None, :3, 3] - centres[None], axis=2) - radii - r
            for s, k in zip(*np.nonzero(gap <= 1e-9), strict=True):
                m = world[s]
                obj.setTransform(fcl.Transform(m[:3, :3], m[:3, 3]))
                self.counts.pairs += 1
                if fcl.collide(obj, objs[k], req, fcl.CollisionResult()):
                    self.counts.colliding += 1
                    self.colliding.append(
                        {
                            "state": int(s),
                            "q": states[s].tolist(),
                            "obstacle": obstacles[k].id if k < len(obstacles) else k,
                            "path": [list(map(float, p)) for p in path],
                        }
                    )
                    return

    def _interpolate(self, path: np.ndarray) -> np.ndarray:
        step = self.robot.resolutions / CHECK_FACTOR
        states = [path[0]]
        for a, b in itertools.pairwise(path):
            n = int(np.ceil(np.max(np.abs(b - a) / step))) or 1
            states.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
        return np.asarray(states)

    def _fcl_obstacles(
        self, obstacles: tuple[Obstacle, ...]
    ) -> tuple[list, np.ndarray, np.ndarray] | None:
        key = tuple(id(o) for o in obstacles)
        if key not in self._obstacles:
            if len(self._obstacles) > 256:  # versions come and go: keep the cache small
                self._obstacles.clear()
            sane = all(_sane(o) for o in obstacles)
            self._obstacles[key] = (
                (
                    [
                        fcl.CollisionObject(
                            fcl_geometry(o.shape),
                            fcl.Transform(o.pose.rotation(), np.array(o.pose.position)),
                        )
                        for o in obstacles
                    ],
                    np.array([o.pose.position for o in obstacles], dtype=float).reshape(-1, 3),
                    np.array([bounding_radius(o.shape) for o in obstacles], dtype=float),
                )
                if sane
                else None
            )
        return self._obstacles[key]


def bounding_radius(s: Shape) -> float:
    """A sphere about the shape's own origin that holds all of it [m], with 1 mm to spare."""
    if s.kind == "sphere":
        r = s.radius
    elif s.kind == "box":
        r = 0.5 * float(np.linalg.norm(s.size))
    elif s.kind == "cylinder":
        r = math.hypot(s.radius, 0.5 * s.length)
    elif s.kind == "capsule":
        r = s.radius + 0.5 * s.length
    else:
        v = np.asarray(s.vertices, dtype=float).reshape(-1, 3)
        r = float(np.linalg.norm(v, axis=1).max()) if len(v) else 0.0
    return r * (1 + 1e-6) + 1e-3


def _sane(o: Obstacle) -> bool:
    values = [*o.pose.position]
    s = o.shape
    for name in ("radius", "length"):
        v = getattr(s, name, None)
        if v is not None:
            values.append(v)
    values.extend(getattr(s, "size", None) or ())
    vertices = getattr(s, "vertices", None)
    if vertices is not None:
        values.extend(float(v) for v in np.asarray(vertices).ravel())
    return all(math.isfinite(v) and abs(v) <= SANE_EXTENT_M for v in values)
