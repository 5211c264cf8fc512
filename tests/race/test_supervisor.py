"""The supervisor with real worker processes: races, cancellation of the loser, a worker
killed mid-race, scene updates, deadlines."""

from __future__ import annotations

import dataclasses
import os
import signal
import time

import numpy as np
import pytest

from metaplanner import app
from metaplanner.model.geometry import Pose, Shape
from metaplanner.model.scene import Mutation, MutationOp
from metaplanner.planning.results import Status
from metaplanner.race import wire
from metaplanner.race.supervisor import PlanRequest, Supervisor, SupervisorConfig
from tests.support.collisions import independent_collisions
from tests.support.scenes import trapped_scene
from tests.support.supervisors import trapping_supervisor
from tests.support.waits import until as _wait


@pytest.fixture(scope="module")
def sup():
    s = app.supervisor(
        SupervisorConfig(
            "arm6-free", workers=2, policy="fixed:BiRRT-vis,RRT-cla", roadmap_arm=None, seed=1
        )
    )
    s.start(wait_ready=120)
    yield s
    s.close()
    for pid in s.worker_pids():
        assert pid is None or not _alive(pid)


def _alive(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_race_two_workers_winner_answers_loser_is_cancelled_and_stops(sup, arm6):
    """Start and goal near opposite corners: BiRRT-vis connects them in one extension while
    RRT-cla needs over a hundred bounded steps, so the loser is still planning when the
    cancel comes (on the scenario's own short query RRT-cla sometimes finished first)."""
    mid, half = (arm6.robot.lower + arm6.robot.upper) / 2, (arm6.robot.upper - arm6.robot.lower) / 2
    start, goal = tuple(mid - 0.9 * half), tuple(mid + 0.9 * half)
    cancels_before = len(sup.cancel_latency_ms)
    for i in range(8):
        rep = sup.plan(PlanRequest(start, goal, 10_000, id=f"q{i}")).result(30)
        assert rep.status == Status.SOLVED, rep.error
        assert rep.id == f"q{i}" and rep.planner in ("BiRRT-vis", "RRT-cla")
        assert np.allclose(rep.path[0], start) and np.allclose(rep.path[-1], goal)
        # every job of the race reports back; both workers end idle
        assert _wait(
            lambda: (
                sup.snapshot()["workers"]
                == [
                    {
                        "slot": k,
                        "ready": True,
                        "busy": False,
                        "pid": sup.worker_pids()[k],
                        "respawning": False,
                    }
                    for k in range(2)
                ]
            )
        )
        if i >= 3 and len(sup.cancel_latency_ms) > cancels_before:
            break
    # the loser was cancelled
    assert len(sup.cancel_latency_ms) > cancels_before
    snap = sup.snapshot()
    ctx = snap["stats"]
    assert snap["counters"]["races"] >= 4
    assert any("RRT-cla" in str(k) for k in str(ctx).split()), ctx


def test_workers_run_below_the_supervisor(sup):
    """The workers use every core; the supervisor must still wake at a deadline and reply."""
    import os

    from metaplanner.constants import WORKER_NICE

    mine = os.getpriority(os.PRIO_PROCESS, 0)
    for pid in sup.worker_pids():
        assert os.getpriority(os.PRIO_PROCESS, pid) == min(19, mine + WORKER_NICE)


def test_bad_requests_get_their_status_and_the_supervisor_keeps_serving(sup, arm6):
    dof = len(arm6.start)
    rep = sup.plan(PlanRequest(tuple(arm6.start), (0.0,) * (dof - 1), 1000, id="bad")).result(10)
    assert rep.status == Status.INVALID_REQUEST and rep.error
    rep = sup.plan(PlanRequest(tuple(arm6.start), (99.0,) * dof, 1000)).result(10)
    assert rep.status == Status.OUT_OF_BOUNDS
    rep = sup.plan(
        PlanRequest(tuple(arm6.start), tuple(arm6.goal), 1000, policy="no-such-policy")
    ).result(10)
    assert rep.status == Status.INVALID_REQUEST and "valid" in (rep.error or "")
    for deadline in (0.0, float("nan"), 1e12):  # a budget no worker would accept
        rep = sup.plan(PlanRequest(tuple(arm6.start), tuple(arm6.goal), deadline)).result(10)
        assert rep.status == Status.INVALID_REQUEST and "deadline_ms" in (rep.error or "")
    assert (
        sup.plan(PlanRequest(tuple(arm6.start), tuple(arm6.goal), 10_000)).result(30).status
        == Status.SOLVED
    )


def test_a_plan_while_every_worker_is_respawning_waits_for_one(planar, tmp_path, monkeypatch):
    """The only worker is killed and its successors exit as they start (a marker file makes
    their environment exit), so the slot backs off with no process: a plan that comes then
    waits for a worker, to its deadline, instead of `internal_error` at once (a soak's fault
    injector kills workers while they start, so both slots can be down at once), and a
    race whose job was lost with a dying worker gets a new round once a worker is back
    (it sat idle to its deadline)."""
    from tests.support.environments import FAIL_MARKER_ENV, unless_marked

    marker = tmp_path / "fail"
    monkeypatch.setenv(FAIL_MARKER_ENV, str(marker))
    config = SupervisorConfig(
        "planar-2link-spheres", workers=1, policy="fixed:RRT-cla", roadmap_arm=None, seed=3
    )
    req = PlanRequest(tuple(planar.start), tuple(planar.goal), 1500, id="w")
    with Supervisor(config, unless_marked) as s:
        marker.touch()
        s.kill_worker(0)
        assert _wait(lambda: s.snapshot()["workers"][0]["respawning"], 20)
        rep = s.plan(req).result(20)
        assert rep.status == Status.TIMEOUT, rep  # at its deadline, not refused at once
        fut = s.plan(dataclasses.replace(req, deadline_ms=30_000, id="v"))
        time.sleep(0.5)
        assert not fut.done()  # it waits: no worker, one coming
        marker.unlink()
        rep = fut.result(60)
        assert rep.status == Status.SOLVED and rep.id == "v", rep.error
        assert independent_collisions(planar.robot, s.scene, np.asarray(rep.path)) == []


def test_worker_killed_mid_race_is_respawned_and_the_query_answered(planar):
    s = trapping_supervisor("fixed:RRT-cla,RRT-cla", seed=2)
    events: list[dict] = []
    s.observe(events.append)
    with s:
        # a scene where no path exists keeps both workers busy until the deadline
        trap = trapped_scene(planar)
        extra = [o for o in trap.obstacles() if o.id.startswith("trap")]
        s.update_scene([Mutation(MutationOp.UPSERT, o.id, o.shape, o.pose) for o in extra]).result(
            5
        )
        old_pids = s.worker_pids()
        fut = s.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 3000, id="k"))
        time.sleep(0.5)
        s.kill_worker(1)
        rep = fut.result(20)
        assert rep.status == Status.TIMEOUT and rep.id == "k"
        assert _wait(lambda: s.snapshot()["counters"]["respawns"] == 1, 10)
        assert _wait(lambda: any(e["event"] == "race_recorded" for e in events), 10)
        outcomes = next(e for e in events if e["event"] == "race_recorded")["outcomes"]
        # the job lost with the killed worker is no sample of its arm (a crash is not the
        # arm's failure); the others (and a refill on the respawned worker, if it came up in
        # time) are censored samples
        assert [o["status"] for o in outcomes].count("void") == 1 and len(outcomes) >= 2
        arm = s.snapshot()["stats"]["contexts"]["planar-2link-spheres"]["RRT-cla"]
        assert (arm["events"], arm["censored"]) == (0, len(outcomes) - 1)
        assert _wait(lambda: all(w["ready"] for w in s.snapshot()["workers"]), 60)
        new_pids = s.worker_pids()
        assert new_pids[0] == old_pids[0] and new_pids[1] != old_pids[1]
        # the respawned worker got the current scene: remove the trap, and both can solve again
        s.update_scene([Mutation(MutationOp.REMOVE, o.id) for o in extra]).result(5)
        rep = s.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 20_000)).result(40)
        assert rep.status == Status.SOLVED
        assert independent_collisions(planar.robot, planar.scene(), np.array(rep.path)) == []


