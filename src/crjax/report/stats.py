"""Scene statistics of a dataset on the evaluation square (`crjax stats DATA`).

    from crjax.report import stats
    s = stats.dataset_stats("data")          # {split: {...}} over the evaluation frames
    print(stats.format_table(s))
    stats.histogram_png(s, "df_hist.png")

What a split's numbers mean. The frames are `evaluate.run.eval_frames(shape, frames, seed,
split)` (the very frames `crjax eval` scores with the same frames and seed); each is
rendered with the remote camera (default `train.config.REMOTE_CAMERA`) at its true pose,
and its ground truth is taken on the n x n evaluation grid of the square
(`evaluate.grid.frame_targets`, default 64 x 64 on the 4 m x 4 m square from 1.5 m
ahead). Over all covered points (projecting inside the image) of all frames:

- free: share of points navigable for the agent (gt_free);
- df0: share with ground-truth DF = 0 (not navigable);
- mean_df: mean ground-truth DF (m); this is also the MAE of predicting 0 everywhere
  (zero_mae);
- chance_mae: MAE (m) of predicting the chance constant: the mean DF over the covered
  points of `evaluate.run.CHANCE_FRAMES` train frames (the chance baseline `crjax eval`
  reports); the split's own mean where the dataset has no train split;
- occluded_free: share of points that are free and occluded in the rendered view (the
  paper's "occluded and free" subset, about 22 % on Gibson);
- visible_free: share of the free points that are visible (not occluded);
- depthmap_mae: DF MAE (m) of the simulated-depthmap baseline on these points (the
  visible floor exactly, everything unseen blocked, DF by distance transform:
  `evaluate.run.depthmap_frame`, as `crjax eval`'s depthmap evaluation), and
  depthmap_chance = depthmap_mae / chance_mae: how much of the square's DF the view
  shows (no learning involved);
- hist: counts of the DF in bins of `HIST_BIN` m (the PNG plots them as shares).

The paper's Gibson figures (`GIBSON`) are printed beside them: chance MAE 0.32 m,
occluded-and-free about 22 % and the simulated depthmap's DF MAE 0.09 m (so 0.28 x
chance); it reports nothing else of these.
"""
from __future__ import annotations

import functools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

HIST_BIN = 0.125
HIST_MAX = 4.0
DEFAULT_FRAMES = 256
GIBSON = {"chance_mae": 0.32, "occluded_free": 0.22, "depthmap_mae": 0.09,
          "depthmap_chance": 0.09 / 0.32}
"""The paper's published figures for Gibson (final version): chance MAE, occluded-free
share, the simulated depthmap's DF MAE (Table 1) and its ratio to chance."""
FIELDS = (("free", "free share", "{:.3f}"), ("df0", "DF = 0 share", "{:.3f}"),
          ("mean_df", "mean DF (m)", "{:.3f}"), ("chance_mae", "chance MAE (m)", "{:.3f}"),
          ("zero_mae", "all-zero MAE (m)", "{:.3f}"),
          ("occluded_free", "occluded & free share", "{:.3f}"),
          ("visible_free", "visible share of free", "{:.3f}"),
          ("depthmap_mae", "depthmap DF MAE (m)", "{:.3f}"),
          ("depthmap_chance", "depthmap MAE / chance MAE", "{:.3f}"),
          ("frames", "frames", "{:d}"), ("points", "points", "{:d}"))


@functools.lru_cache(maxsize=8)
def _frame_fn(camera, replay, n: int):
    """jit fn(scenes, pose, frames (B, 3)) -> per-frame (covered, gt_distance, gt_free,
    occluded, depthmap df), each (B, n, n); covered is pose independent, as `crjax eval`
    scores."""
    from crjax.evaluate.depthmap import depthmap_frame
    from crjax.render import cached_renderer
    from crjax.scene.core import index_scene

    render = cached_renderer(camera)

    def one(scenes, pose, f):
        d = depthmap_frame(index_scene(scenes, f[0]), pose[f[0], f[1], f[2]], camera,
                           replay, n, render)
        return d["covered"], d["gt_distance"], d["gt_free"], d["occluded"], d["df"]

    return jax.jit(lambda s, p, fr: jax.vmap(lambda f: one(s, p, f))(fr))


