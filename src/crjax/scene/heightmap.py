"""Scenes from arrays of heights (`from_heightmap`), and the checks and padding that mesh
imports share with it: positive metre values, a fixed grid's shape, and centring a
heightfield in a larger grid with VOID around it."""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from . import materials as mat
from .core import (
    DEFAULT_CEILING,
    DEFAULT_FLOOR_CLEARANCE,
    Scene,
    SceneError,
    fit_to_grid,
    make_scene,
)


def default_material(height: np.ndarray, floor_clearance: float) -> np.ndarray:
    """Plain wall where the height is an obstacle, wood floor elsewhere."""
    return np.where(height > floor_clearance, mat.WALL_PLAIN, mat.FLOOR_WOOD).astype(np.int32)


def positive(name: str, value: Any, where: str = "") -> float:
    """`value` as a positive finite float; SceneError naming `name` (and `where`) if not."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (math.isfinite(v) and v > 0):
        raise SceneError(f"{name} must be a positive number of metres, got {value!r}{where}")
    return v


def check_grid(grid: Any) -> tuple[int, int]:
    """A fixed grid (H, W) of two integers >= 3; SceneError if it is not one."""
    try:
        gh, gw = (int(g) for g in grid)
    except (TypeError, ValueError):
        raise SceneError(f"grid must be a pair of cell counts (H, W), got {grid!r}") from None
    if gh < 3 or gw < 3 or (gh, gw) != tuple(grid):
        raise SceneError(f"grid must be two integers >= 3, got {grid!r}")
    return gh, gw


def pad_to_grid(height: np.ndarray, material: np.ndarray, origin: np.ndarray, cell: float,
                grid: Any, ceiling: float, what: str
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre the heightfield in `grid` (VOID around it), shifting the origin to match."""
    gh, gw = check_grid(grid)
    h, w = height.shape
    if h > gh or w > gw:
        raise SceneError(f"{what} of {h}x{w} cells ({h * cell:.2f} x {w * cell:.2f} m) is "
                         f"larger than the grid {gh}x{gw}; use a larger grid or a coarser cell")
    hp, mp = fit_to_grid(height, material, (gh, gw), ceiling=ceiling)
    top, left = (gh - h) // 2, (gw - w) // 2
    return hp, mp, origin - cell * np.array([left, top], np.float64)


def _heights(height: Any) -> np.ndarray:
    """The heights as a float64 array; SceneError unless 2-D, non-empty, finite, >= 0."""
    try:
        h = np.array(height, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise SceneError(f"height must be a numeric array: {e}") from None
    if h.ndim != 2 or h.size == 0:
        raise SceneError(f"height must be a non-empty 2-D array, got shape {h.shape}")
    if not np.all(np.isfinite(h)):
        raise SceneError(f"height contains {int((~np.isfinite(h)).sum())} NaN or infinite values")
    if np.any(h < 0):
        raise SceneError(f"height must be >= 0 m above the floor (min {h.min():.3f} m)")
    return h


def from_heightmap(height: Any, cell: float, material: Any = None, *,
                   origin: Sequence[float] = (0.0, 0.0), grid: tuple[int, int] | None = None,
                   **make_scene_kwargs: Any) -> Scene:
    """A `Scene` from an (H, W) array of heights (m above the floor, 0 = open floor).

    cell: cell size (m). material: (H, W) int ids or None (plain wall / wood floor by
    height). origin: world (x, y) of the array's lower corner. grid: optional (H, W) to
    centre the heightmap in, padded with full-height VOID; the scene origin moves so the
    heightmap keeps its world position. Other keywords go to `make_scene` (ceiling,
    floor_clearance, agent_radius, max_dist, require_start).
    """
    cell = positive("cell", cell)
    h = _heights(height)
    org = np.asarray(origin, np.float64).reshape(-1)
    if org.shape != (2,) or not np.all(np.isfinite(org)):
        raise SceneError(f"origin must be a finite (x, y) pair, got {origin!r}")
    fc = float(make_scene_kwargs.get("floor_clearance", DEFAULT_FLOOR_CLEARANCE))
    ceiling = float(make_scene_kwargs.get("ceiling", DEFAULT_CEILING))
    if material is None:
        m = default_material(h, fc)
    else:
        m = np.asarray(material)
        if m.shape != h.shape:
            raise SceneError(f"material shape {m.shape} differs from height shape {h.shape}")
        if not np.issubdtype(m.dtype, np.integer):
            raise SceneError(f"material must hold integer ids, got dtype {m.dtype}")
    if grid is not None:
        h, m, org = pad_to_grid(h, m, org, cell, grid, ceiling, "heightmap")
    return make_scene(h, m, cell=cell, origin=tuple(org), **make_scene_kwargs)
