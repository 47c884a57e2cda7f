"""Decoding model outputs into distance functions and floorplans (the paper's Sec. 3.2).

Classification. A remote classification model gives, per floor point x and heading
alpha, P(i | x, alpha) over K = cap + 1 classes: i = 0 .. K-2 forward steps to the next
collision, and class K-1 meaning "K-1 or more" (the paper's k = 10: K = 11). The
distance function is DF(x) = step * t*(x) with
    t*(x) = min { t : max_alpha sum_{i <= t} P(i | x, alpha) >= eps }
(the published version's rule: the first step at which the collision probability,
cumulated over steps and maximised over headings, reaches eps; eps is chosen on the
validation set, `choose_epsilon`). Because class K-1 absorbs every longer time, the
cumulative sum reaches 1 at t = K-1, so t* <= K-1 and the decoded DF saturates at
(K-1) * step = 2.5 m (any t* that is never reached numerically, e.g. eps = 1 with
rounding, is also K-1). `cumulative=False` gives the draft's literal rule
min { t : max_alpha P(t | x, alpha) >= eps } (K-1 when never reached).

Regression. A regressed step count per heading decodes to step * min_alpha steps
(angle-conditioned models), or step * steps (no angle, A = 1).

Floorplans are super-level sets of a distance function (`floorplan_from_df`: free where
DF > threshold); binary models get a DF back from their floorplan by a distance transform
(`df_from_floorplan`).

All functions are pure and jit-compatible (static Python arguments as noted).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..scene.core import lattice_edt
from .metrics import df_sums, floorplan_counts, frame_iou

STEP = 0.25
"""The forward step length (m): one class of the step count."""


def headings(n: int = 32) -> jax.Array:
    """(n,) float32 headings (rad, camera frame, counter-clockwise positive) evenly
    covering the circle: -pi + 2 pi (k + 1) / n for k = 0 .. n-1, i.e. in (-pi, pi],
    ending at pi; 0 (straight ahead) is included when n is even."""
    n = int(n)
    if n < 1:
        raise ValueError(f"number of headings must be >= 1 (got {n})")
    return jnp.asarray(-np.pi + 2.0 * np.pi * (np.arange(n) + 1.0) / n, jnp.float32)


def first_step(probs: jax.Array, eps, cumulative: bool = True) -> jax.Array:
    """t* (int32, (...,)) of the classification decoding (module docstring).

    probs: (..., A, K) per-heading class probabilities (each (K,) row sums to 1; A = 1
    for a model without angle). eps: scalar or array broadcastable to (...,).
    cumulative: static; the published cumulative rule (default) or the draft's
    point-probability rule."""
    probs = jnp.asarray(probs, jnp.float32)
    K = probs.shape[-1]
    c = jnp.cumsum(probs, axis=-1) if cumulative else probs
    m = jnp.max(c, axis=-2)                                      # (..., K)
    hit = m >= jnp.asarray(eps, jnp.float32)[..., None]
    t = jnp.argmax(hit, axis=-1)                                  # first True (0 if none)
    return jnp.where(jnp.any(hit, axis=-1), t, K - 1).astype(jnp.int32)


def df_from_distribution(probs: jax.Array, eps, step: float = STEP,
                         cumulative: bool = True) -> jax.Array:
    """Distance function (m, (...,) float32) = step * `first_step(probs, eps)`.

    probs: (..., A, K) per-heading probabilities, classes 0 .. K-2 steps and K-1 = "K-1
    or more" (so the result saturates at (K-1) * step, 2.5 m for K = 11)."""
    return first_step(probs, eps, cumulative).astype(jnp.float32) * jnp.float32(step)


def df_from_regression(steps: jax.Array, step: float = STEP) -> jax.Array:
    """Distance function (m, (...,) float32) from regressed step counts (..., A): step *
    min over the A headings, floored at 0 (A = 1: no angle, step * steps). Steps are
    counts, e.g. `crjax.models.losses.decode_regression` of a regression_l1 output."""
    s = jnp.min(jnp.asarray(steps, jnp.float32), axis=-1)
    return jnp.maximum(s, 0.0) * jnp.float32(step)


def floorplan_from_df(df: jax.Array, threshold) -> jax.Array:
    """Floorplan (bool, df's shape): free where df > threshold (m)."""
    return jnp.asarray(df, jnp.float32) > jnp.asarray(threshold, jnp.float32)


