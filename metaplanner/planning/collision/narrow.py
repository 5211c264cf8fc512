"""The narrow phase between two posed shapes, compiled: convex pairs in closed form (spheres,
capsules and cylinders as swept segments, boxes by separating axes), meshes through their
bounding-volume hierarchies (mesh against a convex shape: the shape's oriented box, or a
capsule's axis, against the nodes, then exact triangle tests at the leaves; mesh against
mesh: both trees at once, oriented boxes against each other, triangle pairs at the leaves).
Spheres, capsules and cylinders near a mesh are first tried against the mesh's distance
field (a lower and an upper bound of the distance at a point), which settles most of them
without a triangle.

A shape is (kind, params p (3-tuple), mesh root, R (row-major 9-tuple), t (3-tuple)); meshes are rows of one
table `msh` (see tables.py): node rows (lo, hi, both children, or -(first triangle row + 1)
and the count of a leaf) and triangle rows (three corners), in the mesh's own frame.
"""

from __future__ import annotations

import math

from numba import njit

from metaplanner.planning.collision import gjk
from metaplanner.planning.collision.prims import (
    BOX,
    CAPSULE,
    CYLINDER,
    FREE,
    HIT,
    JIT,
    MESH,
    SPHERE,
    UNDECIDED,
    aabb_obb_overlap,
    dot,
    madd,
    obb_overlap,
    point_box_d2,
    point_triangle_d2,
    rot,
    rot_t,
    segment_box_d2,
    segment_segment_d2,
    segment_triangle_d2,
    sub,
    triangle_box_overlap,
    triangle_triangle_overlap,
)


@njit(**JIT)
def matmul_tn(A, B):
    """A.T @ B for rotations as row-major 9-tuples."""
    return (
        A[0] * B[0] + A[3] * B[3] + A[6] * B[6], A[0] * B[1] + A[3] * B[4] + A[6] * B[7],
        A[0] * B[2] + A[3] * B[5] + A[6] * B[8], A[1] * B[0] + A[4] * B[3] + A[7] * B[6],
        A[1] * B[1] + A[4] * B[4] + A[7] * B[7], A[1] * B[2] + A[4] * B[5] + A[7] * B[8],
        A[2] * B[0] + A[5] * B[3] + A[8] * B[6], A[2] * B[1] + A[5] * B[4] + A[8] * B[7],
        A[2] * B[2] + A[5] * B[5] + A[8] * B[8],
    )  # fmt: skip


@njit(**JIT)
def half_extents(kind, p):
    """Half extents of the shape's box in its own frame (meshes: see the mesh's root)."""
    if kind == SPHERE:
        return (p[0], p[0], p[0])
    if kind == BOX:
        return (p[0], p[1], p[2])
    if kind == CAPSULE:
        return (p[0], p[0], p[1] + p[0])
    return (p[0], p[0], p[1])  # cylinder


@njit(**JIT)
def _segment(kind, p, R, t, inner):
    """A sphere, capsule or cylinder as a segment (start, direction) and a radius. For a
    cylinder, the capsule around it, or (inner) the largest capsule inside it."""
    if kind == SPHERE:
        return t, (0.0, 0.0, 0.0), p[0]
    r, h = p[0], p[1]
    if kind == CYLINDER and inner:
        r, h = min(p[0], p[1]), max(p[1] - p[0], 0.0)
    axis = (R[2], R[5], R[8])
    return madd(t, axis, -h), (2.0 * h * axis[0], 2.0 * h * axis[1], 2.0 * h * axis[2]), r


@njit(**JIT)
def _rounded_code(kind_a, kind_b, outer_d2, outer_r, inner_d2, inner_r):
    """Exact for spheres and capsules; cylinders bounded by their outer and inner capsules."""
    if outer_d2 > outer_r * outer_r:
        return FREE
    if kind_a != CYLINDER and kind_b != CYLINDER:
        return HIT
    return HIT if inner_d2 <= inner_r * inner_r else UNDECIDED


