"""Decisions off the hot path: a cheap policy decides every race itself (round-robin keeps its
exact rotation); an expensive one decides ahead from a replica of the statistics, a race takes
its latest decision without calling it, and a recorded race makes the thread draw a new one."""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np

from metaplanner import app
from metaplanner.constants import DECISION_PAUSE_FACTOR
from metaplanner.planning.results import Status
from metaplanner.policies.allocation import make_policy
from metaplanner.policies.base import AllocationRequest, Job, JobOutcome, PolicyBase
from metaplanner.policies.statistics import TimeToSolutionStats
from metaplanner.race.decisions import Decisions
from metaplanner.race.supervisor import PlanRequest, SupervisorConfig
from tests.support.waits import until as _wait

REQ = AllocationRequest(cores=2, deadline_ms=1000.0, arms=("A", "B", "C"), context="ctx")


class _Slow(PolicyBase):
    """A policy that takes 2 ms a decision (CPU) and says which race-count it decided from."""

    name = "slow"

    def __init__(self) -> None:
        self.calls: list[tuple[str, int]] = []  # (thread, samples it saw)
        self.observed = 0

    def allocate(self, req, stats, rng):
        end = time.perf_counter() + 0.002
        while time.perf_counter() < end:
            pass
        n = len(stats.samples("A", req.context))
        self.calls.append((threading.current_thread().name, n))
        return [Job("solve", "A"), Job("solve", "B" if n % 2 else "C")]

    def observe(self, req, outcomes):
        self.observed += 1


def _outcomes() -> list[JobOutcome]:
    return [
        JobOutcome(Job("solve", "A"), 5.0, "solved"),
        JobOutcome(Job("solve", "B"), 5.0, "cancelled"),
    ]


def test_a_cheap_policy_decides_every_race_itself():
    d = Decisions(TimeToSolutionStats(), seed=1)
    rr = make_policy("round-robin")
    rng = np.random.default_rng(0)
    got = [tuple(j.arm for j in d.decide(rr, REQ, rng)) for _ in range(20)]
    assert got[:3] == [("A", "B"), ("C", "A"), ("B", "C")] and got[3:6] == got[:3]
    assert d.drawn_ahead == 0 and d._thread is None
    d.close()


def test_an_expensive_policy_decides_ahead_and_follows_the_statistics():
    stats = TimeToSolutionStats()
    d = Decisions(stats, seed=1)
    slow = _Slow()
    rng = np.random.default_rng(0)
    try:
        for _ in range(5):  # measured inline first
            d.decide(slow, REQ, rng)
        assert len(slow.calls) == 5 and d._thread is not None
        # now a race takes the latest decision without calling the policy
        for _ in range(10):
            assert [j.arm for j in d.decide(slow, REQ, rng)] == ["A", "C"]
        assert len(slow.calls) == 5 and d.reused >= 9
        # a recorded race: the statistics, the policy and the replica all get it; the thread
        # draws the next decision from the replica, which has the new sample
        d.record(slow, REQ, _outcomes())
        assert len(stats.samples("A", "ctx")) == 1
        assert _wait(lambda: d.drawn_ahead >= 1)
        assert slow.calls[-1] == ("decisions", 1) and slow.observed == 1
        assert _wait(lambda: [j.arm for j in d.decide(slow, REQ, rng)] == ["A", "B"])
        # a request it has not decided for yet is decided inline, once
        other = AllocationRequest(cores=2, deadline_ms=50.0, arms=REQ.arms, context="ctx")
        before = len(slow.calls)
        d.decide(slow, other, rng)
        d.decide(slow, other, rng)
        assert len(slow.calls) == before + 1 and slow.calls[-1][0] != "decisions"
    finally:
        d.close()


def test_a_policy_that_declares_its_cost_decides_ahead_from_its_first_race():
    """adaptive says its decisions cost milliseconds: only the first race of a request waits
    for one, instead of the first DECISION_COST_SAMPLES races (5 % of a 100-query stream)."""
    d = Decisions(TimeToSolutionStats(), seed=1)
    slow = _Slow()
    slow.decides_ahead = True
    rng = np.random.default_rng(0)
    try:
        for _ in range(6):
            d.decide(slow, REQ, rng)
        assert len(slow.calls) == 1 and d._thread is not None and d.reused == 5
    finally:
        d.close()
    assert make_policy("adaptive").decides_ahead and not make_policy("round-robin").decides_ahead


