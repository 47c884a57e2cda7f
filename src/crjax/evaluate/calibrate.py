"""The decoding choices made on the validation split, the chance baseline, and the
stored calibration of a run.

Choices (`calibrate`, on `frames` seeded val frames, `frames.eval_frames(..., seed,
'val')`), for the decoding rules of `score`:
  classification: epsilon of the best DF MAE on covered points (`decode.choose_epsilon`
    over EPS_CANDIDATES); the floorplan's (floorplan_epsilon, threshold) of
    FLOORPLAN_EPS (plus the DF epsilon) x DF_THRESHOLDS with the best mean per-frame IoU
    (`decode.choose_threshold`). One epsilon does not serve both: the MAE-optimal one is
    small (about 0.1: the DF is 0 at 70 % of the points), and with it almost every point
    decodes to 0 steps and the floorplan is nearly empty;
  regression: threshold of DF_THRESHOLDS with the best val IoU;
  free space and supervised: threshold of P_THRESHOLDS with the best val IoU;
    df_threshold of P_DF_THRESHOLDS with the best val DF MAE (a distance transform
    turns a few wrongly free cells into long distances, so the IoU's threshold makes a
    poor DF; on the ground-truth floorplan, uncovered cells counted free give DF MAE
    0.010 m against 0.021 m with a blocked boundary);
  depth: the visibility slack rel_tol of DEPTH_REL_TOLS with the best val DF MAE;
  egocentric: epsilon over EPS_CANDIDATES (classification, best val MAE).
Each also records its val_mae (and val_iou on a grid).

Chance (`chance_mean`): the constant prediction of the training-set mean GT distance,
measured over the covered grid points (egocentric: at the camera) of CHANCE_FRAMES
seeded train frames (`eval_frames(..., seed, 'train')`).

Stored calibration (`run_calibration`): the choices and the chance mean, in
workdir/eval/calibration.json, reused by later evaluations of the same checkpoint with
the same grid, headings, frames, seed, task, loss, dataset and CALIBRATION_VERSION
(`calibration_settings`); `recalibrate=True` recomputes it; a stored calibration made
for anything else is recomputed (and replaced) automatically.
"""
from __future__ import annotations

import functools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from crjax.datasets.grid import eval_grid, frame_targets, grid_cell

from ..scene.core import distance_at, index_scene
from ..train.memo import cached
from .decode import choose_epsilon, choose_threshold, df_from_distribution, df_from_regression
from .frames import EVAL_BATCH, SplitData, batches, eval_frames, load_split_data, progress_bar
from .infer import infer_batches, project
from .metrics import df_sums
from .runs import CALIBRATION_FILE, EVAL_DIR, write_json
from .score import binary_decode, depth_decode_fn, unknown_cells

CHANCE_FRAMES = 256
"""Train frames the chance baseline's mean GT distance is measured on."""
EPS_CANDIDATES = tuple(round(k / 100, 2) for k in range(1, 100))
DF_THRESHOLDS = tuple(round(k * 0.0625, 4) for k in range(0, 41))
P_THRESHOLDS = tuple(round(k / 20, 2) for k in range(1, 20))
P_DF_THRESHOLDS = P_THRESHOLDS + (0.975, 0.99, 0.995)
"""P(free) thresholds tried for a binary model's DF (the MAE favours high ones)."""
FLOORPLAN_EPS = tuple(round(k / 20, 2) for k in range(1, 20))
"""Epsilons tried for a classification model's floorplan (with its DF epsilon)."""
DEPTH_REL_TOLS = (0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3)
"""Visibility slacks the predicted-depthmap baseline chooses from on val (best DF MAE):
a predicted depth is never exactly the floor's, unlike the renderer's."""
CALIBRATION_VERSION = 2
"""Bumped when the calibration rules change (older calibration.json files are redone)."""

