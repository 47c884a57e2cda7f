"""The paper's figures 3-7 as PNGs (matplotlib Agg, written atomically).

Every function takes plain arrays (the evaluation produces them; see `crjax.report.paper`) so
figures can be redrawn from saved results. Fig. 2 is drawn from the
grid world's exact and sampled hitting times (`crjax.sim.gridworld`).

Conventions: evaluation grids are (n, n) with row 0 the far edge of the square and
columns left to right (`crjax.datasets.grid.eval_grid`), so `imshow` shows a top-down
map with the agent below the bottom edge, looking up. Headings are radians in the
camera frame (0 = straight ahead, positive = to the left).
"""
from __future__ import annotations

import math
import os
from typing import Sequence

import numpy as np

from crjax.report.plots import new_figure, save_png
from crjax.sim import gridworld as gw

STEP = 0.25


def _extent(square_near: float, square_size: float):
    h = square_size / 2.0
    return (-h, h, square_near, square_near + square_size)  # x: right, y: forward


def _map(ax, img, extent, **kw):
    # columns run left -> right in the camera's view: left is +left, so x = -left
    im = ax.imshow(img, extent=extent, origin="upper", interpolation="nearest", **kw)
    ax.set_xlabel("right (m)")
    ax.set_ylabel("ahead (m)")
    return im


def fig3_collision_maps(first_step: np.ndarray, headings: Sequence[float],
                        free: np.ndarray, covered: np.ndarray, path: str | os.PathLike, *,
                        square_near: float = 1.5, square_size: float = 4.0,
                        image: np.ndarray | None = None, title: str = "") -> str:
    """Fig. 3: the first step t with collision probability above epsilon, for several
    headings. first_step: (A, n, n) in steps; free: (n, n) the points to show (e.g. the
    navigable or the predicted-free ones; the others are left blank); covered: (n, n)."""
    A = len(headings)
    cols = A + (1 if image is not None else 0)
    fig = new_figure(2.6 * cols, 3.0)
    axes = np.atleast_1d(fig.subplots(1, cols))
    ext = _extent(square_near, square_size)
    k = 0
    if image is not None:
        axes[0].imshow(image)
        axes[0].set_title("input frame")
        axes[0].axis("off")
        k = 1
    shown = first_step[:, np.asarray(free & covered, bool)]
    vmax = max(1.0, float(np.nanmax(shown))) if shown.size else 10.0
    for a in range(A):
        m = np.where(free & covered, first_step[a], np.nan)
        im = _map(axes[k + a], m, ext, cmap="viridis", vmin=0, vmax=vmax)
        axes[k + a].set_title(f"heading {math.degrees(headings[a]):+.0f}°")
        _arrow(axes[k + a], headings[a], square_near, square_size)
    fig.colorbar(im, ax=list(axes[k:]), shrink=0.8, label="first step with P > eps")
    if title:
        fig.suptitle(title)
    return save_png(fig, path, 100)


def _arrow(ax, heading, near, size):
    x0, y0 = size / 2 - 0.5, near + size - 0.5
    ax.annotate("", xy=(x0 - 0.35 * math.sin(heading), y0 + 0.35 * math.cos(heading)),
                xytext=(x0, y0), arrowprops=dict(arrowstyle="->", color="white", lw=1.5))


def fig4_distance_functions(rows: Sequence[dict], path: str | os.PathLike, *,
                            square_near: float = 1.5, square_size: float = 4.0,
                            vmax: float | None = None) -> str:
    """Fig. 4: distance functions per frame: rows of dict(image (h,w,3), gt (n,n),
    covered (n,n), and named predictions {name: (n,n)} under key 'pred'). vmax (m) of the
    colour scale: default the largest covered ground-truth value shown, rounded up to
    0.25 m (at least 0.5 m), so small distances stay visible."""
    names = list(rows[0]["pred"].keys())
    cols = 2 + len(names)
    if vmax is None:
        g = np.concatenate([np.asarray(r["gt"])[np.asarray(r["covered"], bool)] for r in rows])
        top = float(np.nanmax(g)) if g.size and np.isfinite(g).any() else 0.0
        vmax = max(0.5, 0.25 * np.ceil(top / 0.25))
    fig = new_figure(2.6 * cols, 2.6 * len(rows))
    axes = np.array(fig.subplots(len(rows), cols)).reshape(len(rows), cols)
    ext = _extent(square_near, square_size)
    im = None
    for r, row in enumerate(rows):
        axes[r, 0].imshow(row["image"])
        axes[r, 0].axis("off")
        cov = row["covered"]
        panels = [("ground truth", row["gt"])] + [(n, row["pred"][n]) for n in names]
        for c, (name, df) in enumerate(panels):
            im = _map(axes[r, c + 1], np.where(cov, df, np.nan), ext, cmap="magma",
                      vmin=0, vmax=vmax)
            if c > 0:
                axes[r, c + 1].set_ylabel("")
            if r == 0:
                axes[r, c + 1].set_title(name, fontsize=9)
        if r == 0:
            axes[r, 0].set_title("input frame", fontsize=9)
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.6, label="distance function (m)")
    return save_png(fig, path, 100)


