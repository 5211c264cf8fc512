"""`metaplanner bench-repair SCENARIO`: a roadmap repaired after an obstacle moves (re-check
only what the moved obstacle may touch, paper section 6.4) against a correct rebuild from
scratch in the moved scene, for the same moves at several sizes. Figures, not asserts.

The moved obstacle is the pillar nearest to a reference path (every sphere of a stack
"pillar2-0" ... moves together), moved towards the path by MOVES' distances and, last,
across it: mirrored through the path's nearest point, from one side of the corridor to the
other. Each move starts from the same original roadmap (built again with the same seed,
untimed). The rebuild is a fresh roadmap grown to the repaired map's size with one fresh
generator for the whole rebuild, so its samples are all new; both maps then answer the
scenario's query, which shows whether the repaired map still serves.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import asdict, dataclass

import numpy as np

from metaplanner import app
from metaplanner.bench.defaults import REPAIR_VERTICES
from metaplanner.bench.runner import reference_path
from metaplanner.bench.workspace import RobotPoints
from metaplanner.errors import MetaplannerError
from metaplanner.model.geometry import Pose
from metaplanner.model.scenario import Scenario
from metaplanner.model.scene import Mutation, MutationOp, Obstacle, Scene
from metaplanner.planning.arms import ArmSpec
from metaplanner.planning.cancel import Stop
from metaplanner.planning.prm.repair import affected, displacement_bound
from metaplanner.planning.prm.roadmap import Roadmap
from metaplanner.planning.solving import solve
from metaplanner.planning.world import World

#: The moves: (label, distance towards the path [m]); None = across the corridor.
MOVES: tuple[tuple[str, float | None], ...] = (("5 cm", 0.05), ("20 cm", 0.20), ("across", None))
#: Samples per grow call while filling a map to its size (the repair's own batch).
GROW_BATCH = 256
#: Time limit of an untimed build or a rebuild [s] (a guard, not a budget).
BUILD_LIMIT_S = 300.0
#: Query budget on the repaired and the rebuilt map [ms].
QUERY_BUDGET_MS = 5000.0
#: Spacing of the robot's sample points when finding the pillar nearest the path [m].
SPACING = 0.02


@dataclass(frozen=True)
class Move:
    label: str
    group: str  # the pillar's id (a stack's ids before "-")
    ids: tuple[str, ...]
    offset: tuple[float, float, float]  # [m]


@dataclass(frozen=True)
class RepairRow:
    move: str
    pillar: str
    moved: int  # obstacles moved
    distance_m: float
    vertices: int  # before the move
    edges: int
    vertices_rechecked: int
    edges_rechecked: int
    vertices_dropped: int
    edges_dropped: int
    repair_ms: float
    repaired_query: str
    rebuilt_vertices: int
    rebuilt_edges: int
    rebuild_ms: float
    rebuilt_query: str
    speedup: float


def _group(oid: str) -> str:
    return oid.split("-")[0]


def corridor_moves(sc: Scenario, world: World, seed: int) -> list[Move]:
    """MOVES for the obstacle group nearest to the reference path (start to goal when no
    path is found). The direction is from the group's nearest obstacle to the path's nearest
    robot point, across the group's own axis for a stack (a pillar moves sideways)."""
    from scipy.spatial import cKDTree

    if not sc.obstacles:
        raise MetaplannerError(f"{sc.name}: no obstacle to move")
    path = reference_path(sc, world, seed)
    ends = path if path is not None else np.array([sc.start, sc.goal])
    dense = np.vstack(
        [ends[:1]]
        + [
            world.metric.interpolate(a, b, world.metric.dense_fractions(a, b, 1.0))
            for a, b in itertools.pairwise(ends)
        ]
    )
    points = RobotPoints(sc.robot, SPACING).at(dense)
    tree = cKDTree(points)
    centres = np.array([o.pose.position for o in sc.obstacles])
    gap, nearest = tree.query(centres)
    gap = gap - np.array([o.shape.bounding_radius() for o in sc.obstacles])
    k = int(np.argmin(gap))
    group = _group(sc.obstacles[k].id)
    members = [o for o in sc.obstacles if _group(o.id) == group]
    d = points[nearest[k]] - centres[k]
    if len(members) > 1:  # a stack: keep the move across its axis
        pos = np.array([o.pose.position for o in members])
        axis = np.linalg.svd(pos - pos.mean(axis=0))[2][0]
        d = d - (d @ axis) * axis
    norm = float(np.linalg.norm(d))
    if norm < 1e-9:
        raise MetaplannerError(f"{sc.name}: obstacle {group!r} sits on the path; no direction")
    unit = d / norm
    ids = tuple(o.id for o in members)
    return [
        Move(
            label, group, ids, tuple(float(v) for v in unit * (2 * norm if dist is None else dist))
        )  # type: ignore[arg-type]
        for label, dist in MOVES
    ]


