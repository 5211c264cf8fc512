"""The native PRM (metaplanner.roadmap): multi-query use, the paper's stopping criteria,
determinism, cancellation, and local repair, on real FCL worlds (a stub world only where
the test is about storage)."""

from __future__ import annotations

import itertools
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from metaplanner.adapters.fcl.world import CollisionWorld
from metaplanner.constants import PRM_RECHECK_FIRST
from metaplanner.errors import ParamError
from metaplanner.model.geometry import Pose, Shape
from metaplanner.model.metric import Metric
from metaplanner.model.scene import Mutation, MutationOp
from metaplanner.planning.arms import RoadmapPlanner
from metaplanner.planning.cancel import CancelToken, Stop
from metaplanner.planning.cspace import component_of, cspace_grid, free_components
from metaplanner.planning.prm.arms import roadmap_arm_specs
from metaplanner.planning.prm.roadmap import PrmParams, Roadmap
from metaplanner.planning.results import Status
from tests.support.scenes import trapped_scene

SPECS = {s.name: s for s in roadmap_arm_specs()}
CLA = SPECS["PRM-cla-10"].defaults
#: Goal on the far side of the wall in `walled`: shoulder 2.8 rad, past the blocked band.
FAR_GOAL = np.array([2.8, 0.3])


def random_valid(world, rng: np.random.Generator, count: int) -> np.ndarray:
    out = []
    while len(out) < count:
        q = rng.uniform(world.robot.lower, world.robot.upper)
        if world.is_valid(q):
            out.append(q)
    return np.array(out)


def assert_path_ok(world, path: np.ndarray, start: np.ndarray, goal: np.ndarray) -> None:
    assert path.ndim == 2 and path.shape[1] == world.robot.dof and len(path) >= 2
    assert np.array_equal(path[0], start) and np.array_equal(path[-1], goal)
    for a, b in itertools.pairwise(path):
        assert world.check_motion(a, b), (a, b)


@pytest.fixture(scope="module")
def walled(planar):
    """planar-2link-spheres plus a sphere at (0, 0.5) that link 1 hits for shoulder angles
    near pi/2 whatever the elbow does: the shoulder does not wrap, so the C-space splits."""
    scene = planar.scene()
    scene.apply(
        Mutation(MutationOp.UPSERT, "wall", Shape("sphere", radius=0.1), Pose((0.0, 0.5, 0.0)))
    )
    world = CollisionWorld(planar.robot, scene)
    grid, extent = cspace_grid(world, 120)
    labels, _ = free_components(grid)
    assert world.is_valid(planar.start) and world.is_valid(FAR_GOAL)
    assert component_of(labels, planar.start, extent) != component_of(labels, FAR_GOAL, extent)
    return world


@pytest.fixture(scope="module")
def built(planar):
    """One PRM-cla-10 roadmap on planar-2link-spheres, built once for the module."""
    world = CollisionWorld(planar.robot, planar.scene())
    rm = Roadmap(world, CLA, name="PRM-cla-10")
    report = rm.build(np.random.default_rng(3), Stop(20.0))
    assert report.status == Status.SOLVED, report
    return world, rm, report


def test_arm_specs_are_the_papers_prm_arms():
    assert list(SPECS) == ["PRM-cla-5", "PRM-cla-10", "PRM-vis"]
    for spec in SPECS.values():
        assert spec.family == "prm" and spec.multi_query and spec.deterministic
        assert isinstance(spec.defaults, PrmParams)
        for p in spec.defaults.describe():
            assert p["doc"] and p["unit"], p["name"]
    assert SPECS["PRM-cla-5"].defaults.max_conn_numb == 5
    assert SPECS["PRM-cla-10"].defaults.max_conn_numb == 10
    assert SPECS["PRM-vis"].defaults.max_conn_dist > 10 * CLA.max_conn_dist


def test_spec_makes_a_roadmap_planner(planar):
    planner = SPECS["PRM-vis"].make(
        CollisionWorld(planar.robot, planar.scene()), SPECS["PRM-vis"].defaults
    )
    assert isinstance(planner, RoadmapPlanner)
    assert not planner.built


