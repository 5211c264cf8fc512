"""Local repair of a roadmap after a scene change (paper 6.4: keep the roadmap; re-check only
what is near the changed obstacles): what a change may touch (`affected`, with the
`displacement_bound` it needs), marking it unknown (`invalidate`: queries skip it at once) and
re-validating only that (`recheck`: what fails is deleted).

A vertex is near when a lower bound of the distance between a robot shape at that
configuration and a changed obstacle (new pose) is not positive. The bound is the largest of
three, each a true lower bound since a shape lies inside both its bounding sphere and its
oriented bounding box: sphere to sphere, the robot's sphere to the obstacle's box, and the
robot's box to the obstacle's sphere. Spheres alone marked 682 of 873 vertices of the DFL
door's map when its pillar moved, none of them in collision (the door's panel is flat: its
sphere is as wide as the door); the boxes mark none. An edge is near when the bounds of its
two ends add up to no more than L * cost, where L bounds how far any robot point moves per
unit of weighted-L1 motion: a point of the edge at fraction t is within L*t*cost of one end
and L*(1-t)*cost of the other. L is measured on the robot with a safety factor. The final
dense re-check of every returned path stays the guard against anything missed."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from metaplanner.constants import (
    PRM_RECHECK_BATCH,
    PRM_RECHECK_BATCH_MS,
    PRM_RECHECK_FIRST,
    PRM_REPAIR_SAFETY,
)
from metaplanner.model.scene import Obstacle
from metaplanner.planning.cancel import Stop
from metaplanner.planning.collision.tables import shape_box
from metaplanner.planning.motion import shape_sphere
from metaplanner.planning.prm.graph import UNKNOWN, VALID, RoadmapGraph
from metaplanner.planning.world import World


def displacement_bound(world: World, samples: int = 64, seed: int = 0) -> float:
    """L: metres any robot point moves per unit of weighted L1, measured over random
    configurations and single-joint perturbations, times PRM_REPAIR_SAFETY."""
    robot = world.robot
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower, robot.upper, (samples, robot.dof))
    centres, radii = world.shape_spheres(q)
    frames = world.geometry_poses(q)
    worst = 0.0
    for k in range(robot.dof):
        dq = 1e-3 * (robot.upper[k] - robot.lower[k])
        q2 = q.copy()
        q2[:, k] = np.minimum(q2[:, k] + dq, robot.upper[k])
        step = np.abs(q2[:, k] - q[:, k])
        ok = step > 0
        if not ok.any():
            continue
        c2, _ = world.shape_spheres(q2)
        f2 = world.geometry_poses(q2)
        # rotation of each shape frame (angle) moves its far points by radius * angle
        rel = np.einsum("ngji,ngjk->ngik", frames[:, :, :3, :3], f2[:, :, :3, :3])
        angle = np.arccos(np.clip((np.trace(rel, axis1=2, axis2=3) - 1) / 2, -1, 1))
        moved = np.linalg.norm(c2 - centres, axis=2) + radii[None, :] * angle
        per_cost = moved[ok].max(axis=1) / (step[ok] * robot.weights[k])
        worst = max(worst, float(per_cost.max()))
    return PRM_REPAIR_SAFETY * worst


@dataclass(frozen=True)
class Volume:
    """Where a changed obstacle is, as a sphere and an oriented box that both hold it."""

    centre: np.ndarray  # (3,) the sphere's, world
    radius: float
    box_centre: np.ndarray  # (3,) world
    rotation: np.ndarray  # (3, 3) columns: the box's axes in the world
    half: np.ndarray  # (3,) half extents

    @classmethod
    def of(cls, o: Obstacle) -> Volume:
        m = o.pose.matrix()
        rot, t = m[:3, :3], m[:3, 3]
        c, r = shape_sphere(o.shape)
        bc, h = shape_box(o.shape)
        return cls(rot @ c + t, float(r), rot @ bc + t, rot, np.asarray(h, dtype=float))

    def row(self) -> np.ndarray:
        """The compiled bounds' row (collision/kernels.py VOL_ROW floats)."""
        return np.concatenate(
            [self.centre, [self.radius], self.box_centre, self.rotation.ravel(), self.half]
        )


def clearances(world: World, vertices: np.ndarray, volumes: list[Volume]) -> np.ndarray:
    """Per vertex: the smallest lower bound, over robot shapes and changed obstacles, of the
    distance between the two (the largest of the sphere-sphere, sphere-box and box-sphere
    bounds; negative or 0 = they may touch)."""
    if not volumes or len(vertices) == 0:
        return np.full(len(vertices), np.inf)
    return world.shape_gaps(vertices, np.array([v.row() for v in volumes]))