def split_points(data, frames, camera, replay, n: int = 64, batch: int = 16):
    """The covered points of `frames` ((F, 3) (scene, walk, step)) of `data` (an
    `evaluate.run.SplitData`): (gt_distance (P,) m, gt_free (P,) bool, occluded (P,)
    bool, depthmap_df (P,) m), rendered with `camera` on the n x n grid of `replay`'s
    square."""
    fn = _frame_fn(camera, replay, n)
    out = [], [], [], []
    for k in range(0, len(frames), batch):
        f = frames[k:k + batch]
        m = len(f)
        if m < batch:  # pad to one compiled shape
            f = np.concatenate([f, np.repeat(f[:1], batch - m, 0)])
        cov, *rest = jax.device_get(fn(data.scenes, data.pose, jnp.asarray(f)))
        cov = cov[:m]
        for lst, x in zip(out, (r[:m] for r in rest), strict=True):
            lst.append(np.asarray(x)[cov])
    return tuple(np.concatenate(x) if x else np.zeros(0) for x in out)


def point_stats(dist, free, occluded, chance_mean: float, depthmap_df=None) -> dict:
    """The statistics of one split from its covered points (module docstring).
    dist (P,) m, free (P,) bool, occluded (P,) bool; chance_mean: the chance constant (m);
    depthmap_df: optional (P,) m, the simulated depthmap's DF at the same points."""
    dist = np.asarray(dist, np.float64)
    free, occluded = np.asarray(free, bool), np.asarray(occluded, bool)
    if dist.size == 0:
        raise ValueError("no covered points to take statistics of")
    bins = np.arange(0.0, HIST_MAX + HIST_BIN / 2, HIST_BIN)
    hist, _ = np.histogram(np.clip(dist, 0.0, HIST_MAX - 1e-9), bins=bins)
    n_free = int(free.sum())
    chance_mae = float(np.mean(np.abs(dist - chance_mean)))
    dm = {} if depthmap_df is None else {
        "depthmap_mae": float(np.mean(np.abs(np.asarray(depthmap_df, np.float64) - dist)))}
    if dm and chance_mae > 0:
        dm["depthmap_chance"] = dm["depthmap_mae"] / chance_mae
    return {**dm, "free": float(free.mean()), "df0": float(np.mean(dist <= 0.0)),
            "mean_df": float(dist.mean()), "chance_mean": float(chance_mean),
            "chance_mae": chance_mae,
            "zero_mae": float(dist.mean()),
            "occluded_free": float(np.mean(free & occluded)),
            "visible_free": float(np.sum(free & ~occluded) / n_free) if n_free else float("nan"),
            "points": int(dist.size), "hist": [int(h) for h in hist],
            "hist_bin": HIST_BIN}


