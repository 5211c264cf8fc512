"""`metaplanner bench-daemon`: the API's own figures, against a real daemon started as a
separate process on a free loopback port. Figures, not asserts.

- plan round trip on a trivial query (the API's overhead) p50 / p99, beside the round trip
  of a query that does not race (`scene`: Zenoh, the service and one supervisor event);
- what the race itself cost in the daemon, per stage (waited, dispatch, wire, reply, overhead =
  reply minus the winner's solve, cancel, queued: race/latency.py), from its stats;
- plan queries per second sustained with several concurrent clients;
- trigger-to-published-path latency p50 / p95 while triggers arrive at a fixed rate;
- the daemon's resident memory (all its processes) as queries accumulate."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from metaplanner.adapters.zenoh.client import PlannerClient


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tree_rss_mb(pid: int) -> float:
    """RSS of a process and all its descendants [MB] (from /proc)."""
    total = 0
    pids = [pid]
    seen = set()
    while pids:
        p = pids.pop()
        if p in seen:
            continue
        seen.add(p)
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
            children = Path(f"/proc/{p}/task/{p}/children").read_text().split()
            pids.extend(int(c) for c in children)
        except OSError:
            continue
    return total / 1024.0


class Daemon:
    def __init__(
        self, scenario: str, workers: int = 2, policy: str = "adaptive", *extra: str
    ) -> None:
        self.endpoint = f"tcp/127.0.0.1:{_free_port()}"
        self.namespace = f"bench{time.time_ns() % 10**8}"
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "metaplanner.cli",
                "serve",
                "--scenario",
                scenario,
                "--listen",
                self.endpoint,
                "--namespace",
                self.namespace,
                "--workers",
                str(workers),
                "--policy",
                policy,
                *extra,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.client = PlannerClient(self.endpoint, namespace=self.namespace)
        self.client.wait_alive(120)

    def new_client(self) -> PlannerClient:
        return PlannerClient(self.endpoint, namespace=self.namespace)

    def close(self) -> None:
        self.client.close()
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def _pct(v: list[float], ps: tuple[float, ...]) -> dict[str, float | None]:
    if not v:
        return {f"p{int(p)}": None for p in ps}
    return {f"p{int(p)}": round(float(np.percentile(v, p)), 3) for p in ps}


def round_trip(d: Daemon, start: list[float], goal: list[float], n: int) -> dict[str, Any]:
    """n plans one after the other; an unsolved one counts at the time its reply took."""
    times, statuses = [], []
    for i in range(n):
        t = time.perf_counter()
        r = d.client.plan(start, goal, deadline_ms=2000, id=str(i))
        times.append((time.perf_counter() - t) * 1000)
        statuses.append(r["status"])
    return {"queries": n, "solved": statuses.count("solved"), **_pct(times, (50, 99))}


def scene_round_trip(d: Daemon, n: int) -> dict[str, Any]:
    """A query that does not race: what Zenoh, the service and one supervisor event cost."""
    times = []
    for _ in range(n):
        t = time.perf_counter()
        d.client.scene()
        times.append((time.perf_counter() - t) * 1000)
    return {"queries": n, **_pct(times, (50, 99))}


def race_stages(d: Daemon) -> dict[str, Any]:
    """The daemon's own figures of its races so far [ms] (stats -> supervisor -> latency_ms)."""
    sup = d.client.stats()["supervisor"]
    return {
        **{
            stage: {k: v[k] for k in ("n", "p50", "p95", "p99")}
            for stage, v in sup.get("latency_ms", {}).items()
        },
        "decisions": sup.get("decisions"),
    }


