"""Generate the car-door panel mesh used by every door scenario: scenarios/meshes/door_panel.stl.

A closed, finely tessellated slab shaped like a car door (SamPP section 4.2: the paper's door
was a VRML model of 31,728 polygons): 1.10 m long (x), 0.90 m high (z), 0.08 m thick at
mid-height (y), bowed 0.02 m outward in plan; the outer skin (+y) curves back 0.025 m towards
the top and bottom edges (barrel profile) while the inner skin stays vertical, and the rear
edge of the window frame above the belt line is slanted. So no horizontal section of the door
reaches beyond its mid-height section: a vertical pillar and a sphere at mid-height touch the
door in the same places (SamPP section 4.5 relies on that). The mesh frame is the centre of the
bounding box; +y points out of the car, +x to the rear. About 30,000 triangles, a binary STL of
~1.5 MB.

Run: python scenarios/tools/make_door_panel.py [--out PATH] [--nu 110] [--nv 66]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import trimesh

LENGTH_M = 1.10
HEIGHT_M = 0.90
THICKNESS_M = 0.08  # at mid-height
BULGE_M = 0.02  # outward bow of both skins in plan, at mid-length
BARREL_M = 0.025  # the outer skin curves back by this much at the top and bottom edges
BELT = 0.55  # belt line (window sill) as a fraction of the height
REAR_SLANT_M = 0.12  # the rear edge of the window frame moves forward by this at the top

DEFAULT_OUT = Path(__file__).resolve().parents[1] / "meshes" / "door_panel.stl"


def surface(u: np.ndarray, v: np.ndarray, side: float) -> np.ndarray:
    """Points of the outer (side=+1) or inner (side=-1) skin at grid parameters u, v in [0, 1]."""
    rear = LENGTH_M - REAR_SLANT_M * np.clip((v - BELT) / (1 - BELT), 0.0, 1.0)
    x = u * rear
    z = v * HEIGHT_M
    bow = BULGE_M * (1.0 - (2.0 * x / LENGTH_M - 1.0) ** 2)
    barrel = BARREL_M * (2.0 * v - 1.0) ** 2
    y = bow + np.where(side > 0, 0.5 * THICKNESS_M - barrel, -0.5 * THICKNESS_M)
    return np.stack([x, y, z], axis=-1)


def door_panel(nu: int = 110, nv: int = 66) -> trimesh.Trimesh:
    """A closed triangle mesh: two skins of nu x nv quads and the four edge strips."""
    u, v = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
    outer = surface(u, v, +1.0).reshape(-1, 3)
    inner = surface(u, v, -1.0).reshape(-1, 3)
    verts = np.vstack([outer, inner])
    n = (nu + 1) * (nv + 1)

    def vid(i: np.ndarray, j: np.ndarray, skin: int) -> np.ndarray:
        return skin * n + i * (nv + 1) + j

    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    i, j = i.ravel(), j.ravel()
    faces = []
    for skin, flip in ((0, False), (1, True)):
        a, b, c, d = (
            vid(i, j, skin),
            vid(i + 1, j, skin),
            vid(i + 1, j + 1, skin),
            vid(i, j + 1, skin),
        )
        t1, t2 = np.stack([a, c, b], 1), np.stack([a, d, c], 1)
        faces += [t1[:, ::-1], t2[:, ::-1]] if flip else [t1, t2]
    # edge strips joining the two skins along the boundary loop of the (u, v) grid
    loop = (
        [(k, 0) for k in range(nu)]
        + [(nu, k) for k in range(nv)]
        + [(k, nv) for k in range(nu, 0, -1)]
        + [(0, k) for k in range(nv, 0, -1)]
    )
    li = np.array([p[0] for p in loop])
    lj = np.array([p[1] for p in loop])
    ni, nj = np.roll(li, -1), np.roll(lj, -1)
    a, b = vid(li, lj, 0), vid(ni, nj, 0)
    c, d = vid(ni, nj, 1), vid(li, lj, 1)
    faces += [np.stack([a, b, c], 1), np.stack([a, c, d], 1)]
    mesh = trimesh.Trimesh(verts, np.vstack(faces), process=True)
    mesh.fix_normals()
    lo, hi = mesh.bounds
    mesh.apply_translation(-0.5 * (lo + hi))
    return mesh


def main(out: Path, nu: int, nv: int) -> trimesh.Trimesh:
    mesh = door_panel(nu, nv)
    out.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(out, file_type="stl")  # trimesh writes binary STL
    return mesh


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--nu", type=int, default=110, help="quads along the length")
    ap.add_argument("--nv", type=int, default=66, help="quads along the height")
    args = ap.parse_args()
    m = main(args.out, args.nu, args.nv)
    ext = m.bounds[1] - m.bounds[0]
    print(
        f"{args.out}: {len(m.faces)} triangles, watertight={m.is_watertight}, extent={ext.round(3)} m"
    )
