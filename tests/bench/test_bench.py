"""`metaplanner bench`: flat run records, statistics over all runs (unsolved ones included),
the JSON schema, the PRM processing / query rows, OMPL's benchmark log, and rows beside the
paper's figures."""

from __future__ import annotations

import io
import json
import math
import sqlite3
from dataclasses import replace

import numpy as np
import pytest

from metaplanner import app
from metaplanner.bench.ompl_log import OMPL_STATUS_INDEX, OMPL_STATUS_NAMES, ompl_log_text
from metaplanner.bench.paper import best_arm_targets, compare_row, format_comparison, paper_figures
from metaplanner.bench.records import (
    STAGE_P,
    STAGE_Q,
    STAGE_SOLVE,
    BenchResult,
    RowStats,
    RunRecord,
    row_stats,
)
from metaplanner.bench.runner import bench_arms, run_bench
from metaplanner.bench.tables import format_table
from metaplanner.cli.main import main
from metaplanner.errors import MetaplannerError

ROW_KEYS = {
    "arm",
    "stage",
    "solved",
    "runs",
    "duration_ms",
    "path_length",
    "checks",
    "checks_per_s",
    "us_per_state",
}
DOC_KEYS = {"scenario", "runs", "seed", "host", "budget_ms", "arms"}


def _bench(sc, arms, runs, budget_ms=5000.0, seed=0):
    world = app.world_for(sc)
    specs = [app.registry().get(a) for a in arms]
    return run_bench(sc, world, specs, runs=runs, seed=seed, budget_ms=budget_ms, warmup=0)


@pytest.fixture(scope="module")
def result(planar) -> BenchResult:
    return _bench(planar, ["RRT-vis", "PRM-vis"], runs=3)


def _rec(t, solved, length=None, stage=STAGE_SOLVE, run=0):
    return RunRecord(
        scenario="s",
        arm="A",
        stage=stage,
        run=run,
        seed=run,
        status="solved" if solved else "timeout",
        solved=solved,
        time_ms=t,
        planning_ms=t / 2,
        path_length_norm=length,
        path_length_wl1=length,
        states=10 * (run + 1),
        motions=run,
    )


def test_unsolved_runs_count_as_the_budget_and_lengths_come_from_solved_runs():
    recs = [
        _rec(10.0, True, 5.0, run=0),
        _rec(20.0, False, run=1),  # stopped after 20 ms: counts as the 50 ms budget
        _rec(30.0, True, 7.0, run=2),
        _rec(0.0, False, run=3),  # gave up at once: still the budget, never 0
    ]
    (row,) = row_stats(recs, budget_ms=50.0)
    assert (row.solved, row.runs) == (2, 4)
    d = row.duration_ms
    charged = [10.0, 50.0, 30.0, 50.0]
    assert d["min"] == 10.0 and d["max"] == 50.0 and d["mean"] == 35.0 and d["median"] == 40.0
    assert d["std"] == pytest.approx(np.std(charged, ddof=1))
    assert d["p95"] == pytest.approx(np.percentile(charged, 95))
    p = row.path_length
    assert p["mean"] == 6.0 and p["min"] == 5.0 and p["max"] == 7.0
    assert p["std"] == pytest.approx(math.sqrt(2.0))
    assert row.checks == {"states": 25.0, "motions": 1.5}
    # per-state cost over the measured time: 100 states in 60 ms
    assert row.checks_per_s == pytest.approx(100 / 0.060)
    assert row.us_per_state == pytest.approx(600.0)
    (none,) = row_stats([_rec(3.0, False), _rec(4.0, False, run=1)], budget_ms=9.0)
    assert none.solved == 0 and none.duration_ms["mean"] == 9.0 and none.duration_ms["min"] == 9.0
    assert none.path_length == {"min": None, "max": None, "std": None, "mean": None}


