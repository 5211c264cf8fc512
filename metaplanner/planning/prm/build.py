"""The roadmap's processing stage (SamPP section 3.5): sample PrmInitialStates valid states,
connect each to its PrmMaxConnNumb nearest neighbours within PrmMaxConnDist, then add
samples, each connected the same way, until every initial state is in one component, or the
map-rate exam (PrmMapRateExam) sees the number of components unchanged, or PrmMaxSampNumb
samples were drawn, or the stop fires. Every PrmCleanMapRate samples, states still
unconnected are deleted (thinning).

Motions are checked with `world.check_motions` (SamPP's rule; its checked states are the
same from either end, so one check covers an edge travelled both ways). A build that its stop
interrupts keeps its progress: `run` continues from the same phase, pair and counts.
"""

from __future__ import annotations

import itertools

import numpy as np

from metaplanner.constants import PRM_CONNECT_BATCH, PRM_SAME_STATE, PRM_SAMPLE_BATCH
from metaplanner.planning.cancel import Stop
from metaplanner.planning.prm.graph import RoadmapGraph
from metaplanner.planning.prm.params import PrmParams
from metaplanner.planning.results import Status
from metaplanner.planning.world import World


class Builder:
    """The progress of one processing stage on a graph: its phase ("sample", "connect",
    "grow", "done"; None before any build), its sample counts and the initial pairs left."""

    def __init__(self, graph: RoadmapGraph, world: World) -> None:
        self.graph = graph
        self.world = world
        self.samples_drawn = 0  # every sample ever drawn, across builds and grows
        self.reset()

    def reset(self) -> None:
        self.phase: str | None = None
        self.build_samples = 0  # samples of this build (max_samp_numb counts these)
        self._proc_samples = 0  # processing samples (the exam and the clean count these)
        self._exam_last: int | None = None
        self._limit_reason = ""
        self._pairs: np.ndarray | None = None
        self._pairs_n = 0
        self._pair_pos = 0

    def start(self) -> None:
        self.reset()
        self.phase = "sample"

    def run(self, rng: np.random.Generator, stop: Stop, params: PrmParams) -> tuple[Status, str]:
        """Continue the build to its end or to the stop. SOLVED when it ended by its own
        criterion (then phase is "done")."""
        status, why = self._run(rng, stop, params)
        if status == Status.SOLVED:
            self.phase = "done"
        return status, why

    def _run(self, rng: np.random.Generator, stop: Stop, params: PrmParams) -> tuple[Status, str]:
        limit = params.max_samp_numb
        if self.phase == "sample":
            stopped = self._sample_initial(rng, stop, params, limit)
            if stopped is not None:
                return stopped
            self.phase = "connect"
        if self.phase == "connect":
            stopped = self._connect_initial(stop, params)
            if stopped is not None:
                return stopped
            self.phase = "grow"
        if self._limit_reason:  # the sample limit ended the initial sampling
            return Status.SOLVED, self._limit_reason
        left = limit - self.build_samples if limit else 0
        if limit and left <= 0:
            return Status.SOLVED, f"max_samp_numb={limit} reached"
        status, why, _ = self.sample_loop(
            rng, stop, params, left, f"max_samp_numb={limit} reached", building=True
        )
        return status, why

    def _draw(self, rng: np.random.Generator, size: int) -> tuple[np.ndarray, np.ndarray]:
        robot = self.world.robot
        lo, hi = np.asarray(robot.lower, dtype=float), np.asarray(robot.upper, dtype=float)
        q = rng.uniform(lo, hi, (size, len(lo)))
        return q, self.world.validity(q, stop_at_first=False)

    def _count(self, samples: int, building: bool) -> None:
        self.samples_drawn += samples
        if building:
            self.build_samples += samples

    def _sample_initial(
        self, rng: np.random.Generator, stop: Stop, params: PrmParams, limit: int
    ) -> tuple[Status, str] | None:
        """Sample the initial states (valid ones only). None when done or cut short by
        max_samp_numb (then _limit_reason is set); else the stop's status."""
        g, need = self.graph, params.initial_states
        while g.n < need:
            if (why := stop.reason()) is not None:
                return why, f"stopped while sampling initial states ({g.n}/{need})"
            if limit and self.build_samples >= limit:
                self._limit_reason = (
                    f"max_samp_numb={limit} reached while sampling initial states ({g.n}/{need})"
                )
                return None
            size = min(PRM_SAMPLE_BATCH, limit - self.build_samples) if limit else PRM_SAMPLE_BATCH
            q, ok = self._draw(rng, size)
            good = np.flatnonzero(ok)[: need - g.n]
            self._count(int(good[-1]) + 1 if len(good) == need - g.n else size, True)
            if len(good):
                g.add_vertices(q[good], initial=True)
        return None

    def _connect_initial(self, stop: Stop, params: PrmParams) -> tuple[Status, str] | None:
        """Connect each initial state to its k nearest (each pair once, in index order).
        None when done; else the stop's status (a resume goes on from the same pair)."""
        g = self.graph
        n, radius = g.n, self._radius(params)
        if self._pairs is None or self._pairs_n != n:  # (again if the map changed meanwhile)
            self._pairs, self._pairs_n = g.neighbour_pairs(params.max_conn_numb, radius), n
            self._pair_pos = 0
        metric, pairs = self.world.metric, self._pairs
        while self._pair_pos < len(pairs):
            if (why := stop.reason()) is not None:
                return why, "stopped while connecting the initial states"
            batch = pairs[self._pair_pos : self._pair_pos + PRM_CONNECT_BATCH]
            self._pair_pos += len(batch)
            u, v = np.divmod(batch, n)
            cost = metric.distances(g.V[u], g.V[v]) if len(u) else np.zeros(0)
            near = (cost > PRM_SAME_STATE) & (cost <= radius)
            u, v, cost = u[near], v[near], cost[near]
            ok = self.world.check_motions(g.V[u], g.V[v]) if len(u) else np.zeros(0, dtype=bool)
            for a, b, c in zip(u[ok].tolist(), v[ok].tolist(), cost[ok].tolist(), strict=True):
                g.add_edge(a, b, c)
        self._pairs = np.zeros(0, dtype=np.int64)
        return None

    def _radius(self, params: PrmParams) -> float:
        return params.max_conn_dist * self.world.metric.min_cost  # weighted L1

    def sample_loop(
        self,
        rng: np.random.Generator,
        stop: Stop,
        params: PrmParams,
        limit: int,
        limit_reason: str,
        building: bool,
    ) -> tuple[Status, str, int]:
        """Draw samples (batched) and connect the valid ones until `limit` were drawn (0 = no
        limit) or, when building, all initial states are connected or the map-rate exam
        sees no change. Returns (status, reason, samples drawn)."""
        g = self.graph
        k, clean = params.max_conn_numb, params.clean_map_rate
        exam = params.map_rate_exam if building else 0
        counted = self._proc_samples if building else 0  # the exam and clean count these
        if building and self._exam_last is None:
            self._exam_last = g.init_comps
        drawn = 0

        def connected() -> bool:
            return building and g.init_alive > 0 and g.init_comps <= 1

        if connected():
            return Status.SOLVED, "all initial states connected", 0
        while True:
            if limit and drawn >= limit:
                return Status.SOLVED, limit_reason, drawn
            if (why := stop.reason()) is not None:
                return why, f"stopped after {drawn} samples", drawn
            size = min(PRM_SAMPLE_BATCH, limit - drawn) if limit else PRM_SAMPLE_BATCH
            q, ok = self._draw(rng, size)
            for j in range(size):
                drawn += 1
                counted += 1
                self._count(1, building)
                if building:
                    self._proc_samples = counted
                if ok[j]:
                    self._connect_new(q[j], k, self._radius(params))
                if clean and counted % clean == 0:
                    g.drop_unconnected()
                if connected():
                    return Status.SOLVED, "all initial states connected", drawn
                if exam and counted % exam == 0:
                    if g.init_comps == self._exam_last:
                        return (
                            Status.SOLVED,
                            f"map-rate exam: {g.init_comps} component(s) holding initial "
                            f"states, unchanged over {exam} samples",
                            drawn,
                        )
                    self._exam_last = g.init_comps
                if (why := stop.reason()) is not None:
                    return why, f"stopped after {drawn} samples", drawn

    def add_path(self, path: np.ndarray, params: PrmParams) -> int:
        """Each valid state of a path becomes a vertex connected as a new sample is, and each
        motion between consecutive ones that checks free joins them where nothing else did.
        Returns the vertices added."""
        g, radius = self.graph, self._radius(params)
        ok = self.world.validity(path, stop_at_first=False)
        index = [self._connect_new(q, params.max_conn_numb, radius) for q in path[ok]]
        pairs = [(u, v) for u, v in itertools.pairwise(index) if not g.same_component(u, v)]
        if pairs:
            u, v = (np.asarray(x) for x in zip(*pairs, strict=True))
            free = self.world.check_motions(g.V[u], g.V[v])
            cost = self.world.metric.distances(g.V[u], g.V[v])
            for a, b, c in zip(
                u[free].tolist(), v[free].tolist(), cost[free].tolist(), strict=True
            ):
                if not g.same_component(a, b):
                    g.add_edge(a, b, c)
        return len(index)

    def _connect_new(self, q: np.ndarray, k: int, radius: float) -> int:
        """Add a valid state and an edge to each of its k nearest vertices it can reach."""
        g = self.graph
        idx, dist = g.nearest(q, k, radius)
        i = g.add_vertices(q[None, :], initial=False)
        keep = dist > PRM_SAME_STATE
        idx, dist = idx[keep], dist[keep]
        if len(idx):  # all k candidate edges in one batched check
            ok = self.world.check_motions(g.V[idx], np.broadcast_to(q, (len(idx), len(q))))
            for j, d in zip(idx[ok].tolist(), dist[ok].tolist(), strict=True):
                g.add_edge(j, i, d)
        return i
