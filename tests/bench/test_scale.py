"""bench-scale: spheres added around the robot's reach but out of it, through the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from metaplanner import app
from metaplanner.bench.checks import random_states
from metaplanner.bench.naive import NaiveChecker
from metaplanner.bench.scale import SPHERE_RADIUS, scatter_region, scatter_spheres
from metaplanner.cli.main import main
from metaplanner.model.scene import Scene


@pytest.fixture(scope="module")
def region(planar):
    return scatter_region(planar, app.world_for(planar))


def test_added_spheres_never_touch_the_robot(planar, region):
    """Checked independently: the naive checker against the spheres alone, at random states
    (the sweep is a C-space grid with a margin, so no configuration can reach a sphere)."""
    spheres = scatter_spheres(region, 300, seed=3)
    naive = NaiveChecker(planar.robot, Scene(spheres))
    q = random_states(planar, 3000, np.random.default_rng(1))
    assert naive.validity(q).all()
    centres = np.array([o.pose.position for o in spheres])
    box_lo, box_hi = region.origin, region.origin + region.size
    assert (centres >= box_lo).all() and (centres <= box_hi).all()
    assert all(o.shape.radius == SPHERE_RADIUS for o in spheres)


def test_the_sets_are_nested_and_seeded(region):
    small = scatter_spheres(region, 10, seed=5)
    large = scatter_spheres(region, 40, seed=5)
    assert [o.pose for o in small] == [o.pose for o in large[:10]]
    assert [o.pose for o in scatter_spheres(region, 10, seed=6)] != [o.pose for o in small]


def test_the_command_prints_and_writes_each_count(tmp_path, capsys):
    out = tmp_path / "scale.json"
    argv = ["bench-scale", "planar-2link-spheres", "--obstacles", "0,25", "--runs", "2"]
    assert main([*argv, "--planner", "RRT-vis", "--planner", "RRT-cla", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "an unsolved run counts as the budget" in text
    assert "RRT-vis: from 0 to 25 added obstacles, solve p50 x" in text
    assert "WARNING" not in text
    doc = json.loads(out.read_text())
    assert doc["scenario"] == "planar-2link-spheres" and doc["arms"] == ["RRT-vis", "RRT-cla"]
    assert doc["runs"] == 2 and doc["budget_ms"] > 0 and doc["keep_out_m"] > 0.03
    assert [r["obstacles"] for r in doc["rows"]] == [0, 25]
    assert [r["total_obstacles"] for r in doc["rows"]] == [3, 28]
    for r in doc["rows"]:
        assert r["changed_states"] == 0 and r["checked_states"] > 2000
        assert r["us_per_state"] > 0 and 0 < r["free_fraction"] < 1
        for arm in ("RRT-vis", "RRT-cla"):
            a = r["arms"][arm]
            assert a["runs"] == 2 and 0 <= a["solved"] <= 2
            assert 0 < a["p50_ms"] <= a["p95_ms"] <= doc["budget_ms"] or a["solved"] < 2


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--obstacles", "10,x"], "--obstacles expects counts"),
        (["--obstacles", "-3"], "--obstacles expects counts >= 0"),
        (["--runs", "0"], "--runs must be >= 1"),
        (["--planner", "RRT-nope"], "unknown arm"),
        (["--obstacles", "10,1998"], "so at most 1997 can be added"),  # 3 in the scene
    ],
)
def test_bad_arguments_are_refused(argv, message, capsys):
    assert main(["bench-scale", "planar-2link-spheres", *argv]) == 2
    assert message in capsys.readouterr().err


def test_a_robot_with_too_many_joints_for_the_grid_sweep_is_refused(capsys):
    assert main(["bench-scale", "arm6-free", "--obstacles", "10", "--runs", "1"]) == 2
    assert "needs at most 3 joints; this robot has 6" in capsys.readouterr().err
