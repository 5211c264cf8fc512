"""Query contexts on a real scene and world: the configuration's signature follows what
matters (a move by a door's width, not a track's millimetres, and finds itself again), the
kind of a query is its straight motion's validity, and the races record and report them."""

from __future__ import annotations

import numpy as np
import pytest

from metaplanner import app
from metaplanner.model.geometry import Pose, Shape
from metaplanner.model.scene import Mutation, MutationOp
from metaplanner.planning.results import Status
from metaplanner.race.contexts import QueryContexts
from metaplanner.race.supervisor import PlanRequest, SupervisorConfig

NAME = "planar-2link-spheres"


@pytest.fixture()
def scene_world():
    sc = app.scenario(NAME)
    scene = sc.scene()
    return sc, scene, app.world_for(sc, scene)


def move(scene, oid: str, xyz) -> None:
    scene.apply(Mutation(MutationOp.MOVE, oid, pose=Pose(tuple(xyz))))


def test_the_configuration_changes_with_a_real_move_only_and_comes_back(scene_world):
    _, scene, world = scene_world
    ctx = QueryContexts(NAME, scene, world)
    first = ctx.configuration
    move(scene, "s1", (0.902, 0.951, 0.0))  # 2 mm: a track's noise
    assert ctx.configuration == first
    move(scene, "s1", (0.9, 1.35, 0.0))  # 40 cm
    moved = ctx.configuration
    assert moved != first
    move(scene, "s1", (0.9, 0.95, 0.0))
    assert ctx.configuration == first  # back where it was: the same statistics again
    scene.apply(Mutation(MutationOp.UPSERT, "pebble", Shape("sphere", radius=0.05), Pose()))
    assert ctx.configuration != first
    scene.apply(Mutation(MutationOp.REMOVE, "pebble"))
    assert ctx.configuration == first
    # a pose beyond any fixed-width integer once rounded (the scene itself takes any finite one)
    far = Pose((1e300, 0.0, 0.0))
    scene.apply(Mutation(MutationOp.UPSERT, "far", Shape("sphere", radius=0.05), far))
    assert ctx.configuration != first
    scene.apply(Mutation(MutationOp.REMOVE, "far"))
    assert ctx.configuration == first
    # a second view built on the scene as it is now agrees with the incremental one
    move(scene, "s2", (-1.1, 0.5, 0.0))
    assert QueryContexts(NAME, scene, world).configuration == ctx.configuration


def test_the_kind_of_a_query_is_whether_its_straight_motion_is_free(scene_world):
    sc, scene, world = scene_world
    ctx = QueryContexts(NAME, scene, world)
    nothing_known = ctx.of(sc.start, sc.goal, lambda c: False)
    assert not world.check_motion(np.asarray(sc.start), np.asarray(sc.goal))
    assert nothing_known.kind == "blocked"
    config = f"{NAME}@{ctx.configuration}"
    assert nothing_known.recording == (f"{config}/blocked", config, f"{NAME}/blocked", NAME)
    # a configuration with no samples yet is left out of what the policy estimates from
    assert (nothing_known.context, nothing_known.fallbacks) == (f"{NAME}/blocked", (NAME,))
    known = ctx.of(sc.start, sc.goal, lambda c: True)
    assert (known.context, known.fallbacks) == (f"{config}/blocked", known.recording[1:])
    near = np.asarray(sc.start) + 0.05
    assert world.check_motion(np.asarray(sc.start), near)
    assert ctx.of(sc.start, near, lambda c: False).kind == "direct"
    outside = np.asarray([99.0, 0.0])  # out of the joint limits: not checked, "blocked"
    assert ctx.of(sc.start, outside, lambda c: False).kind == "blocked"


@pytest.mark.parametrize("policy", ["adaptive:query_aware=true", "adaptive"])
def test_races_record_into_every_context_and_report_the_one_decided_on(policy):
    """Both record every context; only the query-aware policy decides on the query's own (the
    default decides on the pooled one and its races find their contexts after dispatch)."""
    sup = app.supervisor(SupervisorConfig(NAME, workers=2, policy=policy, seed=3))
    events = []
    sup.observe(events.append)
    sup.start(wait_ready=120)
    try:
        sc = app.scenario(NAME)
        for i in range(4):
            rep = sup.plan(PlanRequest(tuple(sc.start), tuple(sc.goal), 2000, id=f"q{i}"))
            assert rep.result(30).status == Status.SOLVED
        contexts = sup.snapshot()["stats"]["contexts"]
        blocked = [c for c in contexts if c.endswith("/blocked")]
        assert {NAME, f"{NAME}/blocked"} <= set(contexts) and len(blocked) == 2, contexts
        config = next(c for c in contexts if "@" in c and not c.endswith("/blocked"))
        arms = lambda c: sum(v["events"] + v["censored"] for v in contexts[c].values())  # noqa: E731
        assert arms(NAME) == arms(config) == arms(f"{NAME}/blocked") == arms(f"{config}/blocked")
        started = [e for e in events if e["event"] == "race_start"]
        if policy == "adaptive":
            assert {e["context"] for e in started} == {NAME}
            return
        # the first race knew nothing of this configuration; later ones decide on it
        assert started[0]["context"] == f"{NAME}/blocked"
        assert started[-1]["context"] == f"{config}/blocked"
    finally:
        sup.close()
