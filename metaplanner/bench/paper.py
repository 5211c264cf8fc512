"""The SamPP paper's benchmark tables (section 4) beside our figures: the paper's numbers
(scenarios/tables/sampp_tables.json), each of our rows beside the paper's row for the same
arm and stage, the "x faster" ratio of the means (ours honest: unsolved runs at the budget),
and the issue's best-arm targets. Figures, never asserts."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from metaplanner.bench.defaults import DEFAULT_WARMUP
from metaplanner.bench.records import STAGE_P, STAGE_Q, STAGE_SOLVE, BenchResult, RowStats
from metaplanner.bench.runner import bench_scenario
from metaplanner.bench.tables import fmt_num
from metaplanner.errors import MetaplannerError

#: The issue's speed target: every row at least this many times faster than the paper's mean.
TARGET_SPEEDUP = 5.0
#: The speed issue's best-arm targets: scenario -> (statistic, limit [ms]) pairs. Reported,
#: never asserted.
BEST_ARM_TARGETS: dict[str, tuple[tuple[str, float], ...]] = {
    "scara-door-many": (("median", 3.0), ("p95", 10.0)),
    "dfl-door-many": (("median", 3.0), ("p95", 10.0)),
    "scara-door": (("p95", 5.0),),
    "dfl-door-narrow": (("p95", 5.0),),
    "dfl-door-very-narrow": (("p95", 5.0),),
    "vishard10-two-walls": (("median", 50.0),),
    "vishard10-three-walls": (("median", 300.0),),
}
#: The paper's figures (the product's own copy), keyed by the [bench] table's `paper_table`.
PAPER_TABLES_FILE = "tables/sampp_tables.json"
#: Milliseconds per unit named in a paper table.
_UNIT_MS = {"ms": 1.0, "s": 1000.0}


def paper_tables() -> dict[str, Any]:
    from metaplanner.model.scenario import builtin_dir

    with open(builtin_dir() / PAPER_TABLES_FILE, encoding="utf-8") as f:
        return json.load(f)


@dataclass(frozen=True)
class PaperFigures:
    """One table of the paper (a `paper_table` key): [min, max, sigma, mean] per row name,
    durations converted to ms."""

    key: str
    duration_ms: dict[str, tuple[float, float, float, float]]
    path_length: dict[str, tuple[float, float, float, float]]


def paper_figures(key: str, tables: dict[str, Any] | None = None) -> PaperFigures:
    """The figures under a dotted key such as "table2_double_four_links_door.narrow"; the unit
    is the nearest "unit" on the way down (default ms)."""
    node: Any = tables if tables is not None else paper_tables()
    unit = "ms"
    walked = []
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            valid = (
                sorted(k for k in node if not k.startswith("_")) if isinstance(node, dict) else []
            )
            raise MetaplannerError(
                f"paper table {key!r}: no {part!r} under {'.'.join(walked) or '(top)'}; "
                f"valid: {', '.join(valid)}"
            )
        node = node[part]
        walked.append(part)
        if isinstance(node, dict) and isinstance(node.get("unit"), str):
            unit = node["unit"]
    if not isinstance(node, dict) or "duration" not in node:
        raise MetaplannerError(f"paper table {key!r} has no 'duration' figures")
    if unit not in _UNIT_MS:
        raise MetaplannerError(f"paper table {key!r}: unknown unit {unit!r}")
    scale = _UNIT_MS[unit]

    def rows(d: dict[str, Any], k: float) -> dict[str, tuple[float, float, float, float]]:
        return {name: tuple(float(v) * k for v in vals) for name, vals in d.items()}  # type: ignore[misc]

    return PaperFigures(
        key=key,
        duration_ms=rows(node["duration"], scale),
        path_length=rows(node.get("path_length", {}), 1.0),
    )


def _paper_name(names: dict[str, Any], arm: str, stage: str) -> str | None:
    """The paper's row for an arm and stage: "RRT-vis", "PRM-vis-P" or "PRM-cla-5P"."""
    candidates = [arm] if stage == STAGE_SOLVE else [f"{arm}-{stage}", f"{arm}{stage}"]
    return next((c for c in candidates if c in names), None)


