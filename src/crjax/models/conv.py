"""2-D convolution as shifted slices + one matrix product ("patches"), beside XLA's own.

`Conv` is a drop-in for the subset of `flax.linen.Conv` crjax uses (NHWC, explicit
symmetric padding, strides, optional bias): the same parameter names, shapes and
initialisers, so checkpoints do not depend on the implementation.

Why: on XLA's CPU backend the gradients of a convolution are themselves convolutions,
and the weight gradient of a 3 x 3 convolution over a small feature map (the 2 x 2 and
4 x 4 maps of a ResNet's last stages at 64 x 64 input) runs at a tiny fraction of the
machine's speed: 4.4 ms for a 3 x 3 x 128 x 128 kernel over 32 x 2 x 2 outputs (38
MFLOP). As patches, the forward pass is one matrix product of the (B*H'*W',
kh*kw*Cin) slices with the (kh*kw*Cin, F) kernel, and its gradients are two matrix
products plus padded adds of the slices, which XLA's CPU backend runs fast.

`impl="auto"` uses patches on CPU for output maps up to `PATCHES_MAX_SIDE` only: on
larger maps XLA's convolution beats concatenating the slices, and on GPU and TPU the
native convolution (cuDNN) is faster everywhere. The slices are ordered (kh, kw, Cin)
along the last axis, the row order of the kernel (kh, kw, Cin, F) reshaped to
(kh*kw*Cin, F): the result equals `lax.conv_general_dilated` up to the order of the
float sums.
"""
from __future__ import annotations

from typing import Callable

import flax.linen as nn
import jax
import jax.numpy as jnp

IMPLS = ("auto", "patches", "xla")
PATCHES_MAX_SIDE = 4
"""Largest output map side that "auto" computes as patches on CPU. Larger maps use
XLA's convolution: there the concatenation of the slices costs more than it saves
(measured on the CPU-scale remote model's train step: patches for <= 4 x 4 maps (its
last two stages and the FPN's coarse levels) 1.3-1.5x faster than none, for <= 8 x 8
slower than <= 4, for every map 3x slower)."""


def use_patches(impl: str = "auto", side: int = 1) -> bool:
    """Whether a convolution with output maps of `side` x `side` (the larger side) runs
    as patches: always for "patches", never for "xla", and for "auto" on the CPU backend
    when side <= PATCHES_MAX_SIDE."""
    if impl not in IMPLS:
        raise ValueError(f"unknown convolution implementation {impl!r}; choose one of {IMPLS}")
    if impl != "auto":
        return impl == "patches"
    return jax.default_backend() == "cpu" and side <= PATCHES_MAX_SIDE


def patches(x: jnp.ndarray, kernel: tuple[int, int], strides: tuple[int, int],
            padding: tuple[tuple[int, int], tuple[int, int]]) -> jnp.ndarray:
    """(B, H, W, C) -> (B, H', W', kh*kw*C): the input window of every output position,
    ordered (kh, kw, C), for a convolution with these kernel, strides and padding."""
    kh, kw = kernel
    sh, sw = strides
    (pt, pb), (pl, pr) = padding
    x = jnp.pad(x, ((0, 0), (pt, pb), (pl, pr), (0, 0)))
    H, W = x.shape[1], x.shape[2]
    oh, ow = (H - kh) // sh + 1, (W - kw) // sw + 1
    cols = [x[:, i:i + sh * (oh - 1) + 1:sh, j:j + sw * (ow - 1) + 1:sw, :]
            for i in range(kh) for j in range(kw)]
    return cols[0] if len(cols) == 1 else jnp.concatenate(cols, axis=-1)


def conv2d(x: jnp.ndarray, kernel: jnp.ndarray, strides: tuple[int, int],
           padding: tuple[tuple[int, int], tuple[int, int]], impl: str = "auto") -> jnp.ndarray:
    """NHWC convolution of x (B, H, W, Cin) with kernel (kh, kw, Cin, F): as patches
    where `use_patches(impl, output side)` says so, else XLA's convolution."""
    kh, kw, cin, f = kernel.shape
    (pt, pb), (pl, pr) = padding
    side = max((x.shape[1] + pt + pb - kh) // strides[0] + 1,
               (x.shape[2] + pl + pr - kw) // strides[1] + 1)
    if not use_patches(impl, side):
        return jax.lax.conv_general_dilated(x, kernel, strides, padding,
                                            dimension_numbers=("NHWC", "HWIO", "NHWC"))
    p = patches(x, (kh, kw), strides, padding)
    return jnp.dot(p, kernel.reshape(kh * kw * cin, f))


class Conv(nn.Module):
    """`nn.Conv(features, kernel_size, strides, padding, use_bias, kernel_init)` computed
    by `conv2d` (module docstring). padding: ((top, bottom), (left, right))."""

    features: int
    kernel_size: tuple[int, int]
    strides: tuple[int, int] = (1, 1)
    padding: tuple[tuple[int, int], tuple[int, int]] = ((0, 0), (0, 0))
    use_bias: bool = True
    kernel_init: Callable = nn.initializers.lecun_normal()
    bias_init: Callable = nn.initializers.zeros
    impl: str = "auto"

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        kh, kw = self.kernel_size
        kernel = self.param("kernel", self.kernel_init, (kh, kw, x.shape[-1], self.features),
                            jnp.float32)
        y = conv2d(x, kernel, tuple(self.strides), tuple(map(tuple, self.padding)), self.impl)
        if self.use_bias:
            y = y + self.param("bias", self.bias_init, (self.features,), jnp.float32)
        return y
