"""Query-aware statistics: samples recorded in every context of a query, estimates shrunk
from the narrowest context toward the pooled one, bounded contexts, and the adaptive policy
that tells two kinds of queries apart (or, told not to, hedges across them)."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from metaplanner.policies import (
    AdaptiveConfig,
    AdaptivePolicy,
    AllocationRequest,
    Job,
    JobOutcome,
    record_race,
)
from metaplanner.policies.base import CONTEXT_PRIOR_SAMPLES
from metaplanner.policies.statistics import StatsConfig, TimeToSolutionStats

T = 100.0
POOLED = "door"


def request(kind: str, cores: int = 2) -> AllocationRequest:
    return AllocationRequest(cores, T, ("A", "B"), f"door/{kind}", fallbacks=(POOLED,))


def two_kinds(seed: int = 0, runs: int = 40) -> TimeToSolutionStats:
    """Queries of two kinds on one scene: in "direct" arm A solves in ~10 ms and B rarely
    within T, in "blocked" the other way round; each arm run alone (to a path or T), recorded
    through record_race into the kind's context and the pooled one."""
    rng = np.random.default_rng(seed)
    stats = TimeToSolutionStats(StatsConfig(forgetting=1.0))
    for kind, medians in (
        ("direct", {"A": 10.0, "B": 2000.0}),
        ("blocked", {"A": 2000.0, "B": 10.0}),
    ):
        req = request(kind)
        for _ in range(runs):
            outs = []
            for arm, med in medians.items():
                t = med * math.exp(0.8 * rng.standard_normal())
                status = "timeout" if t > T else "solved"
                outs.append(JobOutcome(Job("solve", arm), min(t, T), status))
            record_race(stats, req, outs)
    return stats


def names(jobs) -> tuple[str, ...]:
    return tuple(sorted(str(j) for j in jobs))


def test_every_sample_goes_into_the_context_and_each_fallback():
    stats = TimeToSolutionStats()
    req = AllocationRequest(2, T, ("A",), "s@c/blocked", fallbacks=("s@c", "s"))
    record_race(stats, req, [JobOutcome(Job("solve", "A"), 12.0, "solved")])
    for ctx in ("s@c/blocked", "s@c", "s"):
        assert stats.samples("A", ctx)[0].duration_ms == 12.0
    # contexts given explicitly (a configuration the request left out for lack of data)
    record_race(stats, req, [JobOutcome(Job("solve", "A"), 7.0, "cancelled")], ["x", "s"])
    assert [s.duration_ms for s in stats.samples("A", "s")] == [12.0, 7.0]
    assert stats.samples("A", "x")[0].censored
    assert len(stats.samples("A", "s@c")) == 1


def test_estimates_shrink_from_the_narrow_context_toward_the_pooled_one():
    stats = TimeToSolutionStats(StatsConfig(forgetting=1.0))
    req = AllocationRequest(2, T, ("A",), "s/blocked", fallbacks=("s",))
    assert req.estimation_contexts(stats) == (("s", 1.0),)  # no evidence of its own yet
    other = AllocationRequest(2, T, ("A",), "s/direct", fallbacks=("s",))
    for _ in range(8):
        record_race(stats, other, [JobOutcome(Job("solve", "A"), 3.0, "solved")])
    assert req.estimation_contexts(stats) == (("s", 1.0),)  # the other kind's is not its own
    for n in (1, 4, 16):
        while stats.context_samples("s/blocked") < n:
            record_race(stats, req, [JobOutcome(Job("solve", "A"), 50.0, "solved")])
        (narrow, w), (pooled, rest) = req.estimation_contexts(stats)
        assert (narrow, pooled) == ("s/blocked", "s")
        assert w == pytest.approx(n / (n + CONTEXT_PRIOR_SAMPLES)) and w + rest == pytest.approx(1)
    assert req.estimation_contexts(stats, pooled=True) == (("s", 1.0),)
    with pytest.raises(ValueError, match="distinct"):
        AllocationRequest(2, T, ("A",), "s", fallbacks=("s",))