def _fig(vals: tuple[float, float, float, float] | None) -> dict[str, float] | None:
    if vals is None:
        return None
    return dict(zip(("min", "max", "std", "mean"), vals, strict=True))


def compare_row(row: RowStats, paper: PaperFigures) -> dict[str, Any]:
    """Our row beside the paper's: the paper's duration row for the same arm and stage; its
    path lengths (given on the P rows for PRM arms) beside our Q rows, whose paths they are.
    speedup = paper mean / our honest mean ("x faster"; our unsolved runs count as the
    budget), None without a paper row or a solved run."""
    d_name = _paper_name(paper.duration_ms, row.arm, row.stage)
    length_stage = {STAGE_SOLVE: STAGE_SOLVE, STAGE_Q: STAGE_P}.get(row.stage)
    l_name = (
        _paper_name(paper.path_length, row.arm, length_stage) if length_stage is not None else None
    )
    d = paper.duration_ms.get(d_name) if d_name else None
    ours = row.duration_ms["mean"]
    speedup = None  # no paper row, or no run solved (a time to fail is no speedup)
    if d is not None and row.solved > 0:
        speedup = d[3] / ours if ours > 0 else math.inf
    return {
        "arm": row.arm,
        "stage": row.stage,
        "row": d_name,
        "duration_ms": _fig(d),
        "path_length_row": l_name,
        "path_length": _fig(paper.path_length.get(l_name) if l_name else None),
        "speedup": speedup,
    }


def best_arm_targets(scenario: str, rows: Sequence[RowStats]) -> list[dict[str, Any]]:
    """The issue's best-arm targets for a scenario (none for most): for each, among the rows
    that answer a query (solve and Q rows) and solved every run, the lowest value of the
    statistic."""
    full = [r for r in rows if r.stage in (STAGE_SOLVE, STAGE_Q) and r.solved == r.runs]
    out = []
    for stat, limit in BEST_ARM_TARGETS.get(scenario, ()):
        best = min(full, key=lambda r: r.duration_ms[stat], default=None)
        value = best.duration_ms[stat] if best is not None else None
        out.append(
            {
                "statistic": stat,
                "limit_ms": limit,
                "best": best.label if best is not None else None,
                "value_ms": value,
                "met": value is not None and value <= limit,
            }
        )
    return out


def format_comparison(result: BenchResult, paper: PaperFigures) -> str:
    """Each row beside the paper's min / max / sigma / mean and the speedup."""
    h = result.header
    head = (
        f"{h.scenario} vs paper {paper.key}: {h.runs} runs, seed {h.seed}, "
        f"budget {h.budget_ms:g} ms (ours: an unsolved run counts as the budget), {h.cpu}\n"
    )
    cols = (
        f"{'row':<14} {'solved':>7} | ours [ms] {'min':>7} {'max':>8} {'std':>8} {'mean':>8} "
        f"{'median':>8} {'p95':>8} | paper [ms] {'min':>7} {'max':>8} {'std':>8} {'mean':>8} | "
        f"{'x faster':>8} | length ours / paper"
    )
    lines = [head + cols, "-" * len(cols)]
    for r in result.rows:
        c = compare_row(r, paper)
        d, pd, pl = r.duration_ms, c["duration_ms"], c["path_length"]
        ours = "          " + " ".join(
            f"{fmt_num(d[k], 2):>{7 if k == 'min' else 8}}"
            for k in ("min", "max", "std", "mean", "median", "p95")
        )
        if pd is not None:
            theirs = "           " + " ".join(
                f"{fmt_num(pd[k], 1):>{7 if k == 'min' else 8}}"
                for k in ("min", "max", "std", "mean")
            )
        else:
            theirs = f"{'(not in the paper)':>46}"
        s = c["speedup"]
        flag = "" if s is None else (" ok" if s >= TARGET_SPEEDUP else f" <{TARGET_SPEEDUP:g}")
        speed = f"{fmt_num(s, 1) + 'x' + flag:>11}" if s is not None else f"{'-':>11}"
        ln = r.path_length
        length = "-" if ln["mean"] is None else f"{fmt_num(ln['mean'])} +- {fmt_num(ln['std'])}"
        if pl is not None:
            length += f" / {fmt_num(pl['mean'])} +- {fmt_num(pl['std'])} ({c['path_length_row']})"
        lines.append(
            f"{r.label:<14} {f'{r.solved}/{r.runs}':>7} |{ours} |{theirs} |{speed} | {length}"
        )
    for t in best_arm_targets(h.scenario, result.rows):
        val = "none solved every run" if t["value_ms"] is None else f"{t['value_ms']:.2f} ms"
        lines.append(
            f"target: best arm's {t['statistic']} <= {t['limit_ms']:g} ms: {t['best'] or '-'} "
            f"{val} -> {'met' if t['met'] else 'NOT met'}"
        )
    return "\n".join(lines)


