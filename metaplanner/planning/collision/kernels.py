"""The compiled per-state check and the scans built on it: forward kinematics, each robot
shape's oriented box against the scene's tree, the narrow phase for the pairs that overlap,
the self-collision pairs; then states in a given order, one motion under SamPP's rule in
raked order, many motions, and a path's dense re-check. No Python runs per state or pair.

Scratch: `buf` float (frames, shape poses, four state rows), `ibuf` int64 (two traversal
stacks, the undecided pairs of the last state: rows (robot shape, obstacle row, or -1 -
robot shape), a motion's check order and its queue). Each entry point cuts its views once;
below it, arrays are indexed, never sliced: every array view costs two atomic reference
count updates, which dominated the per-state cost when views were cut per state.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from metaplanner.model.metric import fine_count, sampp_check_count, wrap_angle
from metaplanner.planning.collision.narrow import field_bounds, matmul_tn, pair_code
from metaplanner.planning.collision.order import raked_fill
from metaplanner.planning.collision.prims import (
    FREE,
    HIT,
    JIT,
    MESH,
    SPHERE,
    UNDECIDED,
    aabb_obb_overlap,
    obb_overlap,
    rot,
    rot_t,
    sub,
)
from metaplanner.planning.collision.tables import (
    G_BOXC,
    G_BOXH,
    G_KIND,
    G_MESH,
    G_PARAM,
    G_PART,
    J_ROT,
    J_TRANS,
    N_RADIUS,
    O_KIND,
    O_MESH,
    O_PARAM,
    O_R,
    O_T,
    O_WHI,
    O_WLO,
    P_DOF,
    P_JTYPE,
    P_PARENT,
    P_SRC,
    P_TAB,
    P_TABLEN,
    ROB_ANY_WRAP,
    ROB_BASE,
    ROB_BASE0,
    ROB_DOF,
    ROB_METRIC0,
    ROB_MIN_COST,
    ROB_PAIR0,
    ROB_PAIRS,
    ROB_PART0,
    ROB_PARTS,
    ROB_SHAPE0,
    ROB_SHAPES,
    S_DEP,
    S_INDEP,
    SCN_NODE0,
    SCN_OBS,
)

_check_count = njit(**JIT)(sampp_check_count)
_fine_count = njit(**JIT)(fine_count)
_wrap = njit(**JIT)(wrap_angle)
_raked = njit(**JIT)(raked_fill)

#: int scratch: two stacks, the undecided pairs of the state last checked, a motion's check
#: order and its queue (longer motions allocate their own).
STACK = 2048
UNDECIDED_CAP = 128
RAKED = 4096
IBUF = 2 * STACK + 2 * UNDECIDED_CAP + 3 * RAKED
#: rows of the state scratch: the state checked, a motion's difference, two spare rows
Q_STATE, Q_DIFF, Q_A, Q_B = 0, 1, 2, 3


def float_scratch(parts: int, shapes: int, dof: int) -> int:
    """Size of `buf`: frames, shape poses, four state rows."""
    return 16 * parts + 16 * shapes + 4 * dof


@njit(**JIT)
def views(rob, buf):
    """The float scratch: frames (P, 4, 4), shape poses (G, 4, 4), states (4, dof)."""
    n_parts, n_shapes = int(rob[0, ROB_PARTS]), int(rob[0, ROB_SHAPES])
    dof = int(rob[0, ROB_DOF])
    a = 16 * n_parts
    b = a + 16 * n_shapes
    return (buf[:a].reshape((n_parts, 4, 4)), buf[a:b].reshape((n_shapes, 4, 4)),
            buf[b : b + 4 * dof].reshape((4, dof)))  # fmt: skip


@njit(**JIT)
def iviews(ibuf):
    """The int scratch: stack, narrow-phase stack, undecided pairs, order, queue."""
    a = 2 * STACK
    u = a + 2 * UNDECIDED_CAP
    return (ibuf[:STACK], ibuf[STACK:a], ibuf[a:u], ibuf[u : u + RAKED],
            ibuf[u + RAKED : u + 3 * RAKED].reshape((RAKED, 2)))  # fmt: skip


@njit(**JIT)
def _metric_rows(rob):
    m0, dof = int(rob[0, ROB_METRIC0]), int(rob[0, ROB_DOF])
    return rob[m0, :dof], rob[m0 + 1, :dof], rob[m0 + 2, :dof]


# -- forward kinematics ------------------------------------------------------------------------
@njit(**JIT)
def _compose(A, B):
    """A @ B for rigid transforms as 12-tuples (the top three rows, row-major)."""
    return (
        A[0] * B[0] + A[1] * B[4] + A[2] * B[8], A[0] * B[1] + A[1] * B[5] + A[2] * B[9],
        A[0] * B[2] + A[1] * B[6] + A[2] * B[10], A[0] * B[3] + A[1] * B[7] + A[2] * B[11] + A[3],
        A[4] * B[0] + A[5] * B[4] + A[6] * B[8], A[4] * B[1] + A[5] * B[5] + A[6] * B[9],
        A[4] * B[2] + A[5] * B[6] + A[6] * B[10], A[4] * B[3] + A[5] * B[7] + A[6] * B[11] + A[7],
        A[8] * B[0] + A[9] * B[4] + A[10] * B[8], A[8] * B[1] + A[9] * B[5] + A[10] * B[9],
        A[8] * B[2] + A[9] * B[6] + A[10] * B[10], A[8] * B[3] + A[9] * B[7] + A[10] * B[11] + A[11],
    )  # fmt: skip


@njit(**JIT)
def _frame(fr, i):
    return (fr[i, 0, 0], fr[i, 0, 1], fr[i, 0, 2], fr[i, 0, 3], fr[i, 1, 0], fr[i, 1, 1],
            fr[i, 1, 2], fr[i, 1, 3], fr[i, 2, 0], fr[i, 2, 1], fr[i, 2, 2], fr[i, 2, 3])  # fmt: skip


@njit(**JIT)
def _store(fr, i, T):
    for r in range(3):
        for c in range(4):
            fr[i, r, c] = T[4 * r + c]
    fr[i, 3, 0], fr[i, 3, 1], fr[i, 3, 2], fr[i, 3, 3] = 0.0, 0.0, 0.0, 1.0


@njit(**JIT)
def _interp(x, rob, a, n):
    """np.interp(x, xs, ys) over the lookup table in rows a..a+n of rob (xs, ys columns),
    with numpy's formula, so the values are the same as Robot.fk's."""
    if x < rob[a, 0]:
        return rob[a, 1]
    if x >= rob[a + n - 1, 0]:
        return rob[a + n - 1, 1]
    lo, hi = a, a + n - 1  # rob[lo, 0] <= x < rob[hi, 0]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if rob[mid, 0] <= x:
            lo = mid
        else:
            hi = mid
    slope = (rob[hi, 1] - rob[lo, 1]) / (rob[hi, 0] - rob[lo, 0])
    v = slope * (x - rob[lo, 0]) + rob[lo, 1]
    if math.isnan(v):
        v = slope * (x - rob[hi, 0]) + rob[hi, 1]
    return v


@njit(**JIT)
def _base(Q, qi, rob):
    """The movable base's transform (12-tuple): its joints in order."""
    T = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    b0 = int(rob[0, ROB_BASE0])
    for k in range(int(rob[0, ROB_BASE])):
        v = Q[qi, k]
        axis = int(rob[b0 + k, 1])
        if rob[b0 + k, 0] > 0.5:
            c, s = math.cos(v), math.sin(v)
            if axis == 0:
                M = (1.0, 0.0, 0.0, 0.0, 0.0, c, -s, 0.0, 0.0, s, c, 0.0)
            elif axis == 1:
                M = (c, 0.0, s, 0.0, 0.0, 1.0, 0.0, 0.0, -s, 0.0, c, 0.0)
            else:
                M = (c, -s, 0.0, 0.0, s, c, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
        elif axis == 0:
            M = (1.0, 0.0, 0.0, v, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
        elif axis == 1:
            M = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, v, 0.0, 0.0, 1.0, 0.0)
        else:
            M = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, v)
        T = _compose(T, M)
    return T


