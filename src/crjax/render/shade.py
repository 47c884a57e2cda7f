"""Shading of the hits: hit points, floor points, surface frame, light and colour.

A hit's colour is its material's procedural texture (`textures.texture`) at surface
coordinates (tops and the floor: world x, y; x-faces: y, z; y-faces: x, z), times a
fixed directional light by face orientation (tops of objects slightly lighter, the
ceiling flat) and a distance falloff. Pixels that hit nothing are black.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .plan import RenderPlan
from .textures import CEIL_ID, texture, unpack_rgb


def hit_points(plan: RenderPlan, pxy, t, dxw, dyw):
    """World x, y, z (H, W) of the points at ray parameter t from the camera at pxy."""
    px, py = pxy
    hx = px + t * dxw
    hy = py + t * dyw
    hz = plan.cam_h + t * plan.dz
    return hx, hy, hz


def floor_points(f: dict, hx, hy) -> jax.Array:
    """(H, W, 2) world (x, y) of the floor points seen, 0 where the hit is no floor (f:
    `hit.decode` flags)."""
    return jnp.stack([jnp.where(f["floor"], hx, 0.0), jnp.where(f["floor"], hy, 0.0)], -1)


def surface_frame(f: dict, hx, hy, hz):
    """Whether each hit is on a top (the floor, the ceiling and cell tops) and its
    surface coordinates u, v and texture height z (10 m on tops: above any dado)."""
    top = ~f["cell"] | ~f["front"]
    side_x = ~top & f["is_x"]
    # surface coordinates: tops (x, y); x-faces (y, z); y-faces (x, z)
    su = jnp.where(side_x, hy, hx)
    sv = jnp.where(top, hy, hz)
    zz = jnp.where(top, 10.0, hz)
    return top, su, sv, zz


def luminance(f: dict, top, depth, dxw, dyw) -> jax.Array:
    """Brightness factor (H, W): fixed light by face orientation, tops of objects
    slightly lighter, falling off with depth; 0 where nothing is hit."""
    is_ceil, is_x = f["ceil"], f["is_x"]
    lam = jnp.where(top, jnp.where(is_ceil, -0.84, 0.84),
                    jnp.where(is_x, -0.30 * jnp.sign(dxw), -0.45 * jnp.sign(dyw)))
    shade = 0.62 + 0.38 * jnp.maximum(lam, 0.0) - 0.12 * jnp.maximum(-lam, 0.0)
    shade = jnp.where(is_ceil, 0.85, shade)
    return jnp.where(f["hit"], 255.0 / 255.0 * shade / (1.0 + 0.09 * depth), 0.0)


def shade(plan: RenderPlan, f: dict, hx, hy, hz, depth, dxw, dyw) -> jax.Array:
    """(H, W, 3) uint8 colour of the hits (f: `hit.decode` flags, hx, hy, hz: the hit
    points, depth: their z-depth, dxw, dyw: the rays' world x and y components)."""
    top, su, sv, zz = surface_frame(f, hx, hy, hz)
    lum = luminance(f, top, depth, dxw, dyw)
    m_id = jnp.where(f["ceil"], CEIL_ID, f["m"])
    return unpack_rgb(texture(plan.words, m_id, su, sv, zz, lum, f["cell"] & top))
