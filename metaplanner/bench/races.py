"""`metaplanner race-bench`: the real supervisor with real worker processes against each
scenario's query stream, one fresh supervisor per policy, beside the baseline a user would
write without us (plain OMPL RRTConnect in one process, same collision world and
post-processing). Figures only; nothing here asserts a timing.

The query streams (`--stream`, bench/streams.py): `scenario` alternates the scenario's own
start/goal with a start that moves along a reference path towards the goal (the haptic use),
`random`, `mixed` and `switching` (the scene flips between two regimes through real scene
updates). Calibration: each race's predicted P(path within the deadline) (the policy's own, or
equation 2 on the point estimates for a policy that does not predict, race/decisions.py)
against whether it was solved within the deadline: `predicted_p_deadline` and
`measured_p_deadline` (means over the queries), `brier` (mean squared gap) and
`calibration_error` (mean absolute gap over deciles of the prediction, weighted by count).
Each entry's `p95_ratios`: the first policy's p95 over each other's (the baseline's
included), with a paired-bootstrap interval over the queries (`low`, `high` at `level`)."""

from __future__ import annotations

import itertools
import json
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from metaplanner import app
from metaplanner.bench.stats import Summary, charged_ms, paired_ratio_interval, sample_stats
from metaplanner.bench.streams import Step, make_stream, regime_scenes
from metaplanner.bench.tables import fmt_num
from metaplanner.model.scenario import Scenario
from metaplanner.planning.results import Status
from metaplanner.planning.solving import solve
from metaplanner.policies.allocation import make_policy
from metaplanner.policies.base import AllocationRequest
from metaplanner.policies.statistics import TimeToSolutionStats
from metaplanner.race.decisions import cost_summary
from metaplanner.race.supervisor import PlanRequest, SupervisorConfig

DEFAULT_POLICIES = (
    "adaptive",
    "rrt+prm",
    "round-robin",
    "fixed:RRT-vis",
    "fixed:RRT-cla",
    "fixed:BiRRT-vis",
    "fixed:BiRRT-cla",
)
BASELINE = "ompl-rrtconnect"
#: The level of the paired-bootstrap interval of each p95 ratio.
RATIO_LEVEL = 0.9
#: Run r of a policy (race-bench --runs) uses seed + RUN_SEED_STEP * r (the baseline's
#: per-query seeds are seed + i, so the runs' seeds never meet for fewer queries than this).
RUN_SEED_STEP = 100_003
#: the unsolved queries a row keeps in the JSON (what each race decided and tried)
UNSOLVED_KEPT = 20
#: ... and the report prints, when there are no more than this many
UNSOLVED_PRINTED = 3
#: How long --warm-roadmap waits for a policy's background roadmap to be built [s].
WARM_ROADMAP_TIMEOUT_S = 120.0


@dataclass(frozen=True)
class QueryRecord:
    policy: str
    index: int
    status: str
    time_ms: float
    planner: str | None
    predicted: float | None = None  # the race's predicted P(path within the deadline)
    #: a query that ended without a path and was not answered infeasible: what its race
    #: decided and tried (arm, status, time), for the JSON's `unsolved`
    missed: dict[str, Any] | None = None


def policy_label(policy: str, reachability: bool, tune_prm: bool) -> str:
    """A policy's row name: what it ran without, beside its name."""
    return policy + ("" if reachability else " (no grid)") + ("" if tune_prm else " (no tuner)")


def _peak_rss_mb(pid: int | None) -> float | None:
    if pid is None:
        return None
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def summarize_policy(policy: str, records: list[QueryRecord], deadline_ms: float) -> dict[str, Any]:
    """The policy's figures over its queries, an unsolved query at the deadline (bench/stats)."""
    solved = [r.status == Status.SOLVED.value for r in records]
    s = Summary.of((r.time_ms for r in records), solved, deadline_ms)
    infeasible = [r.time_ms for r in records if r.status == Status.INFEASIBLE.value]
    wins: dict[str, int] = {}
    for r, ok in zip(records, solved, strict=True):
        if ok and r.planner:
            wins[r.planner] = wins.get(r.planner, 0) + 1
    return {
        "policy": policy,
        "queries": s.runs,
        "solved": s.solved,
        "p50_ms": round(s.median, 3),
        "p95_ms": round(s.p95, 3),
        "p99_ms": round(s.p99, 3),
        "max_ms": round(s.max, 3),
        "mean_ms": round(s.mean, 3),
        "wins": wins,
        # answered infeasible from the scene's grid (race/reachability.py): unsolved above,
        # at the deadline, but the client knew at these times
        "infeasible": len(infeasible),
        "infeasible_p50_ms": round(float(np.median(infeasible)), 3) if infeasible else None,
        **calibration(records, deadline_ms),
        "unsolved": [r.missed for r in records if r.missed][:UNSOLVED_KEPT],
    }


