"""Pixel-aligned feature sampling: image pixel coordinates -> bilinear feature lookup.

Coordinate conventions (continuous, half-pixel centres):

- A point's image position is (x, y) = (column, row) in image pixel units; image pixel k
  covers [k, k + 1) and has its centre at k + 0.5.
- A feature map of h x w cells over an H x W image has strides s_y = H / h and
  s_x = W / w: feature cell c covers image pixels [c s, (c + 1) s), centre c s + s / 2.
- Hence the continuous feature index (cell centres at integers) of image coordinate x is
  u = x / s_x - 0.5 (and v = y / s_y - 0.5).

Bilinear interpolation between the four surrounding cell centres; coordinates outside
[0, w - 1] x [0, h - 1] (the outer half cell, or points off the image) are clamped, i.e.
the border cell's value is repeated (scipy.ndimage.map_coordinates(order=1,
mode="nearest") gives the same numbers). Implemented with flat-index gathers, so the
gradient flows into the features (and into the coordinates, almost everywhere).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def pixel_to_feature_coords(pixel: jnp.ndarray, image_size: tuple[int, int],
                            feature_size: tuple[int, int]) -> jnp.ndarray:
    """(..., 2) image (x col, y row) in pixels -> (..., 2) continuous feature (u, v)
    indices, cell centres at integers (not clamped)."""
    H, W = image_size
    h, w = feature_size
    pixel = jnp.asarray(pixel, jnp.float32)
    u = pixel[..., 0] * (w / W) - 0.5
    v = pixel[..., 1] * (h / H) - 0.5
    return jnp.stack([u, v], axis=-1)


def bilinear_sample(features: jnp.ndarray, uv: jnp.ndarray) -> jnp.ndarray:
    """Bilinear lookup with border clamping.

    features: (B, h, w, C). uv: (B, P, 2) continuous (u col, v row) feature indices,
    cell centres at integers. Returns (B, P, C) in the features' dtype.
    """
    B, h, w, C = features.shape
    u = jnp.clip(uv[..., 0], 0.0, w - 1.0)
    v = jnp.clip(uv[..., 1], 0.0, h - 1.0)
    u0f = jnp.floor(u)
    v0f = jnp.floor(v)
    wu = (u - u0f)[..., None]
    wv = (v - v0f)[..., None]
    u0 = u0f.astype(jnp.int32)
    v0 = v0f.astype(jnp.int32)
    u1 = jnp.minimum(u0 + 1, w - 1)
    v1 = jnp.minimum(v0 + 1, h - 1)
    flat = features.reshape(B, h * w, C)

    def gather(vi, ui):
        return jax.vmap(lambda f, i: f[i])(flat, vi * w + ui)  # (B, P, C)

    top = gather(v0, u0) * (1 - wu) + gather(v0, u1) * wu
    bottom = gather(v1, u0) * (1 - wu) + gather(v1, u1) * wu
    return (top * (1 - wv) + bottom * wv).astype(features.dtype)


def sample_at_pixels(features: jnp.ndarray, pixel: jnp.ndarray,
                     image_size: tuple[int, int]) -> jnp.ndarray:
    """Features (B, h, w, C) of an image of `image_size` (H, W), sampled at image pixel
    coordinates (B, P, 2) (x col, y row; pixel k's centre at k + 0.5) -> (B, P, C)."""
    uv = pixel_to_feature_coords(pixel, image_size, features.shape[1:3])
    return bilinear_sample(features, uv)
