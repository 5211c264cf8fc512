"""Issue 12 item 1 through the API door (a real daemon on loopback Zenoh): every number a client
sends is finite and bounded before it reaches numpy or libfcl, nesting is bounded before any
parser runs, a policy is checked against the portfolio before a race, and hostile payloads
each get exactly one structured reply while the daemon keeps serving."""

from __future__ import annotations

import json
import re
import signal

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from metaplanner import app
from metaplanner import constants as C
from metaplanner.client import PlannerClient
from metaplanner.model import schema
from metaplanner.service import messages as m
from tests.support.daemon import Daemon, start_daemon

START, GOAL = [0.0, 0.0], [2.8, 0.3]
FAR = [50.0, 50.0, 0.0]  # far outside the planar robot's reach (links of about 1 m)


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


def replies(client: PlannerClient, name: str, payload: bytes, timeout_s: float = 15.0) -> list:
    """Every reply one query gets (the client's request() reads only the first)."""
    got = client._t.session.get(f"{client.keys.ns}/{name}", payload=payload, timeout=timeout_s)
    out = []
    for r in got:
        data = r.ok.payload.to_bytes() if r.ok is not None else r.err.payload.to_bytes()
        out.append((r.ok is not None, data))
    return out


def one_reply(client: PlannerClient, name: str, payload: bytes) -> dict:
    got = replies(client, name, payload)
    assert len(got) == 1, (name, payload[:120], got)
    ok, data = got[0]
    assert ok, (name, payload[:120], data)  # a normal reply, not a Zenoh error reply
    reply = json.loads(data)
    assert isinstance(reply, dict) and reply["api"] == 1 and "status" in reply, reply
    return reply


def upsert(oid: str, shape: dict, position=FAR, quaternion=(1.0, 0.0, 0.0, 0.0)) -> dict:
    return {
        "op": "upsert",
        "id": oid,
        "shape": shape,
        "pose": {"position": list(position), "quaternion": list(quaternion)},
    }


def raw(obj) -> bytes:
    """JSON with the huge numbers Python writes as they are (json.dumps keeps 1e308)."""
    return json.dumps(obj).encode()


def restore(client: PlannerClient) -> None:
    extra = [o["id"] for o in client.scene()["obstacles"] if o["id"] not in ("s1", "s2", "s3")]
    if extra:
        client.update_scene([{"op": "remove", "id": i} for i in extra])


def test_finding_1_huge_extents_are_refused_and_the_daemon_keeps_serving(
    daemon: Daemon, client: PlannerClient
):
    v0 = client.scene()["scene_version"]
    hostile = [
        (upsert("big-box", {"kind": "box", "size": [1e308, 1e308, 1e308]}), "shape.size[0]"),
        (upsert("big-sphere", {"kind": "sphere", "radius": 1e300}), "shape.radius"),
        (upsert("far", {"kind": "sphere", "radius": 0.1}, [1e308, -1e308, 1e300]), "position[0]"),
        (upsert("q", {"kind": "sphere", "radius": 0.1}, FAR, (1e300, 0, 0, 0)), "quaternion[0]"),
        (upsert("q0", {"kind": "sphere", "radius": 0.1}, FAR, (1e-9, 0, 0, 0)), "quaternion"),
        (upsert("tiny", {"kind": "sphere", "radius": 1e-300}), "shape.radius"),
        (upsert("cyl", {"kind": "cylinder", "radius": 0.1, "length": 1e5}), "shape.length"),
        (
            upsert(
                "mesh",
                {
                    "kind": "mesh",
                    "vertices": [[0, 0, 0], [1e9, 0, 0], [0, 1, 0]],
                    "faces": [[0, 1, 2]],
                },
            ),
            "shape.vertices[1][0]",
        ),
        (
            upsert(
                "mesh2",
                {
                    "kind": "mesh",
                    "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
                    "faces": [[0, 1, 3]],
                },
            ),
            "faces[0]: vertex index out of range",
        ),
    ]
    for op, field in hostile:
        r = one_reply(client, "scene/update", raw(op))
        assert r["status"] == "invalid_request" and field in r["error"], (op, r)
    # then the rest of finding 1's sequence: about 100 ordinary upserts in one update
    ops = [
        upsert(f"ok{i}", {"kind": "box", "size": [0.1, 0.1, 0.1]}, [50.0 + i, 50.0, 0.0])
        for i in range(100)
    ]
    r = one_reply(client, "scene/update", raw(ops))
    assert r["status"] == "applied" and r["scene_version"] == v0 + 100, r
    assert client.plan(START, GOAL, deadline_ms=5000)["status"] == "solved"
    assert daemon.proc.poll() is None and client.is_alive()
    restore(client)