def calibration(records: list[QueryRecord], deadline_ms: float) -> dict[str, float | None]:
    """Predicted against measured P(path within the deadline) over the queries that have a
    prediction (see the module docstring); None where there is none (the baseline)."""
    hits = [r.status == Status.SOLVED.value and r.time_ms <= deadline_ms for r in records]
    pairs = [
        (r.predicted, h) for r, h in zip(records, hits, strict=True) if r.predicted is not None
    ]
    measured = round(float(np.mean(hits)), 4) if hits else None
    if not pairs:
        return {
            "predicted_p_deadline": None,
            "measured_p_deadline": measured,
            "brier": None,
            "calibration_error": None,
        }
    p = np.asarray([a for a, _ in pairs], dtype=float)
    y = np.asarray([b for _, b in pairs], dtype=float)
    bins = np.minimum((p * 10).astype(int), 9)
    ece = sum(
        (bins == b).sum() * abs(p[bins == b].mean() - y[bins == b].mean()) for b in np.unique(bins)
    ) / len(p)
    return {
        "predicted_p_deadline": round(float(p.mean()), 4),
        "measured_p_deadline": measured,
        "brier": round(float(np.mean((p - y) ** 2)), 4),
        "calibration_error": round(float(ece), 4),
    }


def run_policy(
    sc: Scenario,
    policy: str,
    stream: list[Step],
    deadline_ms: float,
    workers: int,
    seed: int,
    reachability: bool = True,
    arms: tuple[str, ...] | None = None,
    roadmap_params: dict[str, Any] | None = None,
    tune_prm: bool = True,
    warm_roadmap: bool = False,
) -> tuple[dict[str, Any], dict[str, Any]]:
    cfg = SupervisorConfig(
        sc.source,
        workers=workers,
        policy=policy,
        seed=seed,
        reachability=reachability,
        roadmap_params=tuple(sorted((roadmap_params or {}).items())),
        tune_prm=tune_prm,
        **({"arms": arms} if arms else {}),
    )
    sup = app.supervisor(cfg)
    predicted: dict[str, float | None] = {}
    sup.start(wait_ready=180)
    try:
        if warm_roadmap:
            _wait_for_roadmap(sup, WARM_ROADMAP_TIMEOUT_S)
        records = []
        for i, step in enumerate(stream):
            if step.mutations:
                sup.update_scene(step.mutations).result(30)
            req = PlanRequest(tuple(step.start), tuple(step.goal), deadline_ms, id=str(i))
            rep = sup.plan(req).result(deadline_ms / 1000.0 + 30)
            # the race's decision, settled after its reply and before this read
            last = sup.last_decision()
            mine = last.get("id") == str(i)
            if mine:
                predicted[str(i)] = last.get("predicted_p_deadline")
            missed = None
            if rep.status not in (Status.SOLVED, Status.INFEASIBLE):
                missed = {
                    "query": i,
                    "status": rep.status.value,
                    "time_ms": round(rep.time_ms, 3),
                    "decided": last.get("jobs") if mine else None,
                    "tried": [[t.get("arm"), t.get("status"), t.get("time_ms")] for t in rep.tried],
                }
            records.append(
                QueryRecord(
                    policy,
                    i,
                    rep.status.value,
                    rep.time_ms,
                    rep.planner,
                    predicted.get(str(i)),
                    missed,
                )
            )
        snap = sup.snapshot()
        label = policy_label(policy, reachability, tune_prm)
        summary = summarize_policy(label, records, deadline_ms)
        arms = snap["stats"].get("contexts", {}).get(sup.context, {})
        summary["censored"] = {a: v["censored"] for a, v in arms.items() if v.get("censored")}
        summary["rss_peak_mb"] = {
            "supervisor": _peak_rss_mb(os.getpid()),
            "workers": [_peak_rss_mb(p) for p in sup.worker_pids()],
        }
        summary["roadmap"] = snap["roadmap"]
        summary["prm_tuning"] = len(snap["prm_tuning"])
        summary["tuner"] = tune_prm
        # what the PRM tuner was told (race/background.py): [connected, told] before its first
        # change and after, and over the latest queries
        summary["roadmap_queries"] = snap["prm_queries"]
        summary["cutoff_restarts"] = snap["counters"].get("cutoff_restarts", 0)
        costs = sup.decision_costs_ms
        summary["decisions_ahead"] = cost_summary(costs)
        extra = {
            "cancel_latency_ms": list(sup.cancel_latency_ms),
            "overhead_ms": list(sup.overhead_ms),
            "times": [r.time_ms if r.status == Status.SOLVED.value else None for r in records],
            "decision_costs_ms": costs,
            "stats": snap["stats"],
            "records": records,
        }
        return summary, extra
    finally:
        sup.close()


