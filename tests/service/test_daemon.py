"""The daemon's API: the service logic without a transport (a fake supervisor), then the real
daemon as a separate process on a free loopback port (tests/support/daemon.py) with real
Zenoh clients: every status, malformed payloads, two clients at once, scene updates,
triggers and the republish after a scene change, the documented examples of the README's API section,
liveliness, and a clean shutdown that answers every open request."""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import threading
import time
from concurrent.futures import Future
from pathlib import Path

import msgspec
import numpy as np
import pytest

from metaplanner import app
from metaplanner.client import PlannerClient, SceneUpdateRejected
from metaplanner.model.scene import Mutation, MutationOp, Scene
from metaplanner.model.schema import ObstacleSpec, obstacle_from_spec
from metaplanner.planning.results import Status
from metaplanner.race.supervisor import PlanReply, PlanRequest, SupervisorConfig
from metaplanner.service import messages as m
from metaplanner.service.handlers import Service
from tests.support.collisions import independent_collisions
from tests.support.daemon import Daemon, start_daemon
from tests.support.scenes import trapped_scene
from tests.support.waits import until as _until

DOCS = Path(__file__).resolve().parents[2] / "README.md"  # the API section
START, GOAL = [0.0, 0.0], [2.8, 0.3]
IN_COLLISION = [0.812, 0.0]  # the elbow link through sphere s1


# -- the service without a transport -----------------------------------------------------------
class FakeSupervisor:
    """What Service uses of the supervisor. Plans resolve at once with `status` (a straight
    path from start to goal), or are held until release() when hold is set."""

    def __init__(self, scenario, hold: bool = False, status: Status = Status.SOLVED) -> None:
        self.scenario = scenario
        self.scene = scenario.scene()
        self.world = app.world_for(scenario, self.scene)
        self.hold, self.status = hold, status
        self.config = SupervisorConfig(scenario.name)  # the portfolio a policy is checked on
        self.requests: list[PlanRequest] = []
        self.held: list[tuple[PlanRequest, Future]] = []
        self.closed = False

    def plan(self, req: PlanRequest) -> Future:
        self.requests.append(req)
        fut: Future = Future()
        if self.hold:
            self.held.append((req, fut))
        else:
            fut.set_result(self._reply(req, self.status))
        return fut

    def _reply(self, req: PlanRequest, status: Status) -> PlanReply:
        path = [list(req.start), list(req.goal)] if status == Status.SOLVED else []
        return PlanReply(
            status,
            path,
            "fake" if path else None,
            1.0,
            self.scene.version,
            req.id,
            None if path else "no path",
        )

    def release(self, status: Status = Status.SOLVED) -> None:
        req, fut = self.held.pop(0)
        fut.set_result(self._reply(req, status))

    def update_scene(self, muts) -> Future:
        fut: Future = Future()
        try:
            fut.set_result(self.scene.apply(muts))
        except Exception as e:
            fut.set_exception(e)
        return fut

    def call(self, fn) -> Future:
        fut: Future = Future()
        fut.set_result(fn())
        return fut

    def snapshot(self) -> dict:
        return {
            "stats": {},
            "roadmap": {},
            "prm_params": {},
            "prm_tuning": [],
            "counters": {},
            "workers": [],
            "policy": "fake",
            "scene_version": self.scene.version,
        }

    def close(self) -> None:
        self.closed = True


class Replies:
    """A send() that records every reply; exactly-once is checked by counting."""

    def __init__(self) -> None:
        self.got: list[dict] = []

    def __call__(self, data: bytes) -> None:
        self.got.append(json.loads(data))

    @property
    def one(self) -> dict:
        assert len(self.got) == 1, self.got
        return self.got[0]


def _service(planar, **kw) -> tuple[Service, FakeSupervisor, list[dict]]:
    sup = FakeSupervisor(planar, **kw)
    published: list[dict] = []
    svc = Service(sup, publish=lambda data: published.append(json.loads(data)))  # type: ignore[arg-type]
    return svc, sup, published