def test_obstacles_per_scene_and_mutations_per_update_are_bounded(client: PlannerClient):
    before = client.scene()
    n = C.MAX_SCENE_OBSTACLES - len(before["obstacles"]) + 1  # one too many
    ops = [upsert(f"b{i}", {"kind": "sphere", "radius": 0.01}) for i in range(n)]
    r = one_reply(client, "scene/update", raw(ops))
    assert r["status"] == "invalid_request", r
    assert f"more than {C.MAX_SCENE_OBSTACLES} obstacles" in r["error"], r
    after = client.scene()
    assert after["scene_version"] == before["scene_version"]
    assert len(after["obstacles"]) == len(before["obstacles"])
    ops = [{"op": "clear"}] * (C.MAX_UPDATE_MUTATIONS + 1)
    r = one_reply(client, "scene/update", raw(ops))
    assert r["status"] == "invalid_request" and "length <=" in r["error"], r
    assert client.scene()["scene_version"] == before["scene_version"]


def test_deep_nesting_is_invalid_request_with_a_normal_reply_on_every_key(
    client: PlannerClient,
):
    deep = b"[" * 1000 + b"]" * 1000
    in_plan = b'{"start": ' + b"[" * 5000 + b"]" * 5000 + b', "goal": [0, 0], "id": "deep"}'
    for name in ("plan", "scene/update", "scene", "stats", "guidance"):
        for payload in (deep, in_plan):
            r = one_reply(client, name, payload)
            assert r["status"] == "invalid_request", (name, r)
            assert f"nested deeper than {C.MAX_JSON_DEPTH}" in r["error"], (name, r)
    for name in ("trigger", "observations", "scene/update"):  # puts: counted, never applied
        client.send(name, deep)
    st = client.stats()
    c = st["counters"]
    assert c["queries"] == c["replies"] + 1, c  # this stats query is the one in flight
    assert c["keys"]["plan"]["queries"] == c["keys"]["plan"]["replies"], c
    assert client.plan(START, GOAL, deadline_ms=5000)["status"] == "solved"


@pytest.mark.parametrize(
    "policy", ["fixed:NoSuchArm", "fixed:PRM-vis", "fixed:ompl-RRTConnect", "rrt+prm:Nope"]
)
def test_a_policy_naming_an_arm_the_portfolio_lacks_is_refused_before_a_race(
    client: PlannerClient, policy: str
):
    races = client.stats()["supervisor"]["races"]
    r = client.plan(START, GOAL, deadline_ms=60_000, id="p", policy=policy)
    assert r["status"] == "invalid_request" and r["id"] == "p", r
    assert "policy" in r["error"] and "does not race" in r["error"], r
    assert "RRT-vis" in r["error"]  # the arms it does race are listed
    assert r["time_ms"] == 0.0 and r.get("tried", []) == []
    assert client.stats()["supervisor"]["races"] == races  # no race ran
    ok = client.plan(START, GOAL, deadline_ms=300, policy="fixed:RRT-vis,BiRRT-cla")
    assert ok["status"] in ("solved", "timeout") and ok["tried"], ok  # this one races
    assert client.stats()["supervisor"]["races"] == races + 1


