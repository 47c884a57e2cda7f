"""Feature Pyramid Network that merges every level into one stride-4 feature map.

Given the encoder's maps [C2, ..., Cn] (finest first):

1. lateral 1x1 convs L_i = conv1x1(C_i) to `dim` channels;
2. top-down pathway: P_n = L_n, P_i = L_i + nearest_upsample(P_{i+1}) (Lin et al. 2017);
3. a 3x3 output conv on every P_i;
4. the single output map (our choice: a **sum**, as in the Panoptic-FPN semantic branch,
   so the width stays `dim` whatever the number of levels) is
   sum_i bilinear_resize(P_i, size of P_2), followed by a ReLU.

Output: (B, h, w, dim) float32 at the finest level's stride (4 image pixels per cell
for the imagenet stem: cell c covers image pixels [4c, 4c + 4), centre 4c + 2). The
bilinear resize uses half-pixel centres, the same convention as the pixel sampling in
`crjax.models.sampling`, so upsampled levels stay aligned with the image.
"""
from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from .conv import Conv
from .resnet import CONV_INIT


def resize(x: jnp.ndarray, hw: tuple[int, int], method: str) -> jnp.ndarray:
    """(B, h, w, C) -> (B, H, W, C) with jax.image.resize ('nearest' or 'bilinear')."""
    if x.shape[1:3] == tuple(hw):
        return x
    return jax.image.resize(x, (x.shape[0], hw[0], hw[1], x.shape[3]), method=method)


class FPN(nn.Module):
    """__call__(feats: list of (B, h_i, w_i, C_i), finest first) -> (B, h_0, w_0, dim)."""

    dim: int = 256

    @nn.compact
    def __call__(self, feats: Sequence[jnp.ndarray]) -> jnp.ndarray:
        lat = [Conv(self.dim, (1, 1), kernel_init=CONV_INIT, name=f"lateral{i}")(f)
               for i, f in enumerate(feats)]
        tops = [lat[-1]]
        for i in range(len(lat) - 2, -1, -1):
            tops.append(lat[i] + resize(tops[-1], lat[i].shape[1:3], "nearest"))
        tops = tops[::-1]  # finest first again
        outs = [Conv(self.dim, (3, 3), padding=((1, 1), (1, 1)), kernel_init=CONV_INIT,
                        name=f"output{i}")(p)
                for i, p in enumerate(tops)]
        hw = outs[0].shape[1:3]
        merged = outs[0]
        for o in outs[1:]:
            merged = merged + resize(o, hw, "bilinear")
        return nn.relu(merged)