def test_unsolved_runs_are_counted_not_dropped(planar):
    """A 1 ms budget is far below what RRT-cla needs here: the runs time out and still make
    up the duration statistics (at the budget) and the solved/runs rate."""
    res = _bench(planar, ["RRT-cla"], runs=3, budget_ms=1.0)
    assert len(res.records) == 3
    assert [r.run for r in res.records] == [0, 1, 2]
    assert [r.seed for r in res.records] == [0, 1, 2]
    unsolved = [r for r in res.records if not r.solved]
    assert unsolved, "a 1 ms budget should leave RRT-cla runs unsolved"
    for r in unsolved:
        assert r.status == "timeout" and r.path_length_norm is None and r.time_ms > 0
    (row,) = res.rows
    assert row.runs == 3 and row.solved == len(res.records) - len(unsolved)
    charged = [r.time_ms if r.solved else 1.0 for r in res.records]
    assert row.duration_ms["mean"] == pytest.approx(np.mean(charged))
    assert row.duration_ms["max"] == pytest.approx(max(charged))


def test_the_plain_table_has_a_row_per_arm_and_stage(result):
    lines = format_table(result).splitlines()
    assert lines[0].startswith("planar-2link-spheres: 3 runs")
    labels = [ln.split()[0] for ln in lines[3:]]
    assert labels == ["RRT-vis", "PRM-vis-P", "PRM-vis-Q"]


def test_records_are_flat_and_typed(result):
    for r in result.records:
        assert r.scenario == "planar-2link-spheres"
        assert r.stage in (STAGE_SOLVE, STAGE_P, STAGE_Q)
        assert isinstance(r.solved, bool) and r.time_ms >= r.planning_ms >= 0
        assert r.states >= 0 and r.motions >= 0
    h = result.header
    assert h.runs == 3 and h.seed == 0 and h.arms == ("RRT-vis", "PRM-vis")
    assert h.cpu and h.host and h.python and h.numpy and h.budget_ms == 5000.0
    assert h.total_s > 0 and h.dof == 2 and h.obstacles == 3


def test_json_schema_keys(result):
    doc = json.loads(json.dumps(result.to_json(), allow_nan=False))
    assert set(doc) == DOC_KEYS
    assert doc["scenario"] == "planar-2link-spheres" and doc["runs"] == 3 and doc["seed"] == 0
    assert doc["budget_ms"] == 5000.0
    for row in doc["arms"]:
        assert set(row) == ROW_KEYS
        assert row["checks_per_s"] > 0 and row["us_per_state"] > 0
        assert row["checks_per_s"] * row["us_per_state"] == pytest.approx(1e6)
        assert set(row["duration_ms"]) == {"min", "max", "std", "mean", "median", "p95"}
        assert set(row["path_length"]) == {"min", "max", "std", "mean"}
        assert set(row["checks"]) == {"states", "motions"}
    assert [(r["arm"], r["stage"]) for r in doc["arms"]] == [
        ("RRT-vis", "solve"),
        ("PRM-vis", "P"),
        ("PRM-vis", "Q"),
    ]


def test_prm_arms_give_a_processing_and_a_query_row_per_run(result):
    p = [r for r in result.records if r.arm == "PRM-vis" and r.stage == STAGE_P]
    q = [r for r in result.records if r.arm == "PRM-vis" and r.stage == STAGE_Q]
    assert [r.seed for r in p] == [r.seed for r in q] == [0, 1, 2]
    assert all(r.solved and r.path_length_norm is None and r.states > 0 for r in p)
    assert all(r.solved and r.path_length_norm is not None for r in q)
    rows = {r.label: r for r in result.rows}
    assert set(rows) == {"RRT-vis", "PRM-vis-P", "PRM-vis-Q"}
    assert rows["PRM-vis-P"].path_length["mean"] is None
    assert rows["PRM-vis-Q"].path_length["mean"] == pytest.approx(
        np.mean([r.path_length_norm for r in q])
    )
    assert rows["PRM-vis-P"].duration_ms["mean"] == pytest.approx(np.mean([r.time_ms for r in p]))


