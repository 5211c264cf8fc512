"""race-bench through the CLI: a real supervisor with a real worker process, beside the
one-process baseline, with the honest summary (an unsolved query counts as the deadline)."""

from __future__ import annotations

import json

import pytest

from metaplanner.bench.races import QueryRecord, pool_runs, summarize_policy
from metaplanner.cli.main import main


def test_the_command_races_a_policy_and_the_baseline(tmp_path, capsys):
    out = tmp_path / "race.json"
    argv = ["race-bench", "planar-2link-spheres", "--policy", "fixed:RRT-vis", "--queries", "3"]
    argv += ["--deadline-ms", "3000", "--workers", "1", "--json", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "[race-bench] planar-2link-spheres: fixed:RRT-vis (3 queries)" in text
    assert "an unsolved query counts as the deadline" in text
    assert "cancel latency p50" in text
    doc = json.loads(out.read_text())
    (entry,) = doc["scenarios"]
    assert [p["policy"] for p in entry["policies"]] == ["fixed:RRT-vis", "ompl-rrtconnect"]
    rq = entry["policies"][0]["roadmap_queries"]  # the tuner's before/after (none raced here)
    assert rq == {
        "before_tuning": [0, 0],
        "after_tuning": [0, 0],
        "recent": [0, 0],
        "paths_learned": 0,
    }
    for p in entry["policies"]:
        assert p["queries"] == 3 and 0 <= p["solved"] <= 3
        assert 0 < p["p50_ms"] <= p["p95_ms"] <= p["p99_ms"] <= p["max_ms"]
        assert p["mean_ms"] <= p["max_ms"]
    assert set(doc["cancel_latency_ms"]) == {"p50", "p95"}
    assert not any(k.startswith("_") for k in doc)
    ratios = entry["p95_ratios"]  # the first policy's p95 against the baseline's, same queries
    assert ratios["of"] == "fixed:RRT-vis" and ratios["level"] == 0.9
    (base,) = ratios["against"]
    p95 = [p["p95_ms"] for p in entry["policies"]]
    assert base["policy"] == "ompl-rrtconnect"
    assert base["ratio"] == pytest.approx(p95[0] / p95[1], rel=1e-2)
    assert base["low"] <= base["ratio"] <= base["high"]
    assert "paired bootstrap over the queries: ompl-rrtconnect" in text


def test_an_unsolved_query_counts_as_the_deadline():
    recs = [
        QueryRecord("p", 0, "solved", 4.0, "RRT-vis"),
        QueryRecord("p", 1, "timeout", 1.0, None),  # stopped early: still the deadline
    ]
    s = summarize_policy("p", recs, deadline_ms=100.0)
    assert (s["solved"], s["queries"]) == (1, 2)
    assert s["max_ms"] == 100.0 and s["mean_ms"] == 52.0 and s["p50_ms"] == 52.0
    assert s["wins"] == {"RRT-vis": 1}


def test_an_infeasible_answer_counts_as_unsolved_and_is_reported_apart():
    recs = [
        QueryRecord("p", 0, "solved", 4.0, "RRT-vis"),
        QueryRecord("p", 1, "infeasible", 60.0, None),  # known early: unsolved all the same
    ]
    s = summarize_policy("p", recs, deadline_ms=100.0)
    assert (s["solved"], s["max_ms"]) == (1, 100.0)
    assert (s["infeasible"], s["infeasible_p50_ms"]) == (1, 60.0)


def test_the_grid_on_and_off_on_the_same_queries(tmp_path, capsys):
    """--reachability both: each policy with the daemon's infeasible answers and without, on
    the same stream, labelled apart."""
    out = tmp_path / "race.json"
    argv = ["race-bench", "planar-2link-spheres", "--policy", "fixed:RRT-vis", "--queries", "2"]
    argv += ["--stream", "random", "--deadline-ms", "2000", "--workers", "1"]
    argv += ["--reachability", "both", "--json", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "fixed:RRT-vis (no grid) (2 queries)" in text
    (entry,) = json.loads(out.read_text())["scenarios"]
    labels = [p["policy"] for p in entry["policies"]]
    assert labels == ["fixed:RRT-vis", "fixed:RRT-vis (no grid)", "ompl-rrtconnect"]
    assert all(p["queries"] == 2 for p in entry["policies"])


def test_arms_set_the_portfolio_every_policy_races(tmp_path, capsys):
    """--arms: the supervisor's single-query arms, OMPL's included, as `serve --arms`; a
    fixed policy on an arm outside the default portfolio races it, and the JSON records the
    portfolio."""
    out = tmp_path / "race.json"
    argv = ["race-bench", "planar-2link-spheres", "--policy", "fixed:ompl-RRTConnect"]
    argv += ["--arms", "RRT-vis,ompl-RRTConnect", "--queries", "2", "--deadline-ms", "3000"]
    argv += ["--workers", "1", "--json", str(out)]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["arms"] == ["RRT-vis", "ompl-RRTConnect"]
    raced = doc["scenarios"][0]["policies"][0]
    assert raced["policy"] == "fixed:ompl-RRTConnect"
    assert raced["wins"] == {"ompl-RRTConnect": raced["solved"]} and raced["solved"] >= 1
    assert main([*argv[:4], "--arms", "RRT-vis", "--queries", "1", "--workers", "1"]) == 2
    assert "ompl-RRTConnect not available" in capsys.readouterr().err


def test_a_sparse_roadmap_with_and_without_the_tuner_on_the_same_queries(tmp_path, capsys):
    """--roadmap-param starts every policy's map from those parameters, --tuner both runs each
    policy with the PRM tuner and without: the tuned row retunes (its map's parameters move
    off the start), the untuned one keeps them, and both report what their maps connected."""
    out = tmp_path / "race.json"
    argv = ["race-bench", "planar-2link-spheres", "--policy", "rrt+prm", "--queries", "30"]
    argv += ["--stream", "random", "--deadline-ms", "2000", "--seed", "1", "--tuner", "both"]
    argv += ["--warm-roadmap"]  # each map built before its first query: raced from the start
    argv += ["--roadmap-param", "max_conn_dist=3", "--roadmap-param", "query_conn_numb=1"]
    assert main([*argv, "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "rrt+prm (no tuner) (30 queries)" in text and "(no tuner), " in text
    doc = json.loads(out.read_text())
    assert doc["roadmap_params"] == {"max_conn_dist": 3, "query_conn_numb": 1}
    assert doc["warm_roadmap"] is True
    tuned, untuned, _ = doc["scenarios"][0]["policies"]
    assert (tuned["policy"], untuned["policy"]) == ("rrt+prm", "rrt+prm (no tuner)")
    assert untuned["prm_tuning"] == 0 and untuned["roadmap_queries"]["before_tuning"][1] > 0
    assert untuned["roadmap"]["params"]["max_conn_dist"] == 3.0
    assert tuned["prm_tuning"] >= 1 and tuned["roadmap"]["params"] != untuned["roadmap"]["params"]
    assert main([*argv[:4], "--roadmap-param", "no_such=1", "--queries", "1"]) == 2
    assert "no_such" in capsys.readouterr().err


def test_runs_pool_fresh_supervisors_on_the_same_queries(tmp_path, capsys):
    """--runs: each policy and the baseline R times on the same queries, each run a fresh
    supervisor with its own seed, the runs interleaved (every part of run 1, then run 2's in
    the reverse order); a row pools the runs and lists each run's p95."""
    out = tmp_path / "race.json"
    argv = ["race-bench", "planar-2link-spheres", "--policy", "fixed:RRT-vis"]
    argv += ["--policy", "fixed:RRT-cla", "--queries", "2", "--stream", "random"]
    argv += ["--deadline-ms", "2000", "--workers", "1", "--runs", "2"]
    assert main([*argv, "--json", str(out)]) == 0
    text = capsys.readouterr().out
    parts = [line.split(": ", 1)[1] for line in text.splitlines() if " of 2" in line]
    assert parts == [
        "fixed:RRT-vis (2 queries, run 1 of 2)",
        "fixed:RRT-cla (2 queries, run 1 of 2)",
        "baseline ompl-rrtconnect, run 1 of 2",
        "baseline ompl-rrtconnect, run 2 of 2",
        "fixed:RRT-cla (2 queries, run 2 of 2)",
        "fixed:RRT-vis (2 queries, run 2 of 2)",
    ]
    assert "x 2 runs, pooled" in text and "p95 of each run: " in text
    doc = json.loads(out.read_text())
    assert doc["runs"] == 2
    for p in doc["scenarios"][0]["policies"]:
        assert p["queries"] == 4 and len(p["p95_by_run"]) == 2
        assert sum(p["wins"].values()) == p["solved"]
        assert min(p["p95_by_run"]) <= p["max_ms"]
        if "roadmap_queries" in p:  # a supervisor's: the map's last queries of each run too
            rq = p["roadmap_queries"]
            assert len(rq["recent_by_run"]) == 2
            assert [sum(c) for c in zip(*rq["recent_by_run"], strict=True)] == rq["recent"]
    assert main([*argv[:-1], "0"]) == 2
    assert "--runs must be at least 1" in capsys.readouterr().err


def test_pooled_runs_are_summarised_over_every_run_and_their_counters_summed():
    def run(times, censored):
        recs = [
            QueryRecord(
                "p", i, "solved" if t is not None else "timeout", t or 1.0, "A" if t else None
            )
            for i, t in enumerate(times)
        ]
        s = summarize_policy("p", recs, 100.0)
        s["censored"] = censored
        return s, {"times": times, "records": recs}

    (a, ea), (b, eb) = run([1.0, 2.0], {"A": 1}), run([3.0, None], {"A": 2, "B": 1})
    row, extra = pool_runs("p", [(a, ea), (b, eb)], 100.0)
    assert row["queries"] == 4 and row["solved"] == 3 and row["wins"] == {"A": 3}
    assert row["max_ms"] == 100.0  # the unsolved one at the deadline, pooled too
    assert row["p95_by_run"] == [a["p95_ms"], b["p95_ms"]]
    assert row["p95_ms"] == summarize_policy("p", ea["records"] + eb["records"], 100.0)["p95_ms"]
    assert row["censored"] == {"A": 3, "B": 1}
    assert extra["times"] == [1.0, 2.0, 3.0, None]
    one, _ = pool_runs("p", [(a, ea)], 100.0)
    assert one == {**a, "p95_by_run": [a["p95_ms"]]}


def test_an_unsolved_query_is_reported_with_what_its_race_tried(tmp_path, capsys):
    """A query that times out is kept in the row's `unsolved` (the JSON) and printed under it:
    what the race decided and what each job did, so a lost query can be looked into."""
    out = tmp_path / "race.json"
    argv = ["race-bench", "vishard10-two-walls", "--policy", "fixed:RRT-cla", "--queries", "2"]
    argv += ["--stream", "random", "--deadline-ms", "2", "--workers", "1", "--json", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    (entry,) = json.loads(out.read_text())["scenarios"]
    row = entry["policies"][0]
    assert row["policy"] == "fixed:RRT-cla" and row["solved"] < 2
    missed = row["unsolved"]
    assert len(missed) == 2 - row["solved"]
    for m in missed:
        assert m["status"] == "timeout" and m["decided"] == ["RRT-cla"]
        assert [t[0] for t in m["tried"]][:1] == ["RRT-cla"]
        assert f"query {m['query']} timeout at" in text
    assert "decided RRT-cla; tried RRT-cla" in text


def test_a_row_says_what_the_decisions_drawn_ahead_cost(tmp_path, capsys):
    """adaptive decides ahead on the decisions thread (race/decisions.py): its row gives how
    many decisions were drawn there and their wall and CPU time; a fixed policy decides
    inline, with none."""
    out = tmp_path / "race.json"
    argv = ["race-bench", "planar-2link-spheres", "--policy", "adaptive", "--policy"]
    argv += ["fixed:RRT-vis", "--queries", "8", "--stream", "random", "--json", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    rows = {p["policy"]: p for p in json.loads(out.read_text())["scenarios"][0]["policies"]}
    ahead = rows["adaptive"]["decisions_ahead"]
    assert 1 <= ahead["n"] <= 8  # never more decisions than races
    assert 0 < ahead["cpu_p50_ms"] <= ahead["cpu_p95_ms"]
    assert 0 < ahead["wall_p50_ms"] <= ahead["wall_p95_ms"]
    assert rows["fixed:RRT-vis"]["decisions_ahead"]["n"] == 0
    assert text.count("decisions drawn ahead: ") == 1
