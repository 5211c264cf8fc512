"""Unreachable queries answered, not timed out (issue 10 item 8): the grid at resolution
(planning/grid.py) on a real scene, its wrap-around, and the supervisor with real workers
answering `infeasible` with the resolution the claim holds at, long before the deadline."""

from __future__ import annotations

import numpy as np
import pytest

from metaplanner import app
from metaplanner.model.scene import Mutation, MutationOp
from metaplanner.planning.grid import GridAxes, label, reachability
from metaplanner.planning.results import Status
from metaplanner.race.supervisor import PlanRequest, SupervisorConfig
from tests.support.scenes import trap_mutations


def _grid_of(world):
    axes = GridAxes.of(world.robot)
    return reachability(axes, lambda q: world.validity(q, stop_at_first=False), 0)


def test_the_grid_steps_at_most_one_resolution_and_covers_the_limits(planar):
    axes = GridAxes.of(planar.robot)
    assert np.all(axes.step <= planar.robot.resolutions + 1e-12)
    q = axes.configurations()
    assert np.allclose(q.min(axis=0), planar.robot.lower)
    assert np.allclose(q.max(axis=0), planar.robot.upper)
    assert len(q) == axes.states == int(np.prod(axes.count))


def test_a_robot_of_many_joints_has_no_grid():
    """vishard10's grid has ~1.7e23 states (more than int64 holds): the oracle stays off."""
    from metaplanner.race.reachability import ReachabilityOracle

    sc = app.scenario("vishard10-two-walls")
    world = app.world_for(sc, sc.scene())
    assert GridAxes.of(sc.robot).states > 10**23
    assert not ReachabilityOracle(world, lambda fn: None).enabled
    planar = app.scenario("planar-2link-spheres")
    assert ReachabilityOracle(app.world_for(planar, planar.scene()), lambda fn: None).enabled


def test_a_trapped_goal_is_disconnected_and_the_open_scene_is_not(planar):
    world = app.world_for(planar, planar.scene())
    r = _grid_of(world)
    assert not r.disconnected(planar.start, planar.goal)
    world.scene.apply(trap_mutations(planar, [planar.goal]))
    trapped = _grid_of(world)
    assert trapped.disconnected(planar.start, planar.goal)
    assert 0 < trapped.free < r.free
    assert "no path at resolution" in trapped.describe()


def test_a_wrapping_joint_closes_its_axis():
    """A ring of free states along a wrapping joint, cut at the array's seam: one component."""
    axes = GridAxes(
        np.array([-np.pi, 0.0]), np.array([2 * np.pi / 8, 1.0]), np.array([8, 3]),
        np.array([True, False]),
    )  # fmt: skip
    free = np.zeros((8, 3), dtype=bool)
    free[:, 1] = True
    free[3, 1] = False  # cut the ring once: still connected round the other way
    r = label(axes, free.ravel(), 0)
    assert len(set(np.unique(r.labels)) - {0}) == 1
    free[6, 1] = False  # a second cut: two arcs, one of them across the seam
    r = label(axes, free.ravel(), 0)
    assert len(set(np.unique(r.labels)) - {0}) == 2
    assert r.labels[0, 1] == r.labels[7, 1] != 0  # joined across the wrap


@pytest.fixture(scope="module")
def trapped_sup(planar):
    s = app.supervisor(
        SupervisorConfig(
            "planar-2link-spheres", workers=2, policy="fixed:RRT-vis,RRT-cla", roadmap_arm=None
        )
    )
    s.start(wait_ready=120)
    s.update_scene(trap_mutations(planar, [planar.goal])).result(30)
    yield s
    s.close()


def test_the_daemon_answers_an_unreachable_goal_infeasible(trapped_sup, planar):
    sup = trapped_sup
    first = sup.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 20_000)).result(60)
    assert first.status == Status.INFEASIBLE, first.error
    assert "no path at resolution" in (first.error or "")
    assert len(first.path) == 0 and first.time_ms < 20_000
    # the same scene: the next one is answered from the grid it has
    again = sup.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 20_000)).result(60)
    assert again.status == Status.INFEASIBLE
    # what the answer predicts is the grid's (no path), not the arms' curves' (a path)
    last = sup.snapshot()["counters"]["decisions"]["last"]
    assert last["predicted_p_deadline"] == 0.0 and last["answered_by"] == "grid", last
    reach = sup.snapshot()["counters"]["reachability"]
    assert reach["grids_computed"] == 1 and reach["infeasible_answers"] == 2
    assert reach["scene_version"] == sup.scene.version
    # no arm could have won: nothing of those races is a sample of an arm
    arms = sup.snapshot()["stats"]["contexts"].get("planar-2link-spheres", {})
    assert all(a["events"] == 0 and a["censored"] == 0 for a in arms.values()), arms
    # a reachable goal in the same scene is still planned
    other = np.array(planar.start) + np.array([0.3, 0.2])
    ok = sup.plan(PlanRequest(tuple(planar.start), tuple(other), 20_000)).result(60)
    assert ok.status == Status.SOLVED, ok.error


def test_a_scene_change_makes_the_grid_stale(trapped_sup, planar):
    sup = trapped_sup
    traps = [m.id for m in trap_mutations(planar, [planar.goal])]
    sup.update_scene([Mutation(MutationOp.REMOVE, i) for i in traps]).result(30)
    rep = sup.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 20_000)).result(60)
    assert rep.status == Status.SOLVED, rep.error
