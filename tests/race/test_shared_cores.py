"""Under load the supervisor shares its cores between waiting queries (race/races.py step 1):
real worker processes, a burst of plans at once. Each race owns the cores it runs on: two
races side by side never hold the same worker, every path is free by an independent check,
and a core freed once nothing waits goes to a race still open (step 7)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from metaplanner.planning.results import Status
from metaplanner.race.supervisor import PlanRequest, Supervisor
from tests.support.collisions import independent_collisions
from tests.support.scenes import trap_mutations
from tests.support.supervisors import trapping_supervisor

BURST = 6


def _supervisor(share: bool) -> Supervisor:
    return trapping_supervisor(seed=4, share_cores=share)


def _at_once(s: Supervisor, requests: list[PlanRequest]) -> list:
    """Submit the plans while the supervisor's thread is held by an event of its own, so they
    arrive in one go, in order (not each after the previous one may have been answered);
    their replies."""
    holding, release = threading.Event(), threading.Event()

    def hold() -> None:
        holding.set()
        release.wait(10)

    holder = threading.Thread(target=lambda: s.call(hold).result(20))
    holder.start()
    assert holding.wait(10)
    futures = [s.plan(r) for r in requests]
    release.set()
    holder.join(20)
    return [f.result(60) for f in futures]


def _burst(planar, share: bool) -> tuple[list, list[dict]]:
    """BURST plans submitted at once; their replies and the race events in order."""
    s = _supervisor(share)
    events: list[dict] = []
    s.observe(events.append, events=("race_start", "race_end", "job_refill"))
    s.start(wait_ready=120)
    try:
        req = (tuple(planar.start), tuple(planar.goal), 10_000)
        replies = _at_once(s, [PlanRequest(*req, id=f"q{i}") for i in range(BURST)])
    finally:
        s.close()
    return replies, events


def _spans(events: list[dict]) -> dict[int, dict]:
    """Per race: where it started and ended in the event order, the workers it started on,
    and every worker it held with the event from which it held it (its start or a refill)."""
    spans: dict[int, dict] = {}
    for k, ev in enumerate(events):
        kind, rid = ev["event"], ev.get("race")
        if kind == "race_start":
            workers = {j["worker"] for j in ev["jobs"]}
            spans[rid] = {"start": k, "end": None, "workers": workers, "held": {}}
            spans[rid]["held"] = {w: k for w in workers}
        elif kind == "job_refill":
            spans[rid]["held"].setdefault(ev["worker"], k)
        elif kind == "race_end" and rid in spans:
            spans[rid]["end"] = k
    return spans


def _overlapping(spans: dict[int, dict]) -> list[tuple[int, int]]:
    rids = sorted(spans)
    return [
        (a, b)
        for i, a in enumerate(rids)
        for b in rids[i + 1 :]
        if spans[b]["start"] < spans[a]["end"] and spans[a]["start"] < spans[b]["end"]
    ]


def _shared_worker(spans: dict[int, dict], a: int, b: int) -> int | None:
    """A worker both races held at the same time, if any."""
    for w in spans[a]["held"].keys() & spans[b]["held"].keys():
        a0, b0 = spans[a]["held"][w], spans[b]["held"][w]
        if a0 < spans[b]["end"] and b0 < spans[a]["end"]:
            return w
    return None


@pytest.mark.parametrize("share", [True, False], ids=["shared", "one-at-a-time"])
def test_a_burst_of_plans_shares_the_cores_and_races_never_share_a_worker(planar, share):
    replies, events = _burst(planar, share)
    for rep in replies:
        assert rep.status == Status.SOLVED, rep.error
        path = np.asarray(rep.path, dtype=float)
        assert independent_collisions(planar.robot, planar.scene(), path) == []
    spans = _spans(events)
    assert len(spans) == BURST and all(s["end"] is not None for s in spans.values())
    first = spans[min(spans)]
    assert len(first["workers"]) == 2  # it found the queue empty: every core
    pairs = _overlapping(spans)
    for a, b in pairs:
        assert _shared_worker(spans, a, b) is None, (a, b, spans)
    if share:
        # when the first race replies, four queries wait: the next two start side by side,
        # one core each
        assert pairs, spans
        assert all(len(spans[r]["workers"]) == 1 for pair in pairs for r in pair), spans
    else:
        assert not pairs, spans
        assert all(len(s["workers"]) == 2 for s in spans.values()), spans


def test_a_core_freed_once_nothing_waits_goes_to_the_open_race(planar):
    """A burst of four: the first races alone on both cores; when it replies, the trapped
    query (no path: it runs to its deadline) and the next get one core each, the last one
    follows; once it has replied and nothing waits, its core goes to the trapped race as one
    more job (a refill with no job of its own ended), so no core idles while it is open."""
    s = _supervisor(True)
    events: list[dict] = []
    s.observe(events.append, events=("race_start", "race_end", "job_refill"))
    s.start(wait_ready=120)
    try:
        s.update_scene(trap_mutations(planar, [planar.goal])).result(30)
        easy = tuple(np.asarray(planar.start) + np.asarray([0.3, 0.2]))
        start = tuple(planar.start)
        burst = [
            PlanRequest(start, easy, 10_000, id="first"),
            PlanRequest(start, tuple(planar.goal), 3_000, id="trapped"),
            PlanRequest(start, easy, 10_000, id="second"),
            PlanRequest(start, easy, 10_000, id="third"),
        ]
        replies = {r.id: r for r in _at_once(s, burst)}
    finally:
        s.close()
    assert replies["trapped"].status == Status.TIMEOUT, replies["trapped"]
    for k in ("first", "second", "third"):
        assert replies[k].status == Status.SOLVED, replies[k].error
    rid = next(e["race"] for e in events if e["event"] == "race_start" and e["id"] == "trapped")
    start_ev = next(e for e in events if e["event"] == "race_start" and e["race"] == rid)
    assert len(start_ev["jobs"]) == 1  # others waited: one core
    first_worker = start_ev["jobs"][0]["worker"]
    third_end = next(
        k for k, e in enumerate(events) if e["event"] == "race_end" and e["id"] == "third"
    )
    widened = [
        e
        for e in events[third_end:]
        if e["event"] == "job_refill" and e["race"] == rid and e["ended"] is None
    ]
    assert widened and widened[0]["worker"] != first_worker, events
    assert len(replies["trapped"].tried) >= 2