def _trigger(svc: Service, tid: str, goal=(0.3, 0.0)) -> None:
    svc.handle_trigger(
        json.dumps({"api": 1, "start": [0.0, 0.0], "goal": list(goal), "id": tid}).encode()
    )


def test_service_latest_trigger_wins_and_dropped_triggers_are_counted(planar):
    svc, sup, published = _service(planar, hold=True)
    for tid in ("t1", "t2", "t3", "t4"):
        _trigger(svc, tid)
    assert [r.id for r in sup.requests] == [
        "trigger:t1"
    ]  # one at a time; t4 waits, t2 and t3 dropped
    sup.release()
    assert [r.id for r in sup.requests] == ["trigger:t1", "trigger:t4"]
    sup.release()
    assert [p["trigger_id"] for p in published] == ["t1", "t4"]
    assert all(p["reason"] == "trigger" and p["api"] == 1 for p in published)
    assert svc.counters()["dropped_triggers"] == 2
    for p in published:
        msgspec.convert(p, m.PathMsg)


def test_service_replans_after_a_scene_change_only_when_the_latest_path_collides(planar):
    svc, _sup, published = _service(planar)
    _trigger(svc, "door", goal=(0.3, 0.0))  # the fake's straight path is free in this scene
    assert len(published) == 1
    far = {
        "op": "upsert",
        "id": "far",
        "shape": {"kind": "sphere", "radius": 0.1},
        "pose": {"position": [9.0, 9.0, 0.0]},
    }
    svc.handle_scene_update(json.dumps(far).encode())
    assert len(published) == 1 and svc.triggers.stats()["rechecked_valid"] == 1
    # a sphere on the elbow's tip at q = (0.15, 0): the published path passes through it
    on_path = {
        "op": "upsert",
        "id": "on",
        "shape": {"kind": "sphere", "radius": 0.1},
        "pose": {"position": [1.78, 0.27, 0.0]},
    }
    svc.handle_scene_update(json.dumps(on_path).encode())
    assert [p["reason"] for p in published] == ["trigger", "scene_change"]
    assert published[1]["trigger_id"] == "door" and published[1]["scene_version"] == 2
    assert svc.triggers.stats()["replans"] == 1


def test_service_every_request_gets_exactly_one_reply_also_on_failure_and_shutdown(planar):
    svc, sup, _ = _service(planar, status=Status.INFEASIBLE)
    r = Replies()
    svc.handle_plan(json.dumps({"start": START, "goal": GOAL, "id": "inf"}).encode(), r)
    assert r.one["status"] == "infeasible" and r.one["id"] == "inf"

    def boom(req):
        raise RuntimeError("supervisor exploded")

    sup.plan = boom  # type: ignore[method-assign]
    r = Replies()
    svc.handle_plan(json.dumps({"start": START, "goal": GOAL, "id": "b"}).encode(), r)
    assert (
        r.one["status"] == "internal_error" and "exploded" in r.one["error"] and r.one["id"] == "b"
    )

    svc, sup, _ = _service(planar, hold=True)
    held = Replies()
    svc.handle_plan(json.dumps({"start": START, "goal": GOAL}).encode(), held)
    assert held.got == []
    svc.close()
    assert (
        held.one["status"] == "internal_error" and "shut down" in held.one["error"] and sup.closed
    )
    sup.release()  # a late result after shutdown is not a second reply
    assert len(held.got) == 1
    late = Replies()
    svc.handle_plan(json.dumps({"start": START, "goal": GOAL}).encode(), late)
    assert late.one["status"] == "internal_error" and "shutting down" in late.one["error"]
    c = svc.counters()
    assert c["queries"] == c["replies"] == 2


