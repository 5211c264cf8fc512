"""The policies' decisions, kept off the race's hot path.

A cheap policy (fixed, round-robin, rrt+prm: microseconds) decides every race when the race
starts. An expensive one (adaptive: Thompson draws of every arm's survival curve and equation 2
over every multiset of jobs, 1-2 ms of numpy and compiled loops) would cost each race that much
before its first job is sent, more than the race itself on an easy scene. Such a policy
decides ahead instead, on a thread of its own: a race takes the latest decision drawn for its
request at once (or, when none is, for a request that differs only in the roadmap's outlook:
`Decisions._kin`), and once a race has been recorded the thread draws the next decision from a
replica of the statistics (the same records, in the same order), for the requests whose
decision a race has used: never more decisions than races. So decisions lag the
statistics by the races that end while one is drawn, and under a flood of queries one
decision serves several races in a row: Thompson sampling in batches, as with delayed
feedback. A decision that explores (PolicyBase.reuse_jobs names other jobs for its reuse:
adaptive's explore_once) explores in the first race that takes it; the races that reuse it
get what the evidence alone favours, so one optimistic draw is not repeated 4-15 times
before anything it taught is recorded. The thread draws at most one decision per
DECISION_PAUSE_FACTOR times its own cost, so it never takes more than a share of a core from
the workers (9 %: at 25 % it slowed the races it ran beside more than fresher decisions sped
them up, constants.py); the policy's
`explore_every` then counts decisions, not queries. The first race of a request that has no
decision yet (a new deadline, the roadmap just became ready) decides inline. A refill
(a core freed mid-race) is the policy's own call on the races' thread; adaptive ranks it on
its latest decision's outlook, without waiting for the thread (`PolicyBase.refill_locks`).

Which way a policy goes is declared (`PolicyBase.decides_ahead`: adaptive) or measured: the
cheapest of its first DECISION_COST_SAMPLES inline decisions, against DECISION_INLINE_MAX_MS.
A policy object is only ever used by one thread at a time (its lock), but for a refill that
needs no lock.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from metaplanner.constants import (
    DECISION_COST_SAMPLES,
    DECISION_COST_WINDOW,
    DECISION_INLINE_MAX_MS,
    DECISION_KEEP_S,
    DECISION_PAUSE_FACTOR,
)
from metaplanner.policies.base import (
    AllocationRequest,
    Job,
    JobOutcome,
    PolicyBase,
    record_race,
)
from metaplanner.policies.hedging import point_prediction
from metaplanner.policies.statistics import TimeToSolutionStats
from metaplanner.race.latency import percentiles

log = logging.getLogger(__name__)


@dataclass
class _Policy:
    policy: PolicyBase
    lock: threading.Lock = field(default_factory=threading.Lock)
    costs: deque[float] = field(default_factory=lambda: deque(maxlen=DECISION_COST_SAMPLES))
    ahead: bool = False


@dataclass
class _Decision:
    jobs: tuple[Job, ...]
    info: dict[str, Any]  # what the decision predicted (see Decisions.last)
    epoch: int  # how many races the statistics it was drawn from had recorded
    asked: float  # monotonic: when a race last asked for a decision of this request
    taken: bool  # a race has used this very decision
    #: what the races after the first that take it get (PolicyBase.reuse_jobs), with its info
    then: tuple[tuple[Job, ...], dict[str, Any]] | None = None


@dataclass(frozen=True)
class _Prime:
    """An inbox item: draw this request's decision before a race asks (Decisions.prime)."""

    key: tuple[int, AllocationRequest]


