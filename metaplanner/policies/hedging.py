"""The hedging objective: the EXPECTED probability of a path by the deadline under the
uncertainty of the estimates (SamPP equation 2, averaged).

Why the expectation and not equation 2 on one curve per arm: with a single survival curve per
arm, 1 - P = prod_i S_i(T)^{n_i} is log-linear in the counts n_i, so its maximum always puts
every core on the arm with the smallest S_i(T): it can never prefer racing *different* arms.
What makes different arms worth racing (the paper's Fig. 9) is not knowing which regime a query
is in, or how good an arm really is. Averaged over draws d of the curves (posterior draws,
and the regimes the query may belong to),

    P(n) = 1 - E_d[ prod_i S_i^d(T)^{n_i} ],

two instances of one arm fail together in the draws where that arm is bad, while two different
arms fail together only where both are: by Jensen E[S^2] >= E[S]^2, so the expectation values
diversity exactly as much as the evidence disagrees, and no more (with sharp evidence it is
equation 2 again). P(n) is monotone submodular in the multiset n (adding job j gains
E_d[prod * (1 - S_j^d)], which shrinks as the multiset grows), so for many cores the greedy
multiset is within 1 - 1/e of the best; for few cores every multiset is scored (2 cores and
6 candidates: 27 of them, one vectorised product).

The tie-breaks (adaptive's `rank_quantile`) are the time by which the race has a path with
probability q (`quantile_times`) and the expected race time capped at the deadline,
E_d[integral_0^T prod S^d], on a geometric time grid (the times that matter span three
decades below a 1 s deadline).
Nothing here does I/O.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import TYPE_CHECKING

import numpy as np

from metaplanner.policies import kernels

if TYPE_CHECKING:
    from metaplanner.policies.statistics import TimeToSolutionStats

#: Points of the time grid the expected race time is integrated on (AdaptiveConfig.grid_points):
#: 7.5 % apart from GRID_FIRST to the deadline.
GRID_POINTS = 96
#: The grid's first point after 0, as a fraction of the deadline.
GRID_FIRST = 1e-3
#: S values are clipped to this before taking logs (S = 0 stays 0 to within 1e-300).
_S_FLOOR = 1e-300


@dataclass(frozen=True)
class Outlook:
    """Draws of every candidate's survival curve on a grid from 0 to the deadline.

    keys: the candidates' statistics keys. grid: (G,) times [ms], grid[-1] = deadline.
    log_s: (D, K, G) log S of draw d, candidate k at grid time g. weights: (D,), summing to 1.
    evidence: the same draws without the optimistic prior atom (statistics'
    draw_survival_grids with evidence), when asked for: what the data alone favour.
    """

    keys: tuple[str, ...]
    grid: np.ndarray
    log_s: np.ndarray
    weights: np.ndarray
    evidence: Outlook | None = None

    def score(self, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For allocations given as counts (A, K): the expected P(path by the deadline) (A,)
        and the expected race time capped at the deadline [ms] (A,)."""
        return self.summary(self.no_path(counts))

    def summary(self, p_none: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`score` from the allocations' `no_path` curves (A, G)."""
        return 1.0 - p_none[:, -1], p_none[:, :-1] @ np.diff(self.grid)

    def until(self, t_ms: float) -> Outlook:
        """The same draws on the grid cut at t_ms > 0, which becomes its last point (log S
        interpolated there): a refill's horizon is the time its race has left."""
        g = self.grid
        if t_ms >= g[-1]:
            return self
        m = int(np.searchsorted(g, t_ms, side="left"))  # g[m - 1] < t_ms <= g[m] (g[0] = 0)
        frac = (t_ms - g[m - 1]) / (g[m] - g[m - 1])
        lo, hi = self.log_s[:, :, m - 1], self.log_s[:, :, m]
        last = (lo + frac * (hi - lo))[:, :, None]
        return Outlook(
            self.keys,
            np.append(g[:m], t_ms),
            np.concatenate([self.log_s[:, :, :m], last], axis=2),
            self.weights,
        )

    @cached_property
    def survival(self) -> np.ndarray:
        """exp(log_s) (D, K, G), once per outlook: every allocation scored on it."""
        return np.exp(self.log_s)

    def no_path(self, counts: np.ndarray) -> np.ndarray:
        """(A, G): the expected P(no path yet) of each allocation at each grid time."""
        return kernels.no_path(np.asarray(counts, dtype=float), self.survival, self.weights)


def quantile_times(p_none: np.ndarray, grid: np.ndarray, level: float) -> np.ndarray:
    """Per row of p_none (A, G), non-increasing in g: the first time its P(path) = 1 - p_none
    reaches `level` [ms], interpolated on `grid`; grid[-1] where it never does."""
    reached = 1.0 - p_none >= level
    g = np.argmax(reached, axis=1)  # the first grid time that reaches it
    before = np.maximum(g - 1, 0)
    rows = np.arange(p_none.shape[0])
    p0, p1 = 1.0 - p_none[rows, before], 1.0 - p_none[rows, g]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(p1 > p0, (level - p0) / (p1 - p0), 1.0)
    t = grid[before] + np.clip(frac, 0.0, 1.0) * (grid[g] - grid[before])  # g = 0: grid[0]
    return np.where(reached.any(axis=1), t, grid[-1])


def with_fallback(look: Outlook, query: int, solves: Sequence[int], miss_ms: float) -> Outlook:
    """The roadmap query's curves as the curves of its core. A query that misses ends early
    (`miss_ms`, typically a few ms) and the races give its core the next job at once (race
    step 7, the refill): in the draws, the solve arm of the shortest expected time starts
    there. So S'(t) = S_Q(t) - m (1 - S_b(t - miss_ms)) with m = S_Q(T), the draw's miss
    probability. Scored as a job that holds its core to the deadline, a map that answers 7
    queries in 10 within 2 ms but misses the rest lost the core to a second solve run on the
    expected race time: its flat tail counted as a core idle to the deadline."""
    if not solves or not math.isfinite(miss_ms):
        return look
    singles = np.zeros((len(solves), len(look.keys)), dtype=int)
    singles[np.arange(len(solves)), list(solves)] = 1
    b = solves[int(np.argmin(look.score(singles)[1]))]
    s = look.survival
    s_q, s_b = s[:, query, :], s[:, b, :]
    miss = s_q[:, -1:]
    later = _shifted(look.grid, s_b, miss_ms)
    fell = np.maximum(s_q - miss * (1.0 - later), _S_FLOOR)
    log_s = look.log_s.copy()
    log_s[:, query, :] = np.log(fell)
    plain = look.evidence
    if plain is not None:
        plain = with_fallback(plain, query, solves, miss_ms)
    seeded = s.copy()
    seeded[:, query, :] = fell
    return _seeded(Outlook(look.keys, look.grid, log_s, look.weights, plain), seeded)


def _shifted(grid: np.ndarray, rows: np.ndarray, delay_ms: float) -> np.ndarray:
    """Each row of curves on `grid` (D, G), started delay_ms later: row(t - delay_ms), 1
    before it starts (np.interp's left=1 for every row at once)."""
    x = grid - delay_ms
    j = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, grid.size - 2)
    frac = np.clip((x - grid[j]) / (grid[j + 1] - grid[j]), 0.0, 1.0)
    out = rows[:, j] + frac * (rows[:, j + 1] - rows[:, j])
    out[:, x < grid[0]] = 1.0
    return out


