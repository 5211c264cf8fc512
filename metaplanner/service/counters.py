"""What the stats reply counts: queries and replies per key, puts, errors, invalid messages,
plan statuses, the recent errors and the allocation of the latest race. Thread-safe: every
handler and completion callback counts here."""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from metaplanner.constants import RECENT_ERRORS
from metaplanner.planning.results import Status
from metaplanner.race.supervisor import PlanReply

log = logging.getLogger(__name__)

#: The queryable keys (each query gets exactly one reply).
QUERY_KEYS = ("plan", "scene", "stats", "scene/update", "guidance")
#: Reply statuses that are not errors.
#: (no_path: a guidance query while no valid path exists is answered, not failed.)
OK_STATUSES = frozenset({Status.SOLVED.value, Status.TIMEOUT.value, "applied", "ok", "no_path"})
#: Statuses that mean the message itself was wrong (counted as invalid_messages).
_INVALID = frozenset({Status.INVALID_REQUEST.value, Status.OUT_OF_BOUNDS.value})


class Counters:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._queries = {k: {"queries": 0, "replies": 0} for k in QUERY_KEYS}
        self._puts = {
            "scene/update": {"received": 0, "applied": 0, "invalid": 0},
            "trigger": {"received": 0, "invalid": 0},
        }
        self._plan_statuses: dict[str, int] = {}
        self._watchdog = 0  # plans answered by the watchdog (service/watchdog.py)
        self._errors = 0  # replies and puts with a status other than solved / timeout / applied
        self._invalid = 0  # messages that failed validation, on every key
        self._recent: deque[dict[str, Any]] = deque(maxlen=RECENT_ERRORS)
        self._allocation: dict[str, Any] = {}
        self._put_sources: dict[str, Callable[[], dict[str, int]]] = {}

    def add_put_source(self, name: str, counts: Callable[[], dict[str, int]]) -> None:
        """Puts counted elsewhere (the observations key) that stats lists under `name`."""
        self._put_sources[name] = counts

    def query(self, key: str) -> None:
        with self._lock:
            self._queries[key]["queries"] += 1

    def reply(self, key: str, status: str) -> None:
        """A reply went out (exactly once per query); a status that is not OK is an error."""
        with self._lock:
            self._queries[key]["replies"] += 1
            if status not in OK_STATUSES:
                self._errors += 1

    def plan_status(self, status: str) -> None:
        with self._lock:
            self._plan_statuses[status] = self._plan_statuses.get(status, 0) + 1

    def watchdog_reply(self) -> None:
        """A plan answered `timeout` by the watchdog: the supervisor was late."""
        with self._lock:
            self._watchdog += 1

    def put(self, key: str, event: str) -> None:
        """A put on `key` was received, applied or invalid."""
        with self._lock:
            self._puts[key][event] += 1

    def put_failed(self) -> None:
        """A put that failed: no reply counts it, so it is counted here."""
        with self._lock:
            self._errors += 1

    def error(self, key: str, status: str, error: str, rid: str = "") -> None:
        """Into recent_errors (and the log); invalid messages are also counted."""
        entry = {"key": key, "status": status, "error": error, "at": round(time.time(), 3)}
        if rid:
            entry["id"] = rid
        with self._lock:
            self._recent.append(entry)
            if status in _INVALID:
                self._invalid += 1
        log.info("%s: %s: %s", key, status, error)

    def allocation(self, rep: PlanReply) -> None:
        """The latest race: which arms ran where and who won."""
        with self._lock:
            self._allocation = {
                "query": rep.id,
                "status": rep.status.value,
                "planner": rep.planner,
                "jobs": list(rep.tried),
            }

    def last_allocation(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._allocation)

    def recent_errors(self) -> list[dict[str, Any]]:
        with self._lock:
            return list(self._recent)

    def puts(self, key: str) -> dict[str, int]:
        with self._lock:
            return dict(self._puts[key])

    def snapshot(self, dropped_triggers: int) -> dict[str, Any]:
        """queries / replies over every queryable (equal when nothing is in flight), errors
        (replies and puts with a status other than solved, timeout, applied), dropped
        triggers, plans the watchdog answered, and the same per key."""
        with self._lock:
            per_key = {k: dict(v) for k, v in self._queries.items()}
            return {
                "queries": sum(v["queries"] for v in per_key.values()),
                "replies": sum(v["replies"] for v in per_key.values()),
                "errors": self._errors,
                "dropped_triggers": dropped_triggers,
                "invalid_messages": self._invalid,
                "keys": {
                    **per_key,
                    "scene/update (put)": dict(self._puts["scene/update"]),
                    "trigger (put)": dict(self._puts["trigger"]),
                    **{name: counts() for name, counts in self._put_sources.items()},
                },
                "plan_statuses": dict(self._plan_statuses),
                "plan_watchdog_replies": self._watchdog,
            }
