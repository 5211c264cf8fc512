"""The one statistics rule of every benchmark: an unsolved run counts as its budget."""

from __future__ import annotations

import numpy as np
import pytest

from metaplanner.bench.stats import (
    Summary,
    charged_ms,
    length_stats,
    paired_ratio_interval,
    percentile,
    sample_stats,
)


def test_an_unsolved_run_counts_as_the_budget_in_every_figure():
    s = Summary.of([5.0, 1.0, 7.0, 0.0], [True, False, True, False], budget_ms=20.0)
    charged = [5.0, 20.0, 7.0, 20.0]
    assert (s.runs, s.solved, s.budget_ms) == (4, 2, 20.0)
    assert s.min == 5.0 and s.max == 20.0
    assert s.mean == pytest.approx(np.mean(charged))
    assert s.median == pytest.approx(np.median(charged))
    assert s.p95 == pytest.approx(np.percentile(charged, 95))
    assert s.p99 == pytest.approx(np.percentile(charged, 99))
    assert s.std == pytest.approx(np.std(charged, ddof=1))
    assert set(s.durations()) == {"min", "max", "std", "mean", "median", "p95"}
    assert "solved 2/4" in s.short() and "unsolved at 20 ms" in s.short()


def test_a_solved_run_counts_with_its_time_even_above_the_budget():
    assert charged_ms(30.0, True, 20.0) == 30.0
    assert charged_ms(3.0, False, 20.0) == 20.0


@pytest.mark.parametrize("q", [0, 13, 50, 95, 99, 100])
def test_percentile_matches_numpys_default(q):
    v = np.random.default_rng(q).exponential(3.0, 37)
    assert percentile(v, q) == pytest.approx(np.percentile(v, q))


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="at least one run"):
        Summary.of([], [], 10.0)
    with pytest.raises(ValueError, match="2 times but 1"):
        Summary.of([1.0, 2.0], [True], 10.0)
    with pytest.raises(ValueError, match="budget"):
        Summary.of([1.0], [True], 0.0)
    with pytest.raises(ValueError, match="no values"):
        percentile([], 50)


def test_plain_samples_and_lengths():
    assert sample_stats([]) == {"p50": None, "p95": None}
    assert sample_stats([1.0, 2.0, 3.0], (50, 99)) == {"p50": 2.0, "p99": 2.98}
    assert length_stats([]) == {"min": None, "max": None, "std": None, "mean": None}
    assert length_stats([2.0, 4.0])["mean"] == 3.0


def test_a_paired_ratio_interval_resamples_the_same_queries_for_both():
    rng = np.random.default_rng(0)
    b = rng.lognormal(1.0, 0.7, 100)
    assert paired_ratio_interval(2.0 * b, b) == pytest.approx((2.0, 2.0, 2.0))
    assert paired_ratio_interval(b, b) == pytest.approx((1.0, 1.0, 1.0))
    a = rng.lognormal(1.0, 0.7, 100)
    ratio, low, high = paired_ratio_interval(a, b, seed=3)
    assert ratio == pytest.approx(np.percentile(a, 95) / np.percentile(b, 95))
    assert low < ratio < high and high / low > 1.1  # two draws of one law: undecided
    assert low < 1.0 < high
    assert paired_ratio_interval(a, b, seed=3) == (ratio, low, high)  # seeded
    wide = paired_ratio_interval(a[:20], b[:20], seed=3)
    assert wide[2] - wide[1] > high - low  # fewer queries, less to decide on
    for x, y in (([1.0, 2.0], [1.0]), ([], []), ([1.0, float("nan")], [1.0, 1.0]), ([0.0], [1.0])):
        with pytest.raises(ValueError):
            paired_ratio_interval(x, y)
    with pytest.raises(ValueError, match="level"):
        paired_ratio_interval([1.0], [1.0], level=1.0)