def _wait_for_roadmap(sup: Any, timeout_s: float) -> None:
    """Until the background roadmap is built: no race runs, so its worker grows it in idle
    time. A map not built by timeout_s is an error, not a silent cold start."""
    until = time.monotonic() + timeout_s
    while not sup.snapshot()["roadmap"].get("ready"):
        if time.monotonic() > until:
            raise TimeoutError(f"the background roadmap was not built within {timeout_s:g} s")
        time.sleep(0.02)


def run_baseline(
    sc: Scenario, stream: list[Step], deadline_ms: float, seed: int
) -> tuple[dict[str, Any], dict[str, Any]]:
    worlds: dict[int, Any] = {}
    spec = app.registry().get("ompl-RRTConnect")
    records = []
    for i, (step, scene) in enumerate(zip(stream, regime_scenes(sc, stream), strict=True)):
        world = worlds.get(id(scene)) or worlds.setdefault(id(scene), app.world_for(sc, scene))
        r = solve(world, spec, step.start, step.goal, seed=seed + i, budget_ms=deadline_ms)
        records.append(
            QueryRecord(
                BASELINE,
                i,
                r.status.value,
                r.total_time_ms,
                "ompl-RRTConnect" if r.solved else None,
            )
        )
    summary = summarize_policy(BASELINE, records, deadline_ms)
    summary["censored"] = {}
    return summary, {
        "times": [r.time_ms if r.status == Status.SOLVED.value else None for r in records],
        "records": records,
    }


def pool_runs(
    label: str, runs: list[tuple[dict[str, Any], dict[str, Any]]], deadline_ms: float
) -> tuple[dict[str, Any], dict[str, Any]]:
    """One row from a policy's runs on the same queries: its figures over every run's
    queries, its counters summed, and each run's own p95 (`p95_by_run`)."""
    summaries, extras = [s for s, _ in runs], [e for _, e in runs]
    if len(runs) == 1:
        return {**summaries[0], "p95_by_run": [summaries[0]["p95_ms"]]}, extras[0]
    records = [r for e in extras for r in e["records"]]
    out = summarize_policy(label, records, deadline_ms)
    censored: dict[str, int] = {}
    for s in summaries:
        for arm, n in s.get("censored", {}).items():
            censored[arm] = censored.get(arm, 0) + n
    out["censored"] = censored
    last = summaries[-1]
    if "roadmap" in last:  # a supervisor's (the baseline has none of these)
        out["rss_peak_mb"] = max(
            (s["rss_peak_mb"] for s in summaries),
            key=lambda r: (r["supervisor"] or 0) + sum(w or 0 for w in r["workers"]),
        )
        out["roadmap"], out["tuner"] = last["roadmap"], last["tuner"]
        for k in ("prm_tuning", "cutoff_restarts"):
            out[k] = sum(s[k] for s in summaries)
        out["decisions_ahead"] = cost_summary(c for e in extras for c in e["decision_costs_ms"])
        rq = [s["roadmap_queries"] for s in summaries]
        out["roadmap_queries"] = {
            **{
                k: [sum(q[k][0] for q in rq), sum(q[k][1] for q in rq)]
                for k in ("before_tuning", "after_tuning", "recent")
            },
            "paths_learned": sum(q["paths_learned"] for q in rq),
            "recent_by_run": [list(q["recent"]) for q in rq],
        }
    out["p95_by_run"] = [s["p95_ms"] for s in summaries]
    extra: dict[str, Any] = {
        "times": [t for e in extras for t in e["times"]],
        "records": records,
    }
    if "cancel_latency_ms" in extras[-1]:
        for k in ("cancel_latency_ms", "overhead_ms"):
            extra[k] = [v for e in extras for v in e[k]]
        extra["stats"] = extras[-1]["stats"]
    return out, extra


