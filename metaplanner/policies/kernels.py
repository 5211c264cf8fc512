"""The inner loops of a decision, compiled: the Kaplan-Meier of every posterior draw on the
time grid (statistics.draw_survival_grids) and the expected P(no path yet) of every
allocation (hedging.Outlook.no_path).

Why compiled: a decision of the adaptive policy was 3-4 ms of numpy calls on arrays of a few
thousand entries, where the calls' own overhead dominated (a reversed cumulative sum, a
division, a clip, a cumulative product, an einsum, each a fresh temporary). The decisions
thread draws them ahead of the races in the supervisor's process, and a race whose reply fell
in one waited for the interpreter lock and the core: 2-4 ms on top of a 1-2 ms solve
(dfl-door-narrow, 6 races in 100). These kernels hold no lock while they run, and a
decision costs a fraction of that, so more decisions fit in the same share of a core.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: As the collision kernels' (planning/collision/prims.py, which a policy does not import):
#: cached on disk, no interpreter lock held, IEEE semantics.
JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**JIT)
def _km_on_grid(w: np.ndarray, g: int, atom_bin: int, with_atom: bool, out: np.ndarray) -> None:
    """w (n, P, 2g + 3): drawn weights of [event bins 0..g, censored bins 0..g, prior atom];
    out (n, P, g): S at the grid's g points, the atom among bin atom_bin's events when
    with_atom (the actuarial convention, statistics.draw_survival_grids)."""
    n, pairs = w.shape[0], w.shape[1]
    risk = np.empty(g + 1)
    for d in range(n):
        for p in range(pairs):
            atom = w[d, p, 2 * g + 2] if with_atom else 0.0
            acc = 0.0
            for j in range(g, -1, -1):  # at risk in bin j: every weight from bin j on
                acc += w[d, p, j] + w[d, p, g + 1 + j]
                if j == atom_bin:
                    acc += atom
                risk[j] = acc
            s = 1.0
            for j in range(g):
                e = w[d, p, j] + (atom if j == atom_bin else 0.0)
                if e > 0.0:
                    f = 1.0 - e / risk[j]
                    s *= min(max(f, 0.0), 1.0)
                out[d, p, j] = s


def km_on_grid(w: np.ndarray, g: int, atom_bin: int, with_atom: bool) -> np.ndarray:
    """S (n, P, g) from drawn bin weights w (n, P, 2g + 3), see `_km_on_grid`."""
    out = np.empty((w.shape[0], w.shape[1], g))
    _km_on_grid(np.ascontiguousarray(w, dtype=np.float64), g, atom_bin, with_atom, out)
    return out


@njit(**JIT)
def _no_path(counts: np.ndarray, s: np.ndarray, weights: np.ndarray, out: np.ndarray) -> None:
    """out[a, t] = sum_d weights[d] prod_k s[d, k, t] ** counts[a, k]: a count is a number of
    jobs, mostly 1 or 2 (products; math.pow for any other)."""
    n_alloc, keys = counts.shape
    draws, grid = s.shape[0], s.shape[2]
    acc = np.empty(grid)
    for a in range(n_alloc):
        for t in range(grid):
            out[a, t] = 0.0
        for d in range(draws):
            for t in range(grid):
                acc[t] = 1.0
            for k in range(keys):
                c = counts[a, k]
                if c == 0.0:
                    continue
                if c == 1.0:
                    for t in range(grid):
                        acc[t] *= s[d, k, t]
                elif c == 2.0:
                    for t in range(grid):
                        acc[t] *= s[d, k, t] * s[d, k, t]
                else:
                    for t in range(grid):
                        acc[t] *= math.pow(s[d, k, t], c)
            wd = weights[d]
            for t in range(grid):
                out[a, t] += wd * acc[t]


def no_path(counts: np.ndarray, s: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(A, G): the weighted mean over draws d of prod_k S_k^counts, from S (D, K, G) (hedging's
    Outlook.no_path)."""
    c = np.ascontiguousarray(np.atleast_2d(counts), dtype=np.float64)
    out = np.empty((c.shape[0], s.shape[2]))
    _no_path(
        c,
        np.ascontiguousarray(s, dtype=np.float64),
        np.ascontiguousarray(weights, dtype=np.float64),
        out,
    )
    return out


_warmed = False


def warm_up_once() -> None:
    """Compile (or load from numba's on-disk cache: a few tenths of a second) both kernels,
    the first time a process asks, so that no decision a race waits for pays it."""
    global _warmed
    if not _warmed:
        km_on_grid(np.ones((1, 1, 5)), 1, 0, True)
        no_path(np.ones((1, 2)), np.ones((1, 2, 2)), np.ones(1))
        no_path(np.full((1, 1), 3.0), np.ones((1, 1, 2)), np.ones(1))
        _warmed = True