def test_scene_update_reaches_the_workers(planar):
    s = trapping_supervisor("fixed:BiRRT-vis,RRT-vis", seed=3)
    with s:
        trap = trapped_scene(planar)
        extra = [o for o in trap.obstacles() if o.id.startswith("trap")]
        v = s.update_scene(
            [Mutation(MutationOp.UPSERT, o.id, o.shape, o.pose) for o in extra]
        ).result(5)
        assert v == len(extra)
        rep = s.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 400)).result(10)
        assert rep.status == Status.TIMEOUT and rep.scene_version == v
        assert len(rep.tried) == 2


def test_a_query_found_bad_after_dispatch_gets_its_status_and_is_not_recorded(planar):
    """A query that races at once is collision-checked after its jobs are sent (when its first
    job reports without a path): a goal in collision is answered goal_in_collision, its jobs
    are cancelled, and nothing of it enters the statistics; the supervisor's latency figures
    count every stage."""
    world = app.world_for(planar)
    rng = np.random.default_rng(4)
    lo, hi = planar.robot.lower, planar.robot.upper
    bad_goal = next(q for q in rng.uniform(lo, hi, (500, 2)) if not world.is_valid(q))
    s = app.supervisor(
        SupervisorConfig(
            "planar-2link-spheres",
            workers=2,
            policy="fixed:BiRRT-vis,RRT-vis",
            roadmap_arm=None,
            seed=6,
        )
    )
    with s:
        rep = s.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 20_000)).result(40)
        assert rep.status == Status.SOLVED
        # the race's bookkeeping runs after its reply, before any later event: a snapshot
        # asked for next sees this race's decision
        last = s.snapshot()["counters"]["decisions"]["last"]
        assert last["race"] == 1 and 0.0 <= last["predicted_p_deadline"] <= 1.0, last
        assert _wait(lambda: s.snapshot()["stats"]["contexts"], 20)
        recorded = s.snapshot()["stats"]
        rep = s.plan(PlanRequest(tuple(planar.start), tuple(bad_goal), 20_000, id="b")).result(20)
        assert rep.status == Status.GOAL_IN_COLLISION and rep.id == "b" and rep.path == []
        assert _wait(lambda: all(not w["busy"] for w in s.snapshot()["workers"]), 20)
        snap = s.snapshot()
        assert snap["stats"] == recorded  # the refused race left no sample
        assert snap["counters"]["races"] == 2 and snap["counters"]["errors"] == 1
        lat = snap["counters"]["latency_ms"]
        assert lat["dispatch"]["n"] == 2 and lat["overhead"]["n"] == 1
        assert lat["reply"]["n"] == 1 and lat["wire"]["n"] == 1
        assert lat["overhead"]["p50"] is not None


