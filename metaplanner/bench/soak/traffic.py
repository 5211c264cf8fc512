"""The soak's threads, each with its own Zenoh client session: plan clients, the scene writer
(the only writer of the scene: a moving obstacle at scene_hz and the hostile updates that may
apply, each followed by its removal, so SceneMirror knows every version), triggers with the
published paths, the hostile fuzzer, and the fault injector (SIGKILL, SIGSTOP/SIGCONT of the
daemon's worker processes, found through the stats' worker pids and checked to be children
of the daemon)."""

from __future__ import annotations

import json
import logging
import math
import os
import queue
import random
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec

from metaplanner.bench.soak.hostile import Hostile, Message
from metaplanner.bench.soak.launcher import SoakDaemon
from metaplanner.bench.soak.ledger import LATE_MARGIN_S, Ledger, Liveness, ask
from metaplanner.bench.soak.pathcheck import SceneMirror
from metaplanner.model.scene import Scene
from metaplanner.model.schema import ObstacleSpec, obstacle_from_spec
from metaplanner.service import messages as m

log = logging.getLogger(__name__)

#: How long a query waits for its reply beyond its deadline [s]: a reply within it counts
#: (a plan's is late after deadline + 100 ms); none within it is lost. Longer than the API
#: client's default margin so that a slow reply on a loaded machine counts as late, not lost.
QUERY_MARGIN_S = 30.0


@dataclass
class Shared:
    """What every soak thread shares."""

    daemon: SoakDaemon
    ledger: Ledger
    live: Liveness
    stop: threading.Event
    phase: list[str]  # ["main"] or ["ramp"]: which figures a plan counts in
    mirrors: dict[int, SceneMirror] = field(default_factory=dict)  # per daemon epoch
    writes: queue.Queue = field(default_factory=queue.Queue)  # hostile updates to apply
    faults: dict[str, int] = field(default_factory=lambda: {"kills": 0, "stops": 0})
    #: set from the old daemon's stop until the new one's epoch is counted: a reply or a
    #: published path seen meanwhile may come from either instance, so its scene is unknown
    restarting: threading.Event = field(default_factory=threading.Event)

    def epoch_now(self) -> int:
        """The daemon instance a reply seen now comes from (-1: unknown, a restart is on)."""
        return -1 if self.restarting.is_set() else self.daemon.epoch

    def wait_up(self) -> bool:
        """Wait while the daemon is down (the restart); False once the soak stops."""
        while not self.stop.is_set():
            if self.live.up.wait(0.2):
                return True
        return False


def plan_once(
    sh: Shared,
    client: Any,
    start: list[float],
    goal: list[float],
    deadline_ms: float,
    rid: str,
) -> None:
    """One plan through the API: counted, timed, its path kept for the check."""
    epoch = sh.epoch_now()
    payload = {"start": start, "goal": goal, "deadline_ms": deadline_ms, "id": rid}
    doc, rtt = ask(client, sh.ledger, sh.live, "plan", payload, deadline_ms / 1000 + QUERY_MARGIN_S)
    if doc is None:
        return
    if sh.epoch_now() != epoch:  # a restart came between the query and its reply
        epoch = -1
    solved = doc.get("status") == "solved"
    if rtt > deadline_ms / 1000 + LATE_MARGIN_S:
        daemon_ms = doc.get("daemon_ms")
        in_daemon = (
            isinstance(daemon_ms, (int, float)) and daemon_ms > deadline_ms + 1000 * LATE_MARGIN_S
        )
        sh.ledger.count(late=1, late_in_daemon=int(in_daemon))
        with sh.ledger.lock:
            if len(sh.ledger.late_examples) < 20:
                sh.ledger.late_examples.append(
                    f"{rid}: {rtt * 1000:.0f} ms for a {deadline_ms:g} ms deadline "
                    f"({daemon_ms} ms in the daemon), {doc.get('status')}, race "
                    f"{doc.get('time_ms')} ms, sent at "
                    f"{time.monotonic() - rtt - sh.ledger.started:.1f} s"
                )
    with sh.ledger.lock:
        sh.ledger.plans.append((sh.phase[0], rtt * 1000, deadline_ms, solved))
    if solved and doc.get("path"):
        sh.ledger.path(epoch, int(doc["scene_version"]), doc["path"], "plan")


def plan_client(sh: Shared, k: int, start: list[float], goal: list[float], deadline_ms: float):
    """A client that plans back and forth between start and goal, one query at a time."""
    with sh.daemon.client() as c:
        i = 0
        while sh.wait_up():
            a, b = (start, goal) if i % 2 == 0 else (goal, start)
            plan_once(sh, c, a, b, deadline_ms, f"load{k}-{i}")
            i += 1