class Decisions:
    """stats: the supervisor's statistics (read and recorded on the state thread only)."""

    def __init__(self, stats: TimeToSolutionStats, seed: int) -> None:
        self.stats = stats
        self._replica: TimeToSolutionStats | None = None  # the thread's, from its start
        self._rng = np.random.default_rng([seed, 7])  # the thread's own stream
        self._policies: dict[int, _Policy] = {}
        self._latest: dict[tuple[int, AllocationRequest], _Decision] = {}
        self._epoch = 0  # races recorded (state thread)
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self.drawn_ahead = 0  # decisions the thread has drawn
        #: what each of the thread's latest decisions cost it [ms]: (wall, its own CPU)
        self.ahead_costs: deque[tuple[float, float]] = deque(maxlen=DECISION_COST_WINDOW)
        self.reused = 0  # races that took a decision another race had used already
        #: races of a policy that decides ahead which found no decision drawn and waited for
        #: their own (a new request; the first race, unless primed)
        self.inline = 0
        self._last: dict[str, Any] = {}
        #: a decision of a policy that does not predict, whose prediction is not made yet
        self._unpredicted: tuple[PolicyBase, AllocationRequest, tuple[Job, ...]] | None = None

    @property
    def last(self) -> dict[str, Any]:
        """The last decision `decide` returned: {jobs, predicted_p_deadline, ...}: the policy's
        own (adaptive: the expectation it maximised) or, for a policy that does not predict,
        equation 2 on the point estimates of what it chose, made when first read (a race reads
        it after its reply: the survival curves cost most of a fixed policy's dispatch)."""
        self._last = self.prediction()()
        return self._last

    def prediction(self) -> Callable[[], dict[str, Any]]:
        """`last`, to be read later: the race that took the decision reads it once its reply
        is out (race/races.py), when another race may have decided since."""
        if self._unpredicted is None:
            info = self._last
            return lambda: info
        policy, req, jobs = self._unpredicted
        self._unpredicted = None
        return lambda: _info(policy, req, jobs, self.stats)

    @property
    def restarts(self) -> dict[str, float]:
        """The restart cutoffs [ms] by arm of the decision `decide` just returned (a policy
        that predicts may give them: adaptive's `restart_ms`); empty for any other."""
        if self._unpredicted is not None:
            return {}
        return dict(self._last.get("restart_ms") or {})

    @last.setter
    def last(self, info: dict[str, Any]) -> None:
        self._unpredicted = None
        self._last = info

    def _entry(self, policy: PolicyBase) -> _Policy:
        e = self._policies.get(id(policy))
        if e is None or e.policy is not policy:  # (an id outlives a forgotten policy)
            e = self._policies[id(policy)] = _Policy(policy)
        return e

    # -- the state thread ------------------------------------------------------------------
    def decide(
        self, policy: PolicyBase, req: AllocationRequest, rng: np.random.Generator
    ) -> list[Job]:
        """The jobs of one race (ValueError from the policy propagates)."""
        e = self._entry(policy)
        key = (id(policy), req)
        if e.ahead:
            d = self._latest.get(key) or self._kin(key)
            if d is not None:
                self._latest.setdefault(key, d)  # (a kin's: the thread draws this one's own)
                self.reused += d.taken
                jobs, info = d.then if d.taken and d.then else (d.jobs, d.info)
                d.taken, d.asked = True, time.monotonic()
                self.last = info
                return list(jobs)
        if e.ahead or policy.decides_ahead:
            self.inline += 1
        with e.lock:
            t0 = time.perf_counter()
            jobs = policy.allocate(req, self.stats, rng)
            e.costs.append((time.perf_counter() - t0) * 1000)
            own = _own_info(policy)
            then = _then(policy, own)
            if own is not None:
                self.last = own
            else:
                self._unpredicted = (policy, req, tuple(jobs))
        # the cheapest of its last decisions: a pause of the process (GIL, scheduler) only
        # ever makes one look dearer, so a cheap policy is never sent ahead by a hiccup
        cheapest = min(e.costs)
        measured = len(e.costs) == e.costs.maxlen and cheapest > DECISION_INLINE_MAX_MS
        if e.ahead or policy.decides_ahead or measured:
            if not e.ahead:
                log.info("policy %s decides ahead (%.1f ms a decision)", policy.name, cheapest)
            e.ahead = True
            self._start_thread()
            self._latest[key] = _Decision(
                tuple(jobs), self.last, self._epoch, time.monotonic(), True, then
            )
        return jobs

    def prime(self, policy: PolicyBase, req: AllocationRequest) -> None:
        """Have the thread draw `req`'s decision before any race asks (the supervisor's
        likeliest first query, once its workers are ready): the first race of a policy that
        decides ahead decided inline, 3-5 ms before its first job (a cold decision pays its
        code's first calls too). Only for a policy that declares it decides ahead, and only
        when the request has no decision yet (nor a kin's)."""
        if not policy.decides_ahead:
            return
        e = self._entry(policy)
        key = (id(policy), req)
        if key in self._latest or self._kin(key) is not None:
            return
        e.ahead = True
        self._start_thread()
        self._inbox.put(_Prime(key))

    def refill(
        self,
        policy: PolicyBase,
        req: AllocationRequest,
        running: Sequence[Job],
        ended: Job,
        rng: np.random.Generator,
    ) -> Job | None:
        """The policy's next job for a freed core (inline: the core waits for it). A policy
        whose refill raises leaves the core idle, it never breaks the race."""
        e = self._entry(policy)
        with e.lock if policy.refill_locks else contextlib.nullcontext():
            try:
                return policy.refill(req, running, ended, self.stats, rng)
            except ValueError:
                log.exception("policy %s: refill failed", policy.name)
                return None

    def record(
        self,
        policy: PolicyBase,
        req: AllocationRequest,
        outcomes: Sequence[JobOutcome],
        contexts: tuple[str, ...] = (),
    ) -> None:
        """A race's outcomes: into the statistics (in `contexts`; none given: the request's
        own), to the policy, to the thread's replica."""
        record_race(self.stats, req, outcomes, contexts or None)
        self._epoch += 1
        e = self._entry(policy)
        item = (e if e.ahead else None, req, tuple(outcomes), contexts or None)
        if e.ahead:  # the thread may be deciding with it: it tells the policy itself
            self._inbox.put(item)
            return
        with e.lock:
            policy.observe(req, outcomes)
        if self._thread is not None:
            self._inbox.put(item)

    def _kin(self, key: tuple[int, AllocationRequest]) -> _Decision | None:
        """The newest decision of the same policy for the same request but its roadmap
        outlook (growth still needed, queries before the scene changes): those change from
        query to query while a map is not ready, and each new value would otherwise be a
        decision inline, milliseconds before the race's first job. The outlook only weighs
        whether a core grows the map; a kin's decision lags it as any decision drawn ahead
        lags the statistics."""
        pid, req = key
        want = _sans_outlook(req)
        pairs = list(self._latest.items())  # (the thread may add one meanwhile)
        kin = [d for (p, r), d in pairs if p == pid and _sans_outlook(r) == want]
        if not kin:
            return None
        d = max(kin, key=lambda d: d.epoch)
        return _Decision(d.jobs, d.info, d.epoch, d.asked, False, d.then)

    @property
    def size(self) -> int:
        """Policies and decisions held (bounded by what the supervisor keeps)."""
        return len(self._policies) + len(self._latest)

    def forget(self, policy: PolicyBase) -> None:
        """The supervisor dropped `policy` (race.races keeps a bounded set): its entry and its
        decisions go, so they neither grow memory nor outlive the object their key names."""
        pid = id(policy)
        self._policies.pop(pid, None)
        for key in [k for k in self._latest if k[0] == pid]:
            self._latest.pop(key, None)

    def close(self) -> None:
        self._inbox.put(None)
        if self._thread is not None:
            self._thread.join(5.0)

    # -- the thread ------------------------------------------------------------------------
    def _start_thread(self) -> None:
        """On the state thread: the replica starts as a copy of the statistics so far."""
        if self._thread is None:
            self._replica = copy.deepcopy(self.stats)
            self._thread = threading.Thread(
                target=self._run, args=(self._epoch,), name="decisions", daemon=True
            )
            self._thread.start()

    def _run(self, epoch: int) -> None:
        assert self._replica is not None
        ready_at = 0.0  # perf_counter: the pause after the last decision ends
        while True:
            item = self._inbox.get()
            while True:  # every record that waits, before deciding on them
                if item is None:
                    return
                if isinstance(item, _Prime):
                    self._draw(item.key, epoch, time.monotonic())
                    break
                e, req, outcomes, contexts = item
                record_race(self._replica, req, outcomes, contexts)
                epoch += 1
                if e is not None:
                    with e.lock:
                        e.policy.observe(req, outcomes)
                try:
                    item = self._inbox.get(timeout=max(0.0, ready_at - time.perf_counter()))
                except queue.Empty:
                    break
            ready_at = self._refresh(epoch)

    def _refresh(self, epoch: int) -> float:
        """Draw a new decision for every request whose decision a race has used and is older
        than `epoch` (so never more decisions than races, as if each race decided itself).
        Returns when the next round may start (perf_counter)."""
        assert self._replica is not None
        now = time.monotonic()
        spent = 0.0
        for key, d in list(self._latest.items()):
            if now - d.asked > DECISION_KEEP_S:
                self._latest.pop(key, None)  # nobody asks for it any more
                continue
            if d.epoch >= epoch or not d.taken:
                continue  # fresh already, or no race has used this one yet
            spent += self._draw(key, epoch, d.asked)
        return time.perf_counter() + DECISION_PAUSE_FACTOR * spent

    def _draw(self, key: tuple[int, AllocationRequest], epoch: int, asked: float) -> float:
        """One decision of `key` from the replica, kept as its latest; its cost [s] (0 when
        its policy is gone or failed)."""
        assert self._replica is not None
        e = self._policies.get(key[0])
        if e is None:  # forgotten meanwhile
            return 0.0
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            with e.lock:
                jobs = e.policy.allocate(key[1], self._replica, self._rng)
                info = _info(e.policy, key[1], jobs, self._replica)
                then = _then(e.policy, info)
        except Exception:
            log.exception("policy %s: a decision ahead failed", e.policy.name)
            return 0.0
        took = time.perf_counter() - t0
        self.ahead_costs.append((took * 1000.0, (time.thread_time() - c0) * 1000.0))
        self._latest[key] = _Decision(tuple(jobs), info, epoch, asked, False, then)
        self.drawn_ahead += 1
        return took