def df_from_floorplan(free: jax.Array, cell: float, max_dist: float | None = None,
                      outside_free: bool = True) -> jax.Array:
    """Distance function (m) of a floorplan by an exact Euclidean distance transform.

    free: (..., n, m) bool (True = free) on a square grid of `cell` m (static), e.g. a
    thresholded model output on `eval_grid` (cell = `grid.grid_cell()`). Returns
    (..., n, m) float32: for each free cell the distance between its centre and the
    centre of the nearest non-free cell (scipy.ndimage.distance_transform_edt semantics
    times `cell`), 0 where not free, clipped at `max_dist` (static; default the grid's
    diagonal, larger than any in-grid distance: what a free cell gets when no non-free
    cell exists).
    Boundary convention: cells outside the grid are unknown, not obstacles
    (outside_free=True, the default): distances count only non-free cells inside the
    square, as in the paper's evaluation on the square. outside_free=False instead puts a
    ring of non-free cells around the grid (a free edge cell is then `cell` from it).
    Centre-to-centre distances are about cell / 2 larger than the continuous distance to
    the free-space boundary, which lies between cell centres.
    """
    free = jnp.asarray(free, bool)
    n, m = free.shape[-2:]
    if max_dist is None:
        max_dist = math.hypot(n + 1, m + 1) * float(cell)
    obstacle = ~free
    if not outside_free:
        pad = [(0, 0)] * (free.ndim - 2) + [(1, 1), (1, 1)]
        obstacle = jnp.pad(obstacle, pad, constant_values=True)
    lead = obstacle.shape[:-2]
    flat = obstacle.reshape((-1,) + obstacle.shape[-2:])
    d = jax.vmap(lambda o: lattice_edt(o, float(cell), float(max_dist)))(flat)
    d = d.reshape(lead + d.shape[-2:])
    if not outside_free:
        d = d[..., 1:-1, 1:-1]
    return jnp.where(free, d, 0.0)


# ------------------------------------------------------------------ validation choices
def choose_epsilon(probs: jax.Array, gt_distance: jax.Array, mask: jax.Array,
                   candidates, step: float = STEP, cumulative: bool = True):
    """The eps (of `candidates`) that minimises the DF MAE on validation data.

    probs: (..., A, K); gt_distance (...,) m; mask (...,) bool; candidates: (C,) eps
    values. Returns (best_eps () float32, mae (C,) float32 per candidate); ties go to the
    first candidate. Vectorised over candidates by `lax.map` (memory of one decoding)."""
    probs = jnp.asarray(probs, jnp.float32)
    cand = jnp.asarray(candidates, jnp.float32).reshape(-1)
    c = jnp.cumsum(probs, axis=-1) if cumulative else probs
    m = jnp.max(c, axis=-2)                                      # (..., K), shared
    K = probs.shape[-1]

    def mae(eps):
        hit = m >= eps
        t = jnp.where(jnp.any(hit, -1), jnp.argmax(hit, -1), K - 1)
        s = df_sums(t.astype(jnp.float32) * jnp.float32(step), gt_distance, mask)
        return s["abs_err"] / jnp.maximum(s["count"], 1).astype(jnp.float32)

    maes = jax.lax.map(mae, cand)
    return cand[jnp.argmin(maes)], maes


def choose_threshold(df: jax.Array, gt_free: jax.Array, mask: jax.Array, candidates,
                     per_frame: bool = True):
    """The floorplan threshold (of `candidates`, m) that maximises the floorplan IoU on
    validation data (free = df > threshold).

    df: (..., n, n) m; gt_free (..., n, n) bool; mask (..., n, n) bool; candidates (C,).
    per_frame (static): criterion = mean per-frame IoU over the last two axes (the
    headline "average Floorplan IoU", frames with an empty union left out); False:
    the IoU pooled over all points. Returns (best () float32, iou (C,) float32); ties go
    to the first candidate."""
    df = jnp.asarray(df, jnp.float32)
    cand = jnp.asarray(candidates, jnp.float32).reshape(-1)

    def score(thr):
        pred = df > thr
        if per_frame:
            iou = frame_iou(pred, gt_free, mask)["iou"]
            ok = ~jnp.isnan(iou)
            return jnp.sum(jnp.where(ok, iou, 0.0)) / jnp.maximum(jnp.sum(ok), 1)
        c = floorplan_counts(pred, gt_free, mask)
        return c["tp"] / jnp.maximum(c["tp"] + c["fp"] + c["fn"], 1).astype(jnp.float32)

    ious = jax.lax.map(score, cand)
    return cand[jnp.argmax(ious)], ious
