"""Local worker processes (spawn) and their pipes. Each handle has a reader thread that decodes
every frame (race/wire.py) and turns it, and the pipe's end, into a callback: a worker that
dies is noticed at once (its end of the pipe closes) and reported with its exit code."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import threading
import time
from functools import partial

from metaplanner.constants import WORKER_CLOSE_TIMEOUT_S, WORKER_NICE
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
        self._send_lock = threading.Lock()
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
        data = wire.pack(msg)
        try:
            with self._send_lock:
                self._conn.send_bytes(data)
            return True
        except (OSError, ValueError):
            return False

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
        with contextlib.suppress(OSError):
            self._conn.close()
        deadline = time.monotonic() + 1.0
        while self._reader.is_alive() and time.monotonic() < deadline:
            self._reader.join(0.05)


def local_workers(environment: EnvironmentFactory, nice: int = WORKER_NICE) -> WorkerFactory:
    """The factory of local worker processes that load their environment with `environment`
    and lower their priority by `nice` levels once ready."""
    return partial(LocalWorker, environment=environment, nice=nice)
