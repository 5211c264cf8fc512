"""The worker's job handling in-process (the same WorkerState a worker process runs): solves,
roadmap build, a scene change followed by the local roadmap repair, the map answering from
what the change did not touch until then."""

import subprocess
import sys
from pathlib import Path

import msgspec
import numpy as np

from metaplanner import app
from metaplanner.model.geometry import Pose, Shape
from metaplanner.model.scene import Mutation, MutationOp, Scene
from metaplanner.model.schema import mutation_to_spec, obstacle_to_spec
from metaplanner.planning.cancel import CancelToken
from metaplanner.race import wire
from metaplanner.race.jobs import WorkerState
from tests.support.collisions import independent_collisions

SCENARIO = "planar-2link-spheres"


def _state() -> WorkerState:
    env = app.race_environment(SCENARIO)
    init = wire.Init(
        worker=0,
        scenario=SCENARIO,
        scenario_name=SCENARIO,
        obstacles=[obstacle_to_spec(o) for o in env.scenario.obstacles],
        scene_version=0,
        roadmap_arm="PRM-vis",
    )
    return WorkerState(init, env)


def _query(ws: WorkerState, start, goal) -> wire.Result:
    job = wire.RoadmapQuery(
        job="q", arm="PRM-vis", start=list(start), goal=list(goal), budget_ms=5000, seed=1
    )
    return ws.run(job, CancelToken())


def _grow(seed: int) -> wire.RoadmapGrow:
    return wire.RoadmapGrow(job="g", arm="PRM-vis", budget_ms=10_000, samples=128, seed=seed)


def test_solve_job_returns_a_typed_result(planar):
    ws = _state()
    job = wire.Solve(
        job="s",
        arm="BiRRT-vis",
        start=list(planar.start),
        goal=list(planar.goal),
        budget_ms=5000,
        seed=3,
    )
    out = ws.run(job, CancelToken())
    assert out.status == "solved" and out.arm == "BiRRT-vis" and out.kind == "solve"
    assert out.solve is not None and len(out.solve.path) >= 2 and out.scene_version == 0
    assert out.worker_ms > 0
    # what goes over the wire comes back equal
    assert wire.unpack_from_worker(wire.pack(out)) == out
    assert independent_collisions(planar.robot, planar.scene(), np.array(out.solve.path)) == []


