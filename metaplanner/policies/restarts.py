"""When cutting a run and starting the arm again with a fresh seed pays (issue: work-conserving
races, restarts).

The runtimes of randomised planners are heavy-tailed: most runs of an RRT find the passage
soon, a few wander for ten times as long. A run that has gone on past the time most runs
need is then likelier to go on long than a fresh one (its hazard has fallen), and the
algorithm-portfolio literature's answer is a fixed cutoff (Luby, Sinclair and Zuckerman
1993): cut every run at tau and start again. With S the arm's survival curve and c what a
restart costs (the cancel, the new job's dispatch), the time to a path under cutoff tau has
the survival curve

    S_tau(t) = S(tau)^k S(t - k (tau + c))    for k (tau + c) <= t < k (tau + c) + tau
    S_tau(t) = S(tau)^(k+1)                    in the restart's gap after it,

and the race's expected time capped at the horizon H is the integral of S_tau over [0, H].
The cutoff chosen is the tau that minimises it, kept only when it beats running on by a
margin (RESTART_MIN_GAIN): for a memoryless (exponential) arm a restart never pays, and for
one whose runs all take about the same time it costs a whole run.

Why the horizon is bounded by the evidence: the curve is a censored estimate (a race's losers
are censored at the winner's time), and past the last time at which RESTART_MIN_AT_RISK
samples are still at risk it is flat by construction, which would read as "a long run
never ends" and make every cutoff look good. Both strategies are compared over the informed
range only, so a restart is chosen on what was observed, never on the flat tail.
"""

from __future__ import annotations

import math

import numpy as np

from metaplanner.policies.statistics import SurvivalCurve, kaplan_meier

#: Samples still at risk below which the curve is not trusted (the informed range).
RESTART_MIN_AT_RISK = 8
#: A cutoff is chosen only when it lowers the expected capped time by this fraction.
RESTART_MIN_GAIN = 0.10
#: What one restart costs [ms]: the loser's cancel and the new job's dispatch and start.
RESTART_COST_MS = 2.0
#: No cutoff below this [ms]: each restart is a cancel and a job on the wire.
RESTART_MIN_MS = 5.0


def restart_cutoff(
    durations: np.ndarray,
    censored: np.ndarray,
    weights: np.ndarray,
    horizon_ms: float,
    cost_ms: float = RESTART_COST_MS,
    min_at_risk: int = RESTART_MIN_AT_RISK,
    min_gain: float = RESTART_MIN_GAIN,
) -> float | None:
    """The cutoff [ms] at which a run of this arm should be cut and started again, or None
    when no cutoff beats running on (by `min_gain`) over the informed part of the horizon."""
    d = np.asarray(durations, dtype=float)
    c = np.asarray(censored, dtype=bool)
    w = np.asarray(weights, dtype=float)
    if d.size == 0 or not (math.isfinite(horizon_ms) and horizon_ms > 0):
        return None
    informed = _informed_until(d, w, min_at_risk)
    horizon = min(horizon_ms, informed)
    curve = kaplan_meier(d, c, w)
    # a cutoff that leaves no room for a second run within the horizon changes nothing
    times = curve.times
    candidates = times[(times >= RESTART_MIN_MS) & (times <= (horizon - cost_ms) / 2)]
    if candidates.size == 0:
        return None
    run_on = curve.restricted_mean(horizon)
    costs = capped_time_with_cutoffs(curve, candidates, horizon, cost_ms)
    best = int(np.argmin(costs))
    if costs[best] > (1.0 - min_gain) * run_on:
        return None
    return float(candidates[best])


def capped_time_with_cutoffs(
    curve: SurvivalCurve, cutoffs: np.ndarray, horizon_ms: float, cost_ms: float
) -> np.ndarray:
    """E[min(time to a path, horizon)] [ms] when every run is cut at each of `cutoffs` and
    started again after `cost_ms` (module docstring: the integral of S_tau)."""
    tau = np.asarray(cutoffs, dtype=float)
    cycle = tau + cost_ms
    s_tau = curve.at_many(tau)
    per_run = curve.restricted_means(tau) + cost_ms * s_tau  # one cycle's integral of S_tau
    full = np.floor(horizon_ms / cycle)
    with np.errstate(invalid="ignore", divide="ignore"):  # s_tau = 1: every cycle alike
        geometric = np.where(s_tau < 1.0, (1.0 - s_tau**full) / (1.0 - s_tau), full)
    rest = horizon_ms - full * cycle  # the last, partial cycle
    partial = curve.restricted_means(np.minimum(rest, tau)) + np.maximum(rest - tau, 0.0) * s_tau
    return geometric * per_run + s_tau**full * partial


def _informed_until(d: np.ndarray, w: np.ndarray, min_at_risk: int) -> float:
    """The last time at which at least `min_at_risk` kept samples are at risk (counted, not
    weighted: forgetting says how recent a run is, not whether it was seen)."""
    kept = np.sort(d[w > 0])[::-1]
    return float(kept[min_at_risk - 1]) if kept.size >= min_at_risk else 0.0
