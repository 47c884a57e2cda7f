"""Each pixel's first hit: the blocking cell's surface, the ceiling, and the hit class.

At pitch 0 the cell found by the search (`march.search`) gives the exact hit
(`plane_hit`): its front face at s0 if the ray is below the cell top there, else the top
(or the floor, h = 0) where the ray descends to h. Depth is z-depth: rays have a unit
forward component, so the ray parameter is the depth.

Pitch != 0 (`box_candidates`): the pixel's own ray is intersected exactly with the boxes
of the cells the two bracketing planes report (slab test; a floor cell is its z = 0
square); the nearer valid box hit wins; if the pixel's ray misses both (only at
silhouettes) the nearer plane's estimate is used. Errors are confined to silhouette
pixels and shrink with PLANE_OVERSAMPLE (about 1/k^2).

The flat ceiling is intersected analytically and wins where it comes first
(`classify`). Pixels whose ray hits nothing within the march or the grid (or only beyond
`max_depth`) are no hit.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from crjax.scene.core import Scene

from .march import event, event_count, pixel_planes, search
from .plan import BIG, RenderPlan
from .xla import barrier, take

MSCALE = 16.0  # packed per-cell value: height + MSCALE * material (heights < 16 m)


def packed_cells(scene: Scene) -> jax.Array:
    """Flat height + MSCALE * material per cell (one gather gives both)."""
    return scene.height.reshape(-1) + MSCALE * scene.material.reshape(-1).astype(jnp.float32)


def world_dirs(plan: RenderPlan, ps: dict):
    """World x and y components (H, W) of the pixel rays at the pose's yaw."""
    cyaw, syaw = ps["cyaw"][0], ps["syaw"][0]
    dxw = plan.a * cyaw + plan.b * syaw
    dyw = plan.a * syaw - plan.b * cyaw
    return dxw, dyw


def plane_hit(plan: RenderPlan, scene, hm, ps, thr, tc, pidx) -> dict:
    """The pixel's first blocking cell in plane pidx and the hit on it from the plane's
    distances (exact when the pixel's ray lies in that plane). hm: `packed_cells`.
    Returns ray parameter t (BIG where none), front (hit a side face), is_x (an x-face),
    lin (flat cell), found, h (cell height), m (material) and reach (m), each (H, W)."""
    M, cam_h = plan.march_cells, plan.cam_h
    kk = barrier(search(plan, thr, tc, pidx, plan.tau))
    pp = pixel_planes(plan, ps, pidx)
    kf = jnp.minimum(kk, M - 1).astype(jnp.float32)
    ii = barrier(event_count(pp, kf))
    e, lin, xface = event(pp, kf, ii, scene.height.size)
    s0 = e * scene.cell
    ny, nx = scene.height.shape
    cix = pp["ix0"] + pp["sx"] * ii
    ciy = pp["iy0"] + pp["sy"] * (kf - ii)
    found = (kk < M) & (cix >= 0) & (cix < nx) & (ciy >= 0) & (ciy < ny)
    chm = barrier(take(hm, lin))
    cm = jnp.floor(chm * (1.0 / MSCALE))
    ch = chm - cm * MSCALE
    front = (cam_h + plan.tau * s0 <= ch) & (ch > 0)
    s_hit = jnp.where(front, s0, (ch - cam_h) * plan.inv_tau)
    t = jnp.where(found, s_hit * plan.inv_g, BIG)
    return dict(t=t, front=front, is_x=xface, lin=lin, found=found, h=ch,
                m=cm.astype(jnp.int32), reach=pp["grid_exit"])


def _inv(d):
    """1 / d with |d| kept at least 1e-12 (its sign kept, 0 counting as positive)."""
    return 1.0 / jnp.where(jnp.abs(d) < 1e-12, jnp.where(d < 0, -1e-12, 1e-12), d)


