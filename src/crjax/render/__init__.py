"""A 2.5D column ray caster for heightfield scenes: RGB, z-depth and floor maps.

`make_renderer(camera)` returns a pure `render_fn(scene, pose) -> RenderOutput` that
jit-compiles once per image shape and vmaps over poses and scenes. Its cost grows with
image width x (image height + march length), not with pixels x march steps, and not with
the number of triangles:

1. Vertical planes. With pitch 0 the rays of an image column lie in one vertical plane
   through the camera at the column's azimuth: one plane per column. With pitch != 0
   they do not; a set of PLANE_OVERSAMPLE x (azimuth span / pixel) planes covering the
   view is marched and every pixel uses the two planes bracketing its own azimuth (5.).
2. March. Each plane's 2-D ray crosses a fixed number `march_cells` of grid cells. The
   crossing sequence is computed in closed form (no scan): the k-th cell boundary event
   is the k-th smallest of the merged x- and y-crossing distances (i - ex)/|cx| and
   (j - ey)/|cy|; for two arithmetic sequences that merge position is the i minimising
   max(tx_i, ty_(k-i)), the floor or ceil of a linear estimate. For a crossed cell with
   entry/exit horizontal distances s0 < s1 and height h, rays of slope tau = dz/|d_xy|
   are blocked iff tau <= T = max((h - cam)/s0, (h - cam)/s1). Open cells (h = 0) count
   too: they block exactly the rays that reach the floor inside them, so the floor comes
   out of the same search and the floor point's cell gives its material.
3. Search. Per plane the maxima of T over 16-cell chunks; per pixel the first chunk whose
   maximum reaches the pixel's slope, then the first cell in that chunk that does
   (one 16-wide gather): O(march + rows x (march/16 + 16)) per column, no binary-search
   gather chains.
4. Hit. At pitch 0 the found cell gives the exact hit: its front face at s0 if the ray is
   below the cell top there, else the top (or the floor, h = 0) where the ray descends to
   h. The flat ceiling is intersected analytically and wins where it comes first. Depth
   is z-depth: rays have a unit forward component, so the ray parameter is the depth.
5. Pitch != 0: the pixel's own ray is intersected exactly with the boxes of the cells the
   two bracketing planes report (slab test; a floor cell is its z = 0 square); the nearer
   valid box hit wins; if the pixel's ray misses both (only at silhouettes) the nearer
   plane's estimate is used. Errors are confined to silhouette pixels and shrink with
   PLANE_OVERSAMPLE (about 1/k^2).
6. Shading. Procedural textures from world coordinates per material (floor patterns per
   FLOOR_* id, wall patterns per WALL_* id, furniture colours with lighter tops), a fixed
   directional light by face orientation and a distance falloff; material parameters are
   quantised into four int32 words per material (four lookups per pixel).

Pixels whose ray hits nothing within the march or the grid (or only beyond `max_depth`)
get depth `max_depth`, floor False and black. Outside the grid there is nothing (as in
`scene.export.to_mesh`); `make_scene` seals the border, so rays normally end on it.

Performance notes (XLA:CPU): XLA recomputes a fused producer for every element of a
broadcast or slice, and `optimization_barrier` is dropped before fusion on CPU, so stages
are materialised with `_barrier` (an identity conditional on a data-dependent predicate);
under vmap the batch runs as `lax.map` over vmapped chunks of `chunk` poses so the
intermediates stay in cache (a `custom_vmap` rule; results are identical to a plain
vmap). The renderer is not differentiable (custom_vmap has no JVP; outputs are discrete).
"""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from crjax.config import CameraConfig
from crjax.scene import materials as mat
from crjax.scene.core import Scene
from crjax.scene.export import CEILING_COLOR, MATERIAL_COLORS

DEFAULT_MARCH_CELLS = 256
PLANE_OVERSAMPLE = 4.0
_BIG = 1e30


@struct.dataclass
class RenderOutput:
    """rgb: (H, W, 3) uint8. depth: (H, W) float32 z-depth in m (max_depth where nothing
    is hit). floor: (H, W) bool, the first hit is the floor plane. floor_xy: (H, W, 2)
    float32 world (x, y) of the floor point seen (valid where `floor`)."""

    rgb: jax.Array
    depth: jax.Array
    floor: jax.Array
    floor_xy: jax.Array


