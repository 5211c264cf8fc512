"""The censored time-to-solution estimator: weighted Kaplan-Meier against known
distributions, race-style censoring (and the bias of dropping cancelled runs), forgetting,
the posterior draw, the prior, memory bounds and the snapshot."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from metaplanner.policies.statistics import (
    StatsConfig,
    StatsState,
    SurvivalCurve,
    TimeToSolutionStats,
    kaplan_meier,
    restricted_mean_of_product,
)

NO_FORGETTING = StatsConfig(forgetting=1.0, max_samples=100_000)


def fill(stats: TimeToSolutionStats, durations, censored, arm="X", ctx="c") -> None:
    for d, c in zip(durations, censored, strict=True):
        stats.record(arm, ctx, float(d), bool(c))


def race_censored(rng, own: np.ndarray, rival: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What a two-arm race records for arm X: its own time when it wins, else censored at
    the winner's (the rival's) time."""
    t = np.minimum(own, rival)
    return t, rival < own


# -- Kaplan-Meier itself ----------------------------------------------------------------------


def test_km_matches_a_hand_computed_example():
    # times 1 2 2+ 3 4+ 5 (+ = censored): at-risk 6, 5, (censored at 2), 3, (4+), 1
    curve = kaplan_meier(
        np.array([1, 2, 2, 3, 4, 5.0]), np.array([False, False, True, False, True, False])
    )
    s1 = 5 / 6
    s2 = s1 * (1 - 1 / 5)
    s3 = s2 * (1 - 1 / 3)
    assert curve.times.tolist() == [1.0, 2.0, 3.0, 5.0]
    assert curve.values == pytest.approx([s1, s2, s3, 0.0])
    assert curve.at(0.5) == 1.0
    assert curve.at(2.0) == pytest.approx(s2)  # right-continuous
    assert curve.at(4.9) == pytest.approx(s3)
    assert curve.quantile(0.5) == 3.0  # first t with S <= 0.5 (s3 = 4/9)


def test_km_weights_are_fractional_counts():
    # weight 2 on a sample == that sample twice
    a = kaplan_meier(np.array([1, 2, 3.0]), np.array([False, True, False]), np.array([2, 1, 1.0]))
    b = kaplan_meier(np.array([1, 1, 2, 3.0]), np.array([False, False, True, False]))
    assert a.times.tolist() == b.times.tolist()
    assert a.values == pytest.approx(b.values)


def test_restricted_mean_is_the_integral_of_the_survival_product():
    a = SurvivalCurve(np.array([10.0, 200.0]), np.array([0.5, 0.0]))
    b = SurvivalCurve(np.array([10.0, 20.0, 30.0, 40.0]), np.array([0.8, 0.6, 0.4, 0.2]))
    # product: 1 on [0,10), .4 on [10,20), .3, .2, then .1 up to 100
    assert restricted_mean_of_product([a, b], 100.0) == pytest.approx(10 + 4 + 3 + 2 + 6)
    assert a.restricted_mean(100.0) == pytest.approx(10 + 0.5 * 90)


@pytest.mark.parametrize(
    ("name", "draw", "median", "sf"),
    [
        (
            "exponential",
            lambda rng, n: rng.exponential(50.0, n),
            50.0 * math.log(2),
            lambda t: math.exp(-t / 50.0),
        ),
        (
            "lognormal",
            lambda rng, n: 30.0 * np.exp(0.8 * rng.standard_normal(n)),
            30.0,
            lambda t: 0.5 * math.erfc(math.log(t / 30.0) / (0.8 * math.sqrt(2))),
        ),
    ],
)
def test_km_without_censoring_recovers_the_distribution(name, draw, median, sf):
    rng = np.random.default_rng(1)
    stats = TimeToSolutionStats(NO_FORGETTING)
    d = draw(rng, 3000)
    fill(stats, d, np.zeros(d.size, bool))
    assert stats.quantile("X", "c", 0.5) == pytest.approx(median, rel=0.06), name
    for t in (0.5 * median, median, 2 * median, 4 * median):
        assert stats.survival("X", "c", t) == pytest.approx(sf(t), abs=0.025), (name, t)
    assert stats.counts("X", "c") == (3000, 0)


