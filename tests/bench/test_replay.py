"""replay-bench: the policies raced on a table of measured solve times. A table measures
every arm on every query; a replay charges each query the time its cores' runs give (the
fastest, or the deadline), records the race as the supervisor does, and a learner learns on
it; the command goes from a scenario (or a saved table) to figures and JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from metaplanner.bench.replay import (
    ORACLE,
    TimeTable,
    measure_table,
    oracle_row,
    replay,
    replay_bench,
)
from metaplanner.cli.main import main

T = 1000.0


def synthetic(times: list[list[list[float]]], arms=("A", "B")) -> TimeTable:
    return TimeTable("toy", "random", 0, tuple(arms), T, np.asarray(times, dtype=float))


def test_a_table_measures_every_arm_on_every_query_and_round_trips_through_json():
    table = measure_table("planar-2link-spheres", "random", 3, 1, ("RRT-vis", "BiRRT-vis"), 2, T)
    assert table.times.shape == (3, 2, 2)
    assert np.isfinite(table.times).all() and (table.times > 0).all()  # an easy scene
    back = TimeTable.from_json(json.loads(json.dumps(table.to_json())))
    assert back.arms == table.arms and (back.scenario, back.stream) == (
        "planar-2link-spheres",
        "random",
    )
    np.testing.assert_allclose(back.times, table.times, atol=1e-4)
    for bad in ({}, {"format": "x"}, {**table.to_json(), "times": [[[1.0]]]}):
        with pytest.raises(ValueError):
            TimeTable.from_json(bad)
    with pytest.raises(ValueError):
        synthetic([[[1.0, -2.0], [1.0, 1.0]]])


def test_a_replayed_race_is_won_by_its_cores_fastest_run_and_an_unsolved_one_costs_the_deadline():
    table = synthetic(
        [
            [[2.0, 5.0], [9.0, 9.0]],  # fixed:A's two cores run A's two runs: 2 wins
            [[7.0, 3.0], [1.0, 1.0]],
            [[math.inf, math.inf], [4.0, 4.0]],  # A never solves within the deadline
            [[1500.0, 6.0], [8.0, 8.0]],  # a run past the deadline is no solve
        ]
    )
    run = replay(table, "fixed:A", seed=0)
    np.testing.assert_allclose(run.times_ms, [2.0, 3.0, T, 6.0])
    assert run.solved.tolist() == [True, True, False, True]
    pair = replay(table, "fixed:A,B", seed=0)  # B's runs are equal: A's run drawn decides
    assert pair.times_ms[1] == 1.0 and pair.times_ms[2] == 4.0
    assert pair.times_ms[0] in (2.0, 5.0) and pair.allocations == {("A", "B"): 4}
    with pytest.raises(ValueError, match="roadmap"):
        replay(table, "rrt+prm", seed=0)
    with pytest.raises(ValueError, match="cores"):
        replay(table, "fixed:A", seed=0, cores=3)
    with pytest.raises(ValueError, match="not available"):
        replay(table, "fixed:C", seed=0)


def test_adaptive_learns_the_fast_arm_and_a_lagging_decision_is_reused():
    """A solves in ~1 ms, B in ~20 ms: adaptive's later races are A's, its p95 is far below
    fixed:B's; with lag 10 it decides once per 10 races."""
    rng = np.random.default_rng(3)
    q = 80
    a = rng.lognormal(0.0, 0.5, (q, 1, 4))
    b = rng.lognormal(3.0, 0.5, (q, 1, 4))
    table = synthetic(np.concatenate([a, b], axis=1).tolist())
    rows = {r.policy: r for r in replay_bench(table, ["adaptive", "fixed:B"], 2, 1, 2, 1)}
    assert rows["adaptive"].summary.p95 < 0.5 * rows["fixed:B"].summary.p95
    late = replay(table, "adaptive", seed=5)
    assert late.decisions == q
    assert late.allocations[("A", "A")] >= q // 2
    assert replay(table, "adaptive", seed=5, lag=10).decisions == q // 10
    # the same seed, the same figures: the replay has no machine in it
    np.testing.assert_array_equal(replay(table, "adaptive", seed=5).times_ms, late.times_ms)


def test_the_oracle_takes_each_querys_best_arms_and_bounds_every_fixed_allocation():
    """A is fast on even queries, B on odd ones: the oracle races A twice on the even ones
    and B twice on the odd ones: its p95 is far below either arm's alone and at most the
    pair's (which hedges the two regimes); where one arm is best on every query it is that
    arm twice."""
    rng = np.random.default_rng(1)
    q = 40
    fast, slow = rng.lognormal(0.0, 0.3, (q, 4)), rng.lognormal(3.0, 0.3, (q, 4))
    even = (np.arange(q) % 2 == 0)[:, None]
    table = synthetic(
        np.stack([np.where(even, fast, slow), np.where(even, slow, fast)], 1).tolist()
    )
    bound = oracle_row(table, 2, seed=0)
    assert bound.policy == ORACLE and dict(bound.allocations) == {("A", "A"): 20, ("B", "B"): 20}
    rows = replay_bench(table, ["fixed:A", "fixed:B", "fixed:A,B"], 2, 0, 2, 1)
    assert rows[-1].policy == ORACLE
    a, b, pair = (r.summary.p95 for r in rows[:-1])
    assert bound.summary.p95 < 0.2 * min(a, b) and bound.summary.p95 <= pair  # the hedge: close
    one = synthetic(np.stack([fast, slow], 1).tolist())
    assert dict(oracle_row(one, 2, seed=0).allocations) == {("A", "A"): q}


def test_the_command_replays_a_saved_table_to_figures_and_json(tmp_path, capsys):
    table = synthetic(
        np.random.default_rng(0).lognormal(0.0, 1.0, (30, 2, 3)).tolist(),
        arms=("RRT-vis", "BiRRT-vis"),
    )
    path = tmp_path / "t.json"
    path.write_text(json.dumps(table.to_json()))
    out = tmp_path / "r.json"
    argv = ["replay-bench", "--table", str(path), "--repeats", "2", "--json", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "p95 of adaptive / the best single arm's" in text
    assert "p95 of the oracle" in text
    doc = json.loads(out.read_text())["replays"][0]
    assert [p["policy"] for p in doc["policies"]] == [
        "adaptive",
        "fixed:RRT-vis",
        "fixed:BiRRT-vis",
    ]
    assert doc["oracle"]["p95_ms"] <= min(p["p95_ms"] for p in doc["policies"]) * 1.05
    for p in doc["policies"]:
        assert p["queries"] == 60 and p["solved"] == 60 and p["p95_ms"] >= p["p50_ms"] > 0
    assert main([*argv, "--lag", "0"]) == 2
    assert "lag must be >= 1" in capsys.readouterr().err
    path.write_text("{}")
    assert main(argv) == 2
    assert "not a replay table" in capsys.readouterr().err


def test_a_replayed_restart_doubles_its_cutoff_as_the_races_do():
    """Cut at 20 ms, the next run (30 ms) fits the doubled cutoff of 40: a path at 50 ms; with
    a fixed cutoff it would be cut again. Runs that all go past their cutoffs: no path."""
    from metaplanner.bench.replay import _with_restarts

    assert _with_restarts(np.array([100.0, 30.0, 5.0]), 20.0, T) == 50.0
    assert _with_restarts(np.array([100.0, 30.0]), None, T) == 100.0
    assert _with_restarts(np.array([100.0, 300.0]), 20.0, T) == math.inf
