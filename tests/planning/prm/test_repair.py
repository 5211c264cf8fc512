"""What a scene change may touch (planning/prm/repair.py `affected`): never less than what it
does touch, checked against a world holding only the changed obstacle; and, with the robot's
and the obstacle's oriented boxes beside their spheres, far less than the spheres alone
would mark on a flat robot (the DFL door's panel)."""

from __future__ import annotations

import numpy as np
import pytest

from metaplanner import app
from metaplanner.model.geometry import Pose, Shape
from metaplanner.model.scene import Obstacle, Scene
from metaplanner.planning.collision.tables import shape_box
from metaplanner.planning.motion import shape_sphere
from metaplanner.planning.prm.repair import Volume, affected, clearances, displacement_bound


def _quaternion(rng: np.random.Generator) -> tuple[float, float, float, float]:
    q = rng.normal(size=4)
    return tuple(float(v) for v in q / np.linalg.norm(q))


def _obstacles(rng: np.random.Generator, around: np.ndarray, n: int) -> list[Obstacle]:
    """Obstacles of every primitive kind at random poses near the robot."""
    kinds = [
        Shape("sphere", radius=0.08),
        Shape("box", size=(0.3, 0.05, 0.12)),
        Shape("capsule", radius=0.04, length=0.25),
        Shape("cylinder", radius=0.05, length=0.2),
    ]
    return [
        Obstacle(
            f"o{i}",
            kinds[i % len(kinds)],
            Pose(tuple(float(v) for v in around + rng.uniform(-0.6, 0.6, 3)), _quaternion(rng)),
        )
        for i in range(n)
    ]


@pytest.mark.parametrize("name", ["dfl-door-narrow", "vishard10-two-walls"])
def test_what_a_changed_obstacle_touches_is_always_marked(name):
    sc = app.scenario(name)
    world = app.world_for(sc)
    robot = world.robot
    rng = np.random.default_rng(7)
    bound = displacement_bound(world)
    base = world.shape_spheres(sc.start)[0][0].mean(axis=0)  # the robot's middle
    touched = {"vertices": 0, "edges": 0}
    for obstacle in _obstacles(rng, base, 12):
        alone = app.world_for(sc, Scene([obstacle]))
        V = rng.uniform(robot.lower, robot.upper, (300, robot.dof))
        # short edges, as a roadmap's nearest-neighbour links are
        W = np.clip(V + rng.normal(scale=0.05, size=V.shape), robot.lower, robot.upper)
        pairs = np.column_stack([np.arange(300), np.arange(300, 600)])
        both = np.vstack([V, W])
        costs = world.metric.distances(V, W)
        vm, em = affected(world, both, pairs, costs, [obstacle], bound)
        hit = ~alone.validity(both, stop_at_first=False)
        assert not (hit & ~vm).any(), f"{obstacle}: a vertex in collision was not marked"
        blocked = ~alone.check_motions(V, W)
        marked = em | vm[pairs[:, 0]] | vm[pairs[:, 1]]
        assert not (blocked & ~marked).any(), f"{obstacle}: a blocked edge was not marked"
        touched["vertices"] += int(hit.sum())
        touched["edges"] += int(blocked.sum())
    assert touched["vertices"] > 0 and touched["edges"] > 0  # the check had something to find


def test_boxes_mark_far_fewer_vertices_of_the_door_than_spheres_alone():
    """The door's sphere is as wide as the door: on its swing, a pillar near the door's path
    is inside it for most configurations, and inside the panel's box for few."""
    sc = app.scenario("dfl-door-narrow")
    world = app.world_for(sc)
    pillar = next(o for o in sc.scene().obstacles() if o.id == "pillar2")
    rng = np.random.default_rng(3)
    V = rng.uniform(world.robot.lower, world.robot.upper, (400, world.robot.dof))
    V = V[world.validity(V, stop_at_first=False)]
    v = Volume.of(pillar)
    centres, radii = world.shape_spheres(V)
    by_spheres = (np.linalg.norm(centres - v.centre, axis=2) - radii - v.radius).min(axis=1)
    by_boxes = clearances(world, V, [v])
    assert np.all(by_boxes >= by_spheres - 1e-12)  # never looser: the largest of the bounds
    spheres_marked, boxes_marked = int((by_spheres <= 0).sum()), int((by_boxes <= 0).sum())
    assert spheres_marked > len(V) // 4, spheres_marked
    assert boxes_marked * 4 < spheres_marked, (boxes_marked, spheres_marked)


def _numpy_clearances(world, q: np.ndarray, volumes: list[Volume]) -> np.ndarray:
    """The same three bounds as the compiled ones, written out in numpy from the world's
    shape poses: an independent account of what `clearances` must return."""
    poses = world.geometry_poses(q)  # (N, G, 4, 4)
    rot, pos = poses[:, :, :3, :3], poses[:, :, :3, 3]
    spheres = [shape_sphere(s) for s in world.shapes]
    boxes = [shape_box(s) for s in world.shapes]
    sc = np.array([c for c, _ in spheres], dtype=float).reshape(-1, 3)
    sr = np.array([r for _, r in spheres], dtype=float)
    bc = np.array([c for c, _ in boxes], dtype=float).reshape(-1, 3)
    bh = np.array([h for _, h in boxes], dtype=float).reshape(-1, 3)
    centres = np.einsum("ngij,gj->ngi", rot, sc) + pos
    box_c = np.einsum("ngij,gj->ngi", rot, bc) + pos

    def gap(points, centre, r, half):  # distance to boxes, in each box's own axes
        local = np.einsum("...ji,...j->...i", r, points - centre)
        return np.linalg.norm(np.maximum(np.abs(local) - half, 0.0), axis=-1)

    out = np.full(len(q), np.inf)
    for v in volumes:
        by_spheres = np.linalg.norm(centres - v.centre, axis=2) - sr - v.radius
        in_box = gap(centres, v.box_centre, v.rotation, v.half) - sr
        around = gap(v.centre, box_c, rot, bh) - v.radius
        out = np.minimum(out, np.maximum(np.maximum(by_spheres, in_box), around).min(axis=1))
    return out


@pytest.mark.parametrize("name", ["dfl-door-narrow", "scara-door-many", "vishard10-two-walls"])
def test_compiled_clearances_are_the_bounds_written_out_in_numpy(name):
    """The compiled bounds (a scene change's marking on the map's core) against numpy's, for
    obstacles of every primitive kind at random poses and random robot states."""
    sc = app.scenario(name)
    world = app.world_for(sc)
    robot = world.robot
    rng = np.random.default_rng(11)
    q = rng.uniform(robot.lower, robot.upper, (250, robot.dof))
    base = world.shape_spheres(sc.start)[0][0].mean(axis=0)
    volumes = [Volume.of(o) for o in _obstacles(rng, base, 8)]
    singly = []
    for v in volumes:
        got = clearances(world, q, [v])
        np.testing.assert_allclose(got, _numpy_clearances(world, q, [v]), rtol=0, atol=1e-9)
        singly.append(got)
    both = np.stack(singly)
    assert np.isfinite(both).all() and (both <= 0).any() and (both > 0).any()
    np.testing.assert_allclose(clearances(world, q, volumes), both.min(axis=0), rtol=0, atol=0)
    assert np.all(clearances(world, q, []) == np.inf)