# ------------------------------------------------------------------ textures
# Per-material pattern parameters, one row per material id:
#  0-2 colour A (0..1), 3-5 colour B, 6 tile size u (m), 7 tile size v (m),
#  8 row offset (fraction of a tile per row; <0: random per row), 9 grout width (m),
#  10 grout brightness factor, 11 checker (alternate A/B by tile parity),
#  12 per-tile tint amplitude, 13 speckle amplitude, 14 dado height (m; below it colour
#  B, walls only), 15 top-face brightness factor.
_NP = 16


def _pattern_table() -> np.ndarray:
    t = np.zeros((mat.NUM_MATERIALS, _NP), np.float32)
    base = MATERIAL_COLORS.astype(np.float32) / 255.0
    t[:, 0:3] = base
    t[:, 3:6] = base * 0.8
    t[:, 6:8] = 1e3  # no tiles
    t[:, 10] = 1.0
    t[:, 12] = 0.0
    t[:, 13] = 0.03
    t[:, 14] = -1.0
    t[:, 15] = 1.0

    def row(i, **kw):
        keys = dict(a=(0, 3), b=(3, 6), su=6, sv=7, off=8, grout=9, gf=10, checker=11,
                    tint=12, speckle=13, dado=14, top=15)
        for k, v in kw.items():
            sl = keys[k]
            if isinstance(sl, tuple):
                t[i, sl[0]:sl[1]] = np.asarray(v, np.float32) / 255.0
            else:
                t[i, sl] = v

    # floors
    row(mat.FLOOR_WOOD, su=1.2, sv=0.15, off=-1, grout=0.006, gf=0.55, tint=0.22,
        speckle=0.04)
    row(mat.FLOOR_TILE, su=0.3, sv=0.3, grout=0.012, gf=0.6, tint=0.04, speckle=0.02)
    row(mat.FLOOR_CARPET, speckle=0.35)
    row(mat.FLOOR_STONE, su=0.5, sv=0.33, off=0.5, grout=0.015, gf=0.5, tint=0.25,
        speckle=0.08)
    row(mat.FLOOR_PARQUET, b=(120, 80, 44), su=0.2, sv=0.2, grout=0.004, gf=0.6,
        checker=1, tint=0.1, speckle=0.03)
    row(mat.FLOOR_CONCRETE, su=1.0, sv=1.0, grout=0.004, gf=0.75, tint=0.06, speckle=0.15)
    row(mat.FLOOR_LINO, b=(230, 230, 220), su=0.25, sv=0.25, checker=1, speckle=0.02)
    row(mat.FLOOR_RUG, b=(200, 160, 60), su=0.12, sv=1e3, checker=1, speckle=0.2)
    # walls (u runs along the wall, v is the height)
    row(mat.WALL_PLAIN, speckle=0.03)
    row(mat.WALL_STRIPED, b=(232, 236, 240), su=0.1, sv=1e3, checker=1, speckle=0.03)
    row(mat.WALL_BRICK, su=0.22, sv=0.075, off=0.5, grout=0.012, gf=1.6, tint=0.15,
        speckle=0.06)
    row(mat.WALL_PANEL, b=(120, 90, 60), su=0.5, sv=1e3, grout=0.01, gf=0.6, dado=0.9,
        speckle=0.03)
    row(mat.VOID, speckle=0.0)
    for i in mat.FURNITURE:
        t[i, 15] = 1.18
        t[i, 13] = 0.05
    row(mat.SHELF, su=0.04, sv=0.4, grout=0.02, gf=0.6, top=1.15)  # shelf boards
    row(mat.WARDROBE, su=0.5, sv=1e3, grout=0.01, gf=0.7)
    row(mat.CLUTTER, tint=0.4, su=0.05, sv=0.05)
    row(mat.PLANT, speckle=0.4)
    row(mat.BED, b=(150, 150, 200), su=1e3, sv=0.3, checker=1)
    return t


