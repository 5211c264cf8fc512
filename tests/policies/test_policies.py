"""Allocation policies on synthetic races, equation 2, the policy parser, the race recording
rules and the PRM tuner."""

from __future__ import annotations

import ast
import dataclasses
import logging
import math
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from metaplanner.policies import (
    POLICY_FORMS,
    AdaptiveConfig,
    AdaptivePolicy,
    AllocationRequest,
    FixedPolicy,
    Job,
    JobOutcome,
    PrmTuner,
    QueryOutcome,
    RoundRobinPolicy,
    RrtPrmPolicy,
    TunerConfig,
    evaluate,
    make_policy,
    or_success_probability,
    record_race,
)
from metaplanner.policies.statistics import StatsConfig, TimeToSolutionStats

Draw = Callable[[np.random.Generator], float]
T = 100.0  # deadline of the synthetic queries [ms]


def lognormal(median: float, sigma: float = 1.0) -> Draw:
    return lambda rng: float(median * math.exp(sigma * rng.standard_normal()))


def p_within(median: float, sigma: float = 1.0, t: float = T) -> float:
    return 0.5 * math.erfc(-math.log(t / median) / (sigma * math.sqrt(2)))


class Race:
    """A synthetic supervisor: runs the policy's jobs with durations drawn from each arm's
    true distribution; the first path within the deadline wins, the others are cancelled at
    the winner's time; with no path by the deadline, every job times out. A roadmap becomes
    ready after `grow_jobs` roadmap_grow jobs."""

    def __init__(self, policy, arms: dict[str, Draw], query: Draw | None = None, grow_jobs=0):
        self.policy = policy
        self.arms = arms
        self.query = query
        self.grow_jobs = grow_jobs
        self.grown = 0
        self.stats = TimeToSolutionStats()
        self.history: list[tuple[Job, ...]] = []

    def run(self, n: int, rng: np.random.Generator, arms: dict[str, Draw] | None = None):
        if arms is not None:
            self.arms = arms
        for _ in range(n):
            req = AllocationRequest(
                cores=2,
                deadline_ms=T,
                arms=tuple(self.arms),
                context="synthetic@0",
                roadmap_arm="PRM-vis" if self.query else None,
                roadmap_ready=self.query is not None and self.grown >= self.grow_jobs,
            )
            jobs = self.policy.allocate(req, self.stats, rng)
            assert len(jobs) == req.cores
            times = []
            for j in jobs:
                if j.kind == "solve":
                    times.append(self.arms[j.arm](rng))
                elif j.kind == "roadmap_query":
                    assert req.roadmap_ready
                    times.append(self.query(rng))
                else:
                    assert not req.roadmap_ready
                    self.grown += 1
                    times.append(math.inf)
            win = int(np.argmin(times))
            t_win = times[win]
            outcomes = []
            for i, (j, t) in enumerate(zip(jobs, times, strict=True)):
                if t_win > T:
                    outcomes.append(JobOutcome(j, T, "timeout"))
                elif i == win:
                    outcomes.append(JobOutcome(j, t, "solved"))
                else:
                    outcomes.append(JobOutcome(j, t_win, "cancelled"))
            record_race(self.stats, req, outcomes)
            self.policy.observe(req, outcomes)
            self.history.append(tuple(jobs))
        return self


def names(jobs) -> tuple[str, ...]:
    return tuple(sorted(str(j) for j in jobs))


GOOD, MID, BAD = 40.0, 90.0, 200.0  # medians: P(within 100 ms) = 0.82, 0.54, 0.24


# -- equation 2 -----------------------------------------------------------------------------


def test_equation_2_matches_a_hand_computed_value():
    stats = TimeToSolutionStats(StatsConfig(forgetting=1.0))
    for d in (10.0, 200.0):  # S_A(100) = 1/2
        stats.record("A", "c", d, False)
    for d in (10.0, 20.0, 30.0, 40.0, 200.0):  # S_B(100) = 1/5
        stats.record("B", "c", d, False)
    curves = {k: stats.curve(k, "c") for k in ("A", "B")}
    a, b = Job("solve", "A"), Job("solve", "B")
    # two instances of A and one of B: 1 - (1/2)^2 (1/5) = 0.95
    ev = evaluate([a, a, b], curves, 100.0)
    assert ev.p_within_deadline == pytest.approx(0.95)
    assert or_success_probability([0.5, 0.5, 0.2]) == pytest.approx(0.95)
    # restricted mean of the race A+B: 10 + 10*.4 + 10*.3 + 10*.2 + 60*.1 = 25 ms
    assert evaluate([a, b], curves, 100.0).expected_ms == pytest.approx(25.0)
    # a roadmap_grow job does not answer the query
    grow = Job("roadmap_grow", "PRM-vis")
    assert evaluate([a, grow], curves, 100.0).p_within_deadline == pytest.approx(0.5)
    with pytest.raises(ValueError):
        or_success_probability([1.5])


