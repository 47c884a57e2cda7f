"""Export a `Scene` as a triangle mesh (trimesh) or a GLB file.

The mesh is the exact geometry the renderer and the collision code see, in world
coordinates (m, z up):

- one top quad per occupied cell (height > 0) at its height, normal +z;
- vertical side quads on every cell edge where the two cells differ in height, spanning
  the lower to the higher height and facing the lower cell; at the grid's outer boundary
  cells face outwards down to z = 0 (the outside counts as height 0);
- a floor quad at z = 0 over the whole grid (normal +z) and a ceiling quad at
  z = scene.ceiling (normal -z), each optional.

Faces carry colours by material (`MATERIAL_COLORS`), tops slightly lighter than sides,
so mesh viewers show something sensible. Every quad has its own 4 vertices (no
merging), two triangles per quad, so face i // 2 is quad i // 2.
"""
from __future__ import annotations

import os

import numpy as np
import trimesh

from ..atomic import atomic_write_bytes
from . import materials as mat
from .core import Scene

# Base RGB colour per material id (uint8), shared with the renderer.
MATERIAL_COLORS = np.full((mat.NUM_MATERIALS, 3), 128, np.uint8)
_C = {
    mat.VOID: (112, 112, 120),
    mat.WALL_PLAIN: (214, 208, 196),
    mat.WALL_STRIPED: (176, 196, 214),
    mat.WALL_BRICK: (170, 92, 70),
    mat.WALL_PANEL: (196, 176, 140),
    mat.FLOOR_WOOD: (150, 104, 62),
    mat.FLOOR_TILE: (206, 206, 200),
    mat.FLOOR_CARPET: (120, 60, 70),
    mat.FLOOR_STONE: (136, 134, 126),
    mat.FLOOR_PARQUET: (176, 128, 76),
    mat.FLOOR_CONCRETE: (160, 160, 164),
    mat.FLOOR_LINO: (90, 140, 120),
    mat.FLOOR_RUG: (60, 80, 140),
    mat.TABLE: (120, 80, 40),
    mat.BED: (200, 200, 230),
    mat.COUCH: (70, 110, 90),
    mat.SHELF: (140, 100, 60),
    mat.WARDROBE: (230, 224, 210),
    mat.CLUTTER: (220, 170, 40),
    mat.CHAIR: (160, 60, 40),
    mat.COUNTER: (110, 110, 120),
    mat.PLANT: (50, 140, 50),
    mat.APPLIANCE: (235, 235, 240),
}
for _k, _v in _C.items():
    MATERIAL_COLORS[_k] = _v
CEILING_COLOR = np.array((236, 236, 232), np.uint8)
del _C, _k, _v


def _quads_to_mesh(quads: np.ndarray, colors: np.ndarray) -> trimesh.Trimesh:
    """quads: (Q, 4, 3) counter-clockwise seen from the front; colors (Q, 3) uint8."""
    q = quads.shape[0]
    verts = quads.reshape(-1, 3).astype(np.float64)
    base = (np.arange(q) * 4)[:, None]
    faces = np.concatenate([base + np.array([[0, 1, 2]]), base + np.array([[0, 2, 3]])], axis=1)
    faces = faces.reshape(-1, 3)
    rgba = np.concatenate([colors, np.full((q, 1), 255, np.uint8)], axis=1)
    face_colors = np.repeat(rgba, 2, axis=0)
    return trimesh.Trimesh(vertices=verts, faces=faces, face_colors=face_colors, process=False)


def _shade(rgb: np.ndarray, f: float) -> np.ndarray:
    return np.clip(rgb.astype(np.float32) * f, 0, 255).astype(np.uint8)


