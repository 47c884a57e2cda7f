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

Across open floor a ray leaps: where a cell's `clearance` (its Chebyshev distance to
the nearest column) is r >= 2, every cell within r - 1 of it is open floor, so the ray
crosses that square at once, only the floor and the ceiling can stop it there.

A pure function of fixed shapes: `trace` takes a fixed number of steps (the most cells a
ray can cross, height + width of the grid), so it jit-compiles once per grid shape and
vmaps over rays, poses and scenes; `trace_rays` gives the same hits for a batch of rays
in less time (most rays end within a few steps, and only those that do not take more).
Under vmap (over poses, ears, scenes, nested in any order), `trace_rays` walks the rays
of every batch element as one batch: a custom batching rule flattens them, each ray
keeping the index of its scene in a stack of the batch's grids, so the few long rays of
every element share the extra steps instead of each element waiting for its own (the
hits are the same as element by element, bit for bit).
The grid's border is sealed at full height (`make_scene`), so a ray from inside the scene
always ends on a surface. `prepare` makes the `Grid` a scene is walked as (heights cut
at the ceiling, clearance) once, for many calls.
"""
from __future__ import annotations

import functools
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


class _Ray(NamedTuple):
    """A ray's walk through the grid: its origin o and direction d; the cell (i, j) it is
    in, the t of its next x and y boundaries (tx, ty), their spacing (dtx, dty) and its
    step (sx, sy); where it entered the cell (t_in, through the side of axis `entered`,
    -1 at the origin); and, once `done`, what it met (t_hit, axis, sign, mat)."""

    o: jax.Array
    d: jax.Array
    i: jax.Array
    j: jax.Array
    tx: jax.Array
    ty: jax.Array
    dtx: jax.Array
    dty: jax.Array
    sx: jax.Array
    sy: jax.Array
    t_in: jax.Array
    entered: jax.Array
    done: jax.Array
    t_hit: jax.Array
    axis: jax.Array
    sign: jax.Array
    mat: jax.Array


_FLOOR = -2  # a hit on the floor of a cell a leap crossed: its material comes from the point
LEAP = 32
"""The most cells of open floor around a cell that `clearance` counts (a ray crosses at
most LEAP - 1 cells of them at a time); a power of two."""


def _dilate(a: jax.Array, s: int) -> jax.Array:
    """The maximum of `a` and its copies shifted by s cells along each axis and both
    (outside the grid counts as 0): a set of Chebyshev radius s - 1 grows to 2s - 1."""
    p = jnp.pad(a, s)
    rows = jnp.maximum(jnp.maximum(p[:-2 * s], p[s:-s]), p[2 * s:])
    return jnp.maximum(jnp.maximum(rows[:, :-2 * s], rows[:, s:-s]), rows[:, 2 * s:])


def clearance(height: jax.Array, cap: int = LEAP) -> jax.Array:
    """(gh, gw) int32: each cell's Chebyshev distance, in cells, to the nearest column
    (height > 0), rounded down to a power of two (0 on a column) and at most `cap` (a
    power of two): the cells within distance r - 1 of a cell of clearance r are open
    floor. The rounding keeps that true and takes log2(cap) dilations instead of cap."""
    near = (height > 0).astype(jnp.float32)  # within distance 0, then 1, 3, 7, ...
    r = jnp.where(near > 0, 0, cap).astype(jnp.int32)
    s = 1
    while s < cap:
        near = _dilate(near, s)  # within distance 2s - 1
        r = jnp.where((near > 0) & (r == cap), s, r)
        s *= 2
    return r


class Grid(NamedTuple):
    """A scene as `trace` walks it (`prepare`): heights cut at the ceiling, materials,
    `clearance`, cell size, origin and ceiling height."""

    height: jax.Array
    material: jax.Array
    clear: jax.Array
    cell: jax.Array
    origin: jax.Array
    ceiling: jax.Array


def prepare(scene, clear: jax.Array | None = None) -> Grid:
    """The `Grid` of a scene (a Grid is returned as it is): prepare a scene once when
    many calls of `trace` or `trace_rays` walk it. clear: the scene's
    `scene_clearance`, where it was computed and kept beforehand (default: computed
    here)."""
    if isinstance(scene, Grid):
        return scene
    h = jnp.minimum(scene.height, scene.ceiling)
    clear = clearance(h) if clear is None else jnp.asarray(clear, jnp.int32)
    return Grid(h, scene.material, clear, scene.cell, scene.origin, scene.ceiling)


def scene_clearance(scene) -> jax.Array:
    """(gh, gw) int8: the clearance `prepare` computes for the scene, small enough to be
    kept beside a stack of scenes (vmap it over them) whose frames are heard many times."""
    return clearance(jnp.minimum(scene.height, scene.ceiling)).astype(jnp.int8)


def _start(g: Grid, origin, direction, s=0) -> _Ray:
    """A ray from `origin` along `direction` in scene `s` of the stacked grid `g`."""
    o = jnp.asarray(origin, jnp.float32)
    d = jnp.asarray(direction, jnp.float32)
    # inside shard_map, every part of the state varies over the devices as the inputs do
    o, d = o + 0.0 * d[0], d + 0.0 * o[0]
    gh, gw = g.height.shape[-2:]
    cell, ox, oy = g.cell[s], g.origin[s, 0], g.origin[s, 1]
    j = jnp.clip(jnp.floor((o[0] - ox) / cell).astype(jnp.int32), 0, gw - 1)
    i = jnp.clip(jnp.floor((o[1] - oy) / cell).astype(jnp.int32), 0, gh - 1)
    tx, dtx, sx = _first_boundary(o[0], d[0], ox + j * cell, cell)
    ty, dty, sy = _first_boundary(o[1], d[1], oy + i * cell, cell)
    zero, none = jnp.zeros_like(o[0]), jnp.zeros_like(i)
    return _Ray(o, d, i, j, tx, ty, dtx, dty, sx, sy, zero, none - 1, none > 0, zero + jnp.inf,
                none + 2, none + 1, none)


def _boundary_t(o, d, lo_index, step, origin, cell):
    """t at which the ray coordinate o moving at d reaches the far side (in the direction
    of `step`) of cell `lo_index`."""
    x = origin + (lo_index + (step > 0)) * cell
    return jnp.where(d != 0, (x - o) / jnp.where(d != 0, d, 1.0), jnp.inf)


def _leap(g: Grid, r: _Ray, ic, jc, reach, s):
    """The ray carried across the open floor within `reach` cells of its cell (ic, jc):
    (the cell and boundaries where it leaves that square, and the axis it leaves by);
    only the floor and the ceiling can stop it there."""
    cell, ox, oy = g.cell[s], g.origin[s, 0], g.origin[s, 1]
    tx_far = _boundary_t(r.o[0], r.d[0], jc + r.sx * reach, r.sx, ox, cell)
    ty_far = _boundary_t(r.o[1], r.d[1], ic + r.sy * reach, r.sy, oy, cell)
    t_exit = jnp.minimum(tx_far, ty_far)
    by_x = tx_far < ty_far
    y = r.o[1] + r.d[1] * t_exit
    x = r.o[0] + r.d[0] * t_exit
    i_y = jnp.clip(jnp.floor((y - oy) / cell).astype(jnp.int32), ic - reach, ic + reach)
    j_x = jnp.clip(jnp.floor((x - ox) / cell).astype(jnp.int32), jc - reach, jc + reach)
    i = jnp.where(by_x, i_y, ic + r.sy * (reach + 1))
    j = jnp.where(by_x, jc + r.sx * (reach + 1), j_x)
    tx = _boundary_t(r.o[0], r.d[0], j, r.sx, ox, cell)
    ty = _boundary_t(r.o[1], r.d[1], i, r.sy, oy, cell)
    return t_exit, i, j, tx, ty, jnp.where(by_x, 0, 1).astype(jnp.int32)


def _step(g: Grid, r: _Ray, s=0) -> _Ray:
    """One cell further, or across the open floor around it (a finished ray keeps what
    it met), in scene `s` of the stacked grid `g`."""
    gh, gw = g.height.shape[-2:]
    inside = (r.i >= 0) & (r.i < gh) & (r.j >= 0) & (r.j < gw)
    ic, jc = jnp.clip(r.i, 0, gh - 1), jnp.clip(r.j, 0, gw - 1)
    reach = g.clear[s, ic, jc] - 1
    leap = reach >= 1
    t_exit, li, lj, ltx, lty, lent = _leap(g, r, ic, jc, jnp.maximum(reach, 1), s)
    t_out = jnp.where(leap, t_exit, jnp.minimum(r.tx, r.ty))
    h = jnp.where(leap, 0.0, g.height[s, ic, jc])
    hit, t, ax, sg, m = _cell_hit(h, g.material[s, ic, jc], r.t_in, t_out,
                                  jnp.where(leap, -1, r.entered), r.o, r.d, g.ceiling[s],
                                  r.sx, r.sy)
    new = ~r.done & inside & hit
    m = jnp.where(leap & (ax == 2) & (sg == 1), _FLOOR, m)  # the floor of another cell
    along_x = r.tx < r.ty
    return r._replace(
        i=jnp.where(leap, li, jnp.where(along_x, r.i, r.i + r.sy)),
        j=jnp.where(leap, lj, jnp.where(along_x, r.j + r.sx, r.j)),
        tx=jnp.where(leap, ltx, jnp.where(along_x, r.tx + r.dtx, r.tx)),
        ty=jnp.where(leap, lty, jnp.where(along_x, r.ty, r.ty + r.dty)),
        t_in=t_out, entered=jnp.where(leap, lent, jnp.where(along_x, 0, 1)).astype(jnp.int32),
        done=r.done | new | ~inside, t_hit=jnp.where(new, t, r.t_hit),
        axis=jnp.where(new, ax, r.axis), sign=jnp.where(new, sg, r.sign),
        mat=jnp.where(new, m, r.mat))


def _hit(g: Grid, r: _Ray, s=0) -> Hit:
    """What the ray met; the floor's material, where it met the floor within a leap,
    from the cell under the point."""
    point = r.o + r.d * r.t_hit[..., None]
    gh, gw = g.height.shape[-2:]
    cell, ox, oy = g.cell[s], g.origin[s, 0], g.origin[s, 1]
    j = jnp.clip(jnp.floor((point[..., 0] - ox) / cell).astype(jnp.int32), 0, gw - 1)
    i = jnp.clip(jnp.floor((point[..., 1] - oy) / cell).astype(jnp.int32), 0, gh - 1)
    mat = jnp.where(r.mat == _FLOOR, g.material[s, i, j], r.mat)
    return Hit(r.t_hit, point, r.axis, r.sign, mat)


def trace(scene, origin: jax.Array, direction: jax.Array) -> Hit:
    """The first surface the ray from `origin` (3,) along `direction` (3,), a unit
    vector, meets in the unbatched `scene` (or its `Grid`; module docstring). vmap it for many rays;
    `trace_rays` traces a batch of rays faster."""
    g = _stack(prepare(scene))
    gh, gw = g.height.shape[-2:]
    r = jax.lax.fori_loop(0, gh + gw + 2, lambda _, r: _step(g, r), _start(g, origin, direction))
    return _hit(g, r)


def trace_rays(scene, origins: jax.Array, directions: jax.Array, *, steps: int = 16,
               share: int = 16, more: int = 16) -> Hit:
    """`trace` of each of the rays (n, 3) from `origins` along `directions`, with the
    same results, in less time: every ray takes `steps` steps; then, while some have not
    met a surface, n / `share` of those take `more` steps more. Most rays end within a
    few metres, so the few that cross a room alone take the grid's full walk. vmap it
    over poses and scenes as `trace`: under vmap the rays of every batch element are
    walked as one batch (`_batched`), so the few long rays of all of them share the
    extra steps."""
    g = _stack(prepare(scene))
    n = jnp.shape(origins)[0]
    return _flat(int(steps), int(share), int(more))(g, origins, directions,
                                                    jnp.zeros(n, jnp.int32))


def _stack(g: Grid) -> Grid:
    """`g` as a stack of one scene (the form `_walk` takes)."""
    return Grid(*(jnp.asarray(a)[None] for a in g))


@functools.cache
def _flat(steps: int, share: int, more: int):
    """`_walk` of (stacked grid, origins, directions, scene of each ray) with `_batched`
    as its vmap rule."""
    f = jax.custom_batching.custom_vmap(lambda *a: _walk(*a, steps, share, more))
    f.def_vmap(functools.partial(_batched, f))
    return f


def _batched(f, size, in_batched, g, o, d, s):
    """The vmap rule of `_flat`: the rays (size, n, 3) of every batch element traced as
    one batch (size * n, 3) by `f` (so nested vmaps flatten in turn); a batched grid
    (size, scenes, ...) becomes one stack of size * scenes, each ray's scene index
    moved to its element's part of it."""
    def whole(x, b):
        return x if b else jnp.broadcast_to(x, (size,) + jnp.shape(x))

    g_b, o_b, d_b, s_b = in_batched
    o, d, s = whole(o, o_b), whole(d, d_b), whole(s, s_b)
    if any(jax.tree.leaves(g_b)):
        scenes = g.height.shape[-3]
        g = Grid(*(whole(a, b).reshape((-1,) + jnp.shape(a)[1 + b:])
                   for a, b in zip(g, g_b, strict=True)))
        s = s + scenes * jnp.arange(size, dtype=jnp.int32)[:, None]
    hit = f(g, o.reshape(-1, 3), d.reshape(-1, 3), s.reshape(-1))
    hit = jax.tree.map(lambda a: a.reshape((size, -1) + a.shape[1:]), hit)
    return hit, jax.tree.map(lambda _: True, hit)


