"""The evaluation grid: an n x n grid of floor points on the square in front of a camera,
and the per-frame ground truth on it (the paper's Sec. 4.2 "Metrics"; the published
version uses a 64 x 64 grid on the 4 m x 4 m square).

Grid orientation (image-like, a top-down map in front of the agent):
- row r: increasing toward the camera. Row 0 is the far edge, row n - 1 the near edge:
  forward(r) = square_near + square_size - (r + 0.5) * cell.
- column c: increasing to the camera's right. Column 0 is the left edge:
  left(c) = square_size / 2 - (c + 0.5) * cell.
with cell = square_size / n. Points are cell centres, so every point lies strictly
inside the square (`crjax.datasets.replay.in_square` holds for all of them) and `plt.imshow(x)`
of an (n, n) map shows the floor as seen from above with the agent at the bottom centre.

Ground-frame and world conventions follow `crjax.datasets.replay` (forward along the camera's
yaw, left = 90 degrees counter-clockwise; world x, y in m). All functions are pure and
jit/vmap compatible; `camera` and `config` are static (hashable dataclasses).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from crjax.config import CameraConfig
from crjax.datasets.replay import ReplayConfig, floor_projection, visible
from crjax.scene.core import DEFAULT_AGENT_RADIUS, Scene, distance_at

DEFAULT_GRID = 64


def grid_cell(n: int = DEFAULT_GRID, config: ReplayConfig = ReplayConfig()) -> float:
    """Side (m) of one grid cell: square_size / n (0.0625 m for the defaults)."""
    return float(config.square_size) / int(n)


def eval_grid(n: int = DEFAULT_GRID, config: ReplayConfig = ReplayConfig()) -> jax.Array:
    """(n, n, 2) float32 ground-frame (forward, left) m of the cell centres of the
    evaluation square of `config` (see the module docstring for the orientation:
    row 0 far, row n - 1 near; column 0 left, column n - 1 right)."""
    n = int(n)
    if n < 1:
        raise ValueError(f"grid size n must be >= 1 (got {n})")
    cell = grid_cell(n, config)
    k = np.arange(n, dtype=np.float64) + 0.5
    forward = config.square_near + config.square_size - k * cell      # (n,) rows
    left = config.square_size / 2.0 - k * cell                         # (n,) columns
    return jnp.asarray(np.stack(np.meshgrid(forward, left, indexing="ij"), -1), jnp.float32)


def frame_points(cam_pose: jax.Array, grid: jax.Array) -> jax.Array:
    """World (x, y) m of ground-frame points. cam_pose: (3,) (x m, y m, yaw rad);
    grid: (..., 2) (forward, left) m, e.g. `eval_grid()` (n, n, 2). Returns (..., 2)
    float32, the inverse of `crjax.datasets.replay.ground_frame`."""
    cam_pose = jnp.asarray(cam_pose, jnp.float32)
    grid = jnp.asarray(grid, jnp.float32)
    c, s = jnp.cos(cam_pose[2]), jnp.sin(cam_pose[2])
    f, left = grid[..., 0], grid[..., 1]
    return jnp.stack([cam_pose[0] + c * f - s * left, cam_pose[1] + s * f + c * left], -1)


def project_grid(grid: jax.Array, camera: CameraConfig):
    """Project ground-frame points into the image of `camera` (pose independent: a camera
    at the origin facing +x). grid: (..., 2) (forward, left) m. Returns
    `crjax.datasets.replay.floor_projection`'s (pixel (..., 2), depth (...,), in_image (...,))."""
    zero = jnp.zeros((3,), jnp.float32)
    return floor_projection(zero, frame_points(zero, grid), camera)


def coverage(camera: CameraConfig, grid: jax.Array | None = None) -> float:
    """Fraction of grid points (default `eval_grid()`) that project inside the image of
    `camera` (pure geometry, independent of pose and scene). 64 x 64 grids, 64 x 64
    images, 90 deg hfov, 1.5 m high:
      pitched -30 deg, square from 0.5 m (the ReplayConfig default): 0.952 (3898 / 4096;
        only the near corners are outside the view);
      pitch 0 (the paper's forward camera, `train.config.REMOTE_CAMERA` now), square from
        1.5 m (`REMOTE_REPLAY`): 0.984 (4032 / 4096); with the square from 0.5 m only
        0.734 (the floor is in view from 1.5 m ahead).
    Evaluate with the ReplayConfig the model was trained with. Host-side (returns a
    Python float); use `project_grid` inside jitted code."""
    grid = eval_grid() if grid is None else grid
    _, _, ok = project_grid(grid, camera)
    return float(np.mean(np.asarray(ok)))


def frame_targets(scene: Scene, cam_pose: jax.Array, camera: CameraConfig, grid: jax.Array,
                  depth_image: jax.Array | None = None,
                  radius: float | jax.Array = DEFAULT_AGENT_RADIUS,
                  rel_tol: float = 0.03) -> dict:
    """Ground truth of one frame on the evaluation grid.

    scene: an unbatched `Scene`. cam_pose: (3,) the camera's (true) pose (x m, y m,
    yaw rad). camera: its `CameraConfig` (static). grid: (n, n, 2) (forward, left) m,
    e.g. `eval_grid()` (any (..., 2) works). depth_image: optional (H, W) rendered
    z-depth of this frame (`RenderOutput.depth`); needed for `occluded`.
    radius: agent radius (m) defining navigability. rel_tol: `replay.visible` slack.

    Returns a dict of arrays (shapes for an (n, n, 2) grid):
      world_xy (n, n, 2) float32 world (x, y) m of the grid points;
      pixel (n, n, 2) float32 continuous (x column, y row) image coordinates (pixel k's
        centre at k + 0.5; garbage where not covered);
      depth (n, n) float32 z-depth m of the floor point along the optical axis;
      covered (n, n) bool, the point projects inside the image (the evaluation mask:
        the remote model cannot be queried elsewhere);
      gt_distance (n, n) float32 m, `scene.core.distance_at`: distance to the nearest
        non-navigable point for an agent of `radius`, 0 where not navigable (and
        outside the scene grid, whose sealed border is an obstacle);
      gt_free (n, n) bool, navigable: the bilinear clearance is >= radius (so
        gt_distance > 0 implies gt_free);
      occluded (n, n) bool (only when depth_image is given): covered but not visible
        in the rendered depth (`not replay.visible(..., camera=camera)`); False where
        not covered.
    The paper's "occluded and free" subset is covered & occluded & gt_free. vmap over
    frames (cam_pose, depth_image) for a batch.
    """
    world = frame_points(cam_pose, grid)
    pixel, depth, covered = floor_projection(cam_pose, world, camera)
    clear = distance_at(scene, world, 0.0)
    radius = jnp.asarray(radius, jnp.float32)
    out = dict(world_xy=world, pixel=pixel, depth=depth, covered=covered,
               gt_distance=jnp.maximum(clear - radius, 0.0), gt_free=clear >= radius)
    if depth_image is not None:
        vis = visible(depth_image, pixel, depth, rel_tol=rel_tol, camera=camera)
        out["occluded"] = covered & ~vis
    return out
