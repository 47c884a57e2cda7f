"""Evaluating a trained run on a dataset split (the paper's Sec. 4.2 and 4.4 metrics).

    from crjax.evaluate.run import evaluate_run
    from crjax.evaluate.tables import format_table
    res = evaluate_run("out/train/remote_classification", "data")      # the test split
    print(format_table(res))

or `crjax eval --workdir W --data DATA`. Results go to W/eval/<split>_metrics.json, the
validation choices to W/eval/calibration.json (both written atomically).

`evaluate_run`'s steps, and the modules that hold them:
  `runs`: the run and its latest checkpoint (`load_run`), the JSON files written;
  `domain`: which dataset makes the choices when the test data is another one;
  `frames`: the evaluated frames (`eval_frames`: seeded, the same for every run) and
    the split's scenes and true poses, where each frame is rendered;
  `calibrate`: the decoding choices on the val split and the chance constant, stored in
    calibration.json and reused while the settings match;
  `infer`: the model over the test frames (remote models at the n x n
    `grid.eval_grid(n, config.replay_config())` points x A headings; the `outputs_fn`
    hook replaces the model's outputs, for oracles and baselines);
  `score`: decoding with the choices, and the metrics.

Remote models. Only covered points (projecting inside the image) are scored. Metrics
(`metrics.Accumulator`, pooled over all covered points of all test frames): MAE, RMSE,
within (|err| < 0.25 m), overestimate, floorplan IoU (`iou`: the mean per-frame IoU, the
paper's headline; `pooled_iou` beside it), precision, recall; `occluded_free`: the same
DF metrics on covered points that are occluded in the rendered view and free
(the paper's ~22 % subset), with their share of the covered points; `chance`: the DF
metrics of the constant prediction of the training-set mean GT distance
(`calibrate.chance_mean`); `zero`: the DF metrics of predicting 0 everywhere (all
blocked: the GT DF is 0 at most points of the square in the built-in homes, so this is
the bar to beat); `all_free`: the floorplan metrics of calling every covered point free
(the IoU to beat).

Supervised baseline (task 'supervised', Table 1 "Supervised"). Per frame the model's
`floorplan_logits` (B, n, n), n = model.out_size, which must equal the evaluation grid
`grid` (`EvalError` otherwise: the model has no geometry of its own, its cells are the
`eval_grid(out_size)` cells it was trained on); P(free) = `baselines.supervised_prob_free`;
floorplan and DF as for a free-space model (`score.binary_decode`, the model predicts
every cell of the square, covered or not), both thresholds chosen on val. Scored like
the remote models: covered points only, the same metrics, occluded_free and chance;
headings = 1. Depth networks (task 'depth', "Predicted depthmap"): the simulated
depthmap's rule on the predicted depth (`score.depth_decode`), scored the same way.

Egocentric models (task 'egocentric'). Per frame the GT is the DF at the camera,
`scene.core.distance_at(scene, pose_xy)`; classification: DF = 0.25 m x the first t at
which the maximum over the 3 next actions of the cumulative probability reaches epsilon
(`df_from_distribution` with A = 3; epsilon chosen on val); regression: 0.25 m x the
minimum over actions of the decoded steps. Metrics: MAE, RMSE, within 0.25 m,
overestimate; chance = the mean DF at the camera over `calibrate.CHANCE_FRAMES` train
frames.

`val_probe` is the training-time version: the same decoding on a fixed set of val
frames. The simulated-depthmap baseline is `depthmap.evaluate_depthmap`, tables
`tables.format_table`. The names callers imported from this module before it was split
(the calibration constants, `eval_frames`, `load_split_data`, `SplitData`, `EvalError`,
`EVAL_DIR`, `evaluate_depthmap`, `format_table`, ...: `__all__`) are importable from
here still, except `load_run`: callers and tests reach it as `runs.load_run`, the one
place to replace it.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, NamedTuple

import jax

from . import domain, runs
from .calibrate import (
    CALIBRATION_VERSION,
    CHANCE_FRAMES,
    DEPTH_REL_TOLS,
    DF_THRESHOLDS,
    EPS_CANDIDATES,
    FLOORPLAN_EPS,
    P_DF_THRESHOLDS,
    P_THRESHOLDS,
    calibrate,
    calibration_settings,
    gt_distance_sum,
    run_calibration,
)
from .decode import STEP
from .depthmap import DEPTHMAP_METHOD, depthmap_frame, evaluate_depthmap
from .frames import EVAL_BATCH, SplitData, eval_frames, load_split_data
from .infer import QUERY_CHUNK, RemoteSetup, grid_inputs, infer_batches, model_outputs, num_headings
from .metrics import DEFAULT_WITHIN
from .runs import (
    CALIBRATION_FILE,
    EVAL_DIR,
    EvalError,
    check_positive,
    check_split,
    run_variables,
    write_json,
)
from .score import Totals, binary_decode, depth_decode, ego_score_fn, score_fn, score_params
from .tables import format_table

__all__ = [
    "evaluate_run", "current_result", "val_probe", "PROBE_FRAMES", "PROBE_GRID",
    "SUPERVISED_METHOD",
    "PREDICTED_DEPTH_METHOD",
    # at home in the modules of the steps (module docstring)
    "CALIBRATION_VERSION", "CHANCE_FRAMES", "DEPTH_REL_TOLS", "DF_THRESHOLDS",
    "EPS_CANDIDATES", "FLOORPLAN_EPS", "P_DF_THRESHOLDS", "P_THRESHOLDS",
    "DEPTHMAP_METHOD", "depthmap_frame", "evaluate_depthmap", "EVAL_BATCH", "SplitData",
    "eval_frames", "load_split_data", "QUERY_CHUNK", "RemoteSetup", "grid_inputs",
    "model_outputs", "CALIBRATION_FILE", "EVAL_DIR", "EvalError", "binary_decode",
    "depth_decode", "format_table",
]

SUPERVISED_METHOD = "Supervised"
PREDICTED_DEPTH_METHOD = "Predicted depthmap"
TASKS = ("remote", "egocentric", "supervised", "depth")


class _ChoiceData(NamedTuple):
    """The datasets of an evaluation: the test data's manifest, whether it is foreign to
    the run, and the dataset the choices are made on (`domain.choice_data`)."""
    manifest: dict
    foreign: bool
    cal_dir: Path
    own: dict | None
    suffix: str


def _grid_and_headings(config, split, frames, grid, headings):
    """(n, A) of an evaluation of `config`'s run, after checking the arguments."""
    if grid is None:  # the supervised model's own grid, else the paper's 64 x 64
        grid = config.model_config().out_size if config.task == "supervised" else 64
    if config.task not in TASKS:
        raise EvalError(f"evaluating task {config.task!r} is not supported (remote, "
                        f"egocentric, supervised and depth runs are)")
    check_split(split)
    check_positive(frames=frames, grid=grid, headings=headings)
    n = int(grid)
    A = num_headings(config, headings) if config.task != "egocentric" else 3
    if config.task == "supervised":
        out_size = int(config.model_config().out_size)
        if out_size != n:
            raise EvalError(f"the supervised model predicts a {out_size} x {out_size} "
                            f"floorplan; evaluate it with grid={out_size} (got grid={n})")
    return n, A