def _walk(g: Grid, origins, directions, scene, steps: int, share: int, more: int) -> Hit:
    """`trace_rays` of the rays (n, 3), each in its `scene` of the stacked grid `g`, as
    one batch (with one scene in the stack, its index is the constant 0)."""
    n = origins.shape[0]
    k = max(1, -(-n // share))
    one = g.height.shape[0] == 1
    ax = None if one else 0

    def step(r, s):
        return jax.vmap(lambda r, s: _step(g, r, s), (0, ax))(r, 0 if one else s)

    r = jax.vmap(lambda o, d, s: _start(g, o, d, s), (0, 0, ax))(
        origins, directions, 0 if one else scene)
    r = jax.lax.fori_loop(0, steps, lambda _, r: step(r, scene), r)

    def rest(r):
        idx = jnp.nonzero(~r.done, size=k, fill_value=0)[0]
        sub = jax.lax.fori_loop(0, more, lambda _, x: step(x, scene[idx]),
                                jax.tree.map(lambda a: a[idx], r))
        return jax.tree.map(lambda a, b: a.at[idx].set(b), r, sub)

    r = jax.lax.while_loop(lambda r: ~r.done.all(), rest, r)
    return jax.vmap(lambda r, s: _hit(g, r, s), (0, ax))(r, 0 if one else scene)