def test_contexts_are_bounded_and_the_pooled_one_is_never_forgotten():
    stats = TimeToSolutionStats(StatsConfig(max_contexts=4))
    for k in range(50):  # a scene that never repeats a configuration
        req = AllocationRequest(1, T, ("A",), f"s@{k}", fallbacks=("s",))
        record_race(stats, req, [JobOutcome(Job("solve", "A"), 5.0, "solved")])
    assert len(stats.contexts()) == 4 and "s" in stats.contexts()
    assert len(stats.samples("A", "s")) == 50
    assert not stats.has_data("A", "s@0") and stats.has_data("A", "s@49")
    assert len(stats.keys()) == 4


def true_p(stats: TimeToSolutionStats, kind: str, jobs) -> float:
    """P(path by T) of the jobs on a query of `kind`, from that kind's own curves."""
    return 1.0 - math.prod(stats.survival(j.arm, f"door/{kind}", T) for j in jobs)


def test_told_the_kind_it_puts_both_cores_on_that_kinds_arm_blind_to_it_it_guesses():
    stats = two_kinds()
    rng = np.random.default_rng(1)
    aware = AdaptivePolicy(AdaptiveConfig(explore_every=0, query_aware=True))
    blind = AdaptivePolicy(AdaptiveConfig(explore_every=0))  # the default: pooled
    for kind, arm in (("direct", "A"), ("blocked", "B")):
        chosen = [aware.allocate(request(kind), stats, rng) for _ in range(20)]
        # (the pooled context keeps 8/88 of the estimate: now and then a draw hedges)
        assert Counter(names(j) for j in chosen)[(arm, arm)] >= 17, kind
        assert aware.last_decision["predicted_p_deadline"] > 0.95
        assert aware.last_decision["contexts"][f"door/{kind}"] > 0.85
        p_aware = np.mean([true_p(stats, kind, j) for j in chosen])
        # the pooled curves are one mixture per arm: A+A, B+B and A+B all look alike
        # (S = 0.5 each, equation 2 is log-linear), so it picks among them at random
        guesses = [blind.allocate(request(kind), stats, rng) for _ in range(40)]
        assert len(Counter(names(j) for j in guesses)) >= 2, kind
        assert blind.last_decision["contexts"] == {POOLED: 1.0}
        assert blind.last_decision["predicted_p_deadline"] < 0.85
        p_blind = np.mean([true_p(stats, kind, j) for j in guesses])
        assert p_aware > 0.95 and p_blind < p_aware - 0.15, (kind, p_aware, p_blind)


def test_an_arm_new_to_the_narrow_context_is_judged_by_the_broader_evidence():
    """A new scene configuration: A has a few fast runs there, B none; everywhere else B has
    only timed out. B is drawn from the broader context (bad), not from the optimistic prior
    (instant), so the cores are not spent re-exploring it in every new configuration."""
    stats = TimeToSolutionStats(StatsConfig(forgetting=1.0))
    pooled = request("blocked")
    for _ in range(30):
        record_race(
            stats,
            pooled,
            [
                JobOutcome(Job("solve", "A"), 10.0, "solved"),
                JobOutcome(Job("solve", "B"), T, "timeout"),
            ],
        )
    fresh = AllocationRequest(
        2, T, ("A", "B"), "door@new/blocked", fallbacks=("door/blocked", POOLED)
    )
    for _ in range(4):
        record_race(stats, fresh, [JobOutcome(Job("solve", "A"), 12.0, "solved")])
    assert not stats.has_data("B", "door@new/blocked")
    pol = AdaptivePolicy(AdaptiveConfig(explore_every=0, query_aware=True))
    rng = np.random.default_rng(3)
    got = Counter(names(pol.allocate(fresh, stats, rng)) for _ in range(20))
    assert got[("A", "A")] >= 18, got
