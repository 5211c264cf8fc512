"""The compiled kernels against the plain Python formulation of the same rules: forward
kinematics (Robot.fk), SamPP's motion rule in raked order, the forward prefix the RRT
extends to, the dense re-check, and the kernel cache's invalidation."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from metaplanner import app
from metaplanner.model.geometry import Pose, Shape
from metaplanner.model.scenario import builtin_names
from metaplanner.model.scene import Mutation, MutationOp
from metaplanner.planning.collision import kernels as K
from metaplanner.planning.motion import raked_order


@pytest.mark.parametrize("name", builtin_names())
def test_compiled_fk_equals_robot_fk(name):
    sc = app.scenario(name)
    world = app.world_for(sc)
    q = np.random.default_rng(1).uniform(sc.robot.lower, sc.robot.upper, (50, sc.robot.dof))
    want = world.geometry_poses(q)
    for i, x in enumerate(q):
        got = world.core.shape_poses(x)
        assert np.allclose(got, want[i], rtol=0, atol=1e-12)


def _motions(sc, world, n: int, rng) -> list[tuple[np.ndarray, np.ndarray]]:
    """Motions from valid starts to nearby targets (a few to tens of steps)."""
    out = []
    while len(out) < n:
        a = rng.uniform(sc.robot.lower, sc.robot.upper)
        if not world.is_valid(a):
            continue
        step = world.metric.resolutions * rng.uniform(2, 40)
        b = np.clip(a + rng.uniform(-1, 1, sc.robot.dof) * step, sc.robot.lower, sc.robot.upper)
        out.append((a, b))
    return out


@pytest.mark.parametrize(
    "name", ["planar-2link-spheres", "dfl-door-narrow", "arm6-free", "scara-door"]
)
def test_motion_checks_follow_the_python_rule(name):
    sc = app.scenario(name)
    scene = sc.scene()
    if not len(scene):  # arm6-free (wrapping joints) is empty: two spheres in its reach
        for k, xyz in enumerate(((0.35, 0.1, 0.4), (-0.2, 0.3, 0.5))):
            scene.apply(
                Mutation(MutationOp.UPSERT, f"s{k}", Shape("sphere", radius=0.12), Pose(xyz))
            )
    world = app.world_for(sc, scene)
    m = world.metric
    rng = np.random.default_rng(2)
    seen = set()
    for a, b in _motions(sc, world, 60, rng):
        states = m.interpolate(a, b, m.check_fractions(a, b))
        ok = world.validity(states, stop_at_first=False)
        raked = ok[raked_order(len(states))]
        want_checks = len(states) if raked.all() else int(np.argmin(raked)) + 1
        before = world.state_checks
        assert world.check_motion(a, b) == bool(ok.all())
        assert world.state_checks - before == want_checks
        prefix = 1.0 if ok.all() else int(np.argmin(ok)) / len(states)
        assert world.valid_prefix(a, b) == pytest.approx(prefix, abs=1e-15)
        seen.add(bool(ok.all()))
    assert seen == {True, False}
    a, b = zip(*_motions(sc, world, 40, rng), strict=True)
    batched = world.check_motions(np.array(a), np.array(b))
    assert list(batched) == [world.check_motion(x, y) for x, y in zip(a, b, strict=True)]


@pytest.mark.parametrize("name", ["planar-2link-spheres", "scara-door-many", "arm6-free"])
def test_dense_recheck_follows_the_python_rule(name):
    sc = app.scenario(name)
    world = app.world_for(sc)
    m = world.metric
    rng = np.random.default_rng(3)
    results = set()
    for _ in range(30):
        path = rng.uniform(sc.robot.lower, sc.robot.upper, (3, sc.robot.dof))
        path[1:] = path[0] + (path[1:] - path[0]) * 0.1
        states = [path[:1]] + [
            m.interpolate(x, y, m.dense_fractions(x, y, 2.0)) for x, y in itertools.pairwise(path)
        ]
        want = bool(world.validity(np.concatenate(states), stop_at_first=False).all())
        assert world.check_path_dense(path, 2.0) == want
        results.add(want)
    assert world.check_path_dense(np.zeros((0, sc.robot.dof))) is False
    assert not world.check_path_dense(np.array([sc.robot.upper + 1.0]))


def test_kernel_cache_is_flushed_when_a_source_changes(tmp_path, monkeypatch):
    import importlib
    import sys

    from metaplanner.planning.collision import jitcache

    src = tmp_path / "kmod.py"
    src.write_text("from numba import njit\n@njit(cache=True)\ndef f(x):\n    return x + 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module("kmod")
    try:
        assert jitcache.refresh([mod]) is True  # first time: no stamp yet
        assert mod.f(1) == 2
        assert jitcache.refresh([mod]) is False  # same sources: the cache is kept
        assert any(p.suffix == ".nbi" for p in (tmp_path / "__pycache__").iterdir())
        src.write_text(src.read_text() + "# edited\n")
        assert jitcache.refresh([mod]) is True
    finally:
        sys.modules.pop("kmod", None)


def test_scratch_sizes_fit_the_kernels():
    sc = app.scenario("vishard10-two-walls")
    world = app.world_for(sc)
    n_shapes = len(world.shapes)
    assert world.core.buf.size == K.float_scratch(len(sc.robot.parts), n_shapes, sc.robot.dof)
    assert world.core.ibuf.size == K.IBUF


def test_scene_nodes_hold_their_obstacles_within_their_radius():
    """The node radius the mesh field prunes by (tables.N_RADIUS): every obstacle below a node
    lies within it of the node's centre; for a pillar of stacked spheres it is the sphere's
    radius plus half the stack, well under the node box's half diagonal."""
    from metaplanner.planning.collision.tables import N_RADIUS, O_PARAM, O_T, SCN_NODE0, SCN_NODES

    core = app.world_for(app.scenario("dfl-door-many")).core
    core.padded(0.0)  # any table build
    scn = core.scn
    n0, k = int(scn[0, SCN_NODE0]), int(scn[0, SCN_NODES])
    tighter = 0
    for node in range(n0, n0 + k):
        rows, stack = [], [node]
        while stack:
            j = stack.pop()
            a, b = int(scn[j, 6]), int(scn[j, 7])
            if a >= 0:
                stack += [a, b]
            else:
                rows += range(-a - 1, -a - 1 + b)
        mid = 0.5 * (scn[node, 0:3] + scn[node, 3:6])
        reach = np.linalg.norm(scn[rows, O_T : O_T + 3] - mid, axis=1) + scn[rows, O_PARAM]
        assert reach.max() <= scn[node, N_RADIUS] + 1e-12
        tighter += scn[node, N_RADIUS] < 0.75 * 0.5 * np.linalg.norm(
            scn[node, 3:6] - scn[node, 0:3]
        )
    assert tighter > k // 2
