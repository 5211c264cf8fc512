"""The certified path check (planning/certify.py, issue 12 item 3): the displacement bounds
really bound every robot point's motion, paths the planners return pass an independent finer
re-check, and a crafted grazing motion (0.02 mm into an obstacle between two sampled states,
like finding 5's) is refused by the certified check while the sampled check accepts it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from metaplanner import app
from metaplanner.model.geometry import Pose, Shape
from metaplanner.model.scene import Mutation, MutationOp
from metaplanner.planning import certify
from metaplanner.planning.collision.prims import FREE, HIT
from metaplanner.planning.solving import solve
from tests.support.collisions import independent_collisions


def _shape_points(shape) -> np.ndarray:
    """Points of a shape in its frame (homogeneous): mesh vertices, or the extreme points
    of a primitive along its axes."""
    if shape.kind == "mesh":
        v = np.asarray(shape.vertices, dtype=float)[::50]
    else:
        r = {"sphere": shape.radius, "box": 0.0}.get(shape.kind, getattr(shape, "radius", 0.0))
        h = 0.5 * (shape.length or 0.0) + (r if shape.kind == "capsule" else 0.0)
        if shape.kind == "box":
            sx, sy, sz = (0.5 * s for s in shape.size)
            v = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)])
        else:
            v = np.array([[r, 0, 0], [-r, 0, 0], [0, r, 0], [0, -r, 0], [0, 0, h], [0, 0, -h]])
    return np.hstack([v, np.ones((len(v), 1))])


@pytest.mark.parametrize(
    "name",
    [
        "planar-2link-spheres",
        "scara-door",
        "ssd-door",
        "dfl-door-narrow",
        "vishard10-two-walls",
        "arm6-free",
        "bracket-slot-room",
    ],
)
def test_no_robot_point_moves_faster_than_the_displacement_bounds(name):
    _bounded_speeds(name)


def _bounded_speeds(name: str) -> np.ndarray:
    """Per random small motion, the fastest shape point's travel over the certifier's bound
    on it (asserting every point stays within the bound)."""
    sc = app.scenario(name)
    world = app.world_for(sc, sc.scene())
    robot, bounds = sc.robot, certify.displacement_bounds(sc.robot)
    travel = certify.Certifier(world).travel
    shapes = [pl.shape for part in robot.parts for pl in part.geometry]
    points = [_shape_points(s) for s in shapes]
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.lower, robot.upper, size=(200, robot.dof))
    step = rng.normal(size=q.shape) * 1e-4
    q2 = np.clip(q + step, robot.lower, robot.upper)
    p1, p2 = world.geometry_poses(q), world.geometry_poses(q2)
    allowed = travel(q, q2)
    assert np.all(allowed <= np.abs(q2 - q) @ bounds + 1e-15)
    fastest = np.zeros(len(q))
    for g, pts in enumerate(points):
        moved = np.linalg.norm((p2[:, g] @ pts.T - p1[:, g] @ pts.T)[:, :3], axis=1)
        assert np.all(moved.max(axis=1) <= allowed * (1 + 1e-3) + 1e-12), (name, g)
        fastest = np.maximum(fastest, moved.max(axis=1))
    return fastest / allowed


def test_a_parallelogram_stage_moves_the_door_at_its_link_length_per_rad():
    """The DFL door's couplers counter-rotate each stage: the door translates, every point at
    0.59 m per rad of q1 and 0.48 of q2 (the stages' lengths, the robot file's weights). A
    bound that adds the link's and the coupler's rotations gave 5.2 and 4.0, and the
    certified check sampled nine times as many states."""
    sc = app.scenario("dfl-door-narrow")
    bounds = certify.displacement_bounds(sc.robot)
    weights = [p.weight for p in sc.robot.parts if p.type.independent]
    np.testing.assert_allclose(bounds, weights, rtol=0.05)
    ratio = _bounded_speeds("dfl-door-narrow")
    assert np.median(ratio) > 0.5  # tight: the fastest point moves at least half the bound


@pytest.mark.parametrize(
    ("name", "arm"), [("planar-2link-spheres", "RRT-cla"), ("planar-2link-spheres", "BiRRT-vis"),
                      ("scara-door", "RRT-cla")],
)  # fmt: skip
def test_returned_paths_pass_an_independent_finer_recheck(name, arm):
    sc = app.scenario(name)
    world = app.world_for(sc, sc.scene())
    spec = app.registry().get(arm)
    solved = 0
    for seed in range(6):
        r = solve(world, spec, sc.start, sc.goal, seed=seed, budget_ms=10_000)
        if r.status.value != "solved":
            continue
        solved += 1
        assert certify.path_free(world, r.path)
        assert independent_collisions(sc.robot, world.scene, r.path, factor=8.0) == []
    assert solved >= 4


def _grazing_motion(world, depth: float = 2e-5) -> np.ndarray:
    """A motion of the elbow past sphere s1 whose capsule dips `depth` into it at a quarter
    of the way, between the states a check at the planner's resolution samples: the shoulder
    puts the elbow joint at 1.05 - depth from s1's centre (the elbow link reaches 0.80, s1's
    radius is 0.25), the elbow sweeps through the angle that points the link at s1."""
    c = np.array([0.9, 0.95])
    reach = 0.80 + 0.25 - depth
    # elbow joint at (cos s, sin s): |c - e| = reach, solved for s (the root on s1's right)
    phi, r = math.atan2(c[1], c[0]), float(np.linalg.norm(c))
    s = phi - math.acos((r * r + 1.0 - reach * reach) / (2.0 * r))
    e = math.atan2(c[1] - math.sin(s), c[0] - math.cos(s)) - s
    step = world.robot.resolutions[1]  # one elbow resolution: the dense check samples 0, .5, 1
    return np.array([[s, e - 0.25 * step], [s, e + 0.75 * step]])


def test_a_grazing_motion_is_refused_by_the_certified_check_and_not_by_sampling(planar):
    world = app.world_for(planar, planar.scene())
    path = _grazing_motion(world)
    # it really touches s1: an independent check at 1/100 of the resolution finds it
    assert independent_collisions(planar.robot, world.scene, path, factor=100.0)
    # ... but every state the planner's motion check and the dense re-check sample is free
    assert world.check_motion(path[0], path[1])
    assert world.check_path_dense(path, 2.0)
    assert not certify.path_free(world, path)
    # the same motion 1 mm further out is free, and the certified check proves it
    clear = _grazing_motion(world, depth=-1e-3)
    assert independent_collisions(planar.robot, world.scene, clear, factor=100.0) == []
    assert certify.path_free(world, clear)


@pytest.mark.parametrize("depth", [2e-5, 3e-4, -3e-4, -1e-3, -5e-3])
def test_the_padded_check_and_the_exact_proof_agree_near_contact(planar, depth):
    """Into s1 (depth > 0) both refuse; out of it both prove the motion free, the padded one
    on the compiled core without a single exact distance."""
    world = app.world_for(planar, planar.scene())
    path = _grazing_motion(world, depth=depth)
    padded, exact = certify.PaddedCertifier(world, world.core), certify.Certifier(world)
    assert padded.path_free(path) is exact.path_free(path) is (depth < 0)
    if depth < 0:
        assert padded.states > 0


def test_every_motion_the_padded_check_proves_passes_a_hundredfold_finer_recheck(planar):
    world = app.world_for(planar, planar.scene())
    cert = certify.PaddedCertifier(world, world.core)
    rng = np.random.default_rng(5)
    lo, hi = planar.robot.lower, planar.robot.upper
    proved = sampled_only = 0
    for _ in range(150):
        a = rng.uniform(lo, hi)
        path = np.array([a, np.clip(a + rng.normal(size=2) * 0.3, lo, hi)])
        if not world.is_valid(path[0]) or not world.is_valid(path[1]):
            continue
        ok = cert.path_free(path)
        proved += ok
        sampled_only += world.check_path_dense(path, 2.0) and not ok
        if ok:
            assert independent_collisions(planar.robot, world.scene, path, factor=100.0) == []
    assert proved > 30  # not vacuous
    assert sampled_only < proved  # a refusal means the motion comes close, which is rare


def test_the_padded_check_follows_scene_updates(planar):
    world = app.world_for(planar, planar.scene())
    path = _grazing_motion(world, depth=-5e-3)
    assert certify.path_free(world, path)
    ball = Mutation(MutationOp.UPSERT, "pebble", Shape("sphere", radius=0.002), Pose())
    mid = world.geometry_poses(path.mean(axis=0)[None, :])[0, 1, :3, 3]  # the elbow link
    world.scene.apply(replace(ball, pose=Pose(tuple(mid))))
    assert not certify.path_free(world, path)  # a pebble inside the elbow link half-way
    world.scene.apply(Mutation(MutationOp.REMOVE, "pebble"))
    assert certify.path_free(world, path)


#: vishard10-two-walls, race-bench's random stream (seed 2), query 88: the goal is 0.47 mm
#: from an obstacle, and every path into it was refused while a padded cylinder was the
#: capsule around it (ends grown by its radius, 9 cm, whatever the pad): every policy and
#: the OMPL baseline timed out on it, 1 s of refused paths, where the arms solve in 3 ms.
CLOSE_START = [2.94006124307, 3.69733894945, -3.23287721879, 1.07627257708, 2.20730095236,
               -1.65985006588, 2.79940781369, 2.98324191553, -1.35860787279, 2.20767880823]  # fmt: skip
CLOSE_GOAL = [-3.53860175026, -2.45697384936, 3.12488153571, -1.31034770678, -2.35696132513,
              2.72506133231, 1.75546583871, 3.08729548584, 1.98477295288, -0.07421509949]  # fmt: skip


def test_a_padded_core_is_free_wherever_the_clearance_exceeds_its_pads():
    """A convex shape grown by p stays within about 1.74 p of itself (box corners), so a state
    whose clearance to the obstacles exceeds 4 p is free on the core padded by p: the goal
    above, and random states of a robot with a cylinder among its shapes."""
    sc = app.scenario("vishard10-two-walls")
    world = app.world_for(sc, sc.scene())
    assert "cylinder" in {pl.shape.kind for part in sc.robot.parts for pl in part.geometry}
    rng = np.random.default_rng(3)
    q = rng.uniform(sc.robot.lower, sc.robot.upper, size=(400, sc.robot.dof))
    q = np.vstack([np.asarray(CLOSE_GOAL)[None], q[world.validity(q, stop_at_first=False)]])
    clear = world.clearance(q)
    assert clear[0] < 1e-3 and len(q) > 50  # the close goal, and not vacuous
    for pad in (1e-4, 1e-3, 1e-2):
        near = clear > 4.0 * pad
        core = world.core.padded(pad)
        core.follow(world.core)
        codes = np.zeros(len(q), dtype=np.int64)
        core.scan_states(np.ascontiguousarray(q), np.arange(len(q)), 0, False, codes)
        assert near.sum() > 10 and not np.any(codes[near] == HIT), pad


def test_a_goal_close_to_an_obstacle_is_reached_with_a_certified_path():
    sc = app.scenario("vishard10-two-walls")
    world = app.world_for(sc, sc.scene())
    r = solve(world, app.registry().get("BiRRT-vis"), CLOSE_START, CLOSE_GOAL, budget_ms=5000)
    assert r.status.value == "solved" and r.rejected_paths == 0, r.message
    assert independent_collisions(sc.robot, world.scene, r.path, factor=8.0) == []


def test_a_padded_cylinder_grows_its_end_faces_by_the_pad_and_no_more():
    """vishard10's column (a cylinder, r 9 cm, z from 0 to 0.3 m) with a ball 1 mm below its
    bottom face: padded by 0.2 mm the state is free (the capsule around the column reached 9
    cm past that face at any pad), padded by 0.6 mm it touches (the face grows by the pad:
    the proof needs that)."""
    sc = app.scenario("vishard10-two-walls")
    world = app.world_for(sc, sc.scene())
    ball = Shape("sphere", radius=0.01)
    world.scene.apply(Mutation(MutationOp.UPSERT, "ball", ball, Pose((0.0, 0.0, -0.011))))
    q = np.zeros((1, sc.robot.dof))
    assert world.clearance(q)[0] == pytest.approx(1e-3, abs=1e-5)
    codes = {}
    for pad in (2e-4, 6e-4):
        core = world.core.padded(pad)
        core.follow(world.core)
        out = np.zeros(1, dtype=np.int64)
        core.scan_states(q, np.arange(1), 0, False, out)
        codes[pad] = int(out[0])
    assert codes == {2e-4: FREE, 6e-4: HIT}


def test_a_path_through_an_obstacle_is_refused_at_the_first_level_it_meets_it():
    """scara-door's straight start -> goal swings the door mesh through a pillar. A state that
    collides unpadded ends the proof (it was refined through every level to 44,308 states, a
    supervisor stalled for seconds re-checking a path on a changed scene)."""
    sc = app.scenario("scara-door")
    world = app.world_for(sc, sc.scene())
    path = np.array([sc.start, sc.goal], dtype=float)
    assert independent_collisions(sc.robot, world.scene, path, factor=2.0) != []
    cert = certify.PaddedCertifier(world, world.core)
    assert not cert.path_free(path)
    assert 0 < cert.states < 1_000  # one level's states and their unpadded re-check


def test_a_mesh_against_a_mesh_is_proved_by_exact_distances():
    sc = app.scenario("bracket-slot-room")
    world = app.world_for(sc, sc.scene())
    cert = certify.PaddedCertifier(world, world.core)
    assert cert._world_grown() == 0  # nothing to grow: the bracket and the room are meshes
    start = np.asarray(sc.start, dtype=float)
    step = start + 0.5 * sc.robot.resolutions
    assert cert.path_free(np.array([start, step]))
    assert cert.exact_states > 0 and cert.states == 0


def test_a_jobs_wrapped_world_certifies_with_its_worlds_one_certifier(planar):
    """Each solve job wraps the worker's world (race/jobs.py CancellableWorld): the certified
    check must be the world's one, made once, not a new one per job (each kept its padded
    cores: a worker grew by ~100 MB per 1,000 plans)."""
    from metaplanner.planning.cancel import CancelToken
    from metaplanner.race.jobs import CancellableWorld

    world = app.world_for(planar, planar.scene())
    jobs = [CancellableWorld(world, CancelToken()) for _ in range(3)]
    assert all(j.certifier()._certifier is world.certifier() for j in jobs)  # guarded
    path = _grazing_motion(world, depth=-5e-3)
    assert all(certify.path_free(j, path) for j in jobs)
    assert len(world.certifier()._levels) <= 8


def test_a_cancelled_jobs_certified_check_stops_between_batches(planar):
    """A refused path's proof ran 200-420 ms after its race was won (vishard10): the check
    looks at its cancel flag between batches, and a job's world raises JobCancelled."""
    from metaplanner.planning.cancel import CancelToken
    from metaplanner.race.jobs import CancellableWorld, JobCancelled

    world = app.world_for(planar, planar.scene())
    path = _grazing_motion(world, depth=-5e-3)
    cert = world.certifier()
    assert cert.path_free(path) and cert.states > 0
    assert not cert.path_free(path, cancelled=lambda: True) and cert.states == 0
    flags = iter([False] + [True] * 100)  # tripped after the first batch
    assert not cert.path_free(path, cancelled=lambda: next(flags))
    token = CancelToken()
    job = CancellableWorld(world, token)
    assert certify.path_free(job, path)
    token.cancel()
    with pytest.raises(JobCancelled):
        certify.path_free(job, path)