def test_roadmap_is_repaired_locally_after_an_obstacle_moves(planar):
    ws = _state()
    assert _query(ws, planar.start, planar.goal).status == "infeasible"  # not built yet
    assert ws.run(_grow(2), CancelToken()).growth.stage == "build"
    for _ in range(3):
        ws.run(_grow(2), CancelToken())
    assert ws.roadmap_info().ready
    first = _query(ws, planar.start, planar.goal)
    assert first.status == "solved"
    # move an obstacle onto the middle of the path just found
    mid = np.array(first.solve.path[len(first.solve.path) // 2])
    tip = ws.world.robot.fk(mid)[0, -1, :3, 3]
    before = ws.roadmap.vertex_count
    move = mutation_to_spec(Mutation(MutationOp.MOVE, "s1", pose=Pose(tuple(tip))))
    msg = ws.apply_scene(wire.SceneUpdate(mutations=[move], version=1))
    assert msg.version == 1 and msg.marked_vertices + msg.marked_edges > 0
    info = ws.roadmap_info()
    assert info.ready and info.repairing  # it answers from the rest until repaired
    rep = ws.run(_grow(2), CancelToken())
    assert rep.growth.stage == "repair" and rep.status == "solved"
    info = ws.roadmap_info()
    assert info.ready and not info.repairing and ws.roadmap.vertex_count <= before
    after = _query(ws, planar.start, planar.goal)
    if after.status == "solved":
        assert independent_collisions(planar.robot, ws.scene, np.array(after.solve.path)) == []
    # every kept edge is valid against the moved obstacle (the repair missed none)
    edges = ws.roadmap.edges()[ws.roadmap.edge_valid()]
    V = ws.roadmap.vertices()
    assert ws.world.check_motions(V[edges[:, 0]], V[edges[:, 1]]).all()


def _onto_the_path(ws: WorkerState, planar) -> wire.SceneApplied:
    """Move sphere s1 onto the middle of the map's path from start to goal."""
    first = _query(ws, planar.start, planar.goal)
    assert first.status == "solved"
    mid = np.array(first.solve.path[len(first.solve.path) // 2])
    tip = ws.world.robot.fk(mid)[0, -1, :3, 3]
    move = mutation_to_spec(Mutation(MutationOp.MOVE, "s1", pose=Pose(tuple(tip))))
    return ws.apply_scene(wire.SceneUpdate(mutations=[move], version=ws.scene.version + 1))


def test_until_its_repair_the_map_answers_from_what_the_change_did_not_touch(planar):
    """A dynamic roadmap: right after the change, queries skip what it may touch and answer
    from the rest, and every path is free in the new scene (an independent dense re-check);
    a miss says the map awaits its repair (the PRM tuner ignores it); a path kept meanwhile
    is checked on the new scene; queries do not end the repair."""
    ws = _state()
    for seed in range(4):
        ws.run(_grow(seed), CancelToken())
    msg = _onto_the_path(ws, planar)
    assert msg.marked_vertices > 0
    robot = ws.world.robot
    rng = np.random.default_rng(5)
    answers: dict[str, list] = {"solved": [], "infeasible": []}
    while sum(map(len, answers.values())) < 30:
        a, b = rng.uniform(robot.lower, robot.upper, (2, robot.dof))
        if not (ws.world.is_valid(a) and ws.world.is_valid(b)):
            continue
        out = _query(ws, a, b)
        assert out.status in answers, out.message  # never a path its check refused
        answers[out.status].append((a, b))
        if out.status == "solved":
            assert independent_collisions(robot, ws.scene, np.array(out.solve.path)) == []
        else:
            assert out.message.endswith(wire.ROADMAP_REPAIRING), out.message
    assert len(answers["solved"]) >= 10, answers
    assert ws.roadmap_info().repairing
    # a path an RRT finds on the new scene is kept while repairing (checked on that scene)
    a, b = answers["solved"][0]
    solve = wire.Solve(
        job="s", arm="BiRRT-vis", start=list(a), goal=list(b), budget_ms=2000, seed=3
    )
    path = ws.run(solve, CancelToken()).solve.path
    before = ws.roadmap.vertex_count
    kept = ws.run(wire.RoadmapLearn(job="l", arm="PRM-vis", path=path), CancelToken())
    assert kept.growth.stage == "learn" and ws.roadmap.vertex_count > before
    V = ws.roadmap.vertices()[before:]
    assert (
        ws.roadmap.vertex_valid()[before:].all() and ws.world.validity(V, stop_at_first=False).all()
    )
    after = _query(ws, a, b)
    assert after.status == "solved", after.message
    assert independent_collisions(robot, ws.scene, np.array(after.solve.path)) == []
    assert ws.roadmap_info().repairing


def test_added_obstacle_is_repaired_too(planar):
    ws = _state()
    for _ in range(3):
        ws.run(_grow(4), CancelToken())
    m = Mutation(MutationOp.UPSERT, "new", Shape("sphere", radius=0.3), Pose((1.2, -0.4, 0.0)))
    ws.apply_scene(wire.SceneUpdate(mutations=[mutation_to_spec(m)], version=ws.scene.version + 1))
    ws.run(_grow(4), CancelToken())
    edges = ws.roadmap.edges()[ws.roadmap.edge_valid()]
    V = ws.roadmap.vertices()
    assert ws.world.validity(V[ws.roadmap.vertex_valid()], stop_at_first=False).all()
    assert ws.world.check_motions(V[edges[:, 0]], V[edges[:, 1]]).all()


def test_the_repair_world_follows_the_changes_and_is_built_once(planar):
    """The repair checks against the obstacles changed since the map was last valid: one
    world kept in step (a new one per repair cost 115 ms on the doors, before the repair's
    first cancellable step)."""
    ws = _state()
    ws.warm_up()
    probe = ws._probe()
    assert probe.scene.obstacles() == []
    while not ws.roadmap_info().ready:
        ws.run(_grow(2), CancelToken())

    def change(*muts: Mutation) -> None:
        specs = [mutation_to_spec(m) for m in muts]
        ws.apply_scene(wire.SceneUpdate(mutations=specs, version=ws.scene.version + len(specs)))

    def held() -> dict:
        return {o.id: o.pose.position for o in ws._probe().scene.obstacles()}

    change(Mutation(MutationOp.MOVE, "s1", pose=Pose((0.5, 0.5, 0.0))))
    assert held() == {"s1": (0.5, 0.5, 0.0)}
    assert ws.run(_grow(2), CancelToken()).growth.stage == "repair"
    assert ws._probe() is probe and held() == {}  # repaired: nothing changed since
    ball = Shape("sphere", radius=0.2)
    change(
        Mutation(MutationOp.MOVE, "s2", pose=Pose((-0.5, 0.5, 0.0))),
        Mutation(MutationOp.UPSERT, "new", ball, Pose((1.0, -1.0, 0.0))),
    )
    assert held() == {"s2": (-0.5, 0.5, 0.0), "new": (1.0, -1.0, 0.0)}
    change(
        Mutation(MutationOp.REMOVE, "new"),
        Mutation(MutationOp.MOVE, "s2", pose=Pose((-0.6, 0.4, 0.0))),
    )
    assert held() == {"s2": (-0.6, 0.4, 0.0)} and ws._probe() is probe
    # it checks as a world built afresh for those obstacles does
    fresh = ws.env.world_for(Scene([ws.scene.get("s2")]))
    q = np.random.default_rng(0).uniform(ws.world.robot.lower, ws.world.robot.upper, (400, 2))
    got = probe.validity(q, stop_at_first=False)
    assert (got == fresh.validity(q, stop_at_first=False)).all() and not got.all()


def test_a_grow_keeps_the_map_within_the_size_limit_it_carries():
    """The worker holds the limit (the supervisor's view of the map can lag): a grow of a map
    at the limit adds nothing, one below it adds at most the room left."""
    ws = _state()
    while not ws.roadmap_info().ready:
        ws.run(_grow(2), CancelToken())
    n = ws.roadmap.vertex_count
    job = wire.RoadmapGrow(
        job="g", arm="PRM-vis", budget_ms=10_000, samples=128, seed=3, max_vertices=n
    )
    out = ws.run(job, CancelToken())
    assert out.growth.stage == "grow" and ws.roadmap.vertex_count == n
    out = ws.run(msgspec.structs.replace(job, max_vertices=n + 5), CancelToken())
    assert n < ws.roadmap.vertex_count <= n + 5
    ws.run(msgspec.structs.replace(job, max_vertices=None), CancelToken())
    assert ws.roadmap.vertex_count > n + 5  # no limit: the samples that were valid


def test_the_warm_up_builds_the_path_certifier_the_first_job_would_build():
    """The certifier's displacement bounds took the first plan 27 ms (the next 1.2): a worker
    builds them before it says ready, and the first job uses that one."""
    ws = _state()
    assert ws.world._certifier is None
    ws.warm_up()
    built = ws.world._certifier
    assert built is not None
    job = wire.Solve(
        job="s", arm="BiRRT-vis", start=list(ws.scenario.start), goal=list(ws.scenario.goal),
        budget_ms=5000, seed=3,
    )  # fmt: skip
    assert ws.run(job, CancelToken()).status == "solved"
    assert ws.world._certifier is built


def test_the_warm_up_loads_what_the_maps_first_build_and_query_would_import():
    """In a fresh process (the test process has scipy loaded already): the KD-tree's module
    was imported by the map's first build, 50-100 ms in which its cancel could not act, and
    the graph search's by its first query (24 ms against 1 for the next). Neither the first
    query nor the first solve after it imports anything."""
    code = (
        "import sys\n"
        "from metaplanner.planning.cancel import CancelToken\n"
        "from tests.race.test_worker import _grow, _query, _state\n"
        "ws = _state()\n"
        "assert 'scipy.spatial' not in sys.modules\n"
        "ws.warm_up()\n"
        "assert 'scipy.spatial' in sys.modules\n"
        "while not ws.roadmap_info().ready:\n"
        "    ws.run(_grow(2), CancelToken())\n"
        "before = set(sys.modules)\n"
        "sc = ws.scenario\n"
        "assert _query(ws, sc.start, sc.goal).status == 'solved'\n"
        "new = sorted(set(sys.modules) - before)\n"
        "assert not new, new\n"
        "from metaplanner.race import wire\n"
        "before = set(sys.modules)\n"
        "job = wire.Solve(job='s', arm='BiRRT-vis', start=list(sc.start), goal=list(sc.goal),"
        " budget_ms=5000, seed=3)\n"
        "assert ws.run(job, CancelToken()).status == 'solved'\n"
        "new = sorted(set(sys.modules) - before)\n"
        "assert not new, new\n"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]


def test_a_cancelled_roadmap_query_stops_and_leaves_the_map_as_it_was(planar):
    """The roadmap query's own checks (start and goal, the path's shortcut and proof) stop
    at the cancel like a solve's: its core is free for the next race at once."""
    ws = _state()
    while not ws.roadmap_info().ready:
        ws.run(_grow(2), CancelToken())
    before = ws.roadmap_info()
    token = CancelToken()
    token.cancel()
    out = ws.run(
        wire.RoadmapQuery(
            job="q", arm="PRM-vis", start=list(planar.start), goal=list(planar.goal),
            budget_ms=5000, seed=1,
        ),
        token,
    )  # fmt: skip
    assert out.status == "cancelled" and out.kind == "roadmap_query"
    assert ws.roadmap_info() == before
    assert _query(ws, planar.start, planar.goal).status == "solved"
