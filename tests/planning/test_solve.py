"""The solve pipeline with the native RRT arms: statuses, budgets, cancellation, seeds, and the
dense re-check claim. (tests/test_arm_contract.py runs the contract over every arm.)"""

import threading
import time

import numpy as np
import pytest

from metaplanner.adapters.fcl.world import CollisionWorld
from metaplanner.planning.arms import ArmRegistry
from metaplanner.planning.cancel import CancelToken
from metaplanner.planning.results import Status
from metaplanner.planning.rrt import rrt_arm_specs
from metaplanner.planning.solving import path_joins, solve
from tests.support.collisions import independent_collisions
from tests.support.scenes import trapped_scene

ARMS = ArmRegistry(rrt_arm_specs())


@pytest.mark.parametrize("arm", ARMS.names())
def test_solves_and_every_path_passes_an_independent_dense_recheck(planar, arm):
    w = CollisionWorld(planar.robot, planar.scene())
    for seed in range(3):
        r = solve(w, ARMS.get(arm), planar.start, planar.goal, seed=seed, budget_ms=10_000)
        assert r.status == Status.SOLVED, r.message
        assert np.allclose(r.path[0], planar.start) and np.allclose(r.path[-1], planar.goal)
        assert independent_collisions(planar.robot, w.scene, r.path) == []
        assert r.path_length_norm <= r.raw_path_length_norm + 1e-9
        assert r.scene_version == w.scene_version
        assert r.state_checks > 0


@pytest.mark.parametrize("arm", ARMS.names())
def test_equal_seeds_give_equal_paths(planar, arm):
    w = CollisionWorld(planar.robot, planar.scene())
    a = solve(w, ARMS.get(arm), planar.start, planar.goal, seed=7, budget_ms=10_000)
    b = solve(w, ARMS.get(arm), planar.start, planar.goal, seed=7, budget_ms=10_000)
    c = solve(w, ARMS.get(arm), planar.start, planar.goal, seed=8, budget_ms=10_000)
    assert np.array_equal(a.path, b.path)
    assert not np.array_equal(a.path, c.path)


def test_request_statuses(planar):
    w = CollisionWorld(planar.robot, planar.scene())
    spec = ARMS.get("RRT-vis")
    inside_s1 = np.array([0.81, 0.0])  # link 1 through sphere s1 at (0.9, 0.95)
    assert not w.is_valid(inside_s1)
    cases = {
        Status.START_IN_COLLISION: (inside_s1, planar.goal),
        Status.GOAL_IN_COLLISION: (planar.start, inside_s1),
        Status.OUT_OF_BOUNDS: (planar.start, np.array([0.0, 3.0])),
        Status.INVALID_REQUEST: (planar.start, np.array([0.0, np.nan])),
    }
    for status, (s, g) in cases.items():
        r = solve(w, spec, s, g, budget_ms=1000)
        assert r.status == status, (status, r.message)
        assert len(r.path) == 0 and r.message
    r = solve(w, spec, planar.start, [0.0, 0.0, 0.0], budget_ms=1000)
    assert r.status == Status.INVALID_REQUEST and "2 values" in r.message


def test_a_path_joins_its_query_at_np_allclose_tolerances():
    path = np.array([[0.0, 1.0], [0.5, 0.5], [2.0, -3.0]])
    assert path_joins(path, [0.0, 1.0], [2.0, -3.0])
    assert path_joins(path, [1e-9, 1.0 + 5e-6], [2.0 + 1e-5, -3.0])
    for start, goal in (([1e-4, 1.0], [2.0, -3.0]), ([0.0, 1.0], [2.0, -3.001])):
        assert not path_joins(path, start, goal)
        assert not np.allclose(path[0], start) or not np.allclose(path[-1], goal)


@pytest.mark.parametrize("arm", ARMS.names())
def test_returns_within_budget_when_no_path_exists(planar, arm):
    w = CollisionWorld(planar.robot, trapped_scene(planar))
    assert w.is_valid(planar.start) and w.is_valid(planar.goal)
    t = time.monotonic()
    r = solve(w, ARMS.get(arm), planar.start, planar.goal, budget_ms=300)
    assert r.status == Status.TIMEOUT
    assert time.monotonic() - t < 0.3 + 0.5


def test_cancel_from_another_thread_stops_the_solve(planar):
    w = CollisionWorld(planar.robot, trapped_scene(planar))
    token = CancelToken()
    threading.Timer(0.1, token.cancel).start()
    t = time.monotonic()
    r = solve(w, ARMS.get("RRT-cla"), planar.start, planar.goal, budget_ms=20_000, cancel=token)
    assert r.status == Status.CANCELLED
    assert time.monotonic() - t < 2.0
