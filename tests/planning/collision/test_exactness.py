"""The collision core against plain pairwise FCL: a state it calls free is free under exact
geometry, and a state it calls colliding collides (every built-in scenario, and every pair of
shape kinds at random poses)."""

from __future__ import annotations

import zlib

import fcl
import numpy as np
import pytest

from metaplanner import app
from metaplanner.adapters.fcl.world import CollisionWorld, fcl_geometry
from metaplanner.model.geometry import PlacedShape, Pose, Shape
from metaplanner.model.robot import BaseJoint, JointType, Part, Robot
from metaplanner.model.scenario import builtin_names
from metaplanner.model.scene import Mutation, MutationOp, Obstacle, Scene
from metaplanner.planning.collision.core import FREE, HIT, UNDECIDED


def pairwise_fcl(world: CollisionWorld, scene: Scene, q: np.ndarray) -> np.ndarray:
    """Validity by plain fcl.collide of every robot shape against every obstacle and of
    every self-collision pair: no manager, no bounds, no core."""
    obstacles = [
        fcl.CollisionObject(
            fcl_geometry(o.shape), fcl.Transform(o.pose.rotation(), np.array(o.pose.position))
        )
        for o in scene.obstacles()
    ]
    shapes = [fcl.CollisionObject(fcl_geometry(s), fcl.Transform()) for s in world.shapes]
    req = fcl.CollisionRequest()
    pairs = world.self_pairs if world.self_collision else []
    out = np.ones(len(q), dtype=bool)
    for n, poses in enumerate(world.geometry_poses(q)):
        for obj, m in zip(shapes, poses, strict=True):
            obj.setTransform(fcl.Transform(m[:3, :3], m[:3, 3]))
        hit = any(fcl.collide(s, o, req, fcl.CollisionResult()) for s in shapes for o in obstacles)
        hit = hit or any(
            fcl.collide(shapes[i], shapes[j], req, fcl.CollisionResult()) for i, j in pairs
        )
        out[n] = not hit
    return out


@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_scenario_agrees_with_pairwise_fcl(name):
    sc = app.scenario(name)
    scene = sc.scene()
    world = app.world_for(sc, scene)
    q = np.random.default_rng(4).uniform(sc.robot.lower, sc.robot.upper, (120, sc.robot.dof))
    ok = world.validity(q, stop_at_first=False)
    truth = pairwise_fcl(world, scene, q)
    assert not np.any(ok & ~truth), "a colliding state was called free"
    assert np.array_equal(ok, truth)


def _free_body(shape: Shape) -> Robot:
    """A shape on a free-flying base: three translations and three wrapping rotations."""
    base = [BaseJoint(a, JointType.TRANS, a, -1.0, 1.0) for a in "xyz"]
    base += [BaseJoint("r" + a, JointType.ROT, a, -np.pi, np.pi) for a in "xyz"]
    part = Part(0, "body", None, JointType.RIGID, geometry=(PlacedShape(shape),))
    return Robot.build("body", base, [part])


def _box_mesh(size) -> Shape:
    import trimesh

    from metaplanner.adapters.meshes import mesh_from_arrays

    m = trimesh.creation.box(size)
    return mesh_from_arrays(m.vertices, m.faces, "box")


def _ico_mesh(r: float) -> Shape:
    import trimesh

    from metaplanner.adapters.meshes import mesh_from_arrays

    m = trimesh.creation.icosphere(subdivisions=2, radius=r)
    return mesh_from_arrays(m.vertices, m.faces, "ico")


SHAPES = {
    "sphere": lambda: Shape("sphere", radius=0.3),
    "box": lambda: Shape("box", size=(0.6, 0.3, 0.4)),
    "capsule": lambda: Shape("capsule", radius=0.15, length=0.6),
    "cylinder": lambda: Shape("cylinder", radius=0.2, length=0.5),
    "flat-cylinder": lambda: Shape("cylinder", radius=0.3, length=0.1),
    "box-mesh": lambda: _box_mesh((0.5, 0.4, 0.2)),
    "ico-mesh": lambda: _ico_mesh(0.3),
}
KINDS = list(SHAPES)


@pytest.mark.parametrize("a", KINDS)
@pytest.mark.parametrize("b", KINDS)
def test_every_pair_of_shape_kinds_agrees_with_fcl(a, b):
    """Random poses of shape a (the robot) around shape b (an obstacle at a random pose):
    the core's code against fcl.collide (grazing contact may stay undecided)."""
    robot = _free_body(SHAPES[a]())
    scene = Scene(
        [Obstacle("o", SHAPES[b](), Pose.from_xyz_rpy((0.05, -0.1, 0.02), (0.3, -0.7, 1.1)))]
    )
    world = CollisionWorld(robot, scene)
    rng = np.random.default_rng(zlib.crc32(f"{a}|{b}".encode()))
    q = rng.uniform(robot.lower, robot.upper, (400, robot.dof))
    q[:, :3] *= 0.6
    codes = np.array([world.core.state(x)[0] for x in q])
    truth = pairwise_fcl(world, scene, q)
    assert not np.any((codes == FREE) & ~truth), "the core called a colliding pose free"
    assert not np.any((codes == HIT) & truth), "the core called a free pose colliding"
    # GJK settles cylinders; only grazing contact could stay undecided
    assert np.mean(codes == UNDECIDED) <= 0.005
    assert np.array_equal(world.validity(q, stop_at_first=False), truth)  # undecided settled
    assert 0.05 < truth.mean() < 0.95  # both kinds occur


