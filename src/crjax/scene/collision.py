"""A scene's collision field from a finer obstacle mask than its heightfield.

A `Scene`'s `obstacle_dist` (the distance from every half-cell lattice vertex to the
nearest obstacle, which collisions, start cells and the distance-function ground truth all
read) is normally the exact distance to its obstacle cells (`core.make_scene`). An
imported mesh's cells are judged by a majority of subcells so that the rendered walls sit
where the mesh's are (`scene.mesh`), which leaves up to half a cell of real geometry
outside the obstacle cells. Its collision field is instead the exact distance to the
subcells any face enters: never farther than the real geometry, and at most one subcell
(cell / subcells) nearer.

    dist = fine_obstacle_dist(fine_mask, sub, cell, max_dist)
    scene = with_obstacle_dist(scene, dist)
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from scipy import ndimage

from .core import Scene, SceneError


def valid_subcells(sub) -> bool:
    """Whether `sub` subcells per cell side are allowed: 1 (no subcells) or an even number
    (so the half-cell lattice lies on subcell corners)."""
    return (isinstance(sub, (int, np.integer)) and not isinstance(sub, bool)
            and (sub == 1 or (sub >= 2 and sub % 2 == 0)))


def fine_obstacle_dist(fine: np.ndarray, sub: int, cell: float, max_dist: float) -> np.ndarray:
    """(2H+1, 2W+1) float32 m: from each half-cell lattice vertex of an H x W grid to the
    nearest True subcell of `fine` ((H sub, W sub) bool, sub even; the grid's outer ring
    of cells counts as obstacle, as `make_scene` seals it), clipped at `max_dist`.

    The nearest point of a union of lattice squares to a lattice vertex is a lattice
    vertex, so the exact distance is the distance transform over the subcell corners."""
    fine = np.asarray(fine, bool)
    if sub < 2 or not valid_subcells(sub) or fine.shape[0] % sub or fine.shape[1] % sub:
        raise SceneError(f"subcells must be an even number dividing the fine mask {fine.shape}, "
                         f"got {sub}")
    fine = fine.copy()
    fine[:sub] = fine[-sub:] = True
    fine[:, :sub] = fine[:, -sub:] = True
    hs, ws = fine.shape
    corner = np.zeros((hs + 1, ws + 1), bool)
    for dy in (0, 1):
        for dx in (0, 1):
            corner[dy:dy + hs, dx:dx + ws] |= fine
    dist = ndimage.distance_transform_edt(~corner) * (cell / sub)
    step = sub // 2
    return np.minimum(dist[::step, ::step], max_dist).astype(np.float32)


def with_obstacle_dist(scene: Scene, dist: np.ndarray) -> Scene:
    """`scene` with `dist` as its collision field ((2H+1, 2W+1) m) and its start cells
    recomputed from it: the cells navigable for its agent radius, largest 4-connected
    component (as `make_scene`)."""
    dist = np.asarray(dist, np.float32)
    h, w = scene.grid_shape
    if dist.shape != (2 * h + 1, 2 * w + 1):
        raise SceneError(f"collision field of shape {dist.shape} does not fit a {h}x{w} grid "
                         f"(needs {(2 * h + 1, 2 * w + 1)})")
    nav = dist[1::2, 1::2] >= float(scene.agent_radius)
    labels, n = ndimage.label(nav)
    reach = (labels == 1 + int(np.argmax(np.bincount(labels.ravel())[1:]))) if n else nav
    return scene.replace(obstacle_dist=jnp.asarray(dist), reachable=jnp.asarray(reach))