@njit(**JIT)
def convex_triangle(kind, p, R, t, a, b, c):
    """A convex shape (pose R, t) against the triangle abc, all in one frame."""
    if kind == SPHERE:
        return HIT if point_triangle_d2(t, a, b, c) <= p[0] * p[0] else FREE
    if kind == BOX:
        h = (p[0], p[1], p[2])
        return (
            HIT
            if triangle_box_overlap(
                rot_t(R, sub(a, t)), rot_t(R, sub(b, t)), rot_t(R, sub(c, t)), h
            )
            else FREE
        )
    s0, d, r = _segment(kind, p, R, t, False)
    outer = segment_triangle_d2(s0, d, a, b, c)
    inner, ri = outer, r
    if kind == CYLINDER and outer <= r * r:
        s0, d, ri = _segment(kind, p, R, t, True)
        inner = segment_triangle_d2(s0, d, a, b, c)
    code = _rounded_code(kind, kind, outer, r, inner, ri)
    if code == UNDECIDED:
        corners = (a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2])
        return gjk.intersect(kind, p, R, t, gjk.TRIANGLE, p, corners, t, p[0] + p[1])
    return code


@njit(**JIT)
def _box_rounded(pb, Rb, tb, kind, p, R, t):
    """Box (pb, Rb, tb) against a sphere, capsule or cylinder."""
    h = (pb[0], pb[1], pb[2])
    if kind == SPHERE:
        return HIT if point_box_d2(rot_t(Rb, sub(t, tb)), h) <= p[0] * p[0] else FREE
    s0, d, r = _segment(kind, p, R, t, False)
    outer = segment_box_d2(rot_t(Rb, sub(s0, tb)), rot_t(Rb, d), h)
    inner, ri = outer, r
    if kind == CYLINDER and outer <= r * r:
        s0, d, ri = _segment(kind, p, R, t, True)
        inner = segment_box_d2(rot_t(Rb, sub(s0, tb)), rot_t(Rb, d), h)
    code = _rounded_code(kind, kind, outer, r, inner, ri)
    if code == UNDECIDED:
        return gjk.intersect(kind, p, R, t, BOX, pb, Rb, tb, p[0] + p[1] + h[0] + h[1] + h[2])
    return code


@njit(**JIT)
def convex_convex(ka, pa, Ra, ta, kb, pb, Rb, tb):
    """Two convex shapes in world poses."""
    if ka > kb:  # kinds in order: sphere, box, cylinder, capsule
        return _ordered(kb, pb, Rb, tb, ka, pa, Ra, ta)
    return _ordered(ka, pa, Ra, ta, kb, pb, Rb, tb)


@njit(**JIT)
def _ordered(ka, pa, Ra, ta, kb, pb, Rb, tb):
    if ka == SPHERE and kb == SPHERE:
        e = sub(ta, tb)
        r = pa[0] + pb[0]
        return HIT if dot(e, e) <= r * r else FREE
    if ka == BOX and kb == BOX:
        ha = (pa[0], pa[1], pa[2])
        rel = matmul_tn(Ra, Rb)
        return HIT if obb_overlap(ha, rot_t(Ra, sub(tb, ta)), rel, half_extents(kb, pb)) else FREE
    if kb == BOX:  # sphere - box
        return _box_rounded(pb, Rb, tb, ka, pa, Ra, ta)
    if ka == BOX:
        return _box_rounded(pa, Ra, ta, kb, pb, Rb, tb)
    if ka == SPHERE and kb == CYLINDER:  # point to solid cylinder: exact
        x = rot_t(Rb, sub(ta, tb))
        dr = max(math.sqrt(x[0] * x[0] + x[1] * x[1]) - pb[0], 0.0)
        dz = max(abs(x[2]) - pb[1], 0.0)
        return HIT if dr * dr + dz * dz <= pa[0] * pa[0] else FREE
    sa, da, ra = _segment(ka, pa, Ra, ta, False)
    sb, db, rb = _segment(kb, pb, Rb, tb, False)
    outer = segment_segment_d2(sa, da, sb, db)
    inner, ri = outer, ra + rb
    if (ka == CYLINDER or kb == CYLINDER) and outer <= (ra + rb) * (ra + rb):
        sa, da, ria = _segment(ka, pa, Ra, ta, True)
        sb, db, rib = _segment(kb, pb, Rb, tb, True)
        inner, ri = segment_segment_d2(sa, da, sb, db), ria + rib
    code = _rounded_code(ka, kb, outer, ra + rb, inner, ri)
    if code == UNDECIDED:
        return gjk.intersect(ka, pa, Ra, ta, kb, pb, Rb, tb, pa[0] + pa[1] + pb[0] + pb[1])
    return code


