"""The arrays of a home: walls, floors, doorways and rugs painted into the height and
material grids (`paint`), then the furniture drawn on top with the safety net that drops
any group next to a stray navigable component (`draw_furniture`)."""
from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from .. import materials as mat
from .geometry import HomeContext
from .navmask import navigable_cells


def paint(ctx: HomeContext, grid, rooms, floors, walls, doors, kinds, rug_mat):
    """(height, material) of the empty home: VOID at ceiling height outside, each room's
    walls (the face each room sees in its own wall material), its floor, the doorways
    (each half in the floor of the room on its side) and rugs of `rug_mat` in living
    rooms and bedrooms."""
    h, w = grid
    height = np.full((h, w), ctx.ceiling, np.float32)
    material = np.full((h, w), mat.VOID, np.int32)
    t = ctx.t
    for (y0, x0, y1, x1), wm in zip(rooms, walls, strict=True):
        material[y0 - t:y1 + t, x0 - t:x1 + t] = wm
    for (y0, x0, y1, x1), wm in zip(rooms, walls, strict=True):  # the wall face each room sees
        material[y0 - 1:y1 + 1, x0 - 1:x1 + 1] = wm
    for (y0, x0, y1, x1), fm in zip(rooms, floors, strict=True):
        height[y0:y1, x0:x1] = 0.0
        material[y0:y1, x0:x1] = fm
    for d in doors:
        _doorway(height, material, d, floors[d.rooms[0]], floors[d.rooms[1]])
    if rug_mat is not None:
        _rugs(ctx, material, rooms, kinds, rug_mat)
    return height, material


def _doorway(height, material, d, fa: int, fb: int) -> None:
    """Carve doorway `d`, its halves in floor materials fa and fb."""
    height[d.y0:d.y1, d.x0:d.x1] = 0.0
    if d.along == 1:
        mid = d.y0 + (d.y1 - d.y0) // 2
        material[d.y0:mid, d.x0:d.x1] = fa
        material[mid:d.y1, d.x0:d.x1] = fb
    else:
        mid = d.x0 + (d.x1 - d.x0) // 2
        material[d.y0:d.y1, d.x0:mid] = fa
        material[d.y0:d.y1, mid:d.x1] = fb


def _rugs(ctx: HomeContext, material, rooms, kinds, rug_mat: int) -> None:
    """A rug in 60 % of the living rooms and bedrooms, 35-60 % of the room's sides."""
    rng = ctx.rng
    for (y0, x0, y1, x1), kind in zip(rooms, kinds, strict=True):
        if kind in ("living", "bedroom") and rng.random() < 0.6:
            rh, rw = y1 - y0, x1 - x0
            a = int(rh * rng.uniform(0.35, 0.6))
            b = int(rw * rng.uniform(0.35, 0.6))
            oy = y0 + int(rng.integers(rh // 5, max(rh // 5, rh - a - rh // 5) + 1))
            ox = x0 + int(rng.integers(rw // 5, max(rw // 5, rw - b - rw // 5) + 1))
            material[oy:oy + a, ox:ox + b] = rug_mat


def _draw(height, material, groups, keep) -> None:
    for (_ri, placed), k in zip(groups, keep, strict=True):
        if k:
            for (y0, x0, y1, x1), h, m, _ in placed:
                height[y0:y1, x0:x1] = h
                material[y0:y1, x0:x1] = m


def _culprits(height, cell: float, radius: float, groups, keep, reach: int) -> list[int]:
    """Kept groups within `reach` cells of a navigable cell outside the largest
    navigable component (none when it is the only one)."""
    nav = navigable_cells(height, cell, radius)
    lab, nl = ndimage.label(nav)
    if nl <= 1:
        return []
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    stray = (lab != int(np.argmax(sizes))) & nav
    culprits = []
    for gi, (_ri, placed) in enumerate(groups):
        if not keep[gi]:
            continue
        for (y0, x0, y1, x1), *_ in placed:
            if stray[max(0, y0 - reach):y1 + reach, max(0, x0 - reach):x1 + reach].any():
                culprits.append(gi)
                break
    return culprits


def draw_furniture(height, material, groups, cell: float, radius: float
                   ) -> tuple[list[bool], int]:
    """Draw the furniture `groups` into the arrays (in place), dropping any group next to
    navigable cells outside the main component (a safety net, up to 6 rounds); returns
    (which groups were kept, how many were dropped)."""
    keep = [True] * len(groups)
    base_h, base_m = height.copy(), material.copy()
    _draw(height, material, groups, keep)
    dropped = 0
    reach = int(math.ceil(radius / cell)) + 1
    for _ in range(6):
        culprits = _culprits(height, cell, radius, groups, keep, reach)
        if not culprits:
            break
        for gi in culprits:
            keep[gi] = False
            dropped += 1
        height[:], material[:] = base_h, base_m
        _draw(height, material, groups, keep)
    return keep, dropped