def test_a_request_differing_only_in_the_roadmap_outlook_takes_its_kins_decision():
    """While a map is not ready, the growth it still needs and the queries before the next
    scene change differ from query to query: such a request takes the newest decision of its
    kin at once, and the thread then draws its own; any other difference decides inline."""
    d = Decisions(TimeToSolutionStats(), seed=1)
    slow = _Slow()
    slow.decides_ahead = True
    rng = np.random.default_rng(0)
    base = AllocationRequest(2, 1000.0, REQ.arms, "ctx", "PRM-vis", False, (), (), 256.0, 8.0)
    try:
        d.decide(slow, base, rng)
        assert len(slow.calls) == 1
        for left in (4.0, 2.0, 1.0):
            kin = dataclasses.replace(base, map_queries_left=left, roadmap_remaining_ms=0.0)
            assert d.decide(slow, kin, rng) == [Job("solve", "A"), Job("solve", "C")]
        assert len(slow.calls) == 1  # nothing decided inline
        d.record(slow, base, _outcomes())
        assert _wait(lambda: d.drawn_ahead >= 4)  # each kin's own, and base's
        ready = dataclasses.replace(base, roadmap_ready=True)
        d.decide(slow, ready, rng)  # not a kin: the map is ready
        assert len(slow.calls) == 6 and slow.calls[-1][0] != "decisions"
    finally:
        d.close()


def test_deciding_ahead_takes_a_bounded_share_of_a_core_under_a_flood_of_races():
    """A closed loop of short races records one every half millisecond: the thread draws
    decisions for them but spends at most 1 / (1 + DECISION_PAUSE_FACTOR) of its time in the
    policy (the rest of that core stays with the workers), and the races in between reuse the
    latest decision."""
    d = Decisions(TimeToSolutionStats(), seed=1)
    slow = _Slow()
    slow.decides_ahead = True
    rng = np.random.default_rng(0)
    try:
        d.decide(slow, REQ, rng)  # inline: the first race of the request
        start = time.perf_counter()
        while time.perf_counter() - start < 0.6:
            d.decide(slow, REQ, rng)
            d.record(slow, REQ, _outcomes())
            time.sleep(0.0005)
        elapsed = time.perf_counter() - start
        ahead = [c for c in slow.calls if c[0] == "decisions"]
    finally:
        d.close()
    assert len(ahead) >= 2 and d.reused > len(ahead)
    # each decision ahead takes >= 2 ms, and the thread pauses DECISION_PAUSE_FACTOR times that
    # after each round (one round may still be under way when the flood ends)
    assert (len(ahead) - 1) * 0.002 * (1 + DECISION_PAUSE_FACTOR) <= elapsed


def test_a_refill_of_adaptive_does_not_wait_for_the_decisions_thread():
    """A core freed mid-race gets its job on the races' thread while the decisions thread may
    be drawing (holding the policy's lock for milliseconds): adaptive's refill reads only the
    outlook a decision left whole, so it goes on; a policy that needs the lock waits for it."""
    d = Decisions(TimeToSolutionStats(), seed=1)
    adaptive, slow = make_policy("adaptive"), _Slow()
    rng = np.random.default_rng(0)
    got: dict[str, Job | None] = {}

    def refill(name: str, policy: PolicyBase) -> threading.Thread:
        t = threading.Thread(
            target=lambda: got.__setitem__(
                name, d.refill(policy, REQ, [Job("solve", "B")], Job("solve", "A"), rng)
            )
        )
        t.start()
        return t

    try:
        d.decide(adaptive, REQ, rng)
        locks = [d._entry(p).lock for p in (adaptive, slow)]
        for lock in locks:
            lock.acquire()  # as the thread does while it draws
        try:
            fast, waiting = refill("adaptive", adaptive), refill("slow", slow)
            fast.join(10.0)
            assert not fast.is_alive() and got["adaptive"] in {Job("solve", a) for a in REQ.arms}
            waiting.join(0.2)
            assert waiting.is_alive() and "slow" not in got
        finally:
            for lock in locks:
                lock.release()
        waiting.join(10.0)
        assert got["slow"] == Job("solve", "A")  # the default refill: the same arm again
    finally:
        d.close()


