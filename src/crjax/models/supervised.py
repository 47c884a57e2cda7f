"""`SupervisedModel`: the strongly supervised encoder-decoder floorplan baseline.

The paper's upper-bound baseline (Sec. 4.2): the same ResNet encoder as the remote model
encodes the image into one vector (2048-D in the paper), which is decoded into a dense
floorplan of the 4 m x 4 m square in front of the agent, trained with a binary
cross-entropy against dense ground truth (`crjax.models.losses.floorplan_bce`).

Architecture: ResNet (C5) -> global average pool -> Dense(embed_dim) + ReLU ->
Dense(4 * 4 * decoder_channels) + ReLU, reshaped to a 4 x 4 seed -> n = log2(out_size /
4) upsampling stages, each a 4x4 stride-2 transposed conv + GroupNorm + ReLU (channels
decoder_channels / 2**i, at least 8) -> 3x3 conv head to one logit per cell (zero-
initialised like every output head, so a fresh model predicts logit 0 everywhere).

__call__(images (B, H, W, 3) in [0, 255], train=False) ->
    dict(floorplan_logits (B, out_size, out_size)): a sigmoid logit per cell of the
    evaluation grid, in the grid layout of the targets it is trained on (the model has no
    geometry of its own); by the project's convention target 1 = occupied / not free,
    matching the remote model's free_logit.
"""
from __future__ import annotations

import math

import flax.linen as nn
import jax.numpy as jnp

from .config import ModelConfig
from .resnet import CONV_INIT, DENSE_INIT, HEAD_INIT, Norm, resnet_from_config

SEED_SIZE = 4


class SupervisedModel(nn.Module):
    config: ModelConfig

    @nn.compact
    def __call__(self, images: jnp.ndarray, train: bool = False) -> dict:
        cfg = self.config
        feats = resnet_from_config(cfg, name="backbone")(images, train)[-1]
        b = feats.shape[0]
        pooled = jnp.mean(feats, axis=(1, 2))
        vec = nn.relu(nn.Dense(cfg.embed_dim, kernel_init=DENSE_INIT, name="embed")(pooled))
        c0 = cfg.decoder_channels
        x = nn.Dense(SEED_SIZE * SEED_SIZE * c0, kernel_init=DENSE_INIT, name="seed")(vec)
        x = nn.relu(x)
        x = x.reshape(b, SEED_SIZE, SEED_SIZE, c0)
        n_up = int(round(math.log2(cfg.out_size // SEED_SIZE)))
        for i in range(n_up):
            ch = max(c0 // 2 ** i, 8)
            x = nn.ConvTranspose(ch, (4, 4), strides=(2, 2), padding="SAME",
                                 kernel_init=CONV_INIT, name=f"up{i}")(x)
            x = nn.relu(Norm(cfg.norm, name=f"up{i}_norm")(x, train))
        logits = nn.Conv(1, (3, 3), padding=((1, 1), (1, 1)), kernel_init=HEAD_INIT,
                         name="head_floorplan")(x)[..., 0]
        return {"floorplan_logits": logits}
