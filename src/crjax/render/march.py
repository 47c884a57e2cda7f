"""The ray march through the heightfield and the per-pixel first-blocker search.

March. Each plane's 2-D ray crosses a fixed number `march_cells` of grid cells. The
crossing sequence is computed in closed form (no scan): the k-th cell boundary event is
the k-th smallest of the merged x- and y-crossing distances (i - ex)/|cx| and
(j - ey)/|cy|; for two arithmetic sequences that merge position is the i minimising
max(tx_i, ty_(k-i)), the floor or ceil of a linear estimate (`event_count`). For a
crossed cell with entry/exit horizontal distances s0 < s1 and height h, rays of slope
tau = dz/|d_xy| are blocked iff tau <= T = max((h - cam)/s0, (h - cam)/s1). Open cells
(h = 0) count too: they block exactly the rays that reach the floor inside them, so the
floor comes out of the same search and the floor point's cell gives its material.

Search. Per plane the maxima of T over CHUNK_CELLS-cell chunks; per pixel the first
chunk whose maximum reaches the pixel's slope, then the first cell in that chunk that
does (one 16-wide gather): O(march + rows x (march/16 + 16)) per column, no
binary-search gather chains.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from crjax.scene.core import Scene

from .plan import CHUNK_CELLS, RenderPlan
from .xla import barrier, take


def plane_setup(plan: RenderPlan, scene: Scene, pose: jax.Array) -> dict:
    """Per-plane constants of the closed-form cell crossing sequence, each (P,)."""
    ny, nx = scene.height.shape
    inv_c = 1.0 / scene.cell
    px, py, yaw = pose[0], pose[1], pose[2]
    cyaw, syaw = jnp.cos(yaw), jnp.sin(yaw)
    cx = cyaw * plan.cos_phi - syaw * plan.sin_phi  # cos(yaw + phi)
    cy = syaw * plan.cos_phi + cyaw * plan.sin_phi
    gx = (px - scene.origin[0]) * inv_c
    gy = (py - scene.origin[1]) * inv_c
    ix0, iy0 = jnp.floor(gx), jnp.floor(gy)
    fx, fy = gx - ix0, gy - iy0
    al = jnp.maximum(jnp.abs(cx), 1e-9)
    be = jnp.maximum(jnp.abs(cy), 1e-9)
    sx = jnp.where(cx >= 0, 1.0, -1.0)
    sy = jnp.where(cy >= 0, 1.0, -1.0)
    # horizontal distance (m) at which the plane's ray leaves the grid
    gxe = jnp.where(cx >= 0, nx - gx, gx) / al
    gye = jnp.where(cy >= 0, ny - gy, gy) / be
    one = jnp.ones_like(cx)
    return dict(
        ex=jnp.where(cx >= 0, fx, 1.0 - fx), ey=jnp.where(cy >= 0, fy, 1.0 - fy),
        ial=1.0 / al, ibe=1.0 / be, wx=al / (al + be), wy=be / (al + be),
        # flat cell index of the k-th cell: lin0 + lx * i + ly * (k - i)
        lin0=(iy0 * nx + ix0) * one, lx=sx, ly=sy * nx,
        ix0=ix0 * one, iy0=iy0 * one, sx=sx, sy=sy,
        grid_exit=jnp.minimum(gxe, gye) * scene.cell,
        cyaw=cyaw * one, syaw=syaw * one)


def event_count(ps: dict, k: jax.Array) -> jax.Array:
    """Number of x-boundary crossings among the first k boundary events (k float,
    broadcast against the plane constants): the merge position of the k-th smallest
    of the x-crossing distances (i - ex)/al and y-crossing distances (j - ey)/be, at
    the floor or ceil of the crossing point of the two lines."""
    ex, ey, ial, ibe = ps["ex"], ps["ey"], ps["ial"], ps["ibe"]
    ic = ps["wx"] * (k - ey) + ps["wy"] * ex
    i0 = jnp.clip(jnp.floor(ic), 0.0, k)
    i1 = jnp.minimum(i0 + 1.0, k)
    v0 = jnp.maximum((i0 - ex) * ial, (k - i0 - ey) * ibe)
    v1 = jnp.maximum((i1 - ex) * ial, (k - i1 - ey) * ibe)
    return jnp.where(v1 < v0, i1, i0)


def event(ps: dict, k: jax.Array, i: jax.Array, ncell: int):
    """Cell entered at the k-th event given its x-crossing count i: entry distance in
    cells, flat cell index (clamped; cells past the grid exit are garbage and are
    discarded by distance), entered through an x-face."""
    tx = (i - ps["ex"]) * ps["ial"]
    ty = (k - i - ps["ey"]) * ps["ibe"]
    e = jnp.maximum(jnp.maximum(tx, ty), 0.0)
    lin = ps["lin0"] + ps["lx"] * i + ps["ly"] * (k - i)
    lin = jnp.clip(lin, 0.0, ncell - 1.0).astype(jnp.int32)
    return e, lin, tx >= ty


def march(plan: RenderPlan, scene: Scene, ps: dict):
    """Blocking slope T of every crossed cell (P, M), its maxima over CHUNK_CELLS-cell
    chunks (P, NC) and the horizontal reach of each plane (P,)."""
    M = plan.march_cells
    c = scene.cell
    ncell = scene.height.size
    col = {k_: v[:, None] for k_, v in ps.items()}
    kr = plan.ks[None, :]
    # materialise: XLA would otherwise recompute the merge for every use below
    i = barrier(event_count(col, kr))
    e, lin, _ = event(col, kr, i, ncell)
    h = barrier(take(scene.height.reshape(-1), lin[:, :M]))
    inv_e = 1.0 / (jnp.maximum(e, 1e-4) * c)
    hr = h - plan.cam_h
    # h = 0 cells (open floor) block the rays that reach z = 0 inside them: the floor
    thr = hr * jnp.where(hr > 0, inv_e[:, :M], inv_e[:, 1:])
    tc = thr.reshape(plan.planes, plan.chunks, CHUNK_CELLS).max(-1)  # chunk maxima
    s_end = jnp.minimum(e[:, M] * c, ps["grid_exit"])
    return barrier((thr, tc, s_end))


def march_pose(plan: RenderPlan, scene: Scene, pose: jax.Array):
    """Plane constants (with `grid_exit` the marched reach), blocking slopes and their
    chunk maxima of `pose` (`plane_setup` and `march`, materialised)."""
    ps = barrier(plane_setup(plan, scene, pose))
    thr, tc, s_end = march(plan, scene, ps)
    return dict(ps, grid_exit=s_end), thr, tc


def search(plan: RenderPlan, thr, tc, pidx, tau_):
    """First cell index k with T_k >= tau_ in plane pidx (M when none): the first
    CHUNK_CELLS-cell chunk whose maximum reaches tau_, then the first cell in it that
    does."""
    P, NC, M = plan.planes, plan.chunks, plan.march_cells
    tcp = tc[None] if plan.level else take(tc, pidx)
    ci = jnp.min(jnp.where(tcp >= tau_[..., None], jnp.arange(NC, dtype=jnp.int32), NC), -1)
    cic = jnp.minimum(ci, NC - 1)
    sl = take(thr.reshape(P * NC, CHUNK_CELLS), pidx * NC + cic)
    s = jnp.min(jnp.where(sl >= tau_[..., None], jnp.arange(CHUNK_CELLS, dtype=jnp.int32),
                          CHUNK_CELLS), -1)
    return jnp.where(ci >= NC, M, cic * CHUNK_CELLS + s)


def pixel_planes(plan: RenderPlan, ps: dict, pidx) -> dict:
    """Plane constants at each pixel's plane pidx (H, W) (broadcast rows when level)."""
    if plan.level:
        return {k_: v[None, :] for k_, v in ps.items()}
    return {k_: take(v, pidx) for k_, v in ps.items()}
