"""Figures for datasets and walks (matplotlib, Agg; no pyplot state is touched).

    from crjax.report import plots
    plots.contact_sheet(rgb[0, 0, ::16], "frames.png", titles=[f"t={t}" for t in ...])
    plots.topdown(scenes, traj, "walks.png", max_walks=3)

Both functions write their PNG atomically (a temp file in the same directory, then
`os.replace`) and return the path.
"""
from __future__ import annotations

import io
import os
from typing import Any, Mapping, Sequence

import numpy as np

from crjax.atomic import atomic_write_bytes

__all__ = ["contact_sheet", "topdown", "scene_image", "training_curves", "df_curve",
           "new_figure", "save_png"]

_WALK_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#17becf", "#e377c2",
                "#8c564b", "#bcbd22", "#7f7f7f", "#d62728")
_COLLISION_COLOR = "#e8151b"


def new_figure(w: float, h: float):
    """A matplotlib Figure of w x h inches on its own Agg canvas (no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig, path: str | os.PathLike, dpi: int) -> str:
    """Write `fig` as a PNG at `path` atomically (byte-stable metadata); returns the path."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white", bbox_inches="tight",
                pad_inches=0.08, metadata={"Software": None})
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return os.fspath(path)


# ------------------------------------------------------------------ contact sheet
def contact_sheet(frames: Any, path: str | os.PathLike, ncols: int = 8,
                  titles: Sequence[str] | None = None, *, cmap: str = "viridis",
                  vmax: float | None = None, suptitle: str | None = None,
                  label: str | None = None, dpi: int = 100) -> str:
    """A grid of frames as a PNG at `path`.

    frames: (N, H, W, 3) uint8 RGB, or (N, H, W) float (e.g. depth, drawn with `cmap`
    from 0 to `vmax`, default the largest finite value). titles: N short labels drawn
    above the frames (a title containing "bump" is drawn in red). label: for scalar
    frames, the label of the colour bar drawn below the grid (e.g. "depth (m)").
    """
    frames = np.asarray(frames)
    if frames.ndim == 3 and frames.shape[-1] != 3:
        scalar = True
    elif frames.ndim == 4 and frames.shape[-1] == 3:
        scalar = False
    else:
        raise ValueError(f"frames must be (N, H, W, 3) RGB or (N, H, W) scalar images, "
                         f"got shape {frames.shape}")
    n = frames.shape[0]
    if n == 0:
        raise ValueError("contact_sheet needs at least one frame")
    if titles is not None and len(titles) != n:
        raise ValueError(f"got {len(titles)} titles for {n} frames")
    if not (isinstance(ncols, int) and ncols >= 1):
        raise ValueError(f"ncols must be a positive integer, got {ncols!r}")
    ncols = min(ncols, n)
    nrows = -(-n // ncols)
    h, w = frames.shape[1:3]
    cw = 1.55
    ch = cw * h / w + (0.22 if titles is not None else 0.04)
    top = 0.45 if suptitle else 0.0
    bottom = 0.55 if scalar else 0.0
    total_h = ch * nrows + top + bottom
    fig = new_figure(cw * ncols, total_h)
    if scalar:
        finite = frames[np.isfinite(frames)]
        vmax = float(finite.max()) if vmax is None and finite.size else (vmax or 1.0)
    for i in range(n):
        r, c = divmod(i, ncols)
        # axes in figure fractions: one cell per frame, small gaps
        fw, fh = 1.0 / ncols, ch / total_h
        y0 = 1.0 - top / total_h - (r + 1) * fh
        pad = 0.03
        title_h = (0.22 / total_h) if titles is not None else 0.0
        ax = fig.add_axes([c * fw + pad * fw, y0 + pad * 0.2 * fh,
                           fw * (1 - 2 * pad), fh - title_h - pad * 0.4 * fh])
        if scalar:
            im = ax.imshow(frames[i].astype(np.float32), cmap=cmap, vmin=0.0, vmax=vmax,
                           interpolation="nearest")
        else:
            ax.imshow(frames[i].astype(np.uint8), interpolation="nearest")
        ax.set_xticks([])
        ax.set_yticks([])
        for s in ax.spines.values():
            s.set_edgecolor("#999999")
            s.set_linewidth(0.6)
        if titles is not None:
            bump = "bump" in str(titles[i])
            ax.set_title(str(titles[i]), fontsize=7.5, pad=2.5,
                         color=_COLLISION_COLOR if bump else "#222222",
                         fontweight="bold" if bump else "normal")
            if bump:
                for s in ax.spines.values():
                    s.set_edgecolor(_COLLISION_COLOR)
                    s.set_linewidth(1.6)
    if scalar:
        cw_frac = min(0.5, 3.0 / ncols + 0.2)
        cax = fig.add_axes([0.5 - cw_frac / 2, 0.18 * bottom / total_h, cw_frac,
                            0.14 / total_h])
        cb = fig.colorbar(im, cax=cax, orientation="horizontal")
        cb.ax.tick_params(labelsize=7)
        if label:
            cb.set_label(label, fontsize=8)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10, y=1.0 - 0.12 / total_h, va="top")
    return save_png(fig, path, dpi)