def test_km_with_race_censoring_is_close_and_dropping_cancelled_runs_is_biased():
    """X (lognormal, median 40 ms) races a rival (exponential, mean 60 ms): X's sample is
    censored at the rival's time whenever the rival wins. KM on those samples recovers X's
    median; the naive estimate from X's wins alone is far too optimistic."""
    rng = np.random.default_rng(2)
    n = 4000
    own = 40.0 * np.exp(0.9 * rng.standard_normal(n))
    rival = rng.exponential(60.0, n)
    t, cens = race_censored(rng, own, rival)
    assert 0.25 < cens.mean() < 0.6  # a real amount of censoring
    stats = TimeToSolutionStats(NO_FORGETTING)
    fill(stats, t, cens)
    km_median = stats.quantile("X", "c", 0.5)
    assert km_median == pytest.approx(40.0, rel=0.08)
    true_sf = lambda x: 0.5 * math.erfc(math.log(x / 40.0) / (0.9 * math.sqrt(2)))  # noqa: E731
    for x in (20.0, 40.0, 80.0):
        assert stats.survival("X", "c", x) == pytest.approx(true_sf(x), abs=0.03)

    naive = kaplan_meier(t[~cens], np.zeros((~cens).sum(), bool))
    naive_median = naive.quantile(0.5)
    assert naive_median < 0.75 * 40.0, naive_median  # clearly biased low
    assert abs(km_median - 40.0) < 0.25 * abs(naive_median - 40.0)


def test_km_with_timeouts_and_random_censoring_on_exponential():
    rng = np.random.default_rng(3)
    n = 4000
    own = rng.exponential(100.0, n)
    cens_at = np.minimum(rng.exponential(150.0, n), 250.0)  # random cancels, 250 ms budget
    t = np.minimum(own, cens_at)
    stats = TimeToSolutionStats(NO_FORGETTING)
    fill(stats, t, cens_at < own)
    assert stats.quantile("X", "c", 0.5) == pytest.approx(100.0 * math.log(2), rel=0.08)
    assert stats.survival("X", "c", 200.0) == pytest.approx(math.exp(-2.0), abs=0.03)
    # beyond the budget nothing is known: the quantile that needs it is inf
    assert stats.quantile("X", "c", 0.99) == math.inf


def test_all_censored_means_no_estimate_of_solving():
    stats = TimeToSolutionStats()
    fill(stats, [5.0, 8.0, 12.0], [True, True, True])
    assert stats.survival("X", "c", 1000.0) == 1.0
    assert stats.quantile("X", "c", 0.5) == math.inf
    assert stats.counts("X", "c") == (0, 3)


# -- forgetting ----------------------------------------------------------------------------


@pytest.mark.parametrize("scope", ["arm", "context"])
def test_forgetting_follows_a_switch_from_fast_to_slow(scope):
    rng = np.random.default_rng(4)
    cfg = StatsConfig(forgetting=0.97, scope=scope)
    stats = TimeToSolutionStats(cfg)
    still = TimeToSolutionStats(StatsConfig(forgetting=1.0, max_samples=10_000))
    fast = rng.exponential(10.0, 400)
    slow = rng.exponential(100.0, 400)
    for d in fast:
        stats.record("X", "c", d, False)
        still.record("X", "c", d, False)
    assert stats.quantile("X", "c", 0.5) == pytest.approx(10 * math.log(2), rel=0.35)
    true_slow = 100.0 * math.log(2)
    followed_at = None
    medians = []
    for i, d in enumerate(slow):
        stats.record("X", "c", d, False)
        still.record("X", "c", d, False)
        medians.append(stats.quantile("X", "c", 0.5))
        if followed_at is None and abs(medians[-1] / true_slow - 1) < 0.3:
            followed_at = i + 1
    # within a bounded number of samples (a few half-lives; the half-life here is ~23)
    assert followed_at is not None and followed_at <= 100, followed_at
    # and it stays there (averaged over the noise of ~33 effective samples)
    assert np.mean(medians[200:]) == pytest.approx(true_slow, rel=0.25)
    # without forgetting the estimate is stuck between the two
    assert still.quantile("X", "c", 0.5) < 0.6 * true_slow