def test_unknown_parameter_is_an_error_listing_the_valid_names():
    with pytest.raises(ParamError) as err:
        SPECS["PRM-cla-5"].params({"max_conn_dst": 3.0})
    for name in (
        "max_conn_dist",
        "initial_states",
        "max_conn_numb",
        "clean_map_rate",
        "map_rate_exam",
        "max_samp_numb",
    ):
        assert name in str(err.value)
    with pytest.raises(ParamError, match="max_conn_numb"):
        SPECS["PRM-cla-5"].params({"max_conn_numb": 0})


def test_builds_once_and_answers_many_queries(planar, built):
    world, rm, report = built
    assert report.build_time_ms > 0 and report.vertices == rm.vertex_count >= CLA.initial_states
    assert report.components == rm.component_count
    n, m, drawn = rm.vertex_count, rm.edge_count, rm.samples_drawn
    vertices = rm.vertices()
    ends = random_valid(world, np.random.default_rng(7), 16).reshape(8, 2, -1)
    queries = [(planar.start, planar.goal), *((a, b) for a, b in ends)]
    solved, query_ms = 0, []
    for start, goal in queries:
        t = time.perf_counter()
        r = rm.query(start, goal, np.random.default_rng(0), Stop(5.0))
        query_ms.append((time.perf_counter() - t) * 1000)
        if r.status == Status.SOLVED:
            solved += 1
            assert_path_ok(world, r.path, start, goal)
        else:
            assert r.status == Status.INFEASIBLE and r.message
    # the map is used, not rebuilt: no samples drawn, nothing added
    assert (rm.vertex_count, rm.edge_count, rm.samples_drawn) == (n, m, drawn)
    assert np.array_equal(rm.vertices(), vertices)
    assert solved >= len(queries) - 1
    assert np.median(query_ms) < report.build_time_ms


def test_every_edge_can_be_travelled_both_ways(built):
    # SamPP's rule checks other interior states from each end when its stride does not
    # divide the steps, and a query may travel an edge either way
    world, rm, _ = built
    v = rm.vertices()
    assert rm.edge_count > 0 and rm.edge_valid().all()
    for a, b in rm.edges():
        assert world.check_motion(v[a], v[b]) and world.check_motion(v[b], v[a]), (a, b)
    costs = world.metric.distances(v[rm.edges()[:, 0]], v[rm.edges()[:, 1]])
    assert np.allclose(rm.edge_costs(), costs)
    assert costs.max() <= CLA.max_conn_dist * world.metric.min_cost + 1e-9


def test_solve_builds_only_when_not_built(planar):
    world = CollisionWorld(planar.robot, planar.scene())
    rm = Roadmap(world, SPECS["PRM-vis"].defaults)
    r = rm.solve(planar.start, planar.goal, np.random.default_rng(1), Stop(10.0))
    assert rm.built and r.status == Status.SOLVED
    assert_path_ok(world, r.path, planar.start, planar.goal)
    drawn = rm.samples_drawn
    r2 = rm.solve(planar.start, planar.goal, np.random.default_rng(2), Stop(10.0))
    assert rm.samples_drawn == drawn and np.array_equal(r.path, r2.path)


@pytest.mark.parametrize("arm", list(SPECS))
def test_equal_seeds_give_equal_roadmaps_and_paths(planar, arm):
    def run(seed: int):
        world = CollisionWorld(planar.robot, planar.scene())
        rm = Roadmap(world, SPECS[arm].defaults, name=arm)
        rm.build(np.random.default_rng(seed), Stop(20.0))
        r = rm.query(planar.start, planar.goal, np.random.default_rng(seed), Stop(5.0))
        return rm, r

    a, ra = run(5)
    b, rb = run(5)
    c, _ = run(6)
    assert np.array_equal(a.vertices(), b.vertices()) and np.array_equal(a.edges(), b.edges())
    assert np.array_equal(a.edge_costs(), b.edge_costs())
    assert ra.status == rb.status == Status.SOLVED and np.array_equal(ra.path, rb.path)
    assert not np.array_equal(
        a.vertices()[: CLA.initial_states], c.vertices()[: CLA.initial_states]
    )