# one compilation each, not one per operation
_choose_epsilon = jax.jit(choose_epsilon, static_argnames=("step", "cumulative"))
_choose_threshold = jax.jit(choose_threshold, static_argnames=("per_frame",))
_df_dist = jax.jit(df_from_distribution, static_argnames=("step", "cumulative"))


# ------------------------------------------------------------------ chance
@cached
def chance_fn(camera, rc, ego: bool, n: int, B: int):
    """jit fn(scenes, pose, frames (B, 3), valid (B,)) -> (sum of GT distance over the
    covered points of the n x n `eval_grid(n, rc)` (egocentric: at the camera), count)."""
    grid = eval_grid(n, rc)
    cov = project(grid, camera)[2]

    def one(scenes, pose, f, ok):
        scene = index_scene(scenes, f[0])
        p = pose[f[0], f[1], f[2]]
        if ego:
            d = distance_at(scene, p[:2])
            return jnp.where(ok, d, 0.0), ok.astype(jnp.int32)
        t = frame_targets(scene, p, camera, grid)
        m = cov & ok
        return jnp.sum(jnp.where(m, t["gt_distance"], 0.0)), jnp.sum(m, dtype=jnp.int32)

    def fn(scenes, pose, frames, valid):
        s, c = jax.vmap(lambda f, ok: one(scenes, pose, f, ok))(frames, valid)
        return jnp.sum(s), jnp.sum(c)

    return jax.jit(fn)


def gt_distance_sum(camera, rc, ego: bool, data: SplitData, frames, n: int,
                    progress: bool = False, desc: str = "chance (train)"):
    """(sum of the GT distance, count) over the covered grid points (egocentric: the
    camera positions) of `frames` of the split `data` (`chance_fn`)."""
    fn = chance_fn(camera, rc, ego, n, EVAL_BATCH)
    total, count = 0.0, 0
    with progress_bar(len(frames), desc, progress) as bar:
        for f, valid in batches(frames, EVAL_BATCH):
            s, c = fn(data.scenes, data.pose, f, valid)
            total += float(s)
            count += int(c)
            bar.update(int(valid.sum()))
    return total, count


def chance_mean(camera, rc, ego: bool, data_dir, n: int, seed: int, progress: bool) -> dict:
    """The chance baseline's training-set mean GT distance (module docstring) on the
    train split of the dataset at `data_dir`: {train_mean (m), train_frames,
    train_points}."""
    train = load_split_data(data_dir, "train")
    frames = eval_frames(train.shape, CHANCE_FRAMES, seed, "train")
    total, count = gt_distance_sum(camera, rc, ego, train, frames, n, progress)
    return {"train_mean": total / max(count, 1), "train_frames": int(len(frames)),
            "train_points": count}


def run_chance_mean(config, data_dir, n: int, seed: int, progress: bool) -> dict:
    """`chance_mean` with the camera, evaluation square and task of a run's config."""
    return chance_mean(config.camera, config.replay_config(), config.task == "egocentric",
                       data_dir, n, seed, progress)


# ------------------------------------------------------------------ choices
def calibrate(config, variables, val: SplitData, n: int, A: int, frames: int, seed: int,
              outputs_fn, progress: bool) -> dict:
    """The validation choices (module docstring) of a model, measured on `frames` seeded
    frames of the val split `val`: {val_frames, val_mae, and the task's choices (epsilon,
    floorplan_epsilon, threshold, df_threshold, rel_tol) and val_iou}."""
    vf = eval_frames(val.shape, frames, seed, "val")
    d = _gather(infer_batches(config, variables, val, vf, n, A, outputs_fn,
                              "calibrate (val)", progress))
    cal: dict = {"val_frames": int(len(vf))}
    if config.task == "egocentric":
        cal.update(_ego_choices(config, d))
    elif config.task == "depth":
        cal.update(_depth_choices(config, d, n))
    elif config.loss == "classification":
        cal.update(_classification_choices(d, n))
    elif config.task == "supervised" or config.loss == "free_space":
        cal.update(_binary_choices(config, d, n))
    else:
        cal.update(_regression_choices(d, n))
    return cal


