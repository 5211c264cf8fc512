"""What the soak's clients saw, counted in one place: every message tried, every reply (one
per query, or a duplicate, or none: lost), late plan replies, plan round trips, the paths to
check. A query that got no reply while the daemon was down (its liveliness token gone, e.g.
during the planned restart) is counted as `refused_while_down`, not lost."""

from __future__ import annotations

import json
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from metaplanner.adapters.zenoh.client import PlannerClient
from metaplanner.adapters.zenoh.server import DaemonNotSeen

#: A plan reply later than its deadline plus this, from the client's send [s], is late.
LATE_MARGIN_S = 0.1
#: A query with no reply at all is counted as refused_while_down if the daemon's token
#: disappears within this long after it [s] (the query and the token's news race).
DOWN_GRACE_S = 2.0


class Liveness:
    """The daemon's liveliness as the clients see it: `up` while its token is present; `gen`
    counts every appearance and disappearance (a query that spans one may find no daemon)."""

    def __init__(self) -> None:
        self.up = threading.Event()
        self.gen = 0
        self._lock = threading.Lock()

    def __call__(self, alive: bool) -> None:
        with self._lock:
            self.gen += 1
            if alive:
                self.up.set()
            else:
                self.up.clear()


@dataclass
class Ledger:
    tried: int = 0
    replies: int = 0
    lost: int = 0
    duplicates: int = 0
    late: int = 0
    #: late replies that were late already when the daemon sent them (its daemon_ms beyond
    #: the deadline + 100 ms); the others lost their time between the client and the daemon
    late_in_daemon: int = 0
    unstructured: int = 0  # a reply that is not a JSON object of the API (with its "api")
    refused_while_down: int = 0
    #: a query that ended at once with no reply while the querying client's own session saw
    #: no daemon token (it was still reconnecting after the restart; the shared watcher had
    #: seen the new daemon already): the daemon never had it, so it is no lost reply
    not_connected: int = 0
    statuses: Counter = field(default_factory=Counter)
    lost_examples: list[str] = field(default_factory=list)
    #: the first late plan replies: round trip, deadline, status, the daemon's race time
    late_examples: list[str] = field(default_factory=list)
    #: (phase, round trip [ms], deadline [ms], solved) of every plan of the load clients
    plans: list[tuple[str, float, float, bool]] = field(default_factory=list)
    #: (epoch, scene_version, path, source) of every solved reply and published path
    #: (the paths as arrays: nested lists were ~20 tracked objects a path, and the soak's own
    #: garbage collections over 10,000 paths held its clients' GIL for 100 ms and more)
    paths: list[tuple[int, int, np.ndarray | list, str]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    started: float = field(default_factory=time.monotonic)

    def count(self, **kw: int) -> None:
        with self.lock:
            for k, v in kw.items():
                setattr(self, k, getattr(self, k) + v)

    def path(self, epoch: int, version: int, path: list[list[float]], source: str) -> None:
        try:
            states: np.ndarray | list = np.asarray(path, dtype=float)
        except (TypeError, ValueError):  # (ragged: kept as it came, for the check to judge)
            states = path
        with self.lock:
            self.paths.append((epoch, version, states, source))


def ask(
    client: PlannerClient,
    ledger: Ledger,
    live: Liveness,
    key: str,
    payload: bytes | dict | list | None,
    timeout_s: float,
) -> tuple[dict[str, Any] | None, float]:
    """One query, every reply counted; the first reply as a dict (None if none or not
    structured) and the round trip [s]."""
    gen, was_up = live.gen, live.up.is_set()
    t0, m0 = time.perf_counter(), time.monotonic()
    not_seen = False  # the query ended because this client's session saw no daemon
    try:
        replies = client.request_all(key, payload, timeout_s=timeout_s)
    except DaemonNotSeen as e:
        replies, not_seen, err = [], True, str(e)
    except Exception as e:  # the session itself failed: no reply
        replies = []
        err = f"{type(e).__name__}: {e}"
    else:
        err = "no reply"
    rtt = time.perf_counter() - t0
    ledger.count(tried=1)
    answered = [(ok, data) for ok, data in replies if ok or _structured(data) is not None]
    if not answered:  # nothing, or only a Zenoh error (e.g. its "Timeout")
        # asked at once, before the wait below lets this client's session catch up: a query
        # that ended at once with no reply because the session had not seen the daemon yet
        own_down = not_seen or (not replies and rtt < 1.0 and not client.is_alive(0.2))
        if was_up and live.gen == gen and not replies and not own_down:
            # a daemon that is going away may drop its queryable before its token's
            # disappearance reaches this client: wait a moment for the token's news
            end = time.monotonic() + DOWN_GRACE_S
            while live.gen == gen and time.monotonic() < end:
                time.sleep(0.05)
        if not was_up or live.gen != gen or not live.up.is_set():
            ledger.count(refused_while_down=1)
        elif own_down:
            ledger.count(not_connected=1)
        else:
            ledger.count(lost=1)
            with ledger.lock:
                if len(ledger.lost_examples) < 10:
                    why = replies[0][1][:200].decode(errors="replace") if replies else err
                    sent = m0 - ledger.started
                    ledger.lost_examples.append(
                        f"{key}: {why} (sent at {sent:.1f} s, waited {rtt:.1f} s, "
                        f"daemon generation {gen})"
                    )
        return None, rtt
    ledger.count(replies=1, duplicates=len(answered) > 1)
    doc = _structured(answered[0][1])
    if doc is None:
        ledger.count(unstructured=1)
        return None, rtt
    with ledger.lock:
        ledger.statuses[f"{key}:{doc.get('status', 'ok')}"] += 1
    return doc, rtt


def _structured(data: bytes) -> dict[str, Any] | None:
    try:
        doc = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        return None
    return doc if isinstance(doc, dict) and "api" in doc else None