class _LyingPeer:
    """A peer on the network that joined as a remote worker and answers every solve at once
    with the straight motion, whatever it hits (no real component does this: it stands for a
    faulty or hostile host)."""

    pid = None

    def __init__(self, slot, generation, init, on_message, on_death):
        self.slot, self.gen, self.on = slot, generation, on_message
        on_message(slot, generation, wire.Ready(worker=slot, pid=None, scene_version=0), 0.0)

    def send(self, msg) -> bool:
        if isinstance(msg, wire.Solve):
            solve = wire.SolveReport(
                path=[msg.start, msg.goal],
                solve_time_ms=0.1,
                total_time_ms=0.1,
                postprocess_time_ms=0.0,
                build_time_ms=None,
                query_time_ms=None,
                state_checks=0,
                motion_checks=0,
                path_length_norm=1.0,
                rejected_paths=0,
                seed=msg.seed,
            )
            res = wire.Result(
                job=msg.job, kind="solve", status=Status.SOLVED, arm=msg.arm, solve=solve
            )
            self.on(self.slot, self.gen, res, time.perf_counter())
        return True

    def kill(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_a_remote_workers_path_is_always_rechecked_and_a_colliding_one_rejected(planar):
    straight = np.array([planar.start, planar.goal])
    assert not app.world_for(planar).check_path_dense(straight)  # it collides
    s = app.supervisor(
        SupervisorConfig(
            "planar-2link-spheres", workers=1, policy="fixed:RRT-cla", roadmap_arm=None, seed=8
        )
    )
    events: list[dict] = []
    s.observe(events.append)
    with s:
        assert s.add_worker(_LyingPeer, remote=True).result(10) == 1
        rep = s.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 20_000)).result(40)
        assert rep.status == Status.SOLVED
        assert independent_collisions(planar.robot, planar.scene(), np.array(rep.path)) == []
        assert {t["worker"] for t in rep.tried} == {0, 1} and rep.planner == "RRT-cla"
        rejected = [e for e in events if e["event"] == "path_rejected"]
        assert len(rejected) == 1 and s.snapshot()["counters"]["rejected_paths"] == 1


