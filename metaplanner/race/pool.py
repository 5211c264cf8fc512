"""Local worker processes (spawn) and their pipes. Each handle has a reader thread that decodes
every frame (race/wire.py) and turns it, and the pipe's end, into a callback: a worker that
dies is noticed at once (its end of the pipe closes) and reported with its exit code. A send
never blocks the supervisor: it writes what the pipe takes at once, and a worker that is not
reading (stopped, or in a long native call) gets the rest from a writer thread, in order."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import socket
import struct
import threading
import time
from collections import deque
from functools import partial

from metaplanner.constants import WORKER_BACKLOG_MAX_BYTES, WORKER_CLOSE_TIMEOUT_S, WORKER_NICE
from metaplanner.race import wire
from metaplanner.race.environment import EnvironmentFactory
from metaplanner.race.slots import OnDeath, OnMessage, WorkerFactory
from metaplanner.race.worker import process_main

log = logging.getLogger(__name__)


class LocalWorker:
    """One worker process in slot `slot`. `generation` tells respawned workers apart so a
    late message from a dead one is never taken for its successor's. `environment` is passed
    to the process by reference (a module-level function)."""

    def __init__(
        self,
        slot: int,
        generation: int,
        init: wire.Init,
        on_message: OnMessage,
        on_death: OnDeath,
        *,
        environment: EnvironmentFactory,
        nice: int = WORKER_NICE,
    ) -> None:
        self.slot, self.generation = slot, generation
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=process_main,
            args=(child, wire.pack(init), environment, nice),
            name=f"metaplanner-worker-{slot}",
            daemon=True,
        )
        self.process.start()
        child.close()
        # the pipe is a socket pair: a second handle on it sends with MSG_DONTWAIT per call,
        # while the reader thread's reads on the first stay blocking
        self._sock = socket.socket(fileno=os.dup(self._conn.fileno()))
        self._send_lock = threading.Lock()
        self._drained = threading.Condition(self._send_lock)
        self._backlog: deque[memoryview] = deque()  # frames (or their rest) not yet written
        self._backlog_bytes = 0
        self._writer: threading.Thread | None = None
        self._broken = False
        self._closing = False
        self._on_message, self._on_death = on_message, on_death
        self._reader = threading.Thread(
            target=self._read, name=f"worker-{slot}-reader", daemon=True
        )
        self._reader.start()

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def _read(self) -> None:
        while True:
            try:
                data = self._conn.recv_bytes()
            except (EOFError, OSError):
                break
            received = time.perf_counter()
            try:
                msg = wire.unpack_from_worker(data)
            except wire.ProtocolError as e:
                log.error("worker %d sent a message that was refused: %s", self.slot, e)
                continue
            self._on_message(self.slot, self.generation, msg, received)
        self.process.join(timeout=1.0)
        if not self._closing:
            self._on_death(
                self.slot, self.generation, f"worker process exited (code {self.process.exitcode})"
            )

    def send(self, msg: wire.ToWorker) -> bool:
        """Queue one frame for the worker, in order, without waiting for its pipe; False if
        the pipe is gone. The framing is multiprocessing's (a 4-byte big-endian length), so
        the worker reads it with recv_bytes."""
        data = wire.pack(msg)
        frame = memoryview(struct.pack("!i", len(data)) + data)
        with self._send_lock:
            if self._broken:
                return False
            if not self._backlog:
                try:
                    frame = frame[self._sock.send(frame, socket.MSG_DONTWAIT) :]
                except BlockingIOError:
                    pass
                except OSError:
                    self._break()
                    return False
                if not frame:
                    return True
            if self._backlog_bytes + len(frame) > WORKER_BACKLOG_MAX_BYTES:
                log.error(
                    "worker %d has not read %d bytes of its pipe: killing it (a respawn follows)",
                    self.slot,
                    self._backlog_bytes,
                )
                self._break()
                self.process.kill()
                return False
            self._backlog.append(frame)
            self._backlog_bytes += len(frame)
            if self._writer is None:
                self._writer = threading.Thread(
                    target=self._write, name=f"worker-{self.slot}-writer", daemon=True
                )
                self._writer.start()
            self._drained.notify()
        return True

    def _write(self) -> None:
        """The backlog, written with blocking sends outside the lock; a frame leaves the
        backlog only once written, so a send that finds it non-empty queues behind it."""
        while True:
            with self._send_lock:
                while not self._backlog and not self._broken:
                    self._drained.wait()
                if self._broken:
                    return
                frame = self._backlog[0]
            try:
                n = self._sock.send(frame)
            except OSError:
                with self._send_lock:
                    self._break()
                return
            with self._send_lock:
                self._backlog_bytes -= n
                if n == len(frame):
                    self._backlog.popleft()
                else:
                    self._backlog[0] = frame[n:]

    def _break(self) -> None:
        """No more sends (under the send lock): the backlog is dropped, the writer ends."""
        self._broken = True
        self._backlog.clear()
        self._backlog_bytes = 0
        self._drained.notify_all()

    def kill(self) -> None:
        """SIGKILL, for tests of the respawn path."""
        self.process.kill()

    def close(self, timeout: float = WORKER_CLOSE_TIMEOUT_S) -> None:
        self._closing = True
        self.send(wire.Shutdown())
        self.process.join(timeout)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(1.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(1.0)
        with self._send_lock:
            self._break()
        for handle in (self._sock, self._conn):
            with contextlib.suppress(OSError):
                handle.close()
        deadline = time.monotonic() + 1.0
        while self._reader.is_alive() and time.monotonic() < deadline:
            self._reader.join(0.05)


def local_workers(environment: EnvironmentFactory, nice: int = WORKER_NICE) -> WorkerFactory:
    """The factory of local worker processes that load their environment with `environment`
    and lower their priority by `nice` levels once ready."""
    return partial(LocalWorker, environment=environment, nice=nice)