def test_context_scope_ages_an_arm_that_is_not_run():
    stats = TimeToSolutionStats(StatsConfig(forgetting=0.9, scope="context"))
    per_arm = TimeToSolutionStats(StatsConfig(forgetting=0.9, scope="arm"))
    for s in (stats, per_arm):
        for d in (10.0, 20.0, 30.0):
            s.record("idle", "c", d, False)
    before = stats.curve("idle", "c")
    n_before = stats.effective_samples("idle", "c")
    for _ in range(30):
        stats.record("busy", "c", 5.0, False)
        per_arm.record("busy", "c", 5.0, False)
        stats.record("busy", "other", 5.0, False)  # another context does not age it more
    assert stats.effective_samples("idle", "c") == pytest.approx(n_before * 0.9**30)
    assert per_arm.effective_samples("idle", "c") == pytest.approx(1 + 0.9 + 0.81)
    # the point estimate is unchanged (KM ignores a common weight factor)
    after = stats.curve("idle", "c")
    assert after.times.tolist() == before.times.tolist()
    assert after.values == pytest.approx(before.values)


def test_estimates_read_between_recordings_follow_every_new_sample():
    """The per-series arrays are built once per recording: reads between recordings (a
    decision reads every series many times) see each new sample, the dropped oldest one
    included, and the cheap context check agrees with the weighted one."""
    stats = TimeToSolutionStats(StatsConfig(forgetting=0.9, max_samples=4))
    fresh = TimeToSolutionStats(StatsConfig(forgetting=0.9, max_samples=4))
    assert not stats.has_context("c") and stats.context_samples("c") == 0
    for i, d in enumerate((5.0, 50.0, 7.0, 70.0, 9.0, 90.0)):
        stats.curve("A", "c"), stats.effective_samples("A", "c")  # cached in between
        stats.record("A", "c", d, i % 2 == 1)
        fresh.record("A", "c", d, i % 2 == 1)
        rebuilt = TimeToSolutionStats(StatsConfig(forgetting=0.9, max_samples=4))
        for x in fresh.samples("A", "c"):
            rebuilt.record("A", "c", x.duration_ms, x.censored)
        assert stats.curve("A", "c").values.tolist() == rebuilt.curve("A", "c").values.tolist()
        assert stats.effective_samples("A", "c") == pytest.approx(fresh.effective_samples("A", "c"))
        assert stats.has_context("c") and stats.context_samples("c") > 0
    stats.clear_context("c")
    assert not stats.has_context("c") and stats.context_samples("c") == 0


def test_half_life_config():
    cfg = StatsConfig.with_half_life(10)
    assert cfg.forgetting**10 == pytest.approx(0.5)
    with pytest.raises(ValueError):
        StatsConfig(forgetting=0.0)
    with pytest.raises(ValueError):
        StatsConfig(scope="global")  # type: ignore[arg-type]


def test_memory_is_bounded():
    stats = TimeToSolutionStats(StatsConfig(max_samples=50))
    for i in range(500):
        stats.record("X", "c", float(i), i % 3 == 0)
    assert len(stats.samples("X", "c")) == 50
    assert stats.samples("X", "c")[-1].duration_ms == 499.0
    assert sum(stats.counts("X", "c")) == 50
    assert stats.snapshot()["contexts"]["c"]["X"]["total_recorded"] == 500


# -- prior and posterior draw ----------------------------------------------------------------


def test_untried_arm_gets_the_optimistic_prior():
    stats = TimeToSolutionStats(StatsConfig(prior_ms=0.0))
    rng = np.random.default_rng(5)
    assert not stats.has_data("new", "c")
    assert stats.survival("new", "c", 1.0) == 0.0
    assert stats.draw_survival("new", "c", 1.0, rng) == 0.0
    assert stats.quantile("new", "c", 0.5) == 0.0
    assert stats.counts("new", "c") == (0, 0)


def test_posterior_draws_centre_on_the_estimate_and_narrow_with_data():
    rng = np.random.default_rng(6)
    spreads = []
    for n in (20, 400):
        stats = TimeToSolutionStats(NO_FORGETTING)
        own = rng.exponential(100.0, n)
        rival = rng.exponential(100.0, n)
        t, cens = race_censored(rng, own, rival)
        fill(stats, t, cens)
        draws = np.array([stats.draw_survival("X", "c", 50.0, rng) for _ in range(400)])
        point = stats.survival("X", "c", 50.0)
        assert 0.2 < point < 0.9
        assert abs(draws.mean() - point) < 0.1
        assert draws.min() < point < draws.max()
        spreads.append(draws.std())
    assert spreads[1] < 0.5 * spreads[0]
    assert spreads[1] > 0.005  # still a distribution, not a point


