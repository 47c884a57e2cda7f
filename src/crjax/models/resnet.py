"""ResNet encoder with BasicBlocks (torchvision layout) returning every stage's features.

Layout (``stem="imagenet"``, torchvision's resnet18 without its pooling and fc layers):
7x7 stride-2 conv (padding 3) + norm + ReLU, 3x3 stride-2 max pool (padding 1), then
stages of BasicBlocks with strides 1, 2, 2, 2 and widths w, 2w, 4w, 8w (w = base_width).
A BasicBlock is conv3x3(stride) - norm - ReLU - conv3x3 - norm, plus the identity or, when
the shape changes, a 1x1 strided conv + norm; then ReLU. Convolutions have no bias (the
norm layers carry one), so at base_width 64 with stage_sizes (2,2,2,2) the encoder has
exactly torchvision's 11,689,512 - 513,000 (fc) = 11,176,512 parameters, with GroupNorm
or BatchNorm alike (both have a scale and a bias per channel).

``stem="small"`` replaces the stem by one 3x3 stride-1 conv without pooling (for 32 x 32
inputs, CIFAR style).

Images are (B, H, W, 3) with values in [0, 255] (uint8 or any float dtype: the same rule
for both, so augmented float copies of uint8 images need no rescaling); they are
normalised inside as (x / 255 - mean) / std with the ImageNet constants below.
"""
from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax.numpy as jnp

from .conv import Conv

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

# Weight initialisers of every crjax model (`crjax.models.init_params` draws the same
# distributions from one random draw): convolution and transposed-convolution kernels
# He-normal over fan-out (torchvision's ResNet init), dense kernels LeCun-normal over
# fan-in; output heads (modules named head_*) zero; biases 0, norm scales 1.
CONV_INIT = nn.initializers.variance_scaling(2.0, "fan_out", "normal")
DENSE_INIT = nn.initializers.variance_scaling(1.0, "fan_in", "normal")
HEAD_INIT = nn.initializers.zeros


def normalize_images(images) -> jnp.ndarray:
    """(B, H, W, 3) values in [0, 255] (any dtype) -> float32 (x/255 - mean)/std."""
    x = jnp.asarray(images).astype(jnp.float32) / 255.0
    return (x - jnp.asarray(IMAGENET_MEAN, jnp.float32)) / jnp.asarray(IMAGENET_STD,
                                                                      jnp.float32)


def num_groups(channels: int, max_groups: int = 32) -> int:
    """GroupNorm groups for `channels`: the largest divisor <= max_groups that leaves at
    least 2 channels per group (32 groups for 64+ channels, as in Wu & He), else 1."""
    for g in range(min(max_groups, channels // 2), 0, -1):
        if channels % g == 0:
            return g
    return 1


class Norm(nn.Module):
    """GroupNorm ("group") or BatchNorm ("batch", batch statistics when train)."""

    kind: str = "group"

    @nn.compact
    def __call__(self, x, train: bool):
        if self.kind == "batch":
            return nn.BatchNorm(use_running_average=not train, momentum=0.9,
                                epsilon=1e-5)(x)
        return nn.GroupNorm(num_groups=num_groups(x.shape[-1]), epsilon=1e-5)(x)


def conv(features: int, kernel: int, stride: int = 1, name: str | None = None) -> Conv:
    """Bias-free conv with torchvision's symmetric padding kernel // 2 (`conv.Conv`:
    patches + matmul on CPU, XLA's convolution elsewhere)."""
    p = kernel // 2
    return Conv(features, (kernel, kernel), strides=(stride, stride),
                padding=((p, p), (p, p)), use_bias=False, kernel_init=CONV_INIT, name=name)


def max_pool_3x3_s2(x: jnp.ndarray) -> jnp.ndarray:
    """3 x 3 max pool, stride 2, padding 1 (torchvision's stem pool), as a maximum over
    three strided row slices, then three column slices: the values of `nn.max_pool`, and
    a gradient of selects instead of XLA:CPU's select-and-scatter (about 5x faster on
    the stem's 32 x 32 x 16 maps). Ties pass the gradient to both sides, as any jnp
    maximum does; the stem's ties are ReLU zeros, whose gradient is 0 anyway."""
    H, W = x.shape[1], x.shape[2]
    xp = jnp.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)), constant_values=-jnp.inf)
    oh, ow = (H - 1) // 2 + 1, (W - 1) // 2 + 1
    r = [xp[:, i:i + 2 * (oh - 1) + 1:2] for i in range(3)]
    r = jnp.maximum(jnp.maximum(r[0], r[1]), r[2])
    c = [r[:, :, j:j + 2 * (ow - 1) + 1:2] for j in range(3)]
    return jnp.maximum(jnp.maximum(c[0], c[1]), c[2])


class BasicBlock(nn.Module):
    """ResNet BasicBlock: (B, H, W, Cin) -> (B, ceil(H/stride), ceil(W/stride), features)."""

    features: int
    stride: int = 1
    norm: str = "group"

    @nn.compact
    def __call__(self, x, train: bool):
        y = conv(self.features, 3, self.stride, name="conv1")(x)
        y = nn.relu(Norm(self.norm, name="norm1")(y, train))
        y = conv(self.features, 3, 1, name="conv2")(y)
        y = Norm(self.norm, name="norm2")(y, train)
        if self.stride != 1 or x.shape[-1] != self.features:
            x = conv(self.features, 1, self.stride, name="down_conv")(x)
            x = Norm(self.norm, name="down_norm")(x, train)
        return nn.relu(x + y)


class ResNet(nn.Module):
    """ResNet feature pyramid.

    __call__(images (B, H, W, 3) in [0, 255], train) -> list of feature maps, one per
    stage, [C2, C3, C4, C5] for four stages: C_{i+2} is (B, H / s_i, W / s_i,
    base_width * 2**i) float32 with stride s_i = 4 * 2**i pixels for the imagenet stem
    (1 * 2**i for the small stem).
    """

    stage_sizes: Sequence[int] = (2, 2, 2, 2)
    base_width: int = 64
    norm: str = "group"
    stem: str = "imagenet"

    @nn.compact
    def __call__(self, images, train: bool = False):
        x = normalize_images(images)
        if self.stem == "imagenet":
            x = conv(self.base_width, 7, 2, name="stem_conv")(x)
            x = nn.relu(Norm(self.norm, name="stem_norm")(x, train))
            x = max_pool_3x3_s2(x)
        elif self.stem == "small":
            x = conv(self.base_width, 3, 1, name="stem_conv")(x)
            x = nn.relu(Norm(self.norm, name="stem_norm")(x, train))
        else:
            raise ValueError(f"unknown stem {self.stem!r}")
        feats = []
        for i, n in enumerate(self.stage_sizes):
            for j in range(n):
                stride = 2 if (i > 0 and j == 0) else 1
                x = BasicBlock(self.base_width * 2 ** i, stride, self.norm,
                               name=f"stage{i + 1}_block{j + 1}")(x, train)
            feats.append(x)
        return feats


def resnet_from_config(cfg, name: str | None = None) -> ResNet:
    """The encoder a `ModelConfig` describes."""
    return ResNet(stage_sizes=tuple(cfg.stage_sizes), base_width=cfg.base_width,
                  norm=cfg.norm, stem=cfg.stem, name=name)
