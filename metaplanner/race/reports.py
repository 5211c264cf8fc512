"""What the workers report, turned into the supervisor's state: a worker ready (its queued jobs
go out), a fatal error (logged), a job's result, a worker's death (its jobs end as failed, the
slot is respawned). Every job's end passes here once: its cancel latency, the roadmap's report,
the job_end event, then the race it belongs to (races.py), or, for growth a race lent its
core to, that race.

Events emitted here: worker_ready {worker, pid, generation}, worker_died {worker, reason,
generation}, job_end {job, worker, arm, kind, race, status, message, started, ended,
total_time_ms, worker_ms, query_time_ms, cancel_latency_ms, roadmap}.
"""

from __future__ import annotations

import logging
import time
from collections.abc import MutableSequence
from typing import Any

from metaplanner.planning.results import Status
from metaplanner.race import wire
from metaplanner.race.background import Background
from metaplanner.race.events import Observers
from metaplanner.race.latency import Latencies
from metaplanner.race.races import Races
from metaplanner.race.records import WORKER_DIED
from metaplanner.race.slots import ROADMAP_SLOT, JobRun, Slots

log = logging.getLogger(__name__)


class WorkerReports:
    """Owned by the supervisor's state (its methods run with it held)."""

    def __init__(
        self,
        slots: Slots,
        background: Background,
        races: Races,
        observers: Observers,
        latencies: Latencies,
        counters: dict[str, Any],
        deaths: MutableSequence[dict[str, Any]],
    ) -> None:
        self._slots, self._background, self._races = slots, background, races
        self._obs, self._latencies = observers, latencies
        self._counters, self._deaths = counters, deaths

    def message(self, slot: int, generation: int, msg: wire.FromWorker, received: float) -> None:
        if generation != self._slots[slot].generation:
            return  # a message from a worker that has since been replaced
        if isinstance(msg, wire.Ready):
            self._slots.ready(slot)
            self._obs.emit("worker_ready", worker=slot, pid=msg.pid, generation=generation)
            if all(s.ready for s in self._slots.slots):
                self._races.prime()
        elif isinstance(msg, wire.Fatal):
            log.error("worker %d cannot run: %s", slot, msg.message)
        elif isinstance(msg, wire.SceneApplied):
            if slot == ROADMAP_SLOT:
                self._background.scene_applied(msg)
        elif isinstance(msg, wire.Result):
            run = self._slots.finished(slot, msg.job)
            if run is not None:
                self._ended(run, msg, received)

    def died(self, slot: int, generation: int, reason: str) -> None:
        if generation != self._slots[slot].generation:
            return
        self._counters["respawns"] += 1
        self._deaths.append({"slot": slot, "reason": reason, "at": time.time()})
        self._obs.emit("worker_died", worker=slot, reason=reason, generation=generation)
        if slot == ROADMAP_SLOT:
            self._background.worker_lost()
        for run in self._slots.died(slot, reason):
            lost = wire.Result(
                job=run.job_id,
                kind=wire.job_kind(run.msg),
                status=Status.INTERNAL_ERROR,
                message=f"{WORKER_DIED}{reason}"[:1000],
            )
            self._ended(run, lost, time.perf_counter())

    def _ended(self, run: JobRun, result: wire.Result, received: float) -> None:
        """Every job's end: cancel latency, the roadmap's report, the job_end event; then the
        race it belongs to, if any."""
        status = result.status
        cancel_ms = (received - run.cancel_at) * 1000.0 if run.cancel_at is not None else None
        if cancel_ms is not None and status == Status.CANCELLED:
            self._latencies.add("cancel", cancel_ms)
        self._background.report(result)
        solve = result.solve
        if self._obs:  # the event's data is only built for someone
            self._obs.emit(
                "job_end",
                job=run.job_id,
                worker=run.slot,
                arm=str(run.job),
                kind=run.job.kind,
                race=run.race.rid if run.race else None,
                status=status.value,
                message=result.message or None,
                started=run.sent_at,
                ended=received,
                total_time_ms=solve.total_time_ms if solve else None,
                worker_ms=result.worker_ms,
                query_time_ms=solve.query_time_ms if solve else None,
                cancel_latency_ms=cancel_ms,
                roadmap=dict(self._background.info) if run.job.kind != "solve" else None,
            )
        if run.race is not None:
            self._races.job_ended(run, result, received)
        elif run.job.kind == "roadmap_grow":
            self._races.growth_ended(run)