def test_posterior_of_a_rarely_solving_arm_sometimes_looks_good():
    """Few samples, all censored: the prior atom makes some draws optimistic (exploration),
    more samples make them rare."""
    rng = np.random.default_rng(7)
    few, many = TimeToSolutionStats(), TimeToSolutionStats()
    fill(few, [100.0] * 2, [True] * 2)
    fill(many, [100.0] * 60, [True] * 60)
    d_few = np.array([few.draw_survival("X", "c", 100.0, rng) for _ in range(500)])
    d_many = np.array([many.draw_survival("X", "c", 100.0, rng) for _ in range(500)])
    assert (d_few < 0.5).mean() > 0.1
    assert (d_many < 0.5).mean() < 0.01


# -- records and snapshot --------------------------------------------------------------------


def test_record_validates_and_snapshot_is_plain_json():
    stats = TimeToSolutionStats(NO_FORGETTING)
    with pytest.raises(ValueError):
        stats.record("X", "c", -1.0, False)
    with pytest.raises(ValueError):
        stats.record("X", "c", math.nan, False)
    fill(stats, [10.0, 20.0, 30.0, 40.0], [False, True, False, False], arm="RRT-vis", ctx="s@1")
    fill(stats, [10.0, 20.0], [True, True], arm="PRM-vis/query", ctx="s@1")
    snap = json.loads(json.dumps(stats.snapshot()))
    rrt = snap["contexts"]["s@1"]["RRT-vis"]
    assert rrt["events"] == 3 and rrt["censored"] == 1
    assert rrt["median_ms"] == 30.0
    assert rrt["survival"]["10"] == pytest.approx(0.75)
    q = snap["contexts"]["s@1"]["PRM-vis/query"]
    assert q["median_ms"] is None and q["p95_ms"] is None  # never solved: no quantile
    stats.clear_context("s@1")
    assert stats.snapshot()["contexts"] == {}


def test_a_hazard_tail_continues_the_drawn_curves_at_the_arms_own_rate():
    """Beyond the last observation: flat (the default) or falling at the draw's solves per
    millisecond observed; before it the two agree draw for draw. An arm with no solve keeps
    its flat tail (no rate to go on)."""
    stats = TimeToSolutionStats(NO_FORGETTING)
    fill(stats, [4.0, 6.0, 8.0, 10.0], [False, True, True, True])  # lost to a faster rival
    fill(stats, [6.0, 8.0], [True, True], arm="never")
    grid = np.asarray([0.0, 5.0, 10.0, 50.0, 200.0, 1000.0])
    flat = stats.draw_survival_grids([("X", "c")], grid, 64, np.random.default_rng(1), 0.25)[:, 0]
    tail = stats.draw_survival_grids([("X", "c")], grid, 64, np.random.default_rng(1), 0.25, True)[
        :, 0
    ]
    np.testing.assert_allclose(tail[:, :3], flat[:, :3])
    assert np.all(flat[:, 3:] == flat[:, [2]])  # flat: "never solves after 10 ms"
    assert np.all(tail[:, 3:] < flat[:, 3:]) and np.median(tail[:, 5]) < 1e-3
    # one solve in 28 ms observed: from 10 to 50 ms about exp(-40 / 28) = 0.24 of what is
    # left stays unsolved, the draws spread around it (Dirichlet weights of one solve)
    assert 0.1 < np.median(tail[:, 3] / tail[:, 2]) < 0.6
    for hazard in (False, True):
        never = stats.draw_survival_grids(
            [("never", "c")], grid, 16, np.random.default_rng(2), 0.25, hazard
        )[:, 0]
        assert np.all(never[:, 3:] == never[:, [2]])