def scene_writer(sh: Shared, mover: Any, hz: float) -> None:
    """Moves `mover` (an obstacle of the scenario) a few centimetres back and forth at `hz`,
    and applies the hostile updates queued by the fuzzer (each removed again at once)."""
    base = list(mover.pose.position)
    quat = list(mover.pose.quaternion)
    period, t0, n = 1.0 / hz, time.monotonic(), 0
    with sh.daemon.client() as c:
        while sh.wait_up():
            try:
                msg: Message | None = sh.writes.get_nowait()
            except queue.Empty:
                msg = None
            if msg is not None:
                _write(sh, c, msg.payload)
                if msg.fz_id:
                    _write(sh, c, json.dumps({"op": "remove", "id": msg.fz_id}).encode())
                continue
            n += 1
            dx = 0.02 * math.sin(n * 0.2)
            pose = {"position": [base[0] + dx, base[1], base[2]], "quaternion": quat}
            _write(sh, c, json.dumps({"op": "move", "id": mover.id, "pose": pose}).encode())
            time.sleep(max(0.0, t0 + n * period - time.monotonic()))


def _write(sh: Shared, client: Any, payload: bytes) -> None:
    epoch = sh.epoch_now()
    doc, _ = ask(client, sh.ledger, sh.live, "scene/update", payload, QUERY_MARGIN_S)
    if sh.epoch_now() != epoch:  # which instance applied it is unknown: no mirror learns it
        return
    mirror = sh.mirrors.get(epoch)
    if doc is None or doc.get("status") != "applied" or mirror is None:
        return
    try:
        muts = m.mutations_from_msg(m.decode(payload, m.SceneUpdateMsg))
    except m.Invalid:
        muts = None
    if muts is None or not mirror.applied(muts, int(doc["scene_version"])):
        _resync(sh, client, mirror)


def _resync(sh: Shared, client: Any, mirror: SceneMirror) -> None:
    """The mirror disagreed with the daemon: take the daemon's scene as it is now (the writer
    is the only writer, so it is the version just applied)."""
    doc, _ = ask(client, sh.ledger, sh.live, "scene", None, QUERY_MARGIN_S)
    if doc is None or "obstacles" not in doc:
        return
    obstacles = [obstacle_from_spec(msgspec.convert(o, ObstacleSpec)) for o in doc["obstacles"]]
    mirror.scene = Scene(obstacles, version=int(doc["scene_version"]))
    mirror.versions[mirror.scene.version] = tuple(mirror.scene.obstacles())


def triggers(sh: Shared, start: list[float], goal: list[float], hz: float) -> None:
    """Trigger puts at `hz`; every published path is kept for the check."""

    def on_path(doc: dict[str, Any]) -> None:
        path, version = doc.get("path"), doc.get("scene_version")
        if path and isinstance(version, int):
            sh.ledger.path(sh.epoch_now(), version, path, "published")

    with sh.daemon.client() as c:
        sub = c.paths(on_path)
        period, t0, n = 1.0 / hz, time.monotonic(), 0
        try:
            while sh.wait_up():
                n += 1
                c.send("trigger", {"start": start, "goal": goal, "id": f"t{n}"})
                sh.ledger.count(tried=1)
                time.sleep(max(0.0, t0 + n * period - time.monotonic()))
        finally:
            sub.close()


def fuzzer(sh: Shared, seed: int, dof: int, rate_hz: float, extreme: bool) -> None:
    """Hostile messages on every key; well-formed scene updates go through the writer."""
    gen = Hostile(seed, dof, extreme)
    with sh.daemon.client() as c:
        period, t0, n = 1.0 / rate_hz, time.monotonic(), 0
        while sh.wait_up():
            msg = gen.message()
            n += 1
            if msg.applies:
                sh.writes.put(msg)
            elif msg.query:
                ask(c, sh.ledger, sh.live, msg.key, msg.payload, QUERY_MARGIN_S)
            else:
                c.send(msg.key, msg.payload)
                sh.ledger.count(tried=1)
            time.sleep(max(0.0, t0 + n * period - time.monotonic()))


def faults(sh: Shared, every_s: float, seed: int, on_death: Callable[[], None]) -> None:
    """Every `every_s`: SIGKILL a worker, or SIGSTOP one and SIGCONT it after a moment, in
    turn. A daemon that died on its own is reported to on_death (which restarts it)."""
    rng = random.Random(seed)
    n = 0
    due = time.monotonic() + every_s
    with sh.daemon.client() as c:
        while not sh.stop.wait(max(0.0, due - time.monotonic())):
            due = max(due + every_s, time.monotonic())  # on a schedule, not after the work
            if not sh.daemon.running():
                on_death()
                continue
            if not sh.live.up.is_set():
                continue
            pids = _worker_pids(c, sh)
            if not pids:
                continue
            pid = rng.choice(pids)
            n += 1
            try:
                if n % 2:
                    os.kill(pid, signal.SIGKILL)
                    sh.faults["kills"] += 1
                else:
                    os.kill(pid, signal.SIGSTOP)
                    sh.faults["stops"] += 1
                    time.sleep(rng.uniform(0.2, 0.8))
                    os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass


def _worker_pids(client: Any, sh: Shared) -> list[int]:
    """Worker pids from the stats, only those that are the daemon's children."""
    try:
        workers = client.stats()["workers"]
    except Exception:
        return []
    out = []
    for w in workers:
        pid = w.get("pid") if isinstance(w, dict) else None
        if isinstance(pid, int) and _parent(pid) == sh.daemon.pid:
            out.append(pid)
    return out


def _parent(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("PPid:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None
