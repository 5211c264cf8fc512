"""`metaplanner bench-daemon` through the CLI, at small sizes: three real daemons on loopback,
and the figures it prints (round trips beside a query that does not race, the daemon's own race
stages, throughput with the cores shared under load and one race at a time, triggers). Figures are checked for shape and counts, never for speed."""

from __future__ import annotations

import json
import subprocess
import sys


def test_bench_daemon_prints_the_race_stages_beside_the_round_trips():
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "metaplanner.cli",
            "bench-daemon",
            "--queries",
            "6",
            "--clients",
            "2",
            "--seconds",
            "1",
            "--rate-hz",
            "4",
            "--memory-queries",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout)
    rt = r["round_trip_trivial_ms"]
    assert rt["queries"] == 6 and rt["solved"] == 6 and rt["p50"] <= rt["p99"]
    assert r["round_trip_scene_ms"]["queries"] == 6
    stages = r["race_trivial_ms"]
    for stage in ("waited", "dispatch", "wire", "reply", "overhead", "queued"):
        assert stages[stage]["n"] == 6, (stage, stages)
        assert stages[stage]["p50"] is not None
    assert set(stages["cancel"]) == {"n", "p50", "p95", "p99"}
    assert set(stages["decisions"]) == {"drawn_ahead", "reused", "inline", "last", "ahead_ms"}
    tp = r["throughput_scara_door"]
    assert tp["clients"] == 2 and tp["queries"] >= 1 and tp["qps"] > 0
    assert r["race_scara_door_ms"]["dispatch"]["n"] >= tp["queries"]
    assert tp["round_trip_ms"]["p50"] <= tp["round_trip_ms"]["p95"]
    one = r["throughput_scara_door_one_race_at_a_time"]
    assert (
        one["clients"] == 2
        and one["queries"] >= 1
        and set(one["round_trip_ms"])
        == {
            "p50",
            "p95",
            "p99",
        }
    )
    for key in ("triggers_trivial", "triggers_scara_door"):
        t = r[key]
        assert t["sent"] == 20 and t["published"] + (t["dropped"] or 0) <= t["sent"]
    assert "memory" not in r
