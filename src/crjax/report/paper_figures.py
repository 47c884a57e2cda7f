"""The topography stage and the figures of `crjax paper` (Figs. 2-7, PNG in report/).

Each output is skipped when it already exists (the suite resumes)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from crjax.atomic import atomic_write_bytes

FIG_HEADINGS_DEG = (90.0, 45.0, 0.0, -45.0, -90.0)


def _plain(obj):
    """JSON-able copy without arrays (images) of a topography result."""
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items() if k not in ("queries", "point_data")}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(float(obj)) else float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def topography_stage(out: Path, data: dict, frames: int, progress: bool) -> dict | None:
    from crjax.evaluate.topo_eval import topography
    from crjax.report import figures

    rep = out / "report"
    f = rep / "topography.json"
    if f.is_file():
        old = json.loads(f.read_text())
        if old.get("balanced"):  # made with the current (type-balanced) protocol
            return old
    run = out / "runs" / "cls"
    if not (run / "final.json").is_file():
        return None
    # 64 frames: open space is rare in furnished homes (3 points in 32 test frames)
    res = topography(run, data["noise"], frames=min(frames, 64), points_per_frame=16)
    if res.get("queries"):
        qs = [dict(q, label=f"{q['type']}") for q in res["queries"]]
        for q in qs:
            q["neighbours"] = [dict(n, label=n["type"]) for n in q["neighbours"]]
        figures.fig6_neighbours(qs, rep / "fig6_neighbours.png")
    plain = _plain(res)
    atomic_write_bytes(f, (json.dumps(plain, indent=1, sort_keys=True) + "\n").encode())
    return plain


def _nearest(headings: np.ndarray, degs) -> list[int]:
    h = np.degrees(np.asarray(headings))
    return sorted({int(np.argmin(np.abs((h - d + 180) % 360 - 180))) for d in degs},
                  key=lambda i: -h[i])


def figures_stage(out: Path, data: dict, results: dict, progress: bool) -> list[str]:
    from crjax.evaluate import run as run_mod
    from crjax.evaluate.predict import predict_remote
    from crjax.report import figures
    from crjax.train.config import TrainConfig

    rep = out / "report"
    made = []
    p = rep / "fig2_gridworld.png"
    if not p.is_file():
        figures.figure_2(p)
    made.append(str(p))
    runs = out / "runs"
    test = run_mod.load_split_data(data["noise"], "test")
    fr = run_mod.eval_frames(test.shape, 3, 7, "test")
    cls_ok = (runs / "cls" / "final.json").is_file()
    if cls_ok:
        cfg = TrainConfig.from_dict(
            json.loads((runs / "cls" / "config.json").read_text())["config"])
        rc = cfg.replay_config()
        pred = predict_remote(runs / "cls", data["noise"], fr)
        hs = pred["headings"]
        idx = _nearest(hs, FIG_HEADINGS_DEG)
        p = rep / "fig3_collision_maps.png"
        if not p.is_file():
            # per heading, the first t whose cumulative collision probability reaches the
            # floorplan's epsilon (the DF's is small, about 0.1, and gives t = 0 nearly
            # everywhere), on the navigable floor of the frame
            from crjax.evaluate.decode import first_step

            fe = float(pred["floorplan_epsilon"])
            fs = np.moveaxis(np.asarray(first_step(pred["probs"][0][..., None, :], fe)), -1, 0)
            figures.fig3_collision_maps(fs[idx], hs[idx], pred["gt_free"][0],
                                        pred["covered"], p, square_near=rc.square_near,
                                        square_size=rc.square_size, image=pred["image"][0],
                                        title=f"first step t with P(collision within t) >= "
                                              f"{fe:.2f}, navigable floor (classification, "
                                              f"trained with noise)")
        made.append(str(p))
        p = rep / "fig4_distance_functions.png"
        if not p.is_file():
            other = None
            if (runs / "cls_nonoise" / "final.json").is_file():
                other = predict_remote(runs / "cls_nonoise", data["noise"], fr)
            rows = []
            for j in range(len(fr)):
                preds = {"trained with noise": pred["df"][j]}
                if other is not None:
                    preds["trained without noise"] = other["df"][j]
                rows.append({"image": pred["image"][j], "gt": pred["gt"][j],
                             "covered": pred["covered"], "pred": preds})
            figures.fig4_distance_functions(rows, p, square_near=rc.square_near,
                                            square_size=rc.square_size)
        made.append(str(p))
        p = rep / "fig5_distributions.png"
        if not p.is_file():
            gt = np.where(pred["covered"] & pred["gt_free"][0], pred["gt"][0], np.nan)
            if np.isfinite(gt).any():
                qs = np.nanquantile(gt, [0.05, 0.35, 0.65, 0.98])
                cells = []
                for q in qs:
                    r, c = np.unravel_index(np.nanargmin(np.abs(gt - q)), gt.shape)
                    cells.append((r, c))
                probs = np.stack([pred["probs"][0, r, c] for r, c in cells])
                titles = [f"GT distance {gt[r, c]:.2f} m" for r, c in cells]
                figures.fig5_distributions(probs, titles, p, hs)
        if p.is_file():
            made.append(str(p))
    if (rep / "fig6_neighbours.png").is_file():
        made.append(str(rep / "fig6_neighbours.png"))
    if (runs / "ego_cls" / "final.json").is_file():
        made.append(_ego_figure(runs / "ego_cls", data["ego"], rep / "fig7_egocentric.png"))
    if (runs / "ego_echo_cls" / "final.json").is_file():
        made.append(echo_figure(runs / "ego_echo_cls", data["ego"],
                                 rep / "fig_echolocation.png"))
    return made


def _ego_figure(run: Path, ego_data: Path, path: Path) -> str:
    """Fig. 7, the vision model's predictions on eight egocentric test frames, unless
    drawn already."""
    if not path.is_file():
        from crjax.evaluate import run as run_mod
        from crjax.evaluate.predict import predict_egocentric
        from crjax.report import figures

        ego = run_mod.load_split_data(ego_data, "test")
        e = predict_egocentric(run, ego_data, run_mod.eval_frames(ego.shape, 8, 7, "test"))
        figures.fig7_egocentric(e["image"], e["probs"], e["gt"], e["df_pred"], path)
    return str(path)


def echo_figure(run: Path, ego_data: Path, path: Path) -> str:
    """The echo model's predictions on six egocentric test frames beside their frames
    and the spectrograms it heard (`figures.fig_echolocation`), unless drawn already."""
    if path.is_file():
        return str(path)
    from crjax.evaluate import run as run_mod
    from crjax.evaluate.predict import predict_egocentric
    from crjax.report import figures

    ego = run_mod.load_split_data(ego_data, "test")
    e = predict_egocentric(run, ego_data, run_mod.eval_frames(ego.shape, 6, 7, "test"))
    if e["echo"] is None:
        raise ValueError(f"echo_figure: the run in {run} does not hear (model.sensor rgb)")
    return figures.fig_echolocation(e["image"], e["echo"], e["probs"], e["gt"], e["df_pred"],
                                    path)