def throughput(
    d: Daemon, start: list[float], goal: list[float], clients: int, seconds: float
) -> dict[str, Any]:
    """Plans per second with `clients` clients asking back to back, and each plan's round
    trip as its client saw it (an unsolved plan counts as its deadline)."""
    done: list[int] = [0] * clients
    solved: list[int] = [0] * clients
    latencies: list[float] = []
    stop = time.monotonic() + seconds
    deadline_ms = 2000.0

    def run(k: int) -> None:
        c = d.new_client()
        try:
            while time.monotonic() < stop:
                t = time.perf_counter()
                r = c.plan(start, goal, deadline_ms=deadline_ms)
                ok = r["status"] == "solved"
                latencies.append((time.perf_counter() - t) * 1000.0 if ok else deadline_ms)
                done[k] += 1
                solved[k] += ok
        finally:
            c.close()

    threads = [threading.Thread(target=run, args=(k,)) for k in range(clients)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.monotonic() - t0
    return {
        "clients": clients,
        "seconds": round(elapsed, 2),
        "queries": sum(done),
        "solved": sum(solved),
        "qps": round(sum(done) / elapsed, 2),
        "round_trip_ms": _pct(latencies, (50, 95, 99)),
    }


def triggers(
    d: Daemon, start: list[float], goal: list[float], rate_hz: float, seconds: float
) -> dict[str, Any]:
    """Triggers at a fixed rate; latency = arrival of the path published for a trigger minus
    the time that trigger was sent (timestamped in the subscriber callback, on arrival)."""
    sent: dict[str, float] = {}
    latencies: list[float] = []
    lock = threading.Lock()

    def on_path(p: dict[str, Any]) -> None:
        now = time.perf_counter()
        with lock:
            t = sent.get(str(p.get("trigger_id")))
        if t is not None:
            latencies.append((now - t) * 1000)

    handle = d.client.paths(on_path)
    try:
        n = int(rate_hz * seconds)
        t0 = time.perf_counter()
        for i in range(n):
            target = t0 + i / rate_hz
            while time.perf_counter() < target:
                time.sleep(0.0005)
            tid = f"t{i}"
            with lock:
                sent[tid] = time.perf_counter()
            d.client.trigger(start, goal, tid, deadline_ms=1000)
        settle = time.monotonic() + 3.0  # the last trigger's path, or its deadline and more
        while time.monotonic() < settle:
            t = d.client.stats()["triggers"]
            if not t["running"] and not t["pending"]:
                time.sleep(0.2)  # the last path on its way
                break
            time.sleep(0.05)
    finally:
        handle.close()
    stats = d.client.stats()
    return {
        "rate_hz": rate_hz,
        "sent": len(sent),
        "published": len(latencies),
        "dropped": stats["counters"].get("dropped_triggers"),
        **_pct(latencies, (50, 95)),
    }


def memory(
    d: Daemon, start: list[float], goal: list[float], total: int, every: int
) -> list[dict[str, Any]]:
    rows = [{"queries": 0, "rss_mb": round(_tree_rss_mb(d.proc.pid), 1)}]
    for i in range(1, total + 1):
        d.client.plan(start, goal, deadline_ms=2000)
        if i % every == 0:
            rows.append({"queries": i, "rss_mb": round(_tree_rss_mb(d.proc.pid), 1)})
    return rows


def bench_daemon(
    trivial_queries: int = 200,
    clients: int = 4,
    seconds: float = 20.0,
    rate_hz: float = 100.0,
    memory_queries: int = 10_000,
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    d = Daemon("planar-2link-spheres")
    try:
        trivial = ([0.0, 0.0], [0.3, 0.0])
        out["round_trip_scene_ms"] = scene_round_trip(d, trivial_queries)
        out["round_trip_trivial_ms"] = round_trip(d, *trivial, trivial_queries)
        out["race_trivial_ms"] = race_stages(d)
        out["triggers_trivial"] = triggers(d, *trivial, rate_hz, 5.0)
        if memory_queries:
            out["memory"] = memory(d, *trivial, memory_queries, max(1, memory_queries // 10))
    finally:
        d.close()
    d = Daemon("scara-door")
    try:
        sc = d.client.scene()
        start, goal = sc["start"], sc["goal"]
        out["throughput_scara_door"] = throughput(d, start, goal, clients, seconds)
        out["race_scara_door_ms"] = race_stages(d)
        out["triggers_scara_door"] = triggers(d, start, goal, rate_hz, 5.0)
    finally:
        d.close()
    # the same load on a daemon that races every query on every core, one at a time
    d = Daemon("scara-door", 2, "adaptive", "--no-share-cores")
    try:
        out["throughput_scara_door_one_race_at_a_time"] = throughput(
            d, start, goal, clients, seconds
        )
    finally:
        d.close()
    return out
