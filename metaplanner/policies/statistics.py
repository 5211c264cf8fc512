"""Censored time-to-solution statistics per arm and scene context (SamPP section 6).

Every run of an arm in a race is one sample `(duration_ms, censored)`. The winner's time is
an event; a cancelled loser needed *more* than the time it ran, and a timeout more than the
budget, so both are right-censored, never dropped and never successes (dropping them keeps
only the runs that happened to be fast and underestimates every time). Estimates are a
weighted Kaplan-Meier (Kaplan & Meier 1958) with exponential forgetting, so they follow a
changing scene; exploration draws come from a Dirichlet-weighted ("Bayesian bootstrap") KM
with an optimistic prior atom, i.e. a Dirichlet-process posterior (Susarla & Van Ryzin 1976).

Keys: `arm` is the name statistics are kept under (an arm name, or a roadmap query's key, see
`policies.base.Job.stats_key`); `context` is a caller-chosen string such as
"scenario@scene-epoch". Nothing here does I/O; `snapshot()` is plain JSON-able data.
"""

from __future__ import annotations

import itertools
import math
from collections import OrderedDict, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from metaplanner.policies.kernels import km_on_grid

#: hazard tails (draw_survival_grids): the pooled hazard's weight in each arm's tail, in solves
TAIL_PRIOR_EVENTS = 1.0

__all__ = [
    "Sample",
    "SeriesState",
    "StatsConfig",
    "StatsState",
    "SurvivalCurve",
    "TimeToSolutionStats",
    "kaplan_meier",
]


@dataclass(frozen=True)
class Sample:
    """One run of an arm: how long it ran and whether it was right-censored.

    duration_ms: wall time of the run [ms], >= 0. censored: True when the run ended without a
    path of its own (cancelled loser, timeout, or a failure counted as "not within the
    deadline"), so its time-to-solution is only known to exceed duration_ms.
    """

    duration_ms: float
    censored: bool

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_ms) and self.duration_ms >= 0.0):
            raise ValueError(f"duration_ms must be finite and >= 0, got {self.duration_ms!r}")


@dataclass(frozen=True)
class SeriesState:
    """One (arm, context)'s kept samples, oldest first, each with its scope's clock at its
    recording (what its forgetting weight is computed from), and how many it ever got."""

    arm: str
    context: str
    samples: tuple[Sample, ...]
    clocks: tuple[int, ...]
    total_recorded: int


@dataclass(frozen=True)
class StatsState:
    """Everything the estimates depend on (`export`, `restore`: a daemon keeps what it
    learned across restarts, race/stats_file.py): every context with its clock, least
    recently recorded first, and every series."""

    contexts: tuple[tuple[str, int], ...]
    series: tuple[SeriesState, ...]

    @property
    def sample_count(self) -> int:
        return sum(len(s.samples) for s in self.series)


