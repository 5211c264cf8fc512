"""The roadmap's query stage (SamPP section 3.5): connect start and goal, nearest vertex
first, to a common component, then Dijkstra on the weighted-L1 edge costs. Deterministic for
a given map: no randomness.

After a scene change the edges it may touch are unknown until the repair re-checks them
(planning/prm/repair.py). When the checked part of the map cannot connect start and goal,
the query tries the whole map as Lazy PRM does (Bohlin & Kavraki 2000): the shortest path
over checked and unknown edges, its unknown edges checked in one batch, the free ones valid
from then on, the blocked ones avoided by the next try (PRM_LAZY_ROUNDS tries). On
vishard10's arm a wall moving 10 cm leaves every edge unknown (a long edge of a 10-joint arm
sweeps far), so until its repair the map answered nothing."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from metaplanner.constants import (
    PRM_LAZY_ROUNDS,
    PRM_SAME_STATE,
    PRM_SEARCH_SLACK,
    PRM_SEARCH_WIDENINGS,
)
from metaplanner.planning.cancel import Stop
from metaplanner.planning.prm.graph import VALID, RoadmapGraph
from metaplanner.planning.prm.params import PrmParams
from metaplanner.planning.results import RawSolve, Status
from metaplanner.planning.world import World

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix

#: How a query's message begins when start or goal had no vertex within max_conn_dist (the
#: PRM tuner widens the distance first for these: more vertices tried or kept cannot help).
OUT_OF_REACH = "no roadmap vertex within max_conn_dist="


def query(
    graph: RoadmapGraph,
    world: World,
    params: PrmParams,
    start: np.ndarray,
    goal: np.ndarray,
    stop: Stop,
    name: str,
) -> RawSolve:
    """Connect start and goal to a common component (nearest vertices first, at most
    query_conn_numb each, within max_conn_dist), then the shortest roadmap path between the
    two attachment vertices."""
    robot = world.robot
    lo, hi = np.asarray(robot.lower, dtype=float), np.asarray(robot.upper, dtype=float)
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    for end, q in (("start", start), ("goal", goal)):
        if q.shape != lo.shape or not np.all((q >= lo - 1e-12) & (q <= hi + 1e-12)):
            return RawSolve(Status.OUT_OF_BOUNDS, message=f"{name}: {end} is out of bounds")
    ok = world.validity(np.stack([start, goal]), stop_at_first=False)  # one batch
    if not ok[0]:
        return RawSolve(Status.START_IN_COLLISION, message=f"{name}: start is invalid")
    if not ok[1]:
        return RawSolve(Status.GOAL_IN_COLLISION, message=f"{name}: goal is invalid")
    if graph.valid_count() <= 0:
        return RawSolve(
            Status.INFEASIBLE, message=f"{name}: the roadmap has no valid vertex (build it first)"
        )
    roots = graph.component_roots()
    kq, radius = params.query_conn_numb, params.max_conn_dist * world.metric.min_cost
    cand = {"start": graph.nearest(start, kq, radius), "goal": graph.nearest(goal, kq, radius)}
    for end, (idx, _) in cand.items():
        if len(idx) == 0:
            return RawSolve(
                Status.INFEASIBLE,
                message=f"{name}: {OUT_OF_REACH}{params.max_conn_dist:g} steps of the {end}",
            )
    V, check = graph.V, world.check_motion
    # each attachment is checked in the direction the path travels it
    motion: dict[str, Callable[[int], bool]] = {
        "start": lambda v: check(start, V[v]),
        "goal": lambda v: check(V[v], goal),
    }
    if graph.unknown_edges().any():
        # edges await their re-check: attach by the components the map would have were they
        # free (one attachment each, usually), and check the unknown edges of the path found;
        # blocked, the exhaustive attachment on the checked part follows
        found = _attach(cand, motion, graph.lazy_graph()[1], stop, name)
        if isinstance(found, RawSolve):
            return found
        ends, _, common = found
        if common >= 0:
            s, g = ends["start"][common], ends["goal"][common]
            if roots[s] == roots[g]:  # joined by checked edges already
                return _shortest(graph, world, s, g, start, goal, stop, name)
            lazy = _lazy(graph, world, {"start": {0: s}, "goal": {0: g}}, stop, name)
            if isinstance(lazy, RawSolve):
                return lazy
            if lazy is not None:
                return RawSolve(Status.SOLVED, _states(graph, world, lazy, start, goal))
            roots = graph.component_roots()  # (the edges it checked free joined theirs)
    found = _attach(cand, motion, roots, stop, name)
    if isinstance(found, RawSolve):
        return found
    attached, pos, common = found
    if common < 0 and (lazy := _lazy(graph, world, attached, stop, name)) is not None:
        if isinstance(lazy, RawSolve):
            return lazy
        return RawSolve(Status.SOLVED, _states(graph, world, lazy, start, goal))
    if common < 0:
        ns, ng = len(attached["start"]), len(attached["goal"])
        return RawSolve(
            Status.INFEASIBLE,
            message=(
                f"{name}: start reaches {ns} component(s), goal {ng}, none shared "
                f"(tried {pos['start']} + {pos['goal']} vertices within {params.max_conn_dist:g} steps)"
            ),
        )
    return _shortest(
        graph, world, attached["start"][common], attached["goal"][common], start, goal, stop, name
    )


def _shortest(
    graph: RoadmapGraph,
    world: World,
    s: int,
    g: int,
    start: np.ndarray,
    goal: np.ndarray,
    stop: Stop,
    name: str,
) -> RawSolve:
    """The path start, the shortest checked roadmap path from vertex s to vertex g, goal."""
    if (why := stop.reason()) is not None:
        return RawSolve(why, message=f"{name}: stopped before the graph search")
    return RawSolve(Status.SOLVED, _states(graph, world, shortest(graph, s, g, name), start, goal))


def _attach(
    cand: dict[str, tuple[np.ndarray, np.ndarray]],
    motion: dict[str, Callable[[int], bool]],
    labels: np.ndarray,
    stop: Stop,
    name: str,
) -> tuple[dict[str, dict[int, int]], dict[str, int], int] | RawSolve:
    """Start and goal to their candidate vertices, nearest first and alternating, one
    attachment per component (by `labels`), until a component holds both. Returns the
    attachments (end -> component -> vertex), how many candidates each end tried, and the
    common component (-1: none); a RawSolve when stopped."""
    attached: dict[str, dict[int, int]] = {"start": {}, "goal": {}}
    pos = {"start": 0, "goal": 0}
    common = -1
    while common < 0 and (
        pos["start"] < len(cand["start"][0]) or pos["goal"] < len(cand["goal"][0])
    ):
        for end, other in (("start", "goal"), ("goal", "start")):
            idx, dist = cand[end]
            i = pos[end]
            if i >= len(idx):
                continue
            if (why := stop.reason()) is not None:
                return RawSolve(why, message=f"{name}: stopped while connecting the {end}")
            pos[end] = i + 1
            v, c = int(idx[i]), int(labels[idx[i]])
            if c in attached[end]:
                continue
            if dist[i] <= PRM_SAME_STATE or motion[end](v):
                attached[end][c] = v
                if c in attached[other]:
                    common = c
                    break
    return attached, pos, common


def _states(
    graph: RoadmapGraph, world: World, nodes: np.ndarray, start: np.ndarray, goal: np.ndarray
) -> np.ndarray:
    """start, the path's vertices, goal: repeated states once."""
    metric = world.metric
    states = [start]
    for s in graph.V[nodes]:
        if metric.distance(states[-1], s) > PRM_SAME_STATE:
            states.append(s)
    if metric.distance(states[-1], goal) > PRM_SAME_STATE or len(states) == 1:
        states.append(goal)
    else:
        states[-1] = goal
    return np.array(states)