@njit(**JIT)
def fk(Q, qi, rob, fr):
    """World frames (P, 4, 4) of every part for configuration Q[qi] (as Robot.fk: the joint
    motion, then the part's constant DH, then the parent's frame or the base)."""
    p0 = int(rob[0, ROB_PART0])
    has_base = int(rob[0, ROB_BASE]) > 0
    base = (
        _base(Q, qi, rob)
        if has_base
        else (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    )
    for i in range(int(rob[0, ROB_PARTS])):
        r = p0 + i
        v = 0.0
        src = rob[r, P_SRC]
        if src == S_INDEP:
            v = Q[qi, int(rob[r, P_DOF])]
        elif src == S_DEP:
            v = _interp(Q[qi, int(rob[r, P_DOF])], rob, int(rob[r, P_TAB]), int(rob[r, P_TABLEN]))
        jt = rob[r, P_JTYPE]
        C = (rob[r, 0], rob[r, 1], rob[r, 2], rob[r, 3], rob[r, 4], rob[r, 5], rob[r, 6],
             rob[r, 7], rob[r, 8], rob[r, 9], rob[r, 10], rob[r, 11])  # fmt: skip
        if jt == J_ROT:
            c, s = math.cos(v), math.sin(v)
            C = (c * C[0] - s * C[4], c * C[1] - s * C[5], c * C[2] - s * C[6], c * C[3] - s * C[7],
                 s * C[0] + c * C[4], s * C[1] + c * C[5], s * C[2] + c * C[6], s * C[3] + c * C[7],
                 C[8], C[9], C[10], C[11])  # fmt: skip
        elif jt == J_TRANS:
            C = (C[0], C[1], C[2], C[3], C[4], C[5], C[6], C[7], C[8], C[9], C[10], C[11] + v)
        parent = int(rob[r, P_PARENT])
        if parent >= 0:
            C = _compose(_frame(fr, parent), C)
        elif has_base:
            C = _compose(base, C)
        _store(fr, i, C)


@njit(**JIT)
def shape_poses(Q, qi, rob, fr, po):
    """World poses of every robot shape for configuration Q[qi]."""
    fk(Q, qi, rob, fr)
    g0 = int(rob[0, ROB_SHAPE0])
    for g in range(int(rob[0, ROB_SHAPES])):
        r = g0 + g
        L = (rob[r, 0], rob[r, 1], rob[r, 2], rob[r, 3], rob[r, 4], rob[r, 5], rob[r, 6],
             rob[r, 7], rob[r, 8], rob[r, 9], rob[r, 10], rob[r, 11])  # fmt: skip
        _store(po, g, _compose(_frame(fr, int(rob[r, G_PART])), L))


@njit(**JIT)
def poses_of(q, rob, buf):
    """Shape poses of one configuration (for callers outside the kernels)."""
    fr, po, _ = views(rob, buf)
    shape_poses(q.reshape((1, q.shape[0])), 0, rob, fr, po)
    return po


# -- one state ---------------------------------------------------------------------------------
@njit(**JIT)
def _pose_rt(po, g):
    """Rotation (row-major 9-tuple) and translation of a shape pose."""
    R = (po[g, 0, 0], po[g, 0, 1], po[g, 0, 2], po[g, 1, 0], po[g, 1, 1],
         po[g, 1, 2], po[g, 2, 0], po[g, 2, 1], po[g, 2, 2])  # fmt: skip
    return R, (po[g, 0, 3], po[g, 1, 3], po[g, 2, 3])


@njit(**JIT)
def _box_centre(rob, r, R, t):
    b = rot(R, (rob[r, G_BOXC], rob[r, G_BOXC + 1], rob[r, G_BOXC + 2]))
    return (b[0] + t[0], b[1] + t[1], b[2] + t[2])


@njit(**JIT)
def _obstacle_pair(kind, p, mesh, Rg, tg, scn, o, msh, nstack):
    """Robot shape (kind, p, mesh, Rg, tg) against the obstacle at scene row o."""
    c = O_R
    Ro = (scn[o, c], scn[o, c + 1], scn[o, c + 2], scn[o, c + 3], scn[o, c + 4],
          scn[o, c + 5], scn[o, c + 6], scn[o, c + 7], scn[o, c + 8])  # fmt: skip
    to = (scn[o, O_T], scn[o, O_T + 1], scn[o, O_T + 2])
    po = (scn[o, O_PARAM], scn[o, O_PARAM + 1], scn[o, O_PARAM + 2])
    return pair_code(
        kind, p, mesh, Rg, tg, int(scn[o, O_KIND]), po, int(scn[o, O_MESH]), Ro, to, msh, nstack
    )


@njit(**JIT)
def _shape_vs_scene(g, rob, scn, msh, po, stack, nstack, und, n_und):
    """Robot shape g against every obstacle its oriented box may meet. A mesh shape also
    asks its distance field: a node of the scene's tree whose contents lie wholly farther
    from the surface than their radius about the node's centre (N_RADIUS) is skipped, and a
    sphere obstacle is settled by the field when it can be. Returns (code, n_und) with the
    undecided pairs appended to und."""
    r = int(rob[0, ROB_SHAPE0]) + g
    kind, mesh = int(rob[r, G_KIND]), int(rob[r, G_MESH])
    p = (rob[r, G_PARAM], rob[r, G_PARAM + 1], rob[r, G_PARAM + 2])
    Rg, tg = _pose_rt(po, g)
    c = _box_centre(rob, r, Rg, tg)
    h = (rob[r, G_BOXH], rob[r, G_BOXH + 1], rob[r, G_BOXH + 2])
    field = kind == MESH
    code = FREE
    top = 0
    stack[0] = int(scn[0, SCN_NODE0])
    while top >= 0:
        k = stack[top]
        top -= 1
        lo = (scn[k, 0], scn[k, 1], scn[k, 2])
        hi = (scn[k, 3], scn[k, 4], scn[k, 5])
        if not aabb_obb_overlap(lo, hi, c, Rg, h):
            continue
        if field:
            mid = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2]))
            lower, _ = field_bounds(mesh, msh, rot_t(Rg, sub(mid, tg)), nstack)
            if lower > scn[k, N_RADIUS]:
                continue
        a = int(scn[k, 6])
        if a >= 0:
            stack[top + 1] = a
            stack[top + 2] = int(scn[k, 7])
            top += 2
            continue
        for o in range(-a - 1, -a - 1 + int(scn[k, 7])):
            if field and scn[o, O_KIND] == SPHERE:
                lower, upper = field_bounds(
                    mesh, msh, rot_t(Rg, sub((scn[o, O_T], scn[o, O_T + 1], scn[o, O_T + 2]), tg)),
                    nstack,
                )  # fmt: skip
                if lower > scn[o, O_PARAM]:
                    continue
                if upper < scn[o, O_PARAM]:
                    return HIT, n_und
            else:
                lo = (scn[o, O_WLO], scn[o, O_WLO + 1], scn[o, O_WLO + 2])
                hi = (scn[o, O_WHI], scn[o, O_WHI + 1], scn[o, O_WHI + 2])
                if not aabb_obb_overlap(lo, hi, c, Rg, h):
                    continue
            res = _obstacle_pair(kind, p, mesh, Rg, tg, scn, o, msh, nstack)
            if res == HIT:
                return HIT, n_und
            if res == UNDECIDED:
                code = UNDECIDED
                if n_und < UNDECIDED_CAP:
                    und[2 * n_und], und[2 * n_und + 1] = g, o
                    n_und += 1
    return code, n_und


