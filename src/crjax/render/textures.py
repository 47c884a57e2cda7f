"""Procedural material textures of the renderer.

Patterns come from world coordinates per material (floor patterns per FLOOR_* id, wall
patterns per WALL_* id, furniture colours with lighter tops). Their parameters are a
float table (`pattern_table`, one row per material id) quantised into four int32 words
per material (`packed_table`), so shading a pixel takes four lookups (`texture`).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from crjax.scene import materials as mat
from crjax.scene.export import CEILING_COLOR, MATERIAL_COLORS

from .xla import take

# Per-material pattern parameters, one row per material id:
#  0-2 colour A (0..1), 3-5 colour B, 6 tile size u (m), 7 tile size v (m),
#  8 row offset (fraction of a tile per row; <0: random per row), 9 grout width (m),
#  10 grout brightness factor, 11 checker (alternate A/B by tile parity),
#  12 per-tile tint amplitude, 13 speckle amplitude, 14 dado height (m; below it colour
#  B, walls only), 15 top-face brightness factor.
PATTERN_PARAMS = 16
CEIL_ID = mat.NUM_MATERIALS  # packed-table row of the ceiling (plain colour)

_COLUMNS = dict(a=(0, 3), b=(3, 6), su=6, sv=7, off=8, grout=9, gf=10, checker=11,
                tint=12, speckle=13, dado=14, top=15)


def set_row(t: np.ndarray, i: int, **kw) -> None:
    """Set pattern parameters of material `i` in table `t` by name (colours a, b in
    RGB8; see the column list above)."""
    for k, v in kw.items():
        sl = _COLUMNS[k]
        if isinstance(sl, tuple):
            t[i, sl[0]:sl[1]] = np.asarray(v, np.float32) / 255.0
        else:
            t[i, sl] = v


def _floor_rows(t: np.ndarray) -> None:
    set_row(t, mat.FLOOR_WOOD, su=1.2, sv=0.15, off=-1, grout=0.006, gf=0.55, tint=0.22,
            speckle=0.04)
    set_row(t, mat.FLOOR_TILE, su=0.3, sv=0.3, grout=0.012, gf=0.6, tint=0.04, speckle=0.02)
    set_row(t, mat.FLOOR_CARPET, speckle=0.35)
    set_row(t, mat.FLOOR_STONE, su=0.5, sv=0.33, off=0.5, grout=0.015, gf=0.5, tint=0.25,
            speckle=0.08)
    set_row(t, mat.FLOOR_PARQUET, b=(120, 80, 44), su=0.2, sv=0.2, grout=0.004, gf=0.6,
            checker=1, tint=0.1, speckle=0.03)
    set_row(t, mat.FLOOR_CONCRETE, su=1.0, sv=1.0, grout=0.004, gf=0.75, tint=0.06,
            speckle=0.15)
    set_row(t, mat.FLOOR_LINO, b=(230, 230, 220), su=0.25, sv=0.25, checker=1, speckle=0.02)
    set_row(t, mat.FLOOR_RUG, b=(200, 160, 60), su=0.12, sv=1e3, checker=1, speckle=0.2)


def _wall_rows(t: np.ndarray) -> None:
    # u runs along the wall, v is the height
    set_row(t, mat.WALL_PLAIN, speckle=0.03)
    set_row(t, mat.WALL_STRIPED, b=(232, 236, 240), su=0.1, sv=1e3, checker=1, speckle=0.03)
    set_row(t, mat.WALL_BRICK, su=0.22, sv=0.075, off=0.5, grout=0.012, gf=1.6, tint=0.15,
            speckle=0.06)
    set_row(t, mat.WALL_PANEL, b=(120, 90, 60), su=0.5, sv=1e3, grout=0.01, gf=0.6,
            dado=0.9, speckle=0.03)
    set_row(t, mat.VOID, speckle=0.0)


def _furniture_rows(t: np.ndarray) -> None:
    for i in mat.FURNITURE:
        t[i, 15] = 1.18
        t[i, 13] = 0.05
    set_row(t, mat.SHELF, su=0.04, sv=0.4, grout=0.02, gf=0.6, top=1.15)  # shelf boards
    set_row(t, mat.WARDROBE, su=0.5, sv=1e3, grout=0.01, gf=0.7)
    set_row(t, mat.CLUTTER, tint=0.4, su=0.05, sv=0.05)
    set_row(t, mat.PLANT, speckle=0.4)
    set_row(t, mat.BED, b=(150, 150, 200), su=1e3, sv=0.3, checker=1)


def pattern_table() -> np.ndarray:
    """(NUM_MATERIALS, PATTERN_PARAMS) float32 pattern parameters per material id:
    defaults (the export colour, untiled, light speckle), then floors, walls, furniture."""
    t = np.zeros((mat.NUM_MATERIALS, PATTERN_PARAMS), np.float32)
    base = MATERIAL_COLORS.astype(np.float32) / 255.0
    t[:, 0:3] = base
    t[:, 3:6] = base * 0.8
    t[:, 6:8] = 1e3  # no tiles
    t[:, 10] = 1.0
    t[:, 12] = 0.0
    t[:, 13] = 0.03
    t[:, 14] = -1.0
    t[:, 15] = 1.0
    _floor_rows(t)
    _wall_rows(t)
    _furniture_rows(t)
    return t


def _quantise(v, unit, lo=0, hi=255, none=None) -> int:
    """v in whole `unit`s, asserted exact and within [lo, hi]; 0 where v >= none."""
    if none is not None and v >= none:
        return 0
    r = int(round(v / unit))
    assert lo <= r <= hi and abs(r * unit - v) < 1e-6 * max(1.0, v) + 1e-9, (v, unit)
    return r


def _pattern_words(row: np.ndarray) -> tuple[int, int]:
    """The two quantised parameter words of one pattern-table row (see `packed_table`)."""
    q = _quantise
    su, sv, off, gw, gf, chk, tint, speck, dado, top = row[6:16]
    offc = 2 if off < 0 else (1 if off > 0 else 0)
    w0 = (q(su, 0.005, 1, 255, none=100.0) | q(sv, 0.005, 1, 255, none=100.0) << 8
          | offc << 16 | q(gw, 0.001, 0, 31) << 18 | int(chk) << 23
          | q(top - 1.0, 0.01, 0, 63) << 24)
    w1 = (q(gf, 0.01) | q(tint, 0.01) << 8 | q(speck, 0.01) << 16
          | (q(dado, 0.01, 0, 127) if dado > 0 else 0) << 24)
    return w0, w1


def packed_table(t: np.ndarray) -> np.ndarray:
    """(NUM_MATERIALS + 1, 4) int32 per material: two words of quantised pattern
    parameters and the two colours as RGB8, so shading needs four lookups per pixel.
    The last row (CEIL_ID) is the ceiling's plain colour.

    word 0: tile u, tile v (5 mm units, 0 = untiled) | row offset code (0: none, 1: half,
    2: random per row) << 16 | grout (mm) << 18 | checker << 23 | (top factor - 1) in
    percent << 24. word 1: grout factor, tint, speckle (percent) | dado height (cm) << 24.
    """
    n = mat.NUM_MATERIALS
    out = np.zeros((n + 1, 4), np.int64)
    for i in range(n):
        out[i, 0], out[i, 1] = _pattern_words(t[i])
        for j, sl in ((2, slice(0, 3)), (3, slice(3, 6))):
            rgb = np.clip(np.round(t[i, sl] * 255.0), 0, 255).astype(np.int64)
            out[i, j] = rgb[0] | rgb[1] << 8 | rgb[2] << 16
    cc = CEILING_COLOR.astype(np.int64)
    out[n, 0] = 0
    out[n, 1] = 100  # grout factor 1, no tint or speckle
    out[n, 2] = out[n, 3] = cc[0] | cc[1] << 8 | cc[2] << 16
    return out.astype(np.int32)


def hash2(a: jax.Array, b: jax.Array) -> jax.Array:
    """Integer lattice hash -> float in [0, 1)."""
    h = (a.astype(jnp.uint32) * jnp.uint32(0x8DA6B343)
         ^ b.astype(jnp.uint32) * jnp.uint32(0xD8163841))
    h = (h ^ (h >> 13)) * jnp.uint32(0x27D4EB2D)
    h = h ^ (h >> 15)
    return (h >> 8).astype(jnp.float32) * jnp.float32(1.0 / (1 << 24))


def _unpack_params(words: jax.Array, m_id: jax.Array) -> dict:
    """The pattern parameters of material `m_id` from `packed_table` words."""
    w0, w1 = take(words, (m_id, 0)), take(words, (m_id, 1))
    ca, cb = take(words, (m_id, 2)), take(words, (m_id, 3))
    su_q, sv_q = (w0 & 255).astype(jnp.float32), ((w0 >> 8) & 255).astype(jnp.float32)
    return dict(
        ca=ca, cb=cb,
        su=jnp.where(su_q > 0, su_q * 0.005, 1e3), sv=jnp.where(sv_q > 0, sv_q * 0.005, 1e3),
        offc=(w0 >> 16) & 3, gw=((w0 >> 18) & 31).astype(jnp.float32) * 0.001,
        checker=((w0 >> 23) & 1).astype(jnp.float32),
        top=1.0 + ((w0 >> 24) & 63).astype(jnp.float32) * 0.01,
        gf=(w1 & 255).astype(jnp.float32) * 0.01,
        tint=((w1 >> 8) & 255).astype(jnp.float32) * 0.01,
        speck=((w1 >> 16) & 255).astype(jnp.float32) * 0.01,
        dado=((w1 >> 24) & 127).astype(jnp.float32) * 0.01)


def _pattern(p: dict, u, v, z):
    """Colour-B weight (checker parity or below the dado) and brightness factor (tile
    tint, speckle, grout) of the pattern `p` at surface coordinates u, v and height z."""
    sv = p["sv"]
    tv = jnp.floor(v / sv)
    offc = p["offc"]
    row_off = jnp.where(offc == 2, hash2(tv.astype(jnp.int32), jnp.int32(7)),
                        0.5 * offc.astype(jnp.float32) * tv)
    uu = u / p["su"] + row_off
    tu = jnp.floor(uu)
    fu = (uu - tu) * p["su"]
    fv = v - tv * sv
    grout = (fu < p["gw"]) | (fv < p["gw"])
    ti, tj = tu.astype(jnp.int32), tv.astype(jnp.int32)
    parity = ((ti + tj) & 1).astype(jnp.float32) * p["checker"]
    wb = jnp.maximum(parity, (z < p["dado"]).astype(jnp.float32))
    tint = 1.0 + p["tint"] * (hash2(ti, tj) - 0.5)
    sp = 1.0 + p["speck"] * (hash2(jnp.floor(u * 50.0).astype(jnp.int32) + 1013,
                                   jnp.floor(v * 50.0).astype(jnp.int32)) - 0.5)
    return wb, tint * sp * jnp.where(grout, p["gf"], 1.0)


def texture(words: jax.Array, m_id: jax.Array, u: jax.Array, v: jax.Array,
            z: jax.Array, lum: jax.Array, top_face: jax.Array) -> jax.Array:
    """Procedural pattern of material `m_id` at surface coordinates u, v (m) and height z
    (m), times `lum` (times the material's top factor where `top_face`), as packed RGB8
    (int32: r | g << 8 | b << 16). words: `packed_table` as an array."""
    p = _unpack_params(words, m_id)
    wb, f = _pattern(p, u, v, z)
    f = f * jnp.where(top_face, p["top"], 1.0) * lum
    packed = jnp.zeros(m_id.shape, jnp.int32)
    for c in range(3):
        a_c = ((p["ca"] >> (8 * c)) & 255).astype(jnp.float32)
        b_c = ((p["cb"] >> (8 * c)) & 255).astype(jnp.float32)
        val = jnp.clip((a_c + (b_c - a_c) * wb) * f + 0.5, 0.0, 255.0).astype(jnp.int32)
        packed = packed | (val << (8 * c))
    return packed


def unpack_rgb(packed: jax.Array) -> jax.Array:
    """int32 r | g << 8 | b << 16 -> uint8 (..., 3)."""
    return jax.lax.bitcast_convert_type(packed, jnp.uint8)[..., :3]
