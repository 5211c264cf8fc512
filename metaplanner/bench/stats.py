"""The one statistics helper every benchmark uses: durations of runs that had a budget.

The rule (issue 9): an unsolved run counts as its whole budget in every mean and percentile
(min and max included), never as the time it happened to stop after, never as 0 and never
dropped; the solved count is reported beside the figures. A run that gave up early (a
roadmap build cut short, an infeasible answer) therefore cannot make an arm look fast.
Plain samples without a budget (cancel latencies, per-state costs) use `percentile` and
`sample_stats`.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: The duration keys of a benchmark row, in table order.
DURATION_KEYS = ("min", "max", "std", "mean", "median", "p95")


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100), linear between order statistics (numpy's default)."""
    v = sorted(float(x) for x in values)
    if not v:
        raise ValueError("percentile of no values")
    pos = (len(v) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (pos - lo)


def _std(a: Sequence[float]) -> float:
    """Sample standard deviation (n - 1); 0 for one value."""
    return statistics.stdev(a) if len(a) > 1 else 0.0


def charged_ms(time_ms: float, solved: bool, budget_ms: float) -> float:
    """What a run costs in the statistics: its time when solved, else the whole budget."""
    return float(time_ms) if solved else float(budget_ms)


@dataclass(frozen=True)
class Summary:
    """Durations [ms] of `runs` runs with a budget, unsolved ones at the budget."""

    runs: int
    solved: int
    budget_ms: float
    min: float
    max: float
    std: float
    mean: float
    median: float
    p95: float
    p99: float

    @staticmethod
    def of(times_ms: Iterable[float], solved: Iterable[bool], budget_ms: float) -> Summary:
        t = [float(x) for x in times_ms]
        ok = [bool(s) for s in solved]
        if len(t) != len(ok):
            raise ValueError(f"{len(t)} times but {len(ok)} solved flags")
        if not t:
            raise ValueError("a summary needs at least one run")
        if not budget_ms > 0:
            raise ValueError(f"budget must be > 0, got {budget_ms}")
        a = [charged_ms(x, s, budget_ms) for x, s in zip(t, ok, strict=True)]
        return Summary(
            runs=len(a),
            solved=sum(ok),
            budget_ms=float(budget_ms),
            min=min(a),
            max=max(a),
            std=_std(a),
            mean=statistics.fmean(a),
            median=statistics.median(a),
            p95=percentile(a, 95),
            p99=percentile(a, 99),
        )

    def durations(self) -> dict[str, float]:
        """The benchmark row's duration figures (DURATION_KEYS)."""
        return {k: getattr(self, k) for k in DURATION_KEYS}

    def short(self) -> str:
        """`p50 1.23 p95 4.56 ms (solved 19/20)`: the figures and the count side by side."""
        return (
            f"p50 {self.median:.2f} p95 {self.p95:.2f} ms "
            f"(solved {self.solved}/{self.runs}, unsolved at {self.budget_ms:g} ms)"
        )


def paired_ratio_interval(
    a: Sequence[float],
    b: Sequence[float],
    q: float = 95.0,
    level: float = 0.9,
    draws: int = 2000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """The ratio of the q-th percentiles of a and b, and its `level` bootstrap percentile
    interval, resampling the same run indices for both (a and b are two policies' charged
    times on the same queries, in order): (ratio, low, high). Why: the p95 of 100 queries is
    set by its five slowest, and a ratio of two such figures moved by a third between two
    runs of the same command; the interval says which comparisons the run can decide."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1 or len(x) == 0:
        raise ValueError(
            f"paired samples must be two equal non-empty lists, got {x.shape}, {y.shape}"
        )
    if not (np.isfinite(x).all() and np.isfinite(y).all() and (x > 0).all() and (y > 0).all()):
        raise ValueError("paired samples must be finite and > 0")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    idx = np.random.default_rng(seed).integers(len(x), size=(draws, len(x)))
    ratios = np.percentile(x[idx], q, axis=1) / np.percentile(y[idx], q, axis=1)
    lo, hi = np.percentile(ratios, [50 * (1 - level), 50 * (1 + level)])
    return float(np.percentile(x, q) / np.percentile(y, q)), float(lo), float(hi)


def sample_stats(values: Sequence[float], qs: Sequence[float] = (50, 95)) -> dict[str, Any]:
    """Percentiles of plain samples (no budget): {"p50": ..., "p95": ...}, None when empty."""
    return {f"p{q:g}": (round(percentile(values, q), 3) if len(values) else None) for q in qs}


def length_stats(lengths: Iterable[float]) -> dict[str, float | None]:
    """Path lengths over the solved runs only (an unsolved run has no path)."""
    a = [float(x) for x in lengths]
    if not a:
        return {"min": None, "max": None, "std": None, "mean": None}
    return {"min": min(a), "max": max(a), "std": _std(a), "mean": statistics.fmean(a)}
