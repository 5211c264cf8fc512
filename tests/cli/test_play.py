"""`metaplanner play` through the real Zenoh API: every built-in script at high speed (an
in-process daemon on a free loopback port) with no published path colliding with the ground
truth, re-checked here with the independent pairwise-FCL check; `--connect` to a daemon in
another process; `--rerun save:` read back; `--list` and bad input."""

from __future__ import annotations

import json
import signal
from collections import defaultdict

import numpy as np
import pytest
from rerun.chunk import RrdReader

from metaplanner import app
from metaplanner.adapters.rerun import paths as P
from metaplanner.cli.main import main
from metaplanner.guidance.scripts import builtin_scripts, load_script
from tests.support.daemon import start_daemon

SCRIPTS = builtin_scripts()
FAST = ["--speed", "4", "--duration", "3", "--deadline-ms", "20000"]


def _play(tmp_path, capsys, *args: str) -> dict:
    out = tmp_path / "play.json"
    rc = main(["play", *args, "--json", str(out)])
    cap = capsys.readouterr()
    text = cap.out
    assert out.exists(), f"play exited {rc} without a result: {cap.err.strip()}\n{text}"
    result = json.loads(out.read_text())
    assert rc == (0 if result["summary"]["invalid_paths_published"] == 0 else 1), text
    assert "latency" in text and "without path" in text and "door with" in text
    return result


def test_list_prints_one_script_per_line(capsys):
    assert main(["play", "--list"]) == 0
    assert capsys.readouterr().out.split() == SCRIPTS
    assert {
        "person-past-scara-door",
        "pillar-push-dfl-door-narrow",
        "crowd-scara-door-many",
        "goal-unreachable-dfl-door-narrow",
    } <= set(SCRIPTS)


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_script_at_high_speed_publishes_no_invalid_path(tmp_path, capsys, name):
    result = _play(tmp_path, capsys, name, *FAST)
    s = result["summary"]
    assert result["script"] == name and s["invalid_paths_published"] == 0, s["invalid_paths"]
    steps = result["steps"]
    assert len(steps) == 61 and steps[-1]["t_s"] == pytest.approx(3.0)
    assert s["triggers"] == 31  # 10 Hz for 3 s, the first at t = 0
    lat = s["latency_ms"]
    assert lat["p50"] is not None and lat["p50"] <= lat["p95"] <= lat["max"] <= 20_000
    for side in ("with", "without"):
        g = s["guidance"][side]
        assert g["runs"] == 1 and 0 < g["time_to_goal_s"]["p50"] <= 2.5
    assert all(np.linalg.norm(st["force"]) <= 2.0 + 1e-6 for st in steps)


def test_published_paths_pass_an_independent_check_against_the_ground_truth(tmp_path, capsys):
    """Every path play received, re-checked with plain pairwise FCL (tests/support) against the
    scenario with the scripted obstacles as play's ground truth had them for that path."""
    import msgspec

    from metaplanner.model.scene import Mutation, MutationOp
    from metaplanner.model.schema import ObstacleSpec, obstacle_from_spec
    from tests.support.collisions import independent_collisions

    script = load_script("pillar-push-dfl-door-narrow")
    sc = app.scenario(script.scenario)
    result = _play(
        tmp_path, capsys, script.name, "--speed", "4", "--duration", "4", "--deadline-ms", "20000"
    )
    assert result["summary"]["paths_published"] == len(result["paths"]) >= 1
    for p in result["paths"]:
        scene = sc.scene()
        for oid, o in p["truth"].items():
            if o is None:
                if oid in scene:
                    scene.apply(Mutation(MutationOp.REMOVE, oid))
            else:
                ob = obstacle_from_spec(msgspec.convert({"id": oid, **o}, ObstacleSpec))
                scene.apply(Mutation(MutationOp.UPSERT, oid, ob.shape, ob.pose))
        assert p["valid"] is True
        assert independent_collisions(sc.robot, scene, np.asarray(p["path"])) == [], p["trigger_id"]


def test_connect_to_a_daemon_in_another_process_and_read_back_the_recording(tmp_path, capsys):
    d = start_daemon("--scenario", "dfl-door-narrow")
    rrd = tmp_path / "play.rrd"
    try:
        result = _play(
            tmp_path,
            capsys,
            "goal-unreachable-dfl-door-narrow",
            "--connect",
            d.endpoint,
            "--namespace",
            d.namespace,
            *FAST,
            "--rerun",
            f"save:{rrd}",
        )
        assert result["summary"]["invalid_paths_published"] == 0
        # a script for another scenario is refused, naming both
        assert (
            main(
                [
                    "play",
                    "person-past-scara-door",
                    "--connect",
                    d.endpoint,
                    "--namespace",
                    d.namespace,
                ]
            )
            == 2
        )
        assert "needs 'scara-door'" in capsys.readouterr().err
    finally:
        assert d.stop(signal.SIGTERM) == 0, d.output()
    rows: dict[str, int] = defaultdict(int)
    for c in RrdReader(rrd).stream().to_chunks():
        if not c.is_static:
            rows[c.entity_path] += c.num_rows
    assert rows["/" + P.truth_path("pillar2")] >= 2  # its pose moved in the ground truth
    held = sum(st["valid"] is not None for st in result["steps"])
    assert rows["/" + P.PLAY_VALID] == held and rows["/" + P.CSPACE_DOOR] == 61
    assert rows["/" + P.WORLD_DOOR_GUIDED + "/skeleton"] == 61
    assert rows["/" + P.CSPACE_FORCE] == 61 and rows["/" + P.CSPACE_FREE] >= 1


@pytest.mark.parametrize(
    ("args", "error"),
    [
        (["no-such-script"], "no such file or built-in script"),
        ([], "name a script"),
        (["person-past-scara-door", "--speed", "0"], "--speed must be > 0"),
        (
            ["person-past-scara-door", "--rerun", "file.rrd"],
            "expected spawn, save:FILE.rrd or connect:URL",
        ),
    ],
)
def test_bad_input_is_one_line(capsys, args, error):
    assert main(["play", *args]) == 2
    assert error in capsys.readouterr().err


def test_a_malformed_script_names_the_file_and_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'scenario = "scara-door"\nduration_s = 5\n[[obstacles]]\nid = "x"\nposition = [0, 0]\n'
    )
    assert main(["play", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml: obstacles[0].position" in err, err
