"""Replay: the allocation policies raced on a table of measured solve times, without the
machine in between.

race-bench measures the product (real workers, the supervisor, its decisions thread, the
roadmap), and on a shared 2-core machine the same fixed policy's p95 on a 150-query stream
moved by half between two runs a minute apart: more than the policies differ. Replay
measures the policy alone. First every arm solves every query of a stream `runs` times in
this one process, one run after another (the table; saved as JSON to reuse). Then each
policy races its cores on those times: a job's time is one of its arm's measured runs on
that query (the jobs of one arm get different runs, a restart the next one), the first to
finish wins, the others are censored at its time, and everything is recorded in the
statistics as the supervisor records a race (policies.base.record_race). No roadmap, no
dispatch, no other process: what is left is how fast and how well each policy learns which
arms to run, on identical work, and for a given seed the same figures every time. `lag`
reuses each decision for that many races, as the supervisor's decisions thread does under a
closed loop of short races (race/decisions.py: one decision per 10 to 20 races measured on
dfl-door-narrow and scara-door), so what that lag costs is a figure too.

What replay cannot show: the roadmap's share (growth, map queries), the supervisor's
overhead and the decisions' CPU beside the workers; race-bench measures those.
"""

from __future__ import annotations

import itertools
import json
import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from metaplanner.bench.stats import Summary, paired_ratio_interval
from metaplanner.bench.tables import text_table
from metaplanner.policies.allocation import RrtPrmPolicy, make_policy
from metaplanner.policies.base import AllocationRequest, Job, JobOutcome, record_race
from metaplanner.policies.statistics import TimeToSolutionStats

#: The format tag of a saved table.
TABLE_FORMAT = "metaplanner-replay-table/1"


@dataclass(frozen=True, eq=False)
class TimeTable:
    """times[q, a, r]: run r of arm a on query q [ms]; inf where it did not solve within the
    deadline. The queries are stream `stream` of `scenario` with seed `seed`."""

    scenario: str
    stream: str
    seed: int
    arms: tuple[str, ...]
    deadline_ms: float
    times: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        if t.ndim != 3 or t.shape[1] != len(self.arms) or 0 in t.shape:
            raise ValueError(
                f"times must be (queries, {len(self.arms)} arms, runs), got shape {t.shape}"
            )
        if not (math.isfinite(self.deadline_ms) and self.deadline_ms > 0):
            raise ValueError(f"deadline_ms must be finite and > 0, got {self.deadline_ms!r}")
        if np.isnan(t).any() or (t < 0).any():
            raise ValueError("times must be >= 0 (inf: not solved)")
        object.__setattr__(self, "times", np.where(t <= self.deadline_ms, t, np.inf))

    @property
    def queries(self) -> int:
        return int(self.times.shape[0])

    @property
    def runs(self) -> int:
        return int(self.times.shape[2])

    def to_json(self) -> dict[str, Any]:
        return {
            "format": TABLE_FORMAT,
            "scenario": self.scenario,
            "stream": self.stream,
            "seed": self.seed,
            "arms": list(self.arms),
            "deadline_ms": self.deadline_ms,
            "times": [
                [[None if math.isinf(x) else round(float(x), 4) for x in runs] for runs in q]
                for q in self.times
            ],
        }

    @classmethod
    def from_json(cls, data: Any) -> TimeTable:
        """ValueError for anything but a table `to_json` wrote."""
        if not isinstance(data, dict) or data.get("format") != TABLE_FORMAT:
            raise ValueError(f"not a replay table (format {TABLE_FORMAT!r} expected)")
        try:
            times = [
                [[math.inf if x is None else float(x) for x in runs] for runs in q]
                for q in data["times"]
            ]
            return cls(
                str(data["scenario"]),
                str(data["stream"]),
                int(data["seed"]),
                tuple(str(a) for a in data["arms"]),
                float(data["deadline_ms"]),
                np.asarray(times, dtype=float),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"a malformed replay table: {e}") from None