def test_a_decision_that_explores_does_so_once_and_its_reuse_follows_the_evidence():
    """A has solved 30 times, C never ran: the optimistic prior makes C worth a core beside A
    (a cold arm is explored next to a proven one). The race that takes the decision first
    explores C; the races that reuse it before the next decision get A on both cores, what
    the evidence alone favours (explore_once), with its own prediction; with explore_once
    off every race repeats the exploration."""
    stats = TimeToSolutionStats()
    rng = np.random.default_rng(3)
    for t in rng.lognormal(np.log(10.0), 0.5, 30):
        stats.record("A", "ctx", float(t), False)
    req = AllocationRequest(cores=2, deadline_ms=1000.0, arms=("A", "C"), context="ctx")

    def races(spec: str) -> tuple[list[tuple[str, ...]], list[dict]]:
        d = Decisions(stats, seed=1)
        pol = make_policy(spec)
        got, infos = [], []
        for _ in range(4):  # nothing is recorded: the same decision serves every race
            got.append(tuple(sorted(j.arm for j in d.decide(pol, req, rng))))
            infos.append(d.last)
        d.close()
        return got, infos

    once, infos = races("adaptive")
    assert once == [("A", "C"), ("A", "A"), ("A", "A"), ("A", "A")]
    assert infos[0]["jobs"] == ["A", "C"] and infos[0]["reused"]["jobs"] == ["A", "A"]
    assert infos[1]["jobs"] == ["A", "A"] and infos[1]["reuse"] is True
    assert infos[1]["predicted_p_deadline"] == infos[0]["reused"]["predicted_p_deadline"]
    repeated, _ = races("adaptive:explore_once=false")
    assert repeated == [("A", "C")] * 4


class _Declared(_Slow):
    """The same, declaring that it decides ahead (as adaptive does)."""

    name = "declared"
    decides_ahead = True


def test_a_primed_request_is_decided_on_the_thread_before_its_first_race():
    """Decisions.prime (the supervisor's likeliest first query, once its workers are ready):
    the thread draws the decision, so the first race takes it without deciding inline; a
    policy that does not declare it decides ahead is not primed (it decides inline, cheaply)."""
    d = Decisions(TimeToSolutionStats(), seed=1)
    ahead, slow = _Declared(), _Slow()
    rng = np.random.default_rng(0)
    try:
        d.prime(slow, REQ)
        assert d._thread is None and not slow.calls
        d.prime(ahead, REQ)
        assert _wait(lambda: d.drawn_ahead == 1)
        assert ahead.calls == [("decisions", 0)]
        d.prime(ahead, REQ)  # decided already: nothing more
        outlook = dataclasses.replace(REQ, roadmap_remaining_ms=50.0, map_queries_left=9.0)
        assert [j.arm for j in d.decide(ahead, outlook, rng)] == ["A", "C"]  # a kin's
        assert ahead.calls == [("decisions", 0)] and d.drawn_ahead == 1
    finally:
        d.close()


def test_a_supervisor_primes_its_first_query_once_its_workers_are_ready(planar):
    """With real workers: adaptive's first decision is drawn ahead as soon as every worker is
    ready, so the first query (default deadline) waits for no decision of its own; a query
    with another deadline is a new request and decides inline."""
    cfg = SupervisorConfig(  # no roadmap: one that became ready meanwhile is a new request
        "planar-2link-spheres", workers=2, policy="adaptive", seed=2, roadmap_arm=None
    )
    with app.supervisor(cfg) as s:

        def counts() -> dict:
            return s.snapshot()["counters"]["decisions"]

        assert _wait(lambda: counts()["drawn_ahead"] >= 1, 30)
        start, goal = tuple(planar.start), tuple(planar.goal)
        assert s.plan(PlanRequest(start, goal, id="a")).result(30).status == Status.SOLVED
        assert counts()["inline"] == 0
        assert s.plan(PlanRequest(start, goal, 700.0, id="b")).result(30).status == Status.SOLVED
        assert counts()["inline"] == 1