def test_greedy_adaptive_maximises_equation_2():
    stats = TimeToSolutionStats(StatsConfig(forgetting=1.0))
    for d in (10.0, 20.0, 200.0, 300.0):  # S(100) = 0.5
        stats.record("A", "c", d, False)
    for d in (10.0, 20.0, 30.0, 200.0):  # S(100) = 0.25
        stats.record("B", "c", d, False)
    for d in (*range(5, 14), 200.0):  # S(100) = 0.1: the best, but one instance at most
        stats.record("PRM-vis/query", "c", float(d), False)
    pol = AdaptivePolicy(AdaptiveConfig(thompson=False, explore_every=0))
    rng = np.random.default_rng(0)
    req = AllocationRequest(3, 100.0, ("A", "B"), "c")
    assert names(pol.allocate(req, stats, rng)) == ("B", "B", "B")
    ready = AllocationRequest(3, 100.0, ("A", "B"), "c", "PRM-vis", roadmap_ready=True)
    # 1 - .25 * .25 * .1 beats 1 - .25**3 and 1 - .5 * .25 * .1
    assert names(pol.allocate(ready, stats, rng)) == ("B", "B", "roadmap_query(PRM-vis)")
    assert pol.last_decision["predicted_p_deadline"] == pytest.approx(1 - 0.25 * 0.25 * 0.1)


# -- adaptive on synthetic races ------------------------------------------------------------


def synthetic_arms(good="A") -> dict[str, Draw]:
    medians = {"A": BAD, "B": MID, "C": BAD} | {good: GOOD}
    if good != "C":
        medians["C"] = BAD
    return {k: lognormal(m) for k, m in sorted(medians.items())}


@pytest.mark.parametrize("every", [25, None])  # None: the default floor (75 races)
def test_adaptive_converges_to_the_best_allocation_and_keeps_exploring(every):
    rng = np.random.default_rng(11)
    cfg = AdaptiveConfig() if every is None else AdaptiveConfig(explore_every=every)
    race = Race(AdaptivePolicy(cfg), synthetic_arms("A")).run(300, rng)
    last = [names(j) for j in race.history[-100:]]
    # exploitation: the best arm in (nearly) every race, on both cores in most
    assert sum("A" in x for x in last) >= 70
    assert Counter(last).most_common(1)[0][0] == ("A", "A")
    assert sum(x == ("A", "A") for x in last) >= 55
    # every arm is still run now and then, never starved longer than the floor (in races,
    # one forced arm per decision: two arms stale at once, the second waits one race more)
    runs = Counter(j.arm for jobs in race.history for j in jobs)
    assert min(runs.values()) >= 4, runs
    for arm in "ABC":
        idx = [i for i, jobs in enumerate(race.history) if any(j.arm == arm for j in jobs)]
        assert max(np.diff([0, *idx, len(race.history) - 1])) <= cfg.explore_every + 2, arm


def test_the_exploration_floor_counts_the_races_a_decision_served():
    """One decision drawn ahead serves several races (race/decisions.py). The floor counts
    the races observed and the jobs they really ran: after 30 races of A alone under one
    decision, B (not run for more than explore_every=25 of them) gets a core of the next."""
    rng = np.random.default_rng(2)
    stats = TimeToSolutionStats()
    for _ in range(40):
        stats.record("A", "c", float(rng.lognormal(math.log(5.0), 0.3)), False)
    stats.record("B", "c", 50.0, False)
    req = AllocationRequest(2, 1000.0, ("A", "B"), "c")
    pol = make_policy("adaptive:explore_every=25,explore_weight=0.01")
    assert names(pol.allocate(req, stats, rng)) == ("A", "A")
    ran_a = [
        JobOutcome(Job("solve", "A"), 5.0, "solved"),
        JobOutcome(Job("solve", "A"), 5.0, "cancelled"),
    ]
    for _ in range(24):
        pol.observe(req, ran_a)
    assert names(pol.allocate(req, stats, rng)) == ("A", "A")
    for _ in range(6):
        pol.observe(req, ran_a)
    assert names(pol.allocate(req, stats, rng)) == ("A", "B")
    assert pol.last_decision["forced_exploration"] == "B"


def test_adaptive_beats_a_fixed_bad_choice_and_round_robin():
    """The adaptive policy's average true P(path within T) over the last queries."""
    truth = {"A": p_within(GOOD), "B": p_within(MID), "C": p_within(BAD)}

    def mean_p(policy, seed):
        race = Race(policy, synthetic_arms("A")).run(250, np.random.default_rng(seed))
        return np.mean(
            [1 - math.prod(1 - truth[j.arm] for j in jobs) for jobs in race.history[-100:]]
        )

    best = 1 - (1 - truth["A"]) ** 2
    adaptive = mean_p(AdaptivePolicy(), 12)
    assert adaptive > best - 0.08  # the price of exploration and forgetting
    assert adaptive > mean_p(RoundRobinPolicy(), 12) + 0.07  # ~0.81
    assert adaptive > mean_p(FixedPolicy(["B"]), 12) + 0.07  # ~0.79


