"""The race's hot path: a real worker process frees itself of cancelled jobs at once (a queued
one never runs, a running one stops and the next starts), a cancelled solve's world refuses
every further check, and the combiner handles events one at a time in order from any thread.
No timing is asserted."""

from __future__ import annotations

import threading
from concurrent.futures import Future

import numpy as np
import pytest

from metaplanner import app
from metaplanner.model.schema import obstacle_to_spec
from metaplanner.planning.cancel import CancelToken
from metaplanner.planning.results import Status
from metaplanner.race import wire
from metaplanner.race.combiner import Combiner
from metaplanner.race.jobs import CancellableWorld, JobCancelled
from metaplanner.race.pool import LocalWorker
from tests.support.scenes import trapped_scene

SCENARIO = "planar-2link-spheres"


class _Inbox:
    def __init__(self) -> None:
        self.got: list[wire.FromWorker] = []
        self._cond = threading.Condition()

    def __call__(self, slot, generation, msg, received) -> None:
        with self._cond:
            self.got.append(msg)
            self._cond.notify_all()

    def result(self, job: str, timeout: float = 120.0) -> wire.Result:
        def find():
            return next((m for m in self.got if isinstance(m, wire.Result) and m.job == job), None)

        with self._cond:
            assert self._cond.wait_for(lambda: find() is not None, timeout), (job, self.got)
            return find()

    def order(self) -> list[str]:
        with self._cond:
            return [m.job for m in self.got if isinstance(m, wire.Result)]


def _solve(job: str, sc, budget_ms: float, arm: str = "RRT-cla") -> wire.Solve:
    return wire.Solve(
        job=job,
        arm=arm,
        start=sc.start.tolist(),
        goal=sc.goal.tolist(),
        budget_ms=budget_ms,
        seed=1,
    )


def test_a_cancelled_job_frees_its_worker_at_once_and_the_next_job_starts(planar):
    trapped = trapped_scene(planar)  # no path: a solve runs until it is stopped
    init = wire.Init(
        worker=0,
        scenario=SCENARIO,
        scenario_name=SCENARIO,
        obstacles=[obstacle_to_spec(o) for o in trapped.obstacles()],
        scene_version=0,
        roadmap_arm="PRM-vis",
    )
    inbox = _Inbox()
    w = LocalWorker(0, 1, init, inbox, lambda *a: None, environment=app.race_environment)
    try:
        with inbox._cond:
            assert inbox._cond.wait_for(
                lambda: any(isinstance(m, wire.Ready) for m in inbox.got), 120
            )
        # A runs (an hour's budget); B and C wait behind it on the worker
        for job in (_solve("A", planar, 3_600_000), _solve("B", planar, 3_600_000)):
            assert w.send(job)
        assert w.send(_solve("C", planar, 50, arm="BiRRT-vis"))
        # B is cancelled while it waits: answered at once, while A still runs
        assert w.send(wire.Cancel(job="B"))
        b = inbox.result("B")
        assert b.status == Status.CANCELLED and b.message == "cancelled before it started"
        assert inbox.order() == ["B"]
        # A is cancelled while it runs: it stops, and C (not B) starts after it
        assert w.send(wire.Cancel(job="A"))
        a, c = inbox.result("A"), inbox.result("C")
        assert a.status == Status.CANCELLED and a.worker_ms > 0
        assert c.status == Status.TIMEOUT and c.kind == "solve"  # it ran its own 50 ms
        assert inbox.order() == ["B", "A", "C"]
        # a cancel of a job that has ended changes nothing; the worker still answers
        assert w.send(wire.Cancel(job="A"))
        assert w.send(_solve("D", planar, 20))
        assert inbox.result("D").status == Status.TIMEOUT
        assert inbox.order() == ["B", "A", "C", "D"]
    finally:
        w.close()


def test_a_cancelled_solve_world_refuses_every_check(planar):
    world = app.world_for(planar)
    token = CancelToken()
    cw = CancellableWorld(world, token)
    q = np.asarray(planar.start, dtype=float)
    assert cw.is_valid(q) and cw.robot is world.robot and cw.metric is world.metric
    checks = world.state_checks
    assert cw.state_checks == checks  # counters are read through, live
    token.cancel()
    for call in (
        lambda: cw.is_valid(q),
        lambda: cw.validity(q[None, :]),
        lambda: cw.check_motion(q, q),
        lambda: cw.check_path_dense(np.stack([q, q])),
    ):
        with pytest.raises(JobCancelled):
            call()
    assert world.state_checks == checks  # nothing reached the real world


def test_the_combiner_handles_events_one_at_a_time_in_order_from_any_thread():
    seen: list[tuple] = []
    inside = threading.Lock()
    overlaps: list[tuple] = []

    def handle(ev: tuple) -> None:
        if not inside.acquire(blocking=False):
            overlaps.append(ev)  # another event is being handled: must never happen
            return
        try:
            seen.append(ev)
            if ev[0] == "nested":  # submitted from inside a handler: handled after this one
                comb.submit(("after-nested", ev[1]))
        finally:
            inside.release()

    comb = Combiner(handle, lambda: None)
    threads = [
        threading.Thread(target=lambda k=k: [comb.submit((f"t{k}", i)) for i in range(300)])
        for k in range(4)
    ]
    for t in threads:
        t.start()
    comb.submit(("nested", 0))
    for t in threads:
        t.join()
    comb.drain()
    assert overlaps == []
    assert len(seen) == 4 * 300 + 2
    for k in range(4):  # each thread's events in the order it submitted them
        assert [i for name, i in seen if name == f"t{k}"] == list(range(300))
    assert seen.index(("after-nested", 0)) > seen.index(("nested", 0))


def test_the_combiner_resolves_futures_after_letting_go_of_the_state():
    held_in_callback: list[bool] = []
    fut: Future = Future()
    fut.add_done_callback(lambda f: held_in_callback.append(comb.held()))

    def handle(ev: tuple) -> None:
        comb.resolve(fut, "done")
        assert not fut.done()  # not while the event is being handled

    comb = Combiner(handle, lambda: None)
    comb.submit(("go",))
    assert fut.result(0) == "done" and held_in_callback == [False]


def test_the_combiners_later_work_runs_after_the_reply_and_before_the_next_event():
    """Bookkeeping queued with `later` runs once the event's futures are resolved (a reply
    never waits for it) and before an event submitted from a future's callback (a caller's
    next request sees its effect)."""
    order: list[str] = []
    fut: Future = Future()

    def handle(ev: tuple) -> None:
        if ev[0] == "plan":
            comb.resolve(fut, "reply")
            comb.later(lambda: order.append("bookkeeping"))
        else:
            order.append(ev[0])

    def replied(f: Future) -> None:
        order.append("replied")
        comb.submit(("next",))  # e.g. a snapshot asked right after the reply

    fut.add_done_callback(replied)
    comb = Combiner(handle, lambda: None)
    comb.submit(("plan",))
    assert order == ["replied", "bookkeeping", "next"]