def cost_summary(costs: Iterable[tuple[float, float]]) -> dict[str, float | int | None]:
    """Decisions' (wall, CPU) costs [ms]: how many, and the median and p95 of each (what a
    decision drawn ahead takes from the races' cores)."""
    a = np.asarray(list(costs), dtype=float).reshape(-1, 2)
    out: dict[str, float | int | None] = {"n": len(a)}
    for i, name in enumerate(("wall", "cpu")):
        ps = percentiles(a[:, i], (50, 95)) if len(a) else (None, None)
        for q, v in zip((50, 95), ps, strict=True):
            out[f"{name}_p{q}_ms"] = None if v is None else round(float(v), 3)
    return out


def _sans_outlook(req: AllocationRequest) -> AllocationRequest:
    """A request as `Decisions._kin` compares it: everything but the roadmap's outlook."""
    return dataclasses.replace(req, roadmap_remaining_ms=None, map_queries_left=None)


def _own_info(policy: PolicyBase) -> dict[str, Any] | None:
    """The policy's own record of the decision it just made, if it predicts."""
    own = getattr(policy, "last_decision", None)
    if isinstance(own, dict) and "predicted_p_deadline" in own:
        return {**own, "policy": policy.name}
    return None


def _then(
    policy: PolicyBase, info: dict[str, Any] | None
) -> tuple[tuple[Job, ...], dict[str, Any]] | None:
    """The jobs and info of the races that reuse the decision the policy just made, if it
    names other jobs for them (adaptive's explore_once; its lock held)."""
    reuse = policy.reuse_jobs
    if not reuse or info is None or not isinstance(info.get("reused"), dict):
        return None
    plain = {k: v for k, v in info.items() if k != "reused"}
    return tuple(reuse), {**plain, **info["reused"], "forced_exploration": None, "reuse": True}


def _info(
    policy: PolicyBase, req: AllocationRequest, jobs: Sequence[Job], stats: TimeToSolutionStats
) -> dict[str, Any]:
    """What a decision predicted (with the policy's lock held: its last_decision is this
    decision's)."""
    own = _own_info(policy)
    if own is not None:
        return own
    keys = [j.stats_key for j in jobs if j.stats_key is not None]
    p = point_prediction(stats, keys, req.estimation_contexts(stats), req.deadline_ms)
    return {
        "jobs": [str(j) for j in jobs],
        "predicted_p_deadline": round(p, 6),
        "policy": policy.name,
    }
