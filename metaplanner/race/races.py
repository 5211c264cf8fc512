"""One race, from a query to its reply (SamPP section 6, the generalized OR paradigm).

1. A query arrives (`PlanRequest`: start, goal, deadline, optionally a policy by name). It is
   checked (shape, joint limits, start and goal free in the current scene) and a bad one gets
   its status, never a race: a query that waits is checked when it arrives; one that finds
   the cores free is checked after its jobs are sent, when it first matters (the first job
   that reports without a path, the deadline; never for a race won at once, whose path
   proves it), and if it is bad its jobs are cancelled and nothing of it is recorded. The
   rest of a race's bookkeeping (the decision's prediction, the query's contexts, the
   statistics) waits until its reply is out too: on a machine whose scheduler keeps a woken
   worker on the supervisor's core, every millisecond the supervisor works after sending a
   job is a millisecond that job does not run (measured: the worker read its job 1.0-1.5 ms
   after the send, 0.2 ms when nothing ran after it). A race owns the cores (worker slots)
   it starts on until it replies. A query that finds no other waiting races on every free
   core; under load (share_cores, while other queries wait) each race gets one core and the
   races run side by side: racing one query on both cores halves the throughput for a gain
   (the faster of two runs) that is small when the arms' times vary little, while every
   waiting query pays the queue. A query's deadline runs from its arrival; waiting queries
   start earliest deadline first (race/queue.py) as cores come free, and when none is, one
   whose deadline is earlier than that of the running race with the latest deadline (by more
   than RACE_PREEMPT_MIN_GAIN_S) preempts that race: its jobs are cancelled (their times
   enter the statistics censored, like a loser's) and it waits again with its own deadline,
   resuming with new rounds when its turn comes. A query whose deadline passes while it
   waits gets timeout at its deadline. Shedding: a deadline above the operator's cap
   (max_deadline_ms) is invalid_request; a query that finds the queue full is busy.
2. The policy turns it into jobs. It gets an AllocationRequest (cores, deadline, the arms, the
   background roadmap's arm and whether it is ready) and returns one Job per core: a
   single-query arm to solve with, a query on the background roadmap, or more roadmap growth
   (which does not answer the query). An expensive policy has drawn that decision ahead, off
   the race's path (race/decisions.py).
3. Dispatch. Roadmap jobs go to slot 0, which holds the map (only a race that owns it is
   offered the roadmap); the others fill the race's other slots, idle slots first (a slot
   whose worker is still stopping the previous race's loser comes last, and its job starts
   as soon as that loser is gone). What a slot was running is
   cancelled first (a growth job that is to go on is kept). Each job gets the time left until
   the deadline and a seed of its own. If the policy chose nothing that answers the query, the
   first arm runs on one core anyway.
4. The winner is the first job to report a solved path. If the scene changed while it ran (its
   result is labelled with an older scene version than the supervisor's), or it ran on a
   remote worker (another host is not trusted to have checked it), the path is first
   re-checked densely against the current scene: a path that now collides is rejected (event
   path_rejected), counts as a failed job, and the race goes on with the others. The reply
   carries the path, the winner's arm, the time from the race's start, and every job tried.
5. Losers are cancelled the moment the winner is known. Each still reports (its result says
   cancelled); the time from the cancel to that report is the cancel latency.
6. Censoring. Once every job of the race has reported, its outcomes go into the
   time-to-solution statistics (policies.base.record_race): the winner is an event at its
   duration; a cancelled loser is right-censored at the time it ran (it needed more); a job
   that failed or timed out is censored at the budget it was sent with (the time that was
   left). A job that never ran (cancelled while it waited behind another), whose path was
   rejected because the scene changed under it, or whose worker died is no sample of its arm.
   Then the policy observes the race. The next race need not wait for this: it starts at
   the reply. A roadmap query's outcome (solved or not, how long) also feeds the PRM tuner.
7. Work conservation. A job that ends without a path while the query is open frees its core,
   which gets the policy's next best job at once (`refill`, on the time left; at most
   RACE_MAX_REFILLS per race; event job_refill). So does a core that another race freed once
   no query waits (`widen`: the open race with the earliest deadline; job_refill with ended
   None). If no job is left and enough of the deadline
   is, the policy is asked again for a whole round, with the time that is left. Restarts: a
   policy may give an arm a cutoff (adaptive's `restart_ms`, policies/restarts.py, where the
   arm's runtimes are heavy-tailed enough that a fresh seed is likelier to be quick than a
   long run is to end): a job of that arm still running at its cutoff is cancelled (its time
   is censored like a loser's) and the same arm goes out again on its core with a new seed
   and the time left, with twice the cutoff (each further cut on that core doubles it
   again: a query whose every run needs longer still gets one; event job_restart).
8. Timeout. At the deadline the race replies timeout and its jobs are cancelled.
9. A scene change during a race is applied at once to the supervisor's scene and sent to every
   worker, behind the jobs already sent: running jobs go on against their replica's older
   version, and a path they find gets the dense re-check of step 4. A round that has run
   restart_stale_s (RACE_STALE_RESTART_S) on an older scene is restarted by the change: its
   jobs are cancelled (a restarted job's time is censored like a loser's; a path it reports
   before the cancel lands may still win) and a new round goes out on the new scene, with the
   time that is left. The n-th restart of a race waits 2^n times as long, so a scene that
   changes without pause costs a race at most about half its time (event race_restart).

Events emitted here: race_start {race, id, start, goal, deadline_ms, policy, decision, started,
jobs} (decision: the jobs chosen and `predicted_p_deadline`, race/decisions.py),
path_rejected {job, race, solved_at, scene_version}, race_restart {race, scene_version,
restarts, cancelled}, job_refill {race, worker, ended, job, arm, left_ms}, job_restart {race,
worker, ended, job, arm, cutoff_ms, left_ms}, race_end {race, id, status, planner, job, worker,
time_ms, overhead_ms, deadline_ms, predicted_p_deadline, refills, restarts, cut, tried, error,
path, scene_version}, race_recorded {race, outcomes, predicted_p_deadline}.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

import numpy as np

from metaplanner.constants import (
    DEFAULT_DEADLINE_MS,
    RACE_MAX_DEADLINE_MS,
    RACE_MAX_POLICIES,
    RACE_MAX_QUEUED,
    RACE_MAX_REFILLS,
    RACE_MAX_REQUESTS,
    RACE_MIN_JOB_BUDGET_MS,
    RACE_MIN_ROUND_S,
    RACE_PREEMPT_MIN_GAIN_S,
    RACE_STALE_RESTART_S,
    WIRE_MAX_BUDGET_MS,
)
from metaplanner.model.scene import Scene
from metaplanner.planning import certify
from metaplanner.planning.results import Status
from metaplanner.planning.solving import check_request, path_joins
from metaplanner.planning.world import World
from metaplanner.policies.allocation import make_policy
from metaplanner.policies.base import AllocationRequest, Job, JobOutcome, PolicyBase
from metaplanner.race import records, wire
from metaplanner.race.background import Background
from metaplanner.race.combiner import Combiner
from metaplanner.race.contexts import QueryContexts
from metaplanner.race.decisions import Decisions
from metaplanner.race.events import Observers
from metaplanner.race.latency import Latencies
from metaplanner.race.queue import Waiting, WaitQueue
from metaplanner.race.reachability import ReachabilityOracle
from metaplanner.race.records import Race
from metaplanner.race.requests import PlanReply, PlanRequest
from metaplanner.race.slots import ROADMAP_SLOT, JobRun, Slots


class Races:
    """The queue of queries and the races that run. Owned by the supervisor's state: every
    method runs with it (one decision at a time). share_cores: under load, one core per race
    (module docstring, step 1)."""

    def __init__(
        self,
        *,
        arms: tuple[str, ...],
        context: str,
        default_policy: PolicyBase,
        world: World,
        scene: Scene,
        decisions: Decisions,
        slots: Slots,
        background: Background,
        observers: Observers,
        combiner: Combiner,
        rng: np.random.Generator,
        counters: dict[str, int],
        latencies: Latencies,
        max_queued: int = RACE_MAX_QUEUED,
        max_deadline_ms: float = RACE_MAX_DEADLINE_MS,
        reachability: bool = True,
        restart_stale_s: float = RACE_STALE_RESTART_S,
        share_cores: bool = True,
    ) -> None:
        self.arms, self.context = arms, context
        self.share_cores = share_cores
        self.default_policy = default_policy
        #: policies named by queries, least recently used first (at most RACE_MAX_POLICIES)
        self._policies: OrderedDict[str, PolicyBase] = OrderedDict()
        self.max_deadline_ms = min(float(max_deadline_ms), WIRE_MAX_BUDGET_MS)
        self.restart_stale_s = float(restart_stale_s)
        self.world, self.scene, self.decisions = world, scene, decisions
        self._slots, self._bg, self._obs, self._rng = slots, background, observers, rng
        self._resolve, self._later = combiner.resolve, combiner.later
        self.counters, self.latencies = counters, latencies
        self.pending = WaitQueue(max_queued)
        for k in ("busy", "preempted", "expired_waiting", "stale_restarts", "cutoff_restarts"):
            counters.setdefault(k, 0)
        self.running: list[Race] = []  # started, not replied, not suspended; oldest first
        self.ended_at = 0.0  # perf_counter: the last race replied
        #: allocation requests by what they say, oldest first (at most RACE_MAX_REQUESTS)
        self._requests: dict[tuple[Any, ...], AllocationRequest] = {}
        self._rids = itertools.count(1)
        self.last_decision: dict[str, Any] = {}  # the latest race's (the API's stats)
        self.contexts = QueryContexts(context, scene, world)
        self.reach = ReachabilityOracle(world, lambda fn: combiner.submit(("call", fn, Future())))
        self.reach.on_ready = self._reach_ready
        self.reach.enabled &= reachability

    # -- 1. a query arrives ----------------------------------------------------------------
    def submit(self, req: PlanRequest, fut: Future, submitted: float) -> None:
        self.counters["queries"] += 1
        if not (0 < req.deadline_ms <= self.max_deadline_ms):  # the operator's cap
            self.refuse(
                fut,
                req,
                Status.INVALID_REQUEST,
                f"deadline_ms must be in (0, {self.max_deadline_ms:g}] on this daemon"
                " (serve --max-deadline-ms)",
            )
            return
        deadline = submitted + req.deadline_ms / 1000.0
        if not self.pending and (not self.running or self._free_slots()):
            # it races now: checked once dispatched
            self.pending.push(req, fut, submitted, deadline)
            return
        if self.pending.full:
            self.counters["busy"] += 1
            self.refuse(
                fut,
                req,
                Status.BUSY,
                f"{self.pending.limit} plan requests are waiting already; retry later",
            )
            return
        bad = check_request(self.world, req.start, req.goal)  # answered at once, not queued
        if bad is not None:
            self.refuse(fut, req, *bad)
            return
        self.pending.push(req, fut, submitted, deadline, self.scene.version)

    def start_next(self) -> None:
        """The earliest deadlines race: waiting queries while a core is free, or a waiting
        one whose deadline is well before that of the running race with the latest deadline
        (preemption: that race waits again)."""
        while (nxt := self.pending.peek()) is not None:
            if not self._free_slots():
                victim = max(self.running, key=lambda r: r.deadline, default=None)
                if victim is None or nxt.deadline >= victim.deadline - RACE_PREEMPT_MIN_GAIN_S:
                    return
                self._suspend(victim)
            if not self._start(self.pending.pop()):
                return

    def _free_slots(self) -> list[int]:
        """Live slots no running race owns, the idlest first (slot 0, the roadmap's, last
        among equals: a race on one core leaves the map's worker to a race that can use it)."""
        owned = {i for r in self.running for i in r.slots}
        free = [i for i in self._slots.live() if i not in owned]
        return sorted(free, key=lambda i: (self._slots.busyness(i), i == ROADMAP_SLOT))

    def _cores_for_next(self) -> list[int]:
        """The cores the race that starts now runs on: every free one, or one while other
        queries wait (share_cores; a supervisor with no single-query arm needs the roadmap's
        worker)."""
        free = self._free_slots()
        if self.share_cores and self.pending and self.arms and len(free) > 1:
            return free[:1]
        return free

    @property
    def cached_policies(self) -> int:
        return len(self._policies)

    @property
    def cached_requests(self) -> int:
        return len(self._requests)

    def next_deadline(self) -> float:
        """When the clock must come next: a running race's deadline or the earliest
        waiting one's (perf_counter; inf: none)."""
        nxt = self.pending.peek()
        out = float("inf")
        for race in self.running:
            if not race.done:
                at = min(race.deadline, self.reach.starts_at(race.started, self.scene.version))
                out = min(out, at, *race.cut_at.values())
        return min(out, nxt.deadline) if nxt is not None else out

    def prime(self) -> None:
        """Every worker is ready: a default policy that decides ahead draws, on its own
        thread, the decision of the likeliest first query (the default deadline, every core,
        the roadmap as it is), so that query takes it at once (Decisions.prime)."""
        policy = self.default_policy
        if policy.query_aware or not policy.decides_ahead or self.running or self.pending:
            return
        slots = self._cores_for_next()
        if not slots:
            return
        try:
            alloc = self._request(slots, DEFAULT_DEADLINE_MS, self.context, ())
        except ValueError:  # a portfolio no default query could race (none to prime)
            return
        self.decisions.prime(policy, alloc)

    def policy(self, name: str | None) -> PolicyBase:
        if name is None or name == self.default_policy.name:
            return self.default_policy
        if name in self._policies:
            self._policies.move_to_end(name)
        else:
            self._policies[name] = make_policy(name)
            while len(self._policies) > RACE_MAX_POLICIES:
                _, dropped = self._policies.popitem(last=False)
                self.decisions.forget(dropped)
        return self._policies[name]

    def _suspend(self, race: Race) -> None:
        """Preempted: its jobs are cancelled (each still reports, censored at the time it
        ran) and it waits again with its own deadline."""
        race.suspended = True
        self._cancel_jobs(race)
        self.running.remove(race)
        race.slots = []
        self.counters["preempted"] += 1
        self.pending.push(
            race.req, race.future, race.submitted, race.deadline, self.scene.version, race
        )

    def _cancel_jobs(self, race: Race) -> list[str]:
        """Cancel every running job of the race (each still reports); their ids."""
        for run in race.jobs.values():
            self._slots.cancel(run)
        return list(race.jobs)

    def _resume(self, race: Race) -> None:
        race.suspended = False
        race.slots = self._cores_for_next()
        self.running.append(race)
        self._round_or_abort(race)

    def _round_or_abort(self, race: Race) -> None:
        """A round of a race that has raced before; a policy that cannot serve it now (e.g.
        an arm it needs has gone) ends it with invalid_request."""
        try:
            self._round(race)
        except ValueError as e:
            self._abort(race, Status.INVALID_REQUEST, f"policy: {e}")

    def _ended(self, race: Race) -> None:
        """The race has replied: the cores are free for the next (or, a preempted race whose
        loser won while it waited, it leaves the queue)."""
        if race in self.running:
            self.running.remove(race)
            race.slots = []
            self.ended_at = time.perf_counter()
        elif race.suspended:
            race.suspended = False
            self.pending.remove_race(race)

    def _start(self, w: Waiting) -> bool:
        """Step 1's check of a query that raced at once comes after its jobs are sent (the
        workers start meanwhile; a bad query's jobs are cancelled and it gets its status);
        only what the wire could not carry (wrong length, not finite) is refused before.
        False: it waits again (every worker is being respawned)."""
        if w.race is not None:
            self._resume(w.race)
            return True
        req, fut, submitted, checked_at = w.req, w.future, w.submitted, w.checked_at
        now = time.perf_counter()
        check_after = checked_at is None and sendable(req, self.world.robot.dof)
        if not check_after and checked_at != self.scene.version:
            bad = check_request(self.world, req.start, req.goal)
            if bad is not None:
                self.refuse(fut, req, *bad)
                return True
        try:
            policy = self.policy(req.policy)
        except ValueError as e:
            self.refuse(fut, req, Status.INVALID_REQUEST, f"policy: {e}")
            return True
        if not self._slots.live():
            if self._slots.respawning():  # every worker is between a death and its respawn
                self.pending.push(req, fut, submitted, w.deadline, w.checked_at)
                return False
            self.refuse(fut, req, Status.INTERNAL_ERROR, "no worker is running (see the log)")
            return True
        # a policy that reads the query's contexts needs them now; for any other, they are
        # found after the jobs are out (the recording needs them only when the race ends)
        qc = (
            self.contexts.of(req.start, req.goal, self._known_context)
            if policy.query_aware
            else None
        )
        context, fallbacks = (qc.context, qc.fallbacks) if qc else (self.context, ())
        slots = self._cores_for_next()
        alloc = self._request(slots, float(req.deadline_ms), context, fallbacks)
        race = Race(next(self._rids), req, fut, submitted, now, w.deadline, alloc, policy)
        race.slots = slots
        if qc is not None:
            race.contexts = qc.recording
        self.running.append(race)
        self.counters["races"] += 1
        try:
            self._round(race)
        except ValueError as e:  # the policy cannot serve this request (e.g. an arm it needs)
            self.running.remove(race)
            self.ended_at = time.perf_counter()
            self.refuse(fut, req, Status.INVALID_REQUEST, f"policy: {e}")
            return True
        self.latencies.add("waited", (now - submitted) * 1000.0)
        self.latencies.add("dispatch", (time.perf_counter() - now) * 1000.0)
        predicted = self.decisions.prediction()
        race.settle = lambda: self._settle(race, predicted, check_after, qc is None)
        if self._obs.wants("race_start") or self._obs.wants("race_end"):
            self._settled(race)  # their data needs it now, in the order of the race
        self._answer_unreachable(race)
        return True

    def _settled(self, race: Race) -> None:
        """The race's deferred start (step 1's check, the decision's prediction, the query's
        contexts), done once, when first needed; it may end the race (a bad query)."""
        settle, race.settle = race.settle, None
        if settle is not None:
            settle()

    def _settle(
        self,
        race: Race,
        predicted: Callable[[], dict[str, Any]],
        check: bool,
        find_contexts: bool,
    ) -> None:
        req = race.req
        race.decision = {"race": race.rid, "id": req.id, **predicted()}
        self.last_decision = race.decision
        bad = check_request(self.world, req.start, req.goal) if check and not race.done else None
        if self._obs.wants("race_start"):  # the event's data is only built for someone
            self._obs.emit("race_start", **records.started(race))
        if bad is not None:
            self._abort(race, *bad)
            return
        if find_contexts:
            race.contexts = self.contexts.of(req.start, req.goal, self._known_context).recording

    # -- unreachable queries (race/reachability.py) ----------------------------------------
    def _answer_unreachable(self, race: Race) -> None:
        """Ends the race `infeasible` when the current scene's grid separates its start and
        goal; nothing enters the statistics (no arm could have won)."""
        r = self.reach.known(self.scene.version)
        if r is None or race.done or not r.disconnected(race.req.start, race.req.goal):
            return
        self._settled(race)
        if race.done:  # a bad query: it has its status
            return
        self.reach.answers += 1
        race.refused = True  # not recorded: no arm could have won
        # the answer rests on the grid, not on the arms' curves (which know nothing of
        # reachability and predicted a path): what the reply predicts is no path
        race.decision = {**race.decision, "predicted_p_deadline": 0.0, "answered_by": "grid"}
        self.last_decision = race.decision
        self._end_without_path(race, Status.INFEASIBLE, r.describe())

    def _reach_ready(self) -> None:
        for race in list(self.running):
            if not race.done:
                self._answer_unreachable(race)

    def _request(
        self, slots: list[int], deadline_ms: float, context: str, fallbacks: tuple[str, ...]
    ) -> AllocationRequest:
        """The request a race on `slots` makes now: the roadmap as it is, and for one not
        ready what growth would still cost and serve (for a policy deciding whether to grow)."""
        roadmap = self._bg.arm if ROADMAP_SLOT in slots else None
        ready = self._bg.ready and roadmap is not None
        outlook = self._bg.outlook.request() if roadmap and not ready else (None, None)
        key = (len(slots), deadline_ms, roadmap, ready, context, fallbacks, *outlook)
        return self._requests.get(key) or self._new_request(*key)

    def _new_request(
        self,
        cores: int,
        deadline_ms: float,
        roadmap: str | None,
        ready: bool,
        context: str,
        fallbacks: tuple[str, ...],
        remaining_ms: float | None,
        queries_left: float | None,
    ) -> AllocationRequest:
        """What the policy is told: one (validated, hashable) object per distinct request."""
        alloc = AllocationRequest(
            cores,
            deadline_ms,
            self.arms,
            context,
            roadmap,
            ready,
            fallbacks=fallbacks,
            roadmap_remaining_ms=remaining_ms,
            map_queries_left=queries_left,
        )
        key = (cores, deadline_ms, roadmap, ready, context, fallbacks, remaining_ms, queries_left)
        self._requests[key] = alloc
        while len(self._requests) > RACE_MAX_REQUESTS:  # per-query deadlines must not grow it
            self._requests.pop(next(iter(self._requests)))
        return alloc

    def _known_context(self, context: str) -> bool:
        return self.decisions.stats.has_context(context)

    def _abort(self, race: Race, status: Status, error: str) -> None:
        """A query found bad after its jobs were sent: they are cancelled, nothing of the race
        enters the statistics, and the query gets its status."""
        race.done = race.refused = True
        self._cancel_jobs(race)
        reply = PlanReply(status, [], None, 0.0, self.scene.version, race.req.id, error)
        self._reply(race.future, reply, race)
        self._ended(race)

    def workers_back(self) -> None:
        """A running race was left with no job because its workers died (and back off): once
        a slot has a worker again, a new round on it."""
        for race in list(self.running):
            if race.done or race.jobs or not self._slots.live():
                continue
            if time.perf_counter() >= race.deadline - RACE_MIN_ROUND_S:
                continue
            if not self._live_slots(race):
                race.slots = self._free_slots()[:1]
                if not race.slots:
                    continue
            self._round_or_abort(race)

    def _live_slots(self, race: Race) -> list[int]:
        """The race's slots that have a worker, the idlest first."""
        live = set(self._slots.live())
        return sorted((i for i in race.slots if i in live), key=self._slots.busyness)

    # -- 9. the scene changed under the race ---------------------------------------------
    def scene_changed(self) -> None:
        """Called after the new scene went out to the workers: a round that has run long enough
        on an older scene starts again on this one."""
        for race in list(self.running):
            self._restart_if_stale(race)

    def _restart_if_stale(self, race: Race) -> None:
        if race.done or not race.jobs:
            return
        now = time.perf_counter()
        if now - race.round_started < self.restart_stale_s * 2**race.restarts:
            return
        if now >= race.deadline - RACE_MIN_ROUND_S:
            return
        race.restarts += 1
        cancelled = self._cancel_jobs(race)
        race.restarted.update(cancelled)
        self.counters["stale_restarts"] += 1
        if self._obs:
            self._obs.emit(
                "race_restart",
                race=race.rid,
                scene_version=self.scene.version,
                restarts=race.restarts,
                cancelled=cancelled,
            )
        self._round_or_abort(race)

    # -- 2. and 3. the policy's jobs, dispatched ---------------------------------------------
    def _round(self, race: Race) -> None:
        race.rounds += 1
        race.round_started = time.perf_counter()
        alloc = race.alloc
        live = self._live_slots(race)
        if race.rounds > 1:  # a later round has only the time that is left, on the cores
            # the race holds now (one more from widen, one fewer if a worker died)
            alloc = alloc.with_deadline(max(RACE_MIN_JOB_BUDGET_MS, self._left_ms(race)))
            if live and len(live) != alloc.cores:
                alloc = dataclasses.replace(alloc, cores=len(live))
        jobs = self.decisions.decide(race.policy, alloc, self._rng)
        race.cutoffs = self.decisions.restarts
        for slot, job in assign(jobs, live, self.arms):
            if job.kind == "roadmap_grow":
                self._bg.keep_growing(slot)
            else:
                self._slots.cancel_slot(slot)
                self._dispatch(race, slot, job)
        if not race.jobs and live:  # nothing that answers the query: fall back to an arm
            job = (
                Job("solve", self.arms[0])
                if self.arms
                else Job("roadmap_query", self._bg.arm or "")
            )
            slot = next((i for i in live if i != ROADMAP_SLOT), live[0])
            self._slots.cancel_slot(slot)
            self._dispatch(race, slot, job)

    @staticmethod
    def _left_ms(race: Race) -> float:
        return (race.deadline - time.perf_counter()) * 1000.0

    def _dispatch(self, race: Race, slot: int, job: Job) -> None:
        remaining = max(RACE_MIN_JOB_BUDGET_MS, self._left_ms(race))
        seed = int(self._rng.integers(2**31))
        start, goal = [float(v) for v in race.req.start], [float(v) for v in race.req.goal]

        def message(jid: str) -> wire.Job:
            if job.kind == "roadmap_query":
                return wire.RoadmapQuery(
                    job=jid, arm=job.arm, start=start, goal=goal, budget_ms=remaining, seed=seed
                )
            return wire.Solve(
                job=jid, arm=job.arm, start=start, goal=goal, budget_ms=remaining, seed=seed
            )

        run = self._slots.send_job(slot, job, race, message)
        race.jobs[run.job_id] = run
        race.budgets[run.job_id] = remaining
        cutoff = self._cutoff(race, slot, job)
        if cutoff is not None and remaining > 2.0 * cutoff:  # room for a second run
            race.cut_at[run.job_id] = run.sent_at + cutoff / 1000.0
        race.tried.append({"job": run.job_id, "arm": str(job), "worker": slot})

    # -- 4. to 7. a job of the race reported ---------------------------------------------
    def job_ended(self, run: JobRun, result: wire.Result, received: float) -> None:
        race: Race = run.race
        solve = result.solve
        duration = float(
            (solve.total_time_ms if solve else 0.0)
            or result.worker_ms
            or (received - run.sent_at) * 1000.0
        )
        status = result.status
        if run.job.kind == "roadmap_query" and status != Status.CANCELLED:
            query_ms = float(solve.query_time_ms if solve and solve.query_time_ms else duration)
            if self._bg.is_miss(status, result.message):
                race.evidence = result.message  # why the map could not answer: for a timeout
                race.map_miss_ms = query_ms  # the tuner hears of it if a path is found
            else:  # (after any reply: a retune is a send)
                message = result.message
                self._later(lambda: self._bg.observe_query(status, query_ms, message))
        for t in race.tried:
            if t.get("job") == run.job_id:
                t.update(
                    {
                        "arm": str(run.job),
                        "worker": run.slot,
                        "status": status.value,
                        "time_ms": round(duration, 3),
                    }
                )
        race.jobs.pop(run.job_id, None)
        race.cut_at.pop(run.job_id, None)
        budget = race.budgets.get(run.job_id)
        if status != Status.SOLVED:  # a bad query is found before its race goes on
            self._settled(race)
        if race.done:  # a loser reporting after the reply
            race.outcomes.append(JobOutcome(run.job, duration, records.outcome(result), budget))
            if run.job.kind == "roadmap_query":  # the map missed what a solve joined first?
                self._teach_map(race)
            self._record(race)
            return
        outcome = records.outcome(result)
        if status == Status.SOLVED and solve is not None:
            if self._path_still_valid(race, run, result):
                self._win(race, run, result, duration, received)
                return
            # rejected: the scene changed under a path the arm did find, which says nothing
            # about the arm (no sample), and the race goes on. A path rejected without an
            # older scene version behind it came from a worker that is not to be trusted:
            # its core gets nothing more in this race.
            outcome = "void"
            if not 0 <= result.scene_version < self.scene.version:
                race.distrusted.add(run.slot)
        race.outcomes.append(JobOutcome(run.job, duration, outcome, budget))
        if run.job_id in race.restarted:  # its core went to the new round already
            race.restarted.discard(run.job_id)
        elif not race.suspended:  # a preempted race goes on when it resumes
            self._after_failure(race, run)

    def _path_still_valid(self, race: Race, run: JobRun, result: wire.Result) -> bool:
        """Step 4: a path is certified here (planning/certify.py) when it was found against an
        older scene version, and always when it comes from a remote worker, whatever scene
        version it claims: a peer on the network is trusted only after checking (issue 12
        item 4). A local worker's path was certified in the worker against the version it
        reports."""
        assert result.solve is not None
        if result.scene_version == self.scene.version and not self._slots[run.slot].remote:
            return True
        path = np.asarray(result.solve.path, dtype=float)
        if (
            len(path)
            and path.shape[1:] == (self.world.robot.dof,)
            and path_joins(path, race.req.start, race.req.goal)
            and certify.path_free(self.world, path)
        ):
            return True
        self.counters["rejected_paths"] += 1
        self._obs.emit(
            "path_rejected",
            job=run.job_id,
            race=race.rid,
            solved_at=result.scene_version,
            scene_version=self.scene.version,
        )
        return False

    def _win(
        self, race: Race, run: JobRun, result: wire.Result, duration: float, received: float
    ) -> None:
        assert result.solve is not None
        race.outcomes.append(JobOutcome(run.job, duration, "solved", race.budgets.get(run.job_id)))
        race.done = True
        self._cancel_jobs(race)  # 5. the losers, before anything else
        if run.job.kind == "solve":
            race.won_path = result.solve.path
            self._teach_map(race)
        lat = self.latencies
        lat.add("queued", result.queued_ms)
        lat.add("wire", (received - run.sent_at) * 1000.0 - result.worker_ms - result.queued_ms)
        total = (received - race.started) * 1000.0

        def handed_over(t: float) -> None:
            lat.add("reply", (t - received) * 1000.0)
            lat.add("overhead", (t - race.started) * 1000.0 - duration)

        reply = PlanReply(
            Status.SOLVED,
            result.solve.path,
            str(run.job),
            total,
            self.scene.version,
            race.req.id,
            None,
            tuple(race.tried),
            total - duration,
        )
        self._reply(race.future, reply, race, run, handed_over)
        self._ended(race)
        self._later(lambda: self._record(race))  # once the reply is out

    def _teach_map(self, race: Race) -> None:
        """Once both are known, whichever came first (the map's miss, a solve's path): the
        miss and the path go to the map, after the reply."""
        path = race.won_path
        if race.map_miss_ms is not None and path:
            self._later(lambda: self._map_missed(race, path))

    def _map_missed(self, race: Race, path: list[list[float]]) -> None:
        """The race's roadmap query could not connect what a solve then joined: the tuner
        hears of the miss and the map's worker gets the path to keep."""
        assert race.map_miss_ms is not None
        self._bg.observe_query(Status.INFEASIBLE, race.map_miss_ms, race.evidence)
        self._bg.learn(path)

    def _after_failure(self, race: Race, run: JobRun) -> None:
        """Work-conserving: a core whose job ended without a path while the query is open
        gets the next best job at once (the policy's refill, on the time left); when no job
        of the race is left and no refill was possible, a new round or the timeout."""
        if self._refill(race, run):
            return
        if race.jobs:
            return
        if time.perf_counter() < race.deadline - RACE_MIN_ROUND_S:
            self._round(race)  # 7. every job failed early: go again
            return
        self.timeout(race)

    def _refill(self, race: Race, ended: JobRun) -> bool:
        """The policy's next job on the core `ended` freed, if the race has time for one."""
        if time.perf_counter() >= race.deadline - RACE_MIN_ROUND_S:
            return False
        if ended.slot in race.distrusted or ended.slot not in self._live_slots(race):
            return False
        return self._add_job(race, ended.slot, ended.job, ended.job_id)

    def growth_ended(self, run: JobRun) -> None:
        """Work-conserving: growth that an open race gave its core to (the policy's
        roadmap_grow job: for later queries, so not one of the race's jobs) ended before the
        race did; the core goes back to the race as the policy's refill on the time left
        (rrt+prm grows on, adaptive runs the solve that adds the most P). The core used to
        idle to the race's end: on vishard10 a race's one RRT-vis ran to its 1 s deadline
        beside a map's 250 ms growth chunk and an idle core."""
        race = next(
            (r for r in self.running if not r.done and not r.suspended and run.slot in r.slots),
            None,
        )
        if race is not None:
            self._refill(race, run)  # refused where a job of the race holds the core already

    def widen(self) -> None:
        """Work-conserving with shared cores: once nothing waits, a core no race owns goes to
        the open race with the earliest deadline, as one more job of its policy's choice (its
        refill, as if one of its jobs had ended, on the time left): a race that got one core
        while others waited does not leave the other idle once they are gone."""
        if not self.share_cores or self.pending or not self.running:
            return
        now = time.perf_counter()
        for slot in self._free_slots():
            if not self._slots.idle(slot):
                continue  # still stopping a loser (or growing the map): its report comes back
            open_races = [
                r
                for r in self.running
                if not r.done and r.jobs and now < r.deadline - RACE_MIN_ROUND_S
            ]
            if not open_races:
                return
            race = min(open_races, key=lambda r: r.deadline)
            race.slots.append(slot)
            if not self._add_job(race, slot, next(iter(race.jobs.values())).job, None):
                race.slots.remove(slot)

    def _add_job(self, race: Race, slot: int, ended: Job, ended_id: str | None) -> bool:
        """One more job of the race on an idle slot of its own (the policy's refill after
        `ended`); False when the policy leaves the core idle or the race has refilled enough.
        ended_id: the job whose end freed the core (None: the core came from another race)."""
        if race.refills >= RACE_MAX_REFILLS:
            return False
        if self._slots[slot].running is not None:  # the core is not free after all
            return False
        on_map = slot == ROADMAP_SLOT and race.alloc.roadmap_arm is not None
        # a map query runs there, on the map as it is now (it may have been built meanwhile)
        ready = on_map and self._bg.ready
        if not race.alloc.arms and not ready:
            return False
        alloc = dataclasses.replace(
            race.alloc,
            deadline_ms=max(RACE_MIN_JOB_BUDGET_MS, self._left_ms(race)),
            roadmap_ready=ready,
            roadmap_wants_growth=ready and self._bg.wants_growth,
        )
        running = [r.job for r in race.jobs.values()]
        job = self.decisions.refill(race.policy, alloc, running, ended, self._rng)
        if job is None or (job.kind == "roadmap_query" and not ready):
            return False
        if job.kind == "roadmap_grow" and not on_map:  # the map lives on its slot only
            return False
        race.refills += 1
        if job.kind == "roadmap_grow":  # for later queries: not one of the race's jobs
            grow = self._bg.grow(slot)
            jid = grow.job_id
        else:
            self._dispatch(race, slot, job)
            jid = race.tried[-1]["job"]
        if self._obs:
            self._obs.emit(
                "job_refill",
                race=race.rid,
                worker=slot,
                ended=ended_id,
                job=jid,
                arm=str(job),
                left_ms=alloc.deadline_ms,
            )
        return True

    # -- 8. the deadline -------------------------------------------------------------------
    def check_deadline(self) -> None:
        now = time.perf_counter()
        version = self.scene.version
        for race in list(self.running):
            if not race.done and now >= self.reach.starts_at(race.started, version):
                self.reach.want(version)
            if not race.done and now >= race.deadline:
                self.timeout(race)
            elif not race.done and race.cut_at:
                self._cut_due(race, now)
        for w in self.pending.expired(now):  # their deadline came while they waited
            if w.race is not None:
                w.race.suspended = False
                self.timeout(w.race)
                continue
            self.counters["expired_waiting"] += 1
            why = (
                "no worker was running: they are being respawned (see the log)"
                if not self._slots.live()
                else "it waited for races with earlier deadlines"
            )
            reply = PlanReply(
                Status.TIMEOUT,
                [],
                None,
                0.0,
                self.scene.version,
                w.req.id,
                f"no path within {w.req.deadline_ms:.0f} ms ({why})",
            )
            self._reply(w.future, reply)

    @staticmethod
    def _cutoff(race: Race, slot: int, job: Job) -> float | None:
        """The job's cutoff [ms]: its arm's, doubled for every job already cut on its core in
        this race (Luby's doubling: the cutoff fits the arm's runs over every query, and a
        query whose every run needs longer still gets a run long enough, at a cost of at most
        the runs cut before it, less than the run that solves)."""
        tau = race.cutoffs.get(job.arm) if job.kind == "solve" else None
        return None if tau is None else tau * 2.0 ** race.cuts_on.get(slot, 0)

    def _cut_due(self, race: Race, now: float) -> None:
        """Step 7's restarts: every job of the race past its cutoff is cancelled and its arm
        sent again on its core, with a new seed and the time left."""
        for job_id, at in list(race.cut_at.items()):
            run = race.jobs.get(job_id)
            if now < at or run is None or run.cancel_at is not None:
                continue
            del race.cut_at[job_id]
            if (race.deadline - now) * 1000.0 < RACE_MIN_JOB_BUDGET_MS:
                continue
            race.restarted.add(job_id)  # its report frees nothing: the core has its successor
            self._slots.cancel(run)
            cutoff = self._cutoff(race, run.slot, run.job)
            race.cuts_on[run.slot] = race.cuts_on.get(run.slot, 0) + 1
            self.counters["cutoff_restarts"] += 1
            self._dispatch(race, run.slot, run.job)
            if self._obs:
                self._obs.emit(
                    "job_restart",
                    race=race.rid,
                    worker=run.slot,
                    ended=job_id,
                    job=race.tried[-1]["job"],
                    arm=str(run.job),
                    cutoff_ms=cutoff,
                    left_ms=self._left_ms(race),
                )

    def timeout(self, race: Race) -> None:
        self._end_without_path(
            race,
            Status.TIMEOUT,
            f"no path within {race.req.deadline_ms:.0f} ms"
            + (f"; the roadmap: {race.evidence}" if race.evidence else ""),
        )
        self._record(race)

    def _end_without_path(self, race: Race, status: Status, error: str) -> None:
        """The race replies `status` with no path after the time it ran; its jobs are
        cancelled (each still reports: a loser's time is a censored sample unless the race
        is refused)."""
        self._settled(race)
        if race.done:  # a bad query: it has its status
            return
        race.done = True
        self._cancel_jobs(race)
        elapsed = (time.perf_counter() - race.started) * 1000.0
        reply = PlanReply(
            status,
            [],
            None,
            elapsed,
            self.scene.version,
            race.req.id,
            error,
            tuple(race.tried),
        )
        self._reply(race.future, reply, race)
        self._ended(race)

    # -- 6. censoring ----------------------------------------------------------------------
    def _record(self, race: Race) -> None:
        """Record the race once every job has reported (losers' censored times included)."""
        self._settled(race)
        if race.jobs or race.refused or race.recorded:
            return
        race.recorded = True
        self.decisions.record(race.policy, race.alloc, race.outcomes, race.contexts)
        if self._obs:  # the event's data is only built for someone
            self._obs.emit(
                "race_recorded",
                race=race.rid,
                outcomes=records.outcomes(race),
                predicted_p_deadline=race.decision.get("predicted_p_deadline"),
            )

    # -- replies ---------------------------------------------------------------------------
    def _reply(
        self,
        fut: Future,
        reply: PlanReply,
        race: Race | None = None,
        winner: JobRun | None = None,
        stamp: Any = None,
    ) -> None:
        self._resolve(fut, reply, stamp=stamp)  # sent once this event is done
        self.counters["replies"] += 1
        if reply.status not in (Status.SOLVED, Status.TIMEOUT, Status.INFEASIBLE):
            self.counters["errors"] += 1
        if self._obs:  # the event's data is only built for someone
            self._obs.emit("race_end", **records.ended(race, reply, winner))

    def refuse(self, fut: Future, req: PlanRequest, status: Status, error: str) -> None:
        """A reply with no path (a bad request, no worker, shutting down)."""
        self._reply(fut, PlanReply(status, [], None, 0.0, self.scene.version, req.id, error))

    def shutdown(self) -> None:
        """The running races time out; queued queries are refused."""
        for race in list(self.running):
            if not race.done:
                self.timeout(race)
        for w in self.pending.drain():
            if w.race is not None:
                w.race.suspended = False
                self.timeout(w.race)
            else:
                self.refuse(
                    w.future, w.req, Status.INTERNAL_ERROR, "the supervisor is shutting down"
                )


def assign(jobs: list[Job], free: list[int], arms: tuple[str, ...]) -> list[tuple[int, Job]]:
    """Step 3: roadmap jobs go to the roadmap's worker; the rest fill the other slots in the
    order given (idle first)."""
    out: list[tuple[int, Job]] = []
    free = list(free)
    roadmap_jobs = [j for j in jobs if j.kind != "solve"]
    solves = [j for j in jobs if j.kind == "solve"]
    if roadmap_jobs and ROADMAP_SLOT in free:
        out.append((ROADMAP_SLOT, roadmap_jobs[0]))
        free.remove(ROADMAP_SLOT)
        if arms:  # a second roadmap job cannot run elsewhere: an arm instead
            solves += [Job("solve", arms[0])] * (len(roadmap_jobs) - 1)
    out.extend(zip(free, solves, strict=False))
    return out


def sendable(req: PlanRequest, dof: int) -> bool:
    """Whether the wire can carry the query (dof numbers each, all finite)."""
    try:
        q = np.asarray([req.start, req.goal], dtype=float)
    except (TypeError, ValueError):
        return False
    return q.shape == (2, dof) and bool(np.isfinite(q).all())
