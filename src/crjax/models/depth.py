"""`DepthModel`: the monocular depth network of Table 1's "Predicted depthmap" baseline.

The paper's baseline predicts the depth of the image with a network on the same
backbone as every other method and projects it onto the floor like the simulated
depthmap. Here: the remote model's ResNet + FPN encoder (stride-4 features), a 3 x 3
conv + ReLU, a zero-initialised 1 x 1 head giving log depth (m) per feature cell
(offset by log(DEPTH_PRIOR_M), so a fresh model predicts that depth everywhere), resized
bilinearly to the image (half-pixel centres, as the FPN's own resizes).

__call__(images (B, H, W, 3) in [0, 255], train=False) -> dict(log_depth (B, H, W)):
natural log of the predicted z-depth in metres (the renderer's `RenderOutput.depth`
convention), trained with `losses.depth_l1`.
"""
from __future__ import annotations

import math

import flax.linen as nn
import jax.numpy as jnp

from .config import ModelConfig
from .conv import Conv
from .fpn import FPN, resize
from .resnet import CONV_INIT, HEAD_INIT, resnet_from_config

DEPTH_PRIOR_M = 3.0


class DepthModel(nn.Module):
    config: ModelConfig

    @nn.compact
    def __call__(self, images: jnp.ndarray, train: bool = False) -> dict:
        cfg = self.config
        feats = FPN(cfg.fpn_dim, name="fpn")(resnet_from_config(cfg, name="backbone")(
            images, train))
        x = nn.relu(Conv(cfg.fpn_dim, (3, 3), padding=((1, 1), (1, 1)), kernel_init=CONV_INIT,
                         name="refine")(feats))
        x = Conv(1, (1, 1), kernel_init=HEAD_INIT, name="head_depth")(x)
        x = resize(x, images.shape[1:3], "bilinear")[..., 0]
        return {"log_depth": x + math.log(DEPTH_PRIOR_M)}
