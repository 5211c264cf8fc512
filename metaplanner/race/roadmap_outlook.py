"""What a ready background roadmap would still cost and how long it would serve.

A race that gives a core to roadmap growth answers its own query on one core fewer; that pays
only if the map becomes ready soon enough to save more on the queries it then serves than
the growth costs until then. On a scene that changes every few queries (a door's pillar moving
between regimes) a map that needs a quarter of a second of growth is never ready in time, and
every race that grew it was slower for nothing (race-bench: 70 of 100 races on scara-door's
switching stream raced one arm beside growth, the map never ready). Two figures, measured:

- growth still needed [ms]: the growth workers' time that readied the map before (a build
  from empty and a repair after a scene change apart, as moving averages) minus what the
  current unready period has had; never measured: a build needs at least one growth job's
  budget, a repair (local, usually far cheaper) is assumed to need none until measured; once
  a period outlasts its estimate, as much again as it has had.
- queries before the scene next changes: the moving average of queries per scene version
  minus those of the current version; before any change, a long horizon.

The policy (policies/adaptive.py) turns them into races of growth and weighs the time lost
against the time a ready map saves. Both go out rounded to powers of two, so a policy's
requests (and the decisions drawn ahead for them, race/decisions.py) stay few.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from metaplanner.constants import ROADMAP_HORIZON_QUERIES, ROADMAP_OUTLOOK_WEIGHT

Stage = Literal["build", "repair"]


@dataclass
class _Unready:
    """A period in which the map is not ready: what readies it and the growth it has had."""

    stage: Stage
    spent_ms: float = 0.0


class RoadmapOutlook:
    """chunk_ms: one growth job's budget (the build's estimate until one was measured)."""

    def __init__(self, chunk_ms: float, horizon: int = ROADMAP_HORIZON_QUERIES) -> None:
        self._chunk_ms, self._horizon = chunk_ms, horizon
        self._took: dict[Stage, float] = {}
        self._unready: _Unready | None = _Unready("build")
        self._built = False
        self._version_queries = 0
        self._per_version: float | None = None

    # -- what happens ----------------------------------------------------------------------
    def reported(self, growth_ms: float, ready: bool) -> None:
        """A roadmap report: growth_ms of growth ran for it (0 for a query), and the map is
        now ready or not (race/background.py decides, stale reports are not ready)."""
        period = self._unready
        if period is None:
            return
        period.spent_ms += max(growth_ms, 0.0)
        if ready:
            self._took[period.stage] = _average(self._took.get(period.stage), period.spent_ms)
            self._unready, self._built = None, True

    def scene_changed(self) -> None:
        self._per_version = _average(self._per_version, self._version_queries)
        self._version_queries = 0
        if self._unready is None:
            self._unready = _Unready("repair" if self._built else "build")

    def worker_lost(self) -> None:
        self._unready, self._built = _Unready("build"), False

    def query(self) -> None:
        self._version_queries += 1

    # -- what it foresees ------------------------------------------------------------------
    def remaining_ms(self) -> float:
        period = self._unready
        if period is None:
            return 0.0
        spent, took = period.spent_ms, self._took.get(period.stage)
        if took is not None:
            return took - spent if spent < took else spent
        return max(spent, self._chunk_ms) if period.stage == "build" else spent

    def queries_left(self) -> float:
        mean, now = self._per_version, self._version_queries
        if mean is None:
            return float(self._horizon)
        return mean - now if now < mean else float(max(now, 1))

    def request(self) -> tuple[float, float]:
        """(growth still needed rounded up, queries left rounded down), powers of two."""
        return _pow2(self.remaining_ms(), math.ceil), _pow2(self.queries_left(), math.floor)

    def snapshot(self) -> dict[str, Any]:
        return {
            "remaining_ms": round(self.remaining_ms(), 1),
            "queries_left": round(self.queries_left(), 1),
            "stage": self._unready.stage if self._unready else None,
            "took_ms": {k: round(v, 1) for k, v in self._took.items()},
        }


def _average(old: float | None, new: float) -> float:
    return float(new) if old is None else old + ROADMAP_OUTLOOK_WEIGHT * (new - old)


def _pow2(x: float, rounding: Any) -> float:
    """0 stays 0; otherwise 2**k with k rounded as given (a small value rounds to <= 1)."""
    if x <= 0:
        return 0.0
    return float(2.0 ** rounding(math.log2(x)))