def _take(x: jax.Array, idx) -> jax.Array:
    """x[idx] for indices known to be in bounds (no negative-index wrapping or clamping
    code around XLA's gather)."""
    return x.at[idx].get(mode="promise_in_bounds", wrap_negative_indices=False)


def _hash2(a: jax.Array, b: jax.Array) -> jax.Array:
    """Integer lattice hash -> float in [0, 1)."""
    h = a.astype(jnp.uint32) * jnp.uint32(0x8DA6B343) ^ b.astype(jnp.uint32) * jnp.uint32(0xD8163841)
    h = (h ^ (h >> 13)) * jnp.uint32(0x27D4EB2D)
    h = h ^ (h >> 15)
    return (h >> 8).astype(jnp.float32) * jnp.float32(1.0 / (1 << 24))


_CEIL_ID = mat.NUM_MATERIALS  # table row of the ceiling (plain colour)


def _packed_table(t: np.ndarray) -> np.ndarray:
    """(NUM_MATERIALS + 1, 4) int32 per material: two words of quantised pattern
    parameters and the two colours as RGB8, so shading needs four lookups per pixel.

    word 0: tile u, tile v (5 mm units, 0 = untiled) | row offset code (0: none, 1: half,
    2: random per row) << 16 | grout (mm) << 18 | checker << 23 | (top factor - 1) in
    percent << 24. word 1: grout factor, tint, speckle (percent) | dado height (cm) << 24.
    """
    n = mat.NUM_MATERIALS
    out = np.zeros((n + 1, 4), np.int64)

    def q(v, unit, lo=0, hi=255, none=None):
        if none is not None and v >= none:
            return 0
        r = int(round(v / unit))
        assert lo <= r <= hi and abs(r * unit - v) < 1e-6 * max(1.0, v) + 1e-9, (v, unit)
        return r

    for i in range(n):
        su, sv, off, gw, gf, chk, tint, speck, dado, top = t[i, 6:16]
        offc = 2 if off < 0 else (1 if off > 0 else 0)
        out[i, 0] = (q(su, 0.005, 1, 255, none=100.0) | q(sv, 0.005, 1, 255, none=100.0) << 8
                     | offc << 16 | q(gw, 0.001, 0, 31) << 18 | int(chk) << 23
                     | q(top - 1.0, 0.01, 0, 63) << 24)
        out[i, 1] = (q(gf, 0.01) | q(tint, 0.01) << 8 | q(speck, 0.01) << 16
                     | (q(dado, 0.01, 0, 127) if dado > 0 else 0) << 24)
        for j, sl in ((2, slice(0, 3)), (3, slice(3, 6))):
            rgb = np.clip(np.round(t[i, sl] * 255.0), 0, 255).astype(np.int64)
            out[i, j] = rgb[0] | rgb[1] << 8 | rgb[2] << 16
    cc = CEILING_COLOR.astype(np.int64)
    out[n, 0] = 0
    out[n, 1] = 100  # grout factor 1, no tint or speckle
    out[n, 2] = out[n, 3] = cc[0] | cc[1] << 8 | cc[2] << 16
    return out.astype(np.int32)


