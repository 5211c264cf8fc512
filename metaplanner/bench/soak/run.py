"""`metaplanner soak`: one run against a fresh daemon on loopback (issue 12 item 7).

Phases, in one run of `minutes`:
1. main (75 % of the time): together, plan clients (8, closed loop, deadline 1 s), the scene
   writer (a scenario obstacle moved at 30 Hz), triggers at 100 Hz, the hostile fuzzer on
   every key, the fault injector (a worker SIGKILLed or SIGSTOPped every 2 s), and one
   daemon restart (SIGTERM, then a new daemon on the same endpoint and namespace; clients
   wait for its liveliness token and go on) at a fifth of the phase. RSS (daemon and workers)
   is sampled every 0.25 s: "warm" is the median over the tenth of the phase that follows
   the restarted daemon's first tenth, "end" the median over its last tenth.
2. ramp (25 %): only open-loop plan arrivals at 1, 2, 4, ... plans/s, equal steps; the knee
   is the first offered rate whose p99 round trip exceeds the deadline (an unsolved reply,
   timeout or busy, counts as exceeding it); null if no step reached it.
3. check (after the clock): every solved reply's and published path's states against the
   scene version it is labelled with (pathcheck.py).
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from metaplanner import app
from metaplanner.bench.soak import traffic
from metaplanner.bench.soak.launcher import SoakDaemon
from metaplanner.bench.soak.ledger import Ledger, Liveness
from metaplanner.bench.soak.pathcheck import PathChecker, SceneMirror
from metaplanner.constants import DEFAULT_SCENARIO

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SoakConfig:
    scenario: str = DEFAULT_SCENARIO
    minutes: float = 10.0
    seed: int = 0
    workers: int = 2
    clients: int = 8
    deadline_ms: float = 1000.0
    scene_hz: float = 30.0
    trigger_hz: float = 100.0
    fuzz_hz: float = 60.0
    fault_every_s: float = 2.0
    restart: bool = True
    fuzz: bool = True
    extreme: bool = True  # hostile.Hostile's extreme kinds
    daemon_log: str | None = None  # copy the daemons' output here at the end

    def __post_init__(self) -> None:
        if not self.minutes > 0:
            raise ValueError("minutes must be > 0")
        if self.clients < 1 or self.workers < 1:
            raise ValueError("clients and workers must be >= 1")


def run_soak(config: SoakConfig) -> dict[str, Any]:
    """Run the soak; the figures of the --json document (and a few more)."""
    sc = app.scenario(config.scenario)
    daemon = SoakDaemon(config.scenario, config.workers)
    sh = traffic.Shared(daemon, Ledger(), Liveness(), threading.Event(), ["main"])
    respawns, crashes = [0], [0]
    try:
        daemon.start()
        sh.mirrors[daemon.epoch] = SceneMirror(sc.scene())
        with daemon.client() as watcher, watcher.watch_alive(sh.live):
            sh.live.up.wait(10)
            main_s = config.minutes * 60 * 0.75
            ramp_s = config.minutes * 60 * 0.25
            rss = _main_phase(config, sc, sh, main_s, respawns, crashes)
            knee, steps = _ramp(config, sc, sh, ramp_s)
            respawns[0] += _respawns(daemon)
            alive = daemon.running() and crashes[0] == 0 and watcher.is_alive(2.0)
    finally:
        sh.stop.set()
        daemon.stop()
        if config.daemon_log:
            Path(config.daemon_log).write_text(daemon.output(), encoding="utf-8")
        daemon.close()
    checker = PathChecker(sc.robot)
    t0 = time.perf_counter()
    for epoch, version, path, source in sh.ledger.paths:
        mirror = sh.mirrors.get(epoch)
        before = len(checker.colliding)
        checker.check(path, mirror.versions.get(version) if mirror else None)
        for c in checker.colliding[before:]:
            c.update(epoch=epoch, scene_version=version, source=source)
    check_s = time.perf_counter() - t0
    return _summary(config, sh, rss, knee, steps, respawns[0], crashes[0], alive, checker, check_s)


def _main_phase(
    config: SoakConfig, sc: Any, sh: traffic.Shared, seconds: float, respawns, crashes
) -> dict[str, float]:
    start, goal = [float(v) for v in sc.start], [float(v) for v in sc.goal]
    mover = sc.obstacles[0]
    restart_lock = threading.Lock()

    def restart(planned: bool) -> None:
        with restart_lock:
            if not planned:
                if sh.daemon.running():  # (restarted meanwhile)
                    return
                crashes[0] += 1
                log.error("soak: the daemon died:\n%s", sh.daemon.output()[-3000:])
            else:
                respawns[0] += _respawns(sh.daemon)
            sh.restarting.set()
            try:
                sh.daemon.stop(signal.SIGTERM)
                sh.mirrors[sh.daemon.epoch + 1] = SceneMirror(sc.scene())
                sh.daemon.start()
            finally:
                sh.restarting.clear()

    threads = [
        threading.Thread(target=traffic.plan_client, args=(sh, k, start, goal, config.deadline_ms))
        for k in range(config.clients)
    ]
    threads += [
        threading.Thread(target=traffic.scene_writer, args=(sh, mover, config.scene_hz)),
        threading.Thread(target=traffic.triggers, args=(sh, start, goal, config.trigger_hz)),
        *(
            [
                threading.Thread(
                    target=traffic.fuzzer,
                    args=(sh, config.seed, sc.robot.dof, config.fuzz_hz, config.extreme),
                )
            ]
            if config.fuzz
            else []
        ),
        threading.Thread(
            target=traffic.faults,
            args=(sh, config.fault_every_s, config.seed, lambda: restart(False)),
        ),
    ]
    for t in threads:
        t.daemon = True
        t.start()
    t0 = time.monotonic()
    samples: list[tuple[float, float]] = []  # (fraction of the phase, RSS [MB])
    restarted = not config.restart
    up_at = 0.0  # fraction of the phase: the (restarted) daemon serves
    while (elapsed := time.monotonic() - t0) < seconds:
        if not restarted and elapsed >= 0.2 * seconds:
            restarted = True
            restart(True)
            up_at = (time.monotonic() - t0) / seconds
        if restarted and sh.live.up.is_set():
            samples.append((elapsed / seconds, sh.daemon.rss_mb()))
        time.sleep(0.25)
    # the 90th percentile over a window each: a worker killed, or respawned and still
    # importing, is a dip of hundreds of MB (workers are killed every 2 s, and under load a
    # respawn takes seconds), so a median compares windows with different numbers of live
    # workers; near the top of a window every worker is up. warm once the restarted daemon has
    # served a tenth of the phase, end over the last tenth
    warm = [v for f, v in samples if up_at + 0.1 <= f < up_at + 0.2]
    rss = {
        "warm": _p90(warm or [v for _, v in samples[:20]]),
        "end": _p90([v for f, v in samples if f >= 0.9]),
    }
    sh.stop.set()
    for t in threads:
        t.join(30)
    sh.stop.clear()
    sh.phase[0] = "ramp"
    return rss


def _ramp(
    config: SoakConfig, sc: Any, sh: traffic.Shared, seconds: float
) -> tuple[float | None, list[dict[str, float]]]:
    """Open-loop plan arrivals at doubling rates; the first rate whose p99 exceeds the
    deadline (None: none did)."""
    start, goal = [float(v) for v in sc.start], [float(v) for v in sc.goal]
    rates = [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0]
    step_s = max(2.0, seconds / len(rates))
    steps: list[dict[str, float]] = []
    knee = None
    with ThreadPoolExecutor(max_workers=96) as pool, sh.daemon.client() as c:
        t_end = time.monotonic() + seconds
        for rate in rates:
            if time.monotonic() + step_s > t_end + 1.0:
                break
            first = len(sh.ledger.plans)
            n = max(2, int(rate * step_s))
            t0 = time.monotonic()
            futs = []
            for i in range(n):
                time.sleep(max(0.0, t0 + i / rate - time.monotonic()))
                a, b = (start, goal) if i % 2 == 0 else (goal, start)
                rid = f"ramp{rate:g}-{i}"
                futs.append(pool.submit(traffic.plan_once, sh, c, a, b, config.deadline_ms, rid))
            for f in futs:
                f.result()
            with sh.ledger.lock:
                mine = sh.ledger.plans[first:]
            p99 = _p99([_counted(r) for r in mine])
            steps.append({"offered_per_s": rate, "p99_ms": p99, "plans": len(mine)})
            if p99 > config.deadline_ms:
                knee = rate
                break
    return knee, steps


def _p90(values: list[float]) -> float:
    return float(np.percentile(values, 90)) if values else 0.0


def _counted(row: tuple[str, float, float, bool]) -> float:
    """A plan's round trip as the figures count it: an unsolved one exceeds its deadline."""
    _, rtt_ms, deadline_ms, solved = row
    return rtt_ms if solved else max(rtt_ms, deadline_ms + 1.0)


