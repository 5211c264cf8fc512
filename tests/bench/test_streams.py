"""race-bench's query streams (seeded, on any scenario) and its calibration figures, through
the CLI and directly."""

from __future__ import annotations

import json

import numpy as np

from metaplanner import app
from metaplanner.bench.races import QueryRecord, calibration
from metaplanner.bench.streams import SWITCH_EVERY, make_stream, regime_scenes
from metaplanner.cli.main import main


def test_switching_flips_the_door_between_its_regimes_through_scene_updates():
    sc = app.scenario("dfl-door-broad")
    steps = make_stream(sc, "switching", 2 * SWITCH_EVERY + 1, seed=1)
    assert [i for i, s in enumerate(steps) if s.mutations] == [SWITCH_EVERY, 2 * SWITCH_EVERY]
    assert [s.regime for s in steps[::SWITCH_EVERY]] == ["A", "B", "A"]
    scenes = regime_scenes(sc, steps)
    narrow = {o.id: o for o in app.scenario("dfl-door-very-narrow").scene().obstacles()}
    broad = {o.id: o for o in sc.scene().obstacles()}
    assert {o.id: o for o in scenes[SWITCH_EVERY].obstacles()} == narrow != broad
    assert {o.id: o for o in scenes[2 * SWITCH_EVERY].obstacles()} == broad
    for st, scene in zip(steps, scenes, strict=True):  # every query is valid where it is asked
        w = app.world_for(sc, scene)
        assert w.is_valid(st.start) and w.is_valid(st.goal)


def test_random_and_mixed_streams_are_seeded_and_collision_free(planar):
    world = app.world_for(planar)
    for kind in ("random", "mixed"):
        a = make_stream(planar, kind, 6, seed=3)
        b = make_stream(planar, kind, 6, seed=3)
        assert all(np.array_equal(x.start, y.start) for x, y in zip(a, b, strict=True))
        assert all(world.is_valid(s.start) and world.is_valid(s.goal) for s in a)
        assert not any(s.mutations for s in a)
    # the generic switching regime for a scenario without a partner moves one obstacle
    steps = make_stream(planar, "switching", SWITCH_EVERY + 1, seed=3)
    assert len(steps[SWITCH_EVERY].mutations) == 1


def test_the_reachable_stream_keeps_only_pairs_the_grid_connects():
    """On scara-door a share of random pairs lie in free regions the grid proves unconnected
    (they can only be answered infeasible); the reachable stream draws none of them."""
    from metaplanner.bench.streams import _grid

    sc = app.scenario("scara-door")
    grid = _grid(app.world_for(sc), sc)
    assert grid is not None
    random_pairs = make_stream(sc, "random", 30, seed=1)
    reachable = make_stream(sc, "reachable", 30, seed=1)
    assert any(grid.disconnected(s.start, s.goal) for s in random_pairs)
    assert not any(grid.disconnected(s.start, s.goal) for s in reachable)
    again = make_stream(sc, "reachable", 30, seed=1)
    assert all(np.array_equal(x.goal, y.goal) for x, y in zip(reachable, again, strict=True))


def test_calibration_compares_predicted_and_measured_p_within_the_deadline():
    recs = [
        QueryRecord("p", 0, "solved", 10.0, "A", 0.9),
        QueryRecord("p", 1, "solved", 150.0, "A", 0.9),  # solved, but after the deadline
        QueryRecord("p", 2, "timeout", 100.0, None, 0.1),
        QueryRecord("p", 3, "solved", 20.0, "A", 0.1),
    ]
    c = calibration(recs, deadline_ms=100.0)
    assert c["measured_p_deadline"] == 0.5 and c["predicted_p_deadline"] == 0.5
    # deciles: 0.9 predicted, 1/2 measured; 0.1 predicted, 1/2 measured: 0.4 off each
    assert c["calibration_error"] == 0.4
    assert c["brier"] == round((0.01 + 0.81 + 0.01 + 0.81) / 4, 4)
    none = calibration([QueryRecord("b", 0, "solved", 5.0, "X")], 100.0)
    assert none["predicted_p_deadline"] is None and none["measured_p_deadline"] == 1.0


def test_race_bench_streams_through_the_cli(tmp_path, capsys):
    out = tmp_path / "race.json"
    argv = ["race-bench", "planar-2link-spheres", "--policy", "adaptive", "--queries", "2"]
    argv += ["--stream", "random", "--deadline-ms", "3000", "--workers", "1", "--json", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "planar-2link-spheres  stream random" in text and "cal.err" in text
    (entry,) = json.loads(out.read_text())["scenarios"]
    assert entry["stream"] == "random"
    adaptive, baseline = entry["policies"]
    assert 0.0 <= adaptive["predicted_p_deadline"] <= 1.0
    assert adaptive["measured_p_deadline"] <= adaptive["solved"] / 2  # within the deadline
    assert adaptive["calibration_error"] is not None and baseline["predicted_p_deadline"] is None
    assert adaptive["p95_ms"] > 0