def test_adaptive_follows_a_switch_of_the_best_arm():
    """Three seeds: in about one seed of ten an exploration streak holds "both cores on C"
    to 63-73 of the last 100 races, so the median over seeds is what is asserted. The floor
    sets how soon a switch is found: at 25 races within 3-35 races on five seeds, at the
    default 75 within 13-182 (race-bench's switching streams measured no better at 25)."""
    both_on_c = []
    for seed in (13, 14, 15):
        rng = np.random.default_rng(seed)
        race = Race(AdaptivePolicy(AdaptiveConfig(explore_every=25)), synthetic_arms("A"))
        race.run(200, rng)
        assert sum("A" in names(j) for j in race.history[-50:]) >= 33
        race.run(200, rng, arms=synthetic_arms("C"))
        after = [names(j) for j in race.history[200:]]
        first = next(i for i in range(len(after)) if sum("C" in x for x in after[i : i + 20]) >= 15)
        assert first <= 100, (seed, first)
        both_on_c.append(sum(x == ("C", "C") for x in after[-100:]))
    assert sorted(both_on_c)[1] >= 65, both_on_c


def test_adaptive_tries_every_untried_arm_first():
    """Every query races an untried arm while there is one: two at a cold start, then one
    beside an arm that has solved (all four within three queries on two cores)."""
    for seed in range(5):
        rng = np.random.default_rng(seed)
        stats = TimeToSolutionStats()
        pol = AdaptivePolicy()
        seen: set[str] = set()
        for i in range(3):
            req = AllocationRequest(2, 100.0, ("A", "B", "C", "D"), "c")
            jobs = pol.allocate(req, stats, rng)
            new = {j.arm for j in jobs} - seen
            assert len(new) == (2 if i == 0 else 1), (i, jobs)
            seen |= new
            for j in jobs:
                stats.record(j.arm, "c", 50.0, False)
        assert seen == {"A", "B", "C", "D"}


def test_adaptive_explores_untried_arms_beside_one_that_has_solved():
    """A second query after the first solved: one core keeps the proven arm, the other
    explores (racing two untried arms instead lost a vishard10 query to its deadline)."""
    for seed in range(5):
        rng = np.random.default_rng(seed)
        stats = TimeToSolutionStats()
        stats.record("A", "c", 40.0, False)  # A solved in 40 ms
        pol = AdaptivePolicy()
        req = AllocationRequest(2, 1000.0, ("A", "B", "C", "D"), "c")
        arms = sorted(j.arm for j in pol.allocate(req, stats, rng))
        assert arms[0] == "A" and arms[1] in ("B", "C", "D"), arms
        # the untried arms first: both knobs off (either keeps the proven arm on a core)
        bold = AdaptivePolicy(AdaptiveConfig(cautious_start=False, explore_beside_favourite=False))
        assert "A" not in {j.arm for j in bold.allocate(req, stats, rng)}
        kept = AdaptivePolicy(AdaptiveConfig(cautious_start=False))
        assert "A" in {j.arm for j in kept.allocate(req, stats, rng)}


def test_adaptive_grows_the_roadmap_when_a_core_can_be_spared_then_races_its_query():
    rng = np.random.default_rng(14)
    easy = {"A": lognormal(10.0, 0.4), "B": lognormal(30.0, 0.4)}
    race = Race(AdaptivePolicy(), easy, query=lognormal(5.0, 0.3), grow_jobs=15).run(80, rng)
    kinds = [Counter(j.kind for j in jobs) for jobs in race.history]
    ready_at = next(
        i for i in range(len(kinds)) if sum(k["roadmap_grow"] for k in kinds[: i + 1]) >= 15
    )
    assert ready_at <= 30  # the spare core went to the roadmap most of the time
    assert all(k["roadmap_grow"] == 0 for k in kinds[ready_at + 1 :])
    assert all(k["roadmap_grow"] <= 1 and k["roadmap_query"] <= 1 for k in kinds)
    assert sum(k["roadmap_query"] for k in kinds[-30:]) >= 25  # the fast query is raced


