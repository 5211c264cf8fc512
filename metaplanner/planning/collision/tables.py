"""The collision core's data: the robot, the obstacles and the meshes packed into a few flat
float tables that compiled kernels read by row (few arguments per call keeps a call cheap).

rob (rows, W): row 0 the header (see ROB_*), then the parts (constant DH matrix, parent,
    joint type, where the joint value comes from), the base joints, the lookup tables of
    dependent joints, the collision shapes (local pose in the part frame, kind, mesh,
    parameters, box), the self-collision pairs and the metric (weights, resolutions, wraps).
scn (rows, 32): row 0 the header (see SCN_*), the obstacles in the order of their
    hierarchy's leaves (rotation, translation, kind, mesh, parameters, box, world box), then
    the hierarchy's nodes.
msh (rows, 9): per mesh a header (its distance field's origin, spacing, dimensions, first
    row; its node count), its nodes (lo, hi, children or leaf range), its triangles and its
    distance field (filled on first use), in the mesh's own frame; a shape names its mesh by
    the row of its root node (the header is the row before).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np

from metaplanner.constants import (
    MESH_CACHE_SIZE,
    MESH_FIELD_CELLS,
    MESH_FIELD_MARGIN,
    MESH_LEAF_TRIANGLES,
    SCENE_LEAF_OBSTACLES,
)
from metaplanner.model.geometry import SHAPE_KINDS, Shape
from metaplanner.model.metric import Metric
from metaplanner.model.robot import JointType, Robot
from metaplanner.planning.collision import bvh

# rob header: counts and first rows
ROB_PARTS, ROB_BASE, ROB_TABLES, ROB_SHAPES, ROB_PAIRS, ROB_DOF = 0, 1, 2, 3, 4, 5
ROB_PART0, ROB_BASE0, ROB_TABLE0, ROB_SHAPE0, ROB_PAIR0, ROB_METRIC0 = 6, 7, 8, 9, 10, 11
ROB_MIN_COST, ROB_ANY_WRAP = 12, 13
# part row
P_PARENT, P_JTYPE, P_SRC, P_DOF, P_TAB, P_TABLEN = 16, 17, 18, 19, 20, 21
J_RIGID, J_ROT, J_TRANS = 0, 1, 2
S_NONE, S_INDEP, S_DEP = 0, 1, 2
# shape row (after the 16 entries of the local pose)
G_PART, G_KIND, G_MESH, G_PARAM, G_BOXC, G_BOXH = 16, 17, 18, 19, 22, 25
# scn header, obstacle row and node row
SCN_OBS, SCN_NODES, SCN_OBS0, SCN_NODE0 = 0, 1, 2, 3
O_R, O_T, O_KIND, O_MESH, O_PARAM, O_BOXC, O_BOXH, O_WLO, O_WHI = 0, 9, 12, 13, 14, 17, 20, 23, 26
N_RADIUS = 8  # node row: box (0-5), children or leaf range (6, 7), the radius of its contents


def kind_code(shape: Shape) -> int:
    return SHAPE_KINDS.index(shape.kind)


def shape_params(shape: Shape) -> np.ndarray:
    """(3,) kernel parameters: sphere r; box half extents; capsule / cylinder r, half length."""
    if shape.kind == "sphere":
        return np.array([shape.radius, 0.0, 0.0])
    if shape.kind == "box":
        return 0.5 * np.asarray(shape.size, dtype=float)
    if shape.kind in ("capsule", "cylinder"):
        return np.array([shape.radius, 0.5 * shape.length, 0.0])
    return np.zeros(3)


def shape_box(shape: Shape) -> tuple[np.ndarray, np.ndarray]:
    """A box around the shape in its own frame: (centre, half extents)."""
    p = shape_params(shape)
    if shape.kind == "sphere":
        return np.zeros(3), np.full(3, p[0])
    if shape.kind == "box":
        return np.zeros(3), p.copy()
    if shape.kind == "capsule":
        return np.zeros(3), np.array([p[0], p[0], p[1] + p[0]])
    if shape.kind == "cylinder":
        return np.zeros(3), np.array([p[0], p[0], p[1]])
    v = np.asarray(shape.vertices, dtype=float)
    lo, hi = v.min(axis=0), v.max(axis=0)
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


def mesh_key(shape: Shape) -> str:
    """Content hash of a mesh: equal geometry shares one hierarchy."""
    h = hashlib.blake2b(digest_size=16)
    h.update(np.ascontiguousarray(shape.vertices, dtype=float).tobytes())
    h.update(np.ascontiguousarray(shape.faces, dtype=np.int64).tobytes())
    return h.hexdigest()


_MESH_CACHE: OrderedDict[str, tuple[np.ndarray, int]] = OrderedDict()


def mesh_rows(shape: Shape) -> np.ndarray:
    """(rows, 9) block of one mesh: a header row (the distance field's origin, spacing,
    dimensions and first row), the tree's nodes (root at row 1), the triangles in leaf order,
    then the distance field (unknown cells -1, filled on first use). References count from
    the block's first row. Cached by content."""
    key = mesh_key(shape)
    if key in _MESH_CACHE:
        _MESH_CACHE.move_to_end(key)
        return _MESH_CACHE[key]
    v = np.asarray(shape.vertices, dtype=float)
    f = np.asarray(shape.faces, dtype=np.int64)
    tri = v[f].reshape(-1, 9)
    corners = tri.reshape(-1, 3, 3)
    box, idx, order = bvh.build(corners.min(axis=1), corners.max(axis=1), MESH_LEAF_TRIANGLES)
    k = len(box)
    lo, hi = v.min(axis=0), v.max(axis=0)
    extent = float(np.max(hi - lo))
    h = extent / MESH_FIELD_CELLS
    origin = lo - MESH_FIELD_MARGIN * extent
    dims = np.ceil((hi - lo + 2 * MESH_FIELD_MARGIN * extent) / h).astype(int) + 1
    cells = int(np.prod(dims))
    field0 = 1 + k + len(tri)
    rows = np.zeros((field0 + -(-cells // 9), 9))
    rows[0, :] = (*origin, h, *dims, field0, k)
    rows[1 : 1 + k, :6] = box
    leaf = idx[:, 0] < 0
    rows[1 : 1 + k, 6] = np.where(leaf, idx[:, 0] - (1 + k), idx[:, 0] + 1)  # leaf: -(row + 1)
    rows[1 : 1 + k, 7] = np.where(leaf, idx[:, 1], idx[:, 1] + 1)
    rows[1 + k : field0] = tri[order]
    rows[field0:] = -1.0
    _MESH_CACHE[key] = rows
    while len(_MESH_CACHE) > MESH_CACHE_SIZE:
        _MESH_CACHE.popitem(last=False)
    return rows


def mesh_table(shapes: list[Shape]) -> tuple[np.ndarray, dict[str, int]]:
    """One (rows, 9) table of the distinct meshes among shapes, in order, and the root row of
    each by content key (shapes listed first keep their rows when more are appended)."""
    blocks: list[np.ndarray] = [np.zeros((1, 9))]  # row 0 unused: no mesh has root 0
    roots: dict[str, int] = {}
    off = 1
    for shape in shapes:
        key = mesh_key(shape)
        if key in roots:
            continue
        rows = mesh_rows(shape).copy()
        nodes = rows[1 : 1 + int(rows[0, 8])]
        inner = nodes[:, 6] >= 0
        nodes[:, 6] = np.where(inner, nodes[:, 6] + off, nodes[:, 6] - off)
        nodes[:, 7] = np.where(inner, nodes[:, 7] + off, nodes[:, 7])
        rows[0, 7] += off
        roots[key] = off + 1
        blocks.append(rows)
        off += len(rows)
    return np.concatenate(blocks), roots


def robot_table(
    robot: Robot, self_pairs: list[tuple[int, int]], mesh_roots: dict[str, int]
) -> np.ndarray:
    """The rob table of a robot (see the module docstring)."""
    parts = robot.parts
    placed = [(pi, pl) for pi, part in enumerate(parts) for pl in part.geometry]
    deps = {i: (ref, xs, ys) for i, ref, xs, ys in robot._deps}
    dof = robot.dof
    width = max(32, dof)
    n_tab = sum(len(xs) for _, xs, _ in deps.values())
    p0 = 1
    b0 = p0 + len(parts)
    t0 = b0 + len(robot.base)
    g0 = t0 + n_tab
    s0 = g0 + len(placed)
    m0 = s0 + len(self_pairs)
    rob = np.zeros((m0 + 3, width))
    h = rob[0]
    h[[ROB_PARTS, ROB_BASE, ROB_TABLES, ROB_SHAPES, ROB_PAIRS, ROB_DOF]] = (
        len(parts), len(robot.base), n_tab, len(placed), len(self_pairs), dof,
    )  # fmt: skip
    h[[ROB_PART0, ROB_BASE0, ROB_TABLE0, ROB_SHAPE0, ROB_PAIR0, ROB_METRIC0]] = (
        p0, b0, t0, g0, s0, m0,
    )  # fmt: skip
    metric = Metric.of(robot)
    h[ROB_MIN_COST] = metric.min_cost
    h[ROB_ANY_WRAP] = float(metric.any_wrap)
    tab = t0
    for i, part in enumerate(parts):
        row = rob[p0 + i]
        row[:16] = robot._consts[i].ravel()
        row[P_PARENT] = robot._parent_index[i]
        if part.type.rotational:
            row[P_JTYPE] = J_ROT
        elif part.type != JointType.RIGID:
            row[P_JTYPE] = J_TRANS
        if robot._part_dof[i] >= 0:
            row[P_SRC], row[P_DOF] = S_INDEP, robot._part_dof[i]
        elif i in deps:
            ref, xs, ys = deps[i]
            row[P_SRC], row[P_DOF], row[P_TAB], row[P_TABLEN] = S_DEP, ref, tab, len(xs)
            rob[tab : tab + len(xs), 0] = xs
            rob[tab : tab + len(xs), 1] = ys
            tab += len(xs)
    for k, b in enumerate(robot.base):
        rob[b0 + k, 0] = 1.0 if b.type.rotational else 0.0
        rob[b0 + k, 1] = "xyz".index(b.axis)
    for g, (pi, pl) in enumerate(placed):
        row = rob[g0 + g]
        row[:16] = pl.pose.matrix().ravel()
        row[G_PART], row[G_KIND] = pi, kind_code(pl.shape)
        row[G_MESH] = mesh_roots[mesh_key(pl.shape)] if pl.shape.kind == "mesh" else -1
        row[G_PARAM : G_PARAM + 3] = shape_params(pl.shape)
        c, half = shape_box(pl.shape)
        row[G_BOXC : G_BOXC + 3] = c
        row[G_BOXH : G_BOXH + 3] = half
    for k, (i, j) in enumerate(self_pairs):
        rob[s0 + k, :2] = (i, j)
    rob[m0, :dof] = metric.weights
    rob[m0 + 1, :dof] = metric.resolutions
    rob[m0 + 2, :dof] = metric.wraps
    return rob


def scene_table(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The scn table from (M, 32) obstacle rows (world box filled here): the rows in the
    order of the hierarchy's leaves, and that order (row -> input index)."""
    m = len(rows)
    if m == 0:
        scn = np.zeros((1, 32))
        scn[0, [SCN_OBS, SCN_NODES, SCN_OBS0, SCN_NODE0]] = (0, 0, 1, 1)
        return scn, np.zeros(0, dtype=np.int64)
    R = rows[:, O_R : O_R + 9].reshape(-1, 3, 3)
    centre = np.einsum("mij,mj->mi", R, rows[:, O_BOXC : O_BOXC + 3]) + rows[:, O_T : O_T + 3]
    half = np.einsum("mij,mj->mi", np.abs(R), rows[:, O_BOXH : O_BOXH + 3])
    rows = rows.copy()
    rows[:, O_WLO : O_WLO + 3] = centre - half
    rows[:, O_WHI : O_WHI + 3] = centre + half
    box, idx, order = bvh.build(centre - half, centre + half, SCENE_LEAF_OBSTACLES)
    k = len(box)
    scn = np.zeros((1 + m + k, 32))
    scn[0, [SCN_OBS, SCN_NODES, SCN_OBS0, SCN_NODE0]] = (m, k, 1, 1 + m)
    scn[1 : 1 + m] = rows[order]
    nodes = scn[1 + m :]
    nodes[:, :6] = box
    leaf = idx[:, 0] < 0
    nodes[:, 6] = np.where(leaf, idx[:, 0] - 1, idx[:, 0] + 1 + m)  # leaf: -(first row + 1)
    nodes[:, 7] = np.where(leaf, idx[:, 1], idx[:, 1] + 1 + m)
    sphere = rows[order, O_KIND] == SHAPE_KINDS.index("sphere")
    reach = np.where(sphere, rows[order, O_PARAM], np.linalg.norm(half[order], axis=1))
    nodes[:, N_RADIUS] = bvh.node_radii(box, idx, centre[order], reach)
    return scn, order


def pad_rows(
    rows: np.ndarray, kind_col: int, param_col: int, boxc_col: int, boxh_col: int, pad: float
) -> None:
    """In place: every convex shape row grown by `pad` [m] in every direction, into a superset
    of the shape swept by a ball of that radius (sphere and capsule radii, box half extents,
    a cylinder's radius and half length: the capsule around it overshot its ends by its
    radius at any pad, and a state that close to an obstacle never proved free); meshes stay
    as they are. Two padded shapes that do not touch are more than the sum of their pads apart
    (the certified check, planning/certify.py)."""
    kind = rows[:, kind_col].astype(int)
    p = rows[:, param_col : param_col + 3]  # (a view: grown in place)
    box, cyl = kind == SHAPE_KINDS.index("box"), kind == SHAPE_KINDS.index("cylinder")
    sphere, capsule = kind == SHAPE_KINDS.index("sphere"), kind == SHAPE_KINDS.index("capsule")
    p[box] += pad
    p[cyl, :2] += pad  # radius and half length: round rims overshoot 0.41 pad
    p[sphere | capsule, 0] += pad
    half = p.copy()
    half[cyl] = p[cyl][:, [0, 0, 1]]
    half[sphere] = p[sphere][:, [0, 0, 0]]
    half[capsule] = np.column_stack([p[capsule, 0], p[capsule, 0], p[capsule, 1] + p[capsule, 0]])
    convex = box | cyl | sphere | capsule  # meshes stay as they are
    rows[convex, boxc_col : boxc_col + 3] = 0.0
    rows[convex, boxh_col : boxh_col + 3] = half[convex]


def obstacle_row(shape: Shape, matrix: np.ndarray, mesh_root: int) -> np.ndarray:
    """One obstacle's (32,) row: pose, kind, mesh, parameters and box (world box: later)."""
    row = np.zeros(32)
    row[O_R : O_R + 9] = matrix[:3, :3].ravel()
    row[O_T : O_T + 3] = matrix[:3, 3]
    row[O_KIND], row[O_MESH] = kind_code(shape), mesh_root
    row[O_PARAM : O_PARAM + 3] = shape_params(shape)
    c, half = shape_box(shape)
    row[O_BOXC : O_BOXC + 3] = c
    row[O_BOXH : O_BOXH + 3] = half
    return row