def _lazy(
    graph: RoadmapGraph,
    world: World,
    attached: dict[str, dict[int, int]],
    stop: Stop,
    name: str,
) -> np.ndarray | RawSolve | None:
    """Vertex indices of a path between an attachment of the start and one of the goal over
    checked and unknown edges, its unknown edges now checked free (see the module's
    docstring); a RawSolve when stopped; None when there is none within PRM_LAZY_ROUNDS."""
    from scipy.sparse.csgraph import connected_components

    unknown = graph.unknown_edges()
    if not unknown.any() or not attached["start"] or not attached["goal"]:
        return None
    m, V = graph.m, graph.V
    eu, ev = graph.eu[:m], graph.ev[:m]
    tried = graph.usable_edges() | unknown  # (validating an edge keeps it in)
    blocked = np.zeros(m, dtype=bool)
    for _ in range(PRM_LAZY_ROUNDS):
        usable = tried & ~blocked
        if blocked.any():
            csr = graph.edge_graph(usable)
            labels = connected_components(csr, directed=False)[1]
        else:  # the first round: the map's own
            csr, labels = graph.lazy_graph()
        ends = [
            (s, g)
            for s in attached["start"].values()
            for g in attached["goal"].values()
            if labels[s] == labels[g]
        ]
        if not ends:
            return None
        nodes = shortest(graph, *ends[0], name, csr)
        steps = []  # (edge, from, to) of the path's unknown edges, in the path's direction
        for a, b in itertools.pairwise(nodes.tolist()):
            between = usable & (((eu == a) & (ev == b)) | ((eu == b) & (ev == a)))
            j = int(np.flatnonzero(between)[np.argmin(graph.ec[:m][between])])
            if graph.es[j] != VALID:
                steps.append((j, a, b))
        if (why := stop.reason()) is not None:
            return RawSolve(why, message=f"{name}: stopped while checking unknown edges")
        if not steps:
            return nodes
        j, a, b = (np.asarray(x) for x in zip(*steps, strict=True))
        free = world.check_motions(V[a], V[b])
        for k in j[free].tolist():
            graph.validate_edge(k)
        if free.all():
            return nodes
        blocked[j[~free]] = True
    return None


def shortest(
    graph: RoadmapGraph, s: int, g: int, name: str, csr: csr_matrix | None = None
) -> np.ndarray:
    """Vertex indices of a shortest path s -> g (same component of csr, by default the usable
    edges): Dijkstra bounded to PRM_SEARCH_SLACK x the weighted-L1 distance (a lower bound of
    the path cost), widened until g is reached; a bounded search is exact for what it
    reaches."""
    from scipy.sparse.csgraph import dijkstra

    if s == g:
        return np.array([s])
    if csr is None:
        csr = graph.search_graph()
    limit = PRM_SEARCH_SLACK * graph.metric.distance(graph.V[s], graph.V[g]) + 1e-9
    for _ in range(PRM_SEARCH_WIDENINGS):
        dist, pred = dijkstra(csr, directed=True, indices=s, return_predecessors=True, limit=limit)
        if np.isfinite(dist[g]):
            break
        limit *= 2.0
    else:
        dist, pred = dijkstra(csr, directed=True, indices=s, return_predecessors=True)
    out = [g]
    while out[-1] != s:
        out.append(int(pred[out[-1]]))
        if out[-1] < 0:
            raise RuntimeError(f"{name}: component labels and graph disagree")
    return np.array(out[::-1])