def test_adaptive_keeps_both_cores_solving_when_the_query_needs_them():
    """Arms with P(within T) = 0.5: giving up a core costs 0.25 in P; a roadmap whose
    queries are known to fail is not worth it."""
    stats = TimeToSolutionStats()
    for _ in range(30):
        stats.record("A", "c", 50.0, False)
        stats.record("A", "c", 100.0, True)
        stats.record("PRM-vis/query", "c", 100.0, True)
    pol = AdaptivePolicy(AdaptiveConfig(explore_every=0))
    req = AllocationRequest(2, 100.0, ("A",), "c", "PRM-vis", roadmap_ready=False)
    rng = np.random.default_rng(15)
    allocs = [names(pol.allocate(req, stats, rng)) for _ in range(50)]
    assert sum(a == ("A", "A") for a in allocs) >= 45
    # with an easy arm, the same policy spares the core
    easy = TimeToSolutionStats()
    for _ in range(30):
        easy.record("A", "c", 5.0, False)
    allocs = [names(pol.allocate(req, easy, rng)) for _ in range(20)]
    assert all(a == ("A", "roadmap_grow(PRM-vis)") for a in allocs)


def test_adaptive_grows_the_roadmap_only_when_it_will_be_ready_in_time_to_pay():
    """Every P is 1 with a deadline far beyond the arm's times: the P rule alone would grow
    the map in every race. Time decides: a map that needs 400 ms more of growth (about 40
    races of this arm) is not ready before the scene changes in 8 queries, and the races
    that grew it would all be slower; with 256 queries to serve, it pays."""
    stats = TimeToSolutionStats()
    rng = np.random.default_rng(17)
    for _ in range(30):
        stats.record("A", "c", float(rng.lognormal(math.log(10.0), 0.5)), False)
        stats.record("PRM-vis/query", "c", float(rng.lognormal(math.log(2.0), 0.3)), False)
    pol = AdaptivePolicy(AdaptiveConfig(explore_every=0))

    def grows(remaining: float | None, left: float | None) -> int:
        req = AllocationRequest(
            2, 1000.0, ("A",), "c", "PRM-vis", False,
            roadmap_remaining_ms=remaining, map_queries_left=left,
        )  # fmt: skip
        return sum(
            "roadmap_grow(PRM-vis)" in names(pol.allocate(req, stats, rng)) for _ in range(20)
        )

    assert grows(None, None) == 20  # no outlook: the P rule alone
    assert grows(400.0, 256.0) == 20
    assert grows(400.0, 8.0) == 0
    blind = AdaptivePolicy(AdaptiveConfig(explore_every=0, grow_outlook=False))
    req = AllocationRequest(
        2, 1000.0, ("A",), "c", "PRM-vis", False, roadmap_remaining_ms=400.0, map_queries_left=8.0
    )
    assert "roadmap_grow(PRM-vis)" in names(blind.allocate(req, stats, rng))
    assert grows(0.0, 1.0) == 20  # ready at once: even one query pays
    assert pol.last_decision["roadmap_grow"] is True
    assert pol.last_decision["races_to_ready"] == 0
    with pytest.raises(ValueError, match="map_queries_left"):
        AllocationRequest(2, 10.0, ("A",), "c", "PRM-vis", map_queries_left=float("nan"))


def test_adaptive_explore_weight_sets_how_often_an_aged_arm_is_drawn_as_instant():
    """B has 8 samples aged by 120 newer ones of A: its evidence weighs less than the prior
    atom of one pseudo-sample, so it is drawn as if it solved at once and, left free, races on
    both cores; a lighter atom keeps A, the arm the evidence backs, on a core. With
    explore_beside_favourite (default) the heavy atom explores B beside A instead."""
    rng = np.random.default_rng(3)
    stats = TimeToSolutionStats()
    for _ in range(8):
        stats.record("B", "c", float(rng.lognormal(math.log(12.0), 0.5)), False)
    for _ in range(120):
        stats.record("A", "c", float(rng.lognormal(math.log(10.0), 0.5)), False)
    req = AllocationRequest(2, 1000.0, ("A", "B"), "c")

    def races(weight: float, beside: bool = False, once: bool = True) -> Counter:
        pol = make_policy(
            f"adaptive:explore_every=0,explore_weight={weight},"
            f"explore_beside_favourite={str(beside).lower()},explore_once={str(once).lower()}"
        )
        return Counter(names(pol.allocate(req, stats, rng)) for _ in range(50))

    assert races(1.0)[("B", "B")] >= 10
    assert races(0.05)[("B", "B")] <= 3
    kept = races(1.0, beside=True)
    assert kept[("B", "B")] <= 3  # (the evidence's own draws back B alone now and then)
    assert kept[("A", "B")] >= 25
    alone = races(1.0, beside=True, once=False)  # it reads the evidence without explore_once
    assert alone[("B", "B")] <= 3 and alone[("A", "B")] >= 25
    with pytest.raises(ValueError, match="explore_weight"):
        AdaptiveConfig.parse("explore_weight=0")


