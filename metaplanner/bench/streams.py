"""race-bench's query streams: named, seeded generators usable on any scenario.

* `scenario`: the scenario's own start/goal alternating with starts along a reference path
  towards the goal (the haptic use: the door is pushed along its path and asked again).
* `random`: uniform random collision-free start/goal pairs (the standard multi-query
  workload; a pair in two unconnected free regions has no path and counts as the deadline).
* `reachable`: uniform random collision-free pairs that the scene's grid at resolution
  (planning/grid.py) does not prove unconnected, for robots small enough to have one (any
  other robot: as `random`). On `scara-door` about a third of random pairs have no path, so
  on `random` every policy's p95 is the deadline; this stream asks what the policies differ
  in. A pair the grid connects may still have no path (the grid counts undecided states as
  free), and then counts as the deadline as any unsolved query.
* `mixed`: queries from several regions of one scene: the scenario's start/goal perturbed
  (through its passage) alternating with random pairs.
* `switching`: the scenario's start/goal, and every SWITCH_EVERY queries the scene flips
  between two regimes through real scene updates, so the best arm changes. Regime B is a
  partner scenario's obstacles for the paper's door (dfl-door-broad <-> dfl-door-very-narrow:
  pillar 2 moves between its broad and very narrow positions); for any other scenario, the
  obstacle nearest the robot in the middle of its reference path moved SWITCH_SHIFT_M away.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from metaplanner.bench.defaults import STREAMS
from metaplanner.constants import REACH_MAX_STATES
from metaplanner.model.geometry import Pose
from metaplanner.model.scenario import Scenario
from metaplanner.model.scene import Mutation, MutationOp, Scene
from metaplanner.planning.grid import GridAxes, Reachability, reachability

#: switching: queries per regime before the scene flips.
SWITCH_EVERY = 10
#: switching, for a scenario without a partner: how far the obstacle moves [m].
SWITCH_SHIFT_M = 0.10
#: mixed: the perturbation of start and goal, as a fraction of each joint's range.
MIXED_SPREAD = 0.03
#: The paper's dynamic door: the regime each door scenario switches to.
PARTNERS = {
    "dfl-door-broad": "dfl-door-very-narrow",
    "dfl-door-narrow": "dfl-door-broad",
    "dfl-door-very-narrow": "dfl-door-broad",
}


@dataclass(frozen=True)
class Step:
    """One query of a stream; mutations (switching only): what turns the previous step's
    scene into this one's, applied before the query is asked. regime: "A" or "B"."""

    start: np.ndarray
    goal: np.ndarray
    mutations: tuple[Mutation, ...] = ()
    regime: str = "A"


def make_stream(sc: Scenario, kind: str, n: int, seed: int) -> list[Step]:
    """n steps of stream `kind` on scenario sc (ValueError for an unknown kind)."""
    from metaplanner import app

    if kind not in STREAMS:
        raise ValueError(f"unknown stream {kind!r}; valid: {', '.join(STREAMS)}")
    world = app.world_for(sc)
    rng = np.random.default_rng([seed, STREAMS.index(kind)])
    if kind == "scenario":
        return [Step(s, g) for s, g in query_stream(sc, n, seed)]
    if kind == "random":
        return [Step(*_random_pair(world, sc, rng)) for _ in range(n)]
    if kind == "reachable":
        grid = _grid(world, sc)
        return [Step(*_reachable_pair(world, sc, rng, grid)) for _ in range(n)]
    if kind == "mixed":
        out = []
        for i in range(n):
            if i % 2 == 0:
                out.append(Step(*_near(world, sc, rng)))
            else:
                out.append(Step(*_random_pair(world, sc, rng)))
        return out
    regime_b = _regime_b(sc, seed)
    flips = [_diff(sc.scene(), regime_b), _diff(regime_b, sc.scene())]
    steps = []
    for i in range(n):
        block = i // SWITCH_EVERY
        muts = tuple(flips[(block - 1) % 2]) if i % SWITCH_EVERY == 0 and block else ()
        steps.append(Step(sc.start.copy(), sc.goal.copy(), muts, "AB"[block % 2]))
    return steps


def regime_scenes(sc: Scenario, steps: list[Step]) -> list[Scene]:
    """The scene each step is asked in (for the one-process baseline)."""
    scene = sc.scene()
    out = []
    for st in steps:
        if st.mutations:
            scene = Scene(scene.obstacles())
            scene.apply(list(st.mutations))
        out.append(scene)
    return out