def _gather(outputs) -> dict:
    """The valid rows of (batch dict, valid) pairs, concatenated on host."""
    parts: dict[str, list] = {}
    for out, valid in outputs:
        v = np.asarray(valid)
        for k, x in out.items():
            parts.setdefault(k, []).append(np.asarray(x)[v])
    return {k: np.concatenate(v) for k, v in parts.items()}


def _grids(d: dict, n: int):
    """reshape to (F, n, n) for the F frames of `d`."""
    F = d["summary"].shape[0]
    return lambda x: jnp.asarray(x).reshape(F, n, n)


def _ego_choices(config, d: dict) -> dict:
    s, gt = d["summary"], d["gt_distance"]
    if config.loss == "classification":
        eps, maes = _choose_epsilon(jnp.asarray(s), jnp.asarray(gt), None,
                                    jnp.asarray(EPS_CANDIDATES))
        return {"epsilon": round(float(eps), 6), "val_mae": float(np.min(np.asarray(maes)))}
    return {"val_mae": float(np.mean(np.abs(np.asarray(df_from_regression(s)) - gt)))}


def _depth_choices(config, d: dict, n: int) -> dict:
    """The visibility slack of the best val DF MAE."""
    s, gt, covered, gt_free = d["summary"], d["gt_distance"], d["covered"], d["gt_free"]
    g = _grids(d, n)
    best, decode = None, depth_decode_fn(config, n)
    for tol in DEPTH_REL_TOLS:
        free, df = decode(jnp.asarray(s), jnp.float32(tol))
        mae = float(np.mean(np.abs(np.asarray(df) - np.asarray(g(gt)))[np.asarray(g(covered))]))
        if best is None or mae < best[0]:
            iou = _choose_threshold(free.astype(jnp.float32), g(gt_free), g(covered),
                                    jnp.asarray([0.5]))[1]
            best = (mae, tol, float(np.max(np.asarray(iou))))
    return dict(rel_tol=best[1], val_mae=best[0], val_iou=best[2])


def _classification_choices(d: dict, n: int) -> dict:
    # s holds the max over headings of the cumulative probability: with
    # cumulative=False the rule "first t with s >= eps" is the published one
    s, gt, covered, gt_free = d["summary"], d["gt_distance"], d["covered"], d["gt_free"]
    g = _grids(d, n)
    eps, maes = _choose_epsilon(jnp.asarray(s)[:, :, None, :], jnp.asarray(gt),
                                jnp.asarray(covered), jnp.asarray(EPS_CANDIDATES),
                                cumulative=False)
    cal = {"epsilon": round(float(eps), 6), "val_mae": float(np.min(np.asarray(maes)))}
    # the floorplan's own epsilon and DF threshold, jointly for the best val IoU
    best = (-1.0, None, None)
    for e in sorted(set(FLOORPLAN_EPS) | {cal["epsilon"]}):
        df = _df_dist(jnp.asarray(s)[:, :, None, :], e, cumulative=False)
        thr, ious = _choose_threshold(g(df), g(gt_free), g(covered),
                                      jnp.asarray(DF_THRESHOLDS))
        iou = float(np.max(np.asarray(ious)))
        if iou > best[0]:
            best = (iou, e, float(thr))
    cal["floorplan_epsilon"] = round(float(best[1]), 6)
    cal["threshold"] = round(best[2], 6)
    cal["val_iou"] = best[0]
    return cal