@njit(**JIT)
def _self_pairs(rob, msh, po, nstack, und, n_und):
    code = FREE
    s0, g0 = int(rob[0, ROB_PAIR0]), int(rob[0, ROB_SHAPE0])
    for s in range(int(rob[0, ROB_PAIRS])):
        i, j = int(rob[s0 + s, 0]), int(rob[s0 + s, 1])
        ri, rj = g0 + i, g0 + j
        Ri, ti = _pose_rt(po, i)
        Rj, tj = _pose_rt(po, j)
        ci = _box_centre(rob, ri, Ri, ti)
        cj = _box_centre(rob, rj, Rj, tj)
        hi = (rob[ri, G_BOXH], rob[ri, G_BOXH + 1], rob[ri, G_BOXH + 2])
        hj = (rob[rj, G_BOXH], rob[rj, G_BOXH + 1], rob[rj, G_BOXH + 2])
        if not obb_overlap(hi, rot_t(Ri, sub(cj, ci)), matmul_tn(Ri, Rj), hj):
            continue
        pi = (rob[ri, G_PARAM], rob[ri, G_PARAM + 1], rob[ri, G_PARAM + 2])
        pj = (rob[rj, G_PARAM], rob[rj, G_PARAM + 1], rob[rj, G_PARAM + 2])
        res = pair_code(
            int(rob[ri, G_KIND]), pi, int(rob[ri, G_MESH]), Ri, ti,
            int(rob[rj, G_KIND]), pj, int(rob[rj, G_MESH]), Rj, tj, msh, nstack,
        )  # fmt: skip
        if res == HIT:
            return HIT, n_und
        if res == UNDECIDED:
            code = UNDECIDED
            if n_und < UNDECIDED_CAP:
                und[2 * n_und], und[2 * n_und + 1] = i, -1 - j
                n_und += 1
    return code, n_und