def _random_pair(world, sc: Scenario, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = sc.robot.lower, sc.robot.upper
    pair = []
    for _ in range(2):
        for _ in range(100_000):
            q = rng.uniform(lo, hi)
            if world.is_valid(q):
                pair.append(q)
                break
        else:
            raise ValueError(f"{sc.name}: no collision-free configuration in 100000 samples")
    return pair[0], pair[1]


#: reachable: pairs drawn at most this many times per step before the stream gives up.
REACHABLE_TRIES = 1000


def _grid(world, sc: Scenario) -> Reachability | None:
    """The scene's grid at resolution, as the supervisor labels it (None: too many states)."""
    axes = GridAxes.of(sc.robot)
    if axes.states > REACH_MAX_STATES:
        return None
    return reachability(axes, lambda q: world.validity(q, stop_at_first=False), 0)


def _reachable_pair(
    world, sc: Scenario, rng: np.random.Generator, grid: Reachability | None
) -> tuple[np.ndarray, np.ndarray]:
    if grid is None:
        return _random_pair(world, sc, rng)
    for _ in range(REACHABLE_TRIES):
        start, goal = _random_pair(world, sc, rng)
        if not grid.disconnected(start, goal):
            return start, goal
    raise ValueError(f"{sc.name}: no connected pair in {REACHABLE_TRIES} random pairs")


def _near(world, sc: Scenario, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = sc.robot.lower, sc.robot.upper
    spread = MIXED_SPREAD * (hi - lo)
    pair = []
    for q0 in (sc.start, sc.goal):
        for _ in range(1000):
            q = np.clip(q0 + rng.uniform(-spread, spread), lo, hi)
            if world.is_valid(q):
                break
        else:
            q = q0.copy()
        pair.append(q)
    return pair[0], pair[1]


def _diff(a: Scene, b: Scene) -> list[Mutation]:
    """Mutations that turn scene a's obstacles into scene b's."""
    have = {o.id: o for o in a.obstacles()}
    want = {o.id: o for o in b.obstacles()}
    muts = [Mutation(MutationOp.REMOVE, i) for i in have if i not in want]
    for i, o in want.items():
        old = have.get(i)
        if old is None or old.shape != o.shape or old.pose != o.pose:
            muts.append(Mutation(MutationOp.UPSERT, i, o.shape, o.pose))
    return muts


def _regime_b(sc: Scenario, seed: int) -> Scene:
    from metaplanner import app
    from metaplanner.bench.runner import reference_path

    partner = PARTNERS.get(sc.name)
    if partner is not None:
        return app.scenario(partner).scene()
    scene = sc.scene()
    ref = reference_path(sc, app.world_for(sc), seed)
    mid = ref[len(ref) // 2] if ref is not None else (sc.start + sc.goal) / 2
    links = sc.robot.fk(mid)[0][:, :3, 3]
    obstacles = list(scene.obstacles())
    if not obstacles:
        raise ValueError(f"{sc.name}: switching needs an obstacle to move")

    def reach(o) -> tuple[float, np.ndarray]:
        p = np.asarray(o.pose.position)
        d = np.linalg.norm(links - p, axis=1)
        k = int(np.argmin(d))
        away = p - links[k]
        return float(d[k]), away / (np.linalg.norm(away) or 1.0)

    target = min(obstacles, key=lambda o: reach(o)[0])
    away = reach(target)[1]
    for sign in (1.0, -1.0):
        pos = tuple(
            float(v) for v in np.asarray(target.pose.position) + sign * SWITCH_SHIFT_M * away
        )
        moved = Scene(scene.obstacles())
        moved.apply([Mutation(MutationOp.MOVE, target.id, pose=Pose(pos, target.pose.quaternion))])
        w = app.world_for(sc, moved)
        if w.is_valid(sc.start) and w.is_valid(sc.goal):
            return moved
    raise ValueError(f"{sc.name}: moving {target.id} puts the start or goal in collision")


def query_stream(sc: Scenario, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """n (start, goal) pairs: the scenario's own, alternating with starts along a reference
    path (found once with a generous budget)."""
    from metaplanner import app
    from metaplanner.bench.runner import reference_path

    world = app.world_for(sc)
    ref = reference_path(sc, world, seed)
    out = []
    for i in range(n):
        if i % 2 == 0 or ref is None:
            out.append((sc.start.copy(), sc.goal.copy()))
            continue
        t = ((i // 2) % 10) / 10.0  # 0, 0.1 .. 0.9 of the way along the reference path
        seg = np.cumsum([0.0, *[world.metric.distance(a, b) for a, b in itertools.pairwise(ref)]])
        target = t * seg[-1]
        k = int(np.clip(np.searchsorted(seg, target) - 1, 0, len(ref) - 2))
        f = 0.0 if seg[k + 1] == seg[k] else (target - seg[k]) / (seg[k + 1] - seg[k])
        out.append((world.metric.interpolate(ref[k], ref[k + 1], np.array([f]))[0], sc.goal.copy()))
    return out