def test_a_roadmap_build_cut_short_leaves_an_unsolved_query_at_the_budget(planar):
    res = _bench(planar, ["PRM-cla-5"], runs=2, budget_ms=0.5)
    rows = {r.label: r for r in res.rows}
    assert rows["PRM-cla-5-P"].solved == 0 and rows["PRM-cla-5-P"].runs == 2
    assert rows["PRM-cla-5-Q"].solved == 0 and rows["PRM-cla-5-Q"].runs == 2
    assert all(r.status == "timeout" for r in res.records)
    q = [r for r in res.records if r.stage == STAGE_Q]
    assert all(r.time_ms == 0.0 and "no query" in r.message for r in q)  # what was measured
    d = rows["PRM-cla-5-Q"].duration_ms  # what it costs: the budget, in every statistic
    assert d["std"] == 0.0 and all(v == 0.5 for k, v in d.items() if k != "std")


# -- OMPL's benchmark log ---------------------------------------------------------------------


def _tokens_match(tokens, expected):
    return all(-len(tokens) <= i < len(tokens) and tokens[i] == t for i, t in expected.items())


def parse_ompl_log(text: str) -> dict:
    """A reader following ompl_benchmark_statistics.py's readBenchmarkLog: optional lines are
    recognised by expected tokens at given positions and otherwise un-read; multi-line values
    run from <<<| to |>>>; run rows are split on '; ' with the last piece dropped."""
    f = io.StringIO(text)

    def value(index, expected, required=True):
        pos = f.tell()
        tokens = f.readline().split()
        if not _tokens_match(tokens, expected):
            f.seek(pos)
            if required:
                raise ValueError(f"expected {expected}, got {tokens}")
            return None
        return tokens[index]

    def multiline(required=True):
        pos = f.tell()
        if not f.readline().startswith("<<<|"):
            f.seek(pos)
            if required:
                raise ValueError("expected <<<|")
            return None
        out, line = "", f.readline()
        while not line.startswith("|>>>"):
            if line == "":
                raise ValueError("missing |>>>")
            out, line = out + line, f.readline()
        return out

    exp: dict = {"version": value(-1, {1: "version"}, required=False)}
    exp["name"] = value(-1, {0: "Experiment"})
    nprops = int(value(0, {-2: "experiment", -1: "properties"}, required=False) or 0)
    exp["properties"] = {}
    for _ in range(nprops):
        name_type, val = f.readline().strip().split(" = ")
        exp["properties"]["".join(name_type.split(" ")[:-1])] = val
    exp["host"] = value(-1, {0: "Running"})
    line = f.readline()
    assert line.startswith("Starting")
    exp["date"] = " ".join(line.split()[2:])
    exp["setup"] = multiline()
    exp["cpuinfo"] = multiline(required=False)
    exp["seed"] = int(value(0, {-2: "random", -1: "seed"}))
    exp["timelimit"] = float(value(0, {-3: "seconds", -2: "per", -1: "run"}))
    exp["memorylimit"] = float(value(0, {-3: "MB", -2: "per", -1: "run"}))
    exp["runcount"] = int(value(0, {-3: "runs", -2: "per", -1: "planner"}, required=False) or -1)
    exp["totaltime"] = float(value(0, {-3: "collect", -2: "the", -1: "data"}))
    nenums = int(value(0, {-2: "enum"}, required=False) or 0)
    exp["enums"] = [f.readline()[:-1].split("|") for _ in range(nenums)]
    nplanners = int(value(0, {-1: "planners"}))
    exp["planners"] = {}
    for _ in range(nplanners):
        name = f.readline()[:-1]
        ncommon = int(f.readline().split()[0])
        common = [f.readline() for _ in range(ncommon)]
        nrun_props = int(f.readline().split()[0])
        props = []
        for _ in range(nrun_props):
            fields = f.readline().split()
            props.append(("_".join(fields[:-1]), fields[-1]))
        nruns = int(f.readline().split()[0])
        runs = []
        for _ in range(nruns):
            cells = f.readline().split("; ")[:-1]
            assert len(cells) == len(props), (cells, props)
            runs.append(
                {
                    p[0]: None if not x or x in ("nan", "inf") else float(x)
                    for p, x in zip(props, cells, strict=True)
                }
            )
        assert f.readline().strip() == ".", "progress properties are not expected"
        exp["planners"][name] = {"common": common, "props": props, "runs": runs}
    assert f.read() == ""
    return exp