@njit(**JIT)
def check(Q, qi, rob, scn, msh, fr, po, stack, nstack, und):
    """FREE, HIT or UNDECIDED for configuration Q[qi], and how many undecided pairs were
    left in und."""
    shape_poses(Q, qi, rob, fr, po)
    code, n_und = FREE, np.int64(0)
    if int(scn[0, SCN_OBS]) > 0:
        for g in range(int(rob[0, ROB_SHAPES])):
            res, n_und = _shape_vs_scene(g, rob, scn, msh, po, stack, nstack, und, n_und)
            if res == HIT:
                return HIT, n_und
            if res == UNDECIDED:
                code = UNDECIDED
    res, n_und = _self_pairs(rob, msh, po, nstack, und, n_und)
    if res == HIT:
        return HIT, n_und
    return (UNDECIDED if res == UNDECIDED else code), n_und


# -- motions under SamPP's rule ----------------------------------------------------------------
@njit(**JIT)
def diff_into(A, ia, B, ib, wraps, any_wrap, out, io):
    """out[io] = B[ib] - A[ia], the short way round for wrapping joints."""
    for k in range(out.shape[1]):
        x = B[ib, k] - A[ia, k]
        out[io, k] = _wrap(x) if any_wrap and wraps[k] > 0.5 else x