def test_schema_bounds_meshes_and_poses():
    tri = {"kind": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]]}
    too_many = {**tri, "faces": [[0, 1, 2]] * (C.MAX_MESH_TRIANGLES + 1)}
    with pytest.raises(msgspec.ValidationError, match=r"length <= 100000 - at `\$.faces`"):
        msgspec.convert(too_many, schema.Mesh)
    assert msgspec.convert({**tri, "faces": [[0, 1, 2]]}, schema.Mesh)
    for pose, where in [
        ({"position": [0, 0, 1e4 + 1]}, "position[2]"),
        ({"quaternion": [float("nan"), 0, 0, 1]}, "quaternion[0]"),
    ]:
        with pytest.raises(msgspec.ValidationError, match=re.escape(where)):
            msgspec.convert(pose, schema.PoseSpec)
    assert m.json_depth(b'{"a": "[[[[[[[[", "b": [[1], {"c": [2]}]}') == 4


_TRICKY_TEXT = st.text(alphabet='[]{}"\\ a\u00e9', max_size=8)
_NESTED = st.recursive(
    st.none() | st.integers() | _TRICKY_TEXT,
    lambda kids: st.lists(kids, max_size=3) | st.dictionaries(_TRICKY_TEXT, kids, max_size=3),
    max_leaves=30,
)


def _depth(obj: object) -> int:
    if isinstance(obj, dict):
        return 1 + max((_depth(v) for v in obj.values()), default=0)
    if isinstance(obj, list):
        return 1 + max((_depth(v) for v in obj), default=0)
    return 0


@settings(max_examples=400, deadline=None)
@given(doc=_NESTED, ascii_only=st.booleans())
def test_json_depth_is_the_parsed_depth_whatever_the_strings_hold(doc, ascii_only):
    """Brackets, quotes and backslashes inside strings (escaped runs of any length) never
    count; json_depth agrees with the depth of the parsed document."""
    text = json.dumps(doc, ensure_ascii=ascii_only).encode()
    if text.count(b"[") + text.count(b"{") > 1:  # (one bracket or none: counted, an upper bound)
        assert m.json_depth(text) == _depth(doc)


def test_a_failed_requests_id_is_read_without_parsing_the_rest_in_python():
    huge = b"[" + b"0.12345678901234567," * 4_000 + b"1]"
    assert len(huge) > m.REPARSE_BYTES
    assert m.request_id(b'{"x": ' + huge + b', "id": "big"}') == "big"  # strict JSON: msgspec
    assert m.request_id(b'{"id": "nan", "x": [NaN]}') == "nan"  # lenient, small
    assert m.request_id(b'{"id": "nan", "x": [NaN, ' + huge + b"]}") == ""  # lenient, too big
    for bad in (b'[{"id": "a"}]', b'{"id": 3}', b'{"id": "a", ', b"", _deep(40)):
        assert m.request_id(bad) == ""


def test_a_payload_of_many_huge_numbers_is_refused_before_the_parser_sees_it():
    """msgspec parses a number from 1e289 up on a slow path (~30 us each, GIL held): 10,000
    of them cost 0.3 s of every client's time. A few keep their field-named error."""
    many = json.dumps({"start": [1e308] * 10_000, "goal": [0.0, 0.0]}).encode()
    with pytest.raises(m.Invalid, match="10000 numbers of magnitude 1e100 or more"):
        m.decode(many, m.PlanRequestMsg)
    # (an exponent of four digits counts whatever its value: no writer pads one)
    assert m.huge_numbers(b"[1e+308, 1E100, 1e99, 1e-300, 0.5e0100, 2e0099, 1.e300]") == 5
    assert m.huge_numbers(b'{"id": "a1e234f", "b": "x\\"1e300"}') == 0  # inside strings
    few = json.dumps({"start": [1e308, 0.0], "goal": [0.0, 0.0]}).encode()
    msg = m.decode(few, m.PlanRequestMsg)  # decoded: the robot's bounds name the field
    robot = app.scenario("planar-2link-spheres").robot
    with pytest.raises(m.Invalid, match=re.escape("start[0]")):
        m.check_query(robot, msg.start, msg.goal)