def _p99(values: list[float]) -> float:
    return float(np.percentile(values, 99)) if values else 0.0


def _respawns(daemon: SoakDaemon) -> int:
    try:
        with daemon.client() as c:
            return int(c.stats()["supervisor"]["respawns"])
    except Exception:
        return 0


def _summary(
    config: SoakConfig,
    sh: traffic.Shared,
    rss: dict[str, float],
    knee: float | None,
    steps: list[dict[str, float]],
    respawns: int,
    crashes: int,
    alive: bool,
    checker: PathChecker,
    check_s: float,
) -> dict[str, Any]:
    led = sh.ledger
    main = [_counted(r) for r in led.plans if r[0] == "main"]
    return {
        "scenario": config.scenario,
        "minutes": config.minutes,
        "seed": config.seed,
        "extreme": config.extreme,
        "messages_tried": led.tried,
        "replies": led.replies,
        "lost": led.lost,
        "duplicates": led.duplicates,
        "late": led.late,
        "late_in_daemon": led.late_in_daemon,
        "unstructured": led.unstructured,
        "refused_while_down": led.refused_while_down,
        "not_connected": led.not_connected,
        "crashes_survived": sh.faults["kills"] + sh.faults["stops"],
        "worker_kills": sh.faults["kills"],
        "worker_stops": sh.faults["stops"],
        "respawns": respawns,
        "daemon_crashes": crashes,
        "paths_checked": checker.counts.checked,
        "paths_unverifiable": checker.counts.unverifiable,
        "paths_unknown_version": checker.counts.unknown_version,
        "paths_absurd_scene": checker.counts.absurd_scene,
        "fcl_pairs_checked": checker.counts.pairs,
        "colliding_paths": checker.counts.colliding,
        "check_ms_per_path": round(check_s * 1000 / max(1, checker.counts.checked), 3),
        "plans_under_load": len(main),
        "solved_under_load": sum(1 for r in led.plans if r[0] == "main" and r[3]),
        "p50_ms_under_load": round(float(np.percentile(main, 50)), 1) if main else 0.0,
        "p99_ms_under_load": round(_p99(main), 1),
        "knee_plans_per_s": knee,
        "ramp": steps,
        "rss_mb": {"warm": round(rss["warm"], 1), "end": round(rss["end"], 1)},
        "daemon_alive": bool(alive),
        "statuses": dict(sorted(led.statuses.items())),
        "lost_examples": led.lost_examples,
        "late_examples": led.late_examples,
        "colliding_examples": checker.colliding[:5],
    }
