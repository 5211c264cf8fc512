"""One decision at a time, on whichever thread brings the event: the supervisor's way of owning
its state without a thread of its own.

A dedicated state thread costs every event a hop: the thread that has the event (a Zenoh
callback with a query, a pipe reader with a worker's result) queues it and the state thread
must wake up and win the GIL before anything happens, twice per race and once per cancel.
Here the thread that submits an event takes the state lock and handles it at once. If another
thread holds the lock, the event waits in a queue that the holder empties before it lets go
(it looks again after releasing, so no event is ever left behind), and the submitter returns
without waiting: a Zenoh callback never blocks on the race. Handlers see one event at a time,
in submission order, exactly as on a single thread.

Futures are resolved after the lock is released, so the callbacks they run (the service
encoding and sending a reply) never hold up the next decision. Work that no reply waits for
(a race's bookkeeping) is queued with `later` and runs after them, as an event of its own.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

log = logging.getLogger(__name__)

Stamp = Callable[[float], None]


class Combiner:
    """handle(event) runs for every submitted event, then after() (scheduling), both with the
    state lock held."""

    def __init__(self, handle: Callable[[tuple], None], after: Callable[[], None]) -> None:
        self._handle, self._after = handle, after
        self._events: deque[tuple] = deque()
        self._lock = threading.Lock()
        self._done: list[tuple[Future, Any, BaseException | None, Stamp | None]] = []
        self._later: list[Callable[[], None]] = []

    def submit(self, event: tuple) -> None:
        self._events.append(event)
        self.drain()

    def drain(self) -> None:
        while self._events:
            if not self._lock.acquire(blocking=False):
                return  # the holder handles it before it lets go, or sees it right after
            try:
                while self._events:
                    event = self._events.popleft()
                    try:
                        if event[0] == "later":
                            event[1]()
                        else:
                            self._handle(event)
                    except Exception:
                        log.exception("supervisor: event %s failed", event[0])
                    try:
                        self._after()
                    except Exception:
                        log.exception("supervisor: scheduling failed")
                done, self._done = self._done, []
                # queued before the futures resolve: an event their callers submit next
                # (a snapshot after a plan, say) comes after them
                self._events.extend(("later", fn) for fn in self._later)
                deferred, self._later = bool(self._later), []
            finally:
                self._lock.release()
            for fut, value, exc, stamp in done:
                if fut.done():
                    continue
                if stamp is not None:
                    stamp(time.perf_counter())
                if exc is not None:
                    fut.set_exception(exc)
                else:
                    fut.set_result(value)
            if deferred:  # a thread woken by a future may be waiting for this one's core
                os.sched_yield()

    def resolve(
        self,
        fut: Future,
        value: Any = None,
        exc: BaseException | None = None,
        stamp: Stamp | None = None,
    ) -> None:
        """Resolve fut once the current event is done and the lock released (handlers only).
        stamp(perf_counter) is called just before, to time the hand-over."""
        self._done.append((fut, value, exc, stamp))

    def later(self, fn: Callable[[], None]) -> None:
        """Run fn (with the state lock) once the current event's futures are resolved
        (handlers only)."""
        self._later.append(fn)

    def held(self) -> bool:
        return self._lock.locked()


class Clock:
    """The events time brings: a ("tick",) event at `want(t)`'s earliest time t (a race
    deadline, perf_counter) and at least every `every` seconds, on a thread of its own."""

    def __init__(self, submit: Callable[[tuple], None], every: float) -> None:
        self._submit, self._every = submit, every
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._next = float("inf")
        self._thread = threading.Thread(target=self._run, name="supervisor-clock", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def want(self, t: float) -> None:
        """Tick at t (or earlier); an earlier wish than the one waited for wakes the clock."""
        if t < self._next:
            self._next = t
            self._wake.set()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(10)

    def _run(self) -> None:
        """A wish that wakes the clock early only changes when it comes: the tick itself (an
        event, the supervisor's state lock, the GIL) is spent only when due."""
        last = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            due = min(last + self._every, self._next)
            if now < due:
                self._wake.wait(due - now)
                self._wake.clear()
                continue
            if now >= self._next:
                self._next = float("inf")  # this wish is met; the tick's handler says the next
            last = now
            self._submit(("tick",))
