"""`metaplanner serve` through its command line: a robot file and a scene file served as the
daemon's scenario (the real daemon process, real Zenoh clients), and the errors a user gets
in one line with exit code 2, with nothing left running."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from metaplanner.cli.main import main
from metaplanner.model.scenario import builtin_dir
from tests.support.daemon import Daemon, free_port, start_daemon

PLANAR = (builtin_dir() / "robots" / "planar_2link.toml").resolve()
SCENE = """
name = "cell"
goal = [2.0, 0.5]
obstacles = [
    {id = "crate", kind = "box", size = [0.2, 0.2, 0.2], xyz = [2.5, 2.5, 0.0]},
    {id = "post", kind = "cylinder", radius = 0.05, length = 1.0, xyz = [-1.5, -1.5, 0.0]},
]
"""


@pytest.fixture(scope="module")
def served(tmp_path_factory) -> tuple[Daemon, Path]:
    """A daemon serving planar_2link.toml in a scene file; its temporary scenario is written
    under a directory of the test's own (TMPDIR)."""
    tmp = tmp_path_factory.mktemp("serve")
    scene = tmp / "cell.toml"
    scene.write_text(SCENE)
    (tmp / "tmpdir").mkdir()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("TMPDIR", str(tmp / "tmpdir"))
        d = start_daemon(
            "--robot", str(PLANAR), "--scene", str(scene), "--workers", "1", "--worker-nice", "0"
        )
    try:
        yield d, tmp
    finally:
        assert d.stop(signal.SIGTERM) == 0, d.output()


def test_serve_a_robot_file_and_a_scene_file(served):
    d, tmp = served
    with d.client() as c:
        c.wait_alive(10)
        sc = c.scene()
        assert sc["scenario"] == "cell" and sc["robot"]["name"] == "planar-2link"
        assert [o["id"] for o in sc["obstacles"]] == ["crate", "post"]
        lower, upper = np.array(sc["robot"]["lower"]), np.array(sc["robot"]["upper"])
        assert np.allclose(sc["start"], (lower + upper) / 2) and sc["goal"] == [2.0, 0.5]
        r = c.plan(sc["start"], sc["goal"], deadline_ms=3000)
        assert r["status"] == "solved", r
    # the scenario the workers read lives in the daemon's own temporary directory
    assert any(p.name.startswith("metaplanner-serve-") for p in (tmp / "tmpdir").iterdir())


def test_serve_worker_nice_0_keeps_the_workers_at_the_daemons_priority(served):
    """(the default, 5, is read by tests/race/test_supervisor.py)"""
    d, _ = served
    with d.client() as c:
        c.wait_alive(10)
        pids = [w["pid"] for w in c.stats()["workers"]]
    mine = os.getpriority(os.PRIO_PROCESS, 0)  # the daemon inherited it
    assert pids and all(os.getpriority(os.PRIO_PROCESS, p) == mine for p in pids)


def test_the_served_scenarios_directory_is_removed_at_shutdown(tmp_path, monkeypatch):
    scene = tmp_path / "cell.toml"
    scene.write_text(SCENE)
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    d = start_daemon("--robot", str(PLANAR), "--scene", str(scene), "--workers", "1")
    assert any(p.name.startswith("metaplanner-serve-") for p in tmp_path.iterdir())
    assert d.stop(signal.SIGINT) == 0, d.output()
    assert "metaplanner: stopped" in "".join(d.out)
    assert not any(p.name.startswith("metaplanner-serve-") for p in tmp_path.iterdir())