@njit(**JIT)
def _leaf_convex(msh, first, count, kind, p, R, t):
    code = FREE
    for i in range(first, first + count):
        c = convex_triangle(
            kind, p, R, t,
            (msh[i, 0], msh[i, 1], msh[i, 2]),
            (msh[i, 3], msh[i, 4], msh[i, 5]),
            (msh[i, 6], msh[i, 7], msh[i, 8]),
        )  # fmt: skip
        if c == HIT:
            return HIT
        if c == UNDECIDED:
            code = UNDECIDED
    return code


@njit(**JIT)
def _box_d2(msh, k, p):
    d2 = 0.0
    for i in range(3):
        x = max(msh[k, i] - p[i], p[i] - msh[k, 3 + i], 0.0)
        d2 += x * x
    return d2


@njit(**JIT)
def mesh_distance2(root, msh, p, stack):
    """Squared distance from p to the mesh's triangles (branch and bound on the tree)."""
    best = math.inf
    top = 0
    stack[0] = root
    cap = len(stack) - 2
    while top >= 0:
        k = stack[top]
        top -= 1
        if _box_d2(msh, k, p) >= best:
            continue
        a = int(msh[k, 6])
        if a < 0:
            for i in range(-a - 1, -a - 1 + int(msh[k, 7])):
                d2 = point_triangle_d2(
                    p, (msh[i, 0], msh[i, 1], msh[i, 2]), (msh[i, 3], msh[i, 4], msh[i, 5]),
                    (msh[i, 6], msh[i, 7], msh[i, 8]),
                )  # fmt: skip
                best = min(best, d2)
        elif top >= cap:
            return 0.0  # too deep: claim contact, the caller then traverses itself
        else:
            b = int(msh[k, 7])
            if _box_d2(msh, a, p) < _box_d2(msh, b, p):
                a, b = b, a
            stack[top + 1] = a  # the nearer child is popped first
            stack[top + 2] = b
            top += 2
    return best


@njit(**JIT)
def field_bounds(root, msh, p, stack):
    """(lower, upper) bound of the distance from p (mesh frame) to the mesh, from the
    nearest cell of its distance field (distance is 1-Lipschitz: off by at most |p - cell|);
    (0, inf) outside the field. A cell is computed exactly on its first use."""
    hd = root - 1
    h = msh[hd, 3]
    nx, ny, nz = int(msh[hd, 4]), int(msh[hd, 5]), int(msh[hd, 6])
    ix = math.floor((p[0] - msh[hd, 0]) / h + 0.5)
    iy = math.floor((p[1] - msh[hd, 1]) / h + 0.5)
    iz = math.floor((p[2] - msh[hd, 2]) / h + 0.5)
    if not (0 <= ix < nx and 0 <= iy < ny and 0 <= iz < nz):
        return 0.0, math.inf
    g = (msh[hd, 0] + ix * h, msh[hd, 1] + iy * h, msh[hd, 2] + iz * h)
    idx = (ix * ny + iy) * nz + iz
    row = int(msh[hd, 7]) + idx // 9
    col = idx % 9
    v = msh[row, col]
    if v < 0.0:
        v = math.sqrt(mesh_distance2(root, msh, g, stack))
        msh[row, col] = v
    e = math.sqrt((p[0] - g[0]) ** 2 + (p[1] - g[1]) ** 2 + (p[2] - g[2]) ** 2)
    slack = 1e-9 * (1.0 + v)
    return v - e - slack, v + e + slack


