"""The paper's non-collision-replay baselines (Sec. 4.2 "Comparisons", Table 1 rows
"Supervised" and "Simulated depthmap"), decoded onto the evaluation grid.

Both give a floorplan (free = navigable for an agent of radius 0.18 m) on the
`grid.eval_grid` points of one frame and a distance function (DF, m) derived from it.
Ground truth (`grid.frame_targets`) defines clearance(x) = distance from x to the
nearest obstacle, gt_free = clearance >= radius and gt_distance = max(clearance -
radius, 0) = the distance to the nearest non-navigable point. The baselines follow the
same definitions with the obstacle set replaced by what each method believes blocked.

Distances on the grid (`floorplan_df`): `decode.df_from_floorplan` measures from a
free cell's centre to the centre of the nearest non-free cell; the boundary of the free
set lies half-way between the two centres, so `floorplan_df` subtracts cell / 2
(floored at 0): the distance from the cell centre to the free set's boundary, an
unbiased estimate of the continuous distance (the uncorrected transform is about
cell / 2 = 3 cm too large on the 64 x 64 grid). Cells outside the grid are unknown,
not obstacles (`outside_free=True`, df_from_floorplan's default and the paper's
evaluation on the square). Use `floorplan_df` for every binary model (the remote
free-space model included) so that Table 1's DF columns compare like with like.

Simulated depthmap (`depthmap_free`): the ground-truth depth image of the frame is
projected onto the floor plane. A grid point is observed free when the pixel it
projects to sees the floor at (about) that point's depth, i.e. the camera ray to the
floor point reaches it (`replay.visible` with the camera, rel_tol 0.1 %: for unoccluded
floor the renderer's depth at the pixel is the exact floor depth at the pixel centre).
Everything else is blocked: obstacles, occluded floor, floor outside the view. The
observed-free set is then eroded by the agent radius with an exact Euclidean distance
transform in the grid:
    clearance = floorplan_df(observed_free)      (distance to the nearest blocked point)
    free = clearance >= radius,    df = max(clearance - radius, 0)
which mirrors gt_free / gt_distance exactly (df > 0 implies free; df = floorplan_df(free)
up to the grid's discretisation). A depthmap cannot see behind occluders, so its
errors concentrate on occluded free space (treated as blocked) and its DF near occlusion
boundaries is too small. Pixel resolution limits it too: a pixel whose centre sees the
floor in front of a wall vouches for the whole pixel footprint, which reaches
depth^2 / (f h) m along the floor (26 cm at 3.5 m for a 64 x 64, 90 degree camera at
1.5 m; 6.4 cm at 256 x 256), so evaluate it on a depth image rendered at the
resolution it is meant to model (the paper's simulator depth: 256 x 256).

Supervised encoder-decoder (`supervised_free`): `models.SupervisedModel` predicts one
logit per grid cell with the project's convention sigmoid(logit) = P(occupied / not
free) (its training target is 1 - gt_free, `train.data`); free = P(free) = sigmoid(
-logit) > threshold (0.5 by default; `decode.choose_threshold` on `supervised_prob_free`
picks it on validation data) and its DF is `floorplan_df(free)`.

All functions are pure and jit/vmap compatible (camera, cell, radius and flags static
where noted).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from crjax.datasets.replay import visible

from ..config import CameraConfig
from ..scene.core import DEFAULT_AGENT_RADIUS
from .decode import df_from_floorplan

DEPTHMAP_REL_TOL = 1e-3
"""`replay.visible` slack of the depthmap baseline (relative depth)."""


def floorplan_df(free: jax.Array, cell: float, outside_free: bool = True,
                 half_cell: bool = True) -> jax.Array:
    """DF (m) of a floorplan on a grid of `cell` m (static): for each free cell the
    distance from its centre to the boundary of the free set, `decode.df_from_floorplan`
    (centre to nearest non-free centre) minus cell / 2 (half_cell=True, see the module
    docstring), floored at 0; 0 where not free. free: (..., n, n) bool. Returns
    (..., n, n) float32. With no non-free cell in the grid a free cell gets the grid's
    diagonal (df_from_floorplan's max_dist) minus cell / 2."""
    free = jnp.asarray(free, bool)
    d = df_from_floorplan(free, float(cell), outside_free=outside_free)
    if half_cell:
        d = jnp.maximum(d - 0.5 * float(cell), 0.0)
    return jnp.where(free, d, 0.0)


def depthmap_observed_free(depth: jax.Array, camera: CameraConfig, grid_pixel: jax.Array,
                           grid_depth: jax.Array,
                           rel_tol: float = DEPTHMAP_REL_TOL) -> jax.Array:
    """(n, n) bool: grid points whose floor point is seen in the depth image: in front of
    the camera, inside the image, and the depth at their pixel is not smaller than their
    own floor depth (`replay.visible` with `camera`, slack `rel_tol`).

    depth: (H, W) ground-truth z-depth m of the frame (`RenderOutput.depth`) rendered
    with `camera` (static). grid_pixel (n, n, 2), grid_depth (n, n): the grid points'
    image coordinates and z-depths (`frame_targets(...)["pixel"]`, ["depth"], or
    `grid.project_grid` for the frame's camera)."""
    depth = jnp.asarray(depth, jnp.float32)
    if tuple(depth.shape[-2:]) != (camera.height, camera.width):
        raise ValueError(f"depth image {tuple(depth.shape)} does not match the camera "
                         f"({camera.height}, {camera.width})")
    grid_depth = jnp.asarray(grid_depth, jnp.float32)
    ahead = grid_depth > 1e-6
    return ahead & visible(depth, grid_pixel, grid_depth, rel_tol=rel_tol, camera=camera)


def depthmap_free(depth: jax.Array, camera: CameraConfig, grid_pixel: jax.Array,
                  grid_depth: jax.Array, radius: float = DEFAULT_AGENT_RADIUS, *,
                  cell: float, rel_tol: float = DEPTHMAP_REL_TOL,
                  outside_free: bool = True) -> dict:
    """The analytical depthmap-projection baseline on one frame's grid.

    depth: (H, W) ground-truth z-depth of the frame rendered with `camera` (static);
    grid_pixel (n, n, 2), grid_depth (n, n): the grid points' projections (as from
    `frame_targets`); radius: agent radius m (0.18); cell: grid cell m (static,
    `grid.grid_cell(n, replay_config)`); rel_tol: visibility slack; outside_free: cells
    beyond the grid are unknown (True, as everywhere in the evaluation) or blocked.

    Returns dict(observed_free (n, n) bool: the floor point is seen;
    clearance (n, n) float32 m: `floorplan_df(observed_free)`, the distance to the
    nearest point not seen free; free (n, n) bool: clearance >= radius (navigable);
    df (n, n) float32 m: max(clearance - radius, 0)). vmap over frames for a batch."""
    obs = depthmap_observed_free(depth, camera, grid_pixel, grid_depth, rel_tol)
    clearance = floorplan_df(obs, cell, outside_free=outside_free)
    r = jnp.asarray(radius, jnp.float32)
    free = obs & (clearance >= r)
    df = jnp.where(free, jnp.maximum(clearance - r, 0.0), 0.0)
    return dict(observed_free=obs, clearance=clearance, free=free, df=df)


def supervised_prob_free(logits: jax.Array) -> jax.Array:
    """P(free) (..., n, n) float32 = sigmoid(-logit) of `SupervisedModel`'s
    floorplan_logits (whose sigmoid is P(occupied))."""
    return jax.nn.sigmoid(-jnp.asarray(logits, jnp.float32))


def supervised_free(logits: jax.Array, threshold: float | jax.Array = 0.5) -> jax.Array:
    """Floorplan (..., n, n) bool of the supervised baseline: P(free) > threshold.
    logits: (B, n, n) `floorplan_logits` (sigmoid = P(occupied))."""
    return supervised_prob_free(logits) > jnp.asarray(threshold, jnp.float32)


def supervised_df(logits: jax.Array, cell: float, threshold: float | jax.Array = 0.5,
                  outside_free: bool = True) -> jax.Array:
    """DF (..., n, n) float32 m of the supervised baseline: `floorplan_df` of
    `supervised_free(logits, threshold)` (its floorplan already accounts for the agent
    radius: it is trained on gt_free). cell static."""
    return floorplan_df(supervised_free(logits, threshold), cell, outside_free=outside_free)