def _moved(scene: Scene, move: Move) -> list[Obstacle]:
    """Apply the move to the scene; the moved obstacles."""
    off = np.array(move.offset)
    muts = [
        Mutation(
            MutationOp.MOVE,
            i,
            pose=Pose(
                tuple(np.array(scene.get(i).pose.position) + off), scene.get(i).pose.quaternion
            ),  # type: ignore[arg-type]
        )
        for i in move.ids
    ]
    scene.apply(muts)
    return [scene.get(i) for i in move.ids]


def fresh_roadmap(world: World, spec: ArmSpec, vertices: int, rng: np.random.Generator) -> Roadmap:
    """A fresh roadmap: built, then grown with the same generator until it has `vertices`."""
    rm = spec.make(world, spec.params())
    if not isinstance(rm, Roadmap):
        raise MetaplannerError(f"{spec.name} is not a roadmap arm")
    stop = Stop(BUILD_LIMIT_S)
    rm.build(rng, stop)
    while rm.vertex_count < vertices and stop.reason() is None:
        rm.grow(rng, stop, GROW_BATCH)
    return rm


def _query(world: World, spec: ArmSpec, sc: Scenario, rm: Roadmap, seed: int) -> str:
    r = solve(world, spec, sc.start, sc.goal, seed=seed, budget_ms=QUERY_BUDGET_MS, planner=rm)
    return r.status.value


def repair_vs_rebuild(
    scenario: str, arm: str = "PRM-vis", vertices: int = REPAIR_VERTICES, seed: int = 0
) -> list[RepairRow]:
    if vertices < 1:
        raise MetaplannerError(f"--vertices must be >= 1, got {vertices}")
    sc = app.scenario(scenario)
    spec = app.registry().get(arm)
    if not spec.multi_query:
        raise MetaplannerError(f"{arm} is not a roadmap arm (see `metaplanner arms`)")
    moves = corridor_moves(sc, app.world_for(sc), seed)
    rows = []
    for k, move in enumerate(moves):
        scene = sc.scene()
        world = app.world_for(sc, scene)
        rm = fresh_roadmap(world, spec, vertices, np.random.default_rng(seed))
        n_v, n_e = rm.vertex_count, rm.edge_count
        bound = displacement_bound(world)
        moved = _moved(scene, move)
        probe = app.world_for(sc, Scene(moved))  # untimed: the daemon's worker keeps one
        t0 = time.perf_counter()
        vm, em = affected(world, rm.vertices(), rm.edges(), rm.edge_costs(), moved, bound)
        rm.invalidate(vm, em)
        rep = rm.recheck(world=probe)
        repair_ms = (time.perf_counter() - t0) * 1000
        repaired_v = rm.vertex_count
        t1 = time.perf_counter()
        fresh = fresh_roadmap(world, spec, repaired_v, np.random.default_rng(seed + 1000 + k))
        rebuild_ms = (time.perf_counter() - t1) * 1000
        rows.append(
            RepairRow(
                move=move.label,
                pillar=move.group,
                moved=len(move.ids),
                distance_m=round(float(np.linalg.norm(move.offset)), 3),
                vertices=n_v,
                edges=n_e,
                vertices_rechecked=rep.vertices_checked,
                edges_rechecked=rep.edges_checked,
                vertices_dropped=rep.vertices_dropped,
                edges_dropped=rep.edges_dropped,
                repair_ms=round(repair_ms, 2),
                repaired_query=_query(world, spec, sc, rm, seed),
                rebuilt_vertices=fresh.vertex_count,
                rebuilt_edges=fresh.edge_count,
                rebuild_ms=round(rebuild_ms, 2),
                rebuilt_query=_query(world, spec, sc, fresh, seed),
                speedup=round(rebuild_ms / max(repair_ms, 1e-6), 1),
            )
        )
    return rows


def to_json(rows: list[RepairRow]) -> list[dict]:
    return [asdict(r) for r in rows]
