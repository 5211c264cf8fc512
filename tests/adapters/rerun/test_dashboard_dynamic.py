"""The dashboard of a real supervisor and service, read back from its .rrd: a PRM retune with
its reason, a worker killed and respawned, recorded statistics with censored samples marked,
tracked obstacles with their uncertainty, a C-space image redrawn after the scene changed,
the trigger latency and the guidance force."""

from __future__ import annotations

import json
import time
from collections import defaultdict

import numpy as np
import rerun as rr
from rerun.chunk import RrdReader

from metaplanner import app
from metaplanner.adapters.rerun import paths as P
from metaplanner.adapters.rerun.dashboard import Dashboard
from metaplanner.guidance.tracking import TrackingConfig
from metaplanner.model.scene import Mutation, MutationOp
from metaplanner.race.supervisor import PlanRequest, SupervisorConfig
from tests.support.scenes import trap_mutations
from tests.support.waits import until as _until


def _read(rrd):
    rows: dict[str, int] = defaultdict(int)
    static: dict[str, list] = defaultdict(list)
    batches: dict[str, list] = defaultdict(list)
    for c in RrdReader(rrd).stream().to_chunks():
        (static if c.is_static else batches)[c.entity_path].append(c.to_record_batch())
        if not c.is_static:
            rows[c.entity_path] += c.num_rows
    return rows, batches, static


def _texts(batches, path: str) -> list[str]:
    return [v[0] for b in batches["/" + path] for v in b.column("TextLog:text").to_pylist()]


