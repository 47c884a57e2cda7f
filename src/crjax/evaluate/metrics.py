"""Distance-function and floorplan metrics (the paper's Sec. 4.2 "Metrics").

Distance functions (m), over the N evaluated points y_i (ground truth), yhat_i (pred):
  mae = 1/N sum |y - yhat|, rmse = sqrt(1/N sum (y - yhat)^2),
  within = 1/N sum 1(|y - yhat| < t) (the paper's "% <= t", t = 0.25 m, strict <),
  overestimate = 1/N sum 1(yhat > y) (the final version reports it for egocentric models).
Test-set values are computed from totals over all points of all frames (pooled, as the
paper's 1/N sum_i formulas), never as averages of per-frame averages.

Floorplans (the free class is the positive class):
  iou = TP / (TP + FP + FN) (the standard intersection-over-union of the free sets);
  precision = TP / (TP + FP): the paper's text writes "intersection-over-union (i.e.,
  TP/(FP+TP))", which is precision; both are reported; recall = TP / (TP + FN).
The paper reports the "average Floorplan IoU": the headline `iou` of an `Accumulator` is
the mean over frames of the per-frame IoU (frames whose union TP + FP + FN is empty,
i.e. no free point predicted or true, have no IoU and are left out);
`pooled_iou` (from the summed TP / FP / FN) is reported beside it. For one call of
`floorplan_iou` on arbitrary points the IoU is pooled over those points.

Everything except `Accumulator` (a host-side float64 / int64 running total) is pure and
jit-compatible. Masks are broadcast to the prediction's shape; None = all points.
Empty selections give NaN.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

DEFAULT_WITHIN = 0.25
"""The paper's t: the 0.25 m step length."""


def _mask(mask, shape):
    if mask is None:
        return jnp.ones(shape, bool)
    return jnp.broadcast_to(jnp.asarray(mask, bool), shape)


def _ratio(num, den):
    den = jnp.asarray(den, jnp.float32)
    return jnp.where(den > 0, jnp.asarray(num, jnp.float32) / jnp.maximum(den, 1.0), jnp.nan)


# ------------------------------------------------------------------ distance functions
def df_sums(pred, gt, mask=None, t: float = DEFAULT_WITHIN) -> dict:
    """Sums behind `df_metrics`: pred, gt (...) m (pred broadcast to gt's shape, e.g. a
    scalar `chance_baseline`), mask (...) bool. Returns dict of scalars: count (int32
    number of points), abs_err, sq_err (float32 sums of |err| and err^2 in m, m^2),
    within, over (int32 counts of |err| < t and pred > gt). Masked-out entries may hold
    any value (NaN and inf included)."""
    gt = jnp.asarray(gt, jnp.float32)
    pred = jnp.broadcast_to(jnp.asarray(pred, jnp.float32), gt.shape)
    m = _mask(mask, gt.shape)
    err = jnp.where(m, pred - gt, 0.0)
    return dict(count=jnp.sum(m, dtype=jnp.int32),
                abs_err=jnp.sum(jnp.abs(err)),
                sq_err=jnp.sum(err * err),
                within=jnp.sum(m & (jnp.abs(err) < t), dtype=jnp.int32),
                over=jnp.sum(m & (pred > gt), dtype=jnp.int32))


def df_from_sums(s: dict) -> dict:
    """Metrics from (possibly accumulated) `df_sums`: dict(mae, rmse, within,
    overestimate, count); NaN where count is 0."""
    n = s["count"]
    return dict(mae=_ratio(s["abs_err"], n), rmse=jnp.sqrt(_ratio(s["sq_err"], n)),
                within=_ratio(s["within"], n), overestimate=_ratio(s["over"], n),
                count=jnp.asarray(n))


def df_metrics(pred, gt, mask=None, t: float = DEFAULT_WITHIN) -> dict:
    """Distance-function metrics over all masked points. pred, gt (...) m, mask (...)
    bool. Returns dict(mae m, rmse m, within fraction |err| < t, count int, overestimate
    fraction pred > gt), float32 scalars (NaN when nothing is masked in)."""
    return df_from_sums(df_sums(pred, gt, mask, t))


