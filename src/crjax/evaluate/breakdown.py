"""Where a remote run's distance-function error comes from (`crjax breakdown`).

The covered points of the evaluation square fall into three classes: occupied (ground
truth DF 0: inside or within the agent's radius of an obstacle), visible free and
occluded free (hidden in the frame, `grid.frame_targets`). For each decoding below the
MAE over all points is split into each class's part (its summed error over all points,
so the parts add up to the MAE):

- "predicting 0": the all-zero baseline (its parts are each free class's mean DF times
  its share);
- "the run": the run's own decoding with its stored validation choice of epsilon
  (`predict.predict_remote`, as `evaluate_run` decodes);
- "the run, occupancy known" (an oracle): the run's DF wherever the point is truly free
  and 0 elsewhere, with epsilon chosen again on the val split under the same oracle.
  The gap between this row and "the run" is what the model loses by not telling
  occupied points from free ones: collision replay labels only points the agent stood
  on, so occupied points are never labelled.

How well the run tells free from occupied points at all: `free_auroc`, the AUROC for
"free" of the run's expected steps to collision (mean over headings of sum_k k P(k), or
the regressed steps), beside that of "visible in the frame" (what a model that only
knew visibility would reach).

    from crjax.evaluate.breakdown import error_breakdown, format_breakdown
    print(format_breakdown(error_breakdown("out/paper/runs/cls", "out/paper/data/noise")))

Classification and regression remote runs only. Frames are `frames.eval_frames` of each
split (the same seeded subsets `evaluate_run` starts from); the defaults (48 frames, a
32 x 32 grid, 8 headings) keep the per-heading distributions in memory (F x n x n x A x
K floats).
"""
from __future__ import annotations

import numpy as np

from crjax.evaluate.topography import auroc

from . import runs
from .calibrate import EPS_CANDIDATES
from .decode import choose_epsilon, df_from_distribution
from .frames import eval_frames, load_split_data
from .predict import predict_remote
from .runs import EvalError

__all__ = ["CLASSES", "point_classes", "class_parts", "error_breakdown", "format_breakdown"]

CLASSES = ("occupied", "visible free", "occluded free")


def point_classes(gt_free, occluded, covered) -> dict:
    """{class: (F, n, n) bool} of `CLASSES`: gt_free, occluded (F, n, n) bool, covered
    (n, n) or (F, n, n) bool (points outside the image belong to no class)."""
    covered = np.broadcast_to(np.asarray(covered, bool), np.shape(gt_free))
    gt_free, occluded = np.asarray(gt_free, bool), np.asarray(occluded, bool)
    return {"occupied": covered & ~gt_free, "visible free": covered & gt_free & ~occluded,
            "occluded free": covered & gt_free & occluded}


def class_parts(pred, gt, classes: dict) -> dict:
    """{"mae": MAE over the union of the classes, "parts": {class: summed |pred - gt| over
    the class / number of points}} (the parts add up to the MAE)."""
    err = np.abs(np.asarray(pred, np.float64) - np.asarray(gt, np.float64))
    total = sum(int(m.sum()) for m in classes.values())
    if total == 0:
        raise EvalError("no covered points to break the error down over")
    parts = {k: float(err[m].sum() / total) for k, m in classes.items()}
    return {"mae": float(sum(parts.values())), "parts": parts}


def _oracle_epsilon(val: dict) -> float:
    """The epsilon of the best val MAE of the occupancy-known decoding. Its DF is exact
    (0) at occupied points, so its MAE is the decoded error summed over the free points
    over a fixed count: the same argmin as the MAE over the free points alone."""
    cov = np.broadcast_to(np.asarray(val["covered"], bool), np.shape(val["gt_free"]))
    _, maes = choose_epsilon(val["probs"], val["gt"], cov & val["gt_free"],
                             EPS_CANDIDATES)
    return EPS_CANDIDATES[int(np.argmin(maes))]  # the candidate, not its float32 image


def _predict(workdir, data_dir, split, frames, grid, headings, seed) -> dict:
    f = eval_frames(load_split_data(data_dir, split).shape, frames, seed, split)
    return predict_remote(workdir, data_dir, f, split=split, grid=grid, headings=headings,
                          calibrate=True)