@dataclass(frozen=True)
class StatsConfig:
    """Estimator settings.

    forgetting: weight factor per newer sample, in (0, 1]; a sample with k newer ones (counted
        as `scope` says) weighs forgetting**k. Default 0.99: half-life ~69 samples, i.e.
        ~35 two-core races; effective sample size at most 100. 1.0 = no forgetting.
    scope: what counts as a newer sample. "context" (default): any arm's sample in the same
        context, so an arm that is not run keeps ageing (discounted Thompson sampling, Raj &
        Kalyani 2017): its point estimate stays (KM is invariant to a common weight factor)
        but its posterior widens back toward the prior, so a stale arm is re-explored after
        the scene changed. "arm": only the same (arm, context)'s own samples.
    max_samples: samples kept per (arm, context); older ones are dropped (at 0.99 the 512th
        newest weighs 6e-3 at most).
    prior_ms: time of the optimistic prior's pseudo-event [ms] (default 0: an untried arm is
        assumed to solve at once, so Thompson sampling tries it first).
    prior_weight: weight of that pseudo-event in posterior draws (the Dirichlet-process
        concentration; default 1.0, one pseudo-sample). Point estimates ignore it.
    max_contexts: contexts kept; recording into a new one beyond this forgets the context
        recorded into least recently (a scene that keeps moving makes a new scene context
        for every configuration: memory stays bounded, the pooled context, recorded into
        by every race, is never the one forgotten).
    """

    forgetting: float = 0.99
    scope: Literal["context", "arm"] = "context"
    max_samples: int = 512
    prior_ms: float = 0.0
    prior_weight: float = 1.0
    max_contexts: int = 64

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {self.forgetting!r}")
        if self.scope not in ("context", "arm"):
            raise ValueError(f"scope must be 'context' or 'arm', got {self.scope!r}")
        if self.max_samples < 1:
            raise ValueError(f"max_samples must be >= 1, got {self.max_samples!r}")
        if not (math.isfinite(self.prior_ms) and self.prior_ms >= 0.0):
            raise ValueError(f"prior_ms must be finite and >= 0, got {self.prior_ms!r}")
        if not (math.isfinite(self.prior_weight) and self.prior_weight > 0.0):
            raise ValueError(f"prior_weight must be finite and > 0, got {self.prior_weight!r}")
        if self.max_contexts < 1:
            raise ValueError(f"max_contexts must be >= 1, got {self.max_contexts!r}")

    @classmethod
    def with_half_life(cls, half_life_samples: float, **kwargs: float | int) -> StatsConfig:
        """A config whose forgetting halves a sample's weight every `half_life_samples`."""
        if not half_life_samples > 0:
            raise ValueError(f"half_life_samples must be > 0, got {half_life_samples!r}")
        return cls(forgetting=0.5 ** (1.0 / half_life_samples), **kwargs)  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class SurvivalCurve:
    """A right-continuous step survival function S(t) = P(time-to-solution > t).

    times: strictly increasing event times [ms]; values: S just after each time (S = 1 before
    the first). Beyond the last observation S stays at its last value (KM is undefined there;
    flat is the cautious choice). Use `at`, `quantile`, `restricted_mean`.
    """

    times: np.ndarray
    values: np.ndarray

    def at(self, t_ms: float) -> float:
        """S(t_ms)."""
        i = int(np.searchsorted(self.times, t_ms, side="right"))
        return 1.0 if i == 0 else float(self.values[i - 1])

    def at_many(self, t_ms: np.ndarray) -> np.ndarray:
        """S at each of t_ms (vectorised `at`)."""
        i = np.searchsorted(self.times, t_ms, side="right")
        padded = np.concatenate(([1.0], self.values))
        return padded[i]

    def quantile(self, p: float) -> float:
        """Smallest t with P(time <= t) >= p [ms]; inf when the curve never gets there."""
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must be in [0, 1], got {p!r}")
        if p == 0.0:
            return 0.0
        hit = np.nonzero(self.values <= 1.0 - p + 1e-12)[0]
        return float(self.times[hit[0]]) if hit.size else math.inf

    def restricted_mean(self, horizon_ms: float) -> float:
        """E[min(time, horizon)] = integral of S over [0, horizon] [ms]."""
        return float(self.restricted_means(np.asarray([horizon_ms]))[0])

    def restricted_means(self, horizons_ms: np.ndarray) -> np.ndarray:
        """`restricted_mean` at each of horizons_ms (vectorised; a negative horizon gives 0)."""
        x = np.maximum(np.asarray(horizons_ms, dtype=float), 0.0)
        knots = np.concatenate(([0.0], self.times))
        levels = np.concatenate(([1.0], self.values))
        cumulative = np.concatenate(([0.0], np.cumsum(np.diff(knots) * levels[:-1])))
        i = np.searchsorted(knots, x, side="right") - 1
        return cumulative[i] + (x - knots[i]) * levels[i]


def restricted_mean_of_product(curves: list[SurvivalCurve], horizon_ms: float) -> float:
    """Integral over [0, horizon_ms] of prod_i S_i(t): the restricted mean of the minimum of
    independent times, i.e. a race's expected time-to-first-path capped at the deadline [ms]."""
    if horizon_ms <= 0:
        return 0.0
    knots = [np.asarray([0.0])]
    knots += [c.times[c.times < horizon_ms] for c in curves]
    grid = np.unique(np.concatenate(knots))
    widths = np.diff(np.append(grid, horizon_ms))
    prod = np.ones_like(grid)
    for c in curves:
        prod *= c.at_many(grid)
    return float(np.sum(prod * widths))


