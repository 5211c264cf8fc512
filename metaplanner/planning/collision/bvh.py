"""Bounding-volume hierarchies (axis-aligned boxes, median splits), built once per mesh and
once per obstacle set, compiled.

A tree is `box` (K, 6: lo, hi) and `idx` (K, 2): an inner node holds its two children's
indices, a leaf -(first item + 1) and its item count, over the items permuted by `order`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from metaplanner.planning.collision.prims import JIT


@njit(**JIT)
def build(lo, hi, leaf_size):
    """Top-down build over N item boxes (lo, hi: (N, 3)). Returns (box, idx, order)."""
    n = lo.shape[0]
    order = np.arange(n)
    cent = 0.5 * (lo + hi)
    cap = max(1, 2 * n)
    box = np.empty((cap, 6))
    idx = np.zeros((cap, 2), dtype=np.int64)
    stack = np.empty((128, 3), dtype=np.int64)
    stack[0, 0], stack[0, 1], stack[0, 2] = 0, 0, n
    top, count = 0, 1
    while top >= 0:
        node, s, e = stack[top, 0], stack[top, 1], stack[top, 2]
        top -= 1
        for k in range(3):
            box[node, k] = np.inf
            box[node, 3 + k] = -np.inf
        cmin = np.full(3, np.inf)
        cmax = np.full(3, -np.inf)
        for j in range(s, e):
            it = order[j]
            for k in range(3):
                box[node, k] = min(box[node, k], lo[it, k])
                box[node, 3 + k] = max(box[node, 3 + k], hi[it, k])
                cmin[k] = min(cmin[k], cent[it, k])
                cmax[k] = max(cmax[k], cent[it, k])
        if e - s <= leaf_size:
            idx[node, 0], idx[node, 1] = -(s + 1), e - s
            continue
        axis = int(np.argmax(cmax - cmin))
        seg = order[s:e].copy()
        order[s:e] = seg[np.argsort(cent[seg, axis], kind="mergesort")]
        mid = (s + e) // 2
        left, right = count, count + 1
        count += 2
        idx[node, 0], idx[node, 1] = left, right
        stack[top + 1, 0], stack[top + 1, 1], stack[top + 1, 2] = right, mid, e
        stack[top + 2, 0], stack[top + 2, 1], stack[top + 2, 2] = left, s, mid
        top += 2
    return box[:count], idx[:count], order


@njit(**JIT)
def node_radii(box, idx, centre, radius):
    """(K,) per node the radius about its box's centre of a sphere holding every item below
    it (item i: a ball of `radius[i]` about `centre[i]`, in the build's item order). Tighter
    than the box's half diagonal for round items: a leaf of two stacked spheres 1 cm apart
    needs r + 5 mm, not about 1.8 r."""
    k = box.shape[0]
    first = np.zeros(k, dtype=np.int64)
    end = np.zeros(k, dtype=np.int64)
    out = np.zeros(k)
    for node in range(k - 1, -1, -1):  # children come after their parent
        a, b = idx[node, 0], idx[node, 1]
        if a < 0:
            first[node], end[node] = -a - 1, -a - 1 + b
        else:
            first[node], end[node] = min(first[a], first[b]), max(end[a], end[b])
        best = 0.0
        for i in range(first[node], end[node]):
            d2 = 0.0
            for j in range(3):
                x = centre[i, j] - 0.5 * (box[node, j] + box[node, 3 + j])
                d2 += x * x
            best = max(best, np.sqrt(d2) + radius[i])
        out[node] = best
    return out
