"""Restart cutoffs from censored runtimes: chosen for heavy-tailed arms, never for memoryless
or steady ones, never on the flat tail a censored curve has past its evidence; the expected
capped time they are chosen by agrees with a simulation of the strategy."""

from __future__ import annotations

import numpy as np
import pytest

from metaplanner.policies.restarts import (
    RESTART_MIN_MS,
    capped_time_with_cutoffs,
    restart_cutoff,
)
from metaplanner.policies.statistics import kaplan_meier

N = 400


def _heavy(rng: np.random.Generator, n: int = N) -> np.ndarray:
    """85 % of runs find the passage in ~5 ms, the rest wander for 300-1000 ms."""
    return np.where(
        rng.random(n) < 0.85, 5 + rng.exponential(5.0, n), 300 + rng.exponential(200, n)
    )


def _simulate(durations: np.ndarray, cutoff: float | None, horizon: float, cost: float, rng):
    """Monte Carlo of the strategy: draw runs, cut each at `cutoff`, pay `cost` per restart."""
    out = np.empty(4000)
    for i in range(out.size):
        t = 0.0
        while t < horizon:
            x = durations[rng.integers(durations.size)]
            if cutoff is None or x <= cutoff:
                t += x
                break
            t += cutoff + cost
        out[i] = min(t, horizon)
    return out


def test_a_heavy_tailed_arm_gets_a_cutoff_that_cuts_its_expected_time():
    rng = np.random.default_rng(1)
    d = _heavy(rng)
    none = np.zeros(N, dtype=bool)
    tau = restart_cutoff(d, none, np.ones(N), 1000.0)
    assert tau is not None and RESTART_MIN_MS <= tau < 40.0
    on, cut = _simulate(d, None, 1000.0, 2.0, rng), _simulate(d, tau, 1000.0, 2.0, rng)
    assert cut.mean() < 0.3 * on.mean() and np.percentile(cut, 95) < 0.3 * np.percentile(on, 95)
    # the objective it was chosen by is the strategy's expected capped time
    curve = kaplan_meier(d, none, np.ones(N))
    predicted = capped_time_with_cutoffs(curve, np.asarray([tau, 1e9]), 1000.0, 2.0)
    assert predicted[0] == pytest.approx(cut.mean(), rel=0.1)
    assert predicted[1] == pytest.approx(on.mean(), rel=0.1)


@pytest.mark.parametrize("kind", ["exponential", "steady"])
def test_no_cutoff_where_a_fresh_run_is_no_likelier_to_be_quick(kind):
    rng = np.random.default_rng(2)
    d = rng.exponential(20.0, N) if kind == "exponential" else rng.normal(50.0, 3.0, N)
    assert restart_cutoff(d, np.zeros(N, dtype=bool), np.ones(N), 1000.0) is None


def test_no_cutoff_on_the_flat_tail_past_the_evidence():
    """Races censor their losers at the winner's time: here every run past 10 ms was censored
    by a faster rival, so the curve is flat beyond and says nothing of long runs. The same
    runs observed to the end are heavy-tailed and get a cutoff."""
    rng = np.random.default_rng(3)
    d = _heavy(rng)
    censored = d > 10.0
    seen = np.where(censored, rng.uniform(5.0, 10.0, N), d)
    assert restart_cutoff(seen, censored, np.ones(N), 1000.0) is None
    assert restart_cutoff(d, np.zeros(N, dtype=bool), np.ones(N), 1000.0) is not None
    # nor with too little evidence, nor with no room for a second run in the deadline
    assert restart_cutoff(d[:6], np.zeros(6, dtype=bool), np.ones(6), 1000.0) is None
    assert restart_cutoff(d, np.zeros(N, dtype=bool), np.ones(N), 12.0) is None


