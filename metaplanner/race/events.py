"""The supervisor's observer events: plain-data dicts, one per race start, job start and end,
race end and record, rejected path, PRM retune, scene change and worker lifecycle.

Every event has "event" (its name) and "t" (time.time()); the other fields are the ones the
emitting module documents where it emits. Observers only watch: what they do never feeds back
into planning (the dashboard is one); one that raises is logged and the others still run.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from typing import Any

log = logging.getLogger(__name__)

Observer = Callable[[dict[str, Any]], None]


class Observers:
    """Observers, each of every event or of the ones it names: an event nobody watches is not
    built, and what is watched decides what the supervisor must do at once (race/races.py
    settles a race right after its jobs are out only for someone watching race starts)."""

    def __init__(self) -> None:
        self._fns: list[tuple[Observer, frozenset[str] | None]] = []

    def add(self, fn: Observer, events: Iterable[str] | None = None) -> None:
        self._fns.append((fn, None if events is None else frozenset(events)))

    def __bool__(self) -> bool:
        return bool(self._fns)

    def wants(self, event: str) -> bool:
        return any(names is None or event in names for _, names in self._fns)

    def emit(self, event: str, **data: Any) -> None:
        if not self._fns:
            return
        ev = {"event": event, "t": time.time(), **data}
        for fn, names in self._fns:
            if names is not None and event not in names:
                continue
            try:
                fn(ev)
            except Exception:
                log.exception("supervisor: observer failed on %s", event)
