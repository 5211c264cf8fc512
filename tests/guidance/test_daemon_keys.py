"""`<ns>/observations` and `<ns>/guidance` on the real daemon over Zenoh (a separate process on a
free loopback port): the README's examples of both keys, tracks reaching the scene and
leaving it, a track across the published path that forces a replan, guidance that never
answers with a path that collides with the scene as it is, and refused payloads."""

from __future__ import annotations

import itertools
import json
import re
import signal
import time
from pathlib import Path

import msgspec
import numpy as np
import pytest

from metaplanner.service import messages as m
from tests.support.daemon import Daemon, start_daemon
from tests.support.waits import until

README = Path(__file__).resolve().parents[2] / "README.md"
_EXAMPLE = re.compile(
    r"<!-- dynamic example: (query|put|reply) (\w+) -->\s*```json\n(.*?)```", re.S
)
START, GOAL = [0.0, 0.0], [2.8, 0.3]


@pytest.fixture(scope="module")
def daemon():
    d = start_daemon("--track-expire-s", "0.6")
    try:
        yield d
    finally:
        assert d.stop(signal.SIGTERM) == 0, d.output()


@pytest.fixture(scope="module")
def client(daemon: Daemon):
    with daemon.client() as c:
        c.wait_alive(10)
        yield c


def _until(pred, timeout: float = 10.0):
    got = until(pred, timeout, step=0.02)
    assert got, "condition not met in time"
    return got


def _examples() -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for kind, key, text in _EXAMPLE.findall(README.read_text()):
        out.setdefault(f"{kind} {key}", []).append(json.loads(text))
    return out


def test_the_documented_examples_and_tracks_that_start_and_expire(client):
    ex = _examples()
    reply_ok, reply_none = ex["reply guidance"]
    query = ex["query guidance"][0]
    first = msgspec.convert(client.guidance(query["q"]), m.GuidanceReplyMsg)
    assert msgspec.to_builtins(first) == reply_none  # no path yet: zero force, nulls
    with client.paths() as paths:
        client.trigger(START, GOAL, id="door-1", deadline_ms=20_000)
        published = paths.get(timeout=40)
    msgspec.convert(published, m.PathMsg)
    assert published["trigger_id"] == "door-1" and len(published["force"]) == 2
    assert 0 < np.linalg.norm(published["force"]) <= 2.0 + 1e-9
    got = client.guidance(query["q"])
    msgspec.convert(got, m.GuidanceReplyMsg)
    assert got["status"] == "ok" and set(got) == set(reply_ok)
    assert got["path_scene_version"] == published["scene_version"]
    assert 0 < np.linalg.norm(got["force"]) <= 2.0 + 1e-9 and got["distance_to_path"] >= 0
    # the observations example: both tracks enter the scene, inflated, then expire
    client.send("observations", json.dumps(ex["put observations"][0]).encode())
    st = _until(lambda: (s := client.stats()) and len(s["tracks"]["tracks"]) == 2 and s)
    tracks = {t["id"]: t for t in st["tracks"]["tracks"]}
    assert tracks["person"]["kind"] == "capsule" and tracks["person"]["margin_m"] > 0
    scene = {o["id"]: o for o in client.scene()["obstacles"]}
    assert scene["person"]["shape"]["radius"] > 0.25 and scene["ball"]["shape"]["radius"] > 0.1
    assert client.stats()["counters"]["keys"]["observations (put)"]["applied"] == 1
    _until(lambda: not client.stats()["tracks"]["tracks"], timeout=5)  # expire_s = 0.6
    assert not {"person", "ball"} & {o["id"] for o in client.scene()["obstacles"]}
    assert client.stats()["tracks"]["counters"]["expired"] == 2


#: The observed ball; the daemon places it inflated by its track's margin: 3 sigma of the
#: position predicted a horizon (0.25 s) ahead plus the time since the latest observation, so
#: 0.07-0.1 m right after an observation and up to about 0.25 m when a refresh places it 0.2 s
#: later on a loaded machine (tracking.py). The place is chosen so that the smallest of those
#: balls hits the path and the largest leaves a way around it.
BALL_RADIUS = 0.05
_HIT_RADIUS, _ROOM_RADIUS = BALL_RADIUS + 0.07, BALL_RADIUS + 0.3


def _connected(world) -> bool:
    """Whether START and GOAL lie in one free area of the C-space grid: a cheap screen, so the
    real planner is only asked about places that leave a way around the ball (a hopeless place
    cost it its whole budget, and on a loaded machine the places ran out)."""
    from metaplanner.planning.cspace import component_of, cspace_grid, free_components

    grid, extent = cspace_grid(world, 90)
    labels, _ = free_components(grid)
    a, b = (component_of(labels, np.asarray(q), extent) for q in (START, GOAL))
    return a != 0 and a == b


