"""The benchmark commands: `bench`, `bench-checks`, `race-bench`, `replay-bench`,
`bench-repair`, `bench-scale`. Argument parsing and printing only; the work is in
metaplanner.bench (loaded when a command runs, not with the parser)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from metaplanner.bench.defaults import (
    CHECK_MOTIONS,
    CHECK_STATES,
    DEFAULT_BUDGET_MS,
    DEFAULT_RUNS,
    DEFAULT_WARMUP,
    REPAIR_VERTICES,
    SCALE_ARMS,
    SCALE_COUNTS,
    SCALE_RUNS,
    STREAMS,
)
from metaplanner.errors import MetaplannerError

Sub = argparse._SubParsersAction


def _write(path: str, text: str) -> None:
    """Write to a file, or to stdout for "-"."""
    if path == "-":
        sys.stdout.write(text)
    else:
        Path(path).write_text(text, encoding="utf-8")


def _write_json(path: str, doc: Any) -> None:
    _write(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")


def _out(json_path: str | None) -> TextIO:
    """Tables go to stdout, unless the JSON does ("-"): then to stderr."""
    return sys.stderr if json_path == "-" else sys.stdout


def _suffixed(path: str, scenario: str) -> str:
    p = Path(path)
    return str(p.with_name(f"{p.stem}-{scenario}{p.suffix or '.log'}"))


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise MetaplannerError(f"{name} must be > 0, got {value}")


def _add_runs(p: argparse.ArgumentParser, arms: str, runs: int, runs_help: str, per: str) -> None:
    """--planner, --runs, --seed and --budget-ms, as every benchmark over seeds takes them."""
    p.add_argument(
        "--planner",
        action="append",
        metavar="ARM",
        help=f"arm to run (repeatable; default: {arms})",
    )
    p.add_argument("--runs", type=int, default=runs, help=runs_help)
    p.add_argument("--seed", type=int, default=0, help="run i uses seed SEED + i")
    p.add_argument(
        "--budget-ms",
        type=float,
        default=None,
        help=f"budget {per} [ms] (default: the scenario's, else {DEFAULT_BUDGET_MS:g}); "
        "an unsolved run counts as the budget in every statistic",
    )


# -- bench ------------------------------------------------------------------------------------


def cmd_bench(args: argparse.Namespace) -> int:
    from metaplanner import app
    from metaplanner.bench.ompl_log import ompl_log_text
    from metaplanner.bench.paper import (
        comparison_json,
        format_comparison,
        paper_suite,
        suite_summary,
    )
    from metaplanner.bench.runner import bench_scenario, check_run_args
    from metaplanner.bench.tables import format_table

    check_run_args(args.runs, args.budget_ms, args.warmup)
    for a in args.planner or []:
        app.registry().get(a)  # unknown arms fail before anything runs
    common = {
        "runs": args.runs,
        "seed": args.seed,
        "budget_ms": args.budget_ms,
        "warmup": args.warmup,
    }
    specs = {s.name: s for s in app.registry().specs()}
    out = _out(args.json)
    if args.suite:
        if args.scenario:
            raise MetaplannerError("give a SCENARIO or --suite, not both")
        docs = []
        for res, figures in paper_suite(args.planner, **common):
            print(format_comparison(res, figures), end="\n\n", file=out, flush=True)
            docs.append(comparison_json(res, figures))
            if args.ompl_log:
                _write(_suffixed(args.ompl_log, res.header.scenario), ompl_log_text(res, specs))
        print(suite_summary(docs), file=out)
        if args.json:
            _write_json(args.json, docs)
        return 0
    if not args.scenario:
        raise MetaplannerError("give a SCENARIO (see `metaplanner scenarios`) or --suite paper")
    res = bench_scenario(args.scenario, args.planner, **common)
    print(format_table(res), file=out)
    if args.json:
        _write_json(args.json, res.to_json())
    if args.ompl_log:
        _write(args.ompl_log, ompl_log_text(res, specs))
    return 0


def add_bench(sub: Sub) -> None:
    p = sub.add_parser(
        "bench",
        help="the SamPP paper's benchmark table for a scenario (or --suite paper: every table)",
    )
    p.add_argument("scenario", nargs="?", help="a scenario file or built-in scenario name")
    _add_runs(
        p,
        "the scenario's [bench] arms, the paper's",
        DEFAULT_RUNS,
        "runs per arm (default 20)",
        "per run and stage",
    )
    p.add_argument(
        "--warmup",
        type=int,
        default=DEFAULT_WARMUP,
        help="untimed warm-up runs per arm (default 1)",
    )
    p.add_argument("--json", metavar="FILE", help="write the table as JSON ('-' for stdout)")
    p.add_argument(
        "--ompl-log",
        metavar="FILE",
        help="write OMPL's benchmark log (ompl_benchmark_statistics.py, Planner Arena); "
        "with --suite one FILE-<scenario>.log per scenario",
    )
    p.add_argument(
        "--suite",
        choices=["paper"],
        help="every built-in scenario with a paper_table, beside the paper's figures",
    )
    p.set_defaults(func=cmd_bench)


# -- bench-checks -----------------------------------------------------------------------------


def cmd_bench_checks(args: argparse.Namespace) -> int:
    from metaplanner.bench import checks

    if args.states < 1:
        raise MetaplannerError(f"--states must be >= 1, got {args.states}")
    if args.motions < 0:
        raise MetaplannerError(f"--motions must be >= 0, got {args.motions}")
    names = args.scenarios or checks.default_scenarios()
    from metaplanner import app

    for n in names:
        app.scenario(n)  # an unknown scenario fails before anything runs
    out = _out(args.json)
    print(
        f"{args.states} random states and up to {args.motions} motions from free starts per "
        f"scenario, seed {args.seed}: product (batched) beside naive python-fcl "
        "(one manager collide per shape, Python loop); us = microseconds per state or motion",
        file=out,
    )
    print(checks.table_header(), file=out, flush=True)
    rows = checks.bench_checks(
        names,
        states=args.states,
        motions=args.motions,
        seed=args.seed,
        on_row=lambda r: print(checks.table_line(r), file=out, flush=True),
    )
    for line in checks.summary_lines(rows):
        print(line, file=out)
    if args.json:
        _write_json(args.json, checks.to_json(rows))
    return 1 if any(r.mismatches or r.motion_mismatches for r in rows) else 0


def add_bench_checks(sub: Sub) -> None:
    p = sub.add_parser(
        "bench-checks",
        help="state and motion check costs, the product beside a naive python-fcl checker",
    )
    p.add_argument(
        "scenarios", nargs="*", help="scenario names or files (default: every built-in scenario)"
    )
    p.add_argument("--states", type=int, default=CHECK_STATES, help="random states per scenario")
    p.add_argument(
        "--motions", type=int, default=CHECK_MOTIONS, help="motions per scenario (free starts)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON ('-' for stdout)")
    p.set_defaults(func=cmd_bench_checks)


# -- bench-certify ----------------------------------------------------------------------------
def cmd_bench_certify(args: argparse.Namespace) -> int:
    from metaplanner import app
    from metaplanner.bench import certify

    if args.paths < 1:
        raise MetaplannerError(f"--paths must be >= 1, got {args.paths}")
    app.registry().get(args.planner)  # an unknown arm fails before anything runs
    for n in args.scenarios:
        app.scenario(n)
    out = _out(args.json)
    print(
        f"{args.paths} solves per scenario with {args.planner} (seed {args.seed}...): the "
        "certified check of each solved path beside the sampled dense re-check"
        + (" and the exact proof" if args.exact else "")
        + ", same paths",
        file=out,
    )
    print(certify.table_header(), file=out, flush=True)
    rows = []
    for n in args.scenarios:
        row = certify.bench_certify(
            n, args.planner, args.paths, args.seed, args.budget_ms, args.exact
        )
        rows.append(row)
        print(certify.table_line(row), file=out, flush=True)
    if args.json:
        _write_json(args.json, certify.to_json(rows))
    return 1 if any(r.refused for r in rows) else 0


def add_bench_certify(sub: Sub) -> None:
    p = sub.add_parser(
        "bench-certify",
        help="cost per path of the certified path check beside the sampled dense re-check",
    )
    p.add_argument("scenarios", nargs="+", help="scenario names or files")
    p.add_argument("--planner", default="RRT-cla", help="the arm that finds the paths")
    p.add_argument("--paths", type=int, default=10, help="solves per scenario")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--budget-ms", type=float, default=10_000.0, help="budget of each solve")
    p.add_argument(
        "--exact",
        action="store_true",
        help="also time the exact proof by FCL distances (seconds per path on mesh scenes)",
    )
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON ('-' for stdout)")
    p.set_defaults(func=cmd_bench_certify)


# -- race-bench -------------------------------------------------------------------------------


def _add_scenarios(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "scenarios", nargs="*", help="scenario names or files (default: planar-2link-spheres)"
    )


def cmd_race_bench(args: argparse.Namespace) -> int:
    from metaplanner.bench.races import (
        DEFAULT_POLICIES,
        check_policies,
        format_report,
        plot,
        race_bench,
        write_json,
    )
    from metaplanner.cli.daemon import parse_arms
    from metaplanner.cli.planning import param_overrides
    from metaplanner.model.scenario import builtin_names

    if args.suite == "paper":
        from metaplanner import app

        scenarios = [n for n in builtin_names() if "paper_table" in app.scenario(n).bench]
    else:
        scenarios = args.scenarios or ["planar-2link-spheres"]
    policies = tuple(args.policy) if args.policy else DEFAULT_POLICIES
    arms = parse_arms(args.arms)
    roadmap_params = param_overrides(args.roadmap_param, "--roadmap-param")
    if args.runs < 1:
        raise MetaplannerError(f"--runs must be at least 1, got {args.runs}")
    try:
        check_policies(policies, arms, args.workers, args.deadline_ms, roadmap_params)
    except ValueError as e:
        raise MetaplannerError(str(e)) from None
    result = race_bench(
        scenarios,
        policies,
        arms=arms,
        queries=args.queries,
        deadline_ms=args.deadline_ms,
        seed=args.seed,
        workers=args.workers,
        single_arms=bool(args.plot),
        on_progress=lambda line: print(line, flush=True),
        streams=tuple(dict.fromkeys(args.stream or ["scenario"])),
        reachability={"on": (True,), "off": (False,), "both": (True, False)}[args.reachability],
        roadmap_params=roadmap_params,
        tuner={"on": (True,), "off": (False,), "both": (True, False)}[args.tuner],
        warm_roadmap=args.warm_roadmap,
        runs=args.runs,
    )
    print(format_report(result))
    if args.json:
        write_json(result, Path(args.json))
    if args.plot:
        plot(result, Path(args.plot))
    return 0


def add_race_bench(sub: Sub) -> None:
    p = sub.add_parser(
        "race-bench", help="the supervisor with real workers: policies against the baseline"
    )
    _add_scenarios(p)
    p.add_argument("--suite", choices=["paper"], help="every scenario with a paper table")
    p.add_argument(
        "--policy", action="append", help="a policy (repeatable); default: all the standard ones"
    )
    p.add_argument(
        "--stream",
        action="append",
        choices=list(STREAMS),
        help="query stream (repeatable; default: scenario): the scenario's queries, random "
        "collision-free pairs, a scene switching between two regimes every 10 queries, "
        "queries from several regions, or random pairs the scene's grid does not prove "
        "unconnected (metaplanner/bench/streams.py)",
    )
    p.add_argument(
        "--arms",
        metavar="ARM,ARM,...",
        help="the supervisor's single-query arms for every policy, OMPL's included, as "
        "`serve --arms` (default: the daemon's portfolio)",
    )
    p.add_argument("--queries", type=int, default=40)
    p.add_argument("--deadline-ms", type=float, default=1000.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--reachability",
        choices=["on", "off", "both"],
        default="on",
        help="the daemon's infeasible answers from the scene's grid: as served (on), off "
        "(serve --no-reachability), or each policy both ways on the same queries",
    )
    p.add_argument(
        "--roadmap-param",
        action="append",
        metavar="NAME=VALUE",
        help="a starting parameter of the background roadmap for every policy (repeatable; "
        "the roadmap arm's, see `metaplanner arms`), e.g. a sparse map for the PRM tuner",
    )
    p.add_argument(
        "--tuner",
        choices=["on", "off", "both"],
        default="on",
        help="the PRM tuner as served (on), off, or each policy both ways on the same "
        'queries (labelled "(no tuner)"): what the tuner changes in the roadmap queries\' '
        "connections",
    )
    p.add_argument(
        "--warm-roadmap",
        action="store_true",
        help="before each policy's first query, wait until its background roadmap is built "
        "(in idle time, as a daemon that has served a while): the stream then measures the "
        "map's queries and the PRM tuner from the first query, not the race-time build",
    )
    p.add_argument(
        "--runs",
        type=int,
        default=1,
        help="each policy (and the baseline) this many times on the same queries, each run a "
        "fresh supervisor with its own seed, pooled into one row with each run's p95 beside "
        "it: a learner's early races move a p95 between runs more than the queries do",
    )
    p.add_argument("--json", help="write the figures as JSON")
    p.add_argument("--plot", help="draw P(path within t) per policy beside equation 2 (PNG)")
    p.set_defaults(func=cmd_race_bench)


# -- replay-bench -----------------------------------------------------------------------------


def cmd_replay_bench(args: argparse.Namespace) -> int:
    from metaplanner.bench.replay import (
        default_policies,
        format_rows,
        load_table,
        measure_table,
        replay_bench,
        rows_json,
    )
    from metaplanner.cli.daemon import parse_arms
    from metaplanner.constants import RACE_DEFAULT_ARMS

    out = _out(args.json)
    try:
        if args.table:
            if args.scenarios:
                raise MetaplannerError("name scenarios or --table, not both")
            tables = [load_table(Path(f)) for f in args.table]
        else:
            arms = parse_arms(args.arms) or RACE_DEFAULT_ARMS
            tables = []
            for name in args.scenarios or ["planar-2link-spheres"]:
                for stream in dict.fromkeys(args.stream or ["random"]):
                    print(
                        f"measuring {name} {stream}: {len(arms)} arms x {args.runs_per_arm} "
                        f"runs x {args.queries} queries",
                        file=out,
                        flush=True,
                    )
                    tables.append(
                        measure_table(
                            name,
                            stream,
                            args.queries,
                            args.seed,
                            arms,
                            args.runs_per_arm,
                            args.deadline_ms,
                            lambda line: print(line, file=out, flush=True),
                        )
                    )
        if args.save_tables:
            folder = Path(args.save_tables)
            folder.mkdir(parents=True, exist_ok=True)
            for t in tables:
                _write_json(str(folder / f"{t.scenario}-{t.stream}.json"), t.to_json())
        docs = []
        for t in tables:
            policies = args.policy or default_policies(t.arms)
            rows = replay_bench(t, policies, args.repeats, args.seed, args.cores, args.lag)
            print(format_rows(t, rows, args.lag) + "\n", file=out)
            docs.append(rows_json(t, rows, args.lag))
    except ValueError as e:
        raise MetaplannerError(str(e)) from None
    if args.json:
        _write_json(args.json, {"replays": docs})
    return 0


def add_replay_bench(sub: Sub) -> None:
    p = sub.add_parser(
        "replay-bench",
        help="the policies alone, raced on measured solve times (no machine noise)",
        description="Measure each arm on every query of a stream several times in one process "
        "(or load such a table), then race each policy's cores on those times with the "
        "supervisor's censoring and statistics: the same work for every policy, and a saved "
        "table replays to the same figures anywhere (metaplanner/bench/replay.py). No "
        "roadmap: rrt+prm and the roadmap's share are race-bench's.",
    )
    _add_scenarios(p)
    p.add_argument(
        "--stream",
        action="append",
        choices=list(STREAMS),
        help="query stream (repeatable; default: random), as race-bench's",
    )
    p.add_argument(
        "--arms", metavar="ARM,ARM,...", help="the arms measured (default: the daemon's portfolio)"
    )
    p.add_argument("--queries", type=int, default=100)
    p.add_argument(
        "--runs-per-arm",
        type=int,
        default=6,
        help="measured runs of each arm on each query (at least the cores)",
    )
    p.add_argument("--deadline-ms", type=float, default=1000.0)
    p.add_argument("--seed", type=int, default=1, help="the stream's and the replays' seed")
    p.add_argument(
        "--policy",
        action="append",
        help="a policy (repeatable; default: adaptive, "
        "each arm alone, the paper's RRT-vis,RRT-cla pair)",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="each policy this many times on the "
        "same table with fresh statistics, pooled (race-bench's --runs)",
    )
    p.add_argument("--cores", type=int, default=2)
    p.add_argument(
        "--lag",
        type=int,
        default=1,
        help="each decision used for this many races "
        "(the supervisor's decisions thread lags 10-20 races under a closed loop)",
    )
    p.add_argument(
        "--table",
        action="append",
        metavar="FILE",
        help="replay a saved table instead of measuring (repeatable)",
    )
    p.add_argument("--save-tables", metavar="DIR", help="write the measured tables here")
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON ('-' for stdout)")
    p.set_defaults(func=cmd_replay_bench)


# -- bench-repair -----------------------------------------------------------------------------


def cmd_bench_repair(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from metaplanner.bench.repair import MOVES, repair_vs_rebuild
    from metaplanner.bench.tables import text_table

    rows = repair_vs_rebuild(args.scenario, args.planner, args.vertices, args.seed)
    out = _out(args.json)
    moves = ", ".join(label for label, _ in MOVES)
    print(
        f"{args.scenario}: {args.planner} roadmap of {args.vertices} vertices, the pillar nearest "
        f"the reference path moved ({moves}); repair (re-check what the move may touch) "
        "against a rebuild from scratch to the repaired size with fresh samples",
        file=out,
    )
    print(text_table([asdict(r) for r in rows]), file=out)
    if args.json:
        _write_json(args.json, [asdict(r) for r in rows])
    return 0


def add_bench_repair(sub: Sub) -> None:
    p = sub.add_parser(
        "bench-repair", help="roadmap repair after an obstacle moves, against a rebuild"
    )
    p.add_argument("scenario")
    p.add_argument("--planner", default="PRM-vis", help="roadmap arm")
    p.add_argument("--vertices", type=int, default=REPAIR_VERTICES)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON ('-' for stdout)")
    p.set_defaults(func=cmd_bench_repair)


# -- bench-scale ------------------------------------------------------------------------------


def _counts(text: str) -> list[int]:
    try:
        counts = [int(c) for c in text.split(",") if c.strip()]
    except ValueError:
        raise MetaplannerError(
            f"--obstacles expects counts like 10,100,1000, got {text!r}"
        ) from None
    if not counts or any(c < 0 for c in counts):
        raise MetaplannerError(f"--obstacles expects counts >= 0, got {text!r}")
    return counts


def cmd_bench_scale(args: argparse.Namespace) -> int:
    from metaplanner import app
    from metaplanner.bench.runner import check_run_args
    from metaplanner.bench.scale import bench_scale, format_scale

    counts = _counts(args.obstacles)
    check_run_args(args.runs, args.budget_ms)
    arms = args.planner or list(SCALE_ARMS)
    for a in arms:
        app.registry().get(a)  # unknown arms fail before anything runs
    res = bench_scale(
        args.scenario, counts, arms, runs=args.runs, seed=args.seed, budget_ms=args.budget_ms
    )
    print(format_scale(res), file=_out(args.json))
    if args.json:
        _write_json(args.json, res.to_json())
    return 0


def add_bench_scale(sub: Sub) -> None:
    p = sub.add_parser(
        "bench-scale",
        help="solve time and per-state cost against the number of obstacles (spheres added "
        "around the robot's reach, the C-space unchanged)",
    )
    p.add_argument("scenario", help="a scenario file or built-in scenario name")
    p.add_argument(
        "--obstacles",
        default=SCALE_COUNTS,
        help=f"comma-separated counts of added spheres (default {SCALE_COUNTS})",
    )
    _add_runs(p, ", ".join(SCALE_ARMS), SCALE_RUNS, "solves per arm and count", "per solve")
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON ('-' for stdout)")
    p.set_defaults(func=cmd_bench_scale)


#: Registrars of the benchmark commands, in help order (cli/main.py adds them).
BENCH_SUBCOMMANDS: list[Callable[[Sub], None]] = [
    add_bench,
    add_bench_checks,
    add_bench_certify,
    add_race_bench,
    add_replay_bench,
    add_bench_repair,
    add_bench_scale,
]
