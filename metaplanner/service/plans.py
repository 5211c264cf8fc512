"""`<ns>/plan`: validate the request, hand it to the supervisor's race, reply from the race's
completion (the supervisor thread), so a transport callback never waits for a solve."""

from __future__ import annotations

import logging
import time
from concurrent.futures import Future

import msgspec

from metaplanner.constants import PLAN_REPLY_GRACE_S
from metaplanner.planning.results import Status
from metaplanner.race.supervisor import PlanReply, PlanRequest
from metaplanner.service import messages as m
from metaplanner.service.counters import OK_STATUSES
from metaplanner.service.replies import Once, Send, Shared, plan_error
from metaplanner.service.watchdog import DeadlineWatchdog

log = logging.getLogger(__name__)

#: Statuses a plan reply may carry (the supervisor's CANCELLED never reaches a client).
_PLAN_STATUSES = {s.value for s in Status} - {Status.CANCELLED.value}


class PlanQueries:
    def __init__(self, shared: Shared) -> None:
        self.sup = shared.sup
        self._requests, self._counters, self._version = (
            shared.requests,
            shared.counters,
            shared.version,
        )
        self.watchdog = DeadlineWatchdog()

    def handle(self, payload: bytes | None, send: Send) -> None:
        received = time.perf_counter()
        once = self._requests.open("plan", send)
        if once is None:
            return
        try:
            msg = m.decode(payload, m.PlanRequestMsg)
            if msg.policy is not None:
                cfg = self.sup.config
                m.check_policy(msg.policy, cfg.arms, cfg.roadmap_arm)
            q = m.check_query(self.sup.scenario.robot, msg.start, msg.goal)
            req = PlanRequest(
                q.start, q.goal, msg.deadline_ms or m.DEFAULT_DEADLINE_MS, msg.id, msg.policy
            )
            due = time.monotonic() + req.deadline_ms / 1000.0 + PLAN_REPLY_GRACE_S
            self.sup.plan(req).add_done_callback(lambda f: self._done(f, once, req, received))
            self.watchdog.watch(due, once, lambda: self._late(once, req, received))
        except m.Invalid as e:
            rid = m.request_id(payload)
            self._counters.error("plan", e.status.value, e.message, rid)
            msg = plan_error(e.status, e.message, rid, self._version.value)
            self._reply(once, msg, received)
        except Exception as e:
            log.exception("plan: request failed")
            error = f"{type(e).__name__}: {e}"
            rid = m.request_id(payload)
            msg = plan_error(Status.INTERNAL_ERROR, error, rid, self._version.value)
            self._reply(once, msg, received)

    def _done(self, f: Future, once: Once, req: PlanRequest, received: float) -> None:
        try:
            rep: PlanReply = f.result()
            self._counters.allocation(rep)
            d = rep.to_dict()
            status = d["status"] if d["status"] in _PLAN_STATUSES else Status.INTERNAL_ERROR.value
            error = (
                d.get("error")
                if status == d["status"]
                else f"unexpected status {d['status']!r}: {d.get('error')}"
            )
            msg = m.PlanReplyMsg(
                api=m.API_VERSION,
                status=status,  # type: ignore[arg-type]
                path=d["path"],
                planner=d["planner"],
                time_ms=d["time_ms"],
                scene_version=d["scene_version"],
                id=d["id"],
                error=error,
                tried=d["tried"],
            )
            if msg.status not in OK_STATUSES:
                self._counters.error("plan", msg.status, msg.error or "", req.id)
        except Exception as e:
            log.exception("plan %r: failed", req.id)
            error = f"{type(e).__name__}: {e}"
            msg = plan_error(Status.INTERNAL_ERROR, error, req.id, self._version.value)
            self._counters.error("plan", msg.status, msg.error or "", req.id)
        self._reply(once, msg, received)

    def _late(self, once: Once, req: PlanRequest, received: float) -> bool:
        """The watchdog's reply: the deadline passed and the supervisor has not answered."""
        error = (
            "no path by the deadline (answered by the daemon's watchdog "
            f"{PLAN_REPLY_GRACE_S * 1000:g} ms after it: the planner was held up)"
        )
        msg = plan_error(Status.TIMEOUT, error, req.id, self._version.value)
        sent = self._reply(once, msg, received)
        if sent:
            self._counters.watchdog_reply()
        return sent

    def close(self) -> None:
        self.watchdog.close()

    def _reply(self, once: Once, msg: m.PlanReplyMsg, received: float) -> bool:
        msg = msgspec.structs.replace(msg, daemon_ms=_ms_since(received))
        try:
            data = m.to_bytes(msg)
        except Exception as e:  # e.g. a non-finite number: still one reply
            msg = plan_error(
                Status.INTERNAL_ERROR, f"reply not encodable: {e}", msg.id, msg.scene_version
            )
            msg = msgspec.structs.replace(msg, daemon_ms=_ms_since(received))
            data = m.to_bytes(msg)
        if once(data, msg.status):
            self._counters.plan_status(msg.status)
            return True
        return False


def _ms_since(t: float) -> float:
    return round((time.perf_counter() - t) * 1000.0, 3)