@lru_cache(maxsize=64)
def time_grid(deadline_ms: float, points: int = GRID_POINTS) -> np.ndarray:
    """0, then geometric from GRID_FIRST x deadline to the deadline (`points` in all).
    Read-only: one array per deadline, kept (a client keeps to a few deadlines)."""
    grid = np.concatenate(([0.0], np.geomspace(GRID_FIRST * deadline_ms, deadline_ms, points - 1)))
    grid.flags.writeable = False
    return grid


def outlook(
    stats: TimeToSolutionStats,
    keys: Sequence[str],
    contexts: Sequence[tuple[str, float]],
    deadline_ms: float,
    draws: int,
    rng: np.random.Generator | None,
    nested: bool = False,
    prior_weight: float | None = None,
    hazard_tail: bool = False,
    grid_points: int = GRID_POINTS,
    evidence: bool = False,
) -> Outlook:
    """`draws` joint draws of the candidates' curves, split over the contexts by weight (at
    least one each). rng None: the point estimates, one draw per context (no uncertainty).
    nested: the contexts are one chain, narrowest first (a query's contexts, shrunk toward the
    pooled one): a candidate with no samples in a context is drawn from the first broader
    context that has some (its best knowledge there), not from the optimistic prior, which
    would make every new configuration re-explore every arm; the broadest context keeps the
    prior (exploration as before). Without it the contexts are alternative regimes, each on
    its own evidence. prior_weight: the optimistic prior atom's weight in the draws (None: the
    statistics' own); hazard_tail: the draws' tails (statistics.draw_survival_grids);
    grid_points: the time grid's size; evidence: also the same draws without the prior atom
    (`Outlook.evidence`; with rng None, the point estimates serve as both)."""
    grid = time_grid(deadline_ms, grid_points)
    blocks, plain, weights = [], [], []
    names = [c for c, _ in contexts]
    for i, (ctx, w) in enumerate(contexts):
        if nested:
            where = [
                next((c for c in names[i:-1] if stats.has_data(k, c)), names[-1]) for k in keys
            ]
        else:
            where = [ctx] * len(keys)
        if rng is None:
            n = 1
            block = np.asarray(
                [stats.curve(k, c).at_many(grid) for k, c in zip(keys, where, strict=True)]
            )[None]
            seen = block
        else:
            n = max(1, round(draws * w))
            drawn = stats.draw_survival_grids(
                list(zip(keys, where, strict=True)),
                grid,
                n,
                rng,
                prior_weight,
                hazard_tail,
                evidence,
            )
            block, seen = (drawn[0], drawn[1]) if evidence else (drawn, drawn)
        blocks.append(block)
        if evidence:
            plain.append(seen)
        weights += [w / n] * n
    wts = np.asarray(weights)
    wts = wts / wts.sum()
    ev = _of_survival(tuple(keys), grid, np.concatenate(plain), wts) if evidence else None
    return _of_survival(tuple(keys), grid, np.concatenate(blocks), wts, ev)


