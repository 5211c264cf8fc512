"""The paper's PRM (SamPP section 3.5): a native, multi-query probabilistic roadmap under
SamPP's weighted-L1 metric, bound to one world. Build once (`build`, `resume` after a stop,
`grow` to add samples), query many (`query`), repair after a scene change (`invalidate`,
`recheck`, `reject_motion`).

This module is the planner's face; the work lives beside it: graph.py (storage, neighbours,
components), build.py (the processing stage and thinning), query.py (connecting start and
goal, graph search), repair.py (what a change touches, invalidate and recheck) and arms.py
(the parameter set and the paper's arms).
"""

from __future__ import annotations

import logging
import time

import numpy as np

from metaplanner.planning.cancel import Stop
from metaplanner.planning.prm import query as query_stage
from metaplanner.planning.prm import repair
from metaplanner.planning.prm.build import Builder
from metaplanner.planning.prm.graph import UNKNOWN, VALID, RoadmapGraph
from metaplanner.planning.prm.params import PrmParams
from metaplanner.planning.prm.repair import RecheckReport
from metaplanner.planning.results import BuildReport, RawSolve, Status
from metaplanner.planning.world import World

__all__ = ["UNKNOWN", "VALID", "PrmParams", "RecheckReport", "Roadmap"]

log = logging.getLogger(__name__)