@njit(**JIT)
def state_at(A, ia, D, idf, f, wraps, any_wrap, out, io):
    """out[io] = A[ia] + f * D[idf], wrapped."""
    for k in range(out.shape[1]):
        x = A[ia, k] + f * D[idf, k]
        out[io, k] = _wrap(x) if any_wrap and wraps[k] > 0.5 else x


@njit(**JIT)
def check_count(D, idf, res, w, min_cost):
    """SamPP's number of check states for the motion difference D[idf]."""
    return _check_count(D[idf], res, w, min_cost)


@njit(**JIT)
def _order(m, raked, order, queue):
    """0..m-1, raked (bisection order) or forward; in the scratch when it fits."""
    if m > order.shape[0]:
        order = np.empty(m, dtype=np.int64)
        queue = np.empty((m, 2), dtype=np.int64)
    if raked:
        _raked(m, order, queue)
    else:
        for i in range(m):
            order[i] = i
    return order


# -- entry points ------------------------------------------------------------------------------
@njit(**JIT)
def state_code(q, rob, scn, msh, buf, ibuf):
    """FREE, HIT or UNDECIDED for one configuration (its undecided pairs stay in ibuf)."""
    fr, po, _ = views(rob, buf)
    stack, nstack, und, _, _ = iviews(ibuf)
    return check(q.reshape((1, q.shape[0])), 0, rob, scn, msh, fr, po, stack, nstack, und)