def _ball_across(planar, path: np.ndarray) -> list[float]:
    """A place for the observed ball that the path runs into (at its smallest inflation) while
    the start and the goal stay free and a path around it exists (the real planner finds one)
    at its largest."""
    from metaplanner import app
    from metaplanner.model.geometry import Pose, Shape
    from metaplanner.model.scene import Mutation, MutationOp
    from metaplanner.planning.solving import solve

    def world_with(x: float, y: float, radius: float):
        scene = planar.scene()
        ball = Mutation(MutationOp.UPSERT, "b", Shape("sphere", radius=radius), Pose((x, y, 0.0)))
        scene.apply(ball)
        return app.world_for(planar, scene)

    for x, y in itertools.product(np.arange(-1.75, 1.8, 0.125), repeat=2):
        x, y = float(x), float(y)
        if world_with(x, y, _HIT_RADIUS).check_path_dense(path):
            continue  # the smallest ball misses the path
        w = world_with(x, y, _ROOM_RADIUS)
        if not (w.is_valid(np.asarray(START)) and w.is_valid(np.asarray(GOAL))):
            continue
        if not _connected(w):
            continue
        r = solve(w, app.registry().get("BiRRT-vis"), START, GOAL, seed=0, budget_ms=5000)
        if r.solved:
            return [x, y, 0.0]
    raise AssertionError("no place for a ball across the path")


def test_a_track_across_the_path_forces_a_replan_and_guidance_never_uses_the_stale_path(
    client, planar
):
    with client.paths() as paths:
        client.trigger(START, GOAL, id="door-2", deadline_ms=20_000)
        first = paths.get(timeout=40)
        while first["trigger_id"] != "door-2":
            first = paths.get(timeout=40)
        path = np.asarray(first["path"])
        tip = _ball_across(planar, path)
        obs = {
            "id": "intruder",
            "position": tip,
            "sigma": 0.01,
            "stamp": 1.0,
            "shape": {"kind": "sphere", "radius": BALL_RADIUS},
        }
        stamp = 1.0
        replan = None
        ball_seen = False
        q = path[len(path) // 2].tolist()
        end = time.monotonic() + 30
        while replan is None and time.monotonic() < end:  # keep it observed while we wait
            client.observe([{**obs, "stamp": stamp}])
            stamp += 0.05
            g = client.guidance(q)
            assert g["status"] in ("ok", "no_path"), g
            if ball_seen and g["status"] == "ok":  # never the force of the colliding path
                assert g["path_scene_version"] > first["scene_version"], g
            ball_seen = ball_seen or "intruder" in {o["id"] for o in client.scene()["obstacles"]}
            for p in paths.drain():
                if p["reason"] == "scene_change" and p["trigger_id"] == "door-2":
                    replan = p
            time.sleep(0.03)
    assert replan is not None, (client.stats()["triggers"]["last"], tip)
    assert replan["scene_version"] > first["scene_version"]
    # guidance now follows the replanned path (re-checked against the scene as it is then)
    g = _until(lambda: (g := client.guidance(q))["status"] == "ok" and g)
    assert g["path_scene_version"] >= replan["scene_version"], g
    st = client.stats()
    assert st["triggers"]["replans"] >= 1 and st["guidance"]["replies"]["ok"] >= 1


@pytest.mark.parametrize(
    ("payload", "error"),
    [
        ({"observations": []}, "observations: expected `array` of length >= 1"),
        (
            {"observations": [{"id": "z", "position": [0, 0, 1e9], "sigma": 0.1, "stamp": 0}]},
            "observations[0].position[2]: expected `float` <= 10000.0",
        ),
        (
            {"observations": [{"id": "z", "position": [0, 0, 0], "sigma": 0.1, "stamp": 0}]},
            "observations[0].shape: required for a new id",
        ),
        (
            {
                "observations": [
                    {
                        "id": "s1",
                        "position": [0, 0, 0],
                        "sigma": 0.1,
                        "stamp": 0,
                        "shape": {"kind": "sphere", "radius": 0.1},
                    }
                ]
            },
            "names an obstacle of the scene that is not tracked",
        ),
        (
            {
                "observations": [
                    {
                        "id": "z",
                        "position": [0, 0, 0],
                        "sigma": 0.1,
                        "stamp": 0,
                        "shape": {"kind": "sphere", "radius": 500.0},  # within the schema's 1 km
                    }
                ]
            },
            "extents must be at most 100 m",
        ),
    ],
)
def test_bad_observations_are_counted_and_named(client, payload, error):
    before = client.stats()["counters"]["keys"]["observations (put)"]["invalid"]
    client.send("observations", json.dumps(payload).encode())
    st = _until(
        lambda: (
            (s := client.stats())["counters"]["keys"]["observations (put)"]["invalid"] > before
            and s
        )
    )
    assert any(e["key"] == "observations" and error in e["error"] for e in st["recent_errors"]), st[
        "recent_errors"
    ]


def test_bad_guidance_queries_are_invalid_requests(client):
    for q, error in (([0.0], "q: expected 2 values"), ([9.0, 0.0], "q[0]: joint 'shoulder'")):
        r = client.guidance(q)
        assert r["status"] == "invalid_request" and error in r["error"] and r["force"] == [0.0, 0.0]
    r = client.request("guidance", b'{"q": [0, NaN]}')
    assert r["status"] == "invalid_request" and "q[1]: must be finite" in r["error"]