# ------------------------------------------------------------------ top-down maps
def _scene_list(scene: Any) -> list[dict]:
    """Per scene: height, material, cell, origin, ceiling, floor_clearance (NumPy)."""
    if isinstance(scene, Mapping):
        get = lambda k: np.asarray(scene[k])  # noqa: E731
    elif isinstance(scene, (list, tuple)):
        return [d for s in scene for d in _scene_list(s)]
    else:
        get = lambda k: np.asarray(getattr(scene, k))  # noqa: E731
    height = get("height")
    single = height.ndim == 2
    keys = ("height", "material", "cell", "origin", "ceiling", "floor_clearance")
    arrs = {k: get(k) for k in keys}
    if single:
        arrs = {k: v[None] for k, v in arrs.items()}
    return [{k: arrs[k][i] for k in keys} for i in range(arrs["height"].shape[0])]


def scene_image(height: np.ndarray, material: np.ndarray, ceiling: float,
                floor_clearance: float = 0.05) -> np.ndarray:
    """(H, W, 3) float RGB in [0, 1] of a heightfield seen from above (row 0 = lowest y):
    pale material colours for open floor, furniture in its material colour darkened
    with height, full-height walls dark grey, outside (VOID) white."""
    from crjax.scene import materials as mat
    from crjax.scene.export import MATERIAL_COLORS

    height = np.asarray(height, np.float32)
    material = np.asarray(material).astype(np.int64)
    base = MATERIAL_COLORS[np.clip(material, 0, len(MATERIAL_COLORS) - 1)].astype(np.float32) / 255
    img = np.empty(height.shape + (3,), np.float32)
    floor = height <= floor_clearance
    img[floor] = 0.55 + 0.45 * (0.45 * base[floor] + 0.55)  # pale tint
    obst = ~floor
    frac = np.clip(height / max(float(ceiling), 1e-6), 0, 1)[..., None]
    img[obst] = (base * (0.95 - 0.45 * frac))[obst]
    wall = height >= float(ceiling) - 1e-4
    img[wall] = (0.22, 0.24, 0.28)
    img[material == mat.VOID] = (1.0, 1.0, 1.0)
    return np.clip(img, 0, 1)


def _crop(height: np.ndarray, material: np.ndarray, margin: int = 2):
    from crjax.scene import materials as mat

    inside = material != mat.VOID
    if not inside.any():
        return 0, height.shape[0], 0, height.shape[1]
    ys, xs = np.nonzero(inside)
    y0, y1 = max(ys.min() - margin, 0), min(ys.max() + 1 + margin, height.shape[0])
    x0, x1 = max(xs.min() - margin, 0), min(xs.max() + 1 + margin, height.shape[1])
    return y0, y1, x0, x1


def _traj_arrays(trajectories: Any, n_scenes: int) -> dict[str, np.ndarray | None]:
    def get(k):
        if trajectories is None:
            return None
        if isinstance(trajectories, Mapping):
            v = trajectories.get(k)
        else:
            v = getattr(trajectories, k, None)
        return None if v is None else np.asarray(v)

    out = {k: get(k) for k in ("pose", "est_pose", "collided", "final_pose")}
    if out["pose"] is None:
        return out
    if out["pose"].ndim == 3:  # one scene: (N, T, 3)
        out = {k: (None if v is None else v[None]) for k, v in out.items()}
    if out["pose"].ndim != 4 or out["pose"].shape[-1] != 3:
        raise ValueError(f"trajectory poses must be (S, N, T, 3) or (N, T, 3), got "
                         f"{out['pose'].shape}")
    if out["pose"].shape[0] != n_scenes:
        raise ValueError(f"{out['pose'].shape[0]} scenes of trajectories for {n_scenes} scenes")
    return out