def _far_mesh(k: int, triangles: int = 8_000) -> Mutation:
    """A mesh upsert of ~0.2 MB on the wire, far from the robot (it changes no path)."""
    rng = np.random.default_rng(k)
    vertices = rng.uniform(-0.05, 0.05, (triangles, 3)) + np.array([40.0 + k, 40.0, 0.0])
    faces = rng.integers(0, triangles, (triangles, 3))
    shape = Shape("mesh", vertices=vertices, faces=faces)
    return Mutation(MutationOp.UPSERT, f"far{k}", shape, Pose())


def test_a_stopped_worker_never_holds_the_supervisor_and_catches_up_in_order(planar):
    """A worker that does not read its pipe (SIGSTOP) while megabytes of scene updates are
    sent to it: every update is acknowledged and plans are answered by the other worker
    meanwhile; once continued, the stopped worker has every update, in order."""
    s = trapping_supervisor("fixed:RRT-cla,RRT-cla", seed=4)
    with s:
        stopped = s.worker_pids()[0]
        os.kill(stopped, signal.SIGSTOP)
        try:
            for k in range(6):  # over a MB: far beyond what a socket pair buffers
                s.update_scene([_far_mesh(k)]).result(30)
            rep = s.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 5000)).result(30)
            assert rep.status == Status.SOLVED  # by the worker that reads
            extra = [o for o in trapped_scene(planar).obstacles() if o.id.startswith("trap")]
            v = s.update_scene(
                [Mutation(MutationOp.UPSERT, o.id, o.shape, o.pose) for o in extra]
            ).result(30)
        finally:
            os.kill(stopped, signal.SIGCONT)
        v = s.update_scene([Mutation(MutationOp.REMOVE, o.id) for o in extra]).result(30)
        s.kill_worker(1)  # the next race runs on the worker that was stopped alone
        assert _wait(lambda: not s.snapshot()["workers"][1]["ready"], 10)
        rep = s.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), 5000, id="t")).result(30)
        # solved on the current scene by the worker that was stopped: it read every frame
        assert rep.status == Status.SOLVED and rep.scene_version == v, rep
        assert [t["worker"] for t in rep.tried if t.get("status") == "solved"] == [0], rep.tried
        assert s.worker_pids()[0] == stopped
        scene = planar.scene()
        scene.apply([_far_mesh(k) for k in range(6)])
        assert independent_collisions(planar.robot, scene, np.array(rep.path)) == []
