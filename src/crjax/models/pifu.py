"""`RemoteModel`: ResNet + FPN encoder and a PIFu-style pixel-aligned point decoder.

The paper's remote-location network (Sec. 3.3 and the final version): a CNN predicts a
feature map; for a floor point seen at image pixel p, an implicit function of the
feature phi(p) sampled at that pixel, the heading alpha and the point's projected depth
(both in the egocentric camera frame) predicts the steps to the next collision.

Per point, the decoder input is z = [phi(p) (fpn_dim), heading code (2 * harmonics),
depth code (2)]:

- heading code: sin(k alpha), cos(k alpha) for k = 1..angle_harmonics; all zeros when
  use_angle=False (so the output does not depend on the heading, and the parameter
  shapes are the same with and without angles);
- depth code: depth / 4 and log(max(depth, 0.1)) with depth in metres (the depth along
  the camera's optical axis of the floor point); zeros when use_depth=False.

The MLP follows PIFu's surface classifier: hidden layer i sees concat(h_{i-1}, z) (z is
re-injected at every layer), ReLU activations, no normalisation (so each point is decoded
independently of the others). Three linear heads always exist, so any loss can be
trained with the same architecture:

- ``logits`` (B, P, num_classes): class t = t steps to the next collision (t < K - 1),
  class K - 1 = "K - 1 or more" (K = 11 in the paper);
- ``regression`` (B, P): step count in the loss's space (log(1 + steps) for
  `losses.regression_l1`, steps for `losses.regression_l2`);
- ``free_logit`` (B, P): sigmoid logit that the point is occupied / a collision
  (target 1 = collided, see `losses.free_space_bce`).

Use with flax's ``apply``::

    model = RemoteModel(cfg)
    feats = model.apply(variables, images, False, method=RemoteModel.encode)
    out = model.apply(variables, feats, pixel, heading, depth, images.shape[1:3],
                      method=RemoteModel.decode)
    out = model.apply(variables, images, pixel, heading, depth)   # both at once
"""
from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax.numpy as jnp

from .config import ModelConfig
from .fpn import FPN
from .resnet import DENSE_INIT, HEAD_INIT, resnet_from_config
from .sampling import sample_at_pixels

MIN_LOG_DEPTH_M = 0.1


def encode_heading(heading: jnp.ndarray, harmonics: int, use: bool = True) -> jnp.ndarray:
    """(..., ) heading in radians -> (..., 2 * harmonics): [sin(k a)..., cos(k a)...]."""
    heading = jnp.asarray(heading, jnp.float32)
    k = jnp.arange(1, harmonics + 1, dtype=jnp.float32)
    ka = heading[..., None] * k
    code = jnp.concatenate([jnp.sin(ka), jnp.cos(ka)], axis=-1)
    return code if use else jnp.zeros_like(code)


def encode_depth(depth: jnp.ndarray, use: bool = True) -> jnp.ndarray:
    """(..., ) projected depth in metres -> (..., 2): [depth / 4, log(max(depth, 0.1))]."""
    depth = jnp.asarray(depth, jnp.float32)
    code = jnp.stack([depth / 4.0, jnp.log(jnp.maximum(depth, MIN_LOG_DEPTH_M))], axis=-1)
    return code if use else jnp.zeros_like(code)


class PointDecoder(nn.Module):
    """z (B, P, D) -> dict(logits (B, P, K), regression (B, P), free_logit (B, P))."""

    widths: Sequence[int] = (512, 256, 128)
    num_classes: int = 11

    @nn.compact
    def __call__(self, z: jnp.ndarray) -> dict:
        h = z
        for i, width in enumerate(self.widths):
            inp = z if i == 0 else jnp.concatenate([h, z], axis=-1)
            h = nn.relu(nn.Dense(width, kernel_init=DENSE_INIT, name=f"hidden{i}")(inp))

        def head(n, name):
            return nn.Dense(n, kernel_init=HEAD_INIT, name=name)(h)

        return {
            "logits": head(self.num_classes, "head_classify"),
            "regression": head(1, "head_regress")[..., 0],
            "free_logit": head(1, "head_free")[..., 0],
        }