def measure_table(
    scenario: str,
    stream: str,
    queries: int,
    seed: int,
    arms: Sequence[str],
    runs: int,
    deadline_ms: float,
    on_progress: Callable[[str], None] | None = None,
) -> TimeTable:
    """Every arm on every query of the stream, `runs` times, one run after another in this
    process (each run its own seed; a switching stream's queries in their own scene)."""
    from metaplanner import app
    from metaplanner.bench.streams import make_stream, regime_scenes
    from metaplanner.planning.results import Status
    from metaplanner.planning.solving import solve

    if runs < 1 or queries < 1:
        raise ValueError(f"a table needs at least one query and one run, got {queries}, {runs}")
    sc = app.scenario(scenario)
    registry = app.registry()
    specs = [registry.get(a) for a in arms]
    steps = make_stream(sc, stream, queries, seed)
    scenes = regime_scenes(sc, steps)
    worlds: dict[int, Any] = {}
    times = np.full((queries, len(specs), runs), np.inf)
    for q, (step, scene) in enumerate(zip(steps, scenes, strict=True)):
        world = worlds.get(id(scene))
        if world is None:  # one world per regime's scene
            world = worlds[id(scene)] = app.world_for(sc, scene)
        for a, spec in enumerate(specs):
            for r in range(runs):
                run_seed = int(np.random.SeedSequence([seed, q, r]).generate_state(1)[0] >> 1)
                res = solve(
                    world, spec, step.start, step.goal, seed=run_seed, budget_ms=deadline_ms
                )
                if res.status == Status.SOLVED:
                    times[q, a, r] = res.total_time_ms
        if on_progress and (q + 1) % 25 == 0:
            on_progress(f"  {scenario} {stream}: {q + 1}/{queries} queries measured")
    return TimeTable(sc.name, stream, seed, tuple(arms), float(deadline_ms), times)


@dataclass
class ReplayRun:
    """One policy's replay: its charged time per query [ms] (unsolved: the deadline), the
    first-round allocations it chose and how many decisions it made."""

    policy: str
    times_ms: np.ndarray
    solved: np.ndarray
    allocations: Counter[tuple[str, ...]] = field(default_factory=Counter)
    decisions: int = 0


def replay(table: TimeTable, policy: str, seed: int, cores: int = 2, lag: int = 1) -> ReplayRun:
    """The policy on the table's queries in order, a fresh policy and fresh statistics."""
    if lag < 1:
        raise ValueError(f"lag must be >= 1, got {lag}")
    if cores > table.runs:
        raise ValueError(
            f"{cores} cores need at least as many runs per arm, the table has {table.runs}"
        )
    pol = make_policy(policy)
    if isinstance(pol, RrtPrmPolicy):
        raise ValueError("rrt+prm races a roadmap, which replay has none of (use race-bench)")
    rng = np.random.default_rng(seed)
    stats = TimeToSolutionStats()
    req = AllocationRequest(cores, table.deadline_ms, table.arms, table.scenario)
    index = {a: i for i, a in enumerate(table.arms)}
    T = table.deadline_ms
    out = np.empty(table.queries)
    solved = np.zeros(table.queries, dtype=bool)
    run = ReplayRun(policy, out, solved)
    jobs: list[Job] = []
    cutoffs: dict[str, float] = {}
    for q in range(table.queries):
        if q % lag == 0:
            jobs = pol.allocate(req, stats, rng)
            run.decisions += 1
            decision = getattr(pol, "last_decision", None) or {}
            cutoffs = dict(decision.get("restart_ms") or {})
        unknown = [j.arm for j in jobs if j.kind != "solve" or j.arm not in index]
        if unknown:
            raise ValueError(f"policy {policy!r} chose {unknown}: not an arm of the table")
        order = rng.permutation(table.runs)
        taken: Counter[str] = Counter()
        counts = Counter(j.arm for j in jobs)
        ends = []
        for j in jobs:
            mine = order[taken[j.arm] :: counts[j.arm]]  # its own runs of the arm
            taken[j.arm] += 1
            ends.append(_with_restarts(table.times[q, index[j.arm], mine], cutoffs.get(j.arm), T))
        w = int(np.argmin(ends))
        if ends[w] < T:
            t = float(ends[w])
            outcomes = [
                JobOutcome(j, t, "solved" if i == w else "cancelled") for i, j in enumerate(jobs)
            ]
            out[q], solved[q] = t, True
        else:
            outcomes = [JobOutcome(j, T, "timeout") for j in jobs]
            out[q] = T
        record_race(stats, req, outcomes)
        pol.observe(req, outcomes)
        run.allocations[tuple(sorted(j.arm for j in jobs))] += 1
    return run