@pytest.mark.parametrize(
    ("payload", "status", "error"),
    [
        (b"", "invalid_request", "payload: empty"),
        (b"{not json", "invalid_request", "payload: not valid JSON"),
        (b"[0, 0]", "invalid_request", "payload: expected `object`"),
        (
            b'{"start": [0, 0], "goal": [2.8, 0.3], "speed": 1}',
            "invalid_request",
            "unknown field `speed`; valid fields: start, goal",
        ),
        (b'{"start": [0, NaN], "goal": [2.8, 0.3]}', "invalid_request", "start[1]: must be finite"),
        (
            b'{"start": [0, 0], "goal": [Infinity, 0.3]}',
            "invalid_request",
            "goal[0]: must be finite",
        ),
        (
            b'{"start": [0, 0], "goal": [1e999, 0.3]}',
            "invalid_request",
            "goal[0]: number out of range",
        ),
        (
            b'{"start": [0, 0, 0], "goal": [2.8, 0.3]}',
            "invalid_request",
            "start: expected 2 values",
        ),
        (
            b'{"start": [0, "a"], "goal": [2.8, 0.3]}',
            "invalid_request",
            "start[1]: expected `float`, got `str`",
        ),
        (b'{"start": [0, 0]}', "invalid_request", "missing required field `goal`"),
        (
            b'{"start": [0, 0], "goal": [2.8, 0.3], "deadline_ms": 0}',
            "invalid_request",
            "deadline_ms: expected `float` > 0.0",
        ),
        (b'{"start": [0, 0], "goal": [2.8, 0.3], "api": 2}', "invalid_request", "api: must be 1"),
        (
            b'{"start": [0, 0], "goal": [4.0, 0.3]}',
            "out_of_bounds",
            "goal[0]: joint 'shoulder' = 4 outside",
        ),
        (
            b'{"start": [0, 0], "goal": [2.8, 0.3], "pad": "' + b"x" * (1 << 20) + b'"}',
            "invalid_request",
            "exceeds the limit of 1048576 bytes",
        ),
    ],
)
def test_service_rejects_malformed_plan_requests_naming_the_field(planar, payload, status, error):
    svc, sup, _ = _service(planar)
    r = Replies()
    svc.handle_plan(payload, r)
    assert r.one["status"] == status and error in r.one["error"], r.one
    assert sup.requests == []


@pytest.mark.parametrize(
    ("payload", "error"),
    [
        ({"op": "grow", "id": "a"}, "op: invalid enum value 'grow'"),
        ({"op": "upsert", "id": "a", "pose": {}}, "shape: required for op 'upsert'"),
        ({"op": "remove", "id": "s1", "pose": {}}, "pose: not allowed for op 'remove'"),
        (
            {"op": "upsert", "id": "a", "shape": {"kind": "sphere", "radius": -1}, "pose": {}},
            "shape.radius: expected `float` >= 1e-06",
        ),
        (
            {"op": "upsert", "id": "a", "shape": {"kind": "cone"}, "pose": {}},
            "shape.kind: invalid value 'cone'",
        ),
        (
            {"op": "move", "id": "s1", "pose": {"position": [1, 2]}},
            "pose.position: expected `array` of length 3",
        ),
        (
            {"op": "move", "id": "s1", "pose": {"quaternion": [0, 0, 0, 0]}},
            "pose.quaternion: must not be zero",
        ),
        (
            [{"op": "clear"}, {"op": "move", "id": "s1", "pose": {"place": 1}}],
            "[1].pose: object contains unknown field `place`; valid fields: position, quaternion",
        ),
        ({"op": "move", "id": "nope", "pose": {}}, "id: move: no obstacle with id 'nope'"),
        ([], "payload: an empty list"),
    ],
)
def test_service_rejects_bad_scene_updates_atomically(planar, payload, error):
    svc, sup, _ = _service(planar)
    r = Replies()
    svc.handle_scene_update(json.dumps(payload).encode(), r)
    assert r.one["status"] == "invalid_request" and error in r.one["error"], r.one
    assert sup.scene.version == 0 and len(sup.scene) == 3


# -- the real daemon ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def daemon():
    d = start_daemon()
    try:
        yield d
    finally:
        rc = d.stop(signal.SIGTERM)
        assert rc == 0, d.output()


@pytest.fixture(scope="module")
def client(daemon: Daemon):
    with daemon.client() as c:
        c.wait_alive(10)
        yield c