def test_max_samp_numb_ends_the_build(walled):
    # a split C-space never connects all initial states and the exam is off: only the
    # sample limit can end this build before the (long) deadline
    p = CLA.with_overrides({"map_rate_exam": 0, "max_samp_numb": 300})
    rm = Roadmap(walled, p)
    report = rm.build(np.random.default_rng(1), Stop(30.0))
    assert report.status == Status.SOLVED, report
    assert report.samples == rm.samples_drawn == 300
    assert "max_samp_numb" in report.stop_reason


def test_map_rate_exam_ends_the_build_of_a_split_cspace(walled, planar):
    p = CLA.with_overrides({"map_rate_exam": 150, "max_samp_numb": 0})
    rm = Roadmap(walled, p)
    t = time.monotonic()
    report = rm.build(np.random.default_rng(2), Stop(30.0))
    assert time.monotonic() - t < 15.0
    assert report.status == Status.SOLVED, report
    assert "map-rate exam" in report.stop_reason
    assert report.components >= 2
    # ... and a query across the wall is infeasible, promptly, with a reason
    t = time.monotonic()
    r = rm.query(planar.start, FAR_GOAL, np.random.default_rng(0), Stop(30.0))
    assert time.monotonic() - t < 2.0
    assert r.status == Status.INFEASIBLE and "component" in r.message
    # while a query on the start's side is answered
    near = np.array([-0.5, 0.4])
    assert walled.is_valid(near)
    r = rm.query(planar.start, near, np.random.default_rng(0), Stop(5.0))
    assert r.status == Status.SOLVED
    assert_path_ok(walled, r.path, planar.start, near)


@pytest.mark.parametrize("arm", ["PRM-cla-10", "PRM-vis"])
def test_enclosed_goal_is_infeasible_not_a_hang(planar, arm):
    # small spheres hug both links at the goal (and the start): the goal is valid, every
    # motion out of it collides within a step
    world = CollisionWorld(planar.robot, trapped_scene(planar))
    assert world.is_valid(planar.goal)
    rm = Roadmap(world, SPECS[arm].defaults, name=arm)
    assert rm.build(np.random.default_rng(3), Stop(20.0)).status == Status.SOLVED
    start = random_valid(world, np.random.default_rng(12), 1)[0]
    checks = world.motion_checks
    t = time.monotonic()
    r = rm.query(start, planar.goal, np.random.default_rng(0), Stop(30.0))
    assert time.monotonic() - t < 2.0
    assert r.status == Status.INFEASIBLE and "goal" in r.message
    # the connection attempts are bounded by query_conn_numb for each end
    assert world.motion_checks - checks <= 2 * SPECS[arm].defaults.query_conn_numb


def test_cancel_from_another_thread_stops_the_build_promptly(walled):
    # exam and sample limit off, split C-space: this build would run until its 60 s deadline
    p = CLA.with_overrides({"map_rate_exam": 0, "max_samp_numb": 0})
    started = threading.Event()

    class Observed:
        def __init__(self, world):
            self._world = world

        def __getattr__(self, name):
            return getattr(self._world, name)

        def check_motion(self, a, b):
            if self._world.motion_checks >= 200:
                started.set()
            return self._world.check_motion(a, b)

        def check_motions(self, a, b):
            if self._world.motion_checks >= 200:
                started.set()
            return self._world.check_motions(a, b)

    token = CancelToken()
    cancelled_at: list[float] = []

    def canceller():
        if started.wait(30.0):
            cancelled_at.append(time.monotonic())
            token.cancel()

    thread = threading.Thread(target=canceller)
    walled.reset_counters()
    rm = Roadmap(Observed(walled), p)
    thread.start()
    try:
        report = rm.build(np.random.default_rng(4), Stop(60.0, token))
        returned = time.monotonic()
    finally:
        started.set()
        token.cancel()
        thread.join()
    assert report.status == Status.CANCELLED, report
    assert cancelled_at and returned - cancelled_at[0] < 2.0
    assert not rm.built