class _OnePath:
    """A planner that hands back one given path: what is under test is what solve does with
    it (shortcut, certified check, fallback), not how it was found."""

    def __init__(self, path: np.ndarray) -> None:
        self.path = path

    def solve(self, start, goal, rng, stop):
        from metaplanner.planning.results import RawSolve, Status

        return RawSolve(Status.SOLVED, self.path)


def test_a_shortcut_that_grazes_falls_back_to_the_stretch_it_replaced(planar):
    """The planner's path swings the shoulder away and back; the shortcut between its ends
    passes 0.03 mm from s1 (free, but proving it takes over 900 states against a quick
    budget of 40), so solve returns the planner's stretch, proved in about 60 states."""
    world = app.world_for(planar, planar.scene())
    a, b = _grazing_motion(world, depth=-3e-5)
    m = np.array([a[0] - 0.15, 0.5 * (a[1] + b[1])])
    assert world.check_motion(a, b)  # the shortcut is taken
    assert certify.path_free(world, np.array([a, b]))  # and is free, but slow to prove
    assert not certify.path_free(world, np.array([a, b]), certify.quick_budget(world, [a, b]))
    spec = app.registry().get("RRT-vis")
    r = solve(world, spec, a, b, planner=_OnePath(np.array([a, m, b])), seed=1)
    assert r.status.value == "solved"
    np.testing.assert_allclose(r.path, [a, m, b])
    assert independent_collisions(planar.robot, world.scene, r.path, factor=20.0) == []
    # without the detour the shortcut itself is returned, after its full proof
    r = solve(world, spec, a, b, planner=_OnePath(np.array([a, b])), seed=1)
    assert r.status.value == "solved" and len(r.path) == 2


def test_a_one_state_path_in_collision_is_refused(planar):
    """Start equal to goal: the shortcut path is the one state; it is proved like any path
    (solve refuses a start in collision before any planning, so the planner hands it in)."""
    world = app.world_for(planar, planar.scene())
    a, _ = _grazing_motion(world, depth=2e-2)  # the elbow link 2 cm inside s1
    assert not world.is_valid(a)
    from metaplanner.planning.solving import _certified

    assert _certified(world, np.array([a]), np.random.default_rng(0), True) is None
    free = np.array([planar.start], dtype=float)
    np.testing.assert_allclose(_certified(world, free, np.random.default_rng(0), True), free)
