"""The navigable mask of a heightfield on the host (`navigable_cells`): `make_scene`'s
criterion (a cell centre is navigable when its Euclidean distance to every obstacle cell
is >= the agent radius), computed with summed-area tables over a union of rectangles."""
from __future__ import annotations

import math

import numpy as np

from ..core import DEFAULT_AGENT_RADIUS, DEFAULT_FLOOR_CLEARANCE


def disk_rects(radius: float, cell: float) -> list[tuple[int, int]]:
    """Obstacle offsets that block a cell centre, as a union of centred rectangles
    (half-height, half-width) in cells: an obstacle cell at offset (dy, dx) is closer than
    `radius` to the centre iff (max(|dy|-1/2, 0)^2 + max(|dx|-1/2, 0)^2) cell^2 < radius^2."""
    r2 = (radius / cell) ** 2
    rows = []
    while True:
        ey = max(len(rows) - 0.5, 0.0)
        if ey * ey >= r2:
            break
        rows.append(int(math.ceil(math.sqrt(r2 - ey * ey) + 0.5)) - 1)
    return [(k, rows[k]) for k in range(len(rows)) if k + 1 == len(rows) or rows[k + 1] != rows[k]]


def navigable_cells(height: np.ndarray, cell: float, radius: float = DEFAULT_AGENT_RADIUS,
                    floor_clearance: float = DEFAULT_FLOOR_CLEARANCE) -> np.ndarray:
    """(H, W) bool: cell centres whose distance to every obstacle cell (taller than
    `floor_clearance`) is >= `radius`: `make_scene`'s navigable mask, computed on the host
    with summed-area tables (cells off the grid count as obstacles)."""
    obst = np.asarray(height) > floor_clearance
    h, w = obst.shape
    rects = disk_rects(radius, cell)
    if not rects:
        return np.ones_like(obst)
    k = max(max(a, b) for a, b in rects)
    p = np.ones((h + 2 * k, w + 2 * k), np.int32)
    p[k:k + h, k:k + w] = obst
    s = np.zeros((h + 2 * k + 1, w + 2 * k + 1), np.int32)
    np.cumsum(np.cumsum(p, axis=0), axis=1, out=s[1:, 1:])
    nav = ~obst
    for hy, hx in rects:
        y0, y1, x0, x1 = k - hy, k + hy + 1, k - hx, k + hx + 1
        cnt = (s[y1:y1 + h, x1:x1 + w] - s[y0:y0 + h, x1:x1 + w]
               - s[y1:y1 + h, x0:x0 + w] + s[y0:y0 + h, x0:x0 + w])
        nav &= cnt == 0
    return nav
