"""Under load the supervisor shares its cores between waiting queries (race/races.py step 1):
real worker processes, a burst of plans at once. Each race owns the cores it runs on: two
races side by side never hold the same worker, and every path is free by an independent
check."""

from __future__ import annotations

import numpy as np
import pytest

from metaplanner import app
from metaplanner.planning.results import Status
from metaplanner.race.supervisor import PlanRequest, SupervisorConfig
from tests.support.collisions import independent_collisions

BURST = 6


def _burst(planar, share: bool) -> tuple[list, list[dict]]:
    """BURST plans submitted at once; their replies and the race events in order."""
    s = app.supervisor(
        SupervisorConfig(
            "planar-2link-spheres",
            workers=2,
            policy="fixed:RRT-vis,RRT-cla",
            roadmap_arm=None,
            seed=4,
            share_cores=share,
        )
    )
    events: list[dict] = []
    s.observe(events.append, events=("race_start", "race_end", "job_refill"))
    s.start(wait_ready=120)
    try:
        req = (tuple(planar.start), tuple(planar.goal), 10_000)
        futures = [s.plan(PlanRequest(*req, id=f"q{i}")) for i in range(BURST)]
        replies = [f.result(60) for f in futures]
    finally:
        s.close()
    return replies, events


def _spans(events: list[dict]) -> dict[int, dict]:
    """Per race: where it started and ended in the event order, and the workers it used."""
    spans: dict[int, dict] = {}
    for k, ev in enumerate(events):
        kind, rid = ev["event"], ev.get("race")
        if kind == "race_start":
            spans[rid] = {"start": k, "end": None, "workers": {j["worker"] for j in ev["jobs"]}}
        elif kind == "job_refill":
            spans[rid]["workers"].add(ev["worker"])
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
        assert not spans[a]["workers"] & spans[b]["workers"], (a, b, spans)
    if share:
        # when the first race replies, four queries wait: the next two start side by side,
        # one core each
        assert pairs, spans
        assert all(len(spans[r]["workers"]) == 1 for pair in pairs for r in pair), spans
    else:
        assert not pairs, spans
        assert all(len(s["workers"]) == 2 for s in spans.values()), spans
