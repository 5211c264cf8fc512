"""Work-conserving races and the censoring of jobs that tell nothing about their arm, with
real worker processes: a job that fails at once is followed on its core by the next job; a
job that never ran is no sample; the decision and its predicted P are in the race's events
and in the stats."""

from __future__ import annotations

import time

import numpy as np
import pytest

from metaplanner import app
from metaplanner.planning.results import Status
from metaplanner.race import wire
from metaplanner.race.records import WORKER_DIED, outcome
from metaplanner.race.supervisor import PlanRequest, SupervisorConfig
from tests.support.scenes import trap_mutations


def _wait(pred, timeout=5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


def _repaired(roadmap: dict) -> bool:
    """Built, and no part near a scene change awaits its re-check (until then the failed
    query's core would repair the map)."""
    return bool(roadmap.get("ready")) and not roadmap.get("repairing")


def test_a_job_failing_at_once_is_followed_on_its_core_by_the_next_job(planar):
    """In a scene where every motion out of start and goal collides, a roadmap query answers
    infeasible within milliseconds (no attachment is free), while the RRT arm runs to the
    deadline. The roadmap's core must not idle for the rest of the race: the next event on
    it is the next job."""
    s = app.supervisor(
        SupervisorConfig(
            "planar-2link-spheres",
            workers=2,
            policy="rrt+prm:RRT-cla",
            roadmap_params=(("initial_states", 20),),
            seed=3,
            reachability=False,  # the trapped race must run to its deadline
        )
    )
    events: list[dict] = []
    with s:
        assert _wait(lambda: s.snapshot()["roadmap"].get("ready"), 60)
        s.update_scene(trap_mutations(planar, (planar.start, planar.goal))).result(5)
        assert _wait(lambda: _repaired(s.snapshot()["roadmap"]), 60)
        s.observe(events.append)
        rep = s.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 1500, id="w")).result(20)
        assert rep.status == Status.TIMEOUT
        # the timeout carries the roadmap's evidence (the map could not attach start or goal)
        assert "; the roadmap: PRM" in (rep.error or ""), rep.error
        assert _wait(lambda: any(e["event"] == "race_recorded" for e in events), 10)
        snap = s.snapshot()
    race = [e for e in events if e.get("race") == 1 or e["event"] == "race_start"]
    start = next(e for e in race if e["event"] == "race_start")
    assert start["decision"]["jobs"] == ["RRT-cla", "roadmap_query(PRM-vis)"]
    assert 0.0 <= start["decision"]["predicted_p_deadline"] <= 1.0
    on_map = [e for e in race if e.get("worker") == 0 and e["event"] != "race_start"]
    kinds = [(e["event"], e.get("kind"), e.get("status")) for e in on_map]
    # the query fails, and the very next thing on that core is the refill's job
    first_end = next(i for i, k in enumerate(kinds) if k[0] == "job_end")
    assert kinds[first_end][1:] == ("roadmap_query", "infeasible")
    assert kinds[first_end + 1] == ("job_start", "solve", None)
    assert kinds[first_end + 2][0] == "job_refill"
    refill = on_map[first_end + 2]
    assert refill["arm"] == "RRT-cla" and 0 < refill["left_ms"] < 1500
    assert (
        refill["ended"] == on_map[first_end]["job"]
        and refill["job"] == on_map[first_end + 1]["job"]
    )
    end = next(e for e in events if e["event"] == "race_end")
    assert (
        end["refills"] >= 1
        and end["predicted_p_deadline"] == start["decision"]["predicted_p_deadline"]
    )
    assert events.index(refill) < events.index(end)  # while the query was open
    assert {t["worker"] for t in rep.tried} == {0, 1} and len(rep.tried) >= 3
    last = snap["counters"]["decisions"]["last"]
    assert last["race"] == 1 and last["jobs"] == start["decision"]["jobs"]


def test_jobs_that_never_ran_or_lost_their_worker_are_no_sample():
    never = wire.Result(job="j1", kind="solve", status=Status.CANCELLED, worker_ms=0.0)
    assert outcome(never) == "void"
    ran = wire.Result(job="j2", kind="solve", status=Status.CANCELLED, worker_ms=3.5)
    assert outcome(ran) == "cancelled"
    died = wire.Result(
        job="j3", kind="solve", status=Status.INTERNAL_ERROR, message=WORKER_DIED + "killed"
    )
    assert outcome(died) == "void"
    failed = wire.Result(job="j4", kind="solve", status=Status.INTERNAL_ERROR, message="boom")
    assert outcome(failed) == "failed"