def test_adaptive_hazard_tail_keeps_an_arm_that_lost_to_the_incumbent_in_play():
    """B solved once in 5 ms and was censored at 9 and 11 ms beside A (median 15 ms, 60 races
    on both cores). Flat tails read B as never solving after 11 ms: A on both cores every
    time. With the hazard tail B is slower than 11 ms at its own rate, and raced beside A."""
    rng = np.random.default_rng(5)
    stats = TimeToSolutionStats()
    for t, censored in [(5.0, False), (9.0, True), (11.0, True)]:
        stats.record("B", "c", t, censored)
    for _ in range(60):
        a = float(rng.lognormal(math.log(15.0), 0.6))
        stats.record("A", "c", a, False)
        stats.record("A", "c", a * 1.2, True)
    req = AllocationRequest(2, 1000.0, ("A", "B"), "c")

    def with_b(hazard_tail: bool) -> int:  # through the --policy name a user gives
        pol = make_policy(f"adaptive:explore_every=0,hazard_tail={str(hazard_tail).lower()}")
        return sum("B" in names(pol.allocate(req, stats, rng)) for _ in range(50))

    assert with_b(False) <= 5
    assert with_b(True) >= 40


def test_a_map_cut_short_by_a_faster_arm_keeps_its_core_with_the_hazard_tail():
    """The roadmap query answered 4 of its 7 races in 4-8.4 ms; BiRRT-vis (median 7 ms) won
    the other 3 first, the last at 9.1 ms. Flat tails read the map as never answering after
    9.1 ms in one race of four, and race BiRRT-cla (median 14 ms) beside BiRRT-vis instead;
    the hazard tail (the default) keeps the map on a core."""
    rng = np.random.default_rng(3)
    stats = TimeToSolutionStats()
    for i in range(150):
        stats.record("BiRRT-vis", "c", float(rng.lognormal(math.log(7.0), 0.5)), i % 2 == 1)
    for i in range(10):
        stats.record("BiRRT-cla", "c", float(rng.lognormal(math.log(14.0), 0.6)), i % 2 == 1)
    for t, censored in [(9.1, 1), (2.6, 1), (8.4, 0), (6.0, 1), (4.0, 0), (5.9, 0), (4.0, 0)]:
        stats.record("PRM-vis/query", "c", t, bool(censored))
    req = AllocationRequest(2, 1000.0, ("BiRRT-vis", "BiRRT-cla"), "c", "PRM-vis", True)

    def with_map(options: str) -> int:
        pol = make_policy(f"adaptive:explore_every=0{options}")
        return sum(
            "roadmap_query(PRM-vis)" in names(pol.allocate(req, stats, rng)) for _ in range(20)
        )

    assert with_map("") >= 18
    assert with_map(",hazard_tail=false") <= 2


@pytest.mark.parametrize("cores", [1, 2, 3, 4])
def test_adaptive_returns_exactly_cores_jobs(cores):
    rng = np.random.default_rng(16)
    pol = AdaptivePolicy()
    stats = TimeToSolutionStats()
    for ready in (False, True):
        req = AllocationRequest(cores, 100.0, ("A", "B", "C"), "c", "PRM-vis", ready)
        for _ in range(5):
            jobs = pol.allocate(req, stats, rng)
            assert len(jobs) == cores
            assert sum(j.kind == "roadmap_query" for j in jobs) <= (1 if ready else 0)
            for j in jobs:
                stats.record(j.stats_key or "grow", "c", 20.0, False)
    only_map = AllocationRequest(cores, 100.0, (), "c", "PRM-vis", True)
    jobs = pol.allocate(only_map, stats, rng)
    assert len(jobs) == cores and jobs[0].kind == "roadmap_query"


# -- baselines ------------------------------------------------------------------------------


def test_fixed_cycles_its_arms_over_the_cores():
    stats, rng = TimeToSolutionStats(), np.random.default_rng(0)
    pol = FixedPolicy(["RRT-vis", "RRT-cla"])
    req = AllocationRequest(3, 100.0, ("RRT-vis", "RRT-cla", "BiRRT-vis"), "c")
    for _ in range(3):
        assert [j.arm for j in pol.allocate(req, stats, rng)] == ["RRT-vis", "RRT-cla", "RRT-vis"]
    with pytest.raises(ValueError, match="not available"):
        FixedPolicy(["PRM-vis"]).allocate(req, stats, rng)


def test_round_robin_rotates_through_the_arms():
    stats, rng = TimeToSolutionStats(), np.random.default_rng(0)
    pol = RoundRobinPolicy()
    req = AllocationRequest(2, 100.0, ("A", "B", "C"), "c")
    seq = [[j.arm for j in pol.allocate(req, stats, rng)] for _ in range(6)]
    assert seq[:3] == [["A", "B"], ["C", "A"], ["B", "C"]]
    assert Counter(a for s in seq for a in s) == {"A": 4, "B": 4, "C": 4}


