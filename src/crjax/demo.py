"""`crjax demo OUT` (`make demo`): the main job in a few minutes on a small dataset.

A small dataset of the built-in homes (default the gibson preset), figures of its
scenes and walks, a short training run of the CPU-scale remote classification model
(`train.config.demo_config`), its evaluation on the test split beside the trivial
baselines, and `predictions.png`: four test frames with the ground-truth DF, the
predicted DF and the predicted floorplan side by side. Everything lands in OUT; a
re-run resumes (the dataset is kept, training continues from its checkpoint).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

PANEL_FRAMES = 4
MIN_FREE_SHARE = 0.2
FIGURE_CANDIDATES = 32
"""The frames shown are the first PANEL_FRAMES of the first FIGURE_CANDIDATES evaluated
test frames in which at least this share of the covered square is free (a frame facing
a wall shows nothing)."""
HEADINGS = 8
"""Headings the demo decodes per point (evaluation and figure; `evaluate_run`'s default
is 32). Decoding the gibson CPU-scale classification run with 1, 8 or 32 headings gave the
same test DF MAE (0.206 m), and 8 make the demo's evaluation about three times cheaper."""


def _scene_label(arrays, i: int) -> str:
    """An imported scene's name, or a procedural home's seed."""
    if "scene_name" in arrays:
        return str(arrays["scene_name"][i])
    return f"seed {int(arrays['scene_seed'][i])}"


def overview_figures(data: Path, out: Path, n_frames: int) -> list[Path]:
    """Top-down walks of up to four scenes per split, and RGB / depth contact sheets of
    walk 0 of the first scene, re-rendered exactly from scene + pose."""
    from crjax.datasets.dataset import (
        SPLIT_NAMES,
        load_manifest,
        load_split,
        render_walks,
        scene_from_arrays,
    )
    from crjax.report import plots

    from .config import WalkConfig

    m = load_manifest(data)
    cfg = WalkConfig.from_dict(m["config"])
    written, loaded = [], {}
    for split in [k for k in SPLIT_NAMES if k in m["splits"]]:
        if m["splits"][split]["num_scenes"] == 0:
            continue
        a = loaded[split] = load_split(data, split)
        k = min(4, len(a["scene_seed"]))
        sub = {key: v[:k] for key, v in a.items()}
        p = out / f"topdown_{split}.png"
        plots.topdown(sub, sub, p, max_walks=3, max_scenes=k,
                      titles=[f"{split} scene {i} ({_scene_label(sub, i)})"
                              for i in range(k)])
        written.append(p)
    first = loaded.get("train") or next(iter(loaded.values()))
    scene = scene_from_arrays(first, 0)
    rgb, depth = render_walks(scene, first["pose"][0, 0], cfg.camera)
    t = first["pose"].shape[2]
    idx = np.unique(np.linspace(0, t - 1, min(n_frames, t)).round().astype(int))
    coll = first["collided"][0, 0]
    titles = [f"t={i}" + (" bump" if coll[i] else "") for i in idx]
    label = "scene " + _scene_label(first, 0)
    p = out / "frames_rgb.png"
    plots.contact_sheet(rgb[idx], p, ncols=8, titles=titles,
                        suptitle=f"{label}, walk 0: RGB, {len(idx)} of {t} steps")
    written.append(p)
    p = out / "frames_depth.png"
    plots.contact_sheet(depth[idx], p, ncols=8, titles=titles, label="depth (m)",
                        suptitle=f"{label}, walk 0: depth")
    written.append(p)
    return written


def prediction_figure(run: Path, data: Path, path: Path, frames: int) -> Path:
    """predictions.png of the trained run (after `evaluate_run`, whose calibration it
    decodes with): the first PANEL_FRAMES of the first FIGURE_CANDIDATES of the `frames`
    evaluated test frames (`eval_frames` subsets are prefixes of one order) with at least
    MIN_FREE_SHARE of the covered square free."""
    from crjax.report.figures import prediction_panels

    from .evaluate.frames import eval_frames, load_split_data
    from .evaluate.predict import predict_remote

    shape = load_split_data(data, "test").shape
    cand = eval_frames(shape, min(frames, FIGURE_CANDIDATES), 0, "test")
    p = predict_remote(run, data, cand, headings=HEADINGS)
    cov = p["covered"]
    share = np.array([p["gt_free"][i][cov].mean() for i in range(len(cand))])
    pick = [i for i in range(len(cand)) if share[i] >= MIN_FREE_SHARE][:PANEL_FRAMES]
    pick = pick or list(range(min(PANEL_FRAMES, len(cand))))
    rows = [dict(image=p["image"][i], gt=p["gt"][i], df=p["df"][i], free=p["free"][i],
                 gt_free=p["gt_free"][i], covered=cov) for i in pick]
    maes = [float(np.abs(p["df"][i] - p["gt"][i])[cov].mean()) for i in pick]
    title = ("test frames " + ", ".join(f"{tuple(int(v) for v in cand[i])} (MAE {e:.2f} m)"
                                        for i, e in zip(pick, maes, strict=True)))
    prediction_panels(rows, path, title=title)
    return path


def verdict(res: dict) -> str:
    """One line: the model's test DF MAE against predicting 0 and the chance baseline."""
    m, z, c = res["metrics"]["mae"], res["zero"]["mae"], res["chance"]["mae"]
    return (f"test DF MAE {m:.3f} m: {100 * (1 - m / z):.0f} % below predicting 0 "
            f"({z:.3f} m), {100 * (1 - m / c):.0f} % below chance ({c:.3f} m); floor IoU "
            f"{res['metrics']['iou']:.3f} vs {res['all_free']['iou']:.3f} for calling "
            f"everything free")
