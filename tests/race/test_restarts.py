"""Restarts with real worker processes: adaptive's statistics say every arm is heavy-tailed, so
a job still running at its arm's cutoff is cancelled (censored at about the cutoff) and the
same arm goes out again on the same core with a new seed and twice the cutoff, until the
deadline."""

from __future__ import annotations

import numpy as np
import pytest

from metaplanner.constants import RACE_DEFAULT_ARMS
from metaplanner.model.scene import Mutation, MutationOp
from metaplanner.planning.results import Status
from metaplanner.race.supervisor import PlanRequest
from tests.support.scenes import trapped_scene
from tests.support.supervisors import trapping_supervisor
from tests.support.waits import until as _wait

DEADLINE_MS = 1200.0


def _heavy_history(s, rng: np.random.Generator) -> None:
    """Races of every arm in turn, 85 % of runs within ~15 ms, the rest 600 ms."""
    for _ in range(120):
        for arm in RACE_DEFAULT_ARMS:
            x = 5 + rng.exponential(5.0) if rng.random() < 0.85 else 600.0
            s.stats.record(arm, s.context, float(x), False)


def _trapped_race(planar, policy: str, deadline_ms: float) -> tuple[list[dict], dict]:
    """One race with no path (it runs to its deadline) after a heavy-tailed history: its
    events and the supervisor's counters."""
    s = trapping_supervisor(policy, seed=5)
    _heavy_history(s, np.random.default_rng(6))
    events: list[dict] = []
    s.observe(events.append)
    with s:
        trap = [o for o in trapped_scene(planar).obstacles() if o.id.startswith("trap")]
        s.update_scene([Mutation(MutationOp.UPSERT, o.id, o.shape, o.pose) for o in trap]).result(5)
        start, goal = tuple(planar.start), tuple(planar.goal)
        rep = s.plan(PlanRequest(start, goal, deadline_ms, id="r")).result(20)
        assert rep.status == Status.TIMEOUT  # no path exists
        assert _wait(lambda: any(e["event"] == "race_recorded" for e in events), 10)
        return events, s.snapshot()["counters"]


def test_a_run_past_its_cutoff_is_cut_and_its_arm_started_again(planar):
    events, counters = _trapped_race(planar, "adaptive", DEADLINE_MS)
    decision = next(e for e in events if e["event"] == "race_start")["decision"]
    cutoffs = decision["restart_ms"]
    assert set(cutoffs) == set(RACE_DEFAULT_ARMS) and all(5.0 <= t < 40.0 for t in cutoffs.values())
    cuts = [e for e in events if e["event"] == "job_restart"]
    ends = {e["job"]: e for e in events if e["event"] == "job_end"}
    starts = {e["job"]: e for e in events if e["event"] == "job_start"}
    for worker in (0, 1):
        on = [e for e in cuts if e["worker"] == worker]
        # each core's runs are cut at the arm's cutoff, then twice it, four times ... until
        # the next would not leave room for a second run
        assert len(on) >= 2, on
        for k, cut in enumerate(on):
            tau = cutoffs[cut["arm"]] * 2**k
            assert cut["cutoff_ms"] == pytest.approx(tau) and 0 < cut["left_ms"] < DEADLINE_MS
            ended = ends[cut["ended"]]
            assert ended["status"] == "cancelled" and ended["worker"] == worker
            # it ran about its cutoff (less if it started behind the previous cut's cancel;
            # more by the cancel's latency, a few ms, on a loaded machine up to ~100), not on
            # to the deadline
            assert ended["worker_ms"] <= tau + 200.0
            new = starts[cut["job"]]  # the same arm again, on the same core
            assert (new["arm"], new["worker"]) == (cut["arm"], worker)
        assert sum(cutoffs[c["arm"]] * 2**k for k, c in enumerate(on)) < DEADLINE_MS
    end = next(e for e in events if e["event"] == "race_end")
    assert end["cut"] == len(cuts) == counters["cutoff_restarts"]
    # every cut run is a sample censored at the time it ran, none an event
    outcomes = next(e for e in events if e["event"] == "race_recorded")["outcomes"]
    assert {o["status"] for o in outcomes} <= {"cancelled", "timeout"}
    assert sum(o["status"] == "cancelled" for o in outcomes) >= len(cuts)


def test_without_restarts_a_run_goes_on_to_the_deadline(planar):
    events, counters = _trapped_race(planar, "adaptive:restarts=false", 600.0)
    assert counters["cutoff_restarts"] == 0
    assert "restart_ms" not in next(e for e in events if e["event"] == "race_start")["decision"]
    assert not [e for e in events if e["event"] == "job_restart"]