def check_policies(
    policies: tuple[str, ...],
    arms: tuple[str, ...] | None,
    workers: int,
    deadline_ms: float,
    roadmap_params: dict[str, Any] | None = None,
) -> None:
    """Every policy can serve the portfolio (a ValueError naming the first that cannot):
    a fixed policy on an arm outside it would otherwise answer every query invalid. The
    roadmap's starting parameters are the roadmap arm's (a ParamError otherwise)."""
    portfolio = tuple(arms or SupervisorConfig.arms)
    roadmap = SupervisorConfig.roadmap_arm
    app.registry().get(roadmap).params(roadmap_params)
    req = AllocationRequest(max(1, workers), deadline_ms, portfolio, "check", roadmap)
    for spec in policies:
        try:
            make_policy(spec).allocate(req, TimeToSolutionStats(), np.random.default_rng(0))
        except ValueError as e:
            raise ValueError(f"{e} (race-bench --arms sets the portfolio)") from None


def race_bench(
    scenarios: list[str],
    policies: tuple[str, ...] = DEFAULT_POLICIES,
    queries: int = 40,
    deadline_ms: float = 1000.0,
    seed: int = 0,
    workers: int = 2,
    single_arms: bool = False,
    on_progress: Callable[[str], None] | None = None,
    streams: tuple[str, ...] = ("scenario",),
    reachability: tuple[bool, ...] = (True,),
    arms: tuple[str, ...] | None = None,
    roadmap_params: dict[str, Any] | None = None,
    tuner: tuple[bool, ...] = (True,),
    warm_roadmap: bool = False,
    runs: int = 1,
) -> dict[str, Any]:
    """Every policy on each scenario's query streams, then the baseline (and, with
    single_arms, each fixed policy's arm alone for equation 2). on_progress gets a line as
    each part starts. One entry per (scenario, stream). reachability: run each policy with
    the supervisor's infeasible answers on, off (labelled "(no grid)"), or both. arms: the
    supervisor's portfolio (None: its default). roadmap_params: the background roadmap's
    starting parameters; tuner: each policy with the PRM tuner on, off ("(no tuner)"), or
    both. warm_roadmap: each policy's stream starts once its background roadmap is built
    (in idle time) instead of on a cold map. runs: each policy (and the baseline) this many
    times on the same queries, run r with seed + RUN_SEED_STEP * r (a fresh supervisor, a
    fresh learner), pooled into one row (`pool_runs`); run r of every policy and of the
    baseline comes before run r + 1 of any, in `run_order`."""
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs!r}")

    def progress(line: str) -> None:
        if on_progress is not None:
            on_progress(f"[race-bench] {line}")

    out: dict[str, Any] = {
        "host": platform.node(),
        "seed": seed,
        "queries": queries,
        "deadline_ms": deadline_ms,
        "workers": workers,
        "arms": list(arms or SupervisorConfig.arms),
        "roadmap_params": dict(roadmap_params or {}),
        "warm_roadmap": warm_roadmap,
        "runs": runs,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "scenarios": [],
    }
    cancels: list[float] = []
    overheads: list[float] = []
    extras: dict[str, Any] = {}
    for name, kind in itertools.product(scenarios, streams):
        sc = app.scenario(name)
        stream = make_stream(sc, kind, queries, seed)
        entry: dict[str, Any] = {"scenario": sc.name, "stream": kind, "policies": []}
        tag = f"{sc.name}" if kind == "scenario" else f"{sc.name} --stream {kind}"
        variants = list(itertools.product(policies, reachability, tuner))
        # each variant's runs, then the baseline's (the last)
        parts: list[list[tuple[dict[str, Any], dict[str, Any]]]] = [
            [] for _ in range(len(variants) + 1)
        ]
        for r in range(runs):
            for v in run_order(len(variants) + 1, r):
                run_seed = seed + RUN_SEED_STEP * r
                if v == len(variants):
                    progress(f"{tag}: baseline {BASELINE}{_run_tag(r, runs)}")
                    parts[v].append(run_baseline(sc, stream, deadline_ms, run_seed))
                    continue
                policy, reach, tune = variants[v]
                label = policy_label(policy, reach, tune)
                progress(f"{tag}: {label} ({queries} queries{_run_tag(r, runs)})")
                parts[v].append(
                    run_policy(
                        sc,
                        policy,
                        stream,
                        deadline_ms,
                        workers,
                        run_seed,
                        reach,
                        arms,
                        roadmap_params,
                        tune,
                        warm_roadmap,
                    )
                )
        for v, (policy, reach, tune) in enumerate(variants):
            summary, extra = pool_runs(policy_label(policy, reach, tune), parts[v], deadline_ms)
            cancels += extra["cancel_latency_ms"]
            overheads += extra["overhead_ms"]
            entry["policies"].append(summary)
            extras[f"{sc.name}/{kind}/{summary['policy']}"] = extra
        summary, extra = pool_runs(BASELINE, parts[len(variants)], deadline_ms)
        entry["policies"].append(summary)
        extras[f"{sc.name}/{kind}/{BASELINE}"] = extra
        if single_arms:
            arms = tuple(
                sorted(
                    {p.split(":", 1)[1].split(",")[0] for p in policies if p.startswith("fixed:")}
                )
            )
            progress(f"{sc.name}: single-arm runs for equation 2 ({', '.join(arms)})")
            entry["single_arm_ms"] = single_arm_times(
                sc, arms, [(st.start, st.goal) for st in stream], deadline_ms, seed
            )
        entry["p95_ratios"] = p95_ratios(entry, extras, deadline_ms, seed)
        out["scenarios"].append(entry)

    out["cancel_latency_ms"] = sample_stats(cancels)
    out["overhead_ms"] = sample_stats(overheads)
    out["_extras"] = extras
    return out


