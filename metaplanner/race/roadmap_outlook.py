"""What a ready background roadmap would still cost and how long it would serve.

A race that gives a core to roadmap growth answers its own query on one core fewer; that pays
only if the map becomes ready soon enough to save more on the queries it then serves than
the growth costs until then. Two figures:

- growth still needed [ms], measured: the growth workers' time that built the map before (a
  moving average) minus what the current build has had; never measured: one growth job's
  budget; once a build outlasts its estimate, as much again as it has had.
- queries the built map will serve: a long horizon (ROADMAP_HORIZON_QUERIES). A built map
  outlives scene changes: it answers at once from what a change did not touch while its
  repair goes on (race/background.py), and a build's progress is kept through a change too.
  This was "queries before the scene next changes" while a change unreadied the map; kept
  after that stopped, it weighed a build against the 10 queries of a race-bench switching
  regime though the built map serves on past them.

The policy (policies/adaptive.py) turns them into races of growth and weighs the time lost
against the time a ready map saves. Both go out rounded to powers of two, so a policy's
requests (and the decisions drawn ahead for them, race/decisions.py) stay few.
"""

from __future__ import annotations

import math
from typing import Any

from metaplanner.constants import ROADMAP_HORIZON_QUERIES, ROADMAP_OUTLOOK_WEIGHT


class RoadmapOutlook:
    """chunk_ms: one growth job's budget (the build's estimate until one was measured)."""

    def __init__(self, chunk_ms: float, horizon: int = ROADMAP_HORIZON_QUERIES) -> None:
        self._chunk_ms, self._horizon = chunk_ms, horizon
        self._took: float | None = None  # what a build took (moving average)
        self._spent: float | None = 0.0  # the current build's growth so far; None: built

    # -- what happens ----------------------------------------------------------------------
    def reported(self, growth_ms: float, ready: bool) -> None:
        """A roadmap report: growth_ms of growth ran for it (0 for a query), and the map is
        now built or not."""
        if self._spent is None:
            return
        self._spent += max(growth_ms, 0.0)
        if ready:
            self._took = _average(self._took, self._spent)
            self._spent = None

    def worker_lost(self) -> None:
        self._spent = 0.0

    # -- what it foresees ------------------------------------------------------------------
    def remaining_ms(self) -> float:
        spent, took = self._spent, self._took
        if spent is None:
            return 0.0
        if took is not None:
            return took - spent if spent < took else spent
        return max(spent, self._chunk_ms)

    def queries_left(self) -> float:
        """Queries the built map will serve (see the module docstring)."""
        return float(self._horizon)

    def request(self) -> tuple[float, float]:
        """(growth still needed rounded up, queries left rounded down), powers of two."""
        return _pow2(self.remaining_ms(), math.ceil), _pow2(self.queries_left(), math.floor)

    def snapshot(self) -> dict[str, Any]:
        return {
            "remaining_ms": round(self.remaining_ms(), 1),
            "queries_left": round(self.queries_left(), 1),
            "building": self._spent is not None,
            "took_ms": None if self._took is None else round(self._took, 1),
        }


def _average(old: float | None, new: float) -> float:
    return float(new) if old is None else old + ROADMAP_OUTLOOK_WEIGHT * (new - old)


def _pow2(x: float, rounding: Any) -> float:
    """0 stays 0; otherwise 2**k with k rounded as given (a small value rounds to <= 1)."""
    if x <= 0:
        return 0.0
    return float(2.0 ** rounding(math.log2(x)))