def chance_baseline(train_mean, shape=()) -> jnp.ndarray:
    """The chance baseline: the constant prediction `train_mean` (m, the mean ground-truth
    distance on the training set; the paper's chance MAE is 0.32 m), as a float32 array
    of `shape` (a scalar by default, which `df_metrics` broadcasts)."""
    return jnp.full(shape, train_mean, jnp.float32)


# ------------------------------------------------------------------ floorplans
def floorplan_counts(pred_free, gt_free, mask=None, axis=None) -> dict:
    """Confusion counts of the free class: dict(tp, fp, fn, tn) int32, summed over `axis`
    (None = all). pred_free, gt_free (...) bool, mask (...) bool."""
    gt_free = jnp.asarray(gt_free, bool)
    pred_free = jnp.broadcast_to(jnp.asarray(pred_free, bool), gt_free.shape)
    m = _mask(mask, gt_free.shape)
    s = lambda x: jnp.sum(m & x, axis=axis, dtype=jnp.int32)  # noqa: E731
    return dict(tp=s(pred_free & gt_free), fp=s(pred_free & ~gt_free),
                fn=s(~pred_free & gt_free), tn=s(~pred_free & ~gt_free))


def iou_from_counts(c: dict) -> dict:
    """dict(iou, precision, recall) (float32, NaN where undefined) and the counts."""
    tp, fp, fn = c["tp"], c["fp"], c["fn"]
    return dict(iou=_ratio(tp, tp + fp + fn), precision=_ratio(tp, tp + fp),
                recall=_ratio(tp, tp + fn), tp=tp, fp=fp, fn=fn)


def floorplan_iou(pred_free, gt_free, mask=None) -> dict:
    """Floorplan metrics pooled over all masked points: dict(iou = TP/(TP+FP+FN),
    precision = TP/(TP+FP) (the paper's written formula), recall = TP/(TP+FN), tp, fp,
    fn). pred_free, gt_free (...) bool (True = free / navigable); mask (...) bool."""
    return iou_from_counts(floorplan_counts(pred_free, gt_free, mask))


def frame_iou(pred_free, gt_free, mask=None) -> dict:
    """Per-frame floorplan metrics over the last two axes (a frame's (n, n) grid).
    pred_free, gt_free, mask (..., n, n). Returns dict(iou (...,), precision (...,),
    recall (...,)) float32 with NaN where undefined (empty union / no predicted free /
    no true free point), plus tp, fp, fn (...,) int32."""
    return iou_from_counts(floorplan_counts(pred_free, gt_free, mask, axis=(-2, -1)))


def mean_frame_iou(pred_free, gt_free, mask=None) -> jnp.ndarray:
    """The paper's "average Floorplan IoU": mean over frames (leading axes) of the
    per-frame IoU over the last two axes, frames with an empty union left out (NaN if
    all are)."""
    iou = frame_iou(pred_free, gt_free, mask)["iou"]
    ok = ~jnp.isnan(iou)
    return _ratio(jnp.sum(jnp.where(ok, iou, 0.0)), jnp.sum(ok))


# ------------------------------------------------------------------ accumulation
def batch_sums(pred_df=None, gt_df=None, df_mask=None, pred_free=None, gt_free=None,
               free_mask=None, t: float = DEFAULT_WITHIN) -> dict:
    """Everything an `Accumulator` needs from one batch of frames (pure, jit-able).

    Distance part (when pred_df and gt_df are given): pred_df, gt_df, df_mask
    (..., n, n), see `df_sums`. Floorplan part (when pred_free and gt_free are given):
    pred_free, gt_free, free_mask (..., n, n) bool; per-frame IoU / precision over the
    last two axes. Returns a dict of scalars: the `df_sums` keys, tp / fp / fn / tn, and
    iou_sum, iou_frames, precision_sum, precision_frames (sums of the defined per-frame
    values and how many frames had them)."""
    out = {}
    if pred_df is not None and gt_df is not None:
        out.update(df_sums(pred_df, gt_df, df_mask, t))
    if pred_free is not None and gt_free is not None:
        out.update(floorplan_counts(pred_free, gt_free, free_mask))
        fr = frame_iou(pred_free, gt_free, free_mask)
        for k in ("iou", "precision"):
            ok = ~jnp.isnan(fr[k])
            out[f"{k}_sum"] = jnp.sum(jnp.where(ok, fr[k], 0.0))
            out[f"{k}_frames"] = jnp.sum(ok, dtype=jnp.int32)
    return out


