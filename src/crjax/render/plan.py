"""The static constants of one renderer (`RenderPlan`), made once per camera and settings.

Every stage function takes the plan as its first argument; its arrays are closed over
by the traced render function, so they are compile-time constants of the jitted code.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from crjax.config import CameraConfig

from .rays import camera_rays, plane_layout
from .textures import packed_table, pattern_table

DEFAULT_MARCH_CELLS = 256
CHUNK_CELLS = 16  # march chunk of the two-level first-blocker search
BIG = 1e30  # ray parameter of "no hit"


def auto_chunk(P: int, M: int, H: int, W: int) -> int:
    """Poses per vmapped chunk: keep a chunk's intermediates (~P*M + 4*H*W floats per
    pose) around 4 MB so they stay in cache; big batches run chunk after chunk."""
    n = (1 << 20) / (P * M + 4 * H * W)
    return int(np.clip(2 ** round(math.log2(max(n, 1.0))), 1, 64))  # powers of two run best


@dataclass(frozen=True, eq=False)
class RenderPlan:
    """Constants of a renderer for one camera.

    Sizes: march_cells M (cells each plane's ray crosses, a multiple of CHUNK_CELLS),
    chunks NC = M / CHUNK_CELLS, planes P, level (pitch 0: one plane per column), chunk
    (poses per vmapped chunk). Camera: cam_h (m), max_depth (m). Per pixel (H, W) float32:
    a, b, dz (`rays.camera_rays`), tau (slope dz / |d_xy|), inv_g (1 / |d_xy|), inv_dz_up
    (1 / dz where the ray rises, else 0), inv_tau (1 / tau, a level ray's tau taken as
    -1e-12); lo, hi, near int32 (its planes, `rays.PlaneLayout`). Per plane (P,) float32:
    cos_phi, sin_phi. ks: (M + 1,) float32 event numbers 0..M. words:
    `textures.packed_table` as an array.
    """

    camera: CameraConfig
    march_cells: int
    chunks: int
    planes: int
    level: bool
    chunk: int
    cam_h: float
    max_depth: float
    a: jax.Array
    b: jax.Array
    dz: jax.Array
    tau: jax.Array
    inv_g: jax.Array
    inv_dz_up: jax.Array
    inv_tau: jax.Array
    lo: jax.Array
    hi: jax.Array
    near: jax.Array
    cos_phi: jax.Array
    sin_phi: jax.Array
    ks: jax.Array
    words: jax.Array


def march_length(march_cells: int | None) -> int:
    """Cells marched: `march_cells` (default DEFAULT_MARCH_CELLS) rounded up to a
    multiple of CHUNK_CELLS; ValueError below 2."""
    M = int(march_cells or DEFAULT_MARCH_CELLS)
    if M < 2:
        raise ValueError(f"march_cells must be >= 2, got {M}")
    return -(-M // CHUNK_CELLS) * CHUNK_CELLS


def make_plan(camera: CameraConfig, march_cells: int | None = None,
              planes: int | None = None, chunk: int | None = None) -> RenderPlan:
    """The `RenderPlan` of `camera` (arguments as in `renderer.make_renderer`)."""
    W, H = camera.width, camera.height
    M = march_length(march_cells)
    a, b, dz = camera_rays(camera)
    g = np.maximum(np.hypot(a, b), 1e-9)
    phi = np.arctan2(-b, a)  # azimuth offset (ccw from yaw)
    tau = dz / g  # slope of each pixel's ray
    lay = plane_layout(camera, phi, planes)
    f32 = np.float32
    return RenderPlan(
        camera=camera, march_cells=M, chunks=M // CHUNK_CELLS, planes=lay.planes,
        level=lay.level, chunk=int(chunk or auto_chunk(lay.planes, M, H, W)),
        cam_h=float(camera.height_m), max_depth=float(camera.max_depth),
        a=jnp.asarray(a, f32), b=jnp.asarray(b, f32), dz=jnp.asarray(dz, f32),
        tau=jnp.asarray(tau, f32), inv_g=jnp.asarray(1.0 / g, f32),
        inv_dz_up=jnp.asarray(np.where(dz > 0, 1.0 / np.where(dz > 0, dz, 1.0), 0.0), f32),
        inv_tau=jnp.asarray(1.0 / np.where(tau == 0, -1e-12, tau), f32),
        lo=jnp.asarray(lay.lo, jnp.int32), hi=jnp.asarray(lay.hi, jnp.int32),
        near=jnp.asarray(lay.near, jnp.int32),
        cos_phi=jnp.asarray(np.cos(lay.phi), f32), sin_phi=jnp.asarray(np.sin(lay.phi), f32),
        ks=jnp.arange(M + 1, dtype=f32),
        words=jnp.asarray(packed_table(pattern_table())))