def _with_restarts(runs: np.ndarray, cutoff: float | None, deadline_ms: float) -> float:
    """When a job that cuts a run at `cutoff` and goes on with the next one, the cutoff
    doubled at each cut as the races double it (race/races.py `_cutoff`), has a path (inf:
    not within the deadline, or its runs ran out)."""
    spent = 0.0
    for t in runs:
        if cutoff is None or t <= cutoff:
            return spent + float(t)
        spent += cutoff
        cutoff *= 2.0
        if spent >= deadline_ms:
            break
    return math.inf


@dataclass(frozen=True)
class ReplayRow:
    policy: str
    summary: Summary
    allocations: tuple[tuple[tuple[str, ...], int], ...]
    decisions: int
    times_ms: tuple[float, ...]  # every repeat's charged times, in order


def replay_bench(
    table: TimeTable, policies: Sequence[str], repeats: int, seed: int, cores: int, lag: int
) -> list[ReplayRow]:
    """Each policy `repeats` times on the table (the same repeat seeds for every policy),
    pooled: as race-bench --runs, fresh statistics each time; then the oracle's row."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    rows = []
    for policy in policies:
        parts = [replay(table, policy, seed * 1000 + r, cores, lag) for r in range(repeats)]
        times = np.concatenate([p.times_ms for p in parts])
        ok = np.concatenate([p.solved for p in parts])
        allocs: Counter[tuple[str, ...]] = Counter()
        for p in parts:
            allocs.update(p.allocations)
        rows.append(
            ReplayRow(
                policy,
                Summary.of(times, ok, table.deadline_ms),
                tuple(allocs.most_common()),
                sum(p.decisions for p in parts),
                tuple(float(x) for x in times),
            )
        )
    rows.append(oracle_row(table, cores, seed))
    return rows


#: The name of replay_bench's bound row.
ORACLE = "oracle (per query)"


def oracle_row(table: TimeTable, cores: int, seed: int, draws: int = 64) -> ReplayRow:
    """A bound no allocation policy of these arms can beat: for each query, the multiset of
    arms for the cores with the lowest expected race time on that query's measured runs,
    known in advance (clairvoyant), charged its race times over `draws` assignments of the
    runs to the jobs. What a policy could gain by telling queries apart; the best single row
    is what it can reach without."""
    if cores > table.runs:
        raise ValueError(f"{cores} cores need at least {cores} runs per arm")
    rng = np.random.default_rng(seed)
    x = np.minimum(table.times, table.deadline_ms)  # (Q, A, R)
    q_n, a_n, r_n = x.shape
    # per draw, arm and query an order of its runs (the jobs of one arm take the first ones)
    order = np.argsort(rng.random((draws, q_n, a_n, r_n)), axis=3)
    ranked = np.take_along_axis(np.broadcast_to(x, (draws, q_n, a_n, r_n)), order, axis=3)
    best_of = np.minimum.accumulate(ranked, axis=3)  # [..., c - 1]: the best of c runs
    sets = list(itertools.combinations_with_replacement(range(a_n), cores))
    race = np.stack(
        [np.min([best_of[:, :, a, c - 1] for a, c in Counter(m).items()], axis=0) for m in sets],
        axis=2,
    )  # (draws, Q, sets)
    pick = race.mean(axis=0).argmin(axis=1)
    times = race[:, np.arange(q_n), pick].T.ravel()  # query by query
    chosen = Counter(tuple(sorted(table.arms[a] for a in sets[k])) for k in pick)
    return ReplayRow(
        ORACLE,
        Summary.of(times, times < table.deadline_ms, table.deadline_ms),
        tuple(chosen.most_common()),
        0,
        tuple(float(t) for t in times),
    )


def default_policies(arms: Sequence[str]) -> list[str]:
    """adaptive, every arm alone and the paper's pair where the table has it."""
    out = ["adaptive", *(f"fixed:{a}" for a in arms)]
    if {"RRT-vis", "RRT-cla"} <= set(arms):
        out.append("fixed:RRT-vis,RRT-cla")
    return out


