"""Per-frame predictions of a trained run, as plain NumPy arrays for the paper's figures
(Figs. 3, 4, 5, 7) and for the topography analysis (`crjax.evaluate.topo_eval`).

    from crjax.evaluate.predict import predict_remote, predict_egocentric
    from crjax.evaluate.frames import eval_frames, load_split_data
    frames = eval_frames(load_split_data("data", "test").shape, 4, seed=0)
    p = predict_remote("out/train/remote_classification", "data", frames)
    fig3_collision_maps(p["first_step"][0, ::8], p["headings"][::8], p["free"][0],
                        p["covered"], "fig3.png", image=p["image"][0])

Frames are (scene, walk, step) triples of a split (e.g. `frames.eval_frames`); each is
rendered with the run's camera at the true pose, encoded once and decoded at the
`grid.eval_grid(grid, config.replay_config())` points x `decode.headings(headings)` (A = 1,
heading 0, for models without angle conditioning and for free-space models), exactly as
`run.evaluate_run` does (the same compiled `infer.remote_fn`, with `per_heading=True`:
the same pixel / depth inputs from `grid.project_grid`, coverage and ground truth from
`grid.frame_targets`) but keeping every heading's output instead of the per-point
summary. Frames go through fixed batches of `frames.EVAL_BATCH` and decoder queries
through chunks of at most `infer.QUERY_CHUNK`, so device memory stays bounded; the
returned host arrays grow with the number of frames (probs: F x n x n x A x K float32).

Decoding uses the run's stored validation choices (workdir/eval/calibration.json, written
by `evaluate_run`): epsilon and floorplan_epsilon (classification), the floorplan
threshold and df_threshold (free space). A calibration made for another checkpoint, task,
loss or `calibrate.CALIBRATION_VERSION` does not count. Without a usable calibration
`EvalError` is raised, or with `calibrate=True` `evaluate_run` is run first (on the test
split with its default frames and the given grid / headings) to make one.
"""
from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from crjax.datasets.grid import grid_cell

from . import runs
from .calibrate import CALIBRATION_VERSION
from .decode import df_from_distribution, df_from_regression, first_step, floorplan_from_df
from .decode import headings as heading_grid
from .frames import EVAL_BATCH, batches, load_split_data
from .infer import ego_fn, grid_inputs, model_outputs, num_headings, remote_fn
from .run import evaluate_run
from .runs import CALIBRATION_FILE, EVAL_DIR, EvalError, check_positive, run_variables
from .score import binary_decode

__all__ = ["predict_remote", "predict_egocentric", "load_calibration"]


# ------------------------------------------------------------------ calibration
def load_calibration(workdir, config, step: int, data_dir=None, *, calibrate: bool = False,
                     grid: int = 64, headings: int = 32) -> dict:
    """The stored calibration of the run in `workdir` (the dict of calibration.json) if it
    was made for this checkpoint `step`, the config's task and loss (and, when `data_dir`
    is given and both record one, the dataset fingerprint). Otherwise `EvalError`, or with
    `calibrate` (needs data_dir) `evaluate_run(workdir, data_dir, grid=, headings=)` makes
    one first."""
    path = Path(workdir) / EVAL_DIR / CALIBRATION_FILE
    fp = None
    if data_dir is not None:
        from crjax.datasets.dataset import load_manifest

        fp = load_manifest(data_dir).get("fingerprint")

    def usable():
        if not path.is_file():
            return None, f"{path} does not exist"
        try:
            cal = json.loads(path.read_text())
            s = cal["settings"]
        except (json.JSONDecodeError, KeyError, TypeError):
            return None, f"{path} is not a crjax calibration"
        for k, want in (("version", CALIBRATION_VERSION), ("step", step),
                        ("task", config.task), ("loss", config.loss)):
            if s.get(k) != want:
                return None, f"{path} was made for {k}={s.get(k)!r}, not {want!r}"
        got = s.get("dataset_fingerprint")
        if fp is not None and got is not None and got != fp:
            return None, f"{path} was made on another dataset"
        return cal, ""

    cal, why = usable()
    if cal is None and calibrate:
        if data_dir is None:
            raise EvalError("calibrating needs data_dir")
        evaluate_run(workdir, data_dir, grid=int(grid), headings=int(headings),
                     progress=False)
        cal, why = usable()
    if cal is None:
        raise EvalError(f"no usable calibration for the run in {workdir}: {why}; run "
                        f"`crjax eval` (evaluate_run) on it first, or pass "
                        f"calibrate=True")
    return cal