def test_an_interrupted_build_resumes_where_it_stopped(walled):
    token = CancelToken()

    class CancelsAt:
        """Cancels the token at the 150th motion check: a deterministic interruption."""

        def __init__(self, world):
            self._world, self.calls = world, 0

        def __getattr__(self, name):
            return getattr(self._world, name)

        def check_motion(self, a, b):
            self.calls += 1
            if self.calls == 150:
                token.cancel()
            return self._world.check_motion(a, b)

        def check_motions(self, a, b):
            before, self.calls = self.calls, self.calls + len(a)
            if before < 150 <= self.calls:
                token.cancel()
            return self._world.check_motions(a, b)

    rm = Roadmap(CancelsAt(walled), CLA.with_overrides({"map_rate_exam": 150}))
    first = rm.build(np.random.default_rng(4), Stop(30.0, token))
    assert first.status == Status.CANCELLED and not rm.built
    n, m, drawn = rm.vertex_count, rm.edge_count, rm.samples_drawn
    before = rm.vertices()
    assert n >= CLA.initial_states  # interrupted while connecting or growing, not sampling
    second = rm.resume(np.random.default_rng(5), Stop(30.0))
    assert second.status == Status.SOLVED and rm.built, second
    assert "map-rate exam" in second.stop_reason
    assert rm.vertex_count >= n and rm.edge_count > m
    assert second.samples == rm.samples_drawn - drawn
    assert np.array_equal(rm.vertices()[:n], before)  # kept, not rebuilt
    again = rm.resume(np.random.default_rng(6), Stop(30.0))
    assert (
        again.status == Status.SOLVED
        and again.samples == 0
        and rm.samples_drawn == drawn + second.samples
    )


def test_new_parameters_apply_to_what_is_built_next(planar):
    world = CollisionWorld(planar.robot, planar.scene())
    rm = Roadmap(world, CLA)
    rm.build(np.random.default_rng(3), Stop(20.0))
    m = rm.edge_count
    rm.params = CLA.with_overrides({"max_conn_dist": 40.0})
    rm.grow(np.random.default_rng(4), Stop(20.0), 64)
    new_costs = rm.edge_costs()[m:]
    assert len(new_costs) and new_costs.max() > CLA.max_conn_dist * world.metric.min_cost
    assert new_costs.max() <= 40.0 * world.metric.min_cost + 1e-9
    with pytest.raises(TypeError):
        rm.params = {"max_conn_dist": 3.0}


