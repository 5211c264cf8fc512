"""The roadmap's storage (SamPP section 3.5): vertices and edges in flat numpy arrays with
capacity doubling, a union-find forest for the components, nearest neighbours under the
weighted-L1 metric, and the graph the query searches.

Every vertex and edge has a state: UNKNOWN ones (marked by a repair) are skipped by queries
and new connections until they are re-checked (a query that cannot connect without them may
check the unknown edges of a path itself, `validate_edge`); invalid ones are deleted outright.
Indices stay fixed until `compact` deletes and renumbers (keeping order).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from metaplanner.constants import PRM_KD_DEAD, PRM_KD_TAIL
from metaplanner.model.metric import Metric

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix

#: Vertex and edge states.
UNKNOWN, VALID = np.int8(0), np.int8(1)


def _resized(a: np.ndarray, cap: int) -> np.ndarray:
    out = np.zeros((cap, *a.shape[1:]), dtype=a.dtype)
    out[: len(a)] = a
    return out


def load_index() -> None:
    """Load the KD-tree's module (scipy.spatial: 50-100 ms of imports) and the graph search's
    (scipy.sparse.csgraph: ~25 ms) now. Loaded by a map's first build, it was time in which
    that job's cancel could not act; by its first query, that query took 24 ms where the
    next took 1 (vishard10-two-walls), and the adaptive policy read the map's first sample,
    censored at a faster arm's time, as a map that often never answers."""
    import scipy.sparse.csgraph
    import scipy.spatial  # noqa: F401


class _KdIndex:
    """A KD-tree over the weight-scaled coordinates of the vertices (p=1 is weighted L1),
    plus a tail of vertices added since it was built, which are searched by brute force."""

    def __init__(self) -> None:
        self.tree: Any = None
        self.map = np.zeros(0, dtype=np.int64)  # tree row -> vertex index (-1: deleted)
        self.tail = 0  # vertices from here on are not in the tree
        self.dead = 0

    def rebuild(self, scaled: np.ndarray) -> None:
        from scipy.spatial import cKDTree  # only roadmaps use scipy: a planner may not need it

        n = len(scaled)
        self.tree = cKDTree(scaled)
        self.map = np.arange(n, dtype=np.int64)
        self.tail = n
        self.dead = 0

    def stale(self, n: int) -> bool:
        rows = len(self.map)
        return n - self.tail > max(PRM_KD_TAIL, rows // 8) or self.dead > max(
            PRM_KD_DEAD, rows // 4
        )

    def renumber(self, new: np.ndarray, keep_v: np.ndarray) -> None:
        if self.map.size:
            alive = self.map >= 0
            self.map[alive] = new[self.map[alive]]
            self.dead = int(np.count_nonzero(self.map < 0))
        self.tail = int(keep_v[: self.tail].sum())

    def nbytes(self) -> int:
        total = self.map.nbytes
        if self.tree is not None:  # points, index and ~64 B a tree node
            total += self.tree.data.nbytes + self.tree.indices.nbytes + 64 * self.tree.size
        return total