def comparison_json(result: BenchResult, paper: PaperFigures) -> dict[str, Any]:
    d = result.to_json()
    d["paper_table"] = paper.key
    d["paper"] = [compare_row(r, paper) for r in result.rows]
    for c in d["paper"]:
        if c["speedup"] is not None and math.isinf(c["speedup"]):
            c["speedup"] = None
    targets = best_arm_targets(result.header.scenario, result.rows)
    if targets:
        d["targets"] = targets
    return d


def paper_scenarios() -> list[tuple[str, str]]:
    """(scenario, paper_table key) of every built-in scenario with a `paper_table`."""
    from metaplanner import app
    from metaplanner.model.scenario import builtin_names

    out = []
    for name in builtin_names():
        sc = app.scenario(name)
        key = sc.bench.get("paper_table")
        if key:
            out.append((name, str(key)))
    return out


def suite_summary(docs: Sequence[dict[str, Any]]) -> str:
    """The issue's targets over a suite: per scenario the rows at least TARGET_SPEEDUP x faster
    than the paper's mean (those below with their ratio), and each best-arm target."""
    lines = []
    met = total = 0
    for d in docs:
        rows = [c for c in d["paper"] if c["speedup"] is not None]
        slow = [c for c in rows if c["speedup"] < TARGET_SPEEDUP]
        met, total = met + len(rows) - len(slow), total + len(rows)
        below = ", ".join(
            f"{c['arm']}{'' if c['stage'] == STAGE_SOLVE else '-' + c['stage']} {c['speedup']:.1f}x"
            for c in slow
        )
        lines.append(
            f"  {d['scenario']}: {len(rows) - len(slow)} of {len(rows)}"
            + (f"; below: {below}" if below else "")
        )
    lines.insert(
        0, f"rows at least {TARGET_SPEEDUP:g}x faster than the paper's mean: {met} of {total}"
    )
    for d in docs:
        for t in d.get("targets", ()):
            val = "-" if t["value_ms"] is None else f"{t['value_ms']:.2f} ms"
            lines.append(
                f"{d['scenario']}: best arm's {t['statistic']} <= {t['limit_ms']:g} ms: "
                f"{t['best'] or 'no arm solved every run'} {val} -> {'met' if t['met'] else 'NOT met'}"
            )
    return "\n".join(lines)


def paper_suite(
    planners: Sequence[str] | None,
    *,
    runs: int,
    seed: int,
    budget_ms: float | None,
    warmup: int = DEFAULT_WARMUP,
) -> Iterator[tuple[BenchResult, PaperFigures]]:
    """Every built-in scenario with a paper table, benched in turn (figures checked first)."""
    targets = paper_scenarios()
    if not targets:
        raise MetaplannerError("no built-in scenario has a [bench] paper_table")
    tables = paper_tables()
    figures = {name: paper_figures(key, tables) for name, key in targets}  # fail fast
    for name, _ in targets:
        res = bench_scenario(
            name, planners, runs=runs, seed=seed, budget_ms=budget_ms, warmup=warmup
        )
        yield res, figures[name]
