"""The simulated-depthmap baseline (Table 1 "Simulated depthmap") evaluated like a run:
no model and no calibration.

Per frame the ground-truth depth is rendered with the given camera at the true pose and
`baselines.depthmap_free` gives the floorplan and DF on the grid (pixels and depths of
the grid points from `grid.project_grid`, as for the remote models; see `baselines` for
the method): `depthmap_frame`. `evaluate_depthmap` scores it with the same frames
(`frames.eval_frames` of the same split, frames and seed), points (covered),
accumulator (`score.Totals`) and keys as `run.evaluate_run` results, so rows of one
table share frames.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import jax

from crjax.datasets.grid import eval_grid, frame_targets, grid_cell

from ..scene.core import DEFAULT_AGENT_RADIUS, index_scene
from ..train.memo import cached
from .baselines import depthmap_free
from .calibrate import chance_mean
from .decode import STEP
from .frames import EVAL_BATCH, batches, eval_frames, load_split_data, progress_bar
from .infer import project
from .metrics import DEFAULT_WITHIN
from .runs import EvalError, check_positive, check_split, write_json
from .score import Totals, grid_sums

DEPTHMAP_METHOD = "Simulated depthmap"


def depthmap_frame(scene, pose, camera, replay, n: int, render=None,
                   radius: float = DEFAULT_AGENT_RADIUS) -> dict:
    """The simulated-depthmap baseline and the ground truth on one frame (pure; camera,
    replay (a `ReplayConfig`) and n static): the frame's depth rendered with `camera` at
    `pose` (render: a `render.make_renderer(camera)` function, default the cached one),
    `baselines.depthmap_free` on the `eval_grid(n, replay)` points projected with
    `grid.project_grid`. Returns dict(df, free, observed_free, gt_distance, gt_free,
    covered, occluded), each (n, n)."""
    from ..render import cached_renderer

    render = render or cached_renderer(camera)
    grid = eval_grid(n, replay)
    g_pix, g_depth, g_cov = project(grid, camera)
    out = render(scene, pose)
    dm = depthmap_free(out.depth, camera, g_pix, g_depth, radius,
                       cell=grid_cell(n, replay))
    t = frame_targets(scene, pose, camera, grid, out.depth, radius=radius)
    return dict(df=dm["df"], free=dm["free"], observed_free=dm["observed_free"],
                gt_distance=t["gt_distance"], gt_free=t["gt_free"], covered=g_cov,
                occluded=t["occluded"] & g_cov)


@cached
def depthmap_fn(camera, rc, n: int, B: int):
    """jit fn(scenes, pose, frames (B,3), valid (B,), chance) -> `score.grid_sums` of a
    batch of the baseline (`depthmap_frame` with the cached renderer)."""
    from ..render import cached_renderer

    render = cached_renderer(camera)

    def fn(scenes, pose, frames, valid, chance):
        def one(f):
            return depthmap_frame(index_scene(scenes, f[0]), pose[f[0], f[1], f[2]],
                                  camera, rc, n, render)

        d = jax.vmap(one)(frames)
        return grid_sums(d["df"], d["free"], d["gt_distance"], d["gt_free"],
                         d["covered"], d["occluded"], valid, chance, n)

    return jax.jit(fn)


def _geometry(camera, replay):
    """(CameraConfig, ReplayConfig) of evaluate_depthmap's camera and replay arguments
    (configs or dicts; replay None: `train.config.REMOTE_REPLAY`)."""
    from crjax.datasets.replay import ReplayConfig

    from ..config import CameraConfig, ConfigError
    from ..train.config import REMOTE_REPLAY

    try:
        if isinstance(camera, dict):
            camera = CameraConfig(**camera)
        if replay is None:
            replay = dict(REMOTE_REPLAY)
        if isinstance(replay, dict):
            replay = ReplayConfig(**replay)
    except (TypeError, ConfigError) as e:
        raise EvalError(f"bad depthmap camera / replay settings: {e}") from None
    if not isinstance(camera, CameraConfig):
        raise EvalError(f"camera must be a CameraConfig or dict (got {camera!r})")
    if not isinstance(replay, ReplayConfig):
        raise EvalError(f"replay must be a ReplayConfig or dict (got {replay!r})")
    return camera, replay


def evaluate_depthmap(data_dir, *, camera, replay=None, split: str = "test",
                      frames: int = 256, grid: int = 64, seed: int = 0, out=None,
                      progress: bool = True, chance_data=None) -> dict:
    """Evaluate the analytical "Simulated depthmap" baseline (module docstring) on `split`
    of the dataset at `data_dir`: no model, no calibration.

    camera: `CameraConfig` (or its dict) the depth is rendered with: the evaluated
    runs' camera geometry (hfov, height, pitch, so the grid's coverage matches), at the
    resolution the depth sensor is meant to have (the paper's simulator: 256 x 256).
    replay: `ReplayConfig` or dict, the evaluation square (default the remote runs'
    `train.config.REMOTE_REPLAY`, as their TrainConfig default). frames, grid, seed: as
    `evaluate_run` (the same `eval_frames`, so the rows of one table share frames).
    The chance baseline is measured on the train split as in `evaluate_run`, of
    `chance_data` (default `data_dir`; another dataset's: the one the runs it stands
    beside were trained on, `paper_domain`).
    out: optional JSON path the result is written to (atomically).

    Returns the keys of an `evaluate_run` result of a grid model: run (None), method
    ("Simulated depthmap"), task ("depthmap"), loss, step (None), split, frames, seed,
    grid, metrics (mae, rmse, within, overestimate, count, iou, pooled_iou, precision,
    recall, iou_frames), occluded_free, chance, calibration (None), points,
    covered_fraction, dataset_fingerprint, within_m, step_m, camera, replay."""
    from crjax.datasets.dataset import load_manifest

    camera, replay = _geometry(camera, replay)
    check_split(split)
    check_positive(frames=frames, grid=grid)
    n = int(grid)
    manifest = load_manifest(data_dir)
    chance_cal = chance_mean(camera, replay, False,
                             data_dir if chance_data is None else chance_data, n, seed,
                             progress)
    chance = float(chance_cal["train_mean"])

    data = load_split_data(data_dir, split)
    tf = eval_frames(data.shape, frames, seed, split)
    fn = depthmap_fn(camera, replay, n, EVAL_BATCH)
    tot = Totals(n)
    with progress_bar(len(tf), f"depthmap ({split})", progress) as bar:
        for f, valid in batches(tf, EVAL_BATCH):
            m, o, c, z, pf = fn(data.scenes, data.pose, f, valid, chance)
            tot.add(valid, m, c, z, pf, occ=o)
            bar.update(int(valid.sum()))
    res = {"run": None, "method": DEPTHMAP_METHOD, "task": "depthmap", "loss": None,
           "step": None, "split": split, "frames": int(len(tf)), "seed": int(seed),
           "grid": n, **tot.result(chance),
           "chance_info": chance_cal, "calibration": None,
           "dataset_fingerprint": manifest.get("fingerprint"),
           "within_m": DEFAULT_WITHIN, "step_m": STEP,
           "camera": dataclasses.asdict(camera), "replay": dataclasses.asdict(replay)}
    if out is not None:
        write_json(Path(out), res)
    return res