class Accumulator:
    """Exact running totals over many batches of frames (host side: float64 and int64).

    acc = Accumulator(); for each batch: acc.add(batch_sums(...)) (or
    acc.add_batch(...) which calls `batch_sums`); acc.result() gives
      mae, rmse, within, overestimate, count (pooled over all points);
      iou: the headline "average Floorplan IoU", mean of the per-frame IoU;
      precision: mean per-frame TP/(TP+FP) (the paper's written formula);
      pooled_iou, pooled_precision, recall: from the summed TP / FP / FN;
      frames: frames with a defined IoU; tp, fp, fn.
    Metrics of a part that was never added are NaN. `a + b` merges two accumulators.
    """

    KEYS = ("count", "abs_err", "sq_err", "within", "over", "tp", "fp", "fn", "tn",
            "iou_sum", "iou_frames", "precision_sum", "precision_frames")
    _FLOAT = ("abs_err", "sq_err", "iou_sum", "precision_sum")

    def __init__(self):
        self.totals = {k: (0.0 if k in self._FLOAT else 0) for k in self.KEYS}

    def add(self, sums: dict) -> "Accumulator":
        for k, v in sums.items():
            if k not in self.totals:
                raise KeyError(f"unknown sum {k!r}")
            v = np.asarray(v)
            self.totals[k] += (float(v.astype(np.float64)) if k in self._FLOAT
                               else int(v.astype(np.int64)))
        return self

    def add_batch(self, *args, **kw) -> "Accumulator":
        return self.add(batch_sums(*args, **kw))

    def __add__(self, other: "Accumulator") -> "Accumulator":
        out = Accumulator()
        for k in self.KEYS:
            out.totals[k] = self.totals[k] + other.totals[k]
        return out

    def result(self) -> dict:
        s = self.totals
        r = lambda a, b: float(a) / b if b > 0 else float("nan")  # noqa: E731
        n = s["count"]
        tp, fp, fn = s["tp"], s["fp"], s["fn"]
        return dict(mae=r(s["abs_err"], n), rmse=float(np.sqrt(r(s["sq_err"], n))),
                    within=r(s["within"], n), overestimate=r(s["over"], n), count=n,
                    iou=r(s["iou_sum"], s["iou_frames"]),
                    precision=r(s["precision_sum"], s["precision_frames"]),
                    pooled_iou=r(tp, tp + fp + fn), pooled_precision=r(tp, tp + fp),
                    recall=r(tp, tp + fn), frames=s["iou_frames"], tp=tp, fp=fp, fn=fn)