# -- property: every hostile payload gets exactly one structured reply -------------------------
_NUM = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([1e308, -1e308, 1e300, 5e-324, 0.0, -0.0, 1e4 + 1e-3]),
    st.integers(min_value=-(2**70), max_value=2**70),
)
_RAW_NUM = st.sampled_from([b"NaN", b"Infinity", b"-Infinity", b"1e999", b"-1e999", b"1e-999"])
_JSON = st.recursive(
    st.none() | st.booleans() | _NUM | st.text(max_size=20),
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4)
    ),
    max_leaves=20,
)
_SHAPE = st.one_of(
    st.fixed_dictionaries({"kind": st.just("sphere"), "radius": _NUM}),
    st.fixed_dictionaries({"kind": st.just("box"), "size": st.lists(_NUM, min_size=3, max_size=3)}),
    st.fixed_dictionaries(
        {"kind": st.sampled_from(["cylinder", "capsule"]), "radius": _NUM, "length": _NUM}
    ),
    st.fixed_dictionaries(
        {
            "kind": st.just("mesh"),
            "vertices": st.lists(st.lists(_NUM, min_size=3, max_size=3), min_size=3, max_size=5),
            "faces": st.lists(st.lists(st.integers(-2, 6), min_size=3, max_size=3), max_size=3),
        }
    ),
    _JSON,
)
_POSE = st.fixed_dictionaries(
    {},
    optional={
        "position": st.lists(_NUM, min_size=3, max_size=3),
        "quaternion": st.lists(_NUM, min_size=4, max_size=4),
    },
)
_UPSERT = st.builds(
    lambda i, shape, pose: {"op": "upsert", "id": f"fuzz{i}", "shape": shape, "pose": pose},
    st.integers(0, 3),
    _SHAPE,
    _POSE,
)
_OP = st.one_of(
    _UPSERT,
    st.builds(lambda pose: {"op": "move", "id": "fuzz0", "pose": pose}, _POSE),
    st.fixed_dictionaries(
        {"op": st.sampled_from(["remove", "grow", "clear"]), "id": st.text(max_size=5)}
    ),
)
_CONF = st.lists(_NUM, min_size=0, max_size=4)
_PLAN = st.fixed_dictionaries(
    {"start": _CONF, "goal": _CONF, "deadline_ms": st.sampled_from([20.0, 0.0, -5.0, 1e308])},
    optional={"policy": st.sampled_from(["fixed:NoSuchArm", "adaptive:x=1", "round-robin", ""])},
)


def _deep(n: int) -> bytes:
    return b"[" * n + b"]" * n


def _with_raw_number(obj: dict, token: bytes) -> bytes:
    """A payload with a number JSON cannot hold (NaN, 1e999) in its first numeric field."""
    text = raw(obj)
    for key in (b'"radius": ', b'"start": [', b'"position": ['):
        at = text.find(key)
        if at >= 0:
            at += len(key)
            end = min(
                i for i in (text.find(b",", at), text.find(b"]", at), text.find(b"}", at)) if i >= 0
            )
            return text[:at] + token + text[end:]
    return text


def _payloads(body: st.SearchStrategy) -> st.SearchStrategy:
    return st.one_of(
        body.map(raw),
        st.tuples(body, _RAW_NUM).map(lambda t: _with_raw_number(t[0], t[1])),
        _JSON.map(raw),
        st.integers(30, 3000).map(_deep),
        st.binary(max_size=64),
    )


@settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    plan=_payloads(_PLAN),
    update=_payloads(st.one_of(_OP, st.lists(_OP, min_size=1, max_size=4))),
)
def test_every_hostile_payload_gets_exactly_one_structured_reply(client, plan, update):
    rp = msgspec.convert(one_reply(client, "plan", plan), m.PlanReplyMsg)
    assert rp.status in ("invalid_request", "out_of_bounds", "solved", "timeout",
                         "start_in_collision", "goal_in_collision"), rp  # fmt: skip
    ru = msgspec.convert(one_reply(client, "scene/update", update), m.SceneUpdateReplyMsg)
    assert ru.status in ("applied", "invalid_request"), ru
    if ru.status == "applied":  # keep the scene the later examples plan in
        restore(client)


def test_after_the_fuzz_the_daemon_serves_and_its_counters_balance(
    daemon: Daemon, client: PlannerClient
):
    restore(client)
    assert client.plan(START, GOAL, deadline_ms=5000)["status"] == "solved"
    c = client.stats()["counters"]
    assert c["queries"] == c["replies"] + 1, c
    assert daemon.proc.poll() is None  # and the module's fixture checks a clean exit (rc 0)
