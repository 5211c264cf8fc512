"""A race's record: its state (Race), the data of its events (races.py's docstring lists
their fields) and the censoring class of each job's result (policies.base.record_race)."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

from metaplanner.planning.results import Status
from metaplanner.policies.base import AllocationRequest, JobOutcome, JobStatus, PolicyBase
from metaplanner.race import wire
from metaplanner.race.requests import PlanReply, PlanRequest
from metaplanner.race.slots import JobRun

#: How a job lost with its worker is reported (reports.py): no sample of the arm.
WORKER_DIED = "worker died: "


@dataclass
class Race:
    rid: int
    req: PlanRequest
    future: Future
    submitted: float  # perf_counter: plan() was called
    started: float  # perf_counter: the race started (after any queries before it)
    deadline: float  # perf_counter
    alloc: AllocationRequest
    policy: PolicyBase
    jobs: dict[str, JobRun] = field(default_factory=dict)  # sent and not yet reported
    outcomes: list[JobOutcome] = field(default_factory=list)
    tried: list[dict[str, Any]] = field(default_factory=list)
    done: bool = False  # replied
    refused: bool = False  # a bad query, found after dispatch: not recorded
    recorded: bool = False  # its outcomes are in the statistics
    rounds: int = 0
    refills: int = 0  # jobs sent to a core whose job ended early (work-conserving)
    decision: dict[str, Any] = field(default_factory=dict)  # the first round's, predicted P
    budgets: dict[str, float] = field(default_factory=dict)  # job id -> budget sent [ms]
    distrusted: set[int] = field(default_factory=set)  # slots whose path was a lie
    suspended: bool = False  # preempted: waiting in the queue to resume
    evidence: str = ""  # the roadmap's reason it could not connect start and goal, if it said
    #: that query's time [ms]: a miss of the tuner's only once another job finds a path (a
    #: query with no path, or none found in time, says nothing of the map's parameters)
    map_miss_ms: float | None = None
    #: the path a solve won with (a miss of the map reported after the win still teaches it)
    won_path: list[list[float]] | None = None
    contexts: tuple[str, ...] = ()  # where its samples are recorded (race/contexts.py)
    round_started: float = 0.0  # perf_counter: the latest round went out
    restarts: int = 0  # rounds restarted by a scene change (step 9)
    restarted: set[str] = field(default_factory=set)  # their cancelled jobs not yet reported
    slots: list[int] = field(default_factory=list)  # the cores it owns while it runs
    #: the policy's restart cutoffs by arm [ms] (step 7) and, per running job that has one,
    #: when it is cut (perf_counter)
    cutoffs: dict[str, float] = field(default_factory=dict)
    cut_at: dict[str, float] = field(default_factory=dict)
    cuts_on: dict[int, int] = field(default_factory=dict)  # slot -> its jobs cut so far
    #: its deferred start (race/races.py step 1): None once done
    settle: Callable[[], None] | None = None


def outcome(result: wire.Result) -> JobStatus:
    """The censoring class of a job's result (policies.base.record_race)."""
    status = result.status
    if status == Status.SOLVED:
        return "solved"
    if status == Status.CANCELLED:
        # cancelled while it waited behind another job: it never ran, so it is no sample
        return "void" if result.worker_ms == 0 and result.solve is None else "cancelled"
    if status == Status.TIMEOUT:
        return "timeout"
    if status == Status.INTERNAL_ERROR and result.message.startswith(WORKER_DIED):
        return "void"  # a crash of the worker, not the arm's failure
    return "failed"


def started(race: Race) -> dict[str, Any]:
    req = race.req
    return {
        "race": race.rid,
        "id": req.id,
        "start": list(req.start),
        "goal": list(req.goal),
        "deadline_ms": req.deadline_ms,
        "policy": race.policy.name,
        "context": race.alloc.context,
        "decision": race.decision,
        "started": race.started,
        "jobs": [
            {"job": r.job_id, "worker": r.slot, "arm": str(r.job)} for r in race.jobs.values()
        ],
    }


def ended(race: Race | None, reply: PlanReply, winner: JobRun | None) -> dict[str, Any]:
    return {
        "race": race.rid if race else None,
        "id": reply.id,
        "status": reply.status.value,
        "planner": reply.planner,
        "job": winner.job_id if winner else None,
        "worker": winner.slot if winner else None,
        "time_ms": reply.time_ms,
        "overhead_ms": reply.overhead_ms,
        "deadline_ms": race.req.deadline_ms if race else None,
        "predicted_p_deadline": race.decision.get("predicted_p_deadline") if race else None,
        "refills": race.refills if race else 0,
        "restarts": race.restarts if race else 0,
        "cut": sum(race.cuts_on.values()) if race else 0,
        "tried": list(reply.tried),
        "error": reply.error,
        "path": reply.path,
        "scene_version": reply.scene_version,
    }


def outcomes(race: Race) -> list[dict[str, Any]]:
    return [
        {"arm": str(o.job), "duration_ms": o.duration_ms, "status": o.status} for o in race.outcomes
    ]