def test_a_real_run_read_back(tmp_path, planar):
    rrd = tmp_path / "dynamic.rrd"
    cfg = SupervisorConfig(
        "planar-2link-spheres",
        workers=2,
        policy="rrt+prm:RRT-cla",
        roadmap_arm="PRM-cla-5",
        # a sparse map that misses queries the RRT arm solves: the tuner retunes soon
        roadmap_params=(("initial_states", 8), ("max_samp_numb", 8), ("max_conn_numb", 2)),
        max_roadmap_vertices=8,
        keep_paths=False,  # a kept path would join the map where it missed: no retune
        seed=3,
        reachability=False,  # the trapped goal's races must reach the roadmap's queries
    )
    sup = app.supervisor(cfg)
    dash = Dashboard.for_supervisor(
        sup, save_path=rrd, world=app.world_for(planar), cspace_resolution=32, cspace_interval_s=0.0
    )
    service = app.daemon_service(sup, tracking=TrackingConfig(expire_s=0.5))
    service.observe(dash)
    published = []
    service.publish = lambda data: published.append(json.loads(data))
    rng = np.random.default_rng(0)
    world = app.world_for(planar)
    try:
        sup.start(wait_ready=120)
        # the goal trapped for a while: the RRT cannot reach it and the roadmap's queries
        # fail, which tells the tuner nothing (no path was found: maybe there is none)
        trap = trap_mutations(planar, (planar.goal,))
        sup.update_scene(trap).result(30)
        for n in range(3):
            a = rng.uniform(planar.robot.lower, planar.robot.upper)
            if world.is_valid(a):
                sup.plan(PlanRequest(tuple(a), tuple(planar.goal), 800, id=f"q{n}")).result(60)
        assert not sup.tuner.history
        sup.update_scene([Mutation(MutationOp.REMOVE, m.id) for m in trap]).result(30)
        # the map repaired for the freed scene first: until then its misses tell the tuner
        # nothing (the part the trap touched awaits its re-check)
        assert _until(
            lambda: (rm := sup.snapshot()["roadmap"]).get("ready") and not rm.get("repairing"),
            60.0,
        )
        n = 3
        while not sup.tuner.history and n < 120:  # queries the map misses and the RRT solves
            a, b = rng.uniform(planar.robot.lower, planar.robot.upper, (2, 2))
            if world.is_valid(a) and world.is_valid(b):
                sup.plan(PlanRequest(tuple(a), tuple(b), 1500, id=f"q{n}")).result(60)
                n += 1
        assert sup.tuner.history, "no retune"
        cancelled = []
        sup.observe(
            lambda e: cancelled.extend(
                o for o in e.get("outcomes", ()) if o["status"] in ("cancelled", "timeout")
            )
        )
        for k in range(8):  # two arms race: the loser is cancelled (a censored sample)
            req = PlanRequest(
                (0.0, 0.0), (2.8, 0.3), 10_000, id=f"r{k}", policy="fixed:RRT-cla,RRT-vis"
            )
            sup.plan(req).result(60)
            n += 1
            if _until(lambda: cancelled, timeout=2):
                break
        assert cancelled
        pid = sup.worker_pids()[1]
        sup.kill_worker(1)
        assert _until(lambda: sup.worker_pids()[1] not in (None, pid), 60.0)
        assert _until(lambda: all(w["ready"] for w in sup.snapshot()["workers"]), 60.0)
        service.handle_trigger(
            json.dumps(
                {"start": [0.0, 0.0], "goal": [2.8, 0.3], "id": "t", "deadline_ms": 20000}
            ).encode()
        )
        assert _until(lambda: published, 60.0)
        for k in range(5):  # a tracked ball far from the arm, seen five times
            obs = {
                "id": "ball",
                "position": [3.0, 3.0 + 0.05 * k, 0.0],
                "sigma": 0.02,
                "stamp": 0.1 * k,
            }
            if k == 0:
                obs["shape"] = {"kind": "sphere", "radius": 0.1}
            service.handle_observations(json.dumps({"observations": [obs]}).encode())
            time.sleep(0.1)
        replies = []
        service.handle_guidance(b'{"q": [0.1, 0.5]}', lambda d: replies.append(json.loads(d)))
        assert _until(lambda: replies, 60.0) and replies[0]["status"] == "ok"
        assert _until(lambda: "ball" not in sup.scene, timeout=10)  # the track expired
    finally:
        service.close()
        dash.close()
    assert dash.errors == 0 and dash.dropped == 0
    rows, batches, static = _read(rrd)
    retunes = _texts(batches, P.EVENT_RETUNES)
    assert retunes and "densify (" in retunes[0] and "reason: " in retunes[0]
    workers = _texts(batches, P.EVENT_WORKERS)
    assert any("worker 1 died" in t for t in workers), workers
    assert any("worker 1 respawned" in t for t in workers), workers
    assert rows["/" + P.WORKER_RESPAWNS] == 1
    recorded = _texts(batches, P.EVENT_RECORDED)
    # races whose jobs left no sample (never ran, rejected by a scene change) are not recorded
    assert recorded and any("(censored)" in t for t in recorded), recorded
    censored = [p for p in static if p.endswith("/censored")]
    cross = int(rr.components.MarkerShape.Cross.value)
    assert censored and all(  # marked: drawn as crosses
        b.column("SeriesPoints:markers").to_pylist() == [[cross]]
        for p in censored
        for b in static[p]
    )
    # the scene changed (the track came and went): the C-space image was drawn again
    scene_lines = _texts(batches, P.EVENT_SCENE)
    redraws = [t for t in scene_lines if t.startswith("C-space redrawn for scene v")]
    assert redraws[0].startswith("C-space redrawn for scene v0") and len(redraws) >= 3
    assert rows["/" + P.CSPACE_FREE] == len(redraws)
    assert any(int(t.split("scene v")[1].split(":")[0]) >= 1 for t in redraws)
    # the track: estimate, 3-sigma ellipsoid and velocity; its inflated obstacle; expiry
    track = "/" + P.track_path("ball")
    assert rows[track + "/estimate"] >= 1 and rows[track + "/sigma3"] >= 1
    assert rows[track + "/velocity"] >= 1 and rows["/" + P.obstacle_path("ball") + "/sphere"] >= 1
    assert any("expired ball" in t for t in _texts(batches, P.EVENT_TRACKS))
    # latency and force of the published path, and of the guidance query
    assert rows["/" + P.LATENCY_TRIGGER_MS] == len(published) >= 1
    assert rows["/" + P.GUIDANCE_NORM] >= 2
    assert rows["/" + P.guidance_force_path("shoulder")] == rows["/" + P.GUIDANCE_NORM]