def run_order(n: int, r: int) -> list[int]:
    """The order of n policies (the baseline last) in run r of --runs: forward in even runs,
    backward in odd ones (A B C, C B A, ...), so that a machine whose speed drifts over the
    bench weighs on every policy alike, not on the ones run last."""
    order = list(range(n))
    return order if r % 2 == 0 else order[::-1]


def _run_tag(r: int, runs: int) -> str:
    return f", run {r + 1} of {runs}" if runs > 1 else ""


def p95_ratios(
    entry: dict[str, Any], extras: dict[str, Any], deadline_ms: float, seed: int
) -> dict[str, Any]:
    """The first policy's p95 against each other's on the same queries, with its
    RATIO_LEVEL paired-bootstrap interval (bench/stats.py): a ratio whose interval holds 1
    is one this run cannot decide. It resamples the queries, not a policy's own randomness
    (a learner's early races), which can move a ratio more between seeds."""
    rows = entry["policies"]
    charged = [
        [
            max(charged_ms(t or 0.0, t is not None, deadline_ms), 1e-6)
            for t in extras[f"{entry['scenario']}/{entry['stream']}/{p['policy']}"]["times"]
        ]
        for p in rows
    ]
    against = []
    for p, times in zip(rows[1:], charged[1:], strict=True):
        ratio, low, high = paired_ratio_interval(charged[0], times, 95.0, RATIO_LEVEL, seed=seed)
        against.append(
            {
                "policy": p["policy"],
                "ratio": round(ratio, 3),
                "low": round(low, 3),
                "high": round(high, 3),
            }
        )
    return {"of": rows[0]["policy"], "level": RATIO_LEVEL, "against": against}