def test_the_ompl_log_parses_like_ompl_benchmark_statistics(result):
    specs = {s.name: s for s in app.registry().specs()}
    log = parse_ompl_log(ompl_log_text(result, specs))
    assert log["name"] == "planar-2link-spheres" and log["version"] == "0.1.0"
    assert log["properties"] == {"dof": "2", "obstacles": "3"}
    assert log["seed"] == 0 and log["runcount"] == 3 and log["timelimit"] == 5.0
    assert "AMD" in log["cpuinfo"] or log["cpuinfo"].startswith("Model name")
    assert log["enums"] == [["status", *OMPL_STATUS_NAMES]]
    assert list(log["planners"]) == ["RRT-vis", "PRM-vis"]
    prop_names = [p for p, _ in log["planners"]["PRM-vis"]["props"]]
    assert prop_names == sorted(prop_names)
    types = dict(log["planners"]["PRM-vis"]["props"])
    assert types["time"] == "REAL" and types["solved"] == "BOOLEAN" and types["status"] == "ENUM"
    assert {"processing_time", "query_time", "state_checks"} <= set(types)
    rrt = [r for r in result.records if r.arm == "RRT-vis"]
    for rec, row in zip(rrt, log["planners"]["RRT-vis"]["runs"], strict=True):
        assert row["time"] == pytest.approx(rec.planning_ms / 1000)
        assert row["total_time"] == pytest.approx(rec.time_ms / 1000)
        assert row["solved"] == 1.0 and row["status"] == 6.0
        assert row["path_length_norm"] == pytest.approx(rec.path_length_norm)
    prm = log["planners"]["PRM-vis"]["runs"]
    p = [r for r in result.records if r.arm == "PRM-vis" and r.stage == STAGE_P]
    assert [r["processing_time"] for r in prm] == pytest.approx([r.time_ms / 1000 for r in p])
    assert any(c.startswith("max_conn_dist = ") for c in log["planners"]["PRM-vis"]["common"])


def test_unsolved_runs_in_the_ompl_log_leave_lengths_empty(planar):
    res = _bench(planar, ["RRT-cla"], runs=2, budget_ms=1.0)
    log = parse_ompl_log(ompl_log_text(res))
    runs = log["planners"]["RRT-cla"]["runs"]
    for rec, row in zip(res.records, runs, strict=True):
        if not rec.solved:
            assert row["solved"] == 0.0 and row["status"] == 4.0  # OMPL's TIMEOUT
            assert row.get("path_length_norm") is None  # absent or empty, as OMPL writes


def test_the_installed_ompl_reader_loads_the_log_into_a_database(result, tmp_path):
    tools = pytest.importorskip("ompl.tools")
    path = tmp_path / "bench.log"
    path.write_text(ompl_log_text(result), encoding="utf-8")
    db = tmp_path / "bench.db"
    tools.readBenchmarkLog(str(db), [str(path)], False)
    with sqlite3.connect(db) as c:
        ((name, runcount, seed),) = c.execute("SELECT name, runcount, seed FROM experiments")
        assert (name, runcount, seed) == ("planar-2link-spheres", 3, "0")
        counts = dict(
            c.execute(
                "SELECT p.name, count(*) FROM runs r JOIN plannerConfigs p ON r.plannerid = p.id "
                "GROUP BY p.name"
            )
        )
        assert counts == {"RRT-vis": 3, "PRM-vis": 3}
        (n,) = c.execute("SELECT count(*) FROM runs WHERE solved = 1 AND status = 6").fetchone()
        assert n == 6


# -- beside the paper ------------------------------------------------------------------------