@njit(**JIT)
def _field_rounded(root, msh, kind, p, R, t, stack):
    """A capsule or cylinder (mesh frame) settled by the mesh's distance field when it can
    be: FREE when every sample of its (outer capsule's) axis lies farther from the surface
    than the radius plus half the sample spacing, HIT (a capsule) when a sample lies nearer
    than the radius; else UNDECIDED. Near a dense mesh this spares testing every triangle
    within the shape's box (a person beside scara-door's panel: 86-359 us per free state)."""
    s0, sd, r = _segment(kind, p, R, t, False)
    length = math.sqrt(dot(sd, sd))
    n = max(1, math.ceil(length / (2.0 * msh[root - 1, 3])))
    slack = 0.5 * length / n
    free = True
    for i in range(n + 1):
        lower, upper = field_bounds(root, msh, madd(s0, sd, i / n), stack)
        if kind == CAPSULE and upper < r:
            return HIT
        if lower <= r + slack:
            if kind != CAPSULE:
                return UNDECIDED
            free = False
    return FREE if free else UNDECIDED


@njit(**JIT)
def mesh_convex(root, msh, Rm, tm, kind, p, R, t, stack):
    """A mesh (pose Rm, tm) against a convex shape (pose R, t). stack: int64 scratch for the
    traversal (too deep a traversal answers UNDECIDED)."""
    rel = matmul_tn(Rm, R)  # the shape's rotation in the mesh frame
    c = rot_t(Rm, sub(t, tm))
    h = half_extents(kind, p)
    r2 = p[0] * p[0]
    if kind == SPHERE:
        lower, upper = field_bounds(root, msh, c, stack)
        if lower > p[0]:
            return FREE
        if upper < p[0]:
            return HIT
    if kind in (CAPSULE, CYLINDER):
        settled = _field_rounded(root, msh, kind, p, rel, c, stack)
        if settled != UNDECIDED:
            return settled
    s0, sd, sr = _segment(kind, p, rel, c, False)  # a rounded shape's nodes: by its axis
    code = FREE
    top = 0
    stack[0] = root
    cap = len(stack) - 2
    while top >= 0:
        k = stack[top]
        top -= 1
        if kind == SPHERE:
            d2 = 0.0
            for i in range(3):
                x = max(msh[k, i] - c[i], c[i] - msh[k, 3 + i], 0.0)
                d2 += x * x
            if d2 > r2:
                continue
        elif kind == CAPSULE:
            m, hk = _node_box(msh, k)
            if segment_box_d2(sub(s0, m), sd, hk) > sr * sr:
                continue  # the node's box is farther from the axis than the radius
        elif not aabb_obb_overlap(
            (msh[k, 0], msh[k, 1], msh[k, 2]), (msh[k, 3], msh[k, 4], msh[k, 5]), c, rel, h
        ):
            continue
        a = int(msh[k, 6])
        if a < 0:
            res = _leaf_convex(msh, -a - 1, int(msh[k, 7]), kind, p, rel, c)
            if res == HIT:
                return HIT
            if res == UNDECIDED:
                code = UNDECIDED
        elif top >= cap:
            return UNDECIDED
        else:
            b = int(msh[k, 7])
            if kind == SPHERE and _box_d2(msh, a, c) < _box_d2(msh, b, c):
                a, b = b, a  # the nearer child is popped first: a touch is found early
            stack[top + 1] = a
            stack[top + 2] = b
            top += 2
    return code