def _valid(robot, reply_or_scene: dict, path) -> bool:
    scene = _scene_of(reply_or_scene)
    return independent_collisions(robot, scene, np.asarray(path, dtype=float)) == []


def test_serve_prints_where_it_listens_and_what_it_serves(daemon: Daemon):
    # the token is declared just before the lines are printed: wait for the pump to see them
    end = time.monotonic() + 20.0
    want = (daemon.endpoint, "'planar-2link-spheres'", f"{daemon.namespace}/alive")
    while not all(w in "".join(daemon.out) for w in want) and time.monotonic() < end:
        time.sleep(0.05)
    out = "".join(daemon.out)
    assert all(w in out for w in want), out


def test_plan_is_solved_with_a_valid_path_and_a_reply_that_follows_the_schema(
    client: PlannerClient, planar
):
    r = client.plan(START, GOAL, deadline_ms=2000, id="first")
    reply = msgspec.convert(r, m.PlanReplyMsg)  # strict: no unknown or missing fields
    assert reply.status == "solved" and reply.id == "first" and reply.api == 1 and reply.planner
    assert np.allclose(reply.path[0], START) and np.allclose(reply.path[-1], GOAL)
    assert _valid(planar.robot, client.scene(), reply.path)


def test_every_status_over_the_wire_and_the_daemon_keeps_serving(client: PlannerClient, planar):
    cases = [
        ({"start": START, "goal": [4.0, 0.3]}, "out_of_bounds", "goal[0]"),
        ({"start": IN_COLLISION, "goal": GOAL}, "start_in_collision", "start"),
        ({"start": START, "goal": IN_COLLISION}, "goal_in_collision", "goal"),
        ({"start": [0.0], "goal": GOAL}, "invalid_request", "start: expected 2 values"),
        ({"start": START, "goal": GOAL, "policy": "no-such-policy"}, "invalid_request", "policy"),
        (
            b'{"start": [0, NaN], "goal": [2.8, 0.3], "id": "nan"}',
            "invalid_request",
            "start[1]: must be finite",
        ),
        (b"\xff\xfe not json", "invalid_request", "not valid JSON"),
        (
            b'{"start": [0, 0], "goal": [2.8, 0.3], "colour": "red"}',
            "invalid_request",
            "unknown field `colour`",
        ),
        (
            b'{"start": [0, 0], "goal": [2.8, 0.3], "pad": "' + b"y" * (1 << 20) + b'"}',
            "invalid_request",
            "1 MiB",
        ),
    ]
    for payload, status, error in cases:
        r = client.request("plan", payload)
        assert r["status"] == status and error in r.get("error", ""), (payload[:80], r)
        assert r["path"] == [] and r["api"] == 1
        msgspec.convert(r, m.PlanReplyMsg)
    assert (
        client.request("plan", b'{"start": [0, NaN], "goal": [1, 1], "id": "nan"}')["id"] == "nan"
    )
    # a scene with no path (both ends boxed in by small spheres): a deadline shorter than
    # the wait before the grid (REACH_AFTER_MS) passes; a longer one gets the grid's answer
    trap = trapped_scene(planar)
    extra = [m.obstacle_to_msg(o) for o in trap.obstacles() if o.id.startswith("trap")]
    client.update_scene([{"op": "upsert", **o} for o in extra])
    try:
        r = client.plan(planar.start, planar.goal, deadline_ms=30, id="trapped")
        assert r["status"] == "timeout" and r["id"] == "trapped" and "30 ms" in r["error"], r
        r = client.plan(planar.start, planar.goal, deadline_ms=20_000, id="unreachable")
        assert r["status"] == "infeasible" and r["id"] == "unreachable", r
        assert "no path at resolution" in r["error"] and r["path"] == []
        msgspec.convert(r, m.PlanReplyMsg)
        reach = client.stats()["supervisor"]["reachability"]
        assert reach["infeasible_answers"] >= 1 and reach["grids_computed"] >= 1
    finally:
        client.update_scene([{"op": "remove", "id": o["id"]} for o in extra])
    assert client.plan(START, GOAL, deadline_ms=10_000)["status"] == "solved"
    # internal_error is exercised at shutdown (test_liveliness_and_a_clean_shutdown...)


