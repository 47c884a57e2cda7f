"""Scoring a batch of model outputs with calibrated decoding parameters, and the running
totals of an evaluation.

Decoding of a grid model's per-point summary (`infer`), with the parameters chosen on
the validation split (`calibrate`, passed as `score_params(calibration)`):
  classification: DF = `decode.df_from_distribution` of the summary (the max over
    headings of the cumulative probability) at epsilon; floorplan: free where DF' >
    threshold, DF' decoded with the floorplan's own floorplan_epsilon;
  regression_l1 / regression_l2: DF = `decode.df_from_regression` of the steps (min
    over headings); floorplan: free where DF > threshold;
  free_space and supervised (`binary_decode`): P(free) = 1 - P(occupied) (free space)
    or the supervised model's P(free); floorplan: free where P(free) > threshold; DF =
    `baselines.floorplan_df` of the floorplan P(free) > df_threshold; cells the model
    says nothing about (`unknown_cells`: the uncovered cells of a free-space model)
    count as free for both, like the outside of the square;
  depth (`depth_decode`): the simulated depthmap's rule (`baselines.depthmap_free`) on
    the predicted depth, with visibility slack rel_tol;
  egocentric (`ego_score_fn`): DF = `df_from_distribution` of the (3, K) softmax at
    epsilon (A = 3 next actions), or `df_from_regression` of the steps.
Only covered points (projecting inside the image) are scored (`grid_sums`): the method's
sums (`metrics.batch_sums`), the same DF sums on the covered points that are occluded in
the rendered view and free, the chance constant's, the trivial predictions' (DF 0
everywhere, every covered point free) and per-frame sums; `Totals` pools them over the
batches of an evaluation into the result keys every evaluation shares.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from crjax.datasets.grid import eval_grid, grid_cell

from ..scene.core import DEFAULT_AGENT_RADIUS
from ..train.config import EVAL_FIELDS
from ..train.memo import cached
from .baselines import depthmap_free, floorplan_df
from .decode import df_from_distribution, df_from_regression, floorplan_from_df
from .infer import project
from .metrics import Accumulator, batch_sums, df_sums, frame_iou


def score_params(cal: dict) -> dict:
    """The calibrated decoding parameters (float32 scalars) the score functions take:
    epsilon, floorplan_epsilon, threshold, df_threshold, rel_tol of a calibration dict
    (defaults where it has none: epsilon 0.5, floorplan_epsilon = epsilon, threshold 0,
    df_threshold = threshold, rel_tol 0)."""
    eps = float(cal.get("epsilon", 0.5))
    thr = float(cal.get("threshold", 0.0))
    return {"epsilon": jnp.float32(eps),
            "floorplan_epsilon": jnp.float32(cal.get("floorplan_epsilon", eps)),
            "threshold": jnp.float32(thr),
            "df_threshold": jnp.float32(cal.get("df_threshold", thr)),
            "rel_tol": jnp.float32(cal.get("rel_tol", 0.0))}


def binary_decode(p_free, unknown, threshold, df_threshold, cell: float):
    """(floorplan, DF) of a binary (free-space or supervised) model on (..., n, n) grids:
    floorplan = P(free) > threshold or unknown; DF = `baselines.floorplan_df` of the
    floorplan P(free) > df_threshold or unknown (cell static; thresholds chosen on val,
    see `calibrate`)."""
    free = (p_free > threshold) | unknown
    return free, floorplan_df((p_free > df_threshold) | unknown, cell)


def unknown_cells(config, covered):
    """Cells a binary model says nothing about, free for its distance transform: the
    uncovered cells (no pixel) of a free-space model; none for the supervised model,
    which predicts every cell of the square."""
    covered = jnp.asarray(covered, bool)
    return jnp.zeros_like(covered) if config.task == "supervised" else ~covered


def depth_decode(config, depth, n: int, rel_tol):
    """(floorplan, DF) (B, n, n) of predicted depth images (B, H, W): the simulated
    depthmap's rule (`baselines.depthmap_free`) with visibility slack rel_tol."""
    cam, rc = config.camera, config.replay_config()
    g_pix, g_depth, _ = project(eval_grid(n, rc), cam)
    cell = grid_cell(n, rc)
    d = jax.vmap(lambda im: depthmap_free(im, cam, g_pix, g_depth, DEFAULT_AGENT_RADIUS,
                                          cell=cell, rel_tol=rel_tol))(depth)
    return d["free"], d["df"]


@cached(fields=EVAL_FIELDS)
def depth_decode_fn(config, n: int):
    """jit fn(depth (B, H, W), rel_tol) -> `depth_decode(config, depth, n, rel_tol)`."""
    return jax.jit(lambda depth, tol: depth_decode(config, depth, n, tol))


def grid_sums(df, free, gt, gt_free, covered, occluded, valid, chance, n: int):
    """(sums of all covered points, of the occluded-free ones, of the chance baseline, of
    the trivial predictions (DF 0, floorplan all free), per-frame {abs_err, count,
    zero_abs_err, chance_abs_err, iou, all_free_iou} (B,)) of a batch: every array
    (B, n*n) (or (B, n, n)), valid (B,)."""
    B = gt.shape[0]
    g = lambda x: jnp.asarray(x).reshape(B, n, n)  # noqa: E731
    df, free, gt, gt_free = g(df), g(free), g(gt), g(gt_free)
    mask = g(covered) & valid[:, None, None]
    main = batch_sums(df, gt, mask, free, gt_free, mask)
    occ = df_sums(df, gt, mask & g(occluded) & gt_free)
    ch = df_sums(chance, gt, mask)
    per = lambda x: jnp.sum(jnp.where(mask, x, 0.0), axis=(1, 2))  # noqa: E731
    frame = {"abs_err": per(jnp.abs(df - gt)),
             "count": jnp.sum(mask, axis=(1, 2), dtype=jnp.int32),
             "zero_abs_err": per(gt), "chance_abs_err": per(jnp.abs(chance - gt)),
             "iou": frame_iou(free, gt_free, mask)["iou"],
             "all_free_iou": frame_iou(mask, gt_free, mask)["iou"]}
    # trivial references: DF = 0 everywhere (all blocked) and the all-free floorplan
    trivial = batch_sums(jnp.zeros_like(gt), gt, mask, mask, gt_free, mask)
    return main, occ, ch, trivial, frame


