"""The decisions' compiled loops against the formulas they replace, computed another way."""

from __future__ import annotations

import numpy as np

from metaplanner.policies.kernels import km_on_grid, no_path
from metaplanner.policies.statistics import kaplan_meier


def _bins(rng: np.random.Generator, draws: int, pairs: int, g: int) -> np.ndarray:
    """Drawn bin weights as draw_survival_grids makes them: most bins empty."""
    alpha = rng.random((draws, pairs, 2 * g + 3)) * (rng.random((draws, pairs, 2 * g + 3)) < 0.3)
    return rng.gamma(alpha)


def test_the_grid_kaplan_meier_is_the_weighted_kaplan_meier_of_its_bins():
    """Each bin's events and censorings placed at the bin's time (censorings at risk for the
    events of their own bin): the product-limit estimate read at every grid point."""
    rng = np.random.default_rng(3)
    g = 12
    w = _bins(rng, 4, 3, g)
    for atom_bin in (0, 5, g):
        for with_atom in (True, False):
            got = km_on_grid(w, g, atom_bin, with_atom)
            for d in range(w.shape[0]):
                for p in range(w.shape[1]):
                    times = np.arange(g + 1, dtype=float)
                    events = w[d, p, : g + 1].copy()
                    if with_atom:
                        events[atom_bin] += w[d, p, -1]
                    curve = kaplan_meier(
                        np.concatenate([times, times]),
                        np.concatenate([np.zeros(g + 1, bool), np.ones(g + 1, bool)]),
                        np.concatenate([events, w[d, p, g + 1 : 2 * g + 2]]),
                    )
                    want = [curve.at(float(j)) for j in range(g)]
                    np.testing.assert_allclose(got[d, p], want, rtol=1e-12, atol=1e-12)


def test_the_expected_no_path_is_the_mean_over_draws_of_the_products():
    rng = np.random.default_rng(4)
    s = rng.random((5, 3, 7))
    weights = rng.random(5)
    weights /= weights.sum()
    counts = np.array([[1, 0, 0], [2, 0, 1], [0, 0, 0], [0, 3, 0], [0.5, 1, 0]])
    want = np.einsum("d,adg->ag", weights, np.prod(s[None] ** counts[:, None, :, None], axis=2))
    np.testing.assert_allclose(no_path(counts, s, weights), want, rtol=1e-12)
