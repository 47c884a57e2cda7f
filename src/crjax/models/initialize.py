"""Variables of a crjax model from one random draw (fast to compile).

``model.init`` draws every parameter with its own Threefry call; XLA compiles each of
those separately (about half a second per leaf on a small CPU, tens of seconds for a
ResNet), although the forward pass it runs is thrown away. `variables_like` instead
takes the variable shapes from ``jax.eval_shape(model.init, ...)`` (no compilation) and
fills them from a single standard-normal draw, with the distributions the modules'
initialisers use (`crjax.models.resnet.CONV_INIT`, `DENSE_INIT`):

- ``kernel`` of rank >= 3 (convolution (kh, kw, in, out), transposed convolution):
  N(0, 2 / fan_out), fan_out = kh * kw * out (He normal, torchvision's ResNet init);
- ``kernel`` of rank 2 (dense (in, out)): N(0, 1 / in) (LeCun normal);
- ``kernel`` of an output head (a module whose name starts with ``head``): 0, so a
  fresh model predicts logits 0 (a uniform class distribution, NLL log K), regression 0
  and occupancy probability 1/2;
- ``bias`` and BatchNorm ``mean``: 0; norm ``scale`` and BatchNorm ``var``: 1.

Any other variable raises ValueError, so a new layer type cannot be initialised
silently wrong. Values are deterministic for a given key (Threefry, the default).
"""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp


def _rule(path: tuple[str, ...], shape: tuple[int, ...]) -> tuple[str, float]:
    name = path[-1]
    if path[0] == "batch_stats":
        if name == "mean":
            return "const", 0.0
        if name == "var":
            return "const", 1.0
    elif path[0] == "params":
        if name == "bias":
            return "const", 0.0
        if name == "scale":
            return "const", 1.0
        if name == "kernel" and any(p.startswith("head") for p in path[1:-1]):
            return "const", 0.0
        if name == "kernel" and len(shape) >= 3:
            fan_out = math.prod(shape[:-2]) * shape[-1]
            return "normal", math.sqrt(2.0 / fan_out)
        if name == "kernel" and len(shape) == 2:
            return "normal", math.sqrt(1.0 / shape[0])
    raise ValueError(f"no initialisation rule for variable {'/'.join(path)} {shape}")


def variables_like(shapes, key) -> dict:
    """Shapes (a pytree of ShapeDtypeStruct from eval_shape of model.init) -> values."""
    flat = jax.tree_util.tree_flatten_with_path(shapes)[0]
    rules = []
    total = 0
    for kpath, leaf in flat:
        path = tuple(getattr(k, "key", str(k)) for k in kpath)
        kind, value = _rule(path, tuple(leaf.shape))
        rules.append((path, tuple(leaf.shape), jnp.dtype(leaf.dtype).name, kind, value,
                      total))
        if kind == "normal":
            total += math.prod(leaf.shape)
    return _builder(tuple(rules), total)(key)


@functools.lru_cache(maxsize=32)
def _builder(rules: tuple, total: int):
    """One small jitted XLA program per variable layout (one Threefry draw, then
    slices), cached so repeated inits of the same model compile once; traceable, e.g.
    under jax.eval_shape."""

    def build(key):
        draw = jax.random.normal(key, (max(total, 1),), jnp.float32)
        out: dict = {}
        for path, shape, dtype, kind, value, start in rules:
            if kind == "normal":
                arr = draw[start:start + math.prod(shape)].reshape(shape) * value
            else:
                arr = jnp.full(shape, value, jnp.float32)
            node = out
            for p in path[:-1]:
                node = node.setdefault(p, {})
            node[path[-1]] = arr.astype(dtype)
        return out

    return jax.jit(build)