@njit(**JIT)
def _node_box(msh, k):
    c = (
        0.5 * (msh[k, 0] + msh[k, 3]),
        0.5 * (msh[k, 1] + msh[k, 4]),
        0.5 * (msh[k, 2] + msh[k, 5]),
    )
    h = (
        0.5 * (msh[k, 3] - msh[k, 0]),
        0.5 * (msh[k, 4] - msh[k, 1]),
        0.5 * (msh[k, 5] - msh[k, 2]),
    )
    return c, h


@njit(**JIT)
def _moved(R, t, x, y, z):
    v = rot(R, (x, y, z))
    return (v[0] + t[0], v[1] + t[1], v[2] + t[2])


@njit(**JIT)
def mesh_mesh(root_a, Ra, ta, root_b, Rb, tb, msh, stack):
    """Two meshes: both trees at once, node boxes as oriented boxes in A's frame, triangle
    pairs at the leaves (too deep a traversal answers UNDECIDED)."""
    work = matmul_tn(Ra, Rb)  # B's rotation in A's frame
    tab = rot_t(Ra, sub(tb, ta))
    top = 0
    stack[0], stack[1] = root_a, root_b
    cap = len(stack) // 2 - 3
    while top >= 0:
        ka, kb = stack[2 * top], stack[2 * top + 1]
        top -= 1
        ca, ha = _node_box(msh, ka)
        cl, hb = _node_box(msh, kb)
        cb = _moved(work, tab, cl[0], cl[1], cl[2])
        if not obb_overlap(ha, sub(cb, ca), work, hb):
            continue
        la, lb = msh[ka, 6] < 0, msh[kb, 6] < 0
        if la and lb:
            fa, fb = int(-msh[ka, 6]) - 1, int(-msh[kb, 6]) - 1
            for i in range(fa, fa + int(msh[ka, 7])):
                a0 = (msh[i, 0], msh[i, 1], msh[i, 2])
                a1 = (msh[i, 3], msh[i, 4], msh[i, 5])
                a2 = (msh[i, 6], msh[i, 7], msh[i, 8])
                for j in range(fb, fb + int(msh[kb, 7])):
                    b0 = _moved(work, tab, msh[j, 0], msh[j, 1], msh[j, 2])
                    b1 = _moved(work, tab, msh[j, 3], msh[j, 4], msh[j, 5])
                    b2 = _moved(work, tab, msh[j, 6], msh[j, 7], msh[j, 8])
                    if triangle_triangle_overlap(a0, a1, a2, b0, b1, b2):
                        return HIT
            continue
        if top >= cap:
            return UNDECIDED
        # split the larger node (never a leaf)
        if lb or (not la and ha[0] * ha[1] * ha[2] >= hb[0] * hb[1] * hb[2]):
            stack[2 * top + 2], stack[2 * top + 3] = int(msh[ka, 6]), kb
            stack[2 * top + 4], stack[2 * top + 5] = int(msh[ka, 7]), kb
        else:
            stack[2 * top + 2], stack[2 * top + 3] = ka, int(msh[kb, 6])
            stack[2 * top + 4], stack[2 * top + 5] = ka, int(msh[kb, 7])
        top += 2
    return FREE


@njit(**JIT)
def pair_code(ka, pa, ma, Ra, ta, kb, pb, mb, Rb, tb, msh, stack):
    """Any two posed shapes: FREE, HIT or UNDECIDED."""
    if ka == MESH and kb == MESH:
        return mesh_mesh(ma, Ra, ta, mb, Rb, tb, msh, stack)
    if ka == MESH:
        return mesh_convex(ma, msh, Ra, ta, kb, pb, Rb, tb, stack)
    if kb == MESH:
        return mesh_convex(mb, msh, Rb, tb, ka, pa, Ra, ta, stack)
    return convex_convex(ka, pa, Ra, ta, kb, pb, Rb, tb)