def _choice_data(workdir, data_dir, calibration_data, config, record) -> _ChoiceData:
    """The `_ChoiceData` of evaluating the run in `workdir` on `data_dir`; `EvalError` if
    the choice data cannot be found or the data does not fit the run."""
    from crjax.datasets.dataset import load_manifest

    from ..train.loop import trained_on

    manifest = load_manifest(data_dir)
    foreign = domain.foreign(manifest, record)
    try:
        cal_dir, own, suffix = domain.choice_data(workdir, data_dir, calibration_data,
                                                  manifest, record, trained_on(workdir))
    except ValueError as e:
        raise EvalError(str(e)) from None
    why = domain.incompatibility(manifest, own, config)
    if why:
        raise EvalError(f"cannot evaluate {workdir} on {data_dir}: {why}")
    return _ChoiceData(manifest, foreign, cal_dir, own, suffix)


def _score_split(config, variables, data_dir, split, n, A, frames, seed, cal, outputs_fn,
                 progress):
    """(the evaluated frames, `Totals.result`) of the model on `split` of `data_dir`,
    decoded with the calibration `cal`."""
    cp = score_params(cal)
    chance = float(cal["chance"]["train_mean"])
    data = load_split_data(data_dir, split)
    tf = eval_frames(data.shape, frames, seed, split)
    on_grid = config.task != "egocentric"
    tot = Totals(n if on_grid else None)
    score = score_fn(config, n) if on_grid else ego_score_fn(config)
    for out, valid in infer_batches(config, variables, data, tf, n, A, outputs_fn,
                                    f"eval ({split})", progress):
        if on_grid:
            m, o, c, z, pf = score(out["summary"], out["gt_distance"], out["gt_free"],
                                   out["covered"], out["occluded"], valid, cp, chance)
            tot.add(valid, m, c, z, pf, occ=o)
        else:
            tot.add(valid, *score(out["summary"], out["gt_distance"], valid, cp["epsilon"],
                                  chance))
    return tf, tot.result(chance)