def kaplan_meier(
    durations: np.ndarray, censored: np.ndarray, weights: np.ndarray | None = None
) -> SurvivalCurve:
    """Weighted Kaplan-Meier estimate (Kaplan & Meier 1958) from right-censored samples.

    At each distinct event time t_j, S is multiplied by 1 - d_j / n_j with d_j the weight of
    events at t_j and n_j the weight still at risk (time >= t_j; a censored sample at t_j is
    still at risk there, the usual convention). Zero-weight samples are ignored.
    """
    d = np.asarray(durations, dtype=float)
    c = np.asarray(censored, dtype=bool)
    w = np.ones_like(d) if weights is None else np.asarray(weights, dtype=float)
    if not (d.shape == c.shape == w.shape):
        raise ValueError("durations, censored and weights must have the same length")
    keep = w > 0
    d, c, w = d[keep], c[keep], w[keep]
    if d.size == 0:
        return SurvivalCurve(np.empty(0), np.empty(0))
    order = np.argsort(d, kind="stable")
    d, c, w = d[order], c[order], w[order]
    uniq, first = np.unique(d, return_index=True)
    at_risk = w.sum() - np.concatenate(([0.0], np.cumsum(w)))[first]
    events = np.add.reduceat(np.where(c, 0.0, w), first)
    has = events > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        factors = 1.0 - events[has] / at_risk[has]
    values = np.cumprod(np.clip(factors, 0.0, 1.0))
    return SurvivalCurve(uniq[has], values)


@dataclass
class _Series:
    samples: deque[Sample]
    clocks: deque[int]  # the scope's clock at each sample's recording
    total_recorded: int = 0
    _curve: SurvivalCurve | None = field(default=None, repr=False)
    #: durations, censored flags and clocks as arrays, built once per recording (a decision
    #: reads every series dozens of times: converting 512 samples each time was a tenth of
    #: the daemon's GIL time under load)
    _arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    #: its last `export`, until the next recording (a daemon saving every minute copies only
    #: the series that changed: the copy of 64 full contexts took 18 ms on the state thread)
    _exported: SeriesState | None = field(default=None, repr=False)
    #: its `snapshot` entry at the default times but the effective samples (which follow the
    #: scope's clock), until the next recording: a snapshot of an adaptive supervisor's
    #: series took its state 2-3 ms, most of it curves that had not changed
    _shown: dict[str, Any] | None = field(default=None, repr=False)