def test_rrt_prm_builds_the_roadmap_then_races_its_query():
    stats, rng = TimeToSolutionStats(), np.random.default_rng(0)
    pol = RrtPrmPolicy()
    building = AllocationRequest(2, 100.0, ("RRT-vis", "RRT-cla"), "c", "PRM-vis", False)
    ready = AllocationRequest(2, 100.0, ("RRT-vis", "RRT-cla"), "c", "PRM-vis", True)
    assert pol.allocate(building, stats, rng) == [
        Job("solve", "RRT-vis"),
        Job("roadmap_grow", "PRM-vis"),
    ]
    assert pol.allocate(ready, stats, rng) == [
        Job("solve", "RRT-vis"),
        Job("roadmap_query", "PRM-vis"),
    ]
    four = AllocationRequest(4, 100.0, ("RRT-vis",), "c", "PRM-vis", False)
    assert names(pol.allocate(four, stats, rng)) == ("RRT-vis",) * 3 + ("roadmap_grow(PRM-vis)",)
    no_map = AllocationRequest(2, 100.0, ("RRT-vis",), "c")
    assert names(pol.allocate(no_map, stats, rng)) == ("RRT-vis", "RRT-vis")
    one = AllocationRequest(1, 100.0, ("RRT-vis",), "c", "PRM-vis", False)
    assert names(pol.allocate(one, stats, rng)) == ("RRT-vis",)


def test_rrt_prm_grows_a_map_below_its_target_on_the_core_a_missed_query_freed():
    stats, rng = TimeToSolutionStats(), np.random.default_rng(0)
    pol = RrtPrmPolicy()
    ready = AllocationRequest(2, 100.0, ("RRT-vis",), "c", "PRM-vis", True)
    small = dataclasses.replace(ready, roadmap_wants_growth=True)
    query, rrt = Job("roadmap_query", "PRM-vis"), Job("solve", "RRT-vis")
    assert pol.refill(small, [rrt], query, stats, rng) == Job("roadmap_grow", "PRM-vis")
    assert pol.refill(ready, [rrt], query, stats, rng) == rrt  # at its target: the RRT arm
    assert pol.refill(small, [query], rrt, stats, rng) == rrt  # an RRT run ended: again


def test_make_policy_parses_the_cli_names():
    assert isinstance(make_policy("fixed:RRT-vis"), FixedPolicy)
    assert make_policy(" fixed:RRT-vis, RRT-cla ").arms == ("RRT-vis", "RRT-cla")
    assert make_policy("fixed:RRT-vis,RRT-cla").name == "fixed:RRT-vis,RRT-cla"
    assert isinstance(make_policy("round-robin"), RoundRobinPolicy)
    assert make_policy("rrt+prm").rrt_arm == "RRT-vis"
    assert make_policy("rrt+prm:BiRRT-vis").rrt_arm == "BiRRT-vis"
    ad = make_policy("adaptive:explore_every=10,thompson=false")
    assert isinstance(ad, AdaptivePolicy)
    assert ad.config.explore_every == 10 and ad.config.thompson is False
    assert make_policy("adaptive").config == AdaptiveConfig()
    for bad in ("greedy", "fixed:", "round-robin:x", "rrt+prm:", "", "FIXED:A"):
        with pytest.raises(ValueError) as e:
            make_policy(bad)
        for form in POLICY_FORMS:
            assert form in str(e.value)
    with pytest.raises(ValueError, match="explore_every, p_tolerance"):
        make_policy("adaptive:explore=3")
    with pytest.raises(ValueError, match="cannot read"):
        make_policy("adaptive:explore_every=often")


# -- records --------------------------------------------------------------------------------


def test_record_race_applies_the_censoring_rules():
    stats = TimeToSolutionStats()
    req = AllocationRequest(4, 100.0, ("A", "B", "C"), "c", "PRM-vis", True)
    record_race(
        stats,
        req,
        [
            JobOutcome(Job("solve", "A"), 12.0, "solved"),
            JobOutcome(Job("solve", "B"), 12.0, "cancelled"),
            JobOutcome(Job("roadmap_query", "PRM-vis"), 3.0, "failed"),
            JobOutcome(Job("roadmap_grow", "PRM-vis"), 12.0, "cancelled"),
        ],
    )
    assert [(s.duration_ms, s.censored) for s in stats.samples("A", "c")] == [(12.0, False)]
    assert [(s.duration_ms, s.censored) for s in stats.samples("B", "c")] == [(12.0, True)]
    # a query that failed early would not have solved within the budget
    q = stats.samples("PRM-vis/query", "c")
    assert [(s.duration_ms, s.censored) for s in q] == [(100.0, True)]
    assert not stats.has_data("PRM-vis", "c")  # grow jobs give no sample
    record_race(stats, req, [JobOutcome(Job("solve", "C"), 100.4, "timeout")])
    assert stats.samples("C", "c")[0].censored