def test_rows_beside_the_paper_with_the_speedup(result):
    paper = paper_figures("table3_two_links_scara_door_very_narrow")
    rows = {r.label: r for r in result.rows}
    c = compare_row(rows["RRT-vis"], paper)
    assert c["row"] == "RRT-vis" and c["duration_ms"]["mean"] == 9.0
    assert c["speedup"] == pytest.approx(9.0 / rows["RRT-vis"].duration_ms["mean"])
    assert c["path_length"]["mean"] == 54.0
    q = compare_row(rows["PRM-vis-Q"], paper)
    assert q["row"] == "PRM-vis-Q" and q["duration_ms"]["mean"] == 9.0
    assert q["path_length_row"] == "PRM-vis-P" and q["path_length"]["mean"] == 46.0
    pp = compare_row(rows["PRM-vis-P"], paper)
    assert pp["duration_ms"]["mean"] == 127.0 and pp["path_length"] is None
    text = format_comparison(result, paper)
    line = next(ln for ln in text.splitlines() if ln.startswith("RRT-vis "))
    assert "9.0" in line and f"{c['speedup']:.1f}x" in line


def test_paper_figures_convert_units_and_name_rows_like_the_paper():
    t1 = paper_figures("table1_vishard10.scenario1_two_walls")
    assert t1.duration_ms["RRT-vis"] == pytest.approx((86.0, 1309.0, 422.0, 387.0))
    assert t1.path_length["RRT-cla"] == (65.0, 97.0, 9.4, 77.2)
    t2 = paper_figures("table2_double_four_links_door.very_narrow")
    row = RowStats("PRM-cla-5", STAGE_Q, 1, 1, {"mean": 10.0}, {}, {})
    c = compare_row(row, t2)
    assert c["row"] == "PRM-cla-5Q" and c["path_length_row"] == "PRM-cla-5P"
    assert c["speedup"] == pytest.approx(11.4)
    failed = RowStats("RRT-vis", STAGE_SOLVE, 0, 3, {"mean": 1.0}, {}, {})
    assert compare_row(failed, t2)["speedup"] is None  # a time to fail is no speedup
    with pytest.raises(MetaplannerError, match=r"valid: .*narrow"):
        paper_figures("table2_double_four_links_door.nope")


def test_best_arm_target_is_reported_over_complete_query_rows():
    def row(arm, stage, p95, solved=20):
        d = {"min": 1, "max": 1, "std": 0, "mean": 1, "median": p95 / 2, "p95": p95}
        return RowStats(arm, stage, solved, 20, d, {}, {})

    rows = [
        row("RRT-vis", STAGE_SOLVE, 12.0),
        row("PRM-vis", STAGE_P, 1.0),
        row("PRM-vis", STAGE_Q, 8.0),
        row("RRT-cla", STAGE_SOLVE, 2.0, solved=19),
    ]
    median, p95 = best_arm_targets("scara-door-many", rows)  # the p50 <= 3, p95 <= 10
    assert p95["best"] == "PRM-vis-Q" and p95["met"] and p95["value_ms"] == 8.0
    assert median["statistic"] == "median" and median["limit_ms"] == 3.0
    assert median["value_ms"] == 4.0 and not median["met"]  # RRT-cla's 1.0 is not complete
    assert best_arm_targets("planar-2link-spheres", rows) == []


# -- the command ------------------------------------------------------------------------------


def test_default_arms_come_from_the_scenario(planar):
    assert bench_arms(planar) == ["RRT-vis", "RRT-cla"]
    assert bench_arms(planar, ["PRM-vis"]) == ["PRM-vis"]