@cached(fields=EVAL_FIELDS)
def score_fn(config, n: int):
    """jit fn(summary, gt_distance, gt_free, covered, occluded, valid, cp, chance) ->
    `grid_sums` of the decoded batch of a grid model (module docstring); cp =
    `score_params(calibration)`, chance the chance constant (m)."""
    cell = grid_cell(n, config.replay_config())

    def fn(s, gt, gt_free, covered, occluded, valid, cp, chance):
        B = gt.shape[0]
        if config.task == "depth":
            free, df = depth_decode(config, s, n, cp["rel_tol"])
        elif config.task == "supervised" or config.loss == "free_space":
            # P(free): supervised s, free space 1 - P(occupied)
            p = s if config.task == "supervised" else 1.0 - s
            g = lambda x: x.reshape(B, n, n)  # noqa: E731
            free, df = binary_decode(g(p), g(unknown_cells(config, covered)),
                                     cp["threshold"], cp["df_threshold"], cell)
        elif config.loss == "classification":
            df = df_from_distribution(s[:, :, None, :], cp["epsilon"], cumulative=False)
            df_fp = df_from_distribution(s[:, :, None, :], cp["floorplan_epsilon"],
                                         cumulative=False)
            free = floorplan_from_df(df_fp, cp["threshold"])
        else:
            df = df_from_regression(s[..., None])
            free = floorplan_from_df(df, cp["threshold"])
        return grid_sums(df, free, gt, gt_free, covered, occluded, valid, chance, n)

    return jax.jit(fn)


@cached(fields=EVAL_FIELDS)
def ego_score_fn(config):
    """jit fn(summary, gt_distance, valid, epsilon, chance) -> (the method's DF sums, the
    chance constant's, predicting 0's, per-frame {abs_err, count, zero_abs_err,
    chance_abs_err, over}) of an egocentric batch."""
    def fn(s, gt, valid, eps, chance):
        if config.loss == "classification":
            df = df_from_distribution(s, eps)
        else:
            df = df_from_regression(s)
        frame = {"abs_err": jnp.where(valid, jnp.abs(df - gt), 0.0),
                 "count": valid.astype(jnp.int32),
                 "zero_abs_err": jnp.where(valid, gt, 0.0),
                 "chance_abs_err": jnp.where(valid, jnp.abs(chance - gt), 0.0),
                 "over": (valid & (df > gt)).astype(jnp.int32)}
        return (df_sums(df, gt, valid), df_sums(chance, gt, valid), df_sums(0.0, gt, valid),
                frame)

    return jax.jit(fn)


def _df_part(r: dict) -> dict:
    return {k: r[k] for k in ("mae", "rmse", "within", "overestimate", "count")}


class Totals:
    """The running totals of an evaluation (`run.evaluate_run`,
    `depthmap.evaluate_depthmap`): the method's sums, the occluded-free ones (grid
    evaluations), the chance baseline's, the trivial predictions' (DF 0, all free) and
    the per-frame error sums."""

    def __init__(self, n: int | None):
        self.n = n  # grid size; None for egocentric evaluations
        self.main, self.occ, self.chance, self.trivial = (Accumulator() for _ in range(4))
        self.frames: dict = {}
        self.grid_points = 0

    def add(self, valid, main, chance, trivial, frame, occ=None) -> None:
        """One batch's outputs of a score function (`grid_sums` or `ego_score_fn`'s)."""
        v = np.asarray(valid, bool)
        for k in frame:
            self.frames.setdefault(k, []).append(np.asarray(jax.device_get(frame[k]))[v])
        self.main.add(jax.device_get(main))
        self.chance.add(jax.device_get(chance))
        self.trivial.add(jax.device_get(trivial))
        if occ is not None:
            self.occ.add(jax.device_get(occ))
        if self.n is not None:
            self.grid_points += int(v.sum()) * self.n * self.n

    def result(self, chance_mean: float) -> dict:
        """The result keys every evaluation shares: metrics, chance, zero, per_frame and,
        on a grid, occluded_free, points, covered_fraction, all_free."""
        r, z = self.main.result(), self.trivial.result()
        metrics = _df_part(r)
        res = {"metrics": metrics, "chance": {"train_mean": chance_mean,
                                              **_df_part(self.chance.result())},
               "zero": _df_part(z),
               "per_frame": {k: np.concatenate(v).tolist() for k, v in self.frames.items()}}
        if self.n is not None:
            metrics.update(iou=r["iou"], pooled_iou=r["pooled_iou"], precision=r["precision"],
                           recall=r["recall"], iou_frames=r["frames"])
            o = _df_part(self.occ.result())
            o["share"] = o["count"] / r["count"] if r["count"] else float("nan")
            gp = self.grid_points
            res.update(occluded_free=o, points=gp,
                       covered_fraction=r["count"] / gp if gp else float("nan"),
                       all_free={k: z[k] for k in ("iou", "pooled_iou", "precision", "recall")})
        return res
