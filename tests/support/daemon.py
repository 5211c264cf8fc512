"""The real daemon as a separate process on a free loopback port, for tests: started with
`python -m metaplanner.cli serve` (the console script's module), ready when its liveliness
token appears, always terminated."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from metaplanner.adapters.zenoh.client import PlannerClient

REPO = Path(__file__).resolve().parents[2]
SERVE = [sys.executable, "-m", "metaplanner.cli", "serve"]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Daemon:
    proc: subprocess.Popen
    endpoint: str
    namespace: str
    out: list[str] = field(default_factory=list)
    err: list[str] = field(default_factory=list)
    client_config: str | None = None  # a Zenoh config for clients (e.g. with credentials)
    pumps: list[threading.Thread] = field(default_factory=list)

    def client(self) -> PlannerClient:
        return PlannerClient(
            self.endpoint, namespace=self.namespace, config_file=self.client_config
        )

    def output(self) -> str:
        return "".join(self.out) + "".join(self.err)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 20.0) -> int:
        """Signal the daemon and wait for it; SIGKILL (and a failing return code) if it
        does not exit in time. Its output is complete once this returns (what its workers
        wrote on their way out included)."""
        rc = self.proc.returncode
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                rc = self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
                rc = -9999
        for pump in self.pumps:
            pump.join(5)
        return self.proc.returncode if rc is None else rc


def _pump(stream, sink: list[str]) -> None:
    for line in iter(stream.readline, ""):
        sink.append(line)
    stream.close()


def start_daemon(
    *extra: str,
    namespace: str | None = None,
    timeout: float = 120.0,
    client_config: str | None = None,
) -> Daemon:
    """Start `serve` on a free loopback port; return once it is alive (its liveliness token
    is seen), or raise with its output if it exits or does not come up (within the time
    serve gives its workers to start: a loaded machine needs it). client_config: the
    Zenoh config file clients use (a daemon with authentication needs their credentials)."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    ns = namespace or f"mptest{os.getpid()}x{port}"
    proc = subprocess.Popen(
        [*SERVE, "--listen", endpoint, "--namespace", ns, *extra],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    d = Daemon(proc, endpoint, ns, client_config=client_config)
    for stream, sink in ((proc.stdout, d.out), (proc.stderr, d.err)):
        d.pumps.append(threading.Thread(target=_pump, args=(stream, sink), daemon=True))
        d.pumps[-1].start()
    up = threading.Event()
    with (
        d.client() as c,
        c.watch_alive(lambda alive: up.set() if alive else None),
    ):
        end = time.monotonic() + timeout
        while not up.wait(0.1):
            if proc.poll() is not None or time.monotonic() > end:
                d.stop(signal.SIGKILL)
                raise RuntimeError(
                    f"the daemon did not come up (rc {proc.returncode}):\n{d.output()}"
                )
    return d
