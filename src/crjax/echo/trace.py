"""Rays in three dimensions through a heightfield scene: the first surface a ray meets.

A scene (`crjax.scene.Scene`) is, for sound, a box of air from the floor (z = 0) to the
ceiling: every cell is a column of its height (`height`, m; at or above the ceiling a
wall), its material (`material`) on its sides and top, and open floor (height 0) carries
the floor's material. `trace(scene, origin, direction)` walks the ray's cells in the
floor plane (the grid traversal of Amanatides and Woo), and in each cell tests the
column's side where the ray enters it, then the column's top (or the floor) and the
ceiling within the cell. The first surface met is returned with its exact distance,
point, outward normal (an axis and a sign: every surface of a heightfield is
axis-aligned) and material; the ceiling's material is `CEILING`.

A pure function of fixed shapes: a fixed number of cell steps (the most cells a ray can
cross, height + width of the grid), so it jit-compiles once per grid shape and vmaps over
rays, poses and scenes. The grid's border is sealed at full height (`make_scene`), so a
ray from inside the scene always ends on a surface.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

CEILING = -1
"""The material id `trace` gives the ceiling (scene materials are >= 0)."""


class Hit(NamedTuple):
    """Where a ray (or each of a batch of rays) first meets a surface: t, distance from
    the origin (m; inf if none within the grid); point (3,); axis, 0 (x), 1 (y) or 2 (z),
    of the surface's normal and sign, +1 or -1, its direction (the normal points back
    into the air); material, the surface's material id (`CEILING` for the ceiling)."""

    t: jax.Array
    point: jax.Array
    axis: jax.Array
    sign: jax.Array
    material: jax.Array


def _first_boundary(o, d, lo, cell):
    """(t of the first cell boundary along one axis, t between boundaries, step) for a
    ray coordinate o moving at d from a cell whose lower boundary is lo."""
    step = jnp.where(d > 0, 1, -1)
    nxt = jnp.where(d > 0, lo + cell, lo)
    inv = jnp.where(d != 0, 1.0 / jnp.where(d != 0, d, 1.0), jnp.inf)
    t0 = jnp.where(d != 0, (nxt - o) * inv, jnp.inf)
    return t0, jnp.abs(cell * inv), step


def _cell_hit(h, mat, t_in, t_out, entered, o, d, ceiling, step_x, step_y):
    """(hit?, t, axis, sign, material) of the first surface within one cell, between the
    ray's entry t_in (through the side of axis `entered`, -1 at the origin) and its exit
    t_out: the column's side, its top or the floor (z = h), or the ceiling."""
    z_in = o[2] + d[2] * t_in
    side = (entered >= 0) & (z_in < h)
    t_top = jnp.where(d[2] < 0, (h - o[2]) / jnp.where(d[2] < 0, d[2], -1.0), jnp.inf)
    t_ceil = jnp.where(d[2] > 0, (ceiling - o[2]) / jnp.where(d[2] > 0, d[2], 1.0), jnp.inf)
    top = ~side & (d[2] < 0) & (t_top >= t_in) & (t_top <= t_out)
    ceil = ~side & (d[2] > 0) & (t_ceil >= t_in) & (t_ceil <= t_out)
    t = jnp.where(side, t_in, jnp.where(top, t_top, t_ceil))
    axis = jnp.where(side, entered, 2)
    side_sign = jnp.where(entered == 0, -step_x, -step_y)
    sign = jnp.where(side, side_sign, jnp.where(top, 1, -1))
    material = jnp.where(ceil, CEILING, mat)
    return side | top | ceil, t, axis, sign, material


def trace(scene, origin: jax.Array, direction: jax.Array) -> Hit:
    """The first surface the ray from `origin` (3,) along `direction` (3,), a unit
    vector, meets in the unbatched `scene` (module docstring). vmap it for many rays."""
    o = jnp.asarray(origin, jnp.float32)
    d = jnp.asarray(direction, jnp.float32)
    gh, gw = scene.height.shape
    cell, ox, oy = scene.cell, scene.origin[0], scene.origin[1]
    ceiling = scene.ceiling
    j = jnp.clip(jnp.floor((o[0] - ox) / cell).astype(jnp.int32), 0, gw - 1)
    i = jnp.clip(jnp.floor((o[1] - oy) / cell).astype(jnp.int32), 0, gh - 1)
    tx, dtx, sx = _first_boundary(o[0], d[0], ox + j * cell, cell)
    ty, dty, sy = _first_boundary(o[1], d[1], oy + i * cell, cell)
    height = jnp.minimum(scene.height, ceiling)
    init = (i, j, tx, ty, jnp.float32(0.0), jnp.int32(-1), jnp.bool_(False),
            jnp.float32(jnp.inf), jnp.int32(2), jnp.int32(1), jnp.int32(0))

    def body(_, s):
        i, j, tx, ty, t_in, entered, done, t_hit, axis, sign, mat = s
        inside = (i >= 0) & (i < gh) & (j >= 0) & (j < gw)
        ic, jc = jnp.clip(i, 0, gh - 1), jnp.clip(j, 0, gw - 1)
        t_out = jnp.minimum(tx, ty)
        hit, t, ax, sg, m = _cell_hit(height[ic, jc], scene.material[ic, jc], t_in, t_out,
                                      entered, o, d, ceiling, sx, sy)
        new = ~done & inside & hit
        t_hit, axis = jnp.where(new, t, t_hit), jnp.where(new, ax, axis)
        sign, mat = jnp.where(new, sg, sign), jnp.where(new, m, mat)
        done = done | new | ~inside
        along_x = tx < ty
        i = jnp.where(along_x, i, i + sy)
        j = jnp.where(along_x, j + sx, j)
        t_in = t_out
        tx = jnp.where(along_x, tx + dtx, tx)
        ty = jnp.where(along_x, ty, ty + dty)
        entered = jnp.where(along_x, 0, 1).astype(jnp.int32)
        return i, j, tx, ty, t_in, entered, done, t_hit, axis, sign, mat

    s = jax.lax.fori_loop(0, gh + gw + 2, body, init)
    t_hit, axis, sign, mat = s[7], s[8], s[9], s[10]
    return Hit(t_hit, o + d * t_hit, axis, sign, mat)