def _texture(words: jax.Array, m_id: jax.Array, u: jax.Array, v: jax.Array,
             z: jax.Array, lum: jax.Array, top_face: jax.Array) -> jax.Array:
    """Procedural pattern of material `m_id` at surface coordinates u, v (m) and height z
    (m), times `lum` (times the material's top factor where `top_face`), as packed RGB8
    (int32: r | g << 8 | b << 16)."""
    w0, w1 = _take(words, (m_id, 0)), _take(words, (m_id, 1))
    ca, cb = _take(words, (m_id, 2)), _take(words, (m_id, 3))
    su_q, sv_q = (w0 & 255).astype(jnp.float32), ((w0 >> 8) & 255).astype(jnp.float32)
    su = jnp.where(su_q > 0, su_q * 0.005, 1e3)
    sv = jnp.where(sv_q > 0, sv_q * 0.005, 1e3)
    offc = (w0 >> 16) & 3
    gw = ((w0 >> 18) & 31).astype(jnp.float32) * 0.001
    checker = ((w0 >> 23) & 1).astype(jnp.float32)
    top = 1.0 + ((w0 >> 24) & 63).astype(jnp.float32) * 0.01
    gf = (w1 & 255).astype(jnp.float32) * 0.01
    tint_a = ((w1 >> 8) & 255).astype(jnp.float32) * 0.01
    speck_a = ((w1 >> 16) & 255).astype(jnp.float32) * 0.01
    dado_h = ((w1 >> 24) & 127).astype(jnp.float32) * 0.01
    tv = jnp.floor(v / sv)
    row_off = jnp.where(offc == 2, _hash2(tv.astype(jnp.int32), jnp.int32(7)),
                        0.5 * offc.astype(jnp.float32) * tv)
    uu = u / su + row_off
    tu = jnp.floor(uu)
    fu = (uu - tu) * su
    fv = v - tv * sv
    grout = (fu < gw) | (fv < gw)
    ti, tj = tu.astype(jnp.int32), tv.astype(jnp.int32)
    parity = ((ti + tj) & 1).astype(jnp.float32) * checker
    wb = jnp.maximum(parity, (z < dado_h).astype(jnp.float32))
    tint = 1.0 + tint_a * (_hash2(ti, tj) - 0.5)
    sp = 1.0 + speck_a * (_hash2(jnp.floor(u * 50.0).astype(jnp.int32) + 1013,
                                 jnp.floor(v * 50.0).astype(jnp.int32)) - 0.5)
    f = tint * sp * jnp.where(grout, gf, 1.0) * jnp.where(top_face, top, 1.0) * lum
    packed = jnp.zeros(m_id.shape, jnp.int32)
    for c in range(3):
        a_c = ((ca >> (8 * c)) & 255).astype(jnp.float32)
        b_c = ((cb >> (8 * c)) & 255).astype(jnp.float32)
        val = jnp.clip((a_c + (b_c - a_c) * wb) * f + 0.5, 0.0, 255.0).astype(jnp.int32)
        packed = packed | (val << (8 * c))
    return packed


def _unpack_rgb(packed: jax.Array) -> jax.Array:
    """int32 r | g << 8 | b << 16 -> uint8 (..., 3)."""
    return jax.lax.bitcast_convert_type(packed, jnp.uint8)[..., :3]


# ------------------------------------------------------------------ the renderer
def _camera_rays(camera: CameraConfig):
    """Per-pixel ray constants (camera frame, yaw 0): forward-horizontal a, rightward b,
    vertical dz, with a unit forward (optical axis) component, so the ray parameter of a
    hit is its z-depth. World direction at yaw: (a cos - ... ) see `_world_dirs`."""
    W, H = camera.width, camera.height
    f = (W / 2.0) / math.tan(math.radians(camera.hfov_deg) / 2.0)
    u = (np.arange(W) + 0.5 - W / 2.0) / f
    v = (np.arange(H) + 0.5 - H / 2.0) / f
    p = math.radians(camera.pitch_deg)
    a = np.broadcast_to((math.cos(p) + v * math.sin(p))[:, None], (H, W))
    b = np.broadcast_to(u[None, :], (H, W))
    dz = np.broadcast_to((math.sin(p) - v * math.cos(p))[:, None], (H, W))
    return a.astype(np.float64), b.astype(np.float64), dz.astype(np.float64)


def ray_directions(camera: CameraConfig, yaw: float) -> np.ndarray:
    """(H, W, 3) float64 world ray directions at `yaw`, scaled to a unit forward
    component (a hit at parameter t has z-depth t). For tests and reference renderers."""
    a, b, dz = _camera_rays(camera)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.stack([a * cy + b * sy, a * sy - b * cy, dz], -1)


def _identity_cond(tree):
    leaf = jax.tree.leaves(tree)[0]
    pred = jnp.isnan(jnp.ravel(leaf)[0].astype(jnp.float32))
    return jax.lax.cond(pred, lambda t: jax.tree.map(jnp.zeros_like, t), lambda t: t, tree)


@jax.custom_batching.custom_vmap
def _barrier(tree):
    """Identity that makes XLA materialise `tree` (fusion cannot cross a conditional with
    a data-dependent predicate; `optimization_barrier` is dropped before fusion on CPU).
    Stops XLA from recomputing costly producers for every element of broadcasts/slices."""
    return _identity_cond(tree)