def _result(workdir, config, record, step, split, seed, tf, scored, cal, reused,
            where: _ChoiceData, n, A) -> dict:
    """The result dict of `evaluate_run` (its docstring)."""
    res = {"run": str(workdir), "task": config.task, "loss": config.loss, "step": step,
           "split": split, "frames": int(len(tf)), "seed": int(seed), **scored,
           "calibration": {**{k: v for k, v in cal.items() if k != "chance"},
                           "reused": reused},
           "dataset_fingerprint": where.manifest.get("fingerprint"),
           "trained_fingerprint": record.get("dataset_fingerprint"),
           "calibration_data": str(where.cal_dir), "foreign": where.foreign,
           "within_m": DEFAULT_WITHIN, "step_m": STEP}
    if config.task == "supervised":
        res["method"] = SUPERVISED_METHOD
    if config.task == "depth":
        res["method"] = PREDICTED_DEPTH_METHOD
    if config.task != "egocentric":
        res.update(grid=n, headings=A)
    else:
        res.update(points=int(len(tf)))
    return res


def evaluate_run(workdir, data_dir, *, split: str = "test", frames: int = 256,
                 grid: int | None = None,
                 headings: int = 32, seed: int = 0, recalibrate: bool = False,
                 progress: bool = True, outputs_fn: Callable | None = None,
                 calibration_data=None) -> dict:
    """Evaluate the latest checkpoint of the run in `workdir` on `split` of the dataset at
    `data_dir` (see the module docstring). calibration_data: the run's own training
    dataset, whose val and train splits make the decoding choices and the chance constant
    when `data_dir` is another one (`evaluate.domain`: cross-domain; default: where the
    run found it; `data_dir` itself: that dataset's own splits). outputs_fn: the outputs
    hook (`infer`), default the model. Returns a dict:
      run, task, loss, step, split, frames, grid, headings (used), seed; method
        ("Supervised" / "Predicted depthmap", supervised / depth runs only);
      metrics: mae, rmse, within, overestimate, count (points) and, remote and
        supervised, iou (mean per-frame), pooled_iou, precision, recall, iou_frames;
      occluded_free (remote, supervised): mae, rmse, within, overestimate, count, share
        (of the covered points);
      chance: train_mean (m) and the DF metrics of predicting it; zero: the DF metrics
        of predicting 0 everywhere; all_free (grid models): iou, pooled_iou, precision,
        recall of the floorplan that calls every covered point free;
      per_frame: per evaluated frame (in `eval_frames` order): abs_err, the sum of |DF
        error| (m), count, the number of scored points, zero_abs_err / chance_abs_err,
        the same sums of predicting 0 / the chance constant, and on a grid iou /
        all_free_iou, the frame's floorplan IoU and that of calling every point free
        (None where undefined); egocentric: over, 1 where the DF is overestimated. For
        paired comparisons on the same frames (`metrics.paired_bootstrap_mae`,
        `metrics.paired_bootstrap_ratio`);
      calibration: epsilon / threshold and their validation scores, reused (bool);
      covered_fraction (remote, supervised: covered / all grid points of the test
        frames), points;
      dataset_fingerprint, trained_fingerprint, calibration_data (the dataset the
      choices were made on), foreign (data_dir is not the run's training dataset).
    Also written to workdir/eval/<split>_metrics.json (cross-domain, choices from the
    run's own data: <split>_metrics@<name>_choices@<own name>.json, `domain.suffix`)."""
    workdir = Path(workdir)
    config, state, record = runs.load_run(workdir)
    n, A = _grid_and_headings(config, split, frames, grid, headings)
    where = _choice_data(workdir, data_dir, calibration_data, config, record)
    outputs_fn = outputs_fn or model_outputs
    variables = run_variables(state)
    step = int(jax.device_get(state.step))
    settings = calibration_settings(config, step, n, A, frames, seed,
                                    (where.own or where.manifest).get("fingerprint"))
    cal, reused = run_calibration(workdir, config, variables, settings, where.cal_dir,
                                  outputs_fn, recalibrate, progress)
    tf, scored = _score_split(config, variables, data_dir, split, n, A, frames, seed, cal,
                              outputs_fn, progress)
    res = _result(workdir, config, record, step, split, seed, tf, scored, cal, reused,
                  where, n, A)
    write_json(workdir / EVAL_DIR / f"{split}_metrics{where.suffix}.json", res)
    return res