def format_rows(table: TimeTable, rows: Sequence[ReplayRow], lag: int) -> str:
    head = (
        f"{table.scenario}  stream {table.stream}  ({table.queries} queries x "
        f"{len(rows[0].times_ms) // table.queries if rows else 0} repeats, {table.runs} "
        f"measured runs per arm and query, each decision used for {lag} races; an unsolved "
        f"query counts as the deadline, {table.deadline_ms:g} ms)"
    )
    body = text_table(
        [
            {
                "policy": r.policy,
                "solved": "-" if r.policy == ORACLE else f"{r.summary.solved}/{r.summary.runs}",
                "p50": round(r.summary.median, 2),
                "p95": round(r.summary.p95, 2),
                "p99": round(r.summary.p99, 2),
                "mean": round(r.summary.mean, 2),
                "first rounds": ", ".join(f"{'+'.join(k)}:{n}" for k, n in r.allocations[:3]),
            }
            for r in rows
        ]
    )
    lines = [head, body]
    policies = [r for r in rows if r.policy != ORACLE]
    oracle = next((r for r in rows if r.policy == ORACLE), None)
    singles = [r for r in policies[1:] if r.policy.startswith("fixed:") and "," not in r.policy]
    if policies and singles:
        first, best = policies[0], min(singles, key=lambda r: r.summary.p95)
        ratio, lo, hi = paired_ratio_interval(first.times_ms, best.times_ms)
        lines.append(
            f"p95 of {first.policy} / the best single arm's ({best.policy}): {ratio:.2f} "
            f"[{lo:.2f}, {hi:.2f}] (90 % paired bootstrap over the queries)"
        )
        if oracle is not None:
            lines.append(
                f"p95 of the oracle (each query's best arms, known in advance) / the best "
                f"single arm's: {oracle.summary.p95 / best.summary.p95:.2f} (what telling the "
                "queries apart could gain at most, in expectation)"
            )
    return "\n".join(lines)


def rows_json(table: TimeTable, rows: Sequence[ReplayRow], lag: int) -> dict[str, Any]:
    return {
        "scenario": table.scenario,
        "stream": table.stream,
        "queries": table.queries,
        "runs_per_arm": table.runs,
        "deadline_ms": table.deadline_ms,
        "lag": lag,
        "oracle": next(
            (
                {
                    "p50_ms": round(r.summary.median, 4),
                    "p95_ms": round(r.summary.p95, 4),
                    "chosen": {"+".join(k): n for k, n in r.allocations},
                }
                for r in rows
                if r.policy == ORACLE
            ),
            None,
        ),
        "policies": [
            {
                "policy": r.policy,
                "queries": r.summary.runs,
                "solved": r.summary.solved,
                "p50_ms": round(r.summary.median, 4),
                "p95_ms": round(r.summary.p95, 4),
                "p99_ms": round(r.summary.p99, 4),
                "mean_ms": round(r.summary.mean, 4),
                "decisions": r.decisions,
                "first_rounds": {"+".join(k): n for k, n in r.allocations},
            }
            for r in rows
            if r.policy != ORACLE
        ],
    }


def load_table(path: Path) -> TimeTable:
    try:
        return TimeTable.from_json(json.loads(path.read_text()))
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"cannot read the table {path}: {e}") from None
