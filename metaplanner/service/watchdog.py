"""A plan's reply by its deadline, whatever the supervisor is doing.

The supervisor answers every plan by its deadline when its state thread is free to; but a
long event ahead of the deadline (a scene update of thousands of obstacles, certifying a
path while the cores leave it little CPU) can hold that thread past it, and every query
that expires meanwhile would be answered late (the soak measured 100-400 ms). The watchdog
is one thread with a heap of deadlines: a plan still unanswered PLAN_REPLY_GRACE_S after its
deadline gets `timeout` from here (Once makes it the only reply; the supervisor's own,
later, is dropped), so a client's wait is bounded even when the planner is not.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
import time
from collections.abc import Callable

from metaplanner.constants import MAX_OPEN_REQUESTS
from metaplanner.service.replies import Once

log = logging.getLogger(__name__)


class DeadlineWatchdog:
    """`watch(due, once, fire)`: at `due` (time.monotonic), if `once` has not replied, call
    fire() (which replies through it; True if it sent). `fired`: how many replies it sent."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Once, Callable[[], bool]]] = []
        self._seq = itertools.count()
        self._cond = threading.Condition()
        self._closed = False
        self.fired = 0
        self._thread = threading.Thread(target=self._run, name="plan-watchdog", daemon=True)
        self._thread.start()

    def watch(self, due: float, once: Once, fire: Callable[[], bool]) -> None:
        with self._cond:
            heapq.heappush(self._heap, (due, next(self._seq), once, fire))
            if len(self._heap) > 4 * MAX_OPEN_REQUESTS:  # answered ones wait for their due
                self._heap = [e for e in self._heap if not e[2].done]
                heapq.heapify(self._heap)
            self._cond.notify()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        if self._thread is not threading.current_thread():
            self._thread.join(2.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closed and (not self._heap or self._heap[0][0] > time.monotonic()):
                    wait = self._heap[0][0] - time.monotonic() if self._heap else None
                    self._cond.wait(wait)
                if self._closed:
                    return
                _, _, once, fire = heapq.heappop(self._heap)
            if once.done:
                continue
            try:
                if fire():
                    self.fired += 1
                    log.debug("plan: answered by the watchdog (the supervisor was late)")
            except Exception:
                log.exception("plan: the watchdog's reply failed")