def error_breakdown(workdir, data_dir, *, split: str = "test", frames: int = 48,
                    grid: int = 32, headings: int = 8, seed: int = 0) -> dict:
    """The breakdown (module docstring) of the remote run in `workdir` on `frames` frames
    of `split` of the dataset at `data_dir`. Returns dict(split, step (the checkpoint),
    seed, frames, grid, headings, loss, classes {class: {"share", "gt_mean"}}, rows
    [{"name", "epsilon", "mae", "parts"}], free_auroc {"the run", "visible in the
    frame"}). A run without a calibration is evaluated first (`evaluate_run` at this
    grid and headings, as `predict_remote(calibrate=True)` does). `EvalError` for runs
    that are not remote classification or regression."""
    if not (isinstance(frames, (int, np.integer)) and frames >= 1):
        raise EvalError(f"frames must be a positive integer (got {frames!r})")
    cfg = runs.load_run(workdir)[0]
    if cfg.task != "remote" or cfg.loss == "free_space":
        raise EvalError(f"the breakdown needs a remote classification or regression "
                             f"run (got task {cfg.task!r}, loss {cfg.loss!r})")
    test = _predict(workdir, data_dir, split, frames, grid, headings, seed)
    classes = point_classes(test["gt_free"], test["occluded"], test["covered"])
    n = sum(int(m.sum()) for m in classes.values())
    gt = test["gt"]
    out = {"split": split, "step": int(test["step"]), "seed": int(seed),
           "frames": int(len(test["frames"])), "grid": int(grid),
           "headings": int(test["headings"].shape[0]), "loss": cfg.loss,
           "classes": {k: {"share": float(m.sum() / n),
                           "gt_mean": float(gt[m].mean()) if m.any() else 0.0}
                       for k, m in classes.items()}}
    rows = [{"name": "predicting 0", "epsilon": None,
             **class_parts(np.zeros_like(gt), gt, classes)},
            {"name": "the run", "epsilon": test["epsilon"],
             **class_parts(test["df"], gt, classes)}]
    if cfg.loss == "classification":
        eps = _oracle_epsilon(_predict(workdir, data_dir, "val", frames, grid, headings, seed))
        df = np.asarray(df_from_distribution(test["probs"], eps))
    else:
        eps, df = None, test["df"]
    rows.append({"name": "the run, occupancy known", "epsilon": eps,
                 **class_parts(np.where(test["gt_free"], df, 0.0), gt, classes)})
    out["rows"] = rows
    out["free_auroc"] = _free_auroc(test, classes)
    return out


def _free_auroc(pred: dict, classes: dict) -> dict:
    """AUROC for "free" among the classified points of the run's expected steps and of
    visibility (module docstring)."""
    if pred["probs"] is not None:
        k = np.arange(pred["probs"].shape[-1], dtype=np.float32)
        steps = (pred["probs"] * k).sum(-1).mean(-1)
    else:
        steps = pred["steps"].mean(-1)
    pts = classes["occupied"] | classes["visible free"] | classes["occluded free"]
    free = pred["gt_free"][pts]
    return {"the run": auroc(steps[pts], free),
            "visible in the frame": auroc((~pred["occluded"])[pts].astype(np.float32), free)}


def format_breakdown(res: dict) -> str:
    """A Markdown table of `error_breakdown`'s result: one row per decoding, one column
    per class's part of the MAE (m), the class shares and mean true DF in the header."""
    cls = res["classes"]
    head = " | ".join(f"{k} ({cls[k]['share']:.0%}, DF {cls[k]['gt_mean']:.2f})"
                      for k in CLASSES)
    lines = [f"{res['split']} split, {res['frames']} frames, {res['grid']} x {res['grid']} "
             f"grid, {res['headings']} headings; parts of the MAE (m) by point class "
             "(share of points, mean true DF m)", "",
             f"| decoding | epsilon | MAE | {head} |", "|---|---|---|---|---|---|"]
    for r in res["rows"]:
        eps = "" if r["epsilon"] is None else f"{r['epsilon']:.2f}"
        parts = " | ".join(f"{r['parts'][k]:.3f}" for k in CLASSES)
        lines.append(f"| {r['name']} | {eps} | {r['mae']:.3f} | {parts} |")
    a = res["free_auroc"]
    lines += ["", f"Free vs occupied, AUROC: the run's expected steps {a['the run']:.3f}, "
                  f"visible in the frame {a['visible in the frame']:.3f}."]
    return "\n".join(lines)
