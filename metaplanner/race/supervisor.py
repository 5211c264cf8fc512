"""The supervisor: OR-races of planner arms on worker processes (SamPP section 6).

Its public API (plan, update_scene, call, snapshot, observe, add_worker ...) and the events
that drive its state. The parts it drives each have a module: races.py (one race, from a query
to its reply and its record in the statistics: read this one first), slots.py (the worker
slots: spawn, respawn, jobs in flight), background.py (the roadmap on slot 0 and its tuner),
decisions.py (the policies' decisions, drawn ahead when they are expensive), events.py (the
observer events), latency.py (what the race costs, per stage), wire.py (the typed messages to
and from workers).

Its state changes one event at a time (a query, a worker's message, a death, a scene update, a
call, the clock), handled by the thread that brings it under one lock (combiner.py): a query
is dispatched on the Zenoh callback thread that received it, a result handled on the pipe
reader that read it, with no hand-over to another thread in between. A ticker thread brings
the clock (race deadlines, respawns, idle roadmap work).
"""

from __future__ import annotations

import logging
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import numpy as np

from metaplanner.constants import (
    RACE_DEFAULT_ARMS,
    RACE_DEFAULT_ROADMAP_ARM,
    RACE_LATENCY_WINDOW,
    RACE_MAX_DEADLINE_MS,
    RACE_MAX_QUEUED,
    RACE_MAX_WORKER_DEATHS,
    RACE_STALE_RESTART_S,
    ROADMAP_GROW_CHUNK_MS,
    ROADMAP_GROW_SAMPLES,
    ROADMAP_IDLE_DELAY_S,
    ROADMAP_MAX_VERTICES,
    SUPERVISOR_SWITCH_INTERVAL_S,
    SUPERVISOR_TICK_S,
    WORKER_NICE,
)
from metaplanner.model.scene import Mutation, SceneError
from metaplanner.model.schema import mutation_to_spec, obstacle_to_spec
from metaplanner.planning.results import Status
from metaplanner.policies.allocation import make_policy
from metaplanner.policies.statistics import TimeToSolutionStats
from metaplanner.race import wire
from metaplanner.race.background import Background
from metaplanner.race.combiner import Clock, Combiner
from metaplanner.race.decisions import Decisions, cost_summary
from metaplanner.race.environment import EnvironmentFactory
from metaplanner.race.events import Observer, Observers
from metaplanner.race.latency import Latencies
from metaplanner.race.pool import local_workers
from metaplanner.race.races import Races
from metaplanner.race.reports import WorkerReports
from metaplanner.race.requests import PlanReply, PlanRequest
from metaplanner.race.slots import Slots, WorkerFactory