def _draw_walks(ax, tr: dict, i: int, max_walks: int, show_estimate: bool) -> tuple[bool, bool]:
    """The first `max_walks` walks of scene `i` on `ax`: true path, start dot, estimate,
    collision crosses; returns (an estimate was drawn, a collision was drawn)."""
    any_est = any_coll = False
    pose = tr["pose"][i]
    nw = min(int(max_walks), pose.shape[0])
    for w in range(nw):
        col = _WALK_COLORS[w % len(_WALK_COLORS)]
        p = pose[w]
        if tr["final_pose"] is not None:
            p = np.concatenate([p, tr["final_pose"][i, w][None]])
        ax.plot(p[:, 0], p[:, 1], "-", color=col, lw=1.1, alpha=0.9, zorder=2,
                solid_capstyle="round")
        ax.plot(p[0, 0], p[0, 1], "o", color=col, ms=5, mec="white", mew=0.8,
                zorder=4)
        if show_estimate and tr["est_pose"] is not None:
            e = tr["est_pose"][i, w]
            ax.plot(e[:, 0], e[:, 1], "--", color=col, lw=0.8, alpha=0.65,
                    zorder=1, dashes=(3, 2))
            any_est = True
        if tr["collided"] is not None:
            c = np.flatnonzero(tr["collided"][i, w])
            if c.size:
                after = np.minimum(c + 1, len(p) - 1)  # pose after the stopped step
                ax.plot(p[after, 0], p[after, 1], "x", color=_COLLISION_COLOR, ms=4.0,
                        mew=1.1, zorder=3)
                any_coll = True
    return any_est, any_coll


def _draw_map(ax, s: Mapping, size) -> tuple[float, float, float, float]:
    """The (cropped) scene image on `ax` in world metres; returns its extent."""
    y0, y1, x0, x1 = size
    cell = float(s["cell"])
    ox, oy = (float(v) for v in np.asarray(s["origin"]).reshape(2))
    img = scene_image(s["height"], s["material"], float(s["ceiling"]),
                      float(s["floor_clearance"]))[y0:y1, x0:x1]
    ext = (ox + x0 * cell, ox + x1 * cell, oy + y0 * cell, oy + y1 * cell)
    ax.imshow(img, origin="lower", extent=ext, interpolation="nearest", zorder=0)
    return ext


def _finish_axes(ax, ext, first: bool, title) -> None:
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)", fontsize=9)
    if first:
        ax.set_ylabel("y (m)", fontsize=9)
    ax.tick_params(labelsize=8)
    if title is not None:
        ax.set_title(str(title), fontsize=10)


def _topdown_legend(fig, any_est: bool, any_coll: bool) -> None:
    import matplotlib.patches as mpatches
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="#444444", lw=1.2, label="true path"),
               Line2D([], [], color="#444444", marker="o", ls="", ms=5, label="start")]
    if any_est:
        handles.append(Line2D([], [], color="#444444", lw=0.9, ls="--", dashes=(3, 2),
                              label="dead-reckoned estimate"))
    if any_coll:
        handles.append(Line2D([], [], color=_COLLISION_COLOR, marker="x", ls="", ms=5,
                              mew=1.2, label="collision"))
    handles += [mpatches.Patch(color=(0.22, 0.24, 0.28), label="wall"),
                mpatches.Patch(color=(0.55, 0.42, 0.30), label="furniture (darker = taller)")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 0.0))


