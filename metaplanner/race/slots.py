"""Worker slots: one per core (plus one per remote worker that joined), each with the worker
process that serves it, a generation that tells a respawned worker from its predecessor, and
the jobs sent to it (the running one first, then those queued behind it on the worker).

A local worker that dies is respawned at once if it had been ready, else after a backoff that
doubles per death in a row (a broken setup must not spin). A remote worker is never respawned
here: its host starts it again and it joins as a new slot. Owned by the supervisor's state:
nothing here is thread-safe on its own.

Events emitted here: job_start {job, worker, arm, kind, race, round, started} for every job.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from metaplanner.constants import (
    RACE_MAX_REMOTE_SLOTS,
    RESPAWN_BACKOFF_FIRST_S,
    RESPAWN_BACKOFF_MAX_S,
)
from metaplanner.policies.base import Job
from metaplanner.race import wire
from metaplanner.race.events import Observers

log = logging.getLogger(__name__)

#: The slot whose worker holds the background roadmap.
ROADMAP_SLOT = 0


class WorkerHandle(Protocol):
    """The supervisor's side of one worker (race/pool.py's LocalWorker, or a remote one)."""

    @property
    def pid(self) -> int | None: ...

    def send(self, msg: wire.ToWorker) -> bool: ...

    def kill(self) -> None: ...

    def close(self) -> None: ...


#: (slot, generation, message, perf_counter when it was read)
OnMessage = Callable[[int, int, wire.FromWorker, float], None]
#: (slot, generation, reason)
OnDeath = Callable[[int, int, str], None]
WorkerFactory = Callable[[int, int, wire.Init, OnMessage, OnDeath], WorkerHandle]


@dataclass
class JobRun:
    """One job sent to a slot, from dispatch to its result. race: the race it answers (None
    for background roadmap work)."""

    job_id: str
    slot: int
    generation: int
    job: Job
    race: Any
    sent_at: float
    msg: wire.Job
    delivered: bool = False  # handed to the worker (it queues jobs behind the running one)
    cancel_at: float | None = None


@dataclass
class Slot:
    worker: WorkerHandle | None = None
    generation: int = 0
    ready: bool = False
    startup_failures: int = 0  # deaths in a row before "ready": backs the respawn off
    respawn_at: float | None = None
    factory: WorkerFactory | None = None  # None: the supervisor's local factory
    remote: bool = False
    running: JobRun | None = None
    queued: list[JobRun] = field(default_factory=list)

    def runs(self) -> list[JobRun]:
        return ([self.running] if self.running else []) + self.queued

    @property
    def respawning(self) -> bool:
        """No process now, one to come (a local worker's backoff after deaths)."""
        return self.worker is None and self.respawn_at is not None


class Slots:
    """Every slot and every job in flight. `init_message(slot)` gives the message a
    (re)spawned worker starts from (the current scene, the roadmap's parameters)."""

    def __init__(
        self,
        count: int,
        factory: WorkerFactory,
        init_message: Callable[[int], wire.Init],
        on_message: OnMessage,
        on_death: OnDeath,
        observers: Observers,
    ) -> None:
        self.slots = [Slot() for _ in range(count)]
        self._obs = observers
        self.jobs: dict[str, JobRun] = {}
        self._factory = factory
        self._init = init_message
        self._on_message, self._on_death = on_message, on_death
        self._ids = itertools.count(1)

    def __len__(self) -> int:
        return len(self.slots)

    def __getitem__(self, i: int) -> Slot:
        return self.slots[i]

    # -- processes -------------------------------------------------------------------------
    def spawn(self, i: int) -> None:
        s = self.slots[i]
        s.generation += 1
        s.ready, s.running, s.queued = False, None, []
        factory = s.factory or self._factory
        s.worker = factory(i, s.generation, self._init(i), self._on_message, self._on_death)

    def add(self, factory: WorkerFactory, remote: bool) -> int:
        """A slot for a worker that joined: the first remote slot whose worker left (so peers
        that join and leave over and over do not grow the list), else a new one; ValueError
        beyond RACE_MAX_REMOTE_SLOTS remote slots."""
        free = [
            i for i, s in enumerate(self.slots) if s.remote and s.worker is None and not s.runs()
        ]
        if remote and free:
            i = free[0]
            s = self.slots[i]
            s.factory, s.startup_failures, s.respawn_at = factory, 0, None
        else:
            if remote and sum(s.remote for s in self.slots) >= RACE_MAX_REMOTE_SLOTS:
                raise ValueError(f"{RACE_MAX_REMOTE_SLOTS} remote worker slots are in use")
            self.slots.append(Slot(factory=factory, remote=remote))
            i = len(self.slots) - 1
        self.spawn(i)
        return i

    def respawn_due(self, now: float) -> None:
        """Respawn the slots whose backoff has passed (`now`: time.monotonic())."""
        for i, s in enumerate(self.slots):
            if s.worker is None and s.respawn_at is not None and now >= s.respawn_at:
                s.respawn_at = None
                self.spawn(i)

    def ready(self, i: int) -> None:
        """The worker said ready: send what waits for it, in order."""
        s = self.slots[i]
        s.ready, s.startup_failures = True, 0
        for run in s.runs():
            if not run.delivered and s.worker is not None:
                run.delivered = s.worker.send(run.msg)

    def died(self, i: int, reason: str) -> list[JobRun]:
        """The worker in slot i is gone: respawn it (or back off, or, remote, leave the slot
        empty). Returns the jobs it had, no longer in flight."""
        s = self.slots[i]
        lost = s.runs()
        if s.remote:
            log.warning("remote worker %d left: %s", i, reason)
            s.worker, s.running, s.queued, s.ready = None, None, [], False
        elif s.ready:
            log.warning("worker %d died: %s; respawning", i, reason)
            self.spawn(i)
        else:
            s.startup_failures += 1
            delay = min(
                RESPAWN_BACKOFF_MAX_S, RESPAWN_BACKOFF_FIRST_S * 2 ** (s.startup_failures - 1)
            )
            log.error(
                "worker %d died while starting (%d in a row): %s; retrying in %.1f s",
                i,
                s.startup_failures,
                reason,
                delay,
            )
            s.worker, s.running, s.queued = None, None, []
            s.respawn_at = time.monotonic() + delay
        for run in lost:
            self.jobs.pop(run.job_id, None)
        return lost

    def live(self) -> list[int]:
        return [i for i, s in enumerate(self.slots) if s.worker is not None]

    def respawning(self) -> bool:
        """A slot without a worker will get one."""
        return any(s.respawning for s in self.slots)

    def broadcast(self, msg: wire.ToWorker) -> None:
        for s in self.slots:
            if s.worker is not None:
                s.worker.send(msg)

    def pids(self) -> list[int | None]:
        return [s.worker.pid if s.worker is not None else None for s in self.slots]

    def kill(self, i: int) -> None:
        w = self.slots[i].worker
        if w is not None:
            w.kill()

    def close(self) -> None:
        for s in self.slots:
            if s.worker is not None:
                s.worker.close()

    # -- jobs ------------------------------------------------------------------------------
    def send_job(self, i: int, job: Job, race: Any, message: Callable[[str], wire.Job]) -> JobRun:
        """Queue a job on slot i (behind what it runs) and send it if the worker is ready.
        `message(job_id)` builds the wire message."""
        s = self.slots[i]
        job_id = f"j{next(self._ids)}"
        run = JobRun(job_id, i, s.generation, job, race, time.perf_counter(), message(job_id))
        self.jobs[job_id] = run
        if s.running is None:
            s.running = run
        else:
            s.queued.append(run)
        if s.ready and s.worker is not None:
            run.delivered = s.worker.send(run.msg)
        if self._obs:  # the event's data is only built for someone
            self._obs.emit(
                "job_start",
                job=job_id,
                worker=i,
                arm=str(job),
                kind=wire.job_kind(run.msg),
                race=race.rid if race else None,
                round=race.rounds if race else None,
                started=run.sent_at,
            )
        return run

    def cancel(self, run: JobRun) -> None:
        if run.cancel_at is not None:
            return
        run.cancel_at = time.perf_counter()
        s = self.slots[run.slot]
        if s.generation == run.generation and s.worker is not None:
            s.worker.send(wire.Cancel(job=run.job_id))

    def cancel_slot(self, i: int) -> None:
        """Cancel what runs or waits on slot i, but a change to its map (new parameters, a
        path to keep): it answers no query, takes milliseconds, and lost to the next race's
        cancel it would leave `stats` showing what the map does not have."""
        for run in self.slots[i].runs():
            if not isinstance(run.msg, wire.RoadmapRetune | wire.RoadmapLearn):
                self.cancel(run)

    def finished(self, i: int, job_id: str) -> JobRun | None:
        """A result arrived for job_id on slot i: it is no longer in flight. None for a job
        not (or no longer) known."""
        run = self.jobs.pop(job_id, None)
        if run is None:
            return None
        s = self.slots[i]
        if s.running is run:
            s.running = s.queued.pop(0) if s.queued else None
        elif run in s.queued:
            s.queued.remove(run)
        return run

    def busyness(self, i: int) -> int:
        """0: idle; 1: only stopping cancelled jobs; 2: running a job that goes on."""
        runs = self.slots[i].runs()
        if not runs:
            return 0
        return 1 if all(r.cancel_at is not None for r in runs) else 2

    def idle(self, i: int) -> bool:
        s = self.slots[i]
        return s.ready and s.running is None and not s.queued

    def rows(self) -> list[dict[str, Any]]:
        """Plain data per slot, for the snapshot."""
        return [
            {
                "slot": i,
                "ready": s.ready,
                "busy": s.running is not None,
                "pid": s.worker.pid if s.worker else None,
                "respawning": s.respawning,
            }
            | ({"remote": True, "alive": s.worker is not None} if s.remote else {})
            for i, s in enumerate(self.slots)
        ]