def _of_survival(
    keys: tuple[str, ...],
    grid: np.ndarray,
    s: np.ndarray,
    weights: np.ndarray,
    evidence: Outlook | None = None,
) -> Outlook:
    """The outlook of drawn curves S (D, K, G), which it keeps as its `survival`."""
    s = np.maximum(s, _S_FLOOR)
    return _seeded(Outlook(keys, grid, np.log(s), weights, evidence), s)


def _seeded(look: Outlook, s: np.ndarray) -> Outlook:
    """`look` with its cached exp(log_s) set to `s`, known already (no exp to take again)."""
    look.__dict__["survival"] = s
    return look


def multisets(n_options: int, size: int, limited: Sequence[int] = ()) -> np.ndarray:
    """Every multiset of `size` items out of n_options as counts (A, n_options); an option
    in `limited` appears at most once (a roadmap query: the same map answers the same).
    Read-only: one array per shape, kept (every decision asks for the same few)."""
    return _multisets(n_options, size, tuple(sorted(set(limited))))


@lru_cache(maxsize=64)
def _multisets(n_options: int, size: int, limited: tuple[int, ...]) -> np.ndarray:
    rows = []
    for combo in itertools.combinations_with_replacement(range(n_options), size):
        c = np.bincount(np.asarray(combo, dtype=int), minlength=n_options)
        if all(c[i] <= 1 for i in limited):
            rows.append(c)
    out = np.asarray(rows, dtype=int).reshape(-1, n_options)
    out.flags.writeable = False
    return out


def n_multisets(n_options: int, size: int) -> int:
    return math.comb(n_options + size - 1, size)


def point_prediction(
    stats: TimeToSolutionStats, keys: Sequence[str], contexts: Sequence[tuple[str, float]], t: float
) -> float:
    """P(path by t) of running one instance of each key, from the point estimates (for a
    policy that does not predict itself; microseconds: the curves are cached)."""
    p_none = 0.0
    for ctx, w in contexts:
        p_none += w * math.prod(stats.survival(k, ctx, t) for k in keys)
    return 1.0 - p_none