# ------------------------------------------------------------------ remote
def _check_frames(frames, shape) -> np.ndarray:
    f = np.asarray(frames)
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise EvalError(f"frames must be an (F, 3) integer array of (scene, walk, step), "
                        f"got {f.shape} {f.dtype}")
    if len(f) == 0:
        raise EvalError("no frames given")
    hi = np.asarray(shape)
    if np.any(f < 0) or np.any(f >= hi):
        raise EvalError(f"frames out of range for a split of shape {tuple(shape)}")
    return f.astype(np.int32)


def _load(workdir, task):
    config, state, record = runs.load_run(workdir)
    if config.task != task:
        raise EvalError(f"{workdir} holds a {config.task!r} run, not a {task!r} one")
    return config, run_variables(state), int(jax.device_get(state.step))


def iter_remote(config, variables, data, frames: np.ndarray, n: int, A: int):
    """Host dicts of `infer.remote_fn(..., per_heading=True)`'s outputs (image, out,
    gt_distance, gt_free, covered, occluded, world_xy) for consecutive batches of
    `frames` of the split `data` (padding removed; per-point arrays reshaped to
    (b, n, n, ...))."""
    fn = remote_fn(config, n, A, EVAL_BATCH, model_outputs, per_heading=True)
    for f, valid in batches(frames, EVAL_BATCH):
        out = jax.device_get(fn(variables, data.scenes, data.pose, f))
        b = int(np.asarray(valid).sum())
        d = {}
        for k, v in out.items():
            v = np.asarray(v)[:b]
            if k != "image":
                v = v.reshape((b, n, n) + v.shape[2:])
            d[k] = v
        yield d


def remote_setup(workdir, data_dir, split: str, grid: int, headings: int):
    """(config, variables, step, split data, n, A) of a remote run."""
    config, variables, step = _load(workdir, "remote")
    check_positive(grid=grid, headings=headings)
    data = load_split_data(data_dir, split)
    return config, variables, step, data, int(grid), num_headings(config, headings)


def predict_remote(workdir, data_dir, frames, *, split: str = "test", grid: int = 64,
                   headings: int = 32, calibrate: bool = False) -> dict:
    """Predictions of the remote run in `workdir` on `frames` (F, 3) int (scene, walk,
    step) of `split` of the dataset at `data_dir`. Returns a dict of NumPy arrays (n =
    grid; A = the headings used, 1 for models without angle and free-space models):
      image (F, H, W, 3) uint8, the rendered frames;
      probs (F, n, n, A, K) float32 softmax over K (classification; else None);
      steps (F, n, n, A) float32 decoded step counts (regression; else None);
      p_occupied (F, n, n) float32 (free_space; else None);
      df (F, n, n) float32 m, decoded as `evaluate_run` does (classification:
        `df_from_distribution(probs, epsilon)`; regression: `df_from_regression(steps)`;
        free space: `score.binary_decode`'s, the uncovered points unknown);
      first_step (F, A, n, n) int32 (classification; else None): per heading the first t
        with cumulative P >= epsilon (`decode.first_step` of that heading alone), so
        df == STEP * min over headings of first_step (Fig. 3);
      free (F, n, n) bool predicted floorplan (classification: the DF decoded with
        floorplan_epsilon > threshold; regression: df > threshold; free space: P(free) >
        threshold or not covered), the choices of calibration.json;
      gt (F, n, n) float32 m ground-truth distance, gt_free (F, n, n) bool,
      occluded (F, n, n) bool (covered and hidden in the frame);
      covered (n, n) bool, pixel (n, n, 2) float32 (x col, y row) model input pixels,
      world_xy (F, n, n, 2) float32 world (x, y) m of the grid points;
      headings (A,) float32 rad; frames (F, 3) int32;
      epsilon, floorplan_epsilon (float or None), threshold (float), step
        (checkpoint), loss (str).
    Only covered points are meaningful for df / free / probs (elsewhere the model was
    queried at the image border). `EvalError` without a usable calibration unless
    `calibrate` (see the module docstring)."""
    config, variables, step, data, n, A = remote_setup(workdir, data_dir, split, grid,
                                                       headings)
    frames = _check_frames(frames, data.shape)
    cal = load_calibration(workdir, config, step, data_dir, calibrate=calibrate, grid=n,
                           headings=headings)
    eps = cal.get("epsilon")
    thr = float(cal.get("threshold", 0.0))
    parts: dict[str, list] = {}
    for d in iter_remote(config, variables, data, frames, n, A):
        for k, v in d.items():
            parts.setdefault(k, []).append(v)
    d = {k: np.concatenate(v) for k, v in parts.items()}
    g_pix, _, g_cov = grid_inputs(config, n)
    covered = np.asarray(g_cov).reshape(n, n)
    out = d["out"]
    res = dict(image=d["image"], probs=None, steps=None, p_occupied=None, first_step=None,
               gt=d["gt_distance"].astype(np.float32), gt_free=d["gt_free"],
               occluded=d["occluded"] & covered, covered=covered,
               pixel=np.asarray(g_pix, np.float32).reshape(n, n, 2),
               world_xy=d["world_xy"].astype(np.float32),
               headings=np.asarray(heading_grid(A) if A > 1 else np.zeros(1), np.float32),
               frames=frames, epsilon=None if eps is None else float(eps), threshold=thr,
               floorplan_epsilon=(None if eps is None else
                                  float(cal.get("floorplan_epsilon", eps))),
               step=step, loss=config.loss)
    if config.loss == "classification":
        probs = out.astype(np.float32)
        df = np.asarray(df_from_distribution(probs, float(eps)), np.float32)
        fs = np.asarray(first_step(probs[..., None, :], float(eps)))   # (F, n, n, A)
        df_fp = df_from_distribution(probs, res["floorplan_epsilon"])
        res.update(probs=probs, df=df, first_step=np.moveaxis(fs, -1, 1),
                   free=np.asarray(floorplan_from_df(df_fp, thr)))
    elif config.loss == "free_space":
        p = out.astype(np.float32)
        free, df = binary_decode(1.0 - p, ~covered, thr, float(cal.get("df_threshold", thr)),
                                 grid_cell(n, config.replay_config()))
        res.update(p_occupied=p, df=np.asarray(df, np.float32), free=np.asarray(free))
    else:
        steps = out.astype(np.float32)
        df = np.asarray(df_from_regression(steps), np.float32)
        res.update(steps=steps, df=df, free=np.asarray(floorplan_from_df(df, thr)))
    return res