@njit(**JIT)
def scan_states(Q, order, pos, stop_first, codes, rob, scn, msh, buf, ibuf):
    """Check Q[order[pos:]] in order, writing each code into codes[row]. With stop_first,
    return at the first state that is not FREE (its undecided pairs stay in ibuf). Returns
    (position reached, undecided pairs of the last state)."""
    fr, po, _ = views(rob, buf)
    stack, nstack, und, _, _ = iviews(ibuf)
    n_und = 0
    while pos < len(order):
        i = order[pos]
        c, n_und = check(Q, i, rob, scn, msh, fr, po, stack, nstack, und)
        codes[i] = c
        if stop_first and c != FREE:
            return pos, n_und
        pos += 1
    return pos, n_und


@njit(**JIT)
def scan_motion(a, b, raked, pos, rob, scn, msh, buf, ibuf):
    """The motion a -> b under SamPP's rule: its m check states i / m (i = 1..m), in raked
    order or forward, from position pos. Returns (position of the first state that is not
    FREE, or m; its code; m). The state it stopped at is left in the state scratch."""
    w, res, wraps = _metric_rows(rob)
    any_wrap = rob[0, ROB_ANY_WRAP] > 0.5
    fr, po, qs = views(rob, buf)
    stack, nstack, und, order, queue = iviews(ibuf)
    dof = a.shape[0]
    A, B = a.reshape((1, dof)), b.reshape((1, dof))
    diff_into(A, 0, B, 0, wraps, any_wrap, qs, Q_DIFF)
    m = check_count(qs, Q_DIFF, res, w, rob[0, ROB_MIN_COST])
    order = _order(m, raked, order, queue)
    while pos < m:
        state_at(A, 0, qs, Q_DIFF, (order[pos] + 1) / m, wraps, any_wrap, qs, Q_STATE)
        c, _ = check(qs, Q_STATE, rob, scn, msh, fr, po, stack, nstack, und)
        if c != FREE:
            return pos, c, m
        pos += 1
    return m, FREE, m


@njit(**JIT)
def scan_motions(A, B, codes, rob, scn, msh, buf, ibuf):
    """Many motions A[k] -> B[k], each in raked order, each ending at its first HIT; an
    undecided state leaves the motion UNDECIDED unless a later state hits. Returns the
    number of states checked."""
    w, res, wraps = _metric_rows(rob)
    any_wrap = rob[0, ROB_ANY_WRAP] > 0.5
    fr, po, qs = views(rob, buf)
    stack, nstack, und, order0, queue = iviews(ibuf)
    checked = 0
    for k in range(A.shape[0]):
        diff_into(A, k, B, k, wraps, any_wrap, qs, Q_DIFF)
        m = check_count(qs, Q_DIFF, res, w, rob[0, ROB_MIN_COST])
        order = _order(m, True, order0, queue)
        code = FREE
        for pos in range(m):
            state_at(A, k, qs, Q_DIFF, (order[pos] + 1) / m, wraps, any_wrap, qs, Q_STATE)
            c, _ = check(qs, Q_STATE, rob, scn, msh, fr, po, stack, nstack, und)
            checked += 1
            if c == HIT:
                code = HIT
                break
            if c == UNDECIDED:
                code = UNDECIDED
        codes[k] = code
    return checked


