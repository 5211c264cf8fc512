"""The one small interface every core-allocation policy implements, and the records it uses.

For each query the supervisor asks its policy for exactly `req.cores` jobs (what each core
runs), races them, and records every solve or query job's outcome in the shared statistics
(`record_race`). Policies are pure: no I/O, randomness only from the generator passed in.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np

if TYPE_CHECKING:
    from metaplanner.policies.statistics import TimeToSolutionStats

JobKind = Literal["solve", "roadmap_query", "roadmap_grow"]
JOB_KINDS: tuple[JobKind, ...] = ("solve", "roadmap_query", "roadmap_grow")

#: Query-aware statistics (metaplanner.race.contexts): a narrower context (this scene
#: configuration, this kind of query) is trusted with weight n / (n + CONTEXT_PRIOR_SAMPLES), n its effective
#: samples of every arm together, the rest of the estimate coming from the broader context
#: (shrinkage toward the pooled estimate): a race records about two samples, so after about
#: four races of its own kind a context carries half the estimate.
CONTEXT_PRIOR_SAMPLES = 8.0

#: Suffix of the statistics key under which a roadmap arm's *query* times are kept, so they
#: never mix with a single-shot solve (build + query) of the same arm.
ROADMAP_QUERY_SUFFIX = "/query"


@dataclass(frozen=True)
class Job:
    """What one core runs for one query.

    kind: "solve" (a single-query run of `arm`), "roadmap_query" (a query on the built
    roadmap of the roadmap arm `arm`) or "roadmap_grow" (keep building or repairing that
    roadmap; it does not answer the query).
    """

    kind: JobKind
    arm: str

    def __post_init__(self) -> None:
        if self.kind not in JOB_KINDS:
            raise ValueError(f"unknown job kind {self.kind!r}; valid: {', '.join(JOB_KINDS)}")
        if not self.arm:
            raise ValueError("a job needs an arm name")

    @property
    def stats_key(self) -> str | None:
        """The statistics key this job's time-to-solution is recorded under (None for
        roadmap_grow, which produces no time-to-solution sample)."""
        if self.kind == "solve":
            return self.arm
        if self.kind == "roadmap_query":
            return self.arm + ROADMAP_QUERY_SUFFIX
        return None

    def __str__(self) -> str:
        return self.arm if self.kind == "solve" else f"{self.kind}({self.arm})"


@dataclass(frozen=True)
class AllocationRequest:
    """What a policy knows about one query.

    cores: cores (worker processes) available for this query, >= 1.
    deadline_ms: the query's budget T [ms].
    arms: the single-query arms available (names as in the arm registry), no duplicates.
    roadmap_arm: the background PRM arm, or None when no roadmap is kept.
    roadmap_ready: whether that roadmap can answer queries now.
    context: statistics context key (e.g. scenario and scene epoch): samples are recorded here.
    regimes: when the query's regime is not known, the contexts it may belong to with prior
        weights (e.g. the scene's earlier configurations); the estimates then average over
        them. Empty: the regime is known, it is `context`.
    fallbacks: broader contexts than `context`, narrowest first, the last the pooled one
        (e.g. "scenario@scene-configuration", then "scenario"): every sample is recorded in
        each of them too, and the estimates shrink toward them while `context` holds little
        evidence (see estimation_contexts).
    roadmap_remaining_ms: growth [ms] the roadmap still needs until it is ready, and
    map_queries_left: queries it would serve once ready (both from
        race/roadmap_outlook.py, for a roadmap that is not ready); None: not known, a policy
        decides without them.
    roadmap_wants_growth: the ready roadmap awaits its repair after a scene change or is below
        its target size (the PRM tuner's `target_vertices`, race/background.py), so a core its
        failed query freed may grow it (a growth job repairs first).
    """

    cores: int
    deadline_ms: float
    arms: tuple[str, ...]
    context: str
    roadmap_arm: str | None = None
    roadmap_ready: bool = False
    regimes: tuple[tuple[str, float], ...] = ()
    fallbacks: tuple[str, ...] = ()
    roadmap_remaining_ms: float | None = None
    map_queries_left: float | None = None
    roadmap_wants_growth: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.cores, bool) or not isinstance(self.cores, int) or self.cores < 1:
            raise ValueError(f"cores must be an integer >= 1, got {self.cores!r}")
        if not (math.isfinite(self.deadline_ms) and self.deadline_ms > 0):
            raise ValueError(f"deadline_ms must be finite and > 0, got {self.deadline_ms!r}")
        object.__setattr__(self, "arms", tuple(self.arms))
        if len(set(self.arms)) != len(self.arms):
            raise ValueError(f"duplicate arms in {self.arms!r}")
        if not self.arms and not (self.roadmap_arm and self.roadmap_ready):
            raise ValueError("an allocation request needs at least one arm or a ready roadmap")
        if self.roadmap_ready and not self.roadmap_arm:
            raise ValueError("roadmap_ready without a roadmap_arm")
        object.__setattr__(self, "fallbacks", tuple(str(c) for c in self.fallbacks))
        if self.context in self.fallbacks or len(set(self.fallbacks)) != len(self.fallbacks):
            raise ValueError("fallbacks must be distinct from each other and the context")
        for n in ("roadmap_remaining_ms", "map_queries_left"):
            v = getattr(self, n)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{n} must be finite and >= 0 (or None), got {v!r}")
        object.__setattr__(self, "regimes", tuple((str(c), float(w)) for c, w in self.regimes))
        for c, w in self.regimes:
            if not (math.isfinite(w) and w > 0):
                raise ValueError(f"regime {c!r}: weight must be finite and > 0, got {w!r}")

    @property
    def recording_contexts(self) -> tuple[str, ...]:
        """Where a sample of this request is recorded: its context and every broader one."""
        return (self.context, *self.fallbacks)

    @property
    def pooled_context(self) -> str:
        """The broadest context (the one a policy blind to the query's kind would use)."""
        return self.fallbacks[-1] if self.fallbacks else self.context

    def estimation_contexts(
        self, stats: TimeToSolutionStats | None = None, pooled: bool = False
    ) -> tuple[tuple[str, float], ...]:
        """The contexts the estimates come from, with weights summing to 1.

        With regimes: those. With fallbacks (and the statistics to weigh them): shrinkage
        from the narrowest context outward, each trusted with n / (n + CONTEXT_PRIOR_SAMPLES)
        of what the narrower ones left, n its effective samples, the pooled context taking
        the rest; a context with no evidence gets no weight. pooled: the pooled context
        alone (a policy that ignores the query's kind)."""
        if self.regimes:
            total = sum(w for _, w in self.regimes)
            return tuple((c, w / total) for c, w in self.regimes)
        if pooled:
            return ((self.pooled_context, 1.0),)
        if not self.fallbacks or stats is None:
            return ((self.context, 1.0),)
        out, left = [], 1.0
        for c in self.recording_contexts[:-1]:
            n = stats.context_samples(c)
            w = left * n / (n + CONTEXT_PRIOR_SAMPLES)
            if w > 1e-3:
                out.append((c, w))
                left -= w
        out.append((self.pooled_context, left))
        return tuple(out)

    def with_deadline(self, deadline_ms: float) -> AllocationRequest:
        """The same request with less time (a later round or a refill of one race)."""
        return dataclasses.replace(self, deadline_ms=deadline_ms)


JobStatus = Literal["solved", "cancelled", "timeout", "failed", "void"]


@dataclass(frozen=True)
class JobOutcome:
    """How one job of a race ended.

    duration_ms: how long it ran [ms]. status: "solved" (it produced the winning path),
    "cancelled" (another job won first), "timeout" (the deadline passed), "failed" (it ended
    early without a path: infeasible, start or goal not connected to the roadmap, error),
    "void" (tells nothing about the arm: cancelled before it started, its path rejected
    because the scene changed under it, its worker died). budget_ms: the time it was given
    (a later round or a refill gets less than the deadline); None = the request's deadline.
    """

    job: Job
    duration_ms: float
    status: JobStatus
    budget_ms: float | None = None


def record_race(
    stats: TimeToSolutionStats,
    req: AllocationRequest,
    outcomes: Sequence[JobOutcome],
    contexts: Sequence[str] | None = None,
) -> None:
    """Record one race in the statistics, with the censoring rules in one place.

    solved -> event at its duration; cancelled -> censored at its duration (it needed more);
    timeout -> censored at max(duration, its budget); failed -> censored at its budget (it
    would not have solved within the time it had); the budget is the time the job was given
    (less than the deadline in a later round). void and roadmap_grow jobs give no sample.
    Each sample goes into every one of `contexts` (default: the request's context and its
    fallbacks; the races also record into contexts the request left out for lack of data).
    """
    where = req.recording_contexts if contexts is None else tuple(contexts)
    for o in outcomes:
        key = o.job.stats_key
        if key is None or o.status == "void":
            continue
        budget = req.deadline_ms if o.budget_ms is None else o.budget_ms
        if o.status == "solved":
            duration, censored = o.duration_ms, False
        elif o.status == "cancelled":
            duration, censored = o.duration_ms, True
        elif o.status in ("timeout", "failed"):
            duration, censored = max(o.duration_ms, budget), True
        else:
            raise ValueError(f"unknown job status {o.status!r}")
        for context in where:
            stats.record(key, context, duration, censored)


class Policy(Protocol):
    """A core-allocation policy.

    `allocate` returns exactly `req.cores` jobs; it reads `stats` (shared, updated by the
    supervisor through `record_race`) and draws randomness only from `rng`. `observe` is
    called after each race with its outcomes, for policies that keep their own state.
    """

    name: str

    def allocate(
        self, req: AllocationRequest, stats: TimeToSolutionStats, rng: np.random.Generator
    ) -> list[Job]: ...

    def observe(self, req: AllocationRequest, outcomes: Sequence[JobOutcome]) -> None: ...


class PolicyBase:
    """Convenience base: a no-op `observe`, the spec string as `name`, and `refill`."""

    name: str = "policy"
    #: whether allocate reads the query's own contexts (AllocationRequest.fallbacks): if not,
    #: the races hand it the pooled context alone and find the race's recording contexts
    #: after its jobs are sent, off the dispatch path (race/contexts.py costs a motion check)
    query_aware: bool = False
    #: whether its decisions are known to cost milliseconds (race/decisions.py): such a policy
    #: decides ahead from its first race instead of being timed inline on the first
    #: DECISION_COST_SAMPLES races (5 % of a 100-query stream, each a few ms before dispatch)
    decides_ahead: bool = False
    #: whether its refill must wait while the decisions thread uses it (False: its refill
    #: reads only state that thread replaces whole)
    refill_locks: bool = True
    #: the jobs for the races that reuse the decision `allocate` just returned, when they
    #: differ from its own (race/decisions.py; adaptive's explore_once); None: the same
    reuse_jobs: tuple[Job, ...] | None = None

    def observe(self, req: AllocationRequest, outcomes: Sequence[JobOutcome]) -> None:
        return None

    def refill(
        self,
        req: AllocationRequest,
        running: Sequence[Job],
        ended: Job,
        stats: TimeToSolutionStats,
        rng: np.random.Generator,
    ) -> Job | None:
        """The next job for a core whose job `ended` without a path while the query is still
        open (`req.deadline_ms` is the time left; `running`: the race's other jobs), so no
        core idles (work-conserving races). Default: the same arm again with a new seed; a
        roadmap query (deterministic on the same map) hands over to the first arm. None:
        leave the core idle."""
        if ended.kind == "solve":
            return ended
        return Job("solve", req.arms[0]) if req.arms else None

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}>"


def or_success_probability(survivals: Sequence[float]) -> float:
    """SamPP equation 2 (the generalized OR paradigm): with one S_i(T) per running instance,
    P(a path within T) = 1 - prod_i S_i(T); n_i instances of arm i contribute S_i(T)**n_i.
    (The paper prints the right-hand side as prod (1 - P_i)^n with P_i the failure
    probability, a typo: the product of the failure probabilities is what is subtracted.)"""
    p_none = 1.0
    for s in survivals:
        if not 0.0 <= s <= 1.0:
            raise ValueError(f"a survival probability must be in [0, 1], got {s!r}")
        p_none *= s
    return 1.0 - p_none
