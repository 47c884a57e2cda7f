"""Topography of a trained remote classification run (the paper's Sec. 4.3, Fig. 6).

    from crjax.evaluate.topo_eval import topography
    r = topography("out/train/remote_classification", "data")
    r["auroc"]["all"], r["auroc"]["open vs crowded"]
    figures.fig6_neighbours(r["queries"], "fig6.png")

Protocol (`topography`):
1. frames: `frames.eval_frames(shape, frames, seed, split)` (the same seeded frames as
   `evaluate_run`); each is predicted as in `predict.predict_remote` (all A headings of
   `decode.headings(headings)`, every grid point of `grid.eval_grid(grid)`);
2. location types: `topography.location_types` of the world position of every covered
   grid point that is free in the ground truth (`gt_free`), in the navigable mask of
   its scene (`scene.core.navigable`, the agent radius of the ground truth), see
   `scene_types` for the coordinate conversion;
3. points: per frame and scored type, up to max(1, points_per_frame // 5) of those
   points drawn without replacement (seeded), so the rare types (open space above all:
   a point 1.25 m from everything is rare in furnished homes) are represented as well as
   the common ones (balanced=True, the default); balanced=False draws up to
   `points_per_frame` points uniformly among the candidates, typed afterwards ("none"
   included, left out of the scores). Each point's P(t | alpha) (A, K) is the model's
   softmax at that point and heading;
4. D = `topography.pairwise_divergence(P, kind)` (Eq. 4: minimised over the cyclic
   rotation of the heading axis; "js" is the final version's choice);
5. AUROC of -D for "same type" (`topography.same_type_auroc`), over pairs of points from
   different frames (two points of one frame share the view and would make the task
   easy), points typed "none" left out: "all" and each "A vs B" type pair (NaN when a
   type has no points); `auroc_four` the same without corners (the draft's four types);
6. nearest neighbours (`topography.nearest_neighbours`, k) from other scenes (the paper's
   Fig. 6: "one per scene"); if some point has fewer than k points in other scenes (a
   split with one scene), from other frames instead (`neighbour_groups` says which).
   `nn_same_type`: over typed points, the mean fraction of their neighbours of the same
   type; `nn_same_type_chance` the same for neighbours drawn uniformly from the allowed
   candidates. `queries`: one seeded query point per location type present, each with
   what `figures.fig6_neighbours` needs (and its probs for `figures.fig5_distributions`).
Divergences, types and AUROCs are computed on host in float64 (`crjax.evaluate.topography`).
"""
from __future__ import annotations

import zlib
from itertools import combinations

import numpy as np

from crjax.evaluate import topography as topo

from ..scene.core import DEFAULT_AGENT_RADIUS, index_scene, navigable
from .frames import eval_frames
from .infer import grid_inputs
from .predict import iter_remote, remote_setup
from .runs import EvalError

__all__ = ["topography", "scene_types", "TYPED"]

TYPED = (topo.OPEN, topo.HALLWAY, topo.WALL, topo.CORNER, topo.CROWDED)
"""The location types scored (everything but "none")."""


def scene_types(scene, world_xy, radius: float = DEFAULT_AGENT_RADIUS, **kw) -> np.ndarray:
    """`topography.location_types` (N,) int of world points (N, 2) (x, y) m in an
    unbatched `Scene`: the mask is `navigable(scene, radius)` (cell centres where the
    agent fits, as for `frame_targets`' gt_free); location_types' map frame has x along
    columns and y along rows from the grid's lower corner (cell (r, c) spans [c, c+1) x
    [r, r+1) cells), which is the scene's own layout shifted by `scene.origin`, so the
    map point is world_xy - origin. kw: location_types' thresholds."""
    free = np.asarray(navigable(scene, radius))
    cell = float(np.asarray(scene.cell))
    origin = np.asarray(scene.origin, np.float64).reshape(1, 2)
    pts = np.asarray(world_xy, np.float64).reshape(-1, 2) - origin
    return topo.location_types(free, cell, pts, **kw)


def _pair_table(D, types, pair_mask, exclude) -> dict:
    """same_type_auroc with every pair of scored types present (NaN if missing)."""
    r = topo.same_type_auroc(D, types, exclude=exclude, pair_mask=pair_mask)
    out = {"all": r["all"]}
    kept = [t for t in TYPED if t not in exclude]
    for a, b in combinations(kept, 2):
        key = f"{topo.TYPE_NAMES[a]} vs {topo.TYPE_NAMES[b]}"
        out[key] = float(r.get(key, float("nan")))
    return out


