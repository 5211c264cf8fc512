"""Shared fixtures and the independent dense re-check used to test the claim that no returned
path collides with the scene it is labelled with."""

from __future__ import annotations

import itertools

import fcl
import numpy as np
import pytest

from adapters.fcl_world import fcl_geometry
from metaplanner import app
from metaplanner.geometry import Pose, Shape
from metaplanner.robot import Robot
from metaplanner.scene import Mutation, MutationOp, Scene


def independent_collisions(
    robot: Robot, scene: Scene, path: np.ndarray, factor: float = 2.0
) -> list[int]:
    """Indices of interpolated states (every joint moving at most resolution / factor per step,
    linear interpolation written here, not the project's) that touch an obstacle, checked
    pairwise with plain fcl.collide: no manager, no bounding-sphere pass, no SamPP skipping."""
    obstacles = [
        fcl.CollisionObject(
            fcl_geometry(o.shape), fcl.Transform(o.pose.rotation(), np.array(o.pose.position))
        )
        for o in scene.obstacles()
    ]
    geoms = [
        (i, g.pose.matrix(), fcl.CollisionObject(fcl_geometry(g.shape), fcl.Transform()))
        for i, part in enumerate(robot.parts)
        for g in part.geometry
    ]
    states = [path[0]]
    for a, b in itertools.pairwise(path):
        n = int(np.ceil(np.max(np.abs(b - a) / (robot.resolutions / factor)))) or 1
        states.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    bad = []
    req = fcl.CollisionRequest()
    frames = robot.fk(np.array(states))
    for s, fr in enumerate(frames):
        hit = False
        for part_i, local, obj in geoms:
            m = fr[part_i] @ local
            obj.setTransform(fcl.Transform(m[:3, :3], m[:3, 3]))
            if any(fcl.collide(obj, o, req, fcl.CollisionResult()) for o in obstacles):
                hit = True
                break
        if hit:
            bad.append(s)
    return bad


@pytest.fixture(scope="session")
def planar():
    return app.scenario("planar-2link-spheres")


@pytest.fixture(scope="session")
def arm6():
    return app.scenario("arm6-free")


def trapped_scene(sc) -> Scene:
    """The planar 2-link scenario with small spheres 2 mm beside both links at the start and
    at the goal: both stay valid, but every motion out of them collides within a step, so no
    path exists (a real scene, not a stubbed checker)."""
    scene = sc.scene()
    robot = sc.robot
    k = 0
    for q in (sc.start, sc.goal):
        frames = robot.fk(q)[0]
        for i, part in enumerate(robot.parts):
            shape = part.geometry[0].shape
            base = frames[robot._parent_index[i]] if robot._parent_index[i] >= 0 else np.eye(4)
            p0, p1 = base[:3, 3], frames[i][:3, 3]
            along = (p1 - p0) / np.linalg.norm(p1 - p0)
            side = np.array([-along[1], along[0], 0.0])
            r = 0.03
            for t in np.linspace(0.15, 0.95, 6):
                for sgn in (-1.0, 1.0):
                    c = p0 + t * (p1 - p0) + sgn * side * (shape.radius + r + 0.002)
                    scene.apply(
                        Mutation(
                            MutationOp.UPSERT, f"trap{k}", Shape("sphere", radius=r), Pose(tuple(c))
                        )
                    )
                    k += 1
    return scene