def _binary_choices(config, d: dict, n: int) -> dict:
    # p = P(free) (supervised: s; free space: s = P(occupied)); free = p > thr.
    # Floorplan threshold: best val IoU; DF threshold: best val DF MAE of
    # floorplan_df(p > thr) (the transform turns a few wrong free cells into large
    # distances, so the IoU's threshold is a poor one for the DF)
    s, gt, covered, gt_free = d["summary"], d["gt_distance"], d["covered"], d["gt_free"]
    g = _grids(d, n)
    p = g(s) if config.task == "supervised" else 1.0 - g(s)
    thr, ious = _choose_threshold(p, g(gt_free), g(covered), jnp.asarray(P_THRESHOLDS))
    cal = {"threshold": round(float(thr), 6), "val_iou": float(np.max(np.asarray(ious)))}
    unknown = unknown_cells(config, g(covered))
    cell = grid_cell(n, config.replay_config())
    maes = [float(_floorplan_mae(p, g(gt), g(covered), unknown, jnp.float32(t), cell))
            for t in P_DF_THRESHOLDS]
    cal["df_threshold"] = float(P_DF_THRESHOLDS[int(np.argmin(maes))])
    cal["val_mae"] = float(np.min(maes))
    return cal


def _regression_choices(d: dict, n: int) -> dict:
    s, gt, covered, gt_free = d["summary"], d["gt_distance"], d["covered"], d["gt_free"]
    g = _grids(d, n)
    df = df_from_regression(jnp.asarray(s)[..., None])
    cal = {"val_mae": float(np.mean(np.abs(np.asarray(df) - gt)[np.asarray(covered)]))}
    thr, ious = _choose_threshold(g(df), g(gt_free), g(covered), jnp.asarray(DF_THRESHOLDS))
    cal["threshold"] = round(float(thr), 6)
    cal["val_iou"] = float(np.max(np.asarray(ious)))
    return cal


@functools.partial(jax.jit, static_argnames=("cell",))
def _floorplan_mae(p, gt, covered, unknown, thr, cell: float):
    """DF MAE on `covered` points of `binary_decode`'s DF at df_threshold thr; p, gt,
    covered, unknown (F, n, n)."""
    s = df_sums(binary_decode(p, unknown, thr, thr, cell)[1], gt, covered)
    return s["abs_err"] / jnp.maximum(s["count"], 1).astype(jnp.float32)


# ------------------------------------------------------------------ stored calibration
def calibration_settings(config, step: int, n: int, A: int, frames: int, seed: int,
                         fingerprint) -> dict:
    """What a stored calibration must have been made for to be reused: the checkpoint
    step, grid, headings, val frames, seed, task, loss, the fingerprint of the dataset the
    choices are made on and CALIBRATION_VERSION."""
    return {"version": CALIBRATION_VERSION, "step": step, "grid": n, "headings": A,
            "frames": int(frames), "seed": int(seed), "task": config.task,
            "loss": config.loss, "dataset_fingerprint": fingerprint}


def run_calibration(workdir, config, variables, settings: dict, cal_dir, outputs_fn,
                    recalibrate: bool, progress: bool):
    """(calibration, reused) of the run in `workdir`: the stored workdir/eval/
    calibration.json if it was made for `settings` (`calibration_settings`) and not
    `recalibrate`, else new choices (`calibrate` on the val split of the dataset at
    `cal_dir`) and chance mean (its train split), stored (atomically) and returned.
    calibration: {"settings", the choices, "chance": `chance_mean`'s dict}."""
    cal_file = Path(workdir) / EVAL_DIR / CALIBRATION_FILE
    if cal_file.is_file() and not recalibrate:
        try:
            old = json.loads(cal_file.read_text())
        except json.JSONDecodeError:
            old = None
        if isinstance(old, dict) and old.get("settings") == settings:
            return old, True
    n, A, frames, seed = (settings[k] for k in ("grid", "headings", "frames", "seed"))
    cal = {"settings": settings}
    cal.update(calibrate(config, variables, load_split_data(cal_dir, "val"), n, A, frames,
                         seed, outputs_fn, progress))
    cal["chance"] = run_chance_mean(config, cal_dir, n, seed, progress)
    write_json(cal_file, cal)
    return cal, False