def topography(workdir, data_dir, *, split: str = "test", frames: int = 32,
               points_per_frame: int = 16, seed: int = 0, kind: str = "js",
               grid: int = 64, headings: int = 32, k: int = 4,
               balanced: bool = True, return_points: bool = False) -> dict:
    """The topography analysis of the remote classification run in `workdir` on `split`
    of the dataset at `data_dir` (protocol in the module docstring). Returns a dict of
    plain numbers (NaN where undefined) and lists:
      run, step, split, kind, grid, headings (A used), frames (evaluated), points (N),
      seed, k;
      type_counts {type name: points}, auroc {"all", "open vs hallway", ...},
      auroc_four (corners left out too), pairs (scored pairs of "all");
      neighbour_groups ("scene" or "frame"), nn_same_type, nn_same_type_chance;
      queries: [dict(image (H,W,3) uint8, pixel (2,) (x col, y row), label, type,
        scene, frame (3,), world_xy (2,), probs (A, K), neighbours: [dict(image, pixel,
        label, type, divergence, scene, frame, world_xy, probs)])], one per type present;
      with return_points, point_data: dict of the per-point arrays (probs (N, A, K),
        types, frame_index, scene, cell (N, 2) grid (row, col), world_xy, gt) and D."""
    config, variables, step, data, n, A = remote_setup(workdir, data_dir, split, grid,
                                                       headings)
    if config.loss != "classification":
        raise EvalError(f"topography needs a classification run (P(t | alpha)); "
                        f"{workdir} was trained with {config.loss!r}")
    topo.check_kind(kind)
    fr = eval_frames(data.shape, frames, seed, split)
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(b"topography")])
    g_pix, _, g_cov = grid_inputs(config, n)
    pixel = np.asarray(g_pix, np.float32).reshape(n, n, 2)
    covered = np.asarray(g_cov).reshape(n, n)

    pts = _sample_points(iter_remote(config, variables, data, fr, n, A), data, fr, n,
                         covered, rng, points_per_frame, balanced)
    N = len(pts["probs"])
    res = {"run": str(workdir), "step": step, "split": split, "kind": kind, "grid": n,
           "headings": A, "frames": int(len(fr)), "points": int(N), "seed": int(seed),
           "k": int(k)}
    if N < 2:
        raise EvalError(f"only {N} covered free points in {len(fr)} frames: nothing "
                        f"to compare")
    types = pts["types"]
    res["balanced"] = bool(balanced)
    res["type_counts"] = {topo.TYPE_NAMES[t]: int((types == t).sum())
                          for t in TYPED + (topo.NONE,)}
    D = topo.pairwise_divergence(pts["probs"], kind)
    res.update(_aurocs(D, types, pts["frame_index"]))
    res.update(_neighbours(D, pts, fr, pixel, k, rng))
    if return_points:
        res["point_data"] = dict(probs=pts["probs"].astype(np.float32), types=types,
                                 frame_index=pts["frame_index"], scene=pts["scene"],
                                 cell=pts["cell"], world_xy=pts["world_xy"], gt=pts["gt"],
                                 D=D)
    return res


