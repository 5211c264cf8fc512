"""A worker process: its own OMPL, FCL world and scene replica, one job at a time.

The same loop serves a local process over a pipe (race/pool.py) and a worker on another host
over Zenoh (adapters/zenoh/workers.py): a `Channel` carries frames of the typed protocol
(race/wire.py), decoded here once. Every job gets exactly one Result, whatever happens to it
(solved, failed, cancelled before or while it ran).

Who reads the channel depends on what the worker does. Idle, the main thread reads it itself,
so a job starts the moment it arrives (no hand-over to another thread). While a job runs, a
listener thread reads it instead: a cancel trips the running job's token at once, a job queued
behind it that is cancelled is answered at once and never runs (cancel-and-go: the next race's
job is not held up by a loser that never started), and anything else waits for the main thread.
When the job ends, the main thread takes the channel back (it wakes the listener through a
self-pipe and waits until it has let go). The worker lowers the interpreter's switch interval so
the listener gets the GIL within a fraction of a millisecond (WORKER_SWITCH_INTERVAL_S).
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Iterator
from multiprocessing.connection import wait
from typing import Any, Protocol

import msgspec

from metaplanner.constants import WORKER_NICE, WORKER_SWITCH_INTERVAL_S
from metaplanner.planning.cancel import CancelToken
from metaplanner.planning.results import Status
from metaplanner.race.environment import EnvironmentFactory, RaceEnvironment
from metaplanner.race.jobs import WorkerState
from metaplanner.race.wire import (
    Cancel,
    Fatal,
    FromWorker,
    Init,
    Job,
    ProtocolError,
    Ready,
    Result,
    SceneUpdate,
    Shutdown,
    ToWorker,
    job_kind,
    pack,
    unpack_to_worker,
)

log = logging.getLogger(__name__)


class Channel(Protocol):
    """What a worker talks through: a multiprocessing Connection, or the Zenoh adapter's
    (which feeds one). fileno: readable when a frame waits (for connection.wait)."""

    def send_bytes(self, data: bytes) -> None: ...

    def recv_bytes(self) -> bytes: ...

    def fileno(self) -> int: ...


def load_environment(init: Init, factory: EnvironmentFactory) -> RaceEnvironment:
    """The supervisor's scenario, by its name or file; a worker on another host, where that
    file is not, falls back to the scenario's own name."""
    try:
        return factory(init.scenario)
    except Exception:
        if not init.scenario_name or init.scenario_name == init.scenario:
            raise
        return factory(init.scenario_name)


class _Loop:
    """The worker loop's shared state (module docstring)."""

    def __init__(self, channel: Channel, index: int) -> None:
        self.channel, self.index = channel, index
        self._send_lock = threading.Lock()
        self.lock = threading.Condition()
        self.inbox: deque[tuple[ToWorker, float]] = deque()  # read by the listener, not handled
        self.queued: set[str] = set()  # jobs in the inbox
        self.dropped: set[str] = set()  # of those, cancelled (answered already)
        self.running: tuple[str, CancelToken] | None = None
        self.listening = False  # whose turn it is to read: the listener's while a job runs
        self.parked = True  # the listener is not reading
        self.closed = False
        self._wake_r, self._wake_w = os.pipe()

    def send(self, msg: FromWorker) -> None:
        data = pack(msg)
        with self._send_lock:
            self.channel.send_bytes(data)

    def read(self) -> tuple[ToWorker, float] | None:
        """One message from the channel (None at its end); refused frames are logged."""
        while True:
            try:
                data = self.channel.recv_bytes()
            except (EOFError, OSError):
                return None
            arrived = time.perf_counter()
            try:
                return unpack_to_worker(data), arrived
            except ProtocolError as e:
                log.error("worker %d: refused a message: %s", self.index, e)

    def take(self, msg: ToWorker, arrived: float, scene_version: int) -> None:
        """On the listener, during a job: a cancel acts at once; the rest waits."""
        if isinstance(msg, Cancel):
            with self.lock:
                running = self.running
                early = msg.job in self.queued and msg.job not in self.dropped
                if early:
                    self.dropped.add(msg.job)
                job = next((m for m, _ in self.inbox if getattr(m, "job", None) == msg.job), None)
            if running is not None and running[0] == msg.job:
                running[1].cancel()
            elif early and job is not None:
                self.send(_cancelled(job, scene_version, "cancelled before it started"))
            return  # unknown: it has ended and its result is on the way
        with self.lock:
            self.inbox.append((msg, arrived))
            if isinstance(msg, Job):
                self.queued.add(msg.job)

    # -- the hand-over of the channel -----------------------------------------------------
    def listen(self, state: WorkerState) -> None:
        while True:
            with self.lock:
                self.lock.wait_for(lambda: self.listening or self.closed)
                if self.closed:
                    return
                self.parked = False
            while True:
                ready = wait([self.channel, self._wake_r])
                if self._wake_r in ready:
                    os.read(self._wake_r, 64)
                if self.channel in ready:
                    item = self.read()
                    if item is None:
                        with self.lock:
                            self.closed = self.parked = True
                            self.lock.notify_all()
                        return
                    self.take(*item, state.scene.version)
                with self.lock:
                    if not self.listening:
                        self.parked = True
                        self.lock.notify_all()
                        break

    def hand_to_listener(self, job: str, token: CancelToken) -> None:
        with self.lock:
            self.running = (job, token)
            self.listening = True
            self.lock.notify_all()

    def take_back(self) -> None:
        """The job ended: the listener lets go of the channel (the main thread reads again)."""
        with self.lock:
            self.running = None
            self.listening = False
        os.write(self._wake_w, b"x")
        with self.lock:
            self.lock.wait_for(lambda: self.parked)

    def close(self) -> None:
        with self.lock:
            self.closed = True
            self.lock.notify_all()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)