def fig5_distributions(probs: np.ndarray, titles: Sequence[str], path: str | os.PathLike,
                       headings: Sequence[float]) -> str:
    """Fig. 5: P(t | alpha) heat maps: probs (P, A, K) for P points (rows alpha, columns
    t, last column "K-1 or more")."""
    P, A, K = probs.shape
    fig = new_figure(3.0 * P, 3.0)
    axes = np.atleast_1d(fig.subplots(1, P))
    deg = np.degrees(np.asarray(headings))
    im = None
    for p in range(P):
        im = axes[p].imshow(probs[p], aspect="auto", origin="lower", cmap="Blues",
                            extent=(-0.5, K - 0.5, deg.min(), deg.max()), vmin=0)
        axes[p].set_title(titles[p], fontsize=9)
        axes[p].set_xlabel("steps to collision t")
        if p == 0:
            axes[p].set_ylabel("heading alpha (deg)")
    fig.colorbar(im, ax=list(axes), shrink=0.8, label="P(t | alpha)")
    return save_png(fig, path, 100)


def fig6_neighbours(queries: Sequence[dict], path: str | os.PathLike) -> str:
    """Fig. 6: nearest neighbours: each query dict(image, pixel (2,), label, neighbours:
    [dict(image, pixel, label, divergence)])."""
    k = max(len(q["neighbours"]) for q in queries)
    fig = new_figure(2.2 * (k + 1), 2.4 * len(queries))
    axes = np.array(fig.subplots(len(queries), k + 1)).reshape(len(queries), k + 1)
    for r, q in enumerate(queries):
        items = [dict(q, divergence=None)] + list(q["neighbours"])
        for c in range(k + 1):
            ax = axes[r, c]
            ax.axis("off")
            if c >= len(items):
                continue
            it = items[c]
            ax.imshow(it["image"])
            ax.plot([it["pixel"][0] - 0.5], [it["pixel"][1] - 0.5], "o", ms=6, mfc="none",
                    mec="#ff2a2a", mew=2)
            t = ("query: " if c == 0 else f"JS {it['divergence']:.3f}: ") + str(it.get("label", ""))
            ax.set_title(t, fontsize=8)
    return save_png(fig, path, 100)


def fig7_egocentric(images: np.ndarray, probs: np.ndarray, gt: np.ndarray,
                    pred: np.ndarray, path: str | os.PathLike) -> str:
    """Fig. 7: egocentric predictions on 32 x 32 frames: images (N,32,32,3), probs
    (N, 3, K) for the next actions left / forward / right, gt and predicted DF (N,) m."""
    N, _, K = probs.shape
    fig = new_figure(2.2 * N, 4.2)
    axes = np.array(fig.subplots(2, N)).reshape(2, N)
    colors = ("#2ca02c", "#1f77b4", "#d62728")
    names = ("left", "forward", "right")
    for i in range(N):
        axes[0, i].imshow(images[i], interpolation="nearest")
        axes[0, i].axis("off")
        axes[0, i].set_title(f"GT {gt[i]:.2f} m\npred {pred[i]:.2f} m", fontsize=8)
        for a in range(3):
            axes[1, i].plot(np.arange(K), probs[i, a], color=colors[a], label=names[a])
        axes[1, i].set_xlabel("t")
        if i == 0:
            axes[1, i].set_ylabel("P(t | action)")
            axes[1, i].legend(fontsize=7)
    return save_png(fig, path, 100)