def format_report(result: dict[str, Any]) -> str:
    """The per-scenario tables (an unsolved query counts as the deadline), memory, cancel
    latency and supervisor overhead."""
    lines = []
    for entry in result["scenarios"]:
        lines += [
            "",
            f"{entry['scenario']}  stream {entry.get('stream', 'scenario')}  "
            f"({result['queries']} queries{_runs_text(result)}, deadline "
            f"{result['deadline_ms']:.0f} ms; an unsolved query counts as the deadline)",
            f"{'policy':<18} {'solved':>7} {'p50':>9} {'p95':>9} {'p99':>9} {'max':>9}"
            f" {'P pred':>6} {'P meas':>6} {'cal.err':>7}  wins / censored",
        ]
        for p in entry["policies"]:
            wins = ", ".join(f"{k}:{v}" for k, v in sorted(p["wins"].items()))
            cens = ", ".join(f"{k}:{v}" for k, v in sorted(p.get("censored", {}).items()))
            figures = " ".join(
                f"{fmt_num(p[k]):>9}" for k in ("p50_ms", "p95_ms", "p99_ms", "max_ms")
            )
            cal = " ".join(
                f"{'-' if p.get(k) is None else format(p[k], '.3f'):>{w}}"
                for k, w in (
                    ("predicted_p_deadline", 6),
                    ("measured_p_deadline", 6),
                    ("calibration_error", 7),
                )
            )
            infeasible = (
                f"  [infeasible {p['infeasible']}, p50 {p['infeasible_p50_ms']:.0f} ms]"
                if p.get("infeasible")
                else ""
            )
            lines.append(
                f"{p['policy']:<18} {p['solved']:>3}/{p['queries']:<3} {figures} {cal}  {wins}"
                + (f" / {cens}" if cens else "")
                + infeasible
            )
            rq = p.get("roadmap_queries") or {}
            (b_ok, b_n), (a_ok, a_n) = (
                rq.get("before_tuning", (0, 0)),
                rq.get("after_tuning", (0, 0)),
            )
            r_ok, r_n = rq.get("recent", (0, 0))
            if (b_n or a_n) and p.get("tuner", True):
                lines.append(
                    f"{'':<18} roadmap queries connected: {b_ok}/{b_n} before the PRM tuner's "
                    f"first change, {a_ok}/{a_n} after ({p.get('prm_tuning', 0)} changes), "
                    f"{r_ok}/{r_n} of the last {r_n}" + _each_run(rq)
                )
            elif b_n:
                lines.append(
                    f"{'':<18} roadmap queries connected: {b_ok}/{b_n} (no tuner), "
                    f"{r_ok}/{r_n} of the last {r_n}" + _each_run(rq)
                )
            by_run = p.get("p95_by_run") or []
            if len(by_run) > 1:
                lines.append(f"{'':<18} p95 of each run: " + ", ".join(fmt_num(v) for v in by_run))
            ahead = p.get("decisions_ahead") or {}
            if ahead.get("n"):
                lines.append(
                    f"{'':<18} decisions drawn ahead: {ahead['n']}, each p50 "
                    f"{fmt_num(ahead['wall_p50_ms'])} ms (CPU {fmt_num(ahead['cpu_p50_ms'])}), "
                    f"p95 {fmt_num(ahead['wall_p95_ms'])} ms (CPU {fmt_num(ahead['cpu_p95_ms'])})"
                )
            if p.get("cutoff_restarts"):
                lines.append(
                    f"{'':<18} runs cut at their arm's restart cutoff: {p['cutoff_restarts']}"
                )
            missed = p.get("unsolved") or []
            if 0 < len(missed) <= UNSOLVED_PRINTED:
                lines += [f"{'':<18} {_missed_text(m)}" for m in missed]
        ratios = entry.get("p95_ratios")
        if ratios and ratios["against"]:
            lines.append(
                f"p95 of {ratios['of']} / each other's, {ratios['level']:.0%} paired bootstrap "
                "over the queries: "
                + ", ".join(
                    f"{r['policy']} {r['ratio']:.2f} [{r['low']:.2f}, {r['high']:.2f}]"
                    for r in ratios["against"]
                )
            )
        rss = [p["rss_peak_mb"] for p in entry["policies"] if "rss_peak_mb" in p]
        if rss:
            worst = max(
                rss, key=lambda r: (r["supervisor"] or 0) + sum(w or 0 for w in r["workers"])
            )
            total = (worst["supervisor"] or 0) + sum(w or 0 for w in worst["workers"])
            lines.append(
                f"peak RSS: supervisor {worst['supervisor']:.0f} MB, workers "
                f"{[round(w or 0) for w in worst['workers']]} MB, total {total:.0f} MB"
            )
    c, o = result["cancel_latency_ms"], result["overhead_ms"]
    lines += [
        "",
        f"cancel latency p50 {c['p50']} ms, p95 {c['p95']} ms",
        "supervisor overhead per query (reply minus the winner's solve) "
        f"p50 {o['p50']} ms, p95 {o['p95']} ms",
    ]
    return "\n".join(lines)