@pytest.mark.parametrize("keep_paths", [True, False])
def test_a_path_the_map_missed_is_kept_and_the_same_query_then_connects_on_the_map(
    planar, keep_paths
):
    """A sparse map (8 states, 2 links each) misses queries the RRT arm solves: the winning
    path goes to the map's worker, which keeps it, and the same query asked again connects on
    the map. The tuner is off: what changes the map here is the kept path alone. With
    keep_paths off the map stays as it was and misses the same query again."""
    s = app.supervisor(
        SupervisorConfig(
            "planar-2link-spheres",
            workers=2,
            policy="rrt+prm:RRT-cla",
            roadmap_arm="PRM-cla-10",
            roadmap_params=(("initial_states", 8), ("max_samp_numb", 8), ("max_conn_numb", 2)),
            max_roadmap_vertices=8,  # idle growth stops at 8: then only kept paths add
            tune_prm=False,
            keep_paths=keep_paths,
            seed=4,
        )
    )
    ends: list[dict] = []
    rng = np.random.default_rng(2)
    world = app.world_for(planar)

    def on_map() -> list[str]:
        return [e["status"] for e in ends if e["kind"] == "roadmap_query"]

    with s:
        # built, then grown while idle up to the size limit
        assert _wait(lambda: s.snapshot()["roadmap"].get("vertices", 0) >= 8, 60)
        n = s.snapshot()["roadmap"]["vertices"]
        s.observe(ends.append, events=("job_end",))
        missed = None
        for i in range(60):
            start, goal = (rng.uniform(world.robot.lower, world.robot.upper) for _ in "ab")
            if not (world.is_valid(start) and world.is_valid(goal)):
                continue
            ends.clear()
            req = PlanRequest(tuple(start), tuple(goal), 2000, id=f"q{i}")
            if s.plan(req).result(20).status != Status.SOLVED:
                continue
            if _wait(lambda: "infeasible" in on_map(), 0.2):
                missed = req
                break
        assert missed is not None, "the sparse map missed no query the RRT arm solved"
        if keep_paths:
            assert _wait(lambda: s.snapshot()["roadmap"]["vertices"] > n, 5)
        else:
            time.sleep(0.5)  # time for a kept path to arrive, were one sent
            assert s.snapshot()["roadmap"]["vertices"] == n
        assert s.snapshot()["prm_queries"]["paths_learned"] == int(keep_paths)
        seen: list[str] = []
        for k in range(8):  # the RRT arm may win first and cancel the map's query
            ends.clear()
            again = PlanRequest(missed.start, missed.goal, 2000, id=f"again{k}")
            assert s.plan(again).result(20).status == Status.SOLVED
            _wait(lambda: bool(on_map()), 2)
            seen = on_map()
            if seen and seen[0] != "cancelled":
                break
        assert seen == (["solved"] if keep_paths else ["infeasible"]), seen


def test_growth_that_a_race_lent_its_core_to_hands_the_core_back_when_it_ends(planar):
    """A race may give a core to roadmap growth (rrt+prm does after its roadmap query fails on
    a map awaiting repair). Growth runs in chunks of grow_chunk_ms; one that ends while the
    race is open hands its core back to the race as the policy's refill (rrt+prm: grow on
    while the map wants it, then its RRT arm), so the core never idles while the query is
    open. It used to idle from the first chunk's end to the race's deadline."""
    s = app.supervisor(
        SupervisorConfig(
            "planar-2link-spheres",
            workers=2,
            policy="rrt+prm:RRT-cla",
            grow_chunk_ms=20.0,
            tune_prm=False,
            seed=3,
            reachability=False,  # the trapped race must run to its deadline
        )
    )
    events: list[dict] = []
    with s:
        assert _wait(lambda: s.snapshot()["roadmap"].get("ready"), 60)
        s.observe(events.append)
        # no wait for the repair: the race finds the map awaiting it
        s.update_scene(trap_mutations(planar, (planar.start, planar.goal))).result(5)
        rep = s.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 1200, id="g")).result(20)
        assert rep.status == Status.TIMEOUT
        assert _wait(lambda: any(e["event"] == "race_recorded" for e in events), 10)
    start = next(e for e in events if e["event"] == "race_start")
    end = next(e for e in events if e["event"] == "race_end")
    assert start["decision"]["jobs"] == ["RRT-cla", "roadmap_query(PRM-vis)"]
    during = events[events.index(start) : events.index(end)]
    refills = [e for e in during if e["event"] == "job_refill"]
    lent = {e["job"] for e in refills if e["arm"] == "roadmap_grow(PRM-vis)"}
    assert lent, "the failed query's core was to grow the map"
    # every growth chunk of the race's that ended before the race did handed its core back
    ended = [
        e["job"]
        for e in during
        if e["event"] == "job_end" and e["job"] in lent and e["status"] != "cancelled"
    ]
    assert ended
    handed_back = {e["ended"] for e in refills}
    assert all(j in handed_back for j in ended), (ended, refills)
    assert all(e["worker"] == 0 for e in refills if e["ended"] in ended)
    assert {t["worker"] for t in rep.tried} == {0, 1}