# ------------------------------------------------------------------ egocentric
def predict_egocentric(workdir, data_dir, frames, split: str = "test", *,
                       calibrate: bool = False) -> dict:
    """Predictions of the egocentric run in `workdir` on `frames` (F, 3) of `split`:
    image (F, h, w, 3) uint8 (32 x 32 for the paper's camera); probs (F, 3, K) float32
    (classification; P(t | next action) for left / forward / right; else None); steps
    (F, 3) (regression; else None); df_pred (F,) m decoded as `evaluate_run` does
    (classification: `df_from_distribution(probs, epsilon)` with the stored epsilon;
    regression: `df_from_regression(steps)`); gt (F,) m the DF at the camera
    (`distance_at`); echo (F, freqs, frames, 2) float32, the features a model that hears
    took (`crjax.echo.features`; else None); frames, epsilon, step, loss."""
    config, variables, step = _load(workdir, "egocentric")
    data = load_split_data(data_dir, split)
    frames = _check_frames(frames, data.shape)
    eps = None
    if config.loss == "classification":
        eps = float(load_calibration(workdir, config, step, data_dir,
                                     calibrate=calibrate)["epsilon"])
    B = EVAL_BATCH
    fn = ego_fn(config, B, model_outputs)
    summ, gts, imgs, echo = [], [], [], []
    for f, valid in batches(frames, B):
        b = int(np.asarray(valid).sum())
        out = jax.device_get(fn(variables, data.scenes, data.pose, f))
        summ.append(np.asarray(out["summary"])[:b])
        gts.append(np.asarray(out["gt_distance"])[:b])
        imgs.append(np.asarray(out["image"])[:b])
        if "echo" in out:
            echo.append(np.asarray(out["echo"], np.float32)[:b])
    s = np.concatenate(summ).astype(np.float32)
    res = dict(image=np.concatenate(imgs), probs=None, steps=None,
               gt=np.concatenate(gts).astype(np.float32),
               echo=np.concatenate(echo) if echo else None, frames=frames, epsilon=eps,
               step=step, loss=config.loss)
    if config.loss == "classification":
        res.update(probs=s, df_pred=np.asarray(df_from_distribution(s, eps), np.float32))
    else:
        res.update(steps=s, df_pred=np.asarray(df_from_regression(s), np.float32))
    return res