def _frame_choice(scene, world_xy, cand, n: int, rng, points_per_frame: int,
                  balanced: bool):
    """(flat grid indices, location types) of the points drawn from one frame's
    candidates `cand` (covered free flat indices; world_xy (n, n, 2)): protocol step 3."""
    if balanced:
        per_type = max(1, int(points_per_frame) // len(TYPED))
        r, c = np.divmod(cand, n)
        ct = scene_types(scene, world_xy[r, c])
        sel = [rng.choice(cand[ct == ty], min(per_type, int(np.sum(ct == ty))),
                          replace=False) for ty in TYPED]
        sel = np.sort(np.concatenate(sel)).astype(np.int64)
        return sel, ct[np.searchsorted(cand, sel)]
    m = min(int(points_per_frame), len(cand))
    sel = np.sort(rng.choice(cand, m, replace=False)) if m else cand[:0]
    r, c = np.divmod(sel, n)
    return sel, (scene_types(scene, world_xy[r, c]) if m else np.zeros(0, np.int64))


def _sample_points(batches, data, fr, n: int, covered, rng, points_per_frame: int,
                   balanced: bool) -> dict:
    """The sampled points of the frames `fr` of the split `data` from `batches` (the
    `predict.iter_remote` dicts of those frames): dict(probs (N, A, K) float64, world_xy,
    gt, cell (N, 2) (row, col), frame_index, scene, types (N,) int64) and images (one per
    frame)."""
    parts: dict[str, list] = {k: [] for k in ("probs", "world_xy", "gt", "cell",
                                              "frame_index", "types")}
    images, f0 = [], 0
    for d in batches:
        for j in range(len(d["image"])):
            cand = np.flatnonzero((covered & d["gt_free"][j]).ravel())
            scene = index_scene(data.scenes, int(fr[f0 + j, 0]))
            sel, types = _frame_choice(scene, d["world_xy"][j], cand, n, rng,
                                       points_per_frame, balanced)
            r, c = np.divmod(sel, n)
            parts["types"].append(types)
            parts["probs"].append(d["out"][j][r, c])
            parts["world_xy"].append(d["world_xy"][j][r, c])
            parts["gt"].append(d["gt_distance"][j][r, c])
            parts["cell"].append(np.stack([r, c], -1))
            parts["frame_index"].append(np.full(len(sel), f0 + j, np.int64))
            images.append(d["image"][j])
        f0 += len(d["image"])
    pts = {k: np.concatenate(v) for k, v in parts.items()}
    pts["probs"] = pts["probs"].astype(np.float64)
    pts["types"] = pts["types"].astype(np.int64)
    pts["scene"] = fr[pts["frame_index"], 0].astype(np.int64)
    pts["images"] = images
    return pts


def _aurocs(D, types, fidx) -> dict:
    """auroc, auroc_four and pairs of the result (protocol step 5)."""
    pair_mask = fidx[:, None] != fidx[None, :]
    keep = types != topo.NONE
    iu, ju = np.triu_indices(len(types), 1)
    return {"auroc": _pair_table(D, types, pair_mask, (topo.NONE,)),
            "auroc_four": _pair_table(D, types, pair_mask, (topo.NONE, topo.CORNER)),
            "pairs": int(np.sum(keep[iu] & keep[ju] & pair_mask[iu, ju]))}


def _neighbours(D, pts: dict, fr, pixel, k: int, rng) -> dict:
    """neighbour_groups, k (used), nn_same_type, nn_same_type_chance and queries of the
    result (protocol step 6): neighbours from other scenes, else other frames."""
    types = pts["types"]
    groups, gname = pts["scene"], "scene"
    allowed = lambda g: (g[:, None] != g[None, :])  # noqa: E731
    if allowed(groups).sum(1).min() < k:
        groups, gname = pts["frame_index"], "frame"
    kk = int(min(k, allowed(groups).sum(1).min()))
    res = {"neighbour_groups": gname, "k": kk}
    if kk < 1:
        res["nn_same_type"] = res["nn_same_type_chance"] = float("nan")
        res["queries"] = []
        return res
    nn = topo.nearest_neighbours(D, kk, groups)
    ok = allowed(groups)
    same, chance = [], []
    for i in np.flatnonzero(types != topo.NONE):
        same.append(np.mean(types[nn[i]] == types[i]))
        chance.append(np.sum(ok[i] & (types == types[i])) / max(np.sum(ok[i]), 1))
    res["nn_same_type"] = float(np.mean(same)) if same else float("nan")
    res["nn_same_type_chance"] = float(np.mean(chance)) if chance else float("nan")
    res["queries"] = _queries(D, nn, pts, fr, pixel, rng)
    return res


def _queries(D, nn, pts: dict, fr, pixel, rng) -> list:
    """One seeded query point per location type present, with its neighbours `nn`."""
    types, fidx = pts["types"], pts["frame_index"]

    def item(i):
        r, c = pts["cell"][i]
        return dict(image=pts["images"][fidx[i]], pixel=pixel[r, c].copy(),
                    label=topo.TYPE_NAMES[types[i]], type=int(types[i]),
                    scene=int(pts["scene"][i]), frame=fr[fidx[i]].copy(),
                    world_xy=pts["world_xy"][i].copy(),
                    probs=pts["probs"][i].astype(np.float32))

    queries = []
    for t in TYPED:
        idx = np.flatnonzero(types == t)
        if len(idx) == 0:
            continue
        i = int(rng.choice(idx))
        q = item(i)
        q["neighbours"] = [dict(item(j), divergence=float(D[i, j])) for j in nn[i]]
        queries.append(q)
    return queries