def serve(
    channel: Channel,
    init: Init,
    environment: EnvironmentFactory,
    nice: int = 0,
    *,
    own_process: bool = False,
) -> None:
    """The worker loop on any channel. Returns when the channel closes or on shutdown. nice:
    added to the process's niceness once it is ready (below the supervisor, which must answer
    on time; not while starting, so a respawn is not slowed by the workers it replaces).
    own_process: the process is this worker's alone, so its startup heap is frozen once
    ready (startup_heap_frozen)."""
    sys.setswitchinterval(WORKER_SWITCH_INTERVAL_S)
    loop = _Loop(channel, init.worker)
    try:
        state = WorkerState(init, load_environment(init, environment))
        state.warm_up()
    except Exception as e:  # a worker that cannot start says why, then ends
        loop.send(Fatal(f"{type(e).__name__}: {e}"[:1000]))
        return
    if nice:
        with contextlib.suppress(OSError):
            os.nice(nice)
    listener = threading.Thread(target=loop.listen, args=(state,), name="worker-listener")
    listener.daemon = True
    listener.start()
    loop.send(Ready(worker=state.index, pid=os.getpid(), scene_version=state.scene.version))
    try:
        with startup_heap_frozen(own_process):
            _main(loop, state)
    finally:
        loop.close()


def _main(loop: _Loop, state: WorkerState) -> None:
    while True:
        with loop.lock:
            item = loop.inbox.popleft() if loop.inbox else None
            closed = loop.closed
        if item is None:
            if closed:
                return
            item = loop.read()  # idle: read the channel directly
            if item is None:
                return
        msg, arrived = item
        if isinstance(msg, Shutdown):
            return
        if isinstance(msg, Cancel):
            continue  # its job has ended (cancels of running or queued jobs act at once)
        if isinstance(msg, SceneUpdate):
            try:
                loop.send(state.apply_scene(msg))
            except Exception as e:
                loop.send(Fatal(f"scene update failed: {e}"[:1000]))
                return
            continue
        if isinstance(msg, Init):
            log.error("worker %d: a second init message, ignored", state.index)
            continue
        with loop.lock:
            loop.queued.discard(msg.job)
            if msg.job in loop.dropped:  # cancelled while it waited: answered already
                loop.dropped.discard(msg.job)
                continue
        _run(loop, state, msg, arrived)


def _run(loop: _Loop, state: WorkerState, job: Job, arrived: float) -> None:
    token = CancelToken()
    started = time.perf_counter()
    loop.hand_to_listener(job.job, token)
    try:
        reply = state.run(job, token)
    except Exception as e:
        log.error("worker job %s failed: %s", job.job, traceback.format_exc())
        reply = Result(
            job=job.job,
            kind=job_kind(job),
            status=Status.INTERNAL_ERROR,
            message=f"{type(e).__name__}: {e}"[:1000],
            worker_ms=(time.perf_counter() - started) * 1000,
            scene_version=state.scene.version,
        )
    loop.send(msgspec.structs.replace(reply, queued_ms=(started - arrived) * 1000))
    loop.take_back()


def _cancelled(job: Job, scene_version: int, why: str) -> Result:
    return Result(
        job=job.job,
        kind=job_kind(job),
        status=Status.CANCELLED,
        message=why,
        scene_version=scene_version,
    )


@contextlib.contextmanager
def startup_heap_frozen(own_process: bool = True) -> Iterator[None]:
    """Keep what a process built while starting out of every later garbage collection: the
    imports (OMPL, numba, FCL) and the scene leave ~150,000 tracked objects, and a full
    collection over them took 120-550 ms with the GIL held on a loaded 2-core machine (the
    daemon's replies then came late). No collection first: freezing is a list splice, while
    a collection here held the GIL 240 ms just as the first clients' queries arrived. Only
    for a process metaplanner owns (serve, a worker process): cyclic garbage among frozen
    objects is never collected. Thawed on the way out, so that the interpreter's last
    collection still breaks the import-time cycles of OMPL's bindings (left frozen, nanobind
    reports their objects "leaked" at every exit)."""
    if not own_process:
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def process_main(
    conn: Any, init_bytes: bytes, environment: EnvironmentFactory, nice: int = WORKER_NICE
) -> None:
    """Entry point of a local worker process (multiprocessing, spawn)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the daemon decides when workers end
    logging.basicConfig(
        level=logging.WARNING, format=f"%(levelname)s worker[{os.getpid()}] %(name)s: %(message)s"
    )
    try:
        init = unpack_to_worker(init_bytes)
        if not isinstance(init, Init):
            raise ProtocolError(f"the first message must be init, got {type(init).__name__}")
        serve(conn, init, environment, nice=nice, own_process=True)
    finally:
        with contextlib.suppress(OSError):
            conn.close()