class RemoteModel(nn.Module):
    """Remote time-to-collision network (see the module docstring).

    encode(images (B, H, W, 3) in [0, 255], train) -> features (B, H / 4, W / 4, fpn_dim)
        (stride 4 with the imagenet stem; 1 with the small stem).
    decode(features, pixel (B, P, 2) float (x col, y row) in image pixels with pixel k's
        centre at k + 0.5, heading (B, P) rad, depth (B, P) m, image_size (H, W)) ->
        dict(logits (B, P, num_classes), regression (B, P), free_logit (B, P)).
    __call__(images, pixel, heading, depth, train=False) = decode(encode(images, train),
        ..., images.shape[1:3]).
    """

    config: ModelConfig

    def setup(self):
        cfg = self.config
        self.backbone = resnet_from_config(cfg)
        self.fpn = FPN(cfg.fpn_dim)
        self.decoder = PointDecoder(tuple(cfg.mlp), cfg.num_classes)

    def encode(self, images: jnp.ndarray, train: bool = False) -> jnp.ndarray:
        return self.fpn(self.backbone(images, train))

    def decode(self, features: jnp.ndarray, pixel: jnp.ndarray, heading: jnp.ndarray,
               depth: jnp.ndarray, image_size: tuple[int, int]) -> dict:
        cfg = self.config
        phi = sample_at_pixels(features, pixel, tuple(image_size))
        z = jnp.concatenate([
            phi.astype(jnp.float32),
            encode_heading(heading, cfg.angle_harmonics, cfg.use_angle),
            encode_depth(depth, cfg.use_depth),
        ], axis=-1)
        return self.decoder(z)

    def __call__(self, images, pixel, heading, depth, train: bool = False) -> dict:
        feats = self.encode(images, train)
        return self.decode(feats, pixel, heading, depth, images.shape[1:3])


def decode_at_headings(variables: dict, config: ModelConfig, features: jnp.ndarray,
                       pixel: jnp.ndarray, headings: jnp.ndarray, depth: jnp.ndarray,
                       image_size: tuple[int, int]) -> dict:
    """`RemoteModel.decode` of every point (B, P) at every heading of `headings` (A,):
    outputs (B, P * A, ...) with the heading fastest, the layout of decoding the points
    repeated A times against the headings tiled P times, computed with fewer multiply-adds.

    Each hidden layer's input concat(h, z) splits into h, the point's terms [phi, depth
    code] and the heading code; a Dense layer is linear in it, so the point terms' product
    (and the bias) is computed once per point and the heading code's once per heading,
    and only h's product once per (point, heading). For the CPU-scale MLP (512, 256, 128)
    on 256-D features that is 131k + 33k instead of 398k multiply-adds per query.
    variables: the model's, as for `apply`. Equal to `decode` up to float rounding."""
    p = variables["params"]["decoder"]
    phi = sample_at_pixels(features, pixel, tuple(image_size)).astype(jnp.float32)
    point = jnp.concatenate([phi, encode_depth(depth, config.use_depth)], -1)     # (B, P, F+2)
    head = encode_heading(headings, config.angle_harmonics, config.use_angle)     # (A, 2h)
    F, nh = phi.shape[-1], head.shape[-1]
    h = None
    for i in range(len(config.mlp)):
        k, b = p[f"hidden{i}"]["kernel"], p[f"hidden{i}"]["bias"]
        w = 0 if h is None else h.shape[-1]              # rows: [h (w), phi (F), head, depth]
        k_point = jnp.concatenate([k[w:w + F], k[w + F + nh:]], 0)
        pre = (point @ k_point + b)[:, :, None] + (head @ k[w + F:w + F + nh])[None, None]
        if h is not None:
            pre = pre + h @ k[:w]
        h = nn.relu(pre)                                  # (B, P, A, width)
    B, P, A = h.shape[:3]
    h = h.reshape(B, P * A, h.shape[-1])

    def lin(name):
        return h @ p[name]["kernel"] + p[name]["bias"]

    return {"logits": lin("head_classify"), "regression": lin("head_regress")[..., 0],
            "free_logit": lin("head_free")[..., 0]}
