"""Path post-processing: shortcutting. Every planner's path goes through it before the dense
re-validation (SamPP post-processes every path too; section 4.4 notes where it falls short).

Deterministic for a given rng: the work is bounded by iteration counts, not by time."""

from __future__ import annotations

import numpy as np

from metaplanner.constants import (
    SAME_STATE_TOL,
    SHORTCUT_LOOKAHEAD,
    SHORTCUT_MAX_ROUNDS,
    SHORTCUT_ROUNDS_PER_VERTEX,
)
from metaplanner.planning.world import World


def _dedupe(path: np.ndarray) -> np.ndarray:
    keep = np.ones(len(path), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(path, axis=0)) > SAME_STATE_TOL, axis=1)
    keep[-1] = True
    return path[keep]


def shortcut(
    world: World, path: np.ndarray, rng: np.random.Generator, rounds: int | None = None
) -> np.ndarray:
    """The shortcut path (`shortcut_kept`'s vertices)."""
    p, kept = shortcut_kept(world, path, rng, rounds)
    return p[kept]


def shortcut_kept(
    world: World, path: np.ndarray, rng: np.random.Generator, rounds: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Random shortcuts between path vertices (replace i..j by a straight motion when it is
    valid), then a greedy pass that joins each vertex to the furthest one it sees among the
    next SHORTCUT_LOOKAHEAD. `rounds` defaults to SHORTCUT_ROUNDS_PER_VERTEX per vertex, at
    most SHORTCUT_MAX_ROUNDS. Returns the path without repeated states and the indices of the
    vertices kept: each shortcut stands for the stretch of that path between its ends (the
    certified check falls back to the stretch where a shortcut cannot be proved)."""
    p = _dedupe(np.asarray(path, dtype=float))
    keep = list(range(len(p)))
    if len(p) <= 2:
        return p, np.array(keep, dtype=int)
    n_rounds = (
        min(SHORTCUT_MAX_ROUNDS, SHORTCUT_ROUNDS_PER_VERTEX * len(p)) if rounds is None else rounds
    )
    for _ in range(n_rounds):
        if len(keep) <= 2:
            break
        i = int(rng.integers(0, len(keep) - 2))
        j = int(rng.integers(i + 2, len(keep)))
        if world.check_motion(p[keep[i]], p[keep[j]]):
            keep = keep[: i + 1] + keep[j:]
    out = [keep[0]]
    i = 0
    while i < len(keep) - 1:
        nxt = i + 1
        for j in range(min(len(keep) - 1, i + SHORTCUT_LOOKAHEAD), i + 1, -1):
            if world.check_motion(p[keep[i]], p[keep[j]]):
                nxt = j
                break
        out.append(keep[nxt])
        i = nxt
    return p, np.array(out, dtype=int)
