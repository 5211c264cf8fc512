"""The race's stage latencies (race/latency.py)."""

from __future__ import annotations

import numpy as np

from metaplanner.race.latency import Latencies, percentiles


def test_percentiles_are_numpys_linear_percentiles():
    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 10, 101, 4096):
        a = rng.exponential(3.0, n)
        np.testing.assert_allclose(
            percentiles(a, (0, 50, 95, 99, 100)), np.percentile(a, (0, 50, 95, 99, 100))
        )


def test_a_snapshot_gives_each_stages_count_and_percentiles():
    lat = Latencies(window=4)
    for ms in (5.0, 1.0, 2.0, 3.0, 4.0):  # the window keeps the last four
        lat.add("wire", ms)
    snap = lat.snapshot()
    assert snap["wire"] == {"n": 4, "p50": 2.5, "p95": 3.85, "p99": 3.97}
    assert snap["cancel"] == {"n": 0, "p50": None, "p95": None, "p99": None}