# ------------------------------------------------------------------ comparing two methods
def _resample_weights(F: int, samples: int, seed: int) -> np.ndarray:
    """(samples, F) float64 counts of each frame in bootstrap resamples of F frames."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, F, (int(samples), F))
    return np.stack([np.bincount(r, minlength=F) for r in idx]).astype(np.float64)


def paired_bootstrap_ratio(num_a, den_a, num_b, den_b, samples: int = 2000, seed: int = 0,
                           level: float = 0.95) -> dict:
    """Ratio r = (sum num_a / sum den_a) / (sum num_b / sum den_b) of two pooled means on
    the same F frames (e.g. a model's DF MAE over predicting 0's: abs_err, count,
    zero_abs_err, count of `evaluate_run`'s per_frame), with a paired percentile
    bootstrap interval over frames. Returns dict(ratio, lo, hi, samples, frames)."""
    a1, c1, a2, c2 = (np.asarray(x, np.float64).reshape(-1) for x in
                      (num_a, den_a, num_b, den_b))
    F = a1.size
    if not (c1.size == a2.size == c2.size == F) or F == 0:
        raise ValueError("per-frame arrays must have one equal, non-zero length")
    if not (0 < level < 1):
        raise ValueError(f"level must be in (0, 1) (got {level})")
    r = (a1.sum() / c1.sum()) / (a2.sum() / c2.sum())
    w = _resample_weights(F, samples, seed)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = ((w @ a1) / (w @ c1)) / ((w @ a2) / (w @ c2))
    d = d[np.isfinite(d)]
    q = (1 - level) / 2
    lo, hi = np.quantile(d, [q, 1 - q])
    return dict(ratio=float(r), lo=float(lo), hi=float(hi), samples=int(d.size), frames=int(F))


def paired_bootstrap_mean_diff(x_a, x_b, samples: int = 2000, seed: int = 0,
                               level: float = 0.95) -> dict:
    """Mean over frames of x_a - x_b (per-frame values on the same frames, e.g. a model's
    floorplan IoU and the all-free IoU; frames where either is NaN / None are left out),
    with a percentile bootstrap interval over frames. Returns dict(diff, lo, hi,
    samples, frames)."""
    a = np.asarray([np.nan if v is None else v for v in x_a], np.float64)
    b = np.asarray([np.nan if v is None else v for v in x_b], np.float64)
    if a.shape != b.shape:
        raise ValueError("per-frame arrays must have equal lengths")
    ok = np.isfinite(a) & np.isfinite(b)
    dd = (a - b)[ok]
    if dd.size == 0:
        raise ValueError("no frame where both values are defined")
    w = _resample_weights(dd.size, samples, seed)
    m = (w @ dd) / w.sum(1)
    q = (1 - level) / 2
    lo, hi = np.quantile(m, [q, 1 - q])
    return dict(diff=float(dd.mean()), lo=float(lo), hi=float(hi), samples=int(m.size),
                frames=int(dd.size))


def paired_bootstrap_mae(abs_err_a, count_a, abs_err_b, count_b, samples: int = 2000,
                         seed: int = 0, level: float = 0.95) -> dict:
    """Is method A's pooled DF MAE lower than B's on the same test frames?

    abs_err_*, count_*: (F,) per-frame sums of |error| (m) and point counts of the two
    methods on the same F frames in the same order (`evaluate_run`'s "per_frame"). The
    difference d = MAE_A - MAE_B (pooled: sum abs_err / sum count) and a percentile
    bootstrap interval at `level`, resampling frames with replacement (the frames are
    the independent units; points of one frame are not), the same resample for both
    methods (paired). Host NumPy float64, seeded. Returns dict(diff, lo, hi, samples,
    frames)."""
    a1, c1, a2, c2 = (np.asarray(x, np.float64).reshape(-1) for x in
                      (abs_err_a, count_a, abs_err_b, count_b))
    F = a1.size
    if not (c1.size == a2.size == c2.size == F) or F == 0:
        raise ValueError(f"per-frame arrays must have one equal, non-zero length (got "
                         f"{a1.size}, {c1.size}, {a2.size}, {c2.size})")
    if not (0 < level < 1):
        raise ValueError(f"level must be in (0, 1) (got {level})")
    if c1.sum() <= 0 or c2.sum() <= 0:
        raise ValueError("no scored points")
    diff = a1.sum() / c1.sum() - a2.sum() / c2.sum()
    w = _resample_weights(F, samples, seed)  # (S, F)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = (w @ a1) / (w @ c1) - (w @ a2) / (w @ c2)
    d = d[np.isfinite(d)]
    q = (1 - level) / 2
    lo, hi = np.quantile(d, [q, 1 - q])
    return dict(diff=float(diff), lo=float(lo), hi=float(hi), samples=int(d.size), frames=int(F))