__all__ = ["PlanReply", "PlanRequest", "Supervisor", "SupervisorConfig", "WorkerFactory"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SupervisorConfig:
    """scenario: built-in name or file. workers: worker processes (cores). policy: the default
    allocation policy (policies.allocation.make_policy). arms: single-query arms the policy
    may choose. roadmap_arm: the background PRM arm (None: no roadmap). grow_chunk_ms: budget
    of one background roadmap job [ms]. grow_samples: samples per growth job once built.
    max_roadmap_vertices: the map's growth stops at this size (held by its worker).
    tune_prm: run the PRM tuner. keep_paths: the map keeps the paths other arms found for
    queries it missed (race/background.py; off: the map holds only its own samples).
    max_queued: plan requests that may wait at once (more are answered busy). max_deadline_ms:
    the longest deadline a request may ask for (longer ones are invalid_request).
    reachability: answer unreachable queries `infeasible` from the scene's grid at resolution
    (race/reachability.py; robots whose grid is small). restart_stale_s: a scene change
    restarts a race's round that has run this long on an older scene (doubling per restart;
    inf: never, jobs finish against the scene they started on). worker_nice: niceness the
    local workers add once ready (0: the supervisor's own priority). share_cores: while
    queries wait, each race gets one core and races run side by side (False: one race at a
    time on every core; race/races.py step 1)."""

    scenario: str
    workers: int = 2
    policy: str = "adaptive"
    arms: tuple[str, ...] = RACE_DEFAULT_ARMS
    roadmap_arm: str | None = RACE_DEFAULT_ROADMAP_ARM
    roadmap_params: tuple[tuple[str, Any], ...] = ()
    grow_chunk_ms: float = ROADMAP_GROW_CHUNK_MS
    grow_samples: int = ROADMAP_GROW_SAMPLES
    max_roadmap_vertices: int = ROADMAP_MAX_VERTICES
    tune_prm: bool = True
    keep_paths: bool = True
    seed: int = 0
    max_queued: int = RACE_MAX_QUEUED
    max_deadline_ms: float = RACE_MAX_DEADLINE_MS
    reachability: bool = True
    restart_stale_s: float = RACE_STALE_RESTART_S
    worker_nice: int = WORKER_NICE
    share_cores: bool = True

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError("workers must be >= 1")
        if self.max_queued < 1:
            raise ValueError("max_queued must be >= 1")
        if not self.max_deadline_ms > 0:
            raise ValueError("max_deadline_ms must be > 0")
        if not 0 <= self.worker_nice <= 19:
            raise ValueError("worker_nice must be in [0, 19]")
        if not self.restart_stale_s > 0:  # NaN too
            raise ValueError("restart_stale_s must be > 0 (inf: never)")
        if not self.arms and self.roadmap_arm is None:
            raise ValueError("a supervisor needs arms or a roadmap arm")


class Supervisor:
    """environment: how a process loads the scenario, its collision world and the arms
    (app.race_environment; workers call it too). worker_factory: how a slot gets its worker
    (default: a local process per slot). Build it through app.supervisor(config)."""

    def __init__(
        self,
        config: SupervisorConfig,
        environment: EnvironmentFactory,
        worker_factory: WorkerFactory | None = None,
    ) -> None:
        self.config = config
        self.env = environment(config.scenario)
        self.scenario = self.env.scenario
        self.scene = self.scenario.scene()
        self.world = self.env.world_for(self.scene)
        registry = self.env.registry
        for a in config.arms:
            registry.get(a)  # unknown arms fail here, with the valid names
        if config.roadmap_arm:
            registry.get(config.roadmap_arm)
        self.context = self.scenario.name
        self.stats = TimeToSolutionStats()
        self._decisions = Decisions(self.stats, config.seed)
        self._rng = np.random.default_rng(config.seed)
        self._combiner = Combiner(self._handle, self._schedule)
        self._observers = Observers()
        self.counters = {
            "queries": 0,
            "replies": 0,
            "errors": 0,
            "respawns": 0,
            "rejected_paths": 0,
            "races": 0,
        }
        self.latencies = Latencies(RACE_LATENCY_WINDOW)
        self.cancel_latency_ms: deque[float] = self.latencies.series["cancel"]
        self.overhead_ms: deque[float] = self.latencies.series["overhead"]
        self.worker_deaths: deque[dict[str, Any]] = deque(maxlen=RACE_MAX_WORKER_DEATHS)
        self._slots = Slots(
            config.workers,
            worker_factory or local_workers(environment, config.worker_nice),
            self._init_message,
            self._on_worker_message,
            self._on_worker_death,
            self._observers,
        )
        self._background = Background(
            config.roadmap_arm,
            dict(config.roadmap_params),
            registry,
            tune=config.tune_prm,
            keep_paths=config.keep_paths,
            chunk_ms=config.grow_chunk_ms,
            samples=config.grow_samples,
            max_vertices=config.max_roadmap_vertices,
            slots=self._slots,
            observers=self._observers,
            rng=self._rng,
        )
        self._races = Races(
            arms=config.arms,
            context=self.context,
            default_policy=make_policy(config.policy),
            world=self.world,
            scene=self.scene,
            decisions=self._decisions,
            slots=self._slots,
            background=self._background,
            observers=self._observers,
            combiner=self._combiner,
            rng=self._rng,
            counters=self.counters,
            latencies=self.latencies,
            max_queued=config.max_queued,
            max_deadline_ms=config.max_deadline_ms,
            reachability=config.reachability,
            restart_stale_s=config.restart_stale_s,
            share_cores=config.share_cores,
        )
        self._reports = WorkerReports(
            self._slots,
            self._background,
            self._races,
            self._observers,
            self.latencies,
            self.counters,
            self.worker_deaths,
        )
        self._clock = Clock(self._combiner.submit, SUPERVISOR_TICK_S)
        self._stopped = False  # set by the stop event: later events are refused
        self._started = False

    # -- what the parts own, read through the supervisor -----------------------------------
    @property
    def default_policy(self) -> Any:
        return self._races.default_policy

    @property
    def roadmap_info(self) -> dict[str, Any]:
        return self._background.info

    @property
    def decision_costs_ms(self) -> list[tuple[float, float]]:
        """(wall, CPU) [ms] of the latest decisions drawn ahead (race/decisions.py)."""
        return list(self._decisions.ahead_costs)

    @property
    def roadmap_params(self) -> dict[str, Any]:
        return self._background.params

    @property
    def tuner(self) -> Any:
        return self._background.tuner

    # -- public API (any thread) -----------------------------------------------------------
    def start(self, wait_ready: float = 60.0) -> Supervisor:
        """Spawn the workers and start the clock; wait until every worker is ready. Sets this
        process's interpreter switch interval (SUPERVISOR_SWITCH_INTERVAL_S)."""
        sys.setswitchinterval(SUPERVISOR_SWITCH_INTERVAL_S)
        self._started = True
        self._combiner.submit(("spawn",))
        self._clock.start()
        if wait_ready:
            try:
                self.wait_ready(wait_ready)
            except BaseException:
                self.close()
                raise
        return self

    def wait_ready(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not all(s.ready for s in self._slots.slots):
            if time.monotonic() > end:
                raise TimeoutError("workers did not become ready")
            time.sleep(0.02)

    def plan(self, req: PlanRequest) -> Future:
        """Queue a query (its race starts at once if none runs); the future resolves to exactly
        one PlanReply. Never blocks."""
        fut: Future = Future()
        self._combiner.submit(("plan", req, fut, time.perf_counter()))
        return fut

    def update_scene(self, mutations: Iterable[Mutation]) -> Future:
        """Apply mutations atomically (one event of the supervisor's state); resolves to the
        new scene version, or raises SceneError."""
        fut: Future = Future()
        self._combiner.submit(("scene", list(mutations), fut))
        return fut

    def call(self, fn: Callable[[], Any]) -> Future:
        """Run fn as one event of the supervisor's state (reads of it, e.g. stats snapshots)."""
        fut: Future = Future()
        self._combiner.submit(("call", fn, fut))
        return fut

    def snapshot(self) -> dict[str, Any]:
        """Plain-data state (stats, roadmap, PRM parameters, counters, workers, latencies).
        Blocks: never call it from an observer, a call() or a future's callback (use
        snapshot_async there)."""
        return self.snapshot_async().result(timeout=10)

    def last_decision(self) -> dict[str, Any]:
        """The latest settled race's decision (the snapshot's counters.decisions.last), read
        without the rest of the snapshot, whose statistics cost an adaptive supervisor's
        state 3-5 ms: race-bench reads each query's decision so, not as a snapshot."""
        return self.call(lambda: self._races.last_decision).result(timeout=10)

    def snapshot_async(self) -> Future:
        return self.call(self._snapshot)

    def observe(self, fn: Observer, events: Iterable[str] | None = None) -> None:
        """Call fn with a plain-data event dict for every race start, job end, race end,
        roadmap report and scene change, or only for the events named (with the supervisor's
        state held, on the thread that brought the event: keep it quick). Observers only
        watch; what they do never feeds back into planning (the dashboard is one), but
        watching race starts or ends costs each race its bookkeeping before its reply."""
        self._observers.add(fn, events)

    def add_worker(self, factory: WorkerFactory, remote: bool = True) -> Future:
        """Add a worker slot served by `factory` (e.g. a remote worker that joined over
        Zenoh). Resolves to the slot index."""
        fut: Future = Future()
        self._combiner.submit(("add_worker", factory, remote, fut))
        return fut

    def worker_pids(self) -> list[int | None]:
        return self._slots.pids()

    def kill_worker(self, slot: int) -> None:
        self._slots.kill(slot)

    def close(self) -> None:
        """The running race times out, queued and later requests are refused, the workers end."""
        if not self._started:
            return
        stopped: Future = Future()
        self._combiner.submit(("stop", stopped))
        try:
            stopped.result(timeout=10)  # the holder of the state may be handling it
        except Exception:
            log.warning("supervisor: the stop event was not handled within 10 s")
        self._clock.stop()
        self._decisions.close()
        self._slots.close()
        self._started = False

    def __enter__(self) -> Supervisor:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- workers (callbacks on their reader threads) ----------------------------------------
    def _init_message(self, slot: int) -> wire.Init:
        return wire.Init(
            worker=slot,
            scenario=self.scenario.source,
            scenario_name=self.scenario.name,
            obstacles=[obstacle_to_spec(o) for o in self.scene.obstacles()],
            scene_version=self.scene.version,
            roadmap_arm=self.config.roadmap_arm or RACE_DEFAULT_ROADMAP_ARM,
            roadmap_params=dict(self._background.params),
        )

    def _on_worker_message(
        self, slot: int, generation: int, msg: wire.FromWorker, received: float
    ) -> None:
        self._combiner.submit(("worker", slot, generation, msg, received))

    def _on_worker_death(self, slot: int, generation: int, reason: str) -> None:
        self._combiner.submit(("died", slot, generation, reason))

    # -- events (the state lock held) -------------------------------------------------------
    def _handle(self, ev: tuple) -> None:
        kind = ev[0]
        if self._stopped:
            self._refuse_after_stop(ev)
        elif kind == "plan":
            self._races.submit(*ev[1:])
        elif kind == "worker":
            self._reports.message(*ev[1:])
        elif kind == "died":
            self._reports.died(*ev[1:])
        elif kind == "scene":
            self._ev_scene(*ev[1:])
        elif kind == "call":
            self._ev_call(*ev[1:])
        elif kind == "add_worker":
            self._ev_add_worker(*ev[1:])
        elif kind == "spawn":
            for slot in range(len(self._slots)):
                self._slots.spawn(slot)
        elif kind == "stop":
            self._stopped = True
            self._races.shutdown()
            self._combiner.resolve(ev[1], True)

    def _schedule(self) -> None:
        """After every event: deadlines, respawns, the next race, idle roadmap work; then tell
        the clock when it must come next."""
        if self._stopped:
            return
        self._races.check_deadline()
        self._slots.respawn_due(time.monotonic())
        self._races.workers_back()
        self._races.start_next()
        self._races.widen()
        if (
            not self._races.running
            and not self._races.pending
            and time.perf_counter() - self._races.ended_at >= ROADMAP_IDLE_DELAY_S
        ):
            self._background.schedule_idle()
        self._clock.want(self._races.next_deadline())

    def _refuse_after_stop(self, ev: tuple) -> None:
        """Every future of an event after stop gets an answer: nothing waits on a stopped
        supervisor."""
        if ev[0] == "plan":
            self._races.refuse(
                ev[2], ev[1], Status.INTERNAL_ERROR, "the supervisor is shutting down"
            )
        elif ev[0] in ("scene", "call", "add_worker", "stop"):
            self._combiner.resolve(ev[-1], exc=RuntimeError("the supervisor is shutting down"))

    def _ev_call(self, fn: Callable[[], Any], fut: Future) -> None:
        try:
            self._combiner.resolve(fut, fn())
        except Exception as e:
            self._combiner.resolve(fut, exc=e)

    def _ev_add_worker(self, factory: WorkerFactory, remote: bool, fut: Future) -> None:
        try:
            slot = self._slots.add(factory, remote)
        except ValueError as e:
            log.warning("a worker could not join: %s", e)
            self._combiner.resolve(fut, exc=e)
            return
        self._observers.emit("worker_added", worker=slot, remote=remote)
        self._combiner.resolve(fut, slot)

    def _ev_scene(self, muts: list[Mutation], fut: Future) -> None:
        try:
            version = self.scene.apply(muts)
        except SceneError as e:
            self._combiner.resolve(fut, exc=e)
            return
        specs = [mutation_to_spec(m) for m in muts]
        self._slots.broadcast(wire.SceneUpdate(mutations=specs, version=version))
        self._background.scene_changed(version)
        self._races.scene_changed()  # after the broadcast: a restarted job sees the new scene
        self._combiner.resolve(fut, version)
        self._observers.emit(
            "scene", version=version, mutations=[wire.mutation_to_data(m) for m in muts]
        )

    def _sizes(self) -> dict[str, int]:
        """How many entries the structures that clients can grow hold (issue 12: each has a
        bound, so a stats reader can watch them stay under it)."""
        return {
            "queued": len(self._races.pending),
            "policies": self._races.cached_policies,
            "decisions": self._decisions.size,
            "allocation_requests": self._races.cached_requests,
            "slots": len(self._slots),
            "jobs_in_flight": len(self._slots.jobs),
            "worker_deaths": len(self.worker_deaths),
        }

    def _snapshot(self) -> dict[str, Any]:
        return {
            "stats": self.stats.snapshot(),
            **self._background.snapshot(),
            # the API's stats show these as "supervisor": the counters, what each stage of the
            # race costs (latency.py) and how the decisions were drawn (decisions.py)
            "counters": {
                **self.counters,
                "latency_ms": self.latencies.snapshot(),
                "decisions": {
                    "drawn_ahead": self._decisions.drawn_ahead,
                    "reused": self._decisions.reused,
                    "inline": self._decisions.inline,
                    "ahead_ms": cost_summary(self._decisions.ahead_costs),
                    "last": self._races.last_decision,
                },
                "sizes": self._sizes(),
                "reachability": self._races.reach.snapshot(),
            },
            "workers": self._slots.rows(),
            "policy": self.default_policy.name,
            "scene_version": self.scene.version,
        }