def current_result(res: dict, frames: int | None = None, grid: int | None = None) -> bool:
    """True if an `evaluate_run` result was made under the current calibration rules, carries
    the per-frame errors the trend statements' intervals need and, where given, was made
    on `frames` test frames and (for grid models) the `grid` the suite scores on (an
    evaluation made elsewhere, e.g. by `crjax breakdown` calibrating a run on its own
    grid, is redone rather than mixed into the tables)."""
    settings = (res.get("calibration") or {}).get("settings") or {}
    if frames is not None and res.get("frames") != frames:
        return False
    if grid is not None and "grid" in res and res["grid"] != grid:
        return False
    return (settings.get("version") == CALIBRATION_VERSION
            and "zero_abs_err" in (res.get("per_frame") or {}))


PROBE_FRAMES, PROBE_GRID = 64, 32
"""`val_probe`'s default val frames and evaluation grid."""


def val_probe(config, data_dir, *, frames: int = PROBE_FRAMES, grid: int = PROBE_GRID,
              headings: int = 32, seed: int = 0) -> Callable:
    """A learning-curve probe for `train.train_and_evaluate(..., probe=...)`: fn(state) ->
    {"df_mae", "df_zero_mae"} (+ "iou" for grid models) of the model in `state` on a
    fixed set of `frames` val frames (`eval_frames(..., seed, "val")`), decoded on a
    `grid` x `grid` grid with `headings` headings exactly as `evaluate_run` decodes, with
    its decoding choices (epsilon, thresholds) made on these same frames (so the numbers
    are slightly optimistic, equally at every step). df_zero_mae: predicting 0 on the same
    points. The val split is loaded once, when the probe is made."""
    val = load_split_data(data_dir, "val")
    ego = config.task == "egocentric"
    n = int(config.model_config().out_size) if config.task == "supervised" else int(grid)
    A = 3 if ego else num_headings(config, headings)
    vf = eval_frames(val.shape, frames, seed, "val")
    total, count = gt_distance_sum(config.camera, config.replay_config(), ego, val, vf, n)
    zero = total / max(count, 1)

    def probe(state) -> dict:
        cal = calibrate(config, run_variables(state), val, n, A, frames, seed, model_outputs,
                        False)
        out = {"df_mae": cal["val_mae"], "df_zero_mae": zero}
        if "val_iou" in cal:
            out["iou"] = cal["val_iou"]
        return out

    return probe