def dataset_stats(data_dir, *, splits=None, frames: int = DEFAULT_FRAMES, seed: int = 0,
                  camera=None, replay=None, n: int = 64, progress: bool = True) -> dict:
    """{split: statistics} of the dataset at `data_dir` (module docstring). splits:
    default every split the dataset has, in train/val/test order. camera / replay: a
    `CameraConfig` and a `ReplayConfig` (default the remote models' camera and square);
    n: the grid side. Raises `DatasetError` for a missing dataset or split."""
    from crjax.datasets.dataset import DatasetError, load_manifest
    from crjax.datasets.replay import ReplayConfig
    from crjax.evaluate.calibrate import CHANCE_FRAMES
    from crjax.evaluate.frames import eval_frames, load_split_data
    from crjax.train.config import REMOTE_CAMERA, REMOTE_REPLAY

    camera = REMOTE_CAMERA if camera is None else camera
    replay = ReplayConfig(**REMOTE_REPLAY) if replay is None else replay
    m = load_manifest(data_dir)
    have = [s for s in ("train", "val", "test") if s in m["splits"]
            and m["splits"][s]["num_scenes"] > 0]
    splits = have if splits is None else list(splits)
    for s in splits:
        if s not in have:
            raise DatasetError(f"{data_dir}: no split {s!r} with scenes; it has "
                               f"{', '.join(have) or 'none'}")
    say = (lambda msg: print(msg, flush=True)) if progress else (lambda msg: None)
    cache, chance = {}, None
    if "train" in have:
        say("stats: train (chance constant)")
        data = load_split_data(data_dir, "train")
        pts = split_points(data, eval_frames(data.shape, CHANCE_FRAMES, seed, "train"),
                           camera, replay, n)
        chance = float(pts[0].mean())
        if frames == CHANCE_FRAMES:
            cache["train"] = pts
    out = {}
    for s in splits:
        if s not in cache:
            say(f"stats: {s}")
            data = load_split_data(data_dir, s)
            fr = eval_frames(data.shape, frames, seed, s)
            cache[s] = split_points(data, fr, camera, replay, n)
        d, f, o, dm = cache[s]
        out[s] = point_stats(d, f, o, chance if chance is not None else float(d.mean()), dm)
        out[s]["frames"] = int(min(frames, int(np.prod(load_split_shape(m, s)))))
    return out


def load_split_shape(manifest: dict, split: str) -> tuple[int, int, int]:
    """(scenes, walks, steps) of a split from the dataset's manifest."""
    return (int(manifest["splits"][split]["num_scenes"]), int(manifest["walks_per_scene"]),
            int(manifest["steps"]))


def format_table(stats: dict, *, reference: dict | None = GIBSON,
                 ref_name: str = "Gibson (paper)") -> str:
    """A Markdown table of {column name: one split's statistics} (e.g. `dataset_stats`'
    output, or columns gathered from several datasets): one row per statistic, the
    paper's figures beside."""
    cols = list(stats.items())
    head = "| statistic | " + " | ".join(c for c, _ in cols)
    head += f" | {ref_name} |" if reference is not None else " |"
    sep = "|---" * (len(cols) + 1 + (reference is not None)) + "|"
    rows = [head, sep]
    for key, label, fmt in FIELDS:
        vals = [fmt.format(s[key]) if key in s else "-" for _, s in cols]
        ref = [] if reference is None else [f"{reference[key]:.2f}" if key in reference else "-"]
        rows.append("| " + " | ".join([label] + vals + ref) + " |")
    return "\n".join(rows) + "\n"


def histogram_png(stats: dict, path) -> str:
    """The DF histograms of the splits in `stats` (shares of covered points per bin) as a PNG."""
    from crjax.report.plots import new_figure, save_png

    fig = new_figure(6.0, 3.4)
    ax = fig.add_subplot(1, 1, 1)
    for name, s in stats.items():
        h = np.asarray(s["hist"], np.float64)
        edges = np.arange(len(h) + 1) * s["hist_bin"]
        ax.stairs(h / max(h.sum(), 1.0), edges, label=f"{name} (mean {s['mean_df']:.2f} m)")
    ax.set_yscale("log")
    ax.set_xlabel("ground-truth distance function (m)")
    ax.set_ylabel("share of covered points")
    ax.set_title("DF on the evaluation square")
    ax.legend(fontsize=8)
    return save_png(fig, path, 110)


def write(stats: dict, out_dir) -> dict:
    """Write stats.json, stats.md and df_hist.png into `out_dir` (atomically each);
    returns {name: path}."""
    from crjax.atomic import atomic_write_bytes

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "stats.json", "md": out / "stats.md", "png": out / "df_hist.png"}
    atomic_write_bytes(paths["json"], (json.dumps(stats, indent=1) + "\n").encode())
    atomic_write_bytes(paths["md"], format_table(stats).encode())
    histogram_png(stats, paths["png"])
    return {k: str(v) for k, v in paths.items()}
