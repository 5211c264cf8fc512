"""Online PRM parameter tuning from query outcomes (SamPP sections 3.5 and 6.6).

The paper: a denser roadmap (more PrmInitialStates) makes it likelier that start and goal
connect, but a large roadmap slows the query's graph search ("start with a rather low value;
if start and/or goal cannot be connected, increase it"; "a larger roadmap leads to longer
query response time"). So: connection failures densify, slow queries on a big map thin.

Tuned parameters (names as in the PRM arms' parameter set), in the order a densify tries
them, the one that decides a query's connection first: `query_conn_numb` (the vertices a
query tries to attach start and goal to; acts on the next query, and is skipped once it
reaches the map's size, where more attempts find no more vertices), `target_vertices` (the
map's target size: a ready map below it grows on cores its failed queries freed; from the
map's size up, since the start value is below any built map; first when the map is in
pieces, which more attempts cannot join, together with `max_conn_numb`), `max_conn_dist`
(PrmMaxConnDist: attachments and later edges), `max_conn_numb` (PrmMaxConnNumb, k: later
edges) and last `initial_states` (PrmInitialStates: read only when a map is built). The
tuner only proposes; the supervisor sends a change to the roadmap's worker, which applies it
to the live map (the target size stays with the supervisor, race/background.py), and keeps
feeding outcomes of queries on it. Only a query that failed to connect counts as a failure
(not a timeout, a map not ready, or a refused path).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

log = logging.getLogger(__name__)

Number = float | int

#: Parameters the tuner knows, and whether each is an integer.
TUNABLE: dict[str, bool] = {
    "query_conn_numb": True,
    "target_vertices": True,
    "max_conn_dist": False,
    "max_conn_numb": True,
    "initial_states": True,
}


@dataclass(frozen=True)
class QueryOutcome:
    """One roadmap query.

    connected: start and goal both reached a common component of the roadmap (False: the
    query failed to connect, whatever the reason). query_ms: the query's time [ms].
    vertices: roadmap vertices at query time. components: its connected components then (a
    map in pieces misses queries between them however many vertices a query tries).
    out_of_reach: the failure was a start or goal with no vertex within max_conn_dist (more
    vertices tried, or more links between them, cannot attach it).
    """

    connected: bool
    query_ms: float
    vertices: int
    components: int = 1
    out_of_reach: bool = False


@dataclass(frozen=True)
class TuningChange:
    """One parameter change: the values before and after, and why."""

    query_index: int  # outcomes observed when the change was made
    old: Mapping[str, Number] = field(hash=False)
    new: Mapping[str, Number] = field(hash=False)
    reason: str = ""

    def as_dict(self) -> dict:
        return {
            "query_index": self.query_index,
            "old": dict(self.old),
            "new": dict(self.new),
            "reason": self.reason,
        }


@dataclass(frozen=True)
class TunerConfig:
    """When and how much to change.

    window: outcomes considered per decision [queries]; cleared after every change (the
        evidence was about the old parameters).
    densify_failures: connection failures within the window that trigger a densify.
    slow_query_ms: a connected query slower than this is slow [ms].
    slow_fraction: thin when at least this share of the window's connected queries is slow
        (and the window holds at least min_observations)...
    large_map_vertices: ... and their median roadmap size is at least this [vertices].
    min_observations: outcomes needed before thinning.
    grow_factor: densify multiplies query_conn_numb, max_conn_dist or initial_states by this.
    shrink_factor: thinning multiplies query_conn_numb and initial_states by this and lowers
        max_conn_numb by 1.
    conn_numb_step: densify adds this to max_conn_numb.
    """

    window: int = 8
    densify_failures: int = 2
    slow_query_ms: float = 50.0
    slow_fraction: float = 0.5
    large_map_vertices: int = 200
    min_observations: int = 4
    grow_factor: float = 1.5
    shrink_factor: float = 0.75
    conn_numb_step: int = 2

    def __post_init__(self) -> None:
        if self.window < 1 or not 1 <= self.densify_failures <= self.window:
            raise ValueError("need window >= 1 and 1 <= densify_failures <= window")
        if not 1 <= self.min_observations <= self.window:
            raise ValueError("need 1 <= min_observations <= window")
        if not (self.grow_factor > 1.0 and 0.0 < self.shrink_factor < 1.0):
            raise ValueError("need grow_factor > 1 and 0 < shrink_factor < 1")
        if not 0.0 < self.slow_fraction <= 1.0 or self.slow_query_ms <= 0:
            raise ValueError("need 0 < slow_fraction <= 1 and slow_query_ms > 0")
        if self.conn_numb_step < 1:
            raise ValueError("conn_numb_step must be >= 1")


class PrmTuner:
    """Adapts PRM parameters from query outcomes; every change is logged and kept in
    `history`.

    initial: starting values of the parameters to tune (a subset of `TUNABLE`).
    bounds: inclusive (lo, hi) for each of them; values never leave these.
    Densify (>= densify_failures failures in the window): when most of them had no vertex
    within reach of start or goal, max_conn_dist x grow_factor first; when the map has several
    components, in turn from one densify to the next: target_vertices to the map's size x
    grow_factor with max_conn_numb + conn_numb_step, max_conn_dist x grow_factor,
    query_conn_numb x grow_factor, initial_states x grow_factor (always size and links first,
    a planar map with max_conn_dist 3 took 16 changes and connected none of 30 queries: its
    edges were too short to join its 297 pieces); else query_conn_numb x grow_factor while
    it is below the map's size (the window's largest), then target_vertices to the map's size
    x grow_factor, max_conn_dist x grow_factor, max_conn_numb + conn_numb_step and
    initial_states x grow_factor, the first that can still move. Thin (slow queries on a large map, no
    failure in the window): query_conn_numb, target_vertices and initial_states x
    shrink_factor and max_conn_numb - 1, but never back to a value at which connections
    failed (that floor is forgotten by `reset`).
    """

    def __init__(
        self,
        initial: Mapping[str, Number],
        bounds: Mapping[str, tuple[Number, Number]],
        config: TunerConfig | None = None,
    ) -> None:
        unknown = sorted(set(initial) - set(TUNABLE))
        if unknown or not initial:
            raise ValueError(
                f"unknown or no tunable parameter(s) {', '.join(unknown)}; valid: {', '.join(TUNABLE)}"
            )
        missing = sorted(set(initial) - set(bounds))
        if missing:
            raise ValueError(f"no bounds for {', '.join(missing)}")
        self.config = config or TunerConfig()
        self.bounds: dict[str, tuple[Number, Number]] = {}
        for name in initial:
            lo, hi = bounds[name]
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"{name}: bounds {bounds[name]!r} are not a finite lo <= hi")
            self.bounds[name] = (lo, hi)
            if not lo <= initial[name] <= hi:
                raise ValueError(f"{name}: initial {initial[name]!r} outside bounds [{lo}, {hi}]")
        self._params: dict[str, Number] = {k: self._typed(k, v) for k, v in initial.items()}
        self._window: deque[QueryOutcome] = deque(maxlen=self.config.window)
        self._floors: dict[str, Number] = {}
        self._observed = 0
        self._pieces_next = 0  # the densify step a map in pieces tries next (they rotate)
        self.history: list[TuningChange] = []

    @property
    def params(self) -> dict[str, Number]:
        """The current values (a copy)."""
        return dict(self._params)

    def reset(self) -> None:
        """Forget the window and the learned floors (e.g. after the scene changed)."""
        self._window.clear()
        self._floors.clear()

    def observe(self, outcome: QueryOutcome) -> TuningChange | None:
        """Take one query outcome; return the change it triggered, if any."""
        cfg = self.config
        self._observed += 1
        self._window.append(outcome)
        failures = sum(1 for o in self._window if not o.connected)
        if failures >= cfg.densify_failures:
            return self._densify(failures)
        connected = [o for o in self._window if o.connected]
        if failures == 0 and len(connected) >= cfg.min_observations:
            slow = [o for o in connected if o.query_ms > cfg.slow_query_ms]
            if len(slow) >= cfg.slow_fraction * len(connected):
                sizes = sorted(o.vertices for o in slow)
                median_v = sizes[len(sizes) // 2]
                if median_v >= cfg.large_map_vertices:
                    return self._thin(len(slow), len(connected), median_v)
        return None

    # -- moves ---------------------------------------------------------------------------

    def _densify(self, failures: int) -> TuningChange | None:
        cfg = self.config
        why = f"{failures} of the last {len(self._window)} queries failed to connect start or goal"
        size = max(o.vertices for o in self._window)
        widen = ("query_conn_numb", lambda v: v * cfg.grow_factor if v < size else v)
        grow = ("target_vertices", lambda v: max(v, size) * cfg.grow_factor)
        dist = ("max_conn_dist", lambda v: v * cfg.grow_factor)
        links = ("max_conn_numb", lambda v: v + cfg.conn_numb_step)
        initial = ("initial_states", lambda v: v * cfg.grow_factor)
        missed = [o for o in self._window if not o.connected]
        pieces = False
        if 2 * sum(o.out_of_reach for o in missed) > len(missed):  # nothing near start or goal
            steps = [(dist,), (grow,), (widen,), (links,), (initial,)]
        elif self._window[-1].components > 1:  # join the pieces: more vertices, more links,
            # longer links, in turn (each densify the next: what joins them is not known)
            pieces = True
            steps = [(grow, links), (dist,), (widen,), (initial,)]
            k = self._pieces_next % len(steps)
            steps = steps[k:] + steps[:k]
        else:
            steps = [(widen,), (grow,), (dist,), (links,), (initial,)]
        for i, step in enumerate(steps):
            changes: dict[str, Number] = {}
            for name, up in step:
                if name not in self._params:
                    continue
                old = self._params[name]
                new = self._clamp(name, up(old))
                if new != old:
                    if TUNABLE[name]:
                        self._floors[name] = max(self._floors.get(name, old + 1), old + 1)
                    changes[name] = new
            if changes:
                if pieces:
                    self._pieces_next += i + 1
                return self._apply(changes, f"{why}: densify")
        return self._at_bounds(f"{why}, but every densifying parameter is at its upper bound")

    def _thin(self, slow: int, connected: int, median_v: int) -> TuningChange | None:
        cfg = self.config
        why = (
            f"{slow} of the last {connected} connected queries took over {cfg.slow_query_ms:g} ms "
            f"on a roadmap of median {median_v} vertices"
        )
        changes: dict[str, Number] = {}
        for name, down in (
            ("query_conn_numb", lambda v: v * cfg.shrink_factor),
            ("target_vertices", lambda v: v * cfg.shrink_factor),
            ("initial_states", lambda v: v * cfg.shrink_factor),
            ("max_conn_numb", lambda v: v - 1),
        ):
            if name not in self._params:
                continue
            old = self._params[name]
            new = self._clamp(name, down(old))
            new = max(new, self._floors.get(name, new))
            if new < old:
                changes[name] = new
        if not changes:
            return self._at_bounds(f"{why}, but the thinning parameters are at their floors")
        return self._apply(changes, f"{why}: thin")

    def _apply(self, changes: dict[str, Number], reason: str) -> TuningChange:
        old = dict(self._params)
        self._params.update(changes)
        detail = ", ".join(f"{k} {old[k]:g} -> {v:g}" for k, v in changes.items())
        change = TuningChange(
            self._observed,
            MappingProxyType(old),
            MappingProxyType(dict(self._params)),
            f"{reason} ({detail})",
        )
        self.history.append(change)
        self._window.clear()
        log.info("PRM tuner: %s", change.reason)
        return change

    def _at_bounds(self, reason: str) -> None:
        log.info("PRM tuner: no change: %s", reason)
        self._window.clear()
        return None

    def _clamp(self, name: str, value: float) -> Number:
        lo, hi = self.bounds[name]
        v = min(max(value, lo), hi)
        if TUNABLE[name]:
            # Move by at least one whole unit, without leaving the bounds.
            old = self._params[name]
            r = round(v)
            if r == old and v != old:
                r = old + (1 if v > old else -1)
            return int(min(max(r, math.ceil(lo)), math.floor(hi)))
        return float(v)

    @staticmethod
    def _typed(name: str, value: Number) -> Number:
        return round(value) if TUNABLE[name] else float(value)