def test_the_command_prints_a_table_and_writes_json_and_the_ompl_log(tmp_path, capsys):
    out_json, out_log = tmp_path / "b.json", tmp_path / "b.log"
    argv = ["bench", "planar-2link-spheres", "--planner", "RRT-vis", "--planner", "PRM-vis"]
    argv += ["--runs", "2", "--warmup", "0", "--json", str(out_json), "--ompl-log", str(out_log)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    for label in (
        "RRT-vis",
        "PRM-vis-P",
        "PRM-vis-Q",
        "2/2",
        "an unsolved run counts as the budget",
    ):
        assert label in text
    doc = json.loads(out_json.read_text())
    assert set(doc) == DOC_KEYS and doc["runs"] == 2
    assert all(set(row) == ROW_KEYS for row in doc["arms"])
    log = parse_ompl_log(out_log.read_text())
    assert list(log["planners"]) == ["RRT-vis", "PRM-vis"]


def test_the_json_can_go_to_stdout_with_the_table_on_stderr(capsys):
    argv = ["bench", "planar-2link-spheres", "--planner", "RRT-vis", "--runs", "1", "--warmup"]
    assert main([*argv, "0", "--json", "-"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["arms"][0]["arm"] == "RRT-vis"
    assert "RRT-vis" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--planner", "RRT-nope"], "unknown arm"),
        (["--runs", "0"], "--runs must be >= 1"),
        (["--budget-ms", "-1"], "--budget-ms must be > 0"),
        (["--warmup", "-1"], "--warmup must be >= 0"),
    ],
)
def test_bad_arguments_fail_before_running(argv, message, capsys):
    assert main(["bench", "planar-2link-spheres", *argv]) == 2
    assert message in capsys.readouterr().err


def test_the_paper_suite_prints_rows_beside_the_paper_and_writes_them_as_json(
    tmp_path, capsys, monkeypatch
):
    from metaplanner.bench import paper

    monkeypatch.setattr(
        paper,
        "paper_scenarios",
        lambda: [("planar-2link-spheres", "table3_two_links_scara_door_very_narrow")],
    )
    out_json, out_log = tmp_path / "suite.json", tmp_path / "suite.log"
    argv = ["bench", "--suite", "paper", "--runs", "2", "--warmup", "0", "--planner", "RRT-vis"]
    assert main([*argv, "--json", str(out_json), "--ompl-log", str(out_log)]) == 0
    text = capsys.readouterr().out
    assert "vs paper table3_two_links_scara_door_very_narrow" in text
    assert "x faster" in text and "rows at least 5x faster than the paper" in text
    (doc,) = json.loads(out_json.read_text())
    assert set(doc) >= DOC_KEYS
    assert doc["paper_table"] == "table3_two_links_scara_door_very_narrow"
    (paper_row,) = doc["paper"]
    assert paper_row["row"] == "RRT-vis" and paper_row["duration_ms"]["mean"] == 9.0
    assert paper_row["speedup"] == pytest.approx(9.0 / doc["arms"][0]["duration_ms"]["mean"])
    log = parse_ompl_log((tmp_path / "suite-planar-2link-spheres.log").read_text())
    assert list(log["planners"]) == ["RRT-vis"]


def test_the_speedup_uses_the_honest_mean():
    """A row whose unsolved runs stopped early must not look faster than the paper: its mean
    (and so the "x faster") counts them at the budget."""
    paper = paper_figures("table3_two_links_scara_door_very_narrow")  # RRT-vis mean 9 ms
    recs = [_rec(1.0, True, 5.0), _rec(0.0, False, run=1)]
    recs = [replace(r, arm="RRT-vis") for r in recs]
    (row,) = row_stats(recs, budget_ms=99.0)
    assert row.duration_ms["mean"] == 50.0
    assert compare_row(row, paper)["speedup"] == pytest.approx(9.0 / 50.0)


def test_every_status_has_an_ompl_status():
    from metaplanner.planning.results import Status

    assert set(OMPL_STATUS_INDEX) == {s.value for s in Status}
    assert all(0 <= i < len(OMPL_STATUS_NAMES) for i in OMPL_STATUS_INDEX.values())
    assert OMPL_STATUS_NAMES[OMPL_STATUS_INDEX["solved"]] == "Exact solution"
    assert OMPL_STATUS_NAMES[OMPL_STATUS_INDEX["timeout"]] == "Timeout"