class RoadmapGraph:
    """Vertices, edges, their states and the components among the valid ones.

    Not thread-safe. `version` is bumped on every change and keys the query caches."""

    def __init__(self, metric: Metric) -> None:
        self.metric = metric
        self.w = np.asarray(metric.weights, dtype=float)
        self.use_kd = not bool(np.any(metric.wraps))
        self.clear()

    def clear(self) -> None:
        dof = len(self.w)
        self.n = 0
        self.V = np.zeros((256, dof))
        self.vstate = np.zeros(256, dtype=np.int8)
        self.init = np.zeros(256, dtype=bool)
        self.deg = np.zeros(256, dtype=np.int32)
        self.parent = np.zeros(256, dtype=np.int64)
        self.icount = np.zeros(256, dtype=np.int32)  # initial states in the set rooted here
        self.m = 0
        self.eu = np.zeros(1024, dtype=np.int32)
        self.ev = np.zeros(1024, dtype=np.int32)
        self.ec = np.zeros(1024)
        self.es = np.zeros(1024, dtype=np.int8)
        self.ncomp = 0  # components among valid vertices
        self.init_alive = 0  # valid initial states
        self.init_comps = 0  # components holding at least one valid initial state
        self.n_unknown = 0
        self.kd = _KdIndex()
        self.version = 0
        self._roots_at = -1
        self._roots = np.zeros(0, dtype=np.int64)
        self._csr_at = -1
        self._csr: csr_matrix | None = None
        self._lazy_at = -1
        self._lazy: tuple[csr_matrix, np.ndarray] | None = None

    # -- vertices and edges ------------------------------------------------------------------
    def _reserve_vertices(self, extra: int) -> None:
        need = self.n + extra
        cap = len(self.vstate)
        if need <= cap:
            return
        while cap < need:
            cap *= 2
        for name in ("V", "vstate", "init", "deg", "parent", "icount"):
            setattr(self, name, _resized(getattr(self, name), cap))

    def add_vertices(self, q: np.ndarray, initial: bool) -> int:
        """Append valid, unconnected states (rows of q); returns the first new index."""
        k = len(q)
        self._reserve_vertices(k)
        i = self.n
        sl = slice(i, i + k)
        self.V[sl] = q
        self.vstate[sl] = VALID
        self.init[sl] = initial
        self.deg[sl] = 0
        self.parent[sl] = np.arange(i, i + k)
        self.icount[sl] = int(initial)
        self.n += k
        self.ncomp += k
        if initial:
            self.init_alive += k
            self.init_comps += k
        self.version += 1
        return i

    def add_edge(self, u: int, v: int, cost: float) -> None:
        j = self.m
        if j == len(self.es):
            cap = 2 * j
            for name in ("eu", "ev", "ec", "es"):
                setattr(self, name, _resized(getattr(self, name), cap))
        self.eu[j] = u
        self.ev[j] = v
        self.ec[j] = cost
        self.es[j] = VALID
        self.m = j + 1
        self.deg[u] += 1
        self.deg[v] += 1
        self._union(u, v)
        self.version += 1

    def same_component(self, u: int, v: int) -> bool:
        return self._find(u) == self._find(v)

    def _find(self, x: int) -> int:
        p = self.parent
        while p[x] != x:
            p[x] = p[p[x]]  # path halving
            x = int(p[x])
        return x

    def _union(self, a: int, b: int) -> None:
        ra, rb = self._find(a), self._find(b)
        if ra == rb:
            return
        if rb < ra:  # the older vertex stays the root: deterministic, and old trees are big
            ra, rb = rb, ra
        ca, cb = int(self.icount[ra]), int(self.icount[rb])
        if ca and cb:
            self.init_comps -= 1
        self.parent[rb] = ra
        self.icount[ra] = ca + cb
        self.ncomp -= 1

    def usable_edges(self) -> np.ndarray:
        m, vs = self.m, self.vstate
        return (self.es[:m] == VALID) & (vs[self.eu[:m]] == VALID) & (vs[self.ev[:m]] == VALID)

    def unknown_edges(self) -> np.ndarray:
        """Edges awaiting their re-check between valid vertices: a query may check them."""
        m, vs = self.m, self.vstate
        return (self.es[:m] == UNKNOWN) & (vs[self.eu[:m]] == VALID) & (vs[self.ev[:m]] == VALID)

    def validate_edge(self, j: int) -> None:
        """An unknown edge between valid vertices checked free: usable, its ends' components
        join."""
        self.es[j] = VALID
        self._union(int(self.eu[j]), int(self.ev[j]))
        fresh = self._lazy_at == self.version
        self.version += 1
        if fresh:  # usable or unknown before and after: the lazy search's components stand
            self._lazy_at = self.version

    def relabel(self) -> None:
        """Recompute the union-find forest and the component counts from the usable graph
        (after vertices or edges changed state or were deleted)."""
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import connected_components

        n, m = self.n, self.m
        valid = self.vstate[:n] == VALID
        self.deg[:n] = np.bincount(self.eu[:m], minlength=n) + np.bincount(self.ev[:m], minlength=n)
        ok = self.usable_edges()
        labels = np.zeros(0, dtype=np.int64)
        if n:
            g = csr_matrix(
                (np.ones(int(ok.sum()), dtype=np.float32), (self.eu[:m][ok], self.ev[:m][ok])),
                shape=(n, n),
            )
            labels = connected_components(g, directed=False)[1]
        rep = np.full(int(labels.max()) + 1 if n else 0, n, dtype=np.int64)
        np.minimum.at(rep, labels, np.arange(n))
        self.parent[:n] = rep[labels]
        live_init = valid & self.init[:n]
        self.icount[:n] = 0
        np.add.at(self.icount, self.parent[:n][live_init], 1)
        self.ncomp = len(np.unique(labels[valid]))
        self.init_alive = int(live_init.sum())
        self.init_comps = len(np.unique(labels[live_init]))
        self.n_unknown = int(n - valid.sum())
        self.version += 1

    def compact(
        self, keep_v: np.ndarray, keep_e: np.ndarray | None = None, relabel: bool = True
    ) -> None:
        """Delete the vertices not in keep_v (and their edges) and the edges not in keep_e,
        renumbering in order. Without relabel, the deleted vertices must be unconnected."""
        n, m = self.n, self.m
        new = np.cumsum(keep_v) - 1
        new[~keep_v] = -1
        n2 = int(keep_v.sum())
        for name in ("V", "vstate", "init", "deg", "parent", "icount"):
            arr = getattr(self, name)
            arr[:n2] = arr[:n][keep_v]
        eu, ev = self.eu[:m], self.ev[:m]
        ke = keep_v[eu] & keep_v[ev]
        if keep_e is not None:
            ke &= keep_e
        m2 = int(ke.sum())
        self.eu[:m2] = new[eu[ke]]
        self.ev[:m2] = new[ev[ke]]
        self.ec[:m2] = self.ec[:m][ke]
        self.es[:m2] = self.es[:m][ke]
        self.n, self.m = n2, m2
        self.kd.renumber(new, keep_v)
        if relabel:
            self.relabel()
        else:
            self.parent[:n2] = new[self.parent[:n2]]
            self.version += 1

    def drop_unconnected(self) -> int:
        """Delete valid vertices without any edge (PrmCleanMapRate)."""
        n = self.n
        drop = (self.deg[:n] == 0) & (self.vstate[:n] == VALID)
        k = int(np.count_nonzero(drop))
        if k == 0:
            return 0
        di = int(np.count_nonzero(drop & self.init[:n]))
        self.ncomp -= k
        self.init_alive -= di
        self.init_comps -= di  # each was a component of its own
        self.compact(~drop, relabel=False)
        return k

    # -- nearest neighbours ------------------------------------------------------------------
    def rebuild_kd(self) -> None:
        self.kd.rebuild(self.V[: self.n] * self.w)

    def nearest(self, q: np.ndarray, k: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Up to k valid vertices within `radius` (weighted L1) of q, nearest first (ties:
        lower index), with their distances. KD-tree plus a brute-forced tail; brute force
        throughout when joints wrap."""
        n, r, metric = self.n, radius, self.metric
        if n == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        if self.use_kd:
            if self.kd.stale(n):
                self.rebuild_kd()
            tail = self.kd.tail
            rows = len(self.kd.map)
            idx = np.zeros(0, dtype=np.int64)
            if rows:
                kq = min(rows, k + self.kd.dead + self.n_unknown)
                _, i = self.kd.tree.query(
                    q * self.w, k=kq, p=1, distance_upper_bound=r * (1 + 1e-9) + 1e-12
                )
                i = np.atleast_1d(i)
                idx = self.kd.map[i[i < rows]]
            if n > tail:
                dt = metric.distances(self.V[tail:n], q)
                idx = np.concatenate([idx, tail + np.flatnonzero(dt <= r)])
        else:
            idx = np.flatnonzero(metric.distances(self.V[:n], q) <= r)
        if self.kd.dead or self.n_unknown:
            idx = idx[idx >= 0]
            idx = idx[self.vstate[idx] == VALID]
        d = metric.distances(self.V[idx], q)  # one formula for tree and tail candidates
        keep = d <= r
        idx, d = idx[keep], d[keep]
        if len(idx) > k:
            part = np.argpartition(d, k - 1)[:k]
            idx, d = idx[part], d[part]
        order = np.lexsort((idx, d))
        return idx[order], d[order]

    def neighbour_pairs(self, k: int, radius: float) -> np.ndarray:
        """Each vertex with its k nearest within radius, as unique pairs lo * n + hi."""
        n = self.n
        if n <= 1:
            return np.zeros(0, dtype=np.int64)
        if self.use_kd:
            self.rebuild_kd()
            kk = min(n, k + 1)
            _, nb = self.kd.tree.query(
                self.V[:n] * self.w, k=kk, p=1, distance_upper_bound=radius * (1 + 1e-9) + 1e-12
            )
            nb = nb.reshape(n, kk)
        else:
            nb = np.full((n, min(n, k + 1)), n, dtype=np.int64)
            for i in range(n):
                idx, _ = self.nearest(self.V[i], k + 1, radius)
                nb[i, : len(idx)] = idx
        rows = np.repeat(np.arange(n), nb.shape[1])
        cols = nb.ravel()
        ok = (cols < n) & (cols != rows)
        lo, hi = np.minimum(rows[ok], cols[ok]), np.maximum(rows[ok], cols[ok])
        return np.unique(lo.astype(np.int64) * n + hi)

    # -- components and the search graph -----------------------------------------------------
    def component_roots(self) -> np.ndarray:
        if self._roots_at != self.version:
            p = self.parent[: self.n].copy()
            while True:
                pp = p[p]
                if np.array_equal(pp, p):
                    break
                p = pp
            self.parent[: self.n] = p  # fully compressed: later finds are one step
            self._roots, self._roots_at = p, self.version
        return self._roots

    def lazy_graph(self) -> tuple[csr_matrix, np.ndarray]:
        """The usable and the unknown edges (both directions, weighted by cost) and their
        component labels: what a query that checks the unknown edges of its path (the lazy
        search) may cross and join (cached per version; an unknown edge checked free leaves
        both as they were)."""
        from scipy.sparse.csgraph import connected_components

        if self._lazy_at != self.version or self._lazy is None:
            csr = self.edge_graph(self.usable_edges() | self.unknown_edges())
            self._lazy = (csr, connected_components(csr, directed=False)[1])
            self._lazy_at = self.version
        return self._lazy

    def search_graph(self) -> csr_matrix:
        """The usable edges, both directions, weighted by cost (cached per version)."""
        if self._csr_at != self.version or self._csr is None:
            self._csr = self.edge_graph(self.usable_edges())
            self._csr_at = self.version
        return self._csr

    def edge_graph(self, edges: np.ndarray) -> csr_matrix:
        """The edges of a mask over them, both directions, weighted by cost."""
        from scipy.sparse import csr_matrix

        m = self.m
        u, v, c = self.eu[:m][edges], self.ev[:m][edges], self.ec[:m][edges]
        return csr_matrix(
            (np.concatenate([c, c]), (np.concatenate([u, v]), np.concatenate([v, u]))),
            shape=(self.n, self.n),
        )

    def valid_count(self) -> int:
        return self.n - self.n_unknown

    def memory_bytes(self) -> int:
        """Bytes held by the arrays (capacity included) and the query caches."""
        arrays = (self.V, self.vstate, self.init, self.deg, self.parent, self.icount,
                  self.eu, self.ev, self.ec, self.es, self._roots)  # fmt: skip
        total = sum(a.nbytes for a in arrays) + self.kd.nbytes()
        if self._csr is not None:
            total += self._csr.data.nbytes + self._csr.indices.nbytes + self._csr.indptr.nbytes
        return total