def test_a_hazard_tail_of_an_arm_never_seen_to_solve_falls_at_the_pooled_rate():
    """Drawn beside an arm that solves (the same decision's pairs), an arm whose two runs were
    cancelled at 2 and 3 ms reads flat ("never solves") without the hazard tail, and with it
    falls beyond 3 ms at about the pooled hazard (one prior solve per pooled mean time) plus
    its own exposure: like the others, a little slower, until its own runs say otherwise."""
    stats = TimeToSolutionStats(NO_FORGETTING)
    fill(stats, [10.0] * 40, [False] * 40)  # X: 40 solves at 10 ms, pooled hazard 1 / 10 ms
    fill(stats, [2.0, 3.0], [True, True], arm="M")
    grid = np.asarray([0.0, 3.0, 13.0, 50.0, 1000.0])
    pairs = [("X", "c"), ("M", "c")]
    flat = stats.draw_survival_grids(pairs, grid, 256, np.random.default_rng(1), 0.25)[:, 1]
    tail = stats.draw_survival_grids(pairs, grid, 256, np.random.default_rng(1), 0.25, True)
    m = tail[:, 1]
    np.testing.assert_allclose(m[:, :2], flat[:, :2])
    assert np.all(flat[:, 2:] == flat[:, [1]])  # flat: after 3 ms, never
    # rate = 1 / (pooled 10 ms + its own 5 ms observed, Dirichlet-weighted): 10 ms on,
    # about exp(-10 / 15) = 0.51 stays unsolved, never less than exp(-10 / 10)
    ratio = m[:, 2] / m[:, 1]
    assert 0.45 < np.median(ratio) < 0.6 and np.all((ratio > np.exp(-1.0)) & (ratio < 0.9))
    assert np.median(m[:, 4]) < 1e-6
    alone = stats.draw_survival_grids([("M", "c")], grid, 16, np.random.default_rng(2), 0.25, True)
    assert np.all(alone[:, 0, 2:] == alone[:, 0, [1]])  # no solve anywhere: no rate to go on


def test_grid_draws_per_interval_match_the_per_sample_posterior():
    """draw_survival_grids draws one Gamma per grid interval (the sum of the samples' Gamma
    weights): on the grid its draws have the distribution of the per-sample Dirichlet KM
    (draw_curve) to within Monte Carlo error and the actuarial convention's second-order
    difference, with forgetting weights, ties, censorings, and several arms at once."""
    from metaplanner.policies.hedging import time_grid

    rng = np.random.default_rng(5)
    stats = TimeToSolutionStats(StatsConfig(forgetting=0.97, max_samples=300))
    fill(stats, rng.lognormal(1.5, 0.8, 150), rng.random(150) < 0.4)
    fill(stats, np.round(rng.exponential(40.0, 60)), rng.random(60) < 0.2, arm="Y")
    grid = time_grid(1000.0)
    pairs = [("X", "c"), ("Y", "c"), ("untried", "c")]
    fast = stats.draw_survival_grids(pairs, grid, 3000, np.random.default_rng(1))
    assert fast.shape == (3000, 3, grid.size)
    assert np.all(fast[:, 2] == 0.0)  # the prior atom alone, at prior_ms = 0
    for k, arm in enumerate(("X", "Y")):
        slow = np.asarray([stats.draw_curve(arm, "c", rng).at_many(grid) for _ in range(3000)])
        np.testing.assert_allclose(fast[:, k].mean(axis=0), slow.mean(axis=0), atol=0.01)
        np.testing.assert_allclose(fast[:, k].std(axis=0), slow.std(axis=0), atol=0.01)
        assert np.all(np.diff(fast[:, k], axis=1) <= 1e-12)  # every draw is a survival curve


def _learned(seed: int = 0, config: StatsConfig | None = None) -> TimeToSolutionStats:
    rng = np.random.default_rng(seed)
    st = TimeToSolutionStats(config)
    for i in range(300):
        ctx = ("scene@a", "scene@b")[i % 2]
        for arm, scale in (("fast", 5.0), ("slow", 20.0)):
            t = float(rng.exponential(scale))
            for c in (ctx, "scene"):
                st.record(arm, c, min(t, 30.0), t > 30.0)
    return st