def test_adaptive_gives_its_decision_the_cutoffs_of_heavy_tailed_arms():
    from metaplanner.policies.allocation import make_policy
    from metaplanner.policies.base import AllocationRequest
    from metaplanner.policies.statistics import StatsConfig, TimeToSolutionStats

    rng = np.random.default_rng(4)
    stats = TimeToSolutionStats(StatsConfig(forgetting=1.0, max_samples=1000))
    for x in _heavy(rng, 200):
        stats.record("A", "ctx", float(x), False)
    for x in rng.exponential(20.0, 200):
        stats.record("B", "ctx", float(x), False)
    req = AllocationRequest(cores=2, deadline_ms=1000.0, arms=("A", "B", "C"), context="ctx")
    policy = make_policy("adaptive")
    policy.allocate(req, stats, rng)
    cutoffs = policy.last_decision["restart_ms"]
    # B is memoryless (no cutoff pays); C, untried, gets the cutoff of A's and B's runs pooled
    assert set(cutoffs) == {"A", "C"} and RESTART_MIN_MS <= cutoffs["A"] < 40.0
    pooled = [stats.observations(a, "ctx") for a in ("A", "B")]
    both = [np.concatenate([p[i] for p in pooled]) for i in range(3)]
    assert cutoffs["C"] == round(restart_cutoff(*both, 1000.0), 3) != cutoffs["A"]
    off = make_policy("adaptive:restarts=false")
    off.allocate(req, stats, rng)
    assert "restart_ms" not in off.last_decision


def test_an_arm_with_few_runs_of_its_own_is_cut_as_the_portfolios_runs_would_be():
    """A cold start's race of arms with a handful of runs each ran to its deadline (vishard10:
    RRT-cla, proven by one win, beside an untried RRT-vis). An arm with fewer than
    RESTART_MIN_AT_RISK samples gets the pooled samples' cutoff; from that many on, its own
    (here: none, its few runs being steady)."""
    from metaplanner.policies.allocation import make_policy
    from metaplanner.policies.base import AllocationRequest
    from metaplanner.policies.restarts import RESTART_MIN_AT_RISK
    from metaplanner.policies.statistics import StatsConfig, TimeToSolutionStats

    rng = np.random.default_rng(6)
    stats = TimeToSolutionStats(StatsConfig(forgetting=1.0, max_samples=1000))
    for x in _heavy(rng, 120):
        stats.record("A", "ctx", float(x), False)
    req = AllocationRequest(cores=2, deadline_ms=1000.0, arms=("A", "B"), context="ctx")

    def b_cutoff() -> float | None:
        policy = make_policy("adaptive")
        policy.allocate(req, stats, rng)
        return policy.last_decision.get("restart_ms", {}).get("B")

    assert b_cutoff() == round(restart_cutoff(*stats.observations("A", "ctx"), 1000.0), 3)
    for _ in range(RESTART_MIN_AT_RISK - 1):  # a few steady runs: still the pooled cutoff
        stats.record("B", "ctx", float(rng.uniform(30.0, 32.0)), False)
    assert b_cutoff() is not None
    for _ in range(40):
        stats.record("B", "ctx", float(rng.uniform(30.0, 32.0)), False)
    assert b_cutoff() is None  # its own runs: all about 31 ms, a restart would cost a run


def test_adaptive_keeps_an_arms_cutoff_until_its_samples_have_moved_on():
    """The cutoff search is a quarter of a decision's cost: a decision reuses the cutoff its
    arm's series gave a few samples ago, and finds it again before it is CUTOFF_REFRESH_SAMPLES
    behind (here: runs of a new kind keep arriving, and the cutoff a fresh search finds
    moves up with them; the kept one follows within the bound)."""
    from metaplanner.policies.adaptive import CUTOFF_REFRESH_SAMPLES
    from metaplanner.policies.allocation import make_policy
    from metaplanner.policies.base import AllocationRequest
    from metaplanner.policies.statistics import StatsConfig, TimeToSolutionStats

    rng = np.random.default_rng(4)
    stats = TimeToSolutionStats(StatsConfig(forgetting=1.0, max_samples=1000))
    for x in _heavy(rng, 200):
        stats.record("A", "ctx", float(x), False)
    req = AllocationRequest(cores=2, deadline_ms=1000.0, arms=("A", "B"), context="ctx")
    policy = make_policy("adaptive")
    step, behind, longest = 8, 0, 0
    for _ in range(30):
        slower = 20 + rng.exponential(5.0, step)  # the fast runs' mode moves up
        for x in np.where(rng.random(step) < 0.85, slower, 300 + rng.exponential(200, step)):
            stats.record("A", "ctx", float(x), False)
        policy.allocate(req, stats, rng)
        fresh = make_policy("adaptive")
        fresh.allocate(req, stats, rng)
        kept, found = (p.last_decision.get("restart_ms") for p in (policy, fresh))
        behind = behind + step if kept != found else 0
        longest = max(longest, behind)
    assert 0 < longest < CUTOFF_REFRESH_SAMPLES[1] + step
