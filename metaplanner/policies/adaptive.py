"""The adaptive policy: SamPP 6.7's "advanced adaptive OR-parallelization", deciding on the
hedging objective (policies/hedging.py): the expected P(path by the deadline) over posterior
draws of every candidate's survival curve, and over the regimes the query may be in."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from metaplanner.policies.base import AllocationRequest, Job, JobOutcome, PolicyBase
from metaplanner.policies.hedging import (
    GRID_POINTS,
    Outlook,
    multisets,
    n_multisets,
    outlook,
    quantile_times,
    with_fallback,
)
from metaplanner.policies.restarts import RESTART_MIN_AT_RISK, restart_cutoff

if TYPE_CHECKING:
    from metaplanner.policies.statistics import TimeToSolutionStats

log = logging.getLogger(__name__)

#: The roadmap query's misses whose durations estimate when its core is refilled.
MISS_WINDOW = 32
#: An arm's restart cutoff is found again once its series has a quarter more samples than it
#: was found from, at least the first and at most the second of these many: the search (a
#: Kaplan-Meier curve and the capped time at each candidate cutoff) was a quarter of a
#: decision's cost, redone on every decision for a cutoff that moves as slowly as its curve.
CUTOFF_REFRESH_SAMPLES = (8, 64)
#: Cutoffs kept (an arm per context and deadline; the least recently found go first).
CUTOFF_CACHE = 256
#: The cutoff cache's key for every arm's samples pooled (an arm with too few of its own).
POOLED_ARMS = "*"
#: Requests whose latest decision's outlook is kept for the refills (query-aware contexts
#: make a request per kind of query; the least recently decided goes first).
REFILL_BASES = 64


@dataclass(frozen=True)
class AdaptiveConfig:
    """Knobs of the adaptive policy (all have defaults; `adaptive:key=value,...` sets them).

    explore_every: forced-exploration floor [races]: a candidate (single-query arm, or the
        roadmap query when ready) not run in this many races of the pooled context gets
        one core of the next decision's first race (the stalest one, one per decision). 0
        disables the floor. 75: the floor once counted decisions, and 25 of them were ~70
        races (one decision drawn ahead serves several); counted in races, 25 made it
        worse on vishard10-two-walls switching (race-bench --runs 3, seed 1: p95 25.7
        against 13.2 ms at 75, 1.95 [1.65, 2.24]) and about the same on the other five
        solvable target rows (ratios 0.82-1.14).
    p_tolerance: allocations whose expected P(path within T) is within this of the best are
        tie-broken by the race's time to a path with probability rank_quantile (then by
        more distinct arms).
    grow_loss: a core goes to roadmap growth whenever that lowers P by at most this much.
    roadmap_payoff: ... or when roadmap_payoff x (gain in P a ready roadmap's query would
        bring) >= that loss: a finished map serves many queries, so its per-query gain is
        weighed against the per-query cost of building it.
    thompson: True = decide on posterior draws of the curves; False = on the point estimates
        (equation 2 as printed; it cannot hedge and it can starve arms: for comparison).
    draws: posterior draws the expectation averages over (1 = plain Thompson sampling: one
        draw, equation 2 on it). 24 keeps the decision's spread of P under ~0.02 at about
        1.5 ms (3-4.5 ms before its inner loops were compiled, policies/kernels.py), which
        the decisions thread draws ahead of the races. Fewer are cheaper (12 draws on a
        48-point grid: 1.0 ms) and, without a roadmap, chose as well
        (replay-bench on dfl-door-narrow and scara-door tables: pooled p95 within +-0.2 ms),
        but on vishard10-two-walls random, where the roadmap's share decides, 12 draws on 48
        points sent fewer races to the map (121 against 207 of 300 won by its queries) and
        its p95 was 24.8 against 17.7 ms (race-bench --runs 3, ratio 1.40 [1.18, 1.97]).
    max_enumerated: score every multiset of jobs up to this many; above, build it greedily
        (the objective is submodular, see hedging.py).
    query_aware: True = estimate from the query's own context (this scene configuration and
        kind of query, race/contexts.py) shrunk toward the broader ones as its evidence
        allows; False (default) = from the pooled context alone (every query of the scenario
        alike). Off by default because it has not paid yet: on race-bench's random and
        switching streams of dfl-door-narrow, scara-door and scara-door-many (40 queries
        each) it solved the same queries and was slower at the median or p95 on most of
        them (the evidence split over more contexts is explored again in each).
    cautious_start: True (default) = while arms are untried, a race keeps an arm that has
        solved beside the untried ones, and no core grows the roadmap (every P compared is
        then the optimistic prior's); False = the untried arms first, on every core (the
        behaviour before, for comparison).
    grow_outlook: True (default) = a core grows the roadmap only when the map will be ready
        in time to save more than the growth costs (the request's outlook, `_growth_pays`);
        False = the P rules alone (the behaviour before, for comparison).
    explore_weight: the optimistic prior atom's weight in the posterior draws, in samples:
        how strongly an arm whose evidence has aged is drawn as if it solved at once, beside
        the `explore_every` floor. 0.25 (default) against the statistics' one pseudo-sample:
        race-bench, the random and switching streams of dfl-door-narrow, scara-door,
        scara-door-many and vishard10-two-walls, 100 queries, seeds 6-8: p95 (or p50 where
        p95 is the deadline) lower on 7 of 8 scenario-stream pairs in 2 or 3 of the 3 seeds,
        about the same on vishard10's random stream; with 1.0 an arm aged below one sample
        raced on both cores and the one the evidence backed on neither.
    restarts: True (default) = a solve job whose arm's runtimes are heavy-tailed enough is cut
        at the cutoff that minimises the expected time to a path and started again with a
        fresh seed (policies/restarts.py; judged on the informed part of the arm's curve
        only); the cutoffs go with the decision (`restart_ms`). False = every run goes on to
        its end.
    query_fallback: True (default) = a roadmap query is scored with the solve its core gets
        when it misses (hedging.with_fallback), after the upper quartile of its last
        MISS_WINDOW misses' durations in the pooled context (none yet: as a job that holds its
        core to the deadline); False = as a job that holds its core to the deadline.
    rank_quantile: what breaks the tie between allocations of about the same P: q in (0, 1)
        = the time by which they have a path with probability q (0.95 by default: the p95
        the benchmarks judge), which a slow tail weighs on where the mean barely moves; 0 =
        their expected race time capped at the deadline. Default since its decisions got
        cheap (policies/kernels.py): race-bench dfl-door-narrow scara-door
        vishard10-two-walls --stream switching --runs 3, seed 1, p95 of 0 over 0.95's: 1.01
        [0.89, 1.08], 1.10 [1.01, 1.25], 1.31 [1.01, 1.68] (and on the eight target rows
        before, lower with 0.95 on five, higher on one).
    grid_points: points of the time grid the curves are drawn and scored on, 0 to the deadline
        (hedging.GRID_POINTS, 96 by default: 7.5 % apart; see `draws` for 48).
    hazard_tail: True (default) = beyond an arm's last observation its drawn curves fall at
        the arm's own observed hazard, shrunk toward the decision's arms' pooled hazard (one
        solve's worth, statistics.TAIL_PRIOR_EVENTS); False = flat to the deadline: an arm
        whose longest run was censored at an incumbent's fast time reads as never solving
        after it. A roadmap query races beside a fast arm, which censors it whenever it wins:
        with flat tails a map that had answered 4 of its 7 queries in 4-8 ms lost its core
        to an arm of median 14 ms (test_policies). On race-bench p95 it measured even (twelve
        target-row A/Bs of --runs 3 in one stop, adaptive over hazard_tail: 0.84-1.22,
        geometric mean ~1.01; 1.14 and 1.16 on vishard10-two-walls in the stop before).
    explore_once: True (default) = a decision that the optimistic prior or the exploration
        floor steered off what the evidence alone favours (the same draws without the prior
        atom) explores in the first race that takes it; the races that reuse it before the
        decisions thread draws the next (race/decisions.py: one decision served 4-15 races
        in a row under a closed loop) get the evidence's allocation (`reuse_jobs`). False =
        every race that takes it repeats the exploration.
    explore_beside_favourite: True (default) = a race the optimistic prior steers off the
        evidence keeps, on one core, the job the evidence alone backs most on a single core,
        and explores on the others: on vishard10-two-walls random an exploring race put its
        two cores on RRT-vis and RRT-cla, both proven but heavy-tailed there, and timed out
        on a query the evidence's BiRRT-vis solves in tens of ms. False = the exploring
        decision may leave the favourite out. On race-bench's p95 it measured even (six
        solvable target rows, seeds 1 and 2, --runs 3: on over off from 0.72 to 2.02,
        geometric mean 1.03, each run's p95 moving 20-60 % within a row).
    """

    explore_every: int = 75
    p_tolerance: float = 0.005
    grow_loss: float = 0.02
    roadmap_payoff: float = 2.0
    thompson: bool = True
    draws: int = 24
    grid_points: int = GRID_POINTS
    max_enumerated: int = 256
    query_aware: bool = False
    cautious_start: bool = True
    grow_outlook: bool = True
    explore_weight: float = 0.25
    hazard_tail: bool = True
    rank_quantile: float = 0.95
    restarts: bool = True
    query_fallback: bool = True
    explore_once: bool = True
    explore_beside_favourite: bool = True

    def __post_init__(self) -> None:
        if self.explore_every < 0:
            raise ValueError(f"explore_every must be >= 0, got {self.explore_every!r}")
        for n in ("p_tolerance", "grow_loss", "roadmap_payoff"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{n} must be finite and >= 0, got {v!r}")
        w = self.explore_weight
        if not (math.isfinite(w) and w > 0):
            raise ValueError(f"explore_weight must be finite and > 0, got {w!r}")
        if not 8 <= self.grid_points <= 1000:
            raise ValueError(f"grid_points must be in [8, 1000], got {self.grid_points!r}")
        if not 1 <= self.draws <= 1000:
            raise ValueError(f"draws must be in [1, 1000], got {self.draws!r}")
        if not (math.isfinite(self.rank_quantile) and 0 <= self.rank_quantile < 1):
            raise ValueError(f"rank_quantile must be in [0, 1), got {self.rank_quantile!r}")
        if self.max_enumerated < 1:
            raise ValueError(f"max_enumerated must be >= 1, got {self.max_enumerated!r}")

    @classmethod
    def parse(cls, text: str) -> AdaptiveConfig:
        """`key=value[,key=value...]`; unknown keys are errors listing the valid ones."""
        types = {f.name: f.type for f in fields(cls)}
        kwargs: dict[str, object] = {}
        for item in filter(None, (s.strip() for s in text.split(","))):
            key, sep, value = item.partition("=")
            key = key.strip()
            if not sep or key not in types:
                raise ValueError(
                    f"adaptive option {item!r}: expected KEY=VALUE with KEY one of "
                    f"{', '.join(types)}"
                )
            kind = types[key]
            v = value.strip()
            try:
                if kind == "bool":
                    if v.lower() not in ("true", "false"):
                        raise ValueError
                    kwargs[key] = v.lower() == "true"
                elif kind == "int":
                    kwargs[key] = int(v)
                else:
                    kwargs[key] = float(v)
            except ValueError:
                raise ValueError(f"adaptive option {key}: cannot read {v!r} as {kind}") from None
        return cls(**kwargs)  # type: ignore[arg-type]


@dataclass(frozen=True)
class _Evidence:
    """Per candidate: no sample yet in the contexts estimated from (untried), and at least
    one solved run there (proven)."""

    untried: np.ndarray
    proven: np.ndarray


@dataclass(frozen=True)
class _Basis:
    """What a refill ranks on: its request's latest decision's candidates, outlook and
    evidence. The refill runs on the races' thread while the race is open, often with a
    solve's path waiting behind it: drawing the outlook again there cost it ~2.5 ms of
    Python, more than a race on dfl-door-narrow; the decision's draws, cut at the time left
    (`Outlook.until`), lag the statistics by one decision, as every decision drawn ahead
    does."""

    cands: tuple[Job, ...]
    look: Outlook
    evidence: _Evidence


@dataclass(frozen=True)
class _Scored:
    counts: tuple[int, ...]
    p: float  # expected P(path by the deadline)
    expected_ms: float  # expected race time capped at the deadline


class AdaptivePolicy(PolicyBase):
    """Maximise the expected P(path within T) = 1 - E_d[prod_k S_k^d(T)^{n_k}] (hedging.py)
    over the multisets of jobs for the cores.

    Candidates: each single-query arm as a solve (any number of instances: equal arms get
    different seeds) and, when the roadmap is ready, one roadmap query (at most one: a query
    on the same map is deterministic). Ties (within `p_tolerance` of the best P): the race's
    time to a path with probability `rank_quantile` (0.95), then its expected time capped at
    T, then a race that keeps an arm which has solved before (the
    untried arms are explored beside a known one, not instead of it: on vishard10 a second
    query that raced the two untried RRTs timed out where the proven BiRRT-vis solves in
    50 ms), then more distinct untried arms, more distinct arms, at random.
    Exploration: the draws include the statistics' optimistic prior atom, whose share grows
    back as an arm's evidence ages (context-scoped forgetting), so an arm not run for a while
    gains expected value until it is tried again; plus the `explore_every` floor. An exploring
    race keeps on one core the job the evidence alone backs most (`explore_beside_favourite`).
    A cold start (no data) sees every arm as certain to solve at once and races distinct arms.
    Roadmap share (roadmap not ready, >= 2 cores, every arm tried: before that each P is the
    optimistic prior's and growing would leave the query to an untried arm alone): with
    P_full the best P on all cores,
    P_minus on one core fewer and P_ready the best P on one core fewer plus a roadmap query,
    one core grows the roadmap iff P_full - P_minus <= grow_loss, or
    roadmap_payoff * (P_ready - P_full) >= P_full - P_minus; and, when the request says how
    much growth the map still needs and how many queries it would then serve, iff the time
    the ready map saves over those queries is at least the time the growth costs the races
    until then (`_growth_pays`; with deadlines far beyond the arms'
    times every P is about 1 and the P rule alone grew the map in every race).
    `last_decision` (plain data) holds the jobs, `predicted_p_deadline`, `expected_ms`.
    """

    decides_ahead = True  # posterior draws and the multisets' scores: milliseconds of numpy
    #: its refill reads the decisions' outlooks, replaced whole, and the races' statistics
    #: (race/decisions.py): it need not wait while the decisions thread draws
    refill_locks = False

    def __init__(self, config: AdaptiveConfig | None = None) -> None:
        self.config = config or AdaptiveConfig()
        self.name = "adaptive"
        self.query_aware = self.config.query_aware
        # per pooled context, the races observed (the floor's clock)
        self._races: dict[str, int] = {}
        self._last_run: dict[str, dict[str, int]] = {}
        # per pooled context, the latest roadmap-query misses' durations [ms]; a tuple
        # replaced whole (the races' refills read it beside the decisions' thread)
        self._misses: dict[str, tuple[float, ...]] = {}
        # by _basis_key and deadline, the least recently decided first
        self._bases: dict[tuple[object, ...], _Basis] = {}
        # (arm, context, deadline) -> (its series' recorded count, cutoff or None)
        self._cutoff_cache: dict[tuple[str, str, float], tuple[int, float | None]] = {}
        self.last_decision: dict[str, object] = {}
        #: the jobs for the races that reuse the last decision (explore_once; None: its own)
        self.reuse_jobs: tuple[Job, ...] | None = None

    def observe(self, req: AllocationRequest, outcomes: Sequence[JobOutcome]) -> None:
        """A race ran: the `explore_every` floor counts it and the jobs it really ran (a
        decision drawn ahead serves several races, some with its `reuse_jobs`: counted at
        the decision, the floor came round once in ~70 races instead of 25)."""
        self._note_run(req.pooled_context, [o.job for o in outcomes])
        for o in outcomes:
            if o.job.kind == "roadmap_query" and o.status == "failed":
                old = self._misses.get(req.pooled_context, ())
                self._misses[req.pooled_context] = (*old[-(MISS_WINDOW - 1) :], o.duration_ms)

    # -- the decision ----------------------------------------------------------------------
    def allocate(
        self, req: AllocationRequest, stats: TimeToSolutionStats, rng: np.random.Generator
    ) -> list[Job]:
        cfg = self.config
        self.reuse_jobs = None
        if not req.arms:  # only a ready roadmap (the request guarantees one)
            assert req.roadmap_arm is not None
            jobs = [Job("roadmap_query", req.roadmap_arm)]
            jobs += [Job("roadmap_grow", req.roadmap_arm)] * (req.cores - 1)
            self.last_decision = {"jobs": [str(j) for j in jobs]}
            return jobs
        cands = self._candidates(req)
        look = self._outlook(req, cands, stats, rng)
        evidence = self._evidence(req, cands, stats)
        self._keep_basis(req, _Basis(tuple(cands), look, evidence))
        n = len(req.arms)
        q = n if req.roadmap_arm else None
        decision: dict[str, object] = {"roadmap_grow": False}
        grow = False
        ready_q = q if req.roadmap_ready else None  # the map's query races once it is ready
        plain = self._plain_best(look, req.cores, ready_q, evidence, rng, n)
        best = self._best(look, req.cores, ready_q, evidence, rng, n)
        best = self._beside_favourite(look, best, plain, ready_q, evidence, rng, n)
        if not req.roadmap_ready:
            # while an arm is untried, every P compared here is the optimistic prior's (1):
            # growing would leave the query to one untried arm on one core
            untried_arms = cfg.cautious_start and bool(evidence.untried[:n].any())
            if q is not None and req.cores >= 2 and not untried_arms:
                minus = self._best(look, req.cores - 1, None, evidence, rng, n)
                with_query = np.asarray(minus.counts)
                with_query[q] += 1
                p_ready = float(look.score(with_query)[0][0])
                loss, gain = best.p - minus.p, p_ready - best.p
                grow = loss <= cfg.grow_loss or cfg.roadmap_payoff * gain >= loss
                decision.update(grow_loss=loss, ready_gain=gain)
                if grow and cfg.grow_outlook:
                    t_ready = float(look.score(with_query)[1][0])
                    grow = _growth_pays(req, best.expected_ms, minus.expected_ms, t_ready, decision)
                decision.update(roadmap_grow=grow)
                if grow:
                    best = minus
        jobs = _jobs(best.counts, cands)
        if grow:
            assert req.roadmap_arm is not None
            jobs.append(Job("roadmap_grow", req.roadmap_arm))
        forced = self._explore(req, jobs, cands, look, rng)
        p, t = (float(v[0]) for v in look.score(_counts(jobs, cands)))
        decision.update(
            jobs=[str(j) for j in jobs],
            predicted_p_deadline=round(p, 6),
            expected_ms=round(t, 3),
            forced_exploration=forced,
            draws=len(look.weights),
            contexts={c: round(w, 3) for c, w in self._contexts(req, stats)},
        )
        if not grow:
            self._plan_reuse(jobs, cands, look, plain, decision)
        miss = self._miss_ms(req)
        if miss is not None and req.roadmap_arm:
            decision["query_miss_ms"] = round(miss, 3)
        if cfg.restarts:
            cutoffs = self._cutoffs(req, stats)
            if cutoffs:
                decision["restart_ms"] = cutoffs
        self.last_decision = decision
        if forced:
            log.debug("adaptive: forced exploration of %s in context %s", forced, req.context)
        return jobs

    def refill(
        self,
        req: AllocationRequest,
        running: Sequence[Job],
        ended: Job,
        stats: TimeToSolutionStats,
        rng: np.random.Generator,
    ) -> Job | None:
        """The job that adds the most expected P to those still running, with the time left
        (`req.deadline_ms`) as the horizon for all (the running ones are scored as if they
        started now: a cautious simplification, their progress so far is not credited). A
        roadmap query that just ended is not offered again (the same map gives the same
        answer); a solve arm is (a new seed is a new draw)."""
        if not req.arms:
            return None
        basis = self._basis(req)
        if basis is None:  # no decision of this request yet (a refill of a cheap inline one)
            cands = self._candidates(req)
            basis = _Basis(
                tuple(cands),
                self._outlook(req, cands, stats, rng),
                self._evidence(req, cands, stats),
            )
        cands, look, evidence = list(basis.cands), basis.look.until(req.deadline_ms), basis.evidence
        base = _counts(list(running), cands)[0]
        options = []
        for k, job in enumerate(cands):
            if job.kind == "roadmap_query" and (
                not req.roadmap_ready or base[k] >= 1 or job == ended
            ):
                continue
            c = base.copy()
            c[k] += 1
            options.append((k, c))
        if not options:
            return None
        best = self._rank(look, np.asarray([c for _, c in options]), evidence, rng)
        k = next(k for k, c in options if tuple(c) == best.counts)
        return cands[k]

    # -- parts -----------------------------------------------------------------------------
    def _plan_reuse(
        self,
        jobs: Sequence[Job],
        cands: Sequence[Job],
        look: Outlook,
        plain: _Scored | None,
        decision: dict[str, object],
    ) -> None:
        """explore_once: where the evidence alone (`plain`: the draws without the prior atom)
        favours other jobs than the decision's, those are the reusing races' (`reuse_jobs`,
        and `reused` in the decision, scored on the decision's draws). Not before an arm has
        solved (a cold start explores in every race) nor where the map's growth was chosen."""
        if plain is None or not self.config.explore_once:
            return
        counts = np.asarray(plain.counts)[None, :]
        if np.array_equal(counts, _counts(jobs, cands)):
            return
        self.reuse_jobs = tuple(_jobs(plain.counts, cands))
        p, t = (float(v[0]) for v in look.score(counts))
        decision["reused"] = {
            "jobs": [str(j) for j in self.reuse_jobs],
            "predicted_p_deadline": round(p, 6),
            "expected_ms": round(t, 3),
        }

    def _beside_favourite(
        self,
        look: Outlook,
        best: _Scored,
        plain: _Scored | None,
        query: int | None,
        evidence: _Evidence,
        rng: np.random.Generator,
        n_solve: int,
    ) -> _Scored:
        """explore_beside_favourite: `best` (of two cores or more) where it has the
        favourite, the job of `plain` (the evidence's own best allocation) that the evidence
        backs most alone; else the favourite plus the best of the other cores beside it,
        scored on `look` (with the prior)."""
        cores = sum(best.counts)
        if not self.config.explore_beside_favourite or plain is None or cores < 2:
            return best
        assert look.evidence is not None  # plain was found on it
        ks = np.flatnonzero(plain.counts)
        alone = np.zeros((len(ks), len(plain.counts)), dtype=int)
        alone[np.arange(len(ks)), ks] = 1
        fav = int(np.argmax(self._rank(look.evidence, alone, evidence, rng).counts))
        if best.counts[fav] > 0:
            return best
        rest = self._best(look, cores - 1, None if fav == query else query, evidence, rng, n_solve)
        counts = np.asarray(rest.counts)
        counts[fav] += 1
        return self._rank(look, counts[None, :], evidence, rng)

    def _plain_best(
        self,
        look: Outlook,
        cores: int,
        query: int | None,
        evidence: _Evidence,
        rng: np.random.Generator,
        n_solve: int,
    ) -> _Scored | None:
        """The best allocation of the draws without the prior atom (explore_once's outlook),
        once an arm has solved (before, no evidence backs anything); None without."""
        if look.evidence is None or not evidence.proven.any():
            return None
        best = self._best(look.evidence, cores, query, evidence, rng, n_solve)
        return best if best.p > 0.0 else None

    def _keep_basis(self, req: AllocationRequest, basis: _Basis) -> None:
        """Replaced whole (the races' thread reads it beside the decisions thread)."""
        _put_newest(self._bases, (*_basis_key(req), req.deadline_ms), basis, REFILL_BASES)

    def _basis(self, req: AllocationRequest) -> _Basis | None:
        """The basis of the shortest deadline that covers the refill's time left."""
        want, left = _basis_key(req), req.deadline_ms
        fits = [
            (k[-1], b) for k, b in list(self._bases.items()) if k[:-1] == want and k[-1] >= left
        ]
        return min(fits, key=lambda f: f[0])[1] if fits else None

    def _cutoffs(self, req: AllocationRequest, stats: TimeToSolutionStats) -> dict[str, float]:
        """Each arm's restart cutoff [ms] where one pays within the request's deadline, from
        the narrowest of the request's contexts that has its samples (for the refills too,
        whichever arm they run); found again as CUTOFF_REFRESH_SAMPLES says. An arm with
        fewer than RESTART_MIN_AT_RISK samples there (untried, or run only in a few races)
        gets the cutoff of every arm's samples pooled, in the pooled context: a run of an
        arm nothing is known of is taken for a run of the portfolio's. Without it a cold
        start's race of two such arms ran to its deadline: on vishard10 a second race
        anchored on RRT-cla, which had won the first, timed out beside an untried RRT-vis,
        where every other policy solved that query in 20 ms."""
        out = {}
        pooled: tuple[float | None] | None = None  # found when first needed
        for arm in req.arms:
            ctx = next((c for c in (req.context, *req.fallbacks) if stats.has_data(arm, c)), None)
            if ctx is not None and sum(stats.counts(arm, ctx)) >= RESTART_MIN_AT_RISK:
                tau = self._cutoff(
                    (arm, ctx, req.deadline_ms),
                    stats.recorded(arm, ctx),
                    lambda a=arm, c=ctx: stats.observations(a, c),
                    req.deadline_ms,
                )
            else:
                if pooled is None:
                    pooled = (self._pooled_cutoff(req, stats),)
                tau = pooled[0]
            if tau is not None:
                out[arm] = round(tau, 3)
        return out

    def _pooled_cutoff(self, req: AllocationRequest, stats: TimeToSolutionStats) -> float | None:
        ctx = req.pooled_context

        def observations() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            parts = [stats.observations(a, ctx) for a in req.arms]
            return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))  # type: ignore[return-value]

        n = sum(stats.recorded(a, ctx) for a in req.arms)
        return self._cutoff((POOLED_ARMS, ctx, req.deadline_ms), n, observations, req.deadline_ms)

    def _cutoff(
        self,
        key: tuple[str, str, float],
        recorded: int,
        observations: Callable[[], tuple[np.ndarray, np.ndarray, np.ndarray]],
        deadline_ms: float,
    ) -> float | None:
        """A cutoff from the cache, found again once `recorded` has moved on enough."""
        hit = self._cutoff_cache.get(key)
        lo, hi = CUTOFF_REFRESH_SAMPLES
        if hit is None or not 0 <= recorded - hit[0] < min(max(lo, hit[0] // 4), hi):
            hit = (recorded, restart_cutoff(*observations(), deadline_ms))
            _put_newest(self._cutoff_cache, key, hit, CUTOFF_CACHE)
        return hit[1]

    @staticmethod
    def _candidates(req: AllocationRequest) -> list[Job]:
        cands = [Job("solve", a) for a in req.arms]
        if req.roadmap_arm:
            cands.append(Job("roadmap_query", req.roadmap_arm))
        return cands

    def _outlook(
        self,
        req: AllocationRequest,
        cands: Sequence[Job],
        stats: TimeToSolutionStats,
        rng: np.random.Generator,
    ) -> Outlook:
        keys = [j.stats_key or "" for j in cands]
        draw_rng = rng if self.config.thompson else None
        ctxs = self._contexts(req, stats)
        nested = bool(req.fallbacks) and not req.regimes
        cfg = self.config
        look = outlook(
            stats,
            keys,
            ctxs,
            req.deadline_ms,
            cfg.draws,
            draw_rng,
            nested,
            cfg.explore_weight,
            cfg.hazard_tail,
            cfg.grid_points,
            cfg.explore_once or cfg.explore_beside_favourite,  # both read the evidence alone
        )
        miss = self._miss_ms(req)
        if miss is None or cands[-1].kind != "roadmap_query":
            return look
        solves = [i for i, j in enumerate(cands) if j.kind == "solve"]
        return with_fallback(look, len(cands) - 1, solves, miss)

    def _miss_ms(self, req: AllocationRequest) -> float | None:
        """When a roadmap query's core is refilled after a miss [ms] (query_fallback)."""
        misses = self._misses.get(req.pooled_context, ())
        if not (self.config.query_fallback and misses):
            return None
        return float(np.quantile(misses, 0.75))

    def _contexts(
        self, req: AllocationRequest, stats: TimeToSolutionStats
    ) -> tuple[tuple[str, float], ...]:
        return req.estimation_contexts(stats, pooled=not self.config.query_aware)

    def _evidence(
        self, req: AllocationRequest, cands: Sequence[Job], stats: TimeToSolutionStats
    ) -> _Evidence:
        ctxs = [c for c, _ in self._contexts(req, stats)]
        keys = [j.stats_key or "" for j in cands]
        return _Evidence(
            np.asarray([not any(stats.has_data(k, c) for c in ctxs) for k in keys]),
            np.asarray([any(stats.counts(k, c)[0] > 0 for c in ctxs) for k in keys]),
        )

    def _best(
        self,
        look: Outlook,
        cores: int,
        query: int | None,
        evidence: _Evidence,
        rng: np.random.Generator,
        n_solve: int | None = None,
    ) -> _Scored:
        """The best multiset of `cores` jobs out of the solves (indices below `n_solve`) and,
        when `query` is an index, that roadmap query at most once."""
        k = len(look.keys)
        solves = list(range(k if n_solve is None else n_solve))
        if cores == 0:
            return _Scored(tuple([0] * k), 0.0, float(look.grid[-1]))
        opts = solves + ([query] if query is not None else [])
        if n_multisets(len(opts), cores) <= self.config.max_enumerated:
            limited = [len(opts) - 1] if query is not None else []
            sub = multisets(len(opts), cores, limited)
            counts = np.zeros((len(sub), k), dtype=int)
            counts[:, opts] = sub
            return self._rank(look, counts, evidence, rng)
        chosen = np.zeros(k, dtype=int)  # greedy, one core at a time (submodular)
        for _ in range(cores):
            steps = []
            for i in opts:
                if i == query and chosen[i]:
                    continue
                c = chosen.copy()
                c[i] += 1
                steps.append(c)
            chosen = np.asarray(self._rank(look, np.asarray(steps), evidence, rng).counts)
        return self._rank(look, chosen[None, :], evidence, rng)

    def _rank(
        self, look: Outlook, counts: np.ndarray, evidence: _Evidence, rng: np.random.Generator
    ) -> _Scored:
        p_none = look.no_path(counts)
        p, t = look.summary(p_none)
        near = p >= p.max() - self.config.p_tolerance
        q = self.config.rank_quantile
        eps = 1e-9 * look.grid[-1]
        fastest = near
        if q:
            tq = quantile_times(p_none, look.grid, q)
            fastest = near & (tq <= tq[near].min() + eps)
        fastest = fastest & (t <= t[fastest].min() + eps)
        present = counts > 0
        anchored = (present & evidence.proven).any(axis=1) & self.config.cautious_start
        variety = (
            anchored * 1_000_000
            + (present & evidence.untried).sum(axis=1) * 1000
            + present.sum(axis=1)
        )
        top = fastest & (variety == variety[fastest].max())
        pick = int(rng.choice(np.flatnonzero(top)))
        return _Scored(tuple(int(v) for v in counts[pick]), float(p[pick]), float(t[pick]))

    def _note_run(self, context: str, jobs: Sequence[Job]) -> None:
        q = self._races.get(context, 0)
        last = self._last_run.setdefault(context, {})
        for j in jobs:
            if j.stats_key is not None:
                last[j.stats_key] = q
        self._races[context] = q + 1

    def _explore(
        self,
        req: AllocationRequest,
        jobs: list[Job],
        cands: Sequence[Job],
        look: Outlook,
        rng: np.random.Generator,
    ) -> str | None:
        """Give one core to the stalest candidate not run in `explore_every` queries, in
        place of the job whose loss costs the least P (a roadmap_grow job first). Returns the
        forced job's name."""
        every = self.config.explore_every
        if every == 0:
            return None
        q = self._races.get(req.pooled_context, 0)
        last = self._last_run.get(req.pooled_context, {})
        eligible = [j for j in cands if j.kind == "solve" or req.roadmap_ready]
        running = {j.stats_key for j in jobs}
        stale = [
            j
            for j in eligible
            if j.stats_key not in running and q - last.get(j.stats_key or "", -1) > every
        ]
        if not stale:
            return None
        oldest = min(last.get(j.stats_key or "", -1) for j in stale)
        pool = [j for j in stale if last.get(j.stats_key or "", -1) == oldest]
        pick = pool[int(rng.integers(len(pool)))]
        without = np.asarray(
            [_counts(jobs[:i] + jobs[i + 1 :], cands)[0] for i in range(len(jobs))]
        )
        # The job whose removal keeps P highest; a roadmap_grow job (P unchanged) goes first.
        victim = int(np.argmax(look.score(without)[0]))
        jobs[victim] = pick
        return str(pick)


def _put_newest(cache: dict, key: object, value: object, limit: int) -> None:
    """Insert as the newest entry, the oldest dropped beyond `limit` (one insert and pops, so
    a reader on another thread sees the old entry or the new, never a half-made one)."""
    cache.pop(key, None)
    cache[key] = value
    while len(cache) > limit:
        cache.pop(next(iter(cache)), None)


def _basis_key(req: AllocationRequest) -> tuple[object, ...]:
    """What a refill's request shares with its race's decision (a refill changes the
    deadline to the time left and the roadmap's readiness only)."""
    return (req.arms, req.roadmap_arm, req.context, req.fallbacks, req.regimes)


def _counts(jobs: Sequence[Job], cands: Sequence[Job]) -> np.ndarray:
    """Jobs as counts over the candidates (1, K); roadmap_grow jobs answer nothing."""
    c = np.zeros((1, len(cands)), dtype=int)
    for j in jobs:
        if j.kind != "roadmap_grow":
            c[0, cands.index(j)] += 1
    return c


def _growth_pays(
    req: AllocationRequest,
    t_full: float,
    t_minus: float,
    t_ready: float,
    decision: dict[str, object],
) -> bool:
    """Whether a core's growth saves more time than it costs (race/roadmap_outlook.py): the
    map needs R = remaining / t_minus more races of growth (each grows about as long as it
    lasts), each answering t_minus - t_full later; then it serves the L - R queries left of
    the L it is expected to serve, each t_full - t_ready sooner. Without the outlook: yes."""
    remaining, left = req.roadmap_remaining_ms, req.map_queries_left
    if remaining is None or left is None:
        return True
    races = remaining / max(t_minus, 1e-3)
    lost, saved = t_minus - t_full, t_full - t_ready
    decision.update(
        races_to_ready=round(races, 2),
        queries_left=left,
        grow_time_loss_ms=round(lost, 3),
        ready_time_gain_ms=round(saved, 3),
    )
    return left > races and (left - races) * saved >= races * lost


def _jobs(counts: Sequence[int], cands: Sequence[Job]) -> list[Job]:
    """Counts as jobs, the most instances first."""
    order = sorted(range(len(cands)), key=lambda i: -counts[i])
    return [cands[i] for i in order for _ in range(counts[i])]
