"""`EgocentricModel`: time to collision at the current location, per next action.

The paper's current-location network (Sec. 3.3 and 4.4): a small ResNet on a 32 x 32
RGB image predicts, for each next action of the egocentric action space (index 0 = turn
left, 1 = move forward, 2 = turn right; turns of -/+45 degrees in the egocentric data),
the distribution over steps to the next collision.

Architecture (the default `ModelConfig(kind="egocentric")`): ResNet-14 = a 3x3 stride-1
stem conv (no max pool), BasicBlock stages (2, 2, 2) with strides 1, 2, 2 and widths
w, 2w, 4w (32 -> 32 -> 16 -> 8 cells), global average pooling, then two linear heads
(1 + 12 + 1 = 14 weight layers). The final paper says ResNet-18 for both networks:
`stage_sizes=(2, 2, 2, 2)` gives that depth.

With `sensor` "echo" the encoder is `EchoEncoder` over the binaural spectrogram
(`crjax.echo.features`) instead of the ResNet over the image; "fused" concatenates both
encoders' vectors before the heads (a combination the paper did not try).

__call__(images (B, H, W, 3) in [0, 255], echo (B, F, T, 2) or None, train=False) ->
    dict(logits (B, 3, num_classes), regression (B, 3)), one row per action as above;
    regression is in the loss's space (see `crjax.models.losses`).
"""
from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from .config import ModelConfig
from .resnet import HEAD_INIT, Norm, conv, resnet_from_config

ECHO_SHIFT, ECHO_SCALE = 7.0, 4.0
"""The spectrogram's log magnitudes (about -14 to 3) as (x + ECHO_SHIFT) / ECHO_SCALE."""

NUM_ACTIONS = 3
ACTIONS = ("turn_left", "forward", "turn_right")


class EchoEncoder(nn.Module):
    """A small CNN over the binaural spectrogram (B, F, T, 2): four 3 x 3 stride-2
    convolutions of width w, 2w, 4w, 4w, each normalised and rectified, then the mean
    over the map: (B, 4w)."""

    width: int
    norm: str = "group"

    @nn.compact
    def __call__(self, echo: jnp.ndarray, train: bool = False) -> jnp.ndarray:
        x = (echo.astype(jnp.float32) + ECHO_SHIFT) / ECHO_SCALE
        for i, f in enumerate((1, 2, 4, 4)):
            x = conv(self.width * f, 3, 2, name=f"conv{i}")(x)
            x = nn.relu(Norm(self.norm, name=f"norm{i}")(x, train))
        return jnp.mean(x, axis=(1, 2))


class EgocentricModel(nn.Module):
    config: ModelConfig

    @nn.compact
    def __call__(self, images: jnp.ndarray, echo: jnp.ndarray | None = None,
                 train: bool = False) -> dict:
        cfg = self.config
        parts = []
        if cfg.sensor in ("rgb", "fused"):
            feats = resnet_from_config(cfg, name="backbone")(images, train)[-1]
            parts.append(jnp.mean(feats, axis=(1, 2)))  # (B, C)
        if cfg.sensor in ("echo", "fused"):
            if echo is None:
                raise ValueError(f"an egocentric model with sensor {cfg.sensor!r} needs the "
                                 "echo features (crjax.echo.features)")
            parts.append(EchoEncoder(cfg.base_width, cfg.norm, name="echo")(echo, train))
        pooled = jnp.concatenate(parts, axis=-1)
        logits = nn.Dense(NUM_ACTIONS * cfg.num_classes, kernel_init=HEAD_INIT,
                          name="head_classify")(pooled)
        regression = nn.Dense(NUM_ACTIONS, kernel_init=HEAD_INIT, name="head_regress")(pooled)
        return {
            "logits": logits.reshape(pooled.shape[0], NUM_ACTIONS, cfg.num_classes),
            "regression": regression,
        }
