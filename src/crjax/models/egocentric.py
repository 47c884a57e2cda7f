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

__call__(images (B, H, W, 3) in [0, 255], train=False) ->
    dict(logits (B, 3, num_classes), regression (B, 3)), one row per action as above;
    regression is in the loss's space (see `crjax.models.losses`).
"""
from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from .config import ModelConfig
from .resnet import HEAD_INIT, resnet_from_config

NUM_ACTIONS = 3
ACTIONS = ("turn_left", "forward", "turn_right")


class EgocentricModel(nn.Module):
    config: ModelConfig

    @nn.compact
    def __call__(self, images: jnp.ndarray, train: bool = False) -> dict:
        cfg = self.config
        feats = resnet_from_config(cfg, name="backbone")(images, train)[-1]
        pooled = jnp.mean(feats, axis=(1, 2))  # (B, C)
        logits = nn.Dense(NUM_ACTIONS * cfg.num_classes, kernel_init=HEAD_INIT,
                          name="head_classify")(pooled)
        regression = nn.Dense(NUM_ACTIONS, kernel_init=HEAD_INIT, name="head_regress")(pooled)
        return {
            "logits": logits.reshape(pooled.shape[0], NUM_ACTIONS, cfg.num_classes),
            "regression": regression,
        }