@njit(**JIT)
def scan_dense(path, factor, pos, rob, scn, msh, buf, ibuf):
    """The dense re-check: path[0], then for each segment every step at resolution / factor
    (end included), in order, from the pos-th of those states on. Returns (position of the
    first state that is not FREE, or the number of states; its code). The state it stopped
    at is left in the state scratch."""
    _, res, wraps = _metric_rows(rob)
    any_wrap = rob[0, ROB_ANY_WRAP] > 0.5
    fr, po, qs = views(rob, buf)
    stack, nstack, und, _, _ = iviews(ibuf)
    if pos <= 0:
        c, _ = check(path, 0, rob, scn, msh, fr, po, stack, nstack, und)
        if c != FREE:
            return 0, c
    k = 1  # position of the segment's first state
    for s in range(path.shape[0] - 1):
        diff_into(path, s, path, s + 1, wraps, any_wrap, qs, Q_DIFF)
        n = _fine_count(qs[Q_DIFF], res, factor)
        if k + n > pos:
            for i in range(max(1, pos - k + 1), n + 1):
                state_at(path, s, qs, Q_DIFF, i / n, wraps, any_wrap, qs, Q_STATE)
                c, _ = check(qs, Q_STATE, rob, scn, msh, fr, po, stack, nstack, und)
                if c != FREE:
                    return k + i - 1, c
        k += n
    return k, FREE


# -- a roadmap's repair: bounds of the distance to changed obstacles ------------------------------
#: a volume row: sphere centre (3), radius, box centre (3), box rotation (9, row-major: its
#: columns are the box's axes), box half extents (3)
VOL_ROW = 19


@njit(**JIT)
def _box_gap(p0, p1, p2, c, R, h):
    """Distance from point p to the box (centre c, rotation R row-major, half extents h)."""
    d0, d1, d2 = p0 - c[0], p1 - c[1], p2 - c[2]
    s = 0.0
    for i in range(3):
        x = abs(R[i] * d0 + R[3 + i] * d1 + R[6 + i] * d2) - h[i]
        if x > 0.0:
            s += x * x
    return math.sqrt(s)


@njit(**JIT)
def volume_gaps(Q, sc, sr, bc, bh, vols, out, rob):
    """Per state Q[i]: the smallest, over robot shapes g and volumes v, of the largest of three
    lower bounds of their distance: sphere to sphere, g's sphere to v's box, v's sphere to g's
    box (g's sphere: local centre sc[g], radius sr[g]; g's box: local centre bc[g], half
    extents bh[g]). 0 or less: they may touch."""
    n_parts, n_shapes = int(rob[0, ROB_PARTS]), int(rob[0, ROB_SHAPES])
    fr = np.empty((n_parts, 4, 4))
    po = np.empty((n_shapes, 4, 4))
    R = np.empty(9)
    for i in range(Q.shape[0]):
        shape_poses(Q, i, rob, fr, po)
        gap = np.inf
        for g in range(n_shapes):
            for r in range(3):
                for c in range(3):
                    R[3 * r + c] = po[g, r, c]
            s0 = R[0] * sc[g, 0] + R[1] * sc[g, 1] + R[2] * sc[g, 2] + po[g, 0, 3]
            s1 = R[3] * sc[g, 0] + R[4] * sc[g, 1] + R[5] * sc[g, 2] + po[g, 1, 3]
            s2 = R[6] * sc[g, 0] + R[7] * sc[g, 1] + R[8] * sc[g, 2] + po[g, 2, 3]
            b0 = R[0] * bc[g, 0] + R[1] * bc[g, 1] + R[2] * bc[g, 2] + po[g, 0, 3]
            b1 = R[3] * bc[g, 0] + R[4] * bc[g, 1] + R[5] * bc[g, 2] + po[g, 1, 3]
            b2 = R[6] * bc[g, 0] + R[7] * bc[g, 1] + R[8] * bc[g, 2] + po[g, 2, 3]
            for v in range(vols.shape[0]):
                w = vols[v]
                dx, dy, dz = s0 - w[0], s1 - w[1], s2 - w[2]
                spheres = math.sqrt(dx * dx + dy * dy + dz * dz) - sr[g] - w[3]
                in_box = _box_gap(s0, s1, s2, w[4:7], w[7:16], w[16:19]) - sr[g]
                around = _box_gap(w[0], w[1], w[2], (b0, b1, b2), R, bh[g]) - w[3]
                pair = max(spheres, in_box, around)
                if pair < gap:
                    gap = pair
        out[i] = gap