def box_hit(plan: RenderPlan, scene, pxy, inv_d, r: dict) -> dict:
    """`r` (a `plane_hit`) with the slab test of the pixel's own ray (from the camera at
    pxy = (x, y), inverse direction components inv_d) against the found cell's box (z
    from 0 to its height)."""
    px, py = pxy
    c, cam_h = scene.cell, plan.cam_h
    nx = scene.height.shape[1]
    idx_, idy_, idz_ = inv_d
    lin = r["lin"]
    cix, ciy = lin % nx, lin // nx
    x0 = scene.origin[0] + cix.astype(jnp.float32) * c
    y0 = scene.origin[1] + ciy.astype(jnp.float32) * c
    hh = r["h"]
    ta, tb = (x0 - px) * idx_, (x0 + c - px) * idx_
    ua, ub = (y0 - py) * idy_, (y0 + c - py) * idy_
    za, zb = (0.0 - cam_h) * idz_, (hh - cam_h) * idz_
    txn, tyn, tzn = jnp.minimum(ta, tb), jnp.minimum(ua, ub), jnp.minimum(za, zb)
    t_in = jnp.maximum(jnp.maximum(txn, tyn), tzn)
    t_out = jnp.minimum(jnp.minimum(jnp.maximum(ta, tb), jnp.maximum(ua, ub)),
                        jnp.maximum(za, zb))
    ok = r["found"] & (t_in <= t_out + 1e-5) & (t_out > 0)
    front = (tzn < t_in) & (hh > 0)  # entered through a side
    t = jnp.where(ok, jnp.maximum(t_in, 0.0), BIG)
    return dict(r, t=t, front=front, is_x=txn >= tyn, found=ok)


def box_candidates(plan: RenderPlan, scene, hm, ps, thr, tc, pose, dxw, dyw) -> dict:
    """Pitch != 0: exact slab tests of the pixel's own ray against the cells found in
    the two bracketing planes (a floor cell is its z = 0 square); the nearer plane's
    estimate where the pixel's ray misses both."""
    pxy = pose[0], pose[1]
    inv_d = (_inv(dxw), _inv(dyw), _inv(plan.dz))
    pl = plane_hit(plan, scene, hm, ps, thr, tc, plan.lo)
    ph = plane_hit(plan, scene, hm, ps, thr, tc, plan.hi)
    rl, rh = box_hit(plan, scene, pxy, inv_d, pl), box_hit(plan, scene, pxy, inv_d, ph)
    near_hi = plan.near == plan.hi
    rn = jax.tree.map(lambda x, y: jnp.where(near_hi, y, x), pl, ph)
    use_h = rh["t"] < rl["t"]
    best = jax.tree.map(lambda x, y: jnp.where(use_h, y, x), rl, rh)
    ok = rl["found"] | rh["found"]
    out = jax.tree.map(lambda x, y: jnp.where(ok, x, y), best, rn)
    return dict(out, reach=rn["reach"])


def cell_hit(plan: RenderPlan, scene, hm, ps, thr, tc, pose, dxw, dyw) -> dict:
    """Each pixel's hit on the cells (`plane_hit` at pitch 0, else `box_candidates`)."""
    if plan.level:
        return plane_hit(plan, scene, hm, ps, thr, tc, plan.lo)
    return box_candidates(plan, scene, hm, ps, thr, tc, pose, dxw, dyw)


def classify(plan: RenderPlan, scene, r: dict):
    """Ray parameter t (H, W) of the first hit, cells or the flat ceiling (analytic,
    valid within the marched range; the floor is found by the march: open cells block
    the rays that reach z = 0 inside them), and its packed class code: bit 0 hit (within
    max_depth), 1 floor, 2 ceiling, 3 side face, 4 x-face, bits 8+ material. Both
    materialised (one fusion each instead of one per flag)."""
    t_cell = r["t"]
    t_ceil = (scene.ceiling - plan.cam_h) * plan.inv_dz_up
    t_ceil = jnp.where((plan.inv_dz_up > 0) & (t_ceil <= r["reach"] * plan.inv_g), t_ceil, BIG)
    t = jnp.minimum(t_cell, t_ceil)
    hit = t <= plan.max_depth
    is_ceil = hit & (t_ceil < t_cell)
    is_floor = hit & ~is_ceil & (r["h"] <= 0)
    code = (hit.astype(jnp.int32) | (is_floor.astype(jnp.int32) << 1)
            | (is_ceil.astype(jnp.int32) << 2) | (r["front"].astype(jnp.int32) << 3)
            | (r["is_x"].astype(jnp.int32) << 4) | (r["m"] << 8))
    return barrier((t, code))


def decode(code: jax.Array) -> dict:
    """The flags of a `classify` code: hit, floor, ceil, front, is_x, m (material id) and
    cell (a hit on a cell's side or top, not floor or ceiling)."""
    hit, is_floor, is_ceil = (code & 1) > 0, (code & 2) > 0, (code & 4) > 0
    front, is_x, m_id = (code & 8) > 0, (code & 16) > 0, code >> 8
    return dict(hit=hit, floor=is_floor, ceil=is_ceil, front=front, is_x=is_x, m=m_id,
                cell=hit & ~is_floor & ~is_ceil)