def test_a_busy_endpoint_is_one_line_and_exit_code_2(served, capsys):
    d, _ = served
    assert main(["serve", "--listen", d.endpoint, "--namespace", "busy", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: cannot serve: ") and "Address already in use" in err
    assert err.count("\n") == 1


@pytest.mark.parametrize(
    ("args", "error"),
    [
        (["--robot", str(PLANAR)], "error: --robot and --scene go together"),
        (["--workers", "0"], "error: --workers must be >= 1"),
        (["--namespace", "lab/*"], "error: namespace 'lab/*': must be a key expression"),
        (["--zenoh-config", "absent.json5"], "error: --zenoh-config absent.json5: no such file"),
        (["--scenario", "no-such-scenario"], "no such file or built-in scenario"),
        (
            ["--arms", "RRT-vis,no-such-arm"],
            "error: unknown arm 'no-such-arm'; valid: RRT-cla, RRT-vis,",
        ),
        (["--arms", "RRT-vis,RRT-vis"], "error: arms: RRT-vis, RRT-vis names an arm twice"),
        (["--arms", ","], "error: --arms: name at least one arm"),
        (["--worker-nice", "20"], "error: --worker-nice must be in [0, 19], got 20"),
        (["--restart-stale-ms", "0"], "expected milliseconds > 0 or 'never', got '0'"),
        (["--restart-stale-ms", "soon"], "expected milliseconds > 0 or 'never', got 'soon'"),
    ],
)
def test_bad_serve_arguments_are_one_line_and_exit_code_2(args, error, capsys):
    listen = ["--listen", f"tcp/127.0.0.1:{free_port()}"]
    assert main(["serve", *listen, *args]) == 2
    err = capsys.readouterr().err
    assert error in err and err.count("\n") == 1


def test_a_bad_scene_file_is_named_with_its_key(tmp_path, capsys):
    scene = tmp_path / "cell.toml"
    scene.write_text(SCENE.replace("radius = 0.05", "radius = -0.05"))
    listen = ["--listen", f"tcp/127.0.0.1:{free_port()}"]
    assert main(["serve", *listen, "--robot", str(PLANAR), "--scene", str(scene)]) == 2
    err = capsys.readouterr().err
    assert err == f"error: {scene}: obstacles[1].radius: expected `float` >= 1e-06\n"


def test_serve_races_the_arms_it_is_given_ompl_included():
    """`--arms` with an OMPL planner: a cold start hedges across the untried candidates (the
    two arms and, once the roadmap is ready, its query), so within two recorded races the
    OMPL arm has raced in the daemon and only the given arms (and the roadmap query) ever run.
    The daemon and its workers end without nanobind's "leaked" report (their startup heaps,
    frozen while serving, are thawed on the way out)."""
    d = start_daemon("--scenario", "planar-2link-spheres", "--arms", "ompl-RRTConnect,RRT-cla")
    try:
        with d.client() as c:
            c.wait_alive(10)
            sc = c.scene()
            ran: set[str] = set()
            for _ in range(6):  # untried first: the OMPL arm races by the second recorded race
                r = c.plan(sc["start"], sc["goal"], deadline_ms=5000)
                assert r["status"] == "solved", r
                ran |= {t["arm"] for t in r["tried"]}
                if "ompl-RRTConnect" in ran:
                    break
                time.sleep(0.3)  # the race is recorded once its loser has reported
            allowed = {"ompl-RRTConnect", "RRT-cla", "roadmap_query(PRM-vis)"}
            assert "ompl-RRTConnect" in ran and ran <= allowed
            last = c.stats()["supervisor"]["decisions"]["last"]
            assert set(last["jobs"]) <= allowed | {"roadmap_grow(PRM-vis)"}
    finally:
        assert d.stop(signal.SIGTERM) == 0, d.output()
    assert "leaked" not in d.output(), d.output()[-3000:]


def test_a_restarted_daemon_keeps_its_statistics_in_the_stats_file(tmp_path, capsys):
    """`serve --stats-file`: the races' statistics are saved at shutdown and restored at the
    next start (the same counts in `stats`, what the policy decides from), the daemon saying
    so; a file of another scenario stops `serve` with one line and exit code 2."""
    path = tmp_path / "stats.json"
    args = ("--scenario", "planar-2link-spheres", "--workers", "1", "--stats-file", str(path))
    d = start_daemon(*args)
    try:
        with d.client() as c:
            c.wait_alive(10)
            sc = c.scene()
            for _ in range(3):
                assert c.plan(sc["start"], sc["goal"], deadline_ms=5000)["status"] == "solved"
            time.sleep(0.3)  # the last race is recorded once its reply is out
            learned = c.stats()["arms"]["contexts"]["planar-2link-spheres"]
    finally:
        assert d.stop(signal.SIGINT) == 0, d.output()
    assert "statistics: none yet; kept from now on in" in d.output()
    assert sum(a["events"] + a["censored"] for a in learned.values()) >= 3
    d = start_daemon(*args)
    try:
        with d.client() as c:
            c.wait_alive(10)
            restored = c.stats()["arms"]["contexts"]["planar-2link-spheres"]
    finally:
        assert d.stop(signal.SIGTERM) == 0, d.output()
    assert "samples restored from" in d.output()
    counts = {arm: (a["events"], a["censored"]) for arm, a in restored.items()}
    assert counts == {arm: (a["events"], a["censored"]) for arm, a in learned.items()}
    listen = ["--listen", f"tcp/127.0.0.1:{free_port()}"]
    assert main(["serve", *listen, "--scenario", "dfl-door-narrow", "--stats-file", str(path)]) == 2
    err = capsys.readouterr().err
    assert "statistics of scenario 'planar-2link-spheres', not 'dfl-door-narrow'" in err
    assert err.count("\n") == 1
