"""Integer cell rectangles (y0, x0, y1, x1) and the per-home constants in cells
(`HomeContext`, which also carries the home's random generator and style)."""
from __future__ import annotations

import math

import numpy as np

from ..core import DEFAULT_CELL
from .navmask import disk_rects
from .style import HomeStyle


def gap(a, b) -> int:
    """Chebyshev gap in cells between rectangles (negative when they overlap)."""
    return max(b[0] - a[2], a[0] - b[2], b[1] - a[3], a[1] - b[3])


def intersects(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def split_rect(rect, axis: int, pos: int, t: int):
    """The two rectangles either side of a wall of thickness `t` at `pos` across `axis`."""
    y0, x0, y1, x1 = rect
    if axis == 0:
        return (y0, x0, pos, x1), (pos + t, x0, y1, x1)
    return (y0, x0, y1, pos), (y0, pos + t, y1, x1)


def dims(rect):
    """(height, width) of a rectangle in cells."""
    return rect[2] - rect[0], rect[3] - rect[1]


def min_room_cells(cell: float) -> int:
    """The smallest room side (1.6 m) in cells."""
    return int(math.ceil(1.6 / cell))


def min_grid_cells(cell: float = DEFAULT_CELL) -> int:
    """Smallest grid side (cells) that `generate_home` accepts at this cell size."""
    t_max = max(1, int(round(0.15 / cell)))
    return 2 + 2 * t_max + min_room_cells(cell)


class HomeContext:
    """Per-home constants in cells, the home style and the home's random generator."""

    def __init__(self, rng: np.random.Generator, cell: float, ceiling: float, radius: float,
                 style: HomeStyle):
        self.rng = rng
        self.style = style
        self.cell = cell
        self.ceiling = ceiling
        self.radius = radius
        self.t = max(1, int(round(rng.uniform(0.10, 0.15) / cell)))
        self.min_room = min_room_cells(cell)
        self.hall_min = int(math.ceil(style.hall_width[0] / cell))
        self.hall_max = max(self.hall_min, int(math.floor(style.hall_width[1] / cell)))
        self.door_min = int(math.ceil(style.door_width[0] / cell))
        self.door_max = max(self.door_min, int(math.floor(style.door_width[1] / cell)))
        self.jamb = max(1, int(round(0.05 / cell)))
        self.zone_depth = int(math.ceil(0.7 / cell))
        self.zone_margin = int(round(0.1 / cell))
        passage = 2 * len(disk_rects(radius, cell)) - 1  # free width an agent needs
        self.gap = max(passage + 2, int(math.ceil(0.5 / cell)))

    def c(self, m: float) -> int:
        """metres -> cells (at least 1)."""
        return max(1, int(round(m / self.cell)))

    def u(self, lo: float, hi: float) -> int:
        return self.c(self.rng.uniform(lo, hi))

    def tall(self) -> float:
        return self.ceiling if self.rng.random() < 0.5 else float(
            min(self.ceiling, self.rng.uniform(2.0, 2.4)))