class Roadmap:
    """A multi-query PRM bound to one world (SamPP section 3.5). Build once, query many.

    Not thread-safe: one caller at a time; `vertices()` and `edges()` return copies. Vertex
    and edge indices stay fixed until the next build, grow, clean or recheck (which delete
    and renumber, keeping order)."""

    def __init__(self, world: World, params: PrmParams, name: str = "PRM") -> None:
        self.world = world
        self.name = name
        self.params = params
        self._graph = RoadmapGraph(world.metric)
        self._builder = Builder(self._graph, world)
        self.built = False
        #: scene version the map was built against (repair code updates it after a recheck)
        self.built_scene_version: int | None = None
        self.last_build: BuildReport | None = None

    @property
    def params(self) -> PrmParams:
        return self._params

    @params.setter
    def params(self, params: PrmParams) -> None:
        """New parameters (e.g. from the PRM tuner) apply to what is built from now on; the
        map is kept."""
        if not isinstance(params, PrmParams):
            raise TypeError(f"{self.name}: expected PrmParams, got {type(params).__name__}")
        self._params = params

    @property
    def samples_drawn(self) -> int:
        """Every sample drawn by this roadmap's builds and grows (valid or not)."""
        return self._builder.samples_drawn

    # -- processing stage --------------------------------------------------------------------
    def build(self, rng: np.random.Generator, stop: Stop) -> BuildReport:
        """The processing stage, from an empty map (section 3.5). Status SOLVED when it ended
        by its own criterion (connected, map-rate exam, max_samp_numb), else TIMEOUT or
        CANCELLED with the partial map kept: queries may use it, `resume` continues it,
        `built` stays False."""
        self._graph.clear()
        self._builder.start()
        self.built = False
        self.built_scene_version = self.world.scene_version
        return self.resume(rng, stop)

    def resume(self, rng: np.random.Generator, stop: Stop) -> BuildReport:
        """Continue a processing stage that its stop interrupted, with the same criteria and
        counts (max_samp_numb and the exam count the whole build). Builds when never built;
        returns at once when the build had ended."""
        if self._builder.phase is None:
            return self.build(rng, stop)
        t0 = time.perf_counter()
        before = self._builder.build_samples
        if self._builder.phase == "done":
            return self._report(Status.SOLVED, "already built", 0, t0, "resume")
        status, why = self._builder.run(rng, stop, self.params)
        if status == Status.SOLVED:
            self.built = True
        return self._report(status, why, self._builder.build_samples - before, t0, "build")

    def grow(self, rng: np.random.Generator, stop: Stop, samples: int) -> BuildReport:
        """Draw `samples` more samples and connect the valid ones to the existing map (the
        connection criterion, map-rate exam and max_samp_numb do not apply; clean_map_rate
        does). SOLVED when all were drawn."""
        if samples < 0:
            raise ValueError(f"{self.name}: samples must be >= 0, got {samples}")
        t0 = time.perf_counter()
        if self.built_scene_version is None:
            self.built_scene_version = self.world.scene_version
        status, why, drawn = (Status.SOLVED, "nothing to add", 0)
        if samples:
            status, why, drawn = self._builder.sample_loop(
                rng, stop, self.params, samples, f"{samples} samples added", building=False
            )
        return self._report(status, why, drawn, t0, "grow")

    def learn_path(self, path: np.ndarray) -> BuildReport:
        """Keep a path another planner found for a query this map could not connect (the
        experience roadmap of OMPL's Thunder, Coleman et al. 2015): its states join the map as
        new samples do, and its motions join the pieces it crosses, so the next query between
        them connects. Every state and motion is checked here, on this map's scene."""
        t0 = time.perf_counter()
        q = np.asarray(path, dtype=float)
        if q.ndim != 2 or len(q) == 0 or q.shape[1] != len(self.world.robot.lower):
            raise ValueError(f"{self.name}: a path of states of the robot's DOF, got {q.shape}")
        added = self._builder.add_path(q, self.params)
        return self._report(Status.SOLVED, f"{added} path states added", 0, t0, "learn")

    def _report(self, status: Status, why: str, drawn: int, t0: float, stage: str) -> BuildReport:
        ms = (time.perf_counter() - t0) * 1000
        g = self._graph
        self.last_build = BuildReport(
            status=status,
            vertices=g.n,
            edges=g.m,
            components=g.ncomp,
            samples=drawn,
            stop_reason=why,
            build_time_ms=ms,
        )
        log.debug(
            "%s: %s %s (%s) after %d samples: %d vertices, %d edges, %d components, %.1f ms",
            self.name, stage, status.value, why, drawn, g.n, g.m, g.ncomp, ms,
        )  # fmt: skip
        return self.last_build

    # -- query stage -------------------------------------------------------------------------
    def query(
        self, start: np.ndarray, goal: np.ndarray, rng: np.random.Generator, stop: Stop
    ) -> RawSolve:
        """Connect start and goal to a common component (nearest vertices first, at most
        query_conn_numb each, within max_conn_dist), then the shortest roadmap path between
        the two attachment vertices. Deterministic for a given map: rng is unused."""
        del rng
        return query_stage.query(self._graph, self.world, self.params, start, goal, stop, self.name)

    def solve(
        self, start: np.ndarray, goal: np.ndarray, rng: np.random.Generator, stop: Stop
    ) -> RawSolve:
        """Build (or resume a build cut short) unless built, then query."""
        if not self.built:
            rep = self.resume(rng, stop)
            if rep.status != Status.SOLVED:
                return RawSolve(
                    rep.status, message=f"{self.name}: roadmap build stopped: {rep.stop_reason}"
                )
        return self.query(start, goal, rng, stop)

    # -- local repair ------------------------------------------------------------------------
    def invalidate(
        self, vertex_mask: np.ndarray, edge_mask: np.ndarray | None = None
    ) -> tuple[int, int]:
        """Mark vertices (bool mask over `vertices()`), every edge touching them, and the edges
        in edge_mask (bool mask over `edges()`) as unknown: queries and new connections skip
        them until `recheck`. Returns (vertices, edges) now unknown."""
        return repair.invalidate(self._graph, vertex_mask, edge_mask, self.name)

    def recheck(
        self,
        vertices: np.ndarray | None = None,
        edges: np.ndarray | None = None,
        stop: Stop | None = None,
        world: World | None = None,
    ) -> RecheckReport:
        """Re-validate the given vertex and edge indices (default: every unknown one) with the
        world; what passes becomes valid, what fails is deleted with its edges (indices are
        then renumbered, order kept). An edge is usable only when both ends are valid too.

        `world` may be a probe holding only the obstacles that were added or moved since the
        map was last valid: what was valid can only have become invalid through those."""
        return repair.recheck(self._graph, world or self.world, vertices, edges, stop)

    def reject_motion(self, a: np.ndarray, b: np.ndarray) -> int:
        """Delete the edges between the vertices at a and b: a path through them passed the
        motion check but failed the dense re-check (SamPP's rule skips states), so queries must
        not return it again. Returns the number of edges deleted."""
        return repair.reject_motion(self._graph, a, b)

    # -- views for the dashboard -------------------------------------------------------------
    @property
    def vertex_count(self) -> int:
        return self._graph.n

    @property
    def edge_count(self) -> int:
        return self._graph.m

    @property
    def component_count(self) -> int:
        """Connected components among the valid vertices (usable edges only)."""
        return self._graph.ncomp

    def vertices(self) -> np.ndarray:
        """(vertex_count, dof) copy of every stored vertex."""
        return self._graph.V[: self._graph.n].copy()

    def edges(self) -> np.ndarray:
        """(edge_count, 2) copy of every stored edge's vertex indices."""
        g = self._graph
        return np.stack([g.eu[: g.m], g.ev[: g.m]], axis=1).astype(np.int64)

    def edge_costs(self) -> np.ndarray:
        """Weighted-L1 cost of each stored edge."""
        return self._graph.ec[: self._graph.m].copy()

    def vertex_valid(self) -> np.ndarray:
        """Bool per vertex: usable by queries (not marked unknown)."""
        return self._graph.vstate[: self._graph.n] == VALID

    def edge_valid(self) -> np.ndarray:
        """Bool per edge: usable by queries (edge and both ends valid)."""
        return self._graph.usable_edges()

    def memory_bytes(self) -> int:
        """Bytes held by the map's arrays (capacity included) and its query caches."""
        return self._graph.memory_bytes()