def test_two_clients_at_once_each_get_their_own_replies(daemon: Daemon, planar):
    goals = ([2.8, 0.3], [-2.0, 0.5])
    results: dict[int, list[dict]] = {0: [], 1: []}
    errors: list[BaseException] = []

    def run(k: int) -> None:
        try:
            with daemon.client() as c:
                for i in range(6):
                    results[k].append(c.plan(START, goals[k], deadline_ms=10_000, id=f"c{k}-{i}"))
        except BaseException as e:
            errors.append(e)

    threads = [threading.Thread(target=run, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors
    for k in (0, 1):
        assert [r["id"] for r in results[k]] == [f"c{k}-{i}" for i in range(6)]
        assert all(
            r["status"] == "solved" and np.allclose(r["path"][-1], goals[k]) for r in results[k]
        )


def test_scene_query_and_updates_bump_the_version_and_bad_ones_change_nothing(
    client: PlannerClient, planar
):
    sc = msgspec.convert(client.scene(), m.SceneReplyMsg)
    assert sc.robot.joint_names == ["shoulder", "elbow"] and sc.robot.dof == 2
    assert sc.start == list(planar.start) and sc.goal == list(planar.goal)
    assert sorted(o.id for o in sc.obstacles) == ["s1", "s2", "s3"]
    v0 = sc.scene_version
    box = {
        "op": "upsert",
        "id": "crate",
        "shape": {"kind": "box", "size": [0.2, 0.2, 0.2]},
        "pose": {"position": [2.0, 2.0, 0.0]},
    }
    assert client.update_scene(box) == v0 + 1
    move = {
        "op": "move",
        "id": "crate",
        "pose": {"position": [2.1, 2.0, 0.0], "quaternion": [0.0, 0.0, 0.0, 1.0]},
    }
    assert client.update_scene([move, {"op": "remove", "id": "crate"}]) == v0 + 3
    with pytest.raises(SceneUpdateRejected, match=r"id: move: no obstacle with id 'ghost'"):
        client.update_scene(
            [box, {"op": "move", "id": "ghost", "pose": {}}]
        )  # atomic: the box is not added
    with pytest.raises(SceneUpdateRejected, match=r"shape.radius"):
        client.update_scene(
            {"op": "upsert", "id": "x", "shape": {"kind": "sphere", "radius": 0}, "pose": {}}
        )
    # puts: a malformed one is counted and listed in stats, a good one applies
    client.send("scene/update", b"{oops")
    client.send("trigger", b'{"start": [0, 0], "goal": [9, 9], "id": "bad"}')
    client.update_scene(
        {
            "op": "upsert",
            "id": "putbox",
            "shape": {"kind": "sphere", "radius": 0.05},
            "pose": {"position": [3, 3, 0]},
        },
        wait=False,
    )
    # a put and a later query are not ordered with each other: wait until the put shows
    assert _until(lambda: any(o["id"] == "putbox" for o in client.scene()["obstacles"]))
    assert client.update_scene({"op": "remove", "id": "putbox"}) == v0 + 5
    st = client.stats()
    errs = [(e["key"], e["status"]) for e in st["recent_errors"]]
    assert ("scene/update", "invalid_request") in errs and ("trigger", "out_of_bounds") in errs
    assert sorted(o["id"] for o in client.scene()["obstacles"]) == ["s1", "s2", "s3"]


#: The obstacle the trigger test moves onto a published path: small, so that a path is left.
MOVER = {"op": "upsert", "id": "mover", "shape": {"kind": "sphere", "radius": 0.1}}


def _scene_of(reply: dict) -> Scene:
    specs = msgspec.convert(reply["obstacles"], list[ObstacleSpec])
    return Scene([obstacle_from_spec(o) for o in specs])


def _point_on_path_off_the_ends(
    planar, scene_reply: dict, path: np.ndarray
) -> tuple[list[float] | None, dict[str, int]]:
    """Where to move MOVER so that it hits the path but neither end, and an easy path is left
    (local solves by a one-way and a two-way RRT): the elbow's tip at some waypoint; None
    when no waypoint fits (a detour whose every tip blocks the easy way too), with the
    counts of why."""
    from metaplanner.model.geometry import Pose
    from metaplanner.planning.solving import solve

    robot = planar.robot
    states = np.concatenate([np.linspace(a, b, 20) for a, b in itertools.pairwise(path)])
    tips = robot.fk(states)[:, 1, :3, 3]
    order = np.argsort(-np.linalg.norm(tips, axis=1))  # far out first: the elbow can fold past it
    skipped = {"an end collides": 0, "the path stays free": 0, "no easy path left": 0}
    for i in order[:: max(1, len(order) // 40)]:
        scene = _scene_of(scene_reply)
        scene.apply(Mutation(MutationOp.MOVE, MOVER["id"], None, Pose(tuple(tips[i]))))
        if any(
            independent_collisions(robot, scene, np.asarray([q]))
            for q in (planar.start, planar.goal)
        ):
            skipped["an end collides"] += 1
            continue
        if not independent_collisions(robot, scene, path):
            skipped["the path stays free"] += 1
            continue
        world = app.world_for(planar, scene)
        if all(  # an easy problem for the daemon's arms, not a narrow passage
            solve(world, app.registry().get(arm), planar.start, planar.goal, budget_ms=1000).solved
            for arm in ("RRT-vis", "BiRRT-vis")
        ):
            return [float(v) for v in tips[i]], skipped
        skipped["no easy path left"] += 1
    return None, skipped


def test_a_trigger_publishes_a_path_and_moving_an_obstacle_onto_it_publishes_a_new_valid_one(
    client: PlannerClient, planar
):
    client.update_scene({**MOVER, "pose": {"position": [9.0, 9.0, 0.0]}})  # out of reach
    try:
        with client.paths() as paths:
            # the planned path is random: once in a while a detour no obstacle can block
            # without blocking the easy way too (CI saw one); a new trigger plans again
            for attempt in range(4):
                trigger_id = f"door-{attempt + 1}"
                # a long deadline: the replan after the move must not time out on a loaded
                # machine
                client.trigger(planar.start, planar.goal, trigger_id, deadline_ms=10_000)
                first = paths.get(timeout=30)
                msgspec.convert(first, m.PathMsg)
                assert first["trigger_id"] == trigger_id and first["reason"] == "trigger"
                scene_before = client.scene()
                assert _valid(planar.robot, scene_before, first["path"])
                path = np.asarray(first["path"])
                where, skipped = _point_on_path_off_the_ends(planar, scene_before, path)
                if where is not None:
                    break
            assert where is not None, f"no point fits: {skipped}, path {path.tolist()}"
            version = client.update_scene(
                {"op": "move", "id": MOVER["id"], "pose": {"position": where}}
            )
            again = paths.get(timeout=30)
            scene_now = client.scene()
            assert scene_now["scene_version"] == version
            assert again["reason"] == "scene_change" and again["trigger_id"] == trigger_id
            assert again["scene_version"] == version
            assert not _valid(planar.robot, scene_now, first["path"])  # the old path collides now
            assert _valid(planar.robot, scene_now, again["path"])  # the new one does not
            assert np.allclose(again["path"][0], planar.start) and np.allclose(
                again["path"][-1], planar.goal
            )
    finally:
        client.update_scene({"op": "remove", "id": MOVER["id"]})
    assert client.stats()["triggers"]["replans"] >= 1


def test_triggers_at_a_high_rate_latest_wins_and_older_ones_are_dropped(
    client: PlannerClient, planar
):
    before = client.stats()["counters"]["dropped_triggers"]
    with client.paths() as paths:
        n = 40
        for i in range(n):
            client.trigger(planar.start, [2.8, 0.3 - 0.005 * i], f"burst-{i}", deadline_ms=2000)
        seen = []
        while not seen or seen[-1]["trigger_id"] != f"burst-{n - 1}":
            seen.append(paths.get(timeout=20))
    ids = [int(p["trigger_id"].split("-")[1]) for p in seen if p["trigger_id"].startswith("burst-")]
    assert ids == sorted(ids) and len(ids) < n  # in order, and most were superseded
    assert np.allclose(seen[-1]["path"][-1], [2.8, 0.3 - 0.005 * (n - 1)])
    st = client.stats()
    assert st["counters"]["dropped_triggers"] - before >= n - len(ids) - 1
    assert st["triggers"]["pending"] is False


def test_stats_have_arms_allocation_prm_and_counters(client: PlannerClient):
    st = msgspec.convert(client.stats(), m.StatsReplyMsg)
    assert st.scenario == "planar-2link-spheres" and st.policy.startswith("adaptive")
    assert st.arms["contexts"]["planar-2link-spheres"]  # per-arm statistics from the races so far
    assert st.allocation["jobs"] and {"arm", "worker"} <= set(st.allocation["jobs"][0])
    assert "roadmap" in st.prm and "params" in st.prm and len(st.workers) == 2
    outlook = st.prm["outlook"]  # the roadmap's growth outlook, measured by this daemon
    assert outlook["queries_left"] >= 1 and outlook["remaining_ms"] >= 0
    assert {"building", "took_ms"} <= set(outlook)
    assert "change" in st.prm  # the map's worker's acknowledgement of the latest scene update
    assert st.prm["target_vertices"] >= 1  # the tuner's target size for the map
    assert {"before_tuning", "after_tuning", "recent", "paths_learned"} <= set(st.prm["queries"])
    c = st.counters
    assert c["queries"] == c["replies"] + 1  # this stats query is the one in flight
    assert c["errors"] >= 1 and c["invalid_messages"] >= 1 and "dropped_triggers" in c


# -- the documented examples (README.md, API section) -----------------------------------------------------
_EXAMPLE = re.compile(
    r"<!-- example: (query|put|reply|published) ?([\w/]*) -->\s*```json\n(.*?)```", re.S
)


def _examples() -> list[tuple[str, str, str]]:
    return _EXAMPLE.findall(DOCS.read_text())


def test_the_documented_examples_run_and_their_replies_match(client: PlannerClient):
    schemas = {
        "plan": m.PlanReplyMsg,
        "scene": m.SceneReplyMsg,
        "stats": m.StatsReplyMsg,
        "scene/update": m.SceneUpdateReplyMsg,
    }
    ex = _examples()
    assert len(ex) >= 12
    ran = 0
    with client.paths() as paths:
        for i, (kind, key, text) in enumerate(ex):
            if kind == "query":
                assert ex[i + 1][0] == "reply", (
                    f"example {i} ({key}) needs a reply example after it"
                )
                expected = json.loads(ex[i + 1][2])
                t0 = time.perf_counter()
                got = client.request(key, text.encode())
                rtt_ms = (time.perf_counter() - t0) * 1000.0
                if key == "plan":  # the daemon's share of the round trip
                    assert 0 <= got["daemon_ms"] <= rtt_ms, (got, rtt_ms)
                msgspec.convert(expected, schemas[key])  # the documented reply follows the schema
                msgspec.convert(got, schemas[key])
                assert got["status"] == expected["status"] if "status" in expected else True, (
                    key,
                    text,
                    got,
                )
                assert set(got) == set(expected), (key, sorted(got), sorted(expected))
                if expected.get("error") and got["status"] in ("invalid_request", "out_of_bounds"):
                    assert got["error"] == expected["error"]
                ran += 1
            elif kind == "put":
                client.send(key, text.encode())
                if key == "trigger":
                    published = paths.get(timeout=15)
                    while published["trigger_id"] != "door-42":  # a replan left by an earlier test
                        published = paths.get(timeout=15)
                    expected = json.loads(next(t for k, _, t in ex[i:] if k == "published"))
                    msgspec.convert(expected, m.PathMsg)
                    assert (
                        set(published) == set(expected)
                        and published["trigger_id"] == expected["trigger_id"]
                    )
                ran += 1
    assert ran >= 10
    assert sorted(o["id"] for o in client.scene()["obstacles"]) == [
        "s1",
        "s2",
        "s3",
    ]  # the examples restore it


# -- lifecycle ---------------------------------------------------------------------------------
def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purposes
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except OSError:
        return False


def test_liveliness_and_a_clean_shutdown_that_answers_every_open_request(planar):
    port_ns = f"mplife{os.getpid()}"
    events: list[bool] = []
    changed = threading.Condition()

    def on_alive(alive: bool) -> None:
        with changed:
            events.append(alive)
            changed.notify_all()

    d = start_daemon("--workers", "1", "--no-reachability", namespace=port_ns)
    try:
        with d.client() as c, c.watch_alive(on_alive):
            with changed:
                assert changed.wait_for(lambda: True in events, 10)
            assert c.is_alive()
            workers = [w["pid"] for w in c.stats()["workers"]]
            assert len(workers) == 1 and _pid_alive(workers[0])
            trap = [
                m.obstacle_to_msg(o)
                for o in trapped_scene(planar).obstacles()
                if o.id.startswith("trap")
            ]
            c.update_scene([{"op": "upsert", **o} for o in trap])
            replies: dict[str, dict] = {}

            def ask(rid: str) -> None:
                replies[rid] = c.plan(
                    planar.start, planar.goal, deadline_ms=30_000, id=rid, timeout_s=40
                )

            asks = [threading.Thread(target=ask, args=(rid,)) for rid in ("running", "queued")]
            for n, t in enumerate(
                asks, start=1
            ):  # one at a time: the first runs, the second queues
                t.start()
                assert _until(lambda n=n: c.stats()["supervisor"]["queries"] >= n)
            d.proc.send_signal(signal.SIGINT)
            for t in asks:
                t.join(30)
            with changed:
                assert changed.wait_for(lambda: events[-1] is False, 10)
            assert d.proc.wait(20) == 0, d.output()
            assert replies["running"]["status"] == "timeout"  # the race is ended at shutdown
            assert (
                replies["queued"]["status"] == "internal_error"
                and "shutting down" in replies["queued"]["error"]
            )
            assert not c.is_alive(0.5)
        assert not _pid_alive(workers[0])
        assert "metaplanner: stopped" in "".join(d.out)
        assert "Traceback" not in d.output(), d.output()
    finally:
        d.stop(signal.SIGKILL)


# -- the command line ----------------------------------------------------------------------------
def test_cli_plan_scene_and_stats_against_the_daemon(daemon: Daemon, capsys):
    from metaplanner.cli.main import main

    to = ["--connect", daemon.endpoint, "--namespace", daemon.namespace]
    assert main(["plan", "--start", "0", "0", "--goal", "2.8,0.3", "--json", *to]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "solved"
    assert main(["plan", "--goal", "4", "0", *to]) == 1
    assert "out_of_bounds" in capsys.readouterr().out
    assert (
        main(["scene", "add", "cli-box", "--box", "0.1", "0.1", "0.1", "--at", "3", "3", "0", *to])
        == 0
    )
    assert main(["scene", "move", "cli-box", "--at", "3", "2.9", "0", *to]) == 0
    assert main(["scene", "remove", "cli-box", *to]) == 0
    assert main(["scene", "remove", "cli-box", *to]) == 1
    assert "no obstacle with id 'cli-box'" in capsys.readouterr().err
    assert main(["scene", "show", "--json", *to]) == 0
    assert sorted(o["id"] for o in json.loads(capsys.readouterr().out)["obstacles"]) == [
        "s1",
        "s2",
        "s3",
    ]
    assert main(["stats", *to]) == 0
    assert "dropped triggers" in capsys.readouterr().out
    assert main(["plan", "--connect", "tcp/127.0.0.1:9", "--timeout", "0.3"]) == 2
    assert "no metaplanner daemon" in capsys.readouterr().err