def affected(
    world: World,
    vertices: np.ndarray,
    edges: np.ndarray,
    edge_costs: np.ndarray,
    obstacles: list[Obstacle],
    bound: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(vertex mask, edge mask) of what the changed obstacles (at their new poses) may touch."""
    gap = clearances(world, vertices, [Volume.of(o) for o in obstacles])
    vmask = gap <= 0.0
    if len(edges) == 0:
        return vmask, np.zeros(0, dtype=bool)
    g = np.maximum(gap, 0.0)
    emask = g[edges[:, 0]] + g[edges[:, 1]] <= bound * edge_costs
    return vmask, emask


@dataclass(frozen=True)
class RecheckReport:
    """What one `Roadmap.recheck` did."""

    vertices_checked: int
    vertices_dropped: int
    edges_checked: int
    edges_dropped: int
    complete: bool  # False when the stop fired: unchecked edges keep their state
    recheck_time_ms: float


def invalidate(
    graph: RoadmapGraph, vertex_mask: np.ndarray, edge_mask: np.ndarray | None, name: str
) -> tuple[int, int]:
    """Mark vertices (bool mask over the vertices), every edge touching them, and the edges in
    edge_mask as unknown. Returns (vertices, edges) now unknown."""
    n, m = graph.n, graph.m
    vm = np.asarray(vertex_mask, dtype=bool)
    if vm.shape != (n,):
        raise ValueError(f"{name}: vertex_mask must have shape ({n},), got {vm.shape}")
    em = vm[graph.eu[:m]] | vm[graph.ev[:m]]
    if edge_mask is not None:
        e = np.asarray(edge_mask, dtype=bool)
        if e.shape != (m,):
            raise ValueError(f"{name}: edge_mask must have shape ({m},), got {e.shape}")
        em |= e
    graph.vstate[:n][vm] = UNKNOWN
    graph.es[:m][em] = UNKNOWN
    graph.relabel()
    return int(np.count_nonzero(graph.vstate[:n] == UNKNOWN)), int(
        np.count_nonzero(graph.es[:m] == UNKNOWN)
    )


def recheck(
    graph: RoadmapGraph,
    probe: World,
    vertices: np.ndarray | None = None,
    edges: np.ndarray | None = None,
    stop: Stop | None = None,
) -> RecheckReport:
    """Re-validate the given vertex and edge indices (default: every unknown one) with the
    probe world; what passes becomes valid, what fails is deleted with its edges (indices are
    then renumbered, order kept)."""
    t0 = time.perf_counter()
    n, m = graph.n, graph.m
    vi = (
        np.flatnonzero(graph.vstate[:n] == UNKNOWN)
        if vertices is None
        else np.asarray(vertices, dtype=np.int64)
    )
    ei = np.flatnonzero(graph.es[:m] == UNKNOWN) if edges is None else np.asarray(edges, np.int64)
    drop_v = np.zeros(n, dtype=bool)
    if len(vi):
        ok = probe.validity(graph.V[vi], stop_at_first=False)
        graph.vstate[vi[ok]] = VALID
        drop_v[vi[~ok]] = True
    drop_e = np.zeros(m, dtype=bool)
    V = graph.V
    checked, complete = 0, True
    ei = ei[~(drop_v[graph.eu[ei]] | drop_v[graph.ev[ei]])]  # deleted with an end anyway
    c0, size = 0, PRM_RECHECK_FIRST
    while c0 < len(ei):
        if stop is not None and stop.reason() is not None:
            complete = False
            break
        batch = ei[c0 : c0 + size]
        c0 += len(batch)
        t = time.perf_counter()
        ok = probe.check_motions(V[graph.eu[batch]], V[graph.ev[batch]])
        ms = max((time.perf_counter() - t) * 1000.0, 1e-3)
        size = int(np.clip(len(batch) * PRM_RECHECK_BATCH_MS / ms, 1, PRM_RECHECK_BATCH))
        checked += len(batch)
        graph.es[batch[ok]] = VALID
        graph.es[batch[~ok]] = UNKNOWN
        drop_e[batch[~ok]] = True
    dropped_e = int(np.count_nonzero(drop_e | drop_v[graph.eu[:m]] | drop_v[graph.ev[:m]]))
    graph.compact(~drop_v, ~drop_e, relabel=True)
    return RecheckReport(
        vertices_checked=len(vi),
        vertices_dropped=int(np.count_nonzero(drop_v)),
        edges_checked=checked,
        edges_dropped=dropped_e,
        complete=complete,
        recheck_time_ms=(time.perf_counter() - t0) * 1000,
    )


def reject_motion(graph: RoadmapGraph, a: np.ndarray, b: np.ndarray) -> int:
    """Delete the edges between the vertices at a and b. Returns the number deleted."""
    n, m = graph.n, graph.m
    ia = np.flatnonzero(np.all(graph.V[:n] == a, axis=1))
    ib = np.flatnonzero(np.all(graph.V[:n] == b, axis=1))
    if len(ia) == 0 or len(ib) == 0:
        return 0  # a start or goal attachment: nothing stored to delete
    eu, ev = graph.eu[:m], graph.ev[:m]
    drop = (np.isin(eu, ia) & np.isin(ev, ib)) | (np.isin(eu, ib) & np.isin(ev, ia))
    if drop.any():
        graph.compact(np.ones(n, dtype=bool), ~drop, relabel=True)
    return int(drop.sum())
