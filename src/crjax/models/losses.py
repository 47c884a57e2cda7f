"""Training losses for the heads of `crjax.models` (all masked means).

Every loss takes per-element predictions, labels and a mask of the same leading shape,
returns ``(loss, count)``: the mean of the per-element loss over elements where the mask
is true (float32 scalar) and the number of such elements (float32 scalar). With an
all-false mask the loss is 0 and its gradient is 0 (no NaN): the sum is divided by
max(count, 1) (or by `denom` where given: the count of the whole batch when this part
of it is one device's, so the devices' losses add up to the batch's mean). The mask may
also be a float weight in [0, 1] (count = its sum). Labels
under a false mask may hold anything (e.g. -1 for "no label"): they are sanitised before
use, so they never produce NaN/inf.

- `classification_nll(logits (..., K), label int (...), mask)`: softmax cross-entropy,
  -log softmax(logits)[label] (Eq. 2); labels in [0, K - 1], K - 1 = "K - 1 or more"
  (larger labels are clipped to K - 1).
- `regression_l1(pred, label, mask)`: the paper's "Regression-L1": smoothed L1 (Huber
  with delta 1: 0.5 r**2 for |r| <= 1, |r| - 0.5 otherwise) on r = pred -
  log(1 + steps); the prediction lives in log(1 + steps) space and `decode_regression`
  maps it back to steps.
- `regression_l2(pred, label, mask)`: mean squared error on steps (prediction in steps).
- `free_space_bce(logit, collided, mask)`: sigmoid binary cross-entropy, target 1 =
  collided / occupied, 0 = free (sigmoid(logit) = P(occupied)).
- `floorplan_bce(logits, target, mask)`: the same sigmoid BCE per floorplan cell
  (target 1 = occupied by the project's convention).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def _where_mask(mask, label, fill) -> jnp.ndarray:
    """`label` with entries under a false mask replaced by `fill` (any garbage there,
    e.g. -1, inf or NaN, then cannot leak NaN into the loss or its gradient)."""
    label = jnp.asarray(label)
    m = jnp.broadcast_to(jnp.asarray(mask), label.shape)
    return jnp.where(m > 0, label, jnp.asarray(fill, label.dtype))


def _masked_mean(per_elem: jnp.ndarray, mask, denom=None) -> tuple[jnp.ndarray, jnp.ndarray]:
    m = jnp.broadcast_to(jnp.asarray(mask, jnp.float32), per_elem.shape)
    count = jnp.sum(m)
    total = jnp.sum(jnp.where(m > 0, per_elem, 0.0) * m)
    return total / (jnp.maximum(count, 1.0) if denom is None else denom), count


def classification_nll(logits, label, mask, denom=None) -> tuple[jnp.ndarray, jnp.ndarray]:
    """logits (..., K) float, label (...) int steps (clipped to [0, K-1]), mask (...)."""
    logits = jnp.asarray(logits, jnp.float32)
    k = logits.shape[-1]
    lab = jnp.clip(_where_mask(mask, jnp.asarray(label).astype(jnp.int32), 0), 0, k - 1)
    logp = jax.nn.log_softmax(logits, axis=-1)
    nll = -jnp.take_along_axis(logp, lab[..., None], axis=-1)[..., 0]
    return _masked_mean(nll, mask, denom)


def huber(r: jnp.ndarray, delta: float = 1.0) -> jnp.ndarray:
    """Smoothed L1: 0.5 r**2 / delta for |r| <= delta, |r| - 0.5 delta otherwise
    (delta = 1 is PyTorch's SmoothL1Loss)."""
    a = jnp.abs(r)
    return jnp.where(a <= delta, 0.5 * r * r / delta, a - 0.5 * delta)


def regression_l1(pred, label, mask, denom=None) -> tuple[jnp.ndarray, jnp.ndarray]:
    """pred (...) in log(1 + steps) space, label (...) steps >= 0, mask (...)."""
    lab = jnp.maximum(_where_mask(mask, jnp.asarray(label, jnp.float32), 0.0), 0.0)
    r = jnp.asarray(pred, jnp.float32) - jnp.log1p(lab)
    return _masked_mean(huber(r, 1.0), mask, denom)


def decode_regression(pred) -> jnp.ndarray:
    """A `regression_l1` prediction (log(1 + steps)) -> steps = exp(pred) - 1, >= 0."""
    return jnp.maximum(jnp.expm1(jnp.asarray(pred, jnp.float32)), 0.0)


def regression_l2(pred, label, mask, denom=None) -> tuple[jnp.ndarray, jnp.ndarray]:
    """pred (...) in steps, label (...) steps, mask (...): mean (pred - label)**2."""
    lab = _where_mask(mask, jnp.asarray(label, jnp.float32), 0.0)
    r = jnp.asarray(pred, jnp.float32) - lab
    return _masked_mean(r * r, mask, denom)


def sigmoid_bce(logit, target) -> jnp.ndarray:
    """Per-element stable sigmoid BCE: max(x, 0) - x t + log(1 + exp(-|x|))."""
    x = jnp.asarray(logit, jnp.float32)
    t = jnp.clip(jnp.asarray(target, jnp.float32), 0.0, 1.0)
    return jnp.maximum(x, 0.0) - x * t + jnp.log1p(jnp.exp(-jnp.abs(x)))


def free_space_bce(logit, collided, mask, denom=None) -> tuple[jnp.ndarray, jnp.ndarray]:
    """logit (...) = log-odds of occupied/collided, collided (...) bool or 0/1, mask."""
    t = _where_mask(mask, jnp.asarray(collided, jnp.float32), 0.0)
    return _masked_mean(sigmoid_bce(logit, t), mask, denom)


def floorplan_bce(logits, target, mask, denom=None) -> tuple[jnp.ndarray, jnp.ndarray]:
    """logits (B, S, S), target (B, S, S) in {0, 1} (1 = occupied), mask (B, S, S)."""
    t = _where_mask(mask, jnp.asarray(target, jnp.float32), 0.0)
    return _masked_mean(sigmoid_bce(logits, t), mask, denom)


def depth_l1(log_depth, depth, mask, denom=None) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Mean |log(predicted depth) - log(depth)| over masked pixels (scale-relative L1,
    the usual monocular-depth loss). log_depth (B, H, W); depth (B, H, W) m > 0."""
    err = jnp.abs(log_depth - jnp.log(jnp.maximum(jnp.asarray(depth, jnp.float32), 1e-3)))
    return _masked_mean(err, mask, denom)