@_barrier.def_vmap
def _barrier_vmap(axis_size, in_batched, tree):
    return _barrier(tree), in_batched[0]


_MSCALE = 16.0  # packed per-cell value: height + _MSCALE * material (heights < 16 m)
_S = 16  # march chunk for the two-level first-blocker search


def _auto_chunk(P: int, M: int, H: int, W: int) -> int:
    """Poses per vmapped chunk: keep a chunk's intermediates (~P*M + 4*H*W floats per
    pose) around 4 MB so they stay in cache; big batches run chunk after chunk."""
    n = (1 << 20) / (P * M + 4 * H * W)
    return int(np.clip(2 ** round(math.log2(max(n, 1.0))), 1, 64))  # powers of two run best


def make_renderer(camera: CameraConfig, *, march_cells: int | None = None,
                  planes: int | None = None, chunk: int | None = None):
    """A pure render function `render_fn(scene, pose) -> RenderOutput` for `camera`.

    scene: an unbatched `Scene`; pose: (3,) float32 (x, y, yaw) in m and radians.
    march_cells: grid cells each plane's ray crosses (fixed trip count; default 256, at
    least 9 m at 5 cm cells; rounded up to a multiple of 16). Rays that cross no blocking
    cell within the march see nothing (depth max_depth). planes: vertical planes marched
    when pitch != 0 (default about PLANE_OVERSAMPLE per pixel of azimuth); ignored at
    pitch 0 (one per column). chunk: poses per chunk under vmap (default: automatic).

    jit and vmap it freely (over poses and/or scenes; it closes over numpy constants
    only). Under vmap it runs the batch in chunks of `chunk` poses (`lax.map` over
    vmapped chunks) so intermediates stay in cache; outputs are identical.
    """
    W, H = camera.width, camera.height
    M = int(march_cells or DEFAULT_MARCH_CELLS)
    if M < 2:
        raise ValueError(f"march_cells must be >= 2, got {M}")
    M = -(-M // _S) * _S
    NC = M // _S
    cam_h = float(camera.height_m)
    max_depth = float(camera.max_depth)
    a, b, dz = _camera_rays(camera)
    g = np.maximum(np.hypot(a, b), 1e-9)
    phi = np.arctan2(-b, a)  # azimuth offset (ccw from yaw)
    tau = dz / g  # slope of each pixel's ray
    level = camera.pitch_deg == 0.0
    if level:
        P = W
        plane_phi = phi[0]
        lo_idx = hi_idx = near_idx = np.broadcast_to(np.arange(W)[None, :], (H, W))
    else:
        pmin, pmax = float(phi.min()), float(phi.max())
        span = max(pmax - pmin, 1e-6)
        hfov = math.radians(camera.hfov_deg)
        P = int(planes or min(max(W, math.ceil(PLANE_OVERSAMPLE * W * span / hfov)), 16 * W))
        plane_phi = np.linspace(pmin, pmax, P)
        qf = (phi - pmin) / span * (P - 1)
        lo_idx = np.clip(np.floor(qf), 0, P - 1).astype(np.int64)
        hi_idx = np.clip(lo_idx + 1, 0, P - 1)
        near_idx = np.clip(np.round(qf), 0, P - 1).astype(np.int64)
    chunk = int(chunk or _auto_chunk(P, M, H, W))

    f32 = np.float32
    c_a, c_b, c_dz, c_tau = (jnp.asarray(x, f32) for x in (a, b, dz, tau))
    c_inv_g = jnp.asarray(1.0 / g, f32)
    c_cos_phi = jnp.asarray(np.cos(plane_phi), f32)
    c_sin_phi = jnp.asarray(np.sin(plane_phi), f32)
    c_lo, c_hi, c_near = (jnp.asarray(x, jnp.int32) for x in (lo_idx, hi_idx, near_idx))
    c_words = jnp.asarray(_packed_table(_pattern_table()))
    c_inv_dz_up = jnp.asarray(np.where(dz > 0, 1.0 / np.where(dz > 0, dz, 1.0), 0.0), f32)
    c_inv_tau = jnp.asarray(1.0 / np.where(tau == 0, -1e-12, tau), f32)
    ks = jnp.arange(M + 1, dtype=f32)

    def plane_setup(scene: Scene, pose: jax.Array) -> dict:
        """Per-plane constants of the closed-form cell crossing sequence."""
        ny, nx = scene.height.shape
        inv_c = 1.0 / scene.cell
        px, py, yaw = pose[0], pose[1], pose[2]
        cyaw, syaw = jnp.cos(yaw), jnp.sin(yaw)
        cx = cyaw * c_cos_phi - syaw * c_sin_phi  # cos(yaw + phi)
        cy = syaw * c_cos_phi + cyaw * c_sin_phi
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

    def march(scene: Scene, ps: dict):
        """Blocking slope T of every crossed cell (P, M), its maxima over 16-cell chunks
        (P, NC) and the horizontal reach of each plane (P,)."""
        c = scene.cell
        ncell = scene.height.size
        col = {k_: v[:, None] for k_, v in ps.items()}
        kr = ks[None, :]
        # materialise: XLA would otherwise recompute the merge for every use below
        i = _barrier(event_count(col, kr))
        e, lin, _ = event(col, kr, i, ncell)
        h = _barrier(_take(scene.height.reshape(-1), lin[:, :M]))
        inv_e = 1.0 / (jnp.maximum(e, 1e-4) * c)
        hr = h - cam_h
        # h = 0 cells (open floor) block the rays that reach z = 0 inside them: the floor
        thr = hr * jnp.where(hr > 0, inv_e[:, :M], inv_e[:, 1:])
        tc = thr.reshape(P, NC, _S).max(-1)  # chunk maxima
        s_end = jnp.minimum(e[:, M] * c, ps["grid_exit"])
        return _barrier((thr, tc, s_end))

    def search(thr, tc, pidx, tau_):
        """First cell index k with T_k >= tau_ in plane pidx (M when none): the first
        16-cell chunk whose maximum reaches tau_, then the first cell in it that does."""
        tcp = tc[None] if level else _take(tc, pidx)
        ci = jnp.min(jnp.where(tcp >= tau_[..., None], jnp.arange(NC, dtype=jnp.int32), NC), -1)
        cic = jnp.minimum(ci, NC - 1)
        sl = _take(thr.reshape(P * NC, _S), pidx * NC + cic)
        s = jnp.min(jnp.where(sl >= tau_[..., None], jnp.arange(_S, dtype=jnp.int32), _S), -1)
        return jnp.where(ci >= NC, M, cic * _S + s)

    def pixel_planes(ps, pidx):
        if level:
            return {k_: v[None, :] for k_, v in ps.items()}
        return {k_: _take(v, pidx) for k_, v in ps.items()}

    def plane_hit(scene, hm, ps, thr, tc, pidx):
        """The pixel's first blocking cell in plane pidx and the hit on it from the plane's
        distances (exact when the pixel's ray lies in that plane). hm: packed
        height + _MSCALE * material per cell."""
        kk = _barrier(search(thr, tc, pidx, c_tau))
        pp = pixel_planes(ps, pidx)
        kf = jnp.minimum(kk, M - 1).astype(jnp.float32)
        ii = _barrier(event_count(pp, kf))
        e, lin, xface = event(pp, kf, ii, scene.height.size)
        s0 = e * scene.cell
        ny, nx = scene.height.shape
        cix = pp["ix0"] + pp["sx"] * ii
        ciy = pp["iy0"] + pp["sy"] * (kf - ii)
        found = (kk < M) & (cix >= 0) & (cix < nx) & (ciy >= 0) & (ciy < ny)
        chm = _barrier(_take(hm, lin))
        cm = jnp.floor(chm * (1.0 / _MSCALE))
        ch = chm - cm * _MSCALE
        front = (cam_h + c_tau * s0 <= ch) & (ch > 0)
        s_hit = jnp.where(front, s0, (ch - cam_h) * c_inv_tau)
        t = jnp.where(found, s_hit * c_inv_g, _BIG)
        return dict(t=t, front=front, is_x=xface, lin=lin, found=found, h=ch,
                    m=cm.astype(jnp.int32), reach=pp["grid_exit"])

    def core(scene: Scene, pose: jax.Array) -> RenderOutput:
        pose = jnp.asarray(pose, jnp.float32)
        ps = _barrier(plane_setup(scene, pose))
        thr, tc, s_end = march(scene, ps)
        ps = dict(ps, grid_exit=s_end)
        px, py = pose[0], pose[1]
        cyaw, syaw = ps["cyaw"][0], ps["syaw"][0]
        dxw = c_a * cyaw + c_b * syaw
        dyw = c_a * syaw - c_b * cyaw
        ny, nx = scene.height.shape
        hm = scene.height.reshape(-1) + _MSCALE * scene.material.reshape(-1).astype(jnp.float32)
        if level:
            r = plane_hit(scene, hm, ps, thr, tc, c_lo)
        else:
            r = box_candidates(scene, hm, ps, thr, tc, pose, dxw, dyw)
        # the flat ceiling, analytic, valid within the marched range (the floor is found
        # by the march: open cells block the rays that reach z = 0 inside them)
        t_cell = r["t"]
        t_ceil = (scene.ceiling - cam_h) * c_inv_dz_up
        t_ceil = jnp.where((c_inv_dz_up > 0) & (t_ceil <= r["reach"] * c_inv_g), t_ceil, _BIG)
        t = jnp.minimum(t_cell, t_ceil)
        hit = t <= max_depth
        is_ceil = hit & (t_ceil < t_cell)
        is_floor = hit & ~is_ceil & (r["h"] <= 0)
        is_cell = hit & ~is_ceil & ~is_floor
        # materialise as depth + one packed code (one fusion each instead of one per flag)
        code = (hit.astype(jnp.int32) | (is_floor.astype(jnp.int32) << 1)
                | (is_ceil.astype(jnp.int32) << 2) | (r["front"].astype(jnp.int32) << 3)
                | (r["is_x"].astype(jnp.int32) << 4) | (r["m"] << 8))
        t, code = _barrier((t, code))
        hit, is_floor, is_ceil = (code & 1) > 0, (code & 2) > 0, (code & 4) > 0
        front, is_x, m_id = (code & 8) > 0, (code & 16) > 0, code >> 8
        is_cell = hit & ~is_floor & ~is_ceil
        depth = jnp.where(hit, t, max_depth)
        hx = px + t * dxw
        hy = py + t * dyw
        hz = cam_h + t * c_dz
        floor_xy = jnp.stack([jnp.where(is_floor, hx, 0.0), jnp.where(is_floor, hy, 0.0)], -1)

        # surface frame
        top = ~is_cell | ~front
        side_x = ~top & is_x
        # surface coordinates: tops (x, y); x-faces (y, z); y-faces (x, z)
        su = jnp.where(side_x, hy, hx)
        sv = jnp.where(top, hy, hz)
        zz = jnp.where(top, 10.0, hz)
        # shading: fixed light by face orientation, tops of objects slightly lighter
        lam = jnp.where(top, jnp.where(is_ceil, -0.84, 0.84),
                        jnp.where(is_x, -0.30 * jnp.sign(dxw), -0.45 * jnp.sign(dyw)))
        shade = 0.62 + 0.38 * jnp.maximum(lam, 0.0) - 0.12 * jnp.maximum(-lam, 0.0)
        shade = jnp.where(is_ceil, 0.85, shade)
        lum = jnp.where(hit, 255.0 / 255.0 * shade / (1.0 + 0.09 * depth), 0.0)
        m_id = jnp.where(is_ceil, _CEIL_ID, m_id)
        rgb = _unpack_rgb(_texture(c_words, m_id, su, sv, zz, lum, is_cell & top))
        return RenderOutput(rgb=rgb, depth=depth.astype(jnp.float32), floor=is_floor,
                            floor_xy=floor_xy.astype(jnp.float32))

    def box_candidates(scene, hm, ps, thr, tc, pose, dxw, dyw):
        """Pitch != 0: exact slab tests of the pixel's own ray against the cells found in
        the two bracketing planes (a floor cell is its z = 0 square); the nearer plane's
        estimate where the pixel's ray misses both."""
        px, py = pose[0], pose[1]
        c = scene.cell
        nx = scene.height.shape[1]

        def inv(d):
            return 1.0 / jnp.where(jnp.abs(d) < 1e-12, jnp.where(d < 0, -1e-12, 1e-12), d)

        idx_, idy_, idz_ = inv(dxw), inv(dyw), inv(c_dz)

        def box(r):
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
            t = jnp.where(ok, jnp.maximum(t_in, 0.0), _BIG)
            return dict(r, t=t, front=front, is_x=txn >= tyn, found=ok)

        pl = plane_hit(scene, hm, ps, thr, tc, c_lo)
        ph = plane_hit(scene, hm, ps, thr, tc, c_hi)
        rl, rh = box(pl), box(ph)
        near_hi = c_near == c_hi
        rn = jax.tree.map(lambda x, y: jnp.where(near_hi, y, x), pl, ph)
        use_h = rh["t"] < rl["t"]
        best = jax.tree.map(lambda x, y: jnp.where(use_h, y, x), rl, rh)
        ok = rl["found"] | rh["found"]
        out = jax.tree.map(lambda x, y: jnp.where(ok, x, y), best, rn)
        return dict(out, reach=rn["reach"])

    render_fn = _chunked_vmap(core, chunk)
    render_fn.core = core  # the same function without the chunked vmap rule
    render_fn.march = lambda scene, pose: march(scene, plane_setup(scene, pose))
    render_fn.camera = camera
    render_fn.march_cells = M
    render_fn.planes = P
    render_fn.chunk = chunk
    return render_fn


def _chunked_vmap(core, chunk: int):
    """`core` whose vmap runs `lax.map` over vmapped chunks of `chunk` elements."""
    fn = jax.custom_batching.custom_vmap(core)

    @fn.def_vmap
    def _rule(axis_size, in_batched, scene, pose):
        scene_b, pose_b = in_batched
        if not pose_b:
            pose = jnp.broadcast_to(pose, (axis_size,) + pose.shape)
        any_scene = any(jax.tree.leaves(scene_b))
        if any_scene:  # batch every scene leaf so the chunks can slice them
            scene = jax.tree.map(
                lambda x, bb: x if bb else jnp.broadcast_to(x, (axis_size,) + x.shape),
                scene, scene_b)
        s_ax = 0 if any_scene else None
        inner = jax.vmap(core, in_axes=(s_ax, 0))
        cs = min(chunk, axis_size)
        if cs >= axis_size:
            out = inner(scene, pose)
        else:
            n = -(-axis_size // cs)
            pad = n * cs - axis_size

            def split(x):
                if pad:
                    x = jnp.concatenate([x, jnp.broadcast_to(x[:1], (pad,) + x.shape[1:])])
                return x.reshape((n, cs) + x.shape[1:])

            poses = split(pose)
            if any_scene:
                scenes = jax.tree.map(split, scene)
                out = jax.lax.map(lambda a: inner(a[0], a[1]), (scenes, poses))
            else:
                out = jax.lax.map(lambda q: inner(scene, q), poses)
            out = jax.tree.map(lambda x: x.reshape((n * cs,) + x.shape[2:])[:axis_size], out)
        return out, jax.tree.map(lambda _: True, out)

    return fn


@functools.lru_cache(maxsize=16)
def cached_renderer(camera: CameraConfig):
    """`make_renderer(camera)` with the default settings, made once per camera: the one
    renderer training batches, evaluation and statistics share (not jitted itself; it is
    traced into their jitted functions)."""
    return make_renderer(camera)


@functools.lru_cache(maxsize=32)
def _jitted(camera: CameraConfig, march_cells: int | None, batched: bool):
    fn = make_renderer(camera, march_cells=march_cells)
    return jax.jit(jax.vmap(fn, in_axes=(None, 0)) if batched else fn)


def render(scene: Scene, pose, camera: CameraConfig = CameraConfig(), *,
           march_cells: int | None = None) -> RenderOutput:
    """Render one pose (3,) or a batch of poses (N, 3) of one unbatched scene; the jitted
    renderer is cached per (camera, march_cells)."""
    pose = jnp.asarray(pose, jnp.float32)
    return _jitted(camera, march_cells, pose.ndim == 2)(scene, pose)