def test_requests_and_jobs_validate():
    with pytest.raises(ValueError, match="cores"):
        AllocationRequest(0, 100.0, ("A",), "c")
    with pytest.raises(ValueError, match="deadline"):
        AllocationRequest(2, math.inf, ("A",), "c")
    with pytest.raises(ValueError, match="duplicate"):
        AllocationRequest(2, 100.0, ("A", "A"), "c")
    with pytest.raises(ValueError, match="roadmap_arm"):
        AllocationRequest(2, 100.0, ("A",), "c", None, True)
    with pytest.raises(ValueError, match="kind"):
        Job("build", "A")  # type: ignore[arg-type]
    assert Job("roadmap_grow", "PRM-vis").stats_key is None
    assert Job("roadmap_query", "PRM-vis").stats_key == "PRM-vis/query"


def test_policies_import_nothing_with_io():
    allowed = {"__future__", "collections", "dataclasses", "itertools", "logging", "math"}
    allowed |= {"types", "typing", "numpy", "functools"}
    allowed |= {"numba"}  # compiled loops (kernels.py), no I/O
    root = Path(__file__).resolve().parents[2] / "metaplanner" / "policies"
    for path in sorted(root.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mods = [node.module or ""]
            for m in mods:
                top = m.split(".")[0]
                ours = m == "metaplanner.policies" or m.startswith("metaplanner.policies.")
                assert ours or m in allowed or top in allowed, (path.name, m)


# -- PRM tuner ------------------------------------------------------------------------------

BOUNDS = {"initial_states": (10, 200), "max_conn_numb": (2, 20), "max_conn_dist": (4.0, 50.0)}
START = {"initial_states": 40, "max_conn_numb": 10, "max_conn_dist": 12.0}


def within_bounds(params, bounds=BOUNDS) -> bool:
    return all(bounds[k][0] <= v <= bounds[k][1] for k, v in params.items())


def test_connection_failures_densify_up_to_the_bounds(caplog):
    """The knob that decides a query's connection first (query_conn_numb), initial_states
    (read only when a map is built) last."""
    bounds = BOUNDS | {"query_conn_numb": (5, 100)}
    tuner = PrmTuner(START | {"query_conn_numb": 30}, bounds)
    caplog.set_level(logging.INFO, logger="metaplanner.policies.prm_tuner")
    fail = QueryOutcome(connected=False, query_ms=3.0, vertices=400)
    assert tuner.observe(fail) is None  # one failure is not yet evidence
    change = tuner.observe(fail)
    assert change is not None
    assert change.old["query_conn_numb"] == 30 and change.new["query_conn_numb"] == 45
    assert "failed to connect" in change.reason and "query_conn_numb 30 -> 45" in change.reason
    assert "query_conn_numb 30 -> 45" in caplog.text
    for _ in range(80):
        tuner.observe(fail)
        assert within_bounds(tuner.params, bounds)
    p = tuner.params
    # every densifying parameter reached its upper bound, in the documented order
    assert p == {"query_conn_numb": 100, "initial_states": 200, "max_conn_numb": 20,
                 "max_conn_dist": 50.0}  # fmt: skip
    moved = [
        next(iter(set(c.new) - {k for k in c.new if c.new[k] == c.old[k]})) for c in tuner.history
    ]
    order = ["query_conn_numb", "max_conn_dist", "max_conn_numb", "initial_states"]
    assert sorted(moved, key=order.index) == moved  # each one only once the one before is done
    assert all(c.reason for c in tuner.history)
    assert "at its upper bound" in caplog.text
    assert isinstance(tuner.params["initial_states"], int)
    assert isinstance(tuner.params["max_conn_dist"], float)


def test_a_small_map_that_fails_to_connect_gets_a_larger_target_size():
    """query_conn_numb at the map's size finds no more vertices to attach to: the next
    densify raises the map's target size from the map's size, and the one after from there."""
    bounds = BOUNDS | {"query_conn_numb": (5, 500), "target_vertices": (10, 3000)}
    tuner = PrmTuner(START | {"query_conn_numb": 30, "target_vertices": 10}, bounds)
    fail = QueryOutcome(False, 1.0, 30)  # a 30-vertex map: every vertex is already tried
    tuner.observe(fail)
    change = tuner.observe(fail)
    assert change is not None and change.new["target_vertices"] == 45
    assert change.new["query_conn_numb"] == 30
    tuner.observe(fail)  # the map has not grown yet: the target grows from itself
    change = tuner.observe(fail)
    assert change is not None and change.new["target_vertices"] == 68
    # on a map grown past query_conn_numb, the attachments widen first again
    tuner.observe(QueryOutcome(False, 1.0, 60))
    change = tuner.observe(QueryOutcome(False, 1.0, 60))
    assert change is not None and change.new["query_conn_numb"] == 45
    assert change.new["target_vertices"] == 68
    # a map in two pieces: growing it (to join them) comes before trying more vertices
    split = QueryOutcome(False, 1.0, 60, components=2)
    tuner.observe(split)
    change = tuner.observe(split)
    assert change is not None and change.new["target_vertices"] == 102
    assert change.new["max_conn_numb"] == 12  # new vertices try more links
    assert change.new["query_conn_numb"] == 45
    # still in pieces: the next densify lengthens the links (what joins the pieces is not
    # known: a map whose edges are too short to join them gains nothing from more of them)
    tuner.observe(split)
    change = tuner.observe(split)
    assert change is not None and change.new["max_conn_dist"] > change.old["max_conn_dist"]
    assert change.new["target_vertices"] == 102 and change.new["max_conn_numb"] == 12
    tuner.observe(split)
    change = tuner.observe(split)
    assert change is not None and change.new["query_conn_numb"] > 45


def test_a_start_or_goal_out_of_reach_lengthens_the_links_first():
    """Misses with no vertex within max_conn_dist of start or goal: more vertices tried or
    kept cannot attach them, so the distance widens first."""
    bounds = BOUNDS | {"query_conn_numb": (5, 500), "target_vertices": (10, 3000)}
    tuner = PrmTuner(START | {"query_conn_numb": 10, "target_vertices": 10}, bounds)
    far = QueryOutcome(False, 1.0, 60, out_of_reach=True)
    tuner.observe(far)
    change = tuner.observe(far)
    assert change is not None and change.new["max_conn_dist"] > change.old["max_conn_dist"]
    assert change.new["query_conn_numb"] == 10 and change.new["target_vertices"] == 10
    # the same misses in reach (attached, but to pieces that share none): attempts widen
    tuner.observe(QueryOutcome(False, 1.0, 60))
    change = tuner.observe(QueryOutcome(False, 1.0, 60))
    assert change is not None and change.new["query_conn_numb"] == 15


def test_slow_queries_on_a_big_map_thin_it_and_only_then():
    cfg = TunerConfig(slow_query_ms=50.0, large_map_vertices=300)
    bounds = BOUNDS | {"initial_states": (10, 1000)}
    tuner = PrmTuner({"initial_states": 400, "max_conn_numb": 10}, bounds, cfg)
    fast_big = QueryOutcome(True, 10.0, 900)
    slow_small = QueryOutcome(True, 80.0, 100)
    for _ in range(20):
        assert tuner.observe(fast_big) is None
        assert tuner.observe(slow_small) is None
    slow_big = QueryOutcome(True, 80.0, 900)
    changes = [c for c in (tuner.observe(slow_big) for _ in range(8)) if c]
    assert changes
    c = changes[0]
    assert c.new["initial_states"] < c.old["initial_states"]
    assert c.new["max_conn_numb"] == c.old["max_conn_numb"] - 1
    assert "took over 50 ms" in c.reason and "900 vertices" in c.reason
    for _ in range(200):
        tuner.observe(slow_big)
        assert within_bounds(tuner.params, bounds)
    assert tuner.params == {"initial_states": 10, "max_conn_numb": 2}


def test_thinning_never_returns_to_a_density_that_failed():
    bounds = BOUNDS | {"query_conn_numb": (5, 100)}
    tuner = PrmTuner(
        {"query_conn_numb": 30, "initial_states": 40}, bounds, TunerConfig(large_map_vertices=1)
    )
    fail = QueryOutcome(False, 1.0, 40)
    tuner.observe(fail)
    assert tuner.observe(fail) is not None  # query_conn_numb 30 -> 45
    for _ in range(100):
        tuner.observe(QueryOutcome(True, 500.0, 60))
    assert tuner.params["query_conn_numb"] == 31  # above the value that failed
    assert tuner.params["initial_states"] == 10  # never failed: down to its bound
    tuner.reset()  # e.g. a new scene: the floor is forgotten
    for _ in range(100):
        tuner.observe(QueryOutcome(True, 500.0, 60))
    assert tuner.params["query_conn_numb"] == 5


def test_tuner_validates_its_inputs():
    valid = "valid: query_conn_numb, target_vertices, max_conn_dist, max_conn_numb, initial_states"
    with pytest.raises(ValueError, match=valid):
        PrmTuner({"clean_map_rate": 3}, {"clean_map_rate": (0, 9)})
    with pytest.raises(ValueError, match="no bounds"):
        PrmTuner({"initial_states": 40}, {})
    with pytest.raises(ValueError, match="outside"):
        PrmTuner({"initial_states": 5}, BOUNDS)
    tuner = PrmTuner({"max_conn_dist": 12.0}, BOUNDS)
    tuner.observe(QueryOutcome(False, 1.0, 5))
    change = tuner.observe(QueryOutcome(False, 1.0, 5))
    assert change is not None and change.new["max_conn_dist"] == pytest.approx(18.0)
    assert change.as_dict()["old"] == {"max_conn_dist": 12.0}
