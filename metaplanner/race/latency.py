"""The race's own cost, measured where it happens, per stage [ms] (the last RACE_LATENCY_WINDOW
of each):

- waited: from plan() to the race's start (the races queued before it);
- dispatch: from the race's start to the last job of its first round written to its worker
  (the policy's decision, encoding, the pipe writes);
- wire: for each winner, its time on the way minus its time on the worker (the pipe or Zenoh
  both ways, the worker's hand-over to its main thread and back, decoding);
- reply: from the winner's result read to the reply handed to its future (the winner's
  checks, cancelling the losers, the reply itself);
- overhead: the reply's time from the race's start minus the winner's own solve time, the
  figure the race must keep small (it is dispatch + wire + reply, and any wait behind a
  cancelled job);
- cancel: from a cancel sent to the cancelled job's result read (how long a loser holds its
  core);
- queued: for each winner, how long it waited on its worker before it started.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from metaplanner.constants import RACE_LATENCY_WINDOW

STAGES = ("waited", "dispatch", "wire", "reply", "overhead", "cancel", "queued")


class Latencies:
    def __init__(self, window: int = RACE_LATENCY_WINDOW) -> None:
        self.series: dict[str, deque[float]] = {s: deque(maxlen=window) for s in STAGES}

    def add(self, stage: str, ms: float) -> None:
        self.series[stage].append(ms)

    def snapshot(self) -> dict[str, dict[str, float | int | None]]:
        """Per stage: n, p50, p95, p99 [ms] (None without samples)."""
        out: dict[str, dict[str, float | int | None]] = {}
        for stage, v in self.series.items():
            a = np.fromiter(v, dtype=float, count=len(v))
            ps = percentiles(a, (50, 95, 99)) if len(a) else (None,) * 3
            out[stage] = {"n": len(a)} | {
                f"p{p}": None if x is None else round(float(x), 3)
                for p, x in zip((50, 95, 99), ps, strict=True)
            }
        return out


def percentiles(a: np.ndarray, qs: tuple[float, ...]) -> np.ndarray:
    """np.percentile's default (linear) percentiles of a 1-D array with samples, from one
    sort: np.percentile's own checks cost ~0.1 ms a call, and a snapshot made a dozen, on
    the races' state."""
    s = np.sort(np.asarray(a, dtype=float))
    pos = (s.size - 1) * np.asarray(qs, dtype=float) / 100.0
    lo = np.floor(pos).astype(int)
    hi = np.minimum(lo + 1, s.size - 1)
    return s[lo] + (pos - lo) * (s[hi] - s[lo])
