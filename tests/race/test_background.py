"""The roadmap's repair follows the scene (issue 10 item 9): a roadmap report is valid for the
scene version of the worker's replica; one from before the latest change cannot say the map's
repair is done. A built map stays ready (it answers from what no change touched)."""

from __future__ import annotations

import time

import numpy as np

from metaplanner import app
from metaplanner.model.geometry import Pose
from metaplanner.model.scene import Mutation, MutationOp
from metaplanner.planning.results import Status
from metaplanner.race import wire
from metaplanner.race.background import Background
from metaplanner.race.events import Observers
from metaplanner.race.supervisor import PlanRequest, SupervisorConfig


def _background() -> Background:
    return Background(
        "PRM-vis",
        {},
        app.registry(),
        tune=False,
        chunk_ms=50.0,
        samples=10,
        max_vertices=100,
        slots=None,  # type: ignore[arg-type]  # reports and scene changes send nothing
        observers=Observers(),
        rng=np.random.default_rng(0),
    )


def _report(version: int, ready: bool = True, repairing: bool = False) -> wire.Result:
    info = wire.RoadmapInfo(vertices=50, edges=120, components=1, ready=ready, repairing=repairing)
    return wire.Result(
        job="g", kind="roadmap_grow", status=Status.SOLVED, scene_version=version, roadmap=info
    )


def test_a_report_from_before_the_scene_change_does_not_end_the_roadmaps_repair():
    bg = _background()
    bg.report(_report(0))
    assert bg.ready and not bg.repairing and bg.info["scene_version"] == 0
    bg.scene_changed(3)
    assert bg.ready and bg.repairing and bg.wants_growth  # a repair is worth a freed core
    bg.report(_report(2))  # a job that ran while the update was on its way
    assert bg.repairing and bg.info["stale_reports"] == 1
    assert bg.ready and bg.info["vertices"] == 50  # built still, its size still shown
    bg.report(_report(3, repairing=True))  # repaired in part at the current version
    assert bg.repairing
    bg.report(_report(3))
    assert bg.ready and not bg.repairing and bg.info["scene_version"] == 3
    assert not bg.wants_growth  # no tuner: no target size to grow to in race time


def _grown(version: int, ms: float, ready: bool) -> wire.Result:
    info = wire.RoadmapInfo(vertices=50, edges=120, components=1, ready=ready)
    return wire.Result(
        job="g",
        kind="roadmap_grow",
        status=Status.SOLVED if ready else Status.TIMEOUT,
        scene_version=version,
        roadmap=info,
        worker_ms=ms,
    )


def test_the_outlook_measures_the_growth_that_built_the_map_and_serves_past_scene_changes():
    bg = _background()
    out = bg.outlook
    assert out.remaining_ms() == 50.0  # a build never measured: one growth job's budget
    assert out.queries_left() == 256
    bg.scene_changed(1)  # a change during the build keeps its progress and its horizon
    assert out.queries_left() == 256
    bg.report(_grown(0, 120.0, ready=False))
    assert out.remaining_ms() == 120.0  # it outlasted its estimate: as much again
    bg.report(_grown(0, 80.0, ready=True))
    assert out.remaining_ms() == 0.0
    bg.scene_changed(2)
    assert bg.ready and out.remaining_ms() == 0.0  # a scene change does not unbuild it
    assert out.queries_left() == 256  # nor end what the built map serves
    assert bg.snapshot()["roadmap_outlook"] == {
        "remaining_ms": 0.0,
        "queries_left": 256.0,
        "building": False,
        "took_ms": 200.0,
    }
    bg.worker_lost()  # a new worker builds from empty: the build's measure applies
    assert not bg.ready and out.remaining_ms() == 200.0
    bg.report(_grown(1, 50.0, ready=False))
    assert out.remaining_ms() == 150.0
    assert out.request() == (256.0, 256.0)  # rounded up and down to powers of two


def test_missed_queries_on_a_small_whole_map_raise_its_target_size_and_it_wants_growth():
    """A whole map of 50 vertices whose queries already try 60: the tuner's densify raises
    the target size (the supervisor's own, nothing sent to the worker), and the map below it
    wants growth in race time; `stats` shows the target in force and what the tuner heard."""
    bg = Background(
        "PRM-vis",
        {"query_conn_numb": 60},
        app.registry(),
        tune=True,
        chunk_ms=50.0,
        samples=10,
        max_vertices=100,
        slots=None,  # type: ignore[arg-type]  # a target-only change sends nothing
        observers=Observers(),
        rng=np.random.default_rng(0),
    )
    bg.report(_report(0))
    assert bg.ready and not bg.wants_growth  # the target starts below any built map
    bg.observe_query(Status.SOLVED, 2.0)
    for _ in range(2):
        bg.observe_query(Status.INFEASIBLE, 1.0, "PRM-vis: start reaches 1 component(s)")
    assert bg.target_vertices == 75 and bg.wants_growth
    snap = bg.snapshot()
    assert snap["prm_target_vertices"] == 75 and "target_vertices" not in snap["prm_params"]
    assert snap["prm_params"]["query_conn_numb"] == 60
    assert snap["prm_queries"]["before_tuning"] == [1, 3]
    assert snap["prm_queries"]["recent"] == [1, 3]
    bg.observe_query(Status.INFEASIBLE, 1.0, wire.ROADMAP_NOT_READY)  # not the map's miss
    repairing = "PRM-vis: start reaches 1 component(s)" + wire.ROADMAP_REPAIRING
    bg.observe_query(Status.INFEASIBLE, 1.0, repairing)  # nor one of a map being repaired
    assert bg.snapshot()["prm_queries"]["after_tuning"] == [0, 0]


def test_the_map_workers_acknowledgement_says_what_a_change_hid(planar):
    """A real supervisor and workers: after a sphere moves onto the map's path, `stats`
    shows the map's worker's acknowledgement of that scene version and what it marked."""
    sup = app.supervisor(SupervisorConfig("planar-2link-spheres", workers=2, policy="rrt+prm"))
    sup.start(wait_ready=120)
    try:
        end = time.monotonic() + 60
        while not sup.snapshot()["roadmap"].get("ready") and time.monotonic() < end:
            time.sleep(0.05)
        assert sup.snapshot()["roadmap_change"] is None  # no change yet
        rep = sup.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 2000)).result(30)
        mid = np.array(rep.path[len(rep.path) // 2])
        tip = planar.robot.fk(mid)[0][-1][:3, 3]
        version = sup.update_scene([Mutation(MutationOp.MOVE, "s1", pose=Pose(tuple(tip)))])
        version = version.result(10)
        end = time.monotonic() + 10
        while sup.snapshot()["roadmap_change"] is None and time.monotonic() < end:
            time.sleep(0.01)
        change = sup.snapshot()["roadmap_change"]
        assert change is not None and change["scene_version"] == version
        assert change["marked_vertices"] + change["marked_edges"] > 0
    finally:
        sup.close()