@pytest.mark.parametrize("kind", ["capsule", "cylinder"])
def test_a_rounded_obstacle_beside_a_dense_mesh_agrees_with_fcl(kind):
    """A person-sized capsule (or cylinder) at random places around scara-door's
    29,744-triangle panel, many within a few centimetres of it: the distance-field and axis
    prunes of a rounded shape against a mesh (narrow.py) stay exact."""
    from metaplanner.model.scene import Mutation, MutationOp

    sc = app.scenario("scara-door")
    rng = np.random.default_rng(zlib.crc32(kind.encode()))
    q = rng.uniform(sc.robot.lower, sc.robot.upper, (300, sc.robot.dof))
    scene = Scene([])
    world = CollisionWorld(sc.robot, scene)
    shapes = [fcl.CollisionObject(fcl_geometry(s), fcl.Transform()) for s in world.shapes]
    req = fcl.CollisionRequest()
    mesh = world.shapes[-1]  # the door panel
    codes, truth = [], []
    for n, poses in enumerate(world.geometry_poses(q)):
        r, length = rng.uniform(0.05, 0.3), rng.uniform(0.2, 1.2)
        # lying along the panel beside one of its faces, a few centimetres off or into it
        tri = poses[-1][:3, :3] @ mesh.vertices[mesh.faces[rng.integers(len(mesh.faces))]].T
        tri = tri.T + poses[-1][:3, 3]
        normal = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        normal /= np.linalg.norm(normal)
        along = np.cross(normal, rng.normal(size=3))
        along /= np.linalg.norm(along)
        at = tri.mean(axis=0) + normal * (r + rng.uniform(-0.02, 0.05))
        frame = np.column_stack([normal, np.cross(along, normal), along])  # z: the axis
        pose = Pose.from_matrix(frame, at)
        shape = Shape(kind, radius=float(r), length=float(length))
        scene.apply(Mutation(MutationOp.UPSERT, "person", shape, pose))
        codes.append(world.core.state(q[n])[0])
        person = fcl.CollisionObject(
            fcl_geometry(shape), fcl.Transform(pose.rotation(), np.array(pose.position))
        )
        for obj, m in zip(shapes, poses, strict=True):
            obj.setTransform(fcl.Transform(m[:3, :3], m[:3, 3]))
        hit = any(fcl.collide(o, person, req, fcl.CollisionResult()) for o in shapes) or any(
            fcl.collide(shapes[i], shapes[j], req, fcl.CollisionResult())
            for i, j in world.self_pairs
        )
        truth.append(not hit)
    codes, truth = np.array(codes), np.array(truth)
    assert not np.any((codes == FREE) & ~truth), "the core called a colliding state free"
    assert not np.any((codes == HIT) & truth), "the core called a free state colliding"
    assert 0.2 < truth.mean() < 0.8  # both occur


def test_the_core_and_its_padded_copy_follow_each_move_of_an_obstacle():
    """The core keeps each obstacle's table row until that obstacle changes (and a padded
    copy takes its rows when it follows): after each move of the DFL door's pillar, there and
    back, the core agrees with pairwise FCL at the new poses, and a state the padded copy
    calls free is free."""
    sc = app.scenario("dfl-door-narrow")
    scene = sc.scene()
    world = app.world_for(sc, scene)
    pillar = next(o for o in scene.obstacles() if o.id == "pillar2")
    home = pillar.pose
    padded = world.core.padded(0.002)
    rng = np.random.default_rng(5)
    q = rng.uniform(sc.robot.lower, sc.robot.upper, (150, sc.robot.dof))
    truths = []
    for step in [*rng.uniform(-0.3, 0.3, (4, 3)), None]:
        pos = home.position if step is None else tuple(np.add(home.position, step))
        scene.apply([Mutation(MutationOp.MOVE, "pillar2", pose=Pose(tuple(pos), home.quaternion))])
        ok = world.validity(q, stop_at_first=False)
        truth = pairwise_fcl(world, scene, q)
        assert np.array_equal(ok, truth)
        padded.follow(world.core)
        codes = np.array([padded.state(s)[0] for s in q])
        assert not np.any((codes == FREE) & ~truth), "the padded copy kept a stale pose"
        truths.append(truth)
    assert len({t.tobytes() for t in truths}) >= 4  # the moves change what collides
    assert np.array_equal(truths[-1], pairwise_fcl(world, sc.scene(), q))  # back home