def fig_echolocation(images: np.ndarray, spectrograms: np.ndarray, probs: np.ndarray,
                     gt: np.ndarray, pred: np.ndarray, path: str | os.PathLike) -> str:
    """Echolocation, per frame: the RGB frame (what the vision model sees), the binaural
    spectrogram (what the echo model hears: the left ear above the right, frequency up,
    time to the right) and the echo model's P(t | action) for left / forward / right.
    images (N, h, w, 3), spectrograms (N, F, T, 2), probs (N, 3, K), gt and predicted
    DF (N,) m."""
    N, _, K = probs.shape
    fig = new_figure(2.3 * N, 6.4)
    axes = np.array(fig.subplots(3, N)).reshape(3, N)
    lo, hi = np.percentile(spectrograms, [5, 99.5])
    for i in range(N):
        axes[0, i].imshow(images[i], interpolation="nearest")
        axes[0, i].axis("off")
        axes[0, i].set_title(f"GT {gt[i]:.2f} m\npred {pred[i]:.2f} m", fontsize=8)
        both = np.concatenate([spectrograms[i, ::-1, :, 0], spectrograms[i, ::-1, :, 1]], 0)
        axes[1, i].imshow(both, aspect="auto", vmin=lo, vmax=hi, cmap="magma")
        axes[1, i].axhline(spectrograms.shape[1] - 0.5, color="w", lw=0.8)
        axes[1, i].set_xticks([])
        axes[1, i].set_yticks([])
        if i == 0:
            axes[1, i].set_ylabel("right ear | left ear", fontsize=8)
        for a, (c, name) in enumerate(zip(("#2ca02c", "#1f77b4", "#d62728"),
                                          ("left", "forward", "right"), strict=True)):
            axes[2, i].plot(np.arange(K), probs[i, a], color=c, label=name)
        axes[2, i].set_xlabel("t")
        axes[2, i].set_ylim(0.0, 1.1 * float(probs.max()))
        if i == 0:
            axes[2, i].set_ylabel("P(t | action)")
            axes[2, i].legend(fontsize=7)
        else:
            axes[2, i].set_yticklabels([])
    return save_png(fig, path, 100)


def prediction_panels(rows: Sequence[dict], path: str | os.PathLike, *,
                      square_near: float = 1.5, square_size: float = 4.0,
                      title: str = "") -> str:
    """Per frame, side by side: the RGB frame, the ground-truth DF on the square, the
    predicted DF (one colour scale, 0 to the largest ground truth shown) and the
    predicted floorplan (free light, blocked dark; the true free set's outline in red).
    rows: dicts of image (h, w, 3), gt (n, n), df (n, n), free (n, n) bool, gt_free
    (n, n) bool, covered (n, n) bool; uncovered points are left blank."""
    g = np.concatenate([np.asarray(r["gt"])[np.asarray(r["covered"], bool)] for r in rows])
    vmax = max(0.5, 0.25 * np.ceil(float(np.nanmax(g)) / 0.25)) if g.size else 1.0
    fig = new_figure(2.6 * 4, 2.6 * len(rows))
    axes = np.array(fig.subplots(len(rows), 4)).reshape(len(rows), 4)
    ext = _extent(square_near, square_size)
    im = None
    for r, row in enumerate(rows):
        cov = np.asarray(row["covered"], bool)
        axes[r, 0].imshow(row["image"])
        axes[r, 0].axis("off")
        for c, key in ((1, "gt"), (2, "df")):
            im = _map(axes[r, c], np.where(cov, row[key], np.nan), ext, cmap="magma",
                      vmin=0, vmax=vmax)
        _map(axes[r, 3], np.where(cov, np.asarray(row["free"], float), np.nan), ext,
             cmap="Greys_r", vmin=-0.3, vmax=1.2)
        n = np.asarray(row["gt_free"]).shape[0]
        k = (np.arange(n) + 0.5) * square_size / n  # cell centres, as `_map` draws them
        axes[r, 3].contour(k - square_size / 2, square_near + square_size - k,
                           np.asarray(row["gt_free"], float), levels=[0.5],
                           colors="#d62728", linewidths=0.8)
        for c in (2, 3):
            axes[r, c].set_ylabel("")
        if r < len(rows) - 1:
            for c in (1, 2, 3):
                axes[r, c].set_xlabel("")
        if r == 0:
            for c, t in enumerate(("input frame", "ground-truth DF", "predicted DF",
                                   "predicted floorplan (red: true free)")):
                axes[r, c].set_title(t, fontsize=9)
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.5, label="distance function (m)")
    if title:
        fig.suptitle(title, fontsize=10)
    return save_png(fig, path, 100)