def test_invalidate_and_recheck_repair_the_map(planar):
    scene = planar.scene()
    world = CollisionWorld(planar.robot, scene)
    rm = Roadmap(world, CLA)
    rm.build(np.random.default_rng(8), Stop(20.0))
    start, goal = planar.start, planar.goal
    r = rm.query(start, goal, np.random.default_rng(0), Stop(5.0))
    assert r.status == Status.SOLVED and len(r.path) >= 4
    target = r.path[len(r.path) // 2]
    vs = rm.vertices()
    k = int(np.flatnonzero(np.all(vs == target, axis=1))[0])
    n = rm.vertex_count

    # invalidated: skipped by queries at once, without a check
    mask = np.zeros(n, dtype=bool)
    mask[k] = True
    unknown_v, unknown_e = rm.invalidate(mask)
    assert unknown_v == 1 and unknown_e >= 1 and not rm.vertex_valid()[k]
    r = rm.query(start, goal, np.random.default_rng(0), Stop(5.0))
    assert r.status == Status.SOLVED and not np.any(np.all(r.path == target, axis=1))

    # rechecked in an unchanged scene: valid again, nothing deleted
    rep = rm.recheck()
    assert rep.vertices_checked == 1 and rep.vertices_dropped == 0 and rep.edges_dropped == 0
    assert rm.vertex_count == n and rm.vertex_valid()[k]

    # an obstacle on that state's elbow; link 2 may sweep through it far away in the C-space,
    # so everything is marked and rechecked: the state is gone, and so is every edge it cut
    elbow = planar.robot.fk(target)[0][0][:3, 3]
    scene.apply(
        Mutation(MutationOp.UPSERT, "new", Shape("sphere", radius=0.08), Pose(tuple(elbow)))
    )
    assert not world.is_valid(target)
    m = rm.edge_count
    assert rm.invalidate(np.ones(n, dtype=bool)) == (n, m)
    assert rm.query(start, goal, None, Stop(5.0)).status == Status.INFEASIBLE  # all unknown
    # (every vertex unknown: no attachment, so no path over the unknown edges either)
    rep = rm.recheck()
    assert rep.complete and rep.vertices_checked == n and rep.vertices_dropped >= 1
    assert rep.edges_dropped > 0 and rm.edge_count == m - rep.edges_dropped
    assert rm.vertex_count == n - rep.vertices_dropped
    assert not np.any(np.all(rm.vertices() == target, axis=1))
    assert rm.vertex_valid().all() and rm.edge_valid().all()
    r = rm.query(start, goal, np.random.default_rng(0), Stop(5.0))
    if r.status == Status.SOLVED:
        assert not np.any(np.all(r.path == target, axis=1))
        assert_path_ok(world, r.path, start, goal)
    else:
        assert r.status == Status.INFEASIBLE


def test_a_cancelled_repair_stops_after_its_first_small_batch(planar):
    """The stop is polled between batches and the first batch is PRM_RECHECK_FIRST edges (a
    fixed 128 of vishard10's long edges held the map's core 22 ms past a cancel): a cancel
    seen at the second poll leaves that many edges checked, the rest unknown for the next
    repair, which completes."""
    world = CollisionWorld(planar.robot, planar.scene())
    rm = Roadmap(world, CLA)
    rm.build(np.random.default_rng(8), Stop(20.0))
    n, m = rm.vertex_count, rm.edge_count
    assert m > 2 * PRM_RECHECK_FIRST
    rm.invalidate(np.zeros(n, dtype=bool), np.ones(m, dtype=bool))

    class SecondPoll(Stop):
        polls = 0

        def reason(self):
            self.polls += 1
            return Status.CANCELLED if self.polls >= 2 else None

    stop = SecondPoll(10.0)
    rep = rm.recheck(stop=stop)
    assert not rep.complete and rep.edges_checked == PRM_RECHECK_FIRST
    assert int(rm.edge_valid().sum()) == PRM_RECHECK_FIRST
    rep = rm.recheck(stop=Stop(20.0))
    assert rep.complete and rep.edges_checked == m - PRM_RECHECK_FIRST
    assert rm.edge_valid().all() and rm.edge_count == m


def test_a_query_checks_the_unknown_edges_of_its_path_itself(planar):
    """Every edge unknown (a change that may touch them all) and an obstacle on the map's
    path: the query still answers before any repair, over edges it checks on the way, never
    through the obstacle; the edges it found free are valid from then on, the rest unknown."""
    scene = planar.scene()
    world = CollisionWorld(planar.robot, scene)
    rm = Roadmap(world, CLA)
    rm.build(np.random.default_rng(8), Stop(20.0))
    start, goal = planar.start, planar.goal
    first = rm.query(start, goal, None, Stop(5.0))
    assert first.status == Status.SOLVED
    n, m = rm.vertex_count, rm.edge_count
    target = first.path[len(first.path) // 2]
    tip = planar.robot.fk(target)[0][-1][:3, 3]
    scene.apply(Mutation(MutationOp.UPSERT, "new", Shape("sphere", radius=0.05), Pose(tuple(tip))))
    assert not world.check_path_dense(first.path)  # the map's old path is blocked now
    rm.invalidate(np.zeros(n, dtype=bool), np.ones(m, dtype=bool))
    assert not rm.edge_valid().any()
    singles = []  # start and goal attach by the components the unknown edges may join:
    check = world.check_motion  # one attachment each, not every candidate (every vertex is
    world.check_motion = lambda a, b: singles.append(1) or check(a, b)  # a component alone)
    r = rm.query(start, goal, None, Stop(5.0))
    del world.check_motion
    assert r.status == Status.SOLVED, r.message
    assert 2 <= len(singles) <= 4 < 2 * CLA.query_conn_numb, len(singles)
    assert_path_ok(world, r.path, start, goal)
    checked = int(rm.edge_valid().sum())
    assert 1 <= checked < m  # its own path's edges, not the map's
    again = rm.query(start, goal, None, Stop(5.0))  # on checked edges alone now
    assert again.status == Status.SOLVED and int(rm.edge_valid().sum()) == checked
    assert np.array_equal(again.path, r.path)
    stopped = CancelToken()
    stopped.cancel()
    rm.invalidate(np.zeros(n, dtype=bool), np.ones(m, dtype=bool))
    assert rm.query(start, goal, None, Stop(5.0, stopped)).status == Status.CANCELLED


def test_clean_map_rate_deletes_unconnected_states(walled):
    def grown(clean: int) -> Roadmap:
        # grown from empty with 3-step edges: many states find no neighbour
        rm = Roadmap(walled, CLA.with_overrides({"clean_map_rate": clean, "max_conn_dist": 3.0}))
        report = rm.grow(np.random.default_rng(10), Stop(20.0), 200)  # ends on a clean
        assert report.status == Status.SOLVED and report.samples == 200
        return rm

    def degree(rm: Roadmap) -> np.ndarray:
        return np.bincount(rm.edges().ravel(), minlength=rm.vertex_count)

    kept, cleaned = grown(0), grown(100)
    assert np.count_nonzero(degree(kept) == 0) > 10
    assert cleaned.vertex_count > 0 and np.all(degree(cleaned) > 0)
    assert cleaned.vertex_count < kept.vertex_count
    assert cleaned.component_count == len(np.unique(_components(cleaned)))


def _components(rm: Roadmap) -> np.ndarray:
    """Component label of each vertex, from edges() alone (an independent count)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    e = rm.edges()
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(rm.vertex_count,) * 2)
    return connected_components(g, directed=False)[1]


def test_grow_extends_the_existing_map(planar):
    world = CollisionWorld(planar.robot, planar.scene())
    rm = Roadmap(world, CLA)
    rm.build(np.random.default_rng(3), Stop(20.0))
    before, n = rm.vertices(), rm.vertex_count
    report = rm.grow(np.random.default_rng(11), Stop(20.0), 128)
    assert report.status == Status.SOLVED and report.samples == 128
    assert rm.vertex_count > n and np.array_equal(rm.vertices()[:n], before)
    r = rm.query(planar.start, planar.goal, np.random.default_rng(0), Stop(5.0))
    assert r.status == Status.SOLVED
    assert_path_ok(world, r.path, planar.start, planar.goal)


class _FreeWorld:
    """Every state and motion valid: isolates the roadmap's own storage and search."""

    def __init__(self, metric: Metric) -> None:
        self.metric = metric
        self.robot = SimpleNamespace(lower=metric.lower, upper=metric.upper, dof=metric.dof)
        self.state_checks = self.motion_checks = 0
        self.scene_version = 0

    def is_valid(self, q):
        return True

    def validity(self, q, order=None, stop_at_first=True):
        return np.ones(len(q), dtype=bool)

    def check_motion(self, a, b):
        self.motion_checks += 1
        return True

    def check_motions(self, a, b):
        return np.array([self.check_motion(x, y) for x, y in zip(a, b, strict=True)], dtype=bool)


class _WallWorld(_FreeWorld):
    """States with q[0] inside (lo, hi) are invalid; motions follow SamPP's rule exactly as
    CollisionWorld.check_motion applies it (metric.check_fractions, end state included)."""

    def __init__(self, metric: Metric, lo: float, hi: float) -> None:
        super().__init__(metric)
        self.lo, self.hi = lo, hi

    def validity(self, q, order=None, stop_at_first=True):
        q = np.atleast_2d(q)
        return ~((q[:, 0] > self.lo) & (q[:, 0] < self.hi))

    def is_valid(self, q):
        return bool(self.validity(q)[0])

    def check_motion(self, a, b):
        self.motion_checks += 1
        fractions = self.metric.check_fractions(a, b)
        return bool(self.validity(self.metric.interpolate(a, b, fractions)).all())


class _Fixed:
    """A stand-in generator whose samples are given states."""

    def __init__(self, states) -> None:
        self.states = np.array(states, dtype=float)

    def uniform(self, lo, hi, size):
        return self.states.copy()


def test_wrapping_joints_connect_across_pi():
    w = np.array([1.0, 1.0])
    metric = Metric(
        w,
        np.array([0.01, 0.01]),
        np.array([True, False]),
        np.array([-np.pi, -1.0]),
        np.array([np.pi, 1.0]),
    )
    rm = Roadmap(
        _FreeWorld(metric), PrmParams(max_conn_dist=20.0, initial_states=200, max_conn_numb=6)
    )
    rm.build(np.random.default_rng(0), Stop(10.0))
    a, b = np.array([np.pi - 0.02, 0.0]), np.array([-np.pi + 0.02, 0.0])
    r = rm.query(a, b, np.random.default_rng(0), Stop(5.0))
    assert r.status == Status.SOLVED
    # through an edge across pi: the long way round would cost more than 2 pi - 0.04
    assert metric.path_length(r.path) < 2.0


def test_large_map_stays_compact():
    lo, hi = np.array([-np.pi, -np.pi]), np.array([np.pi, np.pi])
    metric = Metric(np.array([1.8, 0.8]), np.array([0.01, 0.01]), np.array([False, False]), lo, hi)
    rm = Roadmap(
        _FreeWorld(metric),
        PrmParams(max_conn_dist=8.0, initial_states=4000, max_conn_numb=10, max_samp_numb=4000),
    )
    rm.build(np.random.default_rng(0), Stop(20.0))
    assert rm.vertex_count == 4000 and rm.edge_count > 10_000
    rm.query(lo / 2, hi / 2, np.random.default_rng(0), Stop(5.0))  # fills the query caches
    # 2,000 B a vertex (with ~10 edges each) would be 100 MB at 50,000 vertices
    assert rm.memory_bytes() / rm.vertex_count < 2_000


def test_a_rejected_motion_is_removed_from_the_map(built, planar):
    """After the dense re-check rejects a path, the solve drops its edges: they must be gone."""
    _world, rm, _ = built
    r = rm.query(planar.start, planar.goal, np.random.default_rng(0), Stop(5.0))
    assert r.status == Status.SOLVED and len(r.path) >= 4
    a, b = r.path[1], r.path[2]  # an edge between two roadmap vertices
    edges_before = rm.edge_count
    assert rm.reject_motion(a, b) == 1
    assert rm.edge_count == edges_before - 1
    again = rm.query(planar.start, planar.goal, np.random.default_rng(0), Stop(5.0))
    pairs = {(tuple(p), tuple(q)) for p, q in zip(again.path[:-1], again.path[1:], strict=True)}
    assert (tuple(a), tuple(b)) not in pairs and (tuple(b), tuple(a)) not in pairs
    assert rm.reject_motion(planar.start, a) == 0  # start is no vertex: nothing to delete


def test_a_learned_path_joins_the_pieces_a_query_could_not_connect(planar):
    """A map in pieces misses a query another planner solves; the map keeps that planner's
    path (each state and motion checked on its own world) and the same query connects."""
    # (without the path kept, the same map misses the same query: queries are deterministic)
    from metaplanner.planning.arms import ArmRegistry
    from metaplanner.planning.rrt import rrt_arm_specs
    from metaplanner.planning.solving import solve

    world = CollisionWorld(planar.robot, planar.scene())
    sparse = CLA.with_overrides({"initial_states": 8, "max_samp_numb": 8, "max_conn_numb": 2})
    rm = Roadmap(world, sparse, name="PRM-cla-sparse")
    rm.build(np.random.default_rng(5), Stop(20.0))
    assert rm.component_count > 1
    rng = np.random.default_rng(9)
    for start, goal in random_valid(world, rng, 80).reshape(40, 2, -1):
        missed = rm.query(start, goal, rng, Stop(5.0))
        if missed.status != Status.INFEASIBLE:
            continue
        rrt = solve(world, ArmRegistry(rrt_arm_specs()).get("RRT-vis"), start, goal, seed=1)
        if rrt.status == Status.SOLVED:
            break
    else:
        pytest.fail("no query that the sparse map misses and RRT-vis solves")
    n = rm.vertex_count
    report = rm.learn_path(rrt.path)
    assert report.status == Status.SOLVED and rm.vertex_count == n + len(rrt.path)
    again = rm.query(start, goal, rng, Stop(5.0))
    assert again.status == Status.SOLVED, again.message
    assert_path_ok(world, again.path, start, goal)
    for a, b in itertools.pairwise(rm.vertices()[n:]):  # every kept state is free
        assert world.is_valid(a) and world.is_valid(b)
    with pytest.raises(ValueError, match="DOF"):
        rm.learn_path(np.zeros((3, 5)))
