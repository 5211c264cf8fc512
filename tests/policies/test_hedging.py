"""The hedging objective: the expected P(path by the deadline) over posterior draws and
regimes, on synthetic arms; refills; the censoring of void and short-budget jobs."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from metaplanner.policies import (
    AdaptiveConfig,
    AdaptivePolicy,
    AllocationRequest,
    FixedPolicy,
    Job,
    JobOutcome,
    RrtPrmPolicy,
    record_race,
)
from metaplanner.policies.allocation import make_policy
from metaplanner.policies.hedging import outlook, quantile_times, with_fallback
from metaplanner.policies.statistics import StatsConfig, TimeToSolutionStats

T = 100.0


def names(jobs) -> tuple[str, ...]:
    return tuple(sorted(str(j) for j in jobs))


def regime_stats(seed: int = 0) -> TimeToSolutionStats:
    """Two regimes of one scene (the paper's broad and very narrow door): in "broad" arm A
    solves in ~10 ms and B rarely within T; in "narrow" the other way round. 40 single-arm
    runs of each arm per regime, unsolved ones censored at T."""
    rng = np.random.default_rng(seed)
    stats = TimeToSolutionStats(StatsConfig(forgetting=1.0))
    fast, slow = 10.0, 2000.0
    for ctx, medians in (("broad", {"A": fast, "B": slow}), ("narrow", {"A": slow, "B": fast})):
        for _ in range(40):
            for arm, med in medians.items():
                t = med * math.exp(0.8 * rng.standard_normal())
                stats.record(arm, ctx, min(t, T), censored=t > T)
    return stats


def test_unknown_regime_races_both_arms_known_regime_puts_both_cores_on_one():
    stats = regime_stats()
    pol = AdaptivePolicy(AdaptiveConfig(explore_every=0))
    rng = np.random.default_rng(1)
    unknown = AllocationRequest(2, T, ("A", "B"), "door@new", regimes=(("broad", 1), ("narrow", 1)))
    got = Counter(names(pol.allocate(unknown, stats, rng)) for _ in range(20))
    assert got == {("A", "B"): 20}
    p_hedge = pol.last_decision["predicted_p_deadline"]
    assert p_hedge > 0.9  # either regime: one of the two is fast
    for ctx, arm in (("broad", "A"), ("narrow", "B")):
        known = AllocationRequest(2, T, ("A", "B"), ctx)
        got = Counter(names(pol.allocate(known, stats, rng)) for _ in range(20))
        assert got == {(arm, arm): 20}, ctx
    # equation 2 on the pooled evidence sees two equal arms and cannot tell A+A from A+B;
    # the expectation over the regimes can: A+A fails in every narrow query
    look = outlook(stats, ["A", "B"], unknown.estimation_contexts(), T, 24, None)
    (p_aa, p_ab), _ = look.score(np.asarray([[2, 0], [1, 1]]))
    assert p_ab > p_aa + 0.4


def test_uncertain_evidence_is_worth_hedging_and_sharp_evidence_is_not():
    """Two arms with the same point estimate S(T) = 0.5: on 4 runs each, two instances of one
    arm fail together in the draws where it is bad (E[S^2] > E[S]^2), so one of each has the
    higher expected P; on 400 runs each, the difference vanishes."""
    rng = np.random.default_rng(2)
    for n, margin in ((2, 0.01), (200, 0.0)):
        stats = TimeToSolutionStats(StatsConfig(forgetting=1.0))
        for _ in range(n):
            for arm in ("A", "B"):
                stats.record(arm, "c", 20.0, censored=False)
                stats.record(arm, "c", T, censored=True)
        look = outlook(stats, ["A", "B"], (("c", 1.0),), T, 400, rng)
        (p_aa, p_ab), _ = look.score(np.asarray([[2, 0], [1, 1]]))
        assert p_ab - p_aa > margin if margin else abs(p_ab - p_aa) < 0.01
    assert 0.6 < p_aa < 0.9


def test_cold_start_hedges_across_different_arms():
    for seed in range(10):
        pol = AdaptivePolicy()
        req = AllocationRequest(2, T, ("A", "B", "C"), "c", "PRM-vis", roadmap_ready=False)
        jobs = pol.allocate(req, TimeToSolutionStats(), np.random.default_rng(seed))
        solves = [j.arm for j in jobs if j.kind == "solve"]
        assert len(set(solves)) == len(solves) >= 1
        assert pol.last_decision["predicted_p_deadline"] == pytest.approx(1.0)


def test_greedy_matches_exact_search_on_many_cores():
    stats = regime_stats(3)
    rng = np.random.default_rng(4)
    req = AllocationRequest(6, T, ("A", "B"), "x", regimes=(("broad", 2), ("narrow", 1)))
    exact = AdaptivePolicy(AdaptiveConfig(explore_every=0, thompson=False))
    greedy = AdaptivePolicy(AdaptiveConfig(explore_every=0, thompson=False, max_enumerated=1))
    assert names(exact.allocate(req, stats, rng)) == names(greedy.allocate(req, stats, rng))
    assert exact.last_decision["predicted_p_deadline"] == pytest.approx(
        greedy.last_decision["predicted_p_deadline"]
    )
    assert Counter(names(exact.allocate(req, stats, rng)))["A"] >= 3  # broad is likelier


def missing_map_races(pol, seed: int = 7) -> tuple[AllocationRequest, TimeToSolutionStats]:
    """60 races of solve arm B (median 8 ms, a heavy tail) beside a ready map's query that
    answers 2 in 10 within about 1 ms and misses the rest after about 1.5 ms."""
    rng = np.random.default_rng(seed)
    stats = TimeToSolutionStats()
    req = AllocationRequest(2, T, ("B",), "c", "PRM-vis", True)
    query = Job("roadmap_query", "PRM-vis")
    for i in range(60):
        solve = JobOutcome(Job("solve", "B"), float(rng.lognormal(math.log(8.0), 0.8)), "solved")
        if i % 10 < 2:
            outcomes = [JobOutcome(query, float(rng.lognormal(0.0, 0.3)), "solved")]
        else:
            miss = float(rng.lognormal(math.log(1.5), 0.2))
            outcomes = [solve, JobOutcome(query, miss, "failed")]
        record_race(stats, req, outcomes)
        pol.observe(req, outcomes)
    return req, stats


def test_a_query_that_misses_fast_is_scored_with_the_solve_its_core_gets_next():
    """Scored as holding its core to the deadline, a map that misses 8 queries in 10 loses
    the core to a second run of B; its misses end in 1.5 ms and the refill starts B there
    (race step 7), so with the fallback the query is raced beside B, for a shorter race."""

    def allocations(spec: str) -> tuple[Counter, float]:
        pol = make_policy(spec)  # through the --policy name a user gives
        req, stats = missing_map_races(pol)
        rng = np.random.default_rng(3)
        got = Counter(names(pol.allocate(req, stats, rng)) for _ in range(40))
        return got, float(pol.last_decision["expected_ms"])

    fallback, t_fallback = allocations("adaptive:explore_every=0")
    held, t_held = allocations("adaptive:explore_every=0,query_fallback=false")
    assert fallback == {("B", "roadmap_query(PRM-vis)"): 40}
    assert held == {("B", "B"): 40}
    assert t_fallback < t_held


def test_the_fallback_changes_a_query_curve_only_after_its_misses_end():
    pol = make_policy("adaptive")
    _, stats = missing_map_races(pol)
    look = outlook(stats, ["B", "PRM-vis/query"], [("c", 1.0)], T, 16, np.random.default_rng(1))
    after = with_fallback(look, 1, [0], 1.5)
    s, s2 = np.exp(look.log_s[:, 1]), np.exp(after.log_s[:, 1])
    early = look.grid < 1.5
    np.testing.assert_allclose(s2[:, early], s[:, early])
    assert (s2 <= s + 1e-12).all() and (s2 >= 0).all()
    assert (s2[:, -1] < 0.5 * s[:, -1]).all()  # the misses mostly solve by the deadline too
    np.testing.assert_array_equal(after.log_s[:, 0], look.log_s[:, 0])  # B as it was
    assert with_fallback(look, 1, [0], math.inf) is look


def test_refill_gives_the_core_the_next_best_job():
    stats = regime_stats()
    pol = AdaptivePolicy(AdaptiveConfig(explore_every=0))
    rng = np.random.default_rng(5)
    req = AllocationRequest(2, T, ("A", "B"), "door@new", regimes=(("broad", 1), ("narrow", 1)))
    # B still runs, an A failed at once: the core gets A again (a new seed), the hedge
    assert pol.refill(req, [Job("solve", "B")], Job("solve", "A"), stats, rng) == Job("solve", "A")
    # a roadmap query that failed is not offered again; the core gets an arm
    ready = AllocationRequest(2, T, ("A",), "broad", "PRM-vis", roadmap_ready=True)
    stats.record("PRM-vis/query", "broad", 1.0, censored=False)
    query = Job("roadmap_query", "PRM-vis")
    assert pol.refill(ready, [Job("solve", "A")], query, stats, rng) == Job("solve", "A")
    # the baselines: the same arm again; rrt+prm's RRT arm after its roadmap query
    assert FixedPolicy(["B"]).refill(req, [], Job("solve", "B"), stats, rng) == Job("solve", "B")
    rp = RrtPrmPolicy("A")
    assert rp.refill(ready, [Job("solve", "A")], query, stats, rng) == Job("solve", "A")


def _one_fast(fast: str, slow: str, seed: int = 0) -> TimeToSolutionStats:
    """Context "c": arm `fast` solves in ~10 ms, `slow` rarely within T (40 runs each)."""
    rng = np.random.default_rng(seed)
    stats = TimeToSolutionStats(StatsConfig(forgetting=1.0))
    for _ in range(40):
        for arm, med in ((fast, 10.0), (slow, 2000.0)):
            t = med * math.exp(0.8 * rng.standard_normal())
            stats.record(arm, "c", min(t, T), censored=t > T)
    return stats


def test_a_refill_ranks_on_its_decisions_outlook_cut_at_the_time_left():
    """The races' thread refills a freed core while the race is open: it ranks the options on
    the outlook its request's latest decision drew (no posterior draws of its own), cut at the
    time the race has left. Statistics that changed since are not read until the next
    decision; a request no decision has drawn for is refilled from the statistics."""
    a_fast, b_fast = _one_fast("A", "B"), _one_fast("B", "A")
    req = AllocationRequest(2, T, ("A", "B"), "c")
    later = req.with_deadline(60.0)
    rng = np.random.default_rng(2)
    pol = AdaptivePolicy(AdaptiveConfig(explore_every=0))
    assert names(pol.allocate(req, a_fast, rng)) == ("A", "A")
    ended, running = Job("solve", "A"), [Job("solve", "A")]
    assert pol.refill(later, running, ended, b_fast, rng) == Job("solve", "A")  # the decision's
    fresh = AdaptivePolicy(AdaptiveConfig(explore_every=0))
    assert fresh.refill(later, running, ended, b_fast, rng) == Job("solve", "B")
    assert names(pol.allocate(req, b_fast, rng)) == ("B", "B")  # the next decision follows
    assert pol.refill(later, running, ended, b_fast, rng) == Job("solve", "B")


def test_an_outlook_cut_at_a_time_keeps_its_curves_up_to_it():
    look = outlook(_one_fast("A", "B"), ["A", "B"], [("c", 1.0)], T, 8, np.random.default_rng(3))
    assert look.until(T) is look and look.until(2 * T) is look
    for t in (0.5, 7.0, float(look.grid[40])):
        cut = look.until(t)
        inside = look.grid < t
        assert cut.grid[-1] == pytest.approx(t) and cut.grid.size == inside.sum() + 1
        np.testing.assert_array_equal(cut.grid[:-1], look.grid[inside])
        np.testing.assert_array_equal(cut.log_s[:, :, :-1], look.log_s[:, :, inside])
        # the new last point lies between its neighbours on the full grid
        g = int(inside.sum())
        lo = np.minimum(look.log_s[:, :, g - 1], look.log_s[:, :, g])
        hi = np.maximum(look.log_s[:, :, g - 1], look.log_s[:, :, g])
        assert (lo - 1e-12 <= cut.log_s[:, :, -1]).all() and (
            cut.log_s[:, :, -1] <= hi + 1e-12
        ).all()
        p_cut = cut.score(np.asarray([[1, 0], [0, 1]]))[0]
        p_full = 1.0 - look.no_path(np.asarray([[1, 0], [0, 1]]))[:, g]
        assert (p_cut <= p_full + 1e-12).all()


def test_void_jobs_give_no_sample_and_short_budgets_censor_at_their_budget():
    stats = TimeToSolutionStats()
    req = AllocationRequest(2, 1000.0, ("A", "B"), "c")
    record_race(
        stats,
        req,
        [
            JobOutcome(Job("solve", "A"), 0.0, "void"),  # cancelled before it started
            JobOutcome(Job("solve", "B"), 30.0, "failed", budget_ms=400.0),  # a later round
            JobOutcome(Job("solve", "B"), 410.0, "timeout", budget_ms=400.0),
        ],
    )
    assert not stats.has_data("A", "c")
    assert [(s.duration_ms, s.censored) for s in stats.samples("B", "c")] == [
        (400.0, True),
        (410.0, True),
    ]
    with pytest.raises(ValueError):
        AllocationRequest(2, T, ("A",), "c", regimes=(("r", 0.0),))


def test_quantile_times_interpolates_between_grid_times_and_caps_at_the_deadline():
    grid = np.array([0.0, 1.0, 2.0, 4.0, 8.0])
    p_none = np.array(
        [
            [1.0, 0.8, 0.4, 0.04, 0.0],  # P(path) 0.6 at 2, 0.96 at 4: 0.95 at 2 + 2 * 35/36
            [1.0, 1.0, 1.0, 1.0, 0.9],  # never reaches 0.95: the deadline
            [0.0, 0.0, 0.0, 0.0, 0.0],  # a path at once
        ]
    )
    got = quantile_times(p_none, grid, 0.95)
    assert got == pytest.approx([2.0 + 2.0 * 0.35 / 0.36, 8.0, 0.0])
    assert quantile_times(p_none, grid, 0.5)[0] == pytest.approx(1.0 + 0.3 / 0.4)


def test_rank_quantile_breaks_ties_on_the_tail_instead_of_the_mean():
    """A solves 9 runs in 10 within 1 ms and the 10th at 500 ms; B always at 20 ms. Both
    pairs find a path by the deadline. A + B has the lower expected time (2.9 against 6.0
    ms: B caps A's slow tenth at 20 ms); A x 2 has the lower p95 (1 ms: both runs slow
    together only once in a hundred). The mean picks the hedge, the p95 two seeds of A."""
    stats = TimeToSolutionStats(StatsConfig(forgetting=1.0))
    for i in range(100):
        stats.record("A", "c", 500.0 if i % 10 == 0 else 1.0, False)
        stats.record("B", "c", 20.0, False)
    req = AllocationRequest(2, 1000.0, ("A", "B"), "c")
    rng = np.random.default_rng(0)

    def pick(**kw) -> tuple[str, ...]:
        pol = AdaptivePolicy(AdaptiveConfig(explore_every=0, thompson=False, **kw))
        return names(pol.allocate(req, stats, rng))

    assert pick(rank_quantile=0.0) == ("A", "B")
    assert pick() == pick(rank_quantile=0.95) == ("A", "A")  # the default
    look = outlook(stats, ("A", "B"), (("c", 1.0),), 1000.0, 1, None)
    mean = look.score(np.array([[2, 0], [1, 1]]))[1]
    tail = quantile_times(look.no_path(np.array([[2, 0], [1, 1]])), look.grid, 0.95)
    assert mean[1] < mean[0] and tail[0] < tail[1]
    with pytest.raises(ValueError, match="rank_quantile"):
        AdaptiveConfig.parse("rank_quantile=1")


def test_the_time_grid_is_a_knob_and_a_coarser_one_decides_as_the_default():
    """grid_points sets the grid the curves are drawn and scored on (96 by default): on the
    broad/narrow regimes 48 points make the same choices, at about the same P."""
    stats = regime_stats()
    req = AllocationRequest(2, T, ("A", "B"), "door@new", regimes=(("broad", 1), ("narrow", 1)))
    got = {}
    for points in (48, 96):
        pol = AdaptivePolicy(AdaptiveConfig(explore_every=0, grid_points=points, draws=24))
        rng = np.random.default_rng(1)
        got[points] = Counter(names(pol.allocate(req, stats, rng)) for _ in range(10))
        (basis,) = pol._bases.values()
        assert basis.look.grid.size == points
        got[points, "p"] = pol.last_decision["predicted_p_deadline"]
    assert got[48] == got[96] == {("A", "B"): 10}
    assert got[48, "p"] == pytest.approx(got[96, "p"], abs=0.05)
    with pytest.raises(ValueError, match="grid_points"):
        AdaptiveConfig.parse("grid_points=4")