def topdown(scene: Any, trajectories: Any, path: str | os.PathLike, max_walks: int = 3,
            *, max_scenes: int = 4, titles: Sequence[str] | None = None,
            show_estimate: bool = True, crop: bool = True, dpi: int = 110) -> str:
    """Top-down maps of up to `max_scenes` scenes side by side, with their walks.

    scene: a `Scene` (one or stacked), a list of scenes, or a mapping of arrays with
    height / material / cell / origin / ceiling / floor_clearance (e.g. a dataset chunk).
    trajectories: a `Trajectory` or a mapping with `pose` (S, N, T, 3) (or (N, T, 3) for
    one scene) and optionally `est_pose`, `collided`, `final_pose`; None draws maps only.
    The first `max_walks` walks per scene are drawn: true poses as solid lines (a dot at
    the start), estimated poses dashed, and the contact positions of collisions (the
    pose after a stopped step) as red crosses. Axes are world metres.
    """
    scenes = _scene_list(scene)
    if not scenes:
        raise ValueError("topdown needs at least one scene")
    tr = _traj_arrays(trajectories, len(scenes))
    ns = min(len(scenes), max(int(max_scenes), 1))
    if titles is not None and len(titles) < ns:
        raise ValueError(f"got {len(titles)} titles for {ns} scenes")
    sizes = [_crop(s["height"], s["material"]) if crop else
             (0, s["height"].shape[0], 0, s["height"].shape[1]) for s in scenes[:ns]]
    aspect = max((y1 - y0) / max(x1 - x0, 1) for y0, y1, x0, x1 in sizes)
    pw = 4.2
    ph = min(max(pw * aspect, 2.0), 8.0)
    fig = new_figure(pw * ns + 0.4, ph + 0.9)
    axes = fig.subplots(1, ns, squeeze=False)[0]
    fig.subplots_adjust(left=0.02 + 0.05 / ns, right=0.99, top=1 - 0.35 / (ph + 0.9),
                        bottom=0.75 / (ph + 0.9), wspace=0.18)
    any_est = any_coll = False
    for i, ax in enumerate(axes):
        title = None if titles is None else titles[i]
        ext = _draw_map(ax, scenes[i], sizes[i])
        if tr["pose"] is not None:
            est, coll = _draw_walks(ax, tr, i, max_walks, show_estimate)
            any_est, any_coll = any_est or est, any_coll or coll
        _finish_axes(ax, ext, i == 0, title)
    _topdown_legend(fig, any_est, any_coll)
    return save_png(fig, path, dpi)


def df_curve(ax, val_records, label: str = "model", color: str = "#08519c",
             zero: bool = True) -> None:
    """Validation DF MAE per step (`evaluate.run.val_probe` records) on `ax`, with the
    all-zero prediction's MAE on the same points as a dashed line."""
    vs = [r["step"] for r in val_records]
    ax.plot(vs, [r["df_mae"] for r in val_records], "o-", color=color, ms=3, label=label)
    if zero and val_records:
        ax.axhline(val_records[-1]["df_zero_mae"], color="#d62728", ls="--", lw=1,
                   label="predict 0")
    ax.set_xlabel("step")
    ax.set_ylabel("val DF MAE (m)")
    ax.set_title("validation DF MAE (decoded)")
    ax.legend(fontsize=8)


def training_curves(metrics_jsonl: str | os.PathLike, path: str | os.PathLike,
                    title: str = "") -> str:
    """Training loss and learning rate per step, validation NLL against the
    label-frequency prior and, where recorded, the decoded validation DF MAE against
    predicting 0, from a run's metrics.jsonl (`crjax.train`)."""
    import json

    recs = []
    with open(metrics_jsonl) as f:
        for line in f:
            line = line.strip()
            if line:
                recs.append(json.loads(line))
    tr = [r for r in recs if r.get("kind") == "train"]
    va = [r for r in recs if r.get("kind") == "val"]
    has_df = any("df_mae" in r for r in va)
    fig = new_figure(15 if has_df else 10, 3.6)
    axes = fig.subplots(1, 3 if has_df else 2, gridspec_kw={"wspace": 0.5})
    ax1, ax2 = axes[0], axes[1]
    if tr:
        steps = np.array([r["step"] for r in tr])
        loss = np.array([r["loss"] for r in tr])
        ax1.plot(steps, loss, color="#9ecae1", lw=0.8, label="train loss")
        k = max(1, len(loss) // 20)
        if len(loss) >= 2 * k and k > 1:
            sm = np.convolve(loss, np.ones(k) / k, mode="valid")
            ax1.plot(steps[k - 1:], sm, color="#08519c", lw=1.5, label=f"mean of {k}")
        ax1.set_xlabel("step")
        ax1.set_ylabel("loss")
        lr = ax1.twinx()
        lr.plot(steps, [r["lr"] for r in tr], color="#999999", lw=1, ls="--")
        lr.set_ylabel("learning rate", color="#777777")
        ax1.legend(loc="upper right", fontsize=8)
    ax1.set_title("training")
    if va:
        vs = [r["step"] for r in va]
        ax2.plot(vs, [r["loss"] for r in va], "o-", color="#08519c", label="validation loss")
        if "prior_nll" in va[0]:
            ax2.plot(vs, [r["prior_nll"] for r in va], "--", color="#d62728",
                     label="label-frequency prior NLL")
        ax2.legend(fontsize=8)
        ax2.set_xlabel("step")
    ax2.set_title("validation (fixed frames and points)")
    if has_df:
        df_curve(axes[2], [r for r in va if "df_mae" in r])
    if title:
        fig.suptitle(title)
    return save_png(fig, path, 100)
