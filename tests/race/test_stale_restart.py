"""A scene change restarts a round that has planned too long against the scene that went (race
step 9): real workers on the planar 2-link robot race a goal that is trapped when the query
arrives; the trap is removed while the race runs. With restarts the race is solved on the
new scene; with `restart_stale_s=inf` its jobs go on against the trapped replica to the
deadline. The grid's infeasible answer is off so that only the restart can end the race."""

from __future__ import annotations

import math
import threading

import pytest

from metaplanner.model.scene import Mutation, MutationOp
from metaplanner.planning.results import Status
from metaplanner.race.supervisor import PlanRequest, Supervisor
from tests.support.scenes import trap_mutations
from tests.support.supervisors import trapping_supervisor

DEADLINE_MS = 4000.0


def _supervisor(restart_stale_s: float) -> Supervisor:
    return trapping_supervisor(restart_stale_s=restart_stale_s)


def _race_while_the_trap_goes(sup, planar) -> tuple:
    traps = trap_mutations(planar, [planar.goal])
    sup.update_scene(traps).result(30)
    events: list[dict] = []
    started = threading.Event()
    sup.observe(lambda e: (events.append(e), e["event"] == "race_start" and started.set()))
    fut = sup.plan(PlanRequest(tuple(planar.start), tuple(planar.goal), DEADLINE_MS, "q"))
    assert started.wait(30)
    threading.Event().wait(0.6)  # the round plans against the trap for a while
    sup.update_scene([Mutation(MutationOp.REMOVE, m.id) for m in traps]).result(30)
    return fut.result(60), events


@pytest.mark.parametrize("restart_stale_s", [0.25, math.inf], ids=["restart", "never"])
def test_a_round_on_a_scene_that_went_is_restarted_on_the_new_one(planar, restart_stale_s):
    sup = _supervisor(restart_stale_s)
    sup.start(wait_ready=120)
    try:
        rep, events = _race_while_the_trap_goes(sup, planar)
        restarts = [e for e in events if e["event"] == "race_restart"]
        counters = sup.snapshot()["counters"]
        if not math.isinf(restart_stale_s):  # the cancelled jobs report after the reply
            for _ in range(300):
                if any(e["event"] == "race_recorded" for e in events):
                    break
                threading.Event().wait(0.1)
        recorded = [e for e in events if e["event"] == "race_recorded"]
    finally:
        sup.close()
    if math.isinf(restart_stale_s):
        # the jobs sent before the trap went cannot leave it: the race runs to its deadline
        assert rep.status == Status.TIMEOUT, rep.error
        assert not restarts and counters["stale_restarts"] == 0
        return
    assert rep.status == Status.SOLVED, rep.error
    assert len(restarts) == 1 and counters["stale_restarts"] == 1
    cancelled = set(restarts[0]["cancelled"])
    assert len(cancelled) == 2  # both cores of the first round
    tried = {t["job"]: t for t in rep.tried}
    assert cancelled <= set(tried)
    # the reply lists the jobs as they stood when it left: a cancelled job that had not
    # reported yet has no status; once the race is recorded both have reported cancelled
    assert all(tried[j].get("status", "cancelled") == "cancelled" for j in cancelled), rep.tried
    assert len(recorded) == 1
    assert sum(o["status"] == "cancelled" for o in recorded[0]["outcomes"]) >= 2, recorded
    winner = next(t for t in rep.tried if t.get("status") == "solved")
    assert winner["job"] not in cancelled  # a job of the new round found it