def to_mesh(scene: Scene, *, floor: bool = True, ceiling: bool = True) -> trimesh.Trimesh:
    """The exact geometry of an unbatched `scene` as a coloured `trimesh.Trimesh`."""
    h = np.asarray(scene.height, np.float64)
    if h.ndim != 2:
        raise ValueError(f"to_mesh needs an unbatched scene, got height of shape {h.shape}")
    m = np.asarray(scene.material, np.int64)
    c = float(scene.cell)
    ox, oy = (float(v) for v in np.asarray(scene.origin))
    ny, nx = h.shape
    xs = ox + c * np.arange(nx + 1)
    ys = oy + c * np.arange(ny + 1)
    quads, colors = [], []

    # tops
    iy, ix = np.nonzero(h > 0)
    if iy.size:
        z = h[iy, ix]
        x0, x1, y0, y1 = xs[ix], xs[ix + 1], ys[iy], ys[iy + 1]
        quads.append(np.stack([np.stack([x0, y0, z], -1), np.stack([x1, y0, z], -1),
                               np.stack([x1, y1, z], -1), np.stack([x0, y1, z], -1)], 1))
        colors.append(_shade(MATERIAL_COLORS[m[iy, ix]], 1.1))

    # sides: pad with a ring of height 0 (the outside), material of the taller cell
    hp = np.pad(h, 1)
    mp = np.pad(m, 1)
    # edges between columns ix-1 and ix (padded index ix, ix+1), x = xs[ix]
    hl, hr = hp[1:-1, :-1], hp[1:-1, 1:]  # (ny, nx+1)
    ml, mr = mp[1:-1, :-1], mp[1:-1, 1:]
    ey, ex = np.nonzero(hl != hr)
    if ey.size:
        a, b = hl[ey, ex], hr[ey, ex]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        x = xs[ex]
        y0, y1 = ys[ey], ys[ey + 1]
        plus = a > b  # left cell taller: faces +x
        # +x: (y0,lo) (y1,lo) (y1,hi) (y0,hi); -x: reversed order
        ya = np.where(plus, y0, y1)
        yb = np.where(plus, y1, y0)
        quads.append(np.stack([np.stack([x, ya, lo], -1), np.stack([x, yb, lo], -1),
                               np.stack([x, yb, hi], -1), np.stack([x, ya, hi], -1)], 1))
        colors.append(MATERIAL_COLORS[np.where(plus, ml[ey, ex], mr[ey, ex])])
    # edges between rows iy-1 and iy, y = ys[iy]
    hb, ht = hp[:-1, 1:-1], hp[1:, 1:-1]  # (ny+1, nx)
    mb, mt = mp[:-1, 1:-1], mp[1:, 1:-1]
    ey, ex = np.nonzero(hb != ht)
    if ey.size:
        a, b = hb[ey, ex], ht[ey, ex]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        y = ys[ey]
        x0, x1 = xs[ex], xs[ex + 1]
        plus = a > b  # lower-y cell taller: faces +y
        # +y: (x1,lo) (x0,lo) (x0,hi) (x1,hi); cross((-dx,0,0),(-dx,0,dz)) = (0, dx*dz, 0)
        xa = np.where(plus, x1, x0)
        xb = np.where(plus, x0, x1)
        quads.append(np.stack([np.stack([xa, y, lo], -1), np.stack([xb, y, lo], -1),
                               np.stack([xb, y, hi], -1), np.stack([xa, y, hi], -1)], 1))
        colors.append(_shade(MATERIAL_COLORS[np.where(plus, mb[ey, ex], mt[ey, ex])], 0.9))

    x0, x1, y0, y1 = xs[0], xs[-1], ys[0], ys[-1]
    if floor:
        free = m[h <= 0]
        fm = int(np.bincount(free, minlength=mat.NUM_MATERIALS).argmax()) if free.size \
            else mat.FLOOR_WOOD
        quads.append(np.array([[[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]]]))
        colors.append(MATERIAL_COLORS[fm][None])
    if ceiling:
        zc = float(scene.ceiling)
        quads.append(np.array([[[x0, y0, zc], [x0, y1, zc], [x1, y1, zc], [x1, y0, zc]]]))
        colors.append(CEILING_COLOR[None])
    if not quads:
        return trimesh.Trimesh(vertices=np.zeros((0, 3)), faces=np.zeros((0, 3), np.int64),
                               process=False)
    return _quads_to_mesh(np.concatenate(quads, 0), np.concatenate(colors, 0))


def export_glb(scene: Scene, path: str | os.PathLike, *, floor: bool = True,
               ceiling: bool = True) -> str:
    """Write `to_mesh(scene)` as a binary glTF to `path` atomically; returns the path."""
    path = os.fspath(path)
    data = to_mesh(scene, floor=floor, ceiling=ceiling).export(file_type="glb")
    atomic_write_bytes(path, data)
    return path