class TimeToSolutionStats:
    """Per (arm, context) censored time-to-solution samples and their estimates.

    Shared by the supervisor (which records) and the policies (which read). Not thread-safe:
    the supervisor owns it on its one decision thread.
    """

    #: Times [ms] at which `snapshot` reports S(t).
    SNAPSHOT_TIMES_MS: tuple[float, ...] = (10.0, 50.0, 100.0, 500.0, 1000.0)

    def __init__(self, config: StatsConfig | None = None) -> None:
        self.config = config or StatsConfig()
        self._series: dict[tuple[str, str], _Series] = {}
        self._context_clock: dict[str, int] = {}
        #: arms with data per context, least recently recorded context first
        self._arms: OrderedDict[str, set[str]] = OrderedDict()

    # -- recording -----------------------------------------------------------------------

    def record(self, arm: str, context: str, duration_ms: float, censored: bool) -> Sample:
        """Add one run: an event (censored=False) or a right-censored time [ms]."""
        sample = Sample(float(duration_ms), bool(censored))
        key = (arm, context)
        s = self._series.get(key)
        if s is None:
            n = self.config.max_samples
            s = self._series[key] = _Series(deque(maxlen=n), deque(maxlen=n))
        self._arms.setdefault(context, set()).add(arm)
        self._arms.move_to_end(context)
        while len(self._arms) > self.config.max_contexts:
            self.clear_context(next(iter(self._arms)))
        clock = self._context_clock.get(context, 0) + 1
        self._context_clock[context] = clock
        stamp = clock if self.config.scope == "context" else s.total_recorded + 1
        s.samples.append(sample)
        s.clocks.append(stamp)
        s.total_recorded += 1
        # the arrays follow the deques in C (a copy of at most max_samples numbers) instead
        # of being rebuilt from the samples' objects: that rebuild was a quarter of a
        # decision's time when every series it reads had a new sample since the last
        arrays = s._arrays
        if arrays is not None:
            kept = s.samples.maxlen or len(s.samples)
            arrays = tuple(
                np.append(a, v)[-kept:]
                for a, v in zip(arrays, (sample.duration_ms, sample.censored, stamp), strict=True)
            )
            for a in arrays:
                a.flags.writeable = False
        s._arrays = arrays  # type: ignore[assignment]
        s._curve = s._exported = s._shown = None
        return sample

    def clear_context(self, context: str) -> None:
        """Forget every arm's samples for one context."""
        for arm in self._arms.pop(context, ()):
            self._series.pop((arm, context), None)
        self._context_clock.pop(context, None)

    # -- reading -------------------------------------------------------------------------

    def samples(self, arm: str, context: str) -> tuple[Sample, ...]:
        """The kept samples, oldest first."""
        s = self._series.get((arm, context))
        return tuple(s.samples) if s else ()

    def weights(self, arm: str, context: str) -> np.ndarray:
        """Forgetting weights of the kept samples, oldest first: forgetting ** (number of
        newer samples in the scope); the newest sample of the scope weighs 1."""
        s = self._series.get((arm, context))
        if not s:
            return np.empty(0)
        now = self._context_clock[context] if self.config.scope == "context" else s.total_recorded
        return self.config.forgetting ** (now - self._arrays(s)[2])

    def observations(self, arm: str, context: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(durations, censored, forgetting weights) of the kept samples, oldest first
        (read-only arrays; empty with no data)."""
        s = self._series.get((arm, context))
        if not s:
            return np.empty(0), np.empty(0, dtype=bool), np.empty(0)
        d, c, _ = self._arrays(s)
        return d, c, self.weights(arm, context)

    def recorded(self, arm: str, context: str) -> int:
        """Samples ever recorded for (arm, context), the dropped ones included: a version
        of its series (what a cache of an estimate from it is keyed by)."""
        s = self._series.get((arm, context))
        return s.total_recorded if s else 0

    def counts(self, arm: str, context: str) -> tuple[int, int]:
        """(events, censored) among the kept samples (unweighted)."""
        s = self._series.get((arm, context))
        if not s:
            return (0, 0)
        cens = int(np.count_nonzero(self._arrays(s)[1]))
        return (len(s.samples) - cens, cens)

    def effective_samples(self, arm: str, context: str) -> float:
        """Sum of the forgetting weights: how many samples the estimate is worth (shrinks
        while other arms of the context are run, with scope "context")."""
        return float(self.weights(arm, context).sum())

    def context_samples(self, context: str) -> float:
        """Effective samples of every arm in one context together: how much evidence the
        context holds (what a narrower context's estimate is trusted by, see
        `policies.base.AllocationRequest.estimation_contexts`)."""
        return sum(self.effective_samples(a, context) for a in self._arms.get(context, ()))

    def has_context(self, context: str) -> bool:
        """Whether the context holds any sample (`context_samples(context) > 0`, without
        computing a weight)."""
        return any((a, context) in self._series for a in self._arms.get(context, ()))

    def contexts(self) -> list[str]:
        """Contexts with data, least recently recorded first."""
        return list(self._arms)

    def has_data(self, arm: str, context: str) -> bool:
        return (arm, context) in self._series

    def curve(self, arm: str, context: str) -> SurvivalCurve:
        """Point estimate: the forgetting-weighted KM curve. With no data, the optimistic
        prior (S = 0 from prior_ms on)."""
        s = self._series.get((arm, context))
        if s is None:
            return self._prior_curve()
        if s._curve is None:
            d, c, _ = self._arrays(s)
            # KM is invariant to a common weight factor, so weigh relative to this series'
            # newest sample: the same estimate, no underflow for an arm not run for long,
            # and the cache stays valid while other arms of the context record.
            s._curve = kaplan_meier(d, c, self._own_weights(s))
        return s._curve

    def survival(self, arm: str, context: str, t_ms: float) -> float:
        """Estimated S(t) = P(time-to-solution > t_ms) (weighted KM; the prior with no data)."""
        return self.curve(arm, context).at(t_ms)

    def quantile(self, arm: str, context: str, p: float) -> float:
        """Estimated p-quantile of the time-to-solution [ms]; inf when KM never reaches p
        (too much censoring, or the arm rarely solves)."""
        return self.curve(arm, context).quantile(p)

    def draw_curve(self, arm: str, context: str, rng: np.random.Generator) -> SurvivalCurve:
        """One posterior draw of the whole survival curve, for Thompson sampling.

        Choice: a Dirichlet-weighted KM (Bayesian bootstrap, Rubin 1981) over the kept
        samples plus the optimistic prior atom, i.e. a draw from the Dirichlet-process
        posterior whose base measure is a point mass at prior_ms. Each sample's Dirichlet
        parameter is its forgetting weight (Gamma(w_i) draws, normalised implicitly by KM),
        the prior atom's is prior_weight. Why this and not a Beta on S(T): it respects
        censoring exactly as the point estimate does (losers are censored at the winner's
        time, usually well before the deadline, so counting "solved by T" would be biased),
        it yields whole curves (the policy also needs the race's restricted mean time), its
        spread shrinks like 1/sqrt(effective samples), so forgetting automatically widens it
        again, and an untried or starved arm draws optimistic curves now and then.
        """
        s = self._series.get((arm, context))
        cfg = self.config
        if s is None:
            d = np.asarray([cfg.prior_ms])
            c = np.asarray([False])
            w = np.asarray([1.0])
        else:
            d0, c0, _ = self._arrays(s)
            d = np.append(d0, cfg.prior_ms)
            c = np.append(c0, False)
            alpha = np.append(self.weights(arm, context), cfg.prior_weight)
            w = rng.gamma(alpha)
        return kaplan_meier(d, c, w)

    def draw_survival_grids(
        self,
        pairs: Sequence[tuple[str, str]],
        grid: np.ndarray,
        n: int,
        rng: np.random.Generator,
        prior_weight: float | None = None,
        hazard_tail: bool = False,
        evidence: bool = False,
    ) -> np.ndarray:
        """`n` posterior draws of S on an increasing `grid` for each (arm, context) pair at
        once (n, len(pairs), len(grid)): the Dirichlet-weighted KM of `draw_curve`, read at
        the grid's points only (the hedging objective needs dozens of draws of every arm per
        decision).

        The draw is made per grid interval, not per sample: a sum of independent Gamma(a_i)
        weights is a Gamma(sum a_i), so one Gamma for the events and one for the censorings of
        each interval (g_j-1, g_j] draws their totals exactly as the per-sample weights would,
        and its cost no longer grows with the samples kept (it was 1.6 ms an arm at 488
        samples, a third of a core under a steady query stream). Within an interval its
        censorings count as at risk for all of its events (the actuarial convention), where
        the per-sample KM drops one that came first: on a grid 7.5 % apart in time, an
        error of second order. prior_weight: the prior atom's weight for these draws (a
        policy's exploration; None: the configured one). hazard_tail: beyond the last
        observation S goes on falling at the draw's own hazard (weighted solves over weighted
        time observed, the prior atom left out; a bin's time is its weight times its samples'
        mean duration) instead of staying flat, shrunk toward the pairs' pooled hazard by
        TAIL_PRIOR_EVENTS solves' worth: an arm censored at an incumbent's fast times is then
        "slower than those", not "never", and one never seen to solve (a roadmap query
        cancelled twice in its first races) falls like the others beyond its last
        observation, until its own runs say otherwise.

        evidence: also, from the same weights, the draws without the prior atom (the evidence
        alone: an untried arm never solves in them), which tell an allocation the data
        favour from one the optimism of exploration does; returned stacked after the draws,
        (2, n, len(pairs), len(grid))."""
        cfg = self.config
        grid = np.asarray(grid, dtype=float)
        g = grid.size
        atom = cfg.prior_weight if prior_weight is None else prior_weight
        # per pair, the Gamma parameters of [event bins (g + 1), censored bins (g + 1), atom];
        # bin j holds the durations in (grid[j-1], grid[j]], bin g those beyond the grid
        alpha = np.zeros((len(pairs), 2 * g + 3))
        atom_bin = int(np.searchsorted(grid, cfg.prior_ms, side="left"))
        mean_d = np.zeros((len(pairs), 2 * g + 2))  # hazard_tail: each bin's mean duration
        last = np.full(len(pairs), cfg.prior_ms)  # hazard_tail: the last observation
        prior_only = np.zeros(len(pairs), dtype=bool)
        for k, (arm, context) in enumerate(pairs):
            s = self._series.get((arm, context))
            if s is None:
                prior_only[k] = True
                continue
            d, c, _ = self._arrays(s)
            a = self.weights(arm, context)
            col = np.searchsorted(grid, d, side="left") + np.where(c, g + 1, 0)
            alpha[k, : 2 * g + 2] = np.bincount(col, weights=a, minlength=2 * g + 2)
            alpha[k, -1] = atom
            if hazard_tail:
                ad = np.bincount(col, weights=a * d, minlength=2 * g + 2)
                with np.errstate(divide="ignore", invalid="ignore"):
                    mean_d[k] = np.where(alpha[k, :-1] > 0, ad / alpha[k, :-1], 0.0)
                if d.size:
                    last[k] = max(cfg.prior_ms, float(d.max()))
        w = np.zeros((n, *alpha.shape))
        live = np.flatnonzero(alpha.ravel() > 0)
        w.reshape(n, -1)[:, live] = rng.gamma(np.broadcast_to(alpha.ravel()[live], (n, live.size)))
        out = km_on_grid(w, g, atom_bin, True)
        plain = km_on_grid(w, g, atom_bin, False) if evidence else None
        if hazard_tail:
            real = w[:, :, : 2 * g + 2]
            solved = real[:, :, : g + 1].sum(axis=2)
            exposure = (real * mean_d[None]).sum(axis=2)
            # the pairs' pooled hazard (their expected weights) is each tail's prior, worth
            # TAIL_PRIOR_EVENTS solves: an arm only ever cut short by a faster rival is then
            # "like the others after that", not "never" (no solve anywhere: no prior)
            observed = alpha[:, : 2 * g + 2]
            pooled_exposure = float((observed * mean_d).sum())
            pooled = float(observed[:, : g + 1].sum()) / pooled_exposure if pooled_exposure else 0.0
            if pooled > 0:
                solved = solved + TAIL_PRIOR_EVENTS
                exposure = exposure + TAIL_PRIOR_EVENTS / pooled
            with np.errstate(divide="ignore", invalid="ignore"):
                rate = np.where(exposure > 0, solved / exposure, 0.0)
            beyond = np.maximum(grid[None, :] - last[:, None], 0.0)
            falls = np.exp(-rate[:, :, None] * beyond[None])
            out = out * falls
            if plain is not None:
                plain = plain * falls
        if prior_only.any():  # the prior atom alone: S = 0 from prior_ms on, in every draw
            out[:, prior_only] = np.where(grid < cfg.prior_ms, 1.0, 0.0)
            if plain is not None:
                plain[:, prior_only] = 1.0  # no evidence: never
        return out if plain is None else np.stack([out, plain])

    def draw_survival(self, arm: str, context: str, t_ms: float, rng: np.random.Generator) -> float:
        """One posterior draw of S(t_ms) (see `draw_curve`)."""
        return self.draw_curve(arm, context, rng).at(t_ms)

    def export(self) -> StatsState:
        """The state, copied (a tuple per series that changed since the last export, the
        same object for the others: cheap on the supervisor's thread; the samples are
        immutable; turning it into a file is the caller's, elsewhere)."""
        return StatsState(
            tuple((ctx, self._context_clock.get(ctx, 0)) for ctx in self._arms),
            tuple(
                self._export(arm, ctx, s)
                for ctx, arms in self._arms.items()
                for arm in sorted(arms)
                if (s := self._series.get((arm, ctx))) is not None
            ),
        )

    @staticmethod
    def _export(arm: str, ctx: str, s: _Series) -> SeriesState:
        if s._exported is None:
            s._exported = SeriesState(arm, ctx, tuple(s.samples), tuple(s.clocks), s.total_recorded)
        return s._exported

    def restore(self, state: StatsState) -> None:
        """Replace every sample with `state`'s (its newest max_contexts contexts and
        max_samples per series). A state no `export` could give (a series of an unlisted
        context, clocks out of order or beyond their context's, counts that disagree) is a
        ValueError, and nothing changes."""
        cfg = self.config
        contexts = dict(state.contexts[-cfg.max_contexts :])
        if len(contexts) != len(state.contexts[-cfg.max_contexts :]):
            raise ValueError("statistics: a context is listed twice")
        series: dict[tuple[str, str], _Series] = {}
        for st in state.series:
            if st.context not in contexts:
                if any(c == st.context for c, _ in state.contexts):
                    continue  # a context beyond max_contexts: forgotten
                raise ValueError(f"statistics: {st.arm!r} has samples of an unlisted context")
            if (st.arm, st.context) in series:
                raise ValueError(f"statistics: {st.arm!r} listed twice in {st.context!r}")
            n = len(st.samples)
            if n == 0 or len(st.clocks) != n or st.total_recorded < n:
                raise ValueError(
                    f"statistics: {st.arm!r} in {st.context!r}: {n} samples, "
                    f"{len(st.clocks)} clocks, {st.total_recorded} recorded"
                )
            now = contexts[st.context] if cfg.scope == "context" else st.total_recorded
            clocks = list(st.clocks)
            if (
                clocks[0] < 1
                or clocks[-1] > now
                or any(b < a for a, b in itertools.pairwise(clocks))
            ):
                raise ValueError(
                    f"statistics: {st.arm!r} in {st.context!r}: clocks not in 1..{now} in order"
                )
            k = cfg.max_samples
            series[(st.arm, st.context)] = _Series(
                deque(st.samples, maxlen=k), deque(clocks, maxlen=k), st.total_recorded
            )
        self._series = series
        self._context_clock = dict(contexts)
        self._arms = OrderedDict((c, set()) for c in contexts)
        for arm, ctx in series:
            self._arms[ctx].add(arm)
        for ctx in [c for c, arms in self._arms.items() if not arms]:
            del self._arms[ctx]
            del self._context_clock[ctx]

    def keys(self) -> list[tuple[str, str]]:
        """Every (arm, context) with data."""
        return list(self._series)

    def snapshot(self, times_ms: tuple[float, ...] | None = None) -> dict:
        """Plain data for the API and dashboard:
        {context: {arm: {events, censored, effective_samples, total_recorded, median_ms,
        p95_ms, survival: {"<t_ms>": S}}}}; an infinite quantile is None."""
        ts = self.SNAPSHOT_TIMES_MS if times_ms is None else times_ms
        out: dict[str, dict[str, dict]] = {}
        for (arm, context), s in sorted(self._series.items()):
            shown = s._shown if times_ms is None else None
            if shown is None:
                ev, ce = self.counts(arm, context)
                cur = self.curve(arm, context)
                at = cur.at_many(np.asarray(ts, dtype=float))
                shown = {
                    "events": ev,
                    "censored": ce,
                    "total_recorded": s.total_recorded,
                    "median_ms": _finite_or_none(cur.quantile(0.5)),
                    "p95_ms": _finite_or_none(cur.quantile(0.95)),
                    "survival": {f"{t:g}": round(float(v), 6) for t, v in zip(ts, at, strict=True)},
                }
                if times_ms is None:
                    s._shown = shown
            out.setdefault(context, {})[arm] = {
                **shown,
                "survival": dict(shown["survival"]),
                "effective_samples": round(self.effective_samples(arm, context), 3),
            }
        return {
            "forgetting": self.config.forgetting,
            "max_samples": self.config.max_samples,
            "contexts": out,
        }

    # -- internals -----------------------------------------------------------------------

    def _own_weights(self, s: _Series) -> np.ndarray:
        clocks = self._arrays(s)[2]
        return self.config.forgetting ** (clocks[-1] - clocks)

    def _prior_curve(self) -> SurvivalCurve:
        return SurvivalCurve(np.asarray([self.config.prior_ms]), np.asarray([0.0]))

    @staticmethod
    def _arrays(s: _Series) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(durations, censored, clocks) of the kept samples, oldest first (read-only)."""
        if s._arrays is None:
            n = len(s.samples)
            d = np.fromiter((x.duration_ms for x in s.samples), dtype=float, count=n)
            c = np.fromiter((x.censored for x in s.samples), dtype=bool, count=n)
            k = np.fromiter(s.clocks, dtype=float, count=n)
            for a in (d, c, k):
                a.flags.writeable = False
            s._arrays = (d, c, k)
        return s._arrays


def _finite_or_none(x: float) -> float | None:
    return round(x, 4) if math.isfinite(x) else None
