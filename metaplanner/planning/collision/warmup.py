"""Compile (or load from numba's on-disk cache) every kernel before it is first needed: a
cold compile takes a minute or more, a cache load a fraction of a second. Test sessions and
long-lived processes call `warm_up` once at start so no timed operation pays for it; CI runs
`python -m metaplanner.planning.collision.warmup` once before the tests, so worker processes
started together load the cache instead of each compiling it."""

from __future__ import annotations

import logging
import time

import numpy as np

from metaplanner.model.geometry import PlacedShape, Pose, Shape
from metaplanner.model.robot import BaseJoint, JointType, Part, Robot


def _tetra() -> Shape:
    v = np.array([[0, 0, 0], [0.2, 0, 0], [0, 0.2, 0], [0, 0, 0.2]], dtype=float)
    f = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]], dtype=np.int32)
    return Shape("mesh", vertices=v, faces=f, source="warm-up")


def warm_up() -> None:
    """Run every entry point once on a small robot with every shape kind, a dependent joint
    and a movable base, among obstacles of every kind."""
    from metaplanner.model.scene import Obstacle, Scene
    from metaplanner.planning.cancel import Stop
    from metaplanner.planning.collision.kernels import VOL_ROW
    from metaplanner.planning.motion import MotionChecker
    from metaplanner.planning.rrt import RRT, RrtParams

    kinds = [
        Shape("sphere", radius=0.05),
        Shape("box", size=(0.1, 0.1, 0.1)),
        Shape("capsule", radius=0.03, length=0.2),
        Shape("cylinder", radius=0.03, length=0.2),
        _tetra(),
    ]
    base = [
        BaseJoint("x", JointType.TRANS, "x", -1.0, 1.0),
        BaseJoint("r", JointType.ROT, "z", -3.1, 3.1),
    ]
    parts = [
        Part(0, "a", None, JointType.ROT, a=0.3, geometry=tuple(PlacedShape(s) for s in kinds[:3])),
        Part(
            1,
            "b",
            0,
            JointType.ROT_DPT,
            a=0.3,
            refjoint=0,
            table=((-3.2, -1.0), (3.2, 1.0)),
            geometry=tuple(PlacedShape(s) for s in kinds[3:]),
        ),
    ]
    robot = Robot.build("warm-up", base, parts, self_collision=True)
    scene = Scene([Obstacle(f"o{i}", s, Pose((0.4, 0.1 * i, 0.0))) for i, s in enumerate(kinds)])

    class _Plain(MotionChecker):  # no exact backend: undecided pairs do not occur here
        def _exact_obstacle(self, gi, pose, oid):
            return True

        def _exact_self(self, gi, pose_i, gj, pose_j):
            return True

    world = _Plain(robot)
    for o in scene.obstacles():
        world._set_obstacle(o.id, o.shape, o.pose.matrix())
    world.scene_version = 0
    q = np.zeros((2, robot.dof))
    q[1] += 0.5
    world.validity(q, stop_at_first=False)
    world.validity(q)
    world.check_motion(q[0], q[1])
    world.valid_prefix(q[0], q[1])
    world.check_motions(q, q[::-1])
    world.check_path_dense(q)
    world.core.shape_poses(q[0])
    world.shape_gaps(q, np.zeros((1, VOL_ROW)))
    for bi in (False, True):
        RRT(world, RrtParams(max_nodes=200), bi).solve(
            q[0], q[1], np.random.default_rng(0), Stop(0.05)
        )


_warmed = False


def warm_up_once() -> None:
    """`warm_up`, the first time a process asks."""
    global _warmed
    if not _warmed:
        _warmed = True  # first: warm_up builds a world of its own, which asks again
        warm_up()


def main() -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    t0 = time.perf_counter()
    warm_up()
    logging.getLogger(__name__).info("compiled kernels ready in %.1f s", time.perf_counter() - t0)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