@pytest.mark.parametrize("scope", ["context", "arm"])
def test_an_exported_state_restored_gives_the_same_estimates_and_draws(scope):
    """What a daemon restarted with its statistics file decides from: the same samples,
    forgetting weights, curves and posterior draws as before the restart."""
    cfg = StatsConfig(scope=scope, max_samples=100)
    before = _learned(config=cfg)
    after = TimeToSolutionStats(cfg)
    after.restore(before.export())
    keys = sorted(before.keys())
    assert sorted(after.keys()) == keys and after.contexts() == before.contexts()
    for arm, ctx in keys:
        assert after.samples(arm, ctx) == before.samples(arm, ctx)
        assert np.array_equal(after.weights(arm, ctx), before.weights(arm, ctx))
        assert after.quantile(arm, ctx, 0.9) == before.quantile(arm, ctx, 0.9)
        a = after.draw_curve(arm, ctx, np.random.default_rng(1))
        b = before.draw_curve(arm, ctx, np.random.default_rng(1))
        assert np.array_equal(a.at_many(np.arange(40.0)), b.at_many(np.arange(40.0)))
    assert after.snapshot() == before.snapshot()
    # and it goes on learning from where it was
    for s in (before, after):
        s.record("fast", "scene", 1.0, False)
    assert np.array_equal(after.weights("fast", "scene"), before.weights("fast", "scene"))


def test_a_restore_keeps_the_newest_contexts_and_samples_it_has_room_for():
    small = StatsConfig(max_samples=10, max_contexts=2)
    big = TimeToSolutionStats(StatsConfig(max_samples=50))
    for i, ctx in enumerate(("old", "mid", "new")):
        for k in range(20):
            big.record("a", ctx, float(10 * i + k), False)
    st = TimeToSolutionStats(small)
    st.restore(big.export())
    assert st.contexts() == ["mid", "new"]
    assert [x.duration_ms for x in st.samples("a", "new")] == [float(20 + k) for k in range(10, 20)]


def test_a_state_no_export_could_give_is_refused_and_nothing_changes():
    st = _learned()
    good = st.export()
    snap = st.snapshot()
    s0 = good.series[0]
    bad = [
        StatsState(good.contexts, (dataclasses.replace(s0, context="elsewhere"),)),
        StatsState(good.contexts, (dataclasses.replace(s0, clocks=s0.clocks[:-1]),)),
        StatsState(good.contexts, (dataclasses.replace(s0, clocks=s0.clocks[::-1]),)),
        StatsState(good.contexts, (dataclasses.replace(s0, total_recorded=1),)),
        StatsState(good.contexts, (s0, s0)),
        StatsState(good.contexts + good.contexts[:1], good.series),
        StatsState(((s0.context, 1),), (s0,)),  # clocks beyond their context's
    ]
    for state in bad:
        with pytest.raises(ValueError, match="statistics: "):
            TimeToSolutionStats().restore(state)
        with pytest.raises(ValueError):
            st.restore(state)
        assert st.snapshot() == snap


def test_an_export_copies_only_the_series_recorded_into_since_the_last():
    st = _learned()
    first = {(s.arm, s.context): s for s in st.export().series}
    st.record("fast", "scene@a", 2.0, False)
    again = {(s.arm, s.context): s for s in st.export().series}
    changed = {k for k in first if again[k] is not first[k]}
    assert changed == {("fast", "scene@a")}
    assert again[("fast", "scene@a")].samples[-1].duration_ms == 2.0


@pytest.mark.parametrize("scope", ["context", "arm"])
def test_the_arrays_kept_beside_each_series_match_a_fresh_build(scope):
    """A series' arrays follow its samples as they are recorded (past max_samples too), read
    between recordings as a decision reads them: the same durations, flags and forgetting
    weights as a statistics object that recorded the same runs and built them once."""
    rng = np.random.default_rng(9)
    cfg = StatsConfig(forgetting=0.97, max_samples=50, scope=scope)
    read, fresh = TimeToSolutionStats(cfg), TimeToSolutionStats(cfg)
    for i in range(230):
        arm = ("X", "Y")[int(rng.integers(2))]
        d, c = float(rng.exponential(10.0)), bool(rng.random() < 0.3)
        read.record(arm, "c", d, c)
        fresh.record(arm, "c", d, c)
        if i % 3 == 0:
            read.observations("X", "c"), read.observations("Y", "c")  # built, then followed
    for arm in ("X", "Y"):
        got, want = read.observations(arm, "c"), fresh.observations(arm, "c")
        assert len(got[0]) == 50
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
        assert not (got[0].flags.writeable or got[1].flags.writeable)  # shared: read-only
        assert [x.duration_ms for x in read.samples(arm, "c")] == list(got[0])