def figure_2(path: str | os.PathLike, free=None, probs=gw.DEFAULT_PROBS, locations=None,
             t_show: int = 16, sample_counts=(1, 2, 4, 8, 16, 32, 64, 128), key=None,
             dpi: int = 110) -> str:
    """The paper's Fig. 2 for a grid world (default `gw.fig2_map()` and `gw.FIG2_LOCATIONS`):
    (A) the map with locations 1-4 and its distance transform, (B) P(t | x, alpha) at the
    four locations (bars for the four headings, t < t_show and the tail "t_show+"), (C)
    the min and mean estimates against the number of independent samples per (cell,
    heading), sampled (solid) and exact (dashed), and their mean absolute errors.
    Writes the PNG atomically and returns the path."""
    free = gw.fig2_map() if free is None else gw.check_free(free)
    locations = gw.FIG2_LOCATIONS if locations is None else tuple(tuple(x) for x in locations)
    P = gw.exact_hitting_distribution(free, probs, t_show)
    dt = gw.distance_transform(free)
    conv = gw.convergence_curves(free, probs, sample_counts, key)

    fig = new_figure(15, 7.5)
    gs = fig.add_gridspec(2, 4, height_ratios=[1.1, 1], hspace=0.45, wspace=0.42)
    ax = fig.add_subplot(gs[0, 0])
    ax.imshow(free, origin="lower", cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    for i, (r, c) in enumerate(locations):
        ax.plot(c, r, "o", ms=11, mfc="#d62728", mec="white")
        ax.text(c, r, str(i + 1), color="white", ha="center", va="center", fontsize=8,
                fontweight="bold")
    ax.set_title("(A) map and locations")
    ax.set_xticks([])
    ax.set_yticks([])
    ax = fig.add_subplot(gs[0, 1])
    im = ax.imshow(np.where(free, dt, np.nan), origin="lower", cmap="viridis",
                   interpolation="nearest")
    fig.colorbar(im, ax=ax, fraction=0.035, label="cells")
    ax.set_title("(A) distance transform")
    ax.set_xticks([])
    ax.set_yticks([])

    ax = fig.add_subplot(gs[0, 2])
    n = conv["n"]
    ax.plot(n, conv["min_est"], "o-", color="#1f77b4", label="min, sampled")
    ax.axhline(conv["exact_min"], color="#1f77b4", ls="--", label="min, exact")
    ax.plot(n, conv["mean_est"], "s-", color="#ff7f0e", label="mean, sampled")
    ax.axhline(conv["exact_mean"], color="#ff7f0e", ls="--", label="mean, exact")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("samples per (cell, heading)")
    ax.set_ylabel("estimate (steps)")
    ax.set_title("(C) estimates, mean over cells")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(gs[0, 3])
    ax.plot(n, conv["min_mae"], "o-", color="#1f77b4", label="min")
    ax.plot(n, conv["mean_mae"], "s-", color="#ff7f0e", label="mean")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("samples per (cell, heading)")
    ax.set_ylabel("|sampled - exact| (steps)")
    ax.set_title("(C) mean abs. error")
    ax.legend(fontsize=7)

    colors = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd")
    t = np.arange(t_show + 1)
    for i, (r, c) in enumerate(locations[:4]):
        ax = fig.add_subplot(gs[1, i])
        for k in range(4):
            ax.bar(t + (k - 1.5) * 0.2, P[r, c, k], width=0.2, color=colors[k],
                   label=gw.HEADING_NAMES[k])
        ax.set_xticks(t[::2])
        ax.set_xticklabels([str(x) if x < t_show else f"{t_show}+" for x in t[::2]])
        ax.set_xlabel("t (forward steps to collision)")
        ax.set_title(f"(B) P(t | x={i + 1}, alpha)")
        if i == 0:
            ax.set_ylabel("probability")
            ax.legend(title="heading", fontsize=7)
    return save_png(fig, path, dpi)