def _each_run(rq: dict[str, Any]) -> str:
    """The last queries' connections of each run (pooled figures hide a run that failed)."""
    by_run = rq.get("recent_by_run") or []
    if len(by_run) < 2:
        return ""
    return " (each run: " + ", ".join(f"{ok}/{n}" for ok, n in by_run) + ")"


def _missed_text(m: dict[str, Any]) -> str:
    """An unsolved query's line: what its race decided and what each job did."""
    tried = ", ".join(f"{a} {st or 'running'} {fmt_num(t)}" for a, st, t in m["tried"])
    decided = f"decided {' + '.join(m['decided'])}; " if m.get("decided") else ""
    return f"query {m['query']} {m['status']} at {fmt_num(m['time_ms'])} ms: {decided}tried {tried}"


def _runs_text(result: dict[str, Any]) -> str:
    runs = result.get("runs", 1)
    return f" x {runs} runs, pooled" if runs > 1 else ""


def write_json(result: dict[str, Any], path: Path) -> None:
    public = {k: v for k, v in result.items() if not k.startswith("_")}
    path.write_text(json.dumps(public, indent=2))


def single_arm_times(
    sc: Scenario, arms: tuple[str, ...], stream, deadline_ms: float, seed: int
) -> dict[str, list[float | None]]:
    """Each arm alone, in this process (one core), on the same stream: the single-arm
    statistics that equation 2 combines."""
    world = app.world_for(sc)
    out: dict[str, list[float | None]] = {}
    for arm in arms:
        spec = app.registry().get(arm)
        out[arm] = []
        for i, (s, g) in enumerate(stream):
            r = solve(world, spec, s, g, seed=seed + 7919 * i, budget_ms=deadline_ms)
            out[arm].append(r.total_time_ms if r.solved else None)
    return out


def plot(result: dict[str, Any], path: Path) -> None:
    """Measured P(path within t) per policy (solid) beside equation 2's prediction from the
    single-arm statistics (dashed): for fixed:A on n cores, P(t) = 1 - S_A(t)^n with S_A the
    Kaplan-Meier survival of A's single-core times (unsolved runs censored at the deadline).
    The paper's Figs. 8 and 9."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from metaplanner.policies.statistics import kaplan_meier

    def key(entry: dict[str, Any], p: dict[str, Any]) -> str:
        return f"{entry['scenario']}/{entry.get('stream', 'scenario')}/{p['policy']}"

    entries = result["scenarios"]
    fig, axes = plt.subplots(1, len(entries), figsize=(6.5 * len(entries), 4.8), squeeze=False)
    for ax, entry in zip(axes[0], entries, strict=True):
        tmax = result["deadline_ms"]
        ts = np.geomspace(0.5, tmax, 500)
        single = entry.get("single_arm_ms", {})
        for p in entry["policies"]:
            times = np.array(
                [t if t is not None else np.inf for t in result["_extras"][key(entry, p)]["times"]]
            )
            (line,) = ax.step(
                ts, [(times <= t).mean() for t in ts], where="post", label=p["policy"]
            )
            if p.get("predicted_p_deadline") is not None:  # calibration: predicted at T
                ax.plot([tmax], [p["predicted_p_deadline"]], "x", color=line.get_color(), ms=9)
            if p["policy"].startswith("fixed:"):
                arm = p["policy"].split(":", 1)[1].split(",")[0]
                runs = single.get(arm)
                if runs:
                    d = np.array([t if t is not None else tmax for t in runs])
                    cens = np.array([t is None for t in runs])
                    s_arm = kaplan_meier(d, cens).at_many(ts)
                    ax.plot(
                        ts, 1 - s_arm ** result["workers"], "--", color=line.get_color(), alpha=0.7
                    )
        ax.set_title(
            f"{entry['scenario']} / {entry.get('stream', 'scenario')} (dashed: equation 2 from "
            "single-arm runs; x: predicted P at the deadline)",
            fontsize=8,
        )
        ax.set_xscale("log")
        ax.set_xlabel("t [ms] (log)")
        ax.set_ylabel("P(path within t)")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
