"""Local scene topography from hitting-time distributions (the paper's Sec. 4.3, Eq. 4).

Two points are compared through their angle-conditioned distributions P(t | alpha): A
headings evenly covering the circle (heading a = a * 360 / A degrees, counter-clockwise)
by K classes of t. Since alpha is expressed in each point's own (camera) frame, the
divergence is minimised over a cyclic relative rotation of the heading axis (Eq. 4):

    D(P1, P2) = min_s (1 / A) sum_a div(P1(. | a), P2(. | (a + s) mod A)),

shift s = rotation theta = s * 360 / A degrees, `div` one of
- "js": Jensen-Shannon, JS(p, q) = KL(p || m) / 2 + KL(q || m) / 2, m = (p + q) / 2, in
  nats (bounded by log 2); the published paper's choice;
- "skl": symmetrised KL (Jeffreys), KL(p || q) + KL(q || p); the draft's Eq. 4.
Before any divergence every row is normalised to sum 1 and smoothed,
p <- (p + eps) / (1 + K eps) (default eps = 1e-6), so no log 0 occurs and a class with
zero probability costs a finite amount. Computations are NumPy float64 on host.

Location types (`location_types`) are a deterministic function of the local geometry of
a navigable mask (see its docstring for the rule): open space, hallway, wall, (concave)
corner, crowded space, or none (ambiguous / occupied). `same_type_auroc` measures how
well -D predicts "same type" (the protocol is in its docstring); `nearest_neighbours`
gives the Fig. 6-style queries.

    from crjax.evaluate import topography as topo
    D = topo.pairwise_divergence(P, "js")          # P (N, A, K) -> (N, N)
    types = topo.location_types(free, 0.05, points)
    topo.same_type_auroc(D, types)                  # {"all": ..., "open vs crowded": ...}
"""
from __future__ import annotations

from itertools import combinations
from typing import Sequence

import numpy as np

__all__ = [
    "TYPE_NAMES", "OPEN", "HALLWAY", "WALL", "CORNER", "CROWDED", "NONE", "KINDS",
    "check_kind", "smooth", "divergence", "aligned_divergence", "pairwise_divergence",
    "ray_profile", "obstacle_directions", "location_types", "auroc", "same_type_auroc",
    "nearest_neighbours",
]

TYPE_NAMES = ("open", "hallway", "wall", "corner", "crowded", "none")
OPEN, HALLWAY, WALL, CORNER, CROWDED, NONE = range(6)
KINDS = ("js", "skl")
DEFAULT_EPS = 1e-6


# ---------------------------------------------------------------------- divergences
def smooth(p, eps: float = DEFAULT_EPS) -> np.ndarray:
    """Rows (last axis) normalised to sum 1, then (p + eps) / (1 + K eps). Rows must be
    non-negative with a positive sum."""
    p = np.asarray(p, np.float64)
    if np.any(p < 0) or not np.all(np.isfinite(p)):
        raise ValueError("distributions must be finite and non-negative")
    s = p.sum(-1, keepdims=True)
    if np.any(s <= 0):
        raise ValueError("every distribution must have a positive sum")
    K = p.shape[-1]
    return (p / s + eps) / (1 + K * eps)


def check_kind(kind: str) -> str:
    """`kind` if it is one of KINDS (the divergences), else ValueError."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    return kind


def _div(p, q, kind):
    """Divergence of smoothed rows (last axis), no checks."""
    if kind == "skl":
        return np.sum((p - q) * (np.log(p) - np.log(q)), -1)
    m = 0.5 * (p + q)
    lm = np.log(m)
    return 0.5 * np.sum(p * (np.log(p) - lm) + q * (np.log(q) - lm), -1)


def divergence(p, q, kind: str = "js", eps: float = DEFAULT_EPS) -> np.ndarray:
    """Divergence between distributions over the last axis (broadcasting), after
    `smooth`: "js" (nats) or "skl" (KL(p||q) + KL(q||p))."""
    kind = check_kind(kind)
    return np.maximum(_div(smooth(p, eps), smooth(q, eps), kind), 0.0)


def aligned_divergence(p1, p2, kind: str = "js", eps: float = DEFAULT_EPS,
                       return_shift: bool = False):
    """Eq. 4 for angle-conditioned distributions p1, p2 (..., A, K) (broadcasting over
    the leading axes): the heading-averaged divergence minimised over the cyclic shift s
    of p2's heading axis, i.e. over rotations theta = s * 360 / A degrees:
    min_s mean_a div(p1[a], p2[(a + s) mod A]). Returns (...) float64, and the
    minimising s (the smallest one on ties) if return_shift."""
    kind = check_kind(kind)
    a, b = smooth(p1, eps), smooth(p2, eps)
    if a.shape[-2] != b.shape[-2] or a.shape[-1] != b.shape[-1]:
        raise ValueError(f"heading/class axes differ: {a.shape} vs {b.shape}")
    A = a.shape[-2]
    d = np.stack([_div(a, np.roll(b, -s, axis=-2), kind).mean(-1) for s in range(A)], -1)
    d = np.maximum(d, 0.0)
    out = d.min(-1)
    return (out, d.argmin(-1)) if return_shift else out


def pairwise_divergence(P, kind: str = "js", eps: float = DEFAULT_EPS,
                        max_chunk_elems: int = 1 << 22) -> np.ndarray:
    """(N, N) float64 matrix of `aligned_divergence` between all pairs of P (N, A, K).

    Symmetric (averaged with its transpose against rounding), zero diagonal,
    non-negative. "skl" is separable (sum p log p terms and cross terms as one matrix
    product per shift); "js" uses JS = H(m) - (H(p) + H(q)) / 2 with the mixture entropy
    computed for chunks of rows (at most max_chunk_elems values at once)."""
    kind = check_kind(kind)
    P = smooth(P, eps)
    if P.ndim != 3:
        raise ValueError(f"P must be (N, A, K), got {P.shape}")
    N, A, K = P.shape
    L = np.log(P)
    best = np.full((N, N), np.inf)
    if kind == "skl":
        self_term = np.einsum("iak,iak->i", P, L)
        flatP = P.reshape(N, -1)
        flatL = L.reshape(N, -1)
        for s in range(A):
            Pq = np.roll(P, -s, axis=1).reshape(N, -1)
            Lq = np.roll(L, -s, axis=1).reshape(N, -1)
            d = self_term[:, None] + self_term[None, :] - flatP @ Lq.T - flatL @ Pq.T
            np.minimum(best, d / A, out=best)
    else:
        H = -np.einsum("iak,iak->ia", P, L).mean(-1)  # (N,) heading-averaged entropy
        chunk = max(1, int(max_chunk_elems // max(1, N * A * K)))
        for s in range(A):
            Q = np.roll(P, -s, axis=1)
            for i0 in range(0, N, chunk):
                m = 0.5 * (P[i0:i0 + chunk, None] + Q[None])  # (c, N, A, K)
                Hm = -np.sum(m * np.log(m), -1).mean(-1)
                d = Hm - 0.5 * (H[i0:i0 + chunk, None] + H[None, :])
                np.minimum(best[i0:i0 + chunk], d, out=best[i0:i0 + chunk])
    best = np.maximum(0.5 * (best + best.T), 0.0)
    np.fill_diagonal(best, 0.0)
    return best


# ------------------------------------------------------------------- location types
def _as_points(points) -> np.ndarray:
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points must be (N, 2) metres (x, y), got {p.shape}")
    return p


def ray_profile(free, cell: float, points, rays: int = 72, max_dist: float = 1.5,
                chunk: int = 512) -> np.ndarray:
    """(N, rays) exact distance (m) from each point to the first blocked cell along rays
    at angles 2 pi i / rays (counter-clockwise from +x), np.inf if none within max_dist.

    free: (H, W) bool navigable mask, cell (m) its cell size; the map frame is the
    scene's: x = column, y = row, cell (r, c) spans [c, c + 1) x [r, r + 1) * cell, and
    everything off the map is blocked. Cell traversal in the manner of Amanatides & Woo
    (the ray's crossings of cell boundaries, vectorised over points and rays), so the
    distance is exact up to float rounding; a point in a blocked cell gets 0."""
    free = np.asarray(free, bool)
    pts = _as_points(points)
    H, W = free.shape
    ang = 2 * np.pi * np.arange(rays) / rays
    ux, uy = np.cos(ang), np.sin(ang)
    ux = np.where(np.abs(ux) < 1e-12, 0.0, ux)
    uy = np.where(np.abs(uy) < 1e-12, 0.0, uy)
    n_iter = int(np.ceil(2 * max_dist / cell)) + 3

    def blocked(r, c):
        inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
        return ~inside | ~free[np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)]

    out = np.full((len(pts), rays), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for i0 in range(0, len(pts), chunk):
            p = pts[i0:i0 + chunk]
            px, py = p[:, 0:1] / cell, p[:, 1:2] / cell  # in cells, (c, 1)
            c = np.floor(px).astype(np.int64) + np.zeros((1, rays), np.int64)
            r = np.floor(py).astype(np.int64) + np.zeros((1, rays), np.int64)
            sx, sy = np.sign(ux).astype(np.int64), np.sign(uy).astype(np.int64)
            tx = np.where(ux != 0, (c + (sx > 0) - px) / ux, np.inf)
            ty = np.where(uy != 0, (r + (sy > 0) - py) / uy, np.inf)
            dx = np.where(ux != 0, 1 / np.abs(ux), np.inf) + np.zeros_like(tx)
            dy = np.where(uy != 0, 1 / np.abs(uy), np.inf) + np.zeros_like(ty)
            d = np.where(blocked(r, c), 0.0, np.inf)
            for _ in range(n_iter):
                xfirst = tx <= ty
                t = np.where(xfirst, tx, ty)
                c = np.where(xfirst, c + sx, c)
                r = np.where(xfirst, r, r + sy)
                tx = np.where(xfirst, tx + dx, tx)
                ty = np.where(xfirst, ty, ty + dy)
                hit = np.isinf(d) & blocked(r, c)
                d = np.where(hit, t * cell, d)
                if np.all(np.isfinite(d) | (t * cell > max_dist)):
                    break
            out[i0:i0 + chunk] = np.where(d <= max_dist, d, np.inf)
    return out


def _split(idx: list[int], h: np.ndarray, tol: float, max_len: int) -> list[list[int]]:
    """Split a run of rays (indices in angular order; h (R, 2) their hit points) into
    pieces along single walls: a run longer than max_len rays is first cut in the
    middle; then, recursively, at the hit point farthest beyond the chord between the
    run's end points (on the side away from the viewer, i.e. a concave vertex) if that
    distance exceeds tol (Douglas-Peucker line extraction, concave vertices only; the
    vertex goes to both pieces). Convex vertices (a pillar's corner) do not split."""
    if len(idx) > max_len:
        m = len(idx) // 2
        return _split(idx[:m], h, tol, max_len) + _split(idx[m:], h, tol, max_len)
    if len(idx) < 3:
        return [idx]
    p = h[idx]
    e = p[-1] - p[0]
    ne = np.linalg.norm(e)
    if ne < 1e-12:
        return [idx]
    n = np.array([-e[1], e[0]]) / ne
    if n @ p[0] < 0:
        n = -n  # points away from the viewer (the origin)
    dev = (p - p[0]) @ n
    k = int(np.argmax(dev[1:-1])) + 1
    if dev[k] <= tol:
        return [idx]
    return _split(idx[:k + 1], h, tol, max_len) + _split(idx[k:], h, tol, max_len)


def _normal(idx: list[int], d: np.ndarray, ang: np.ndarray) -> float:
    """Direction (rad) of the obstacle a run of rays hits: the normal, towards the
    obstacle, of the total-least-squares line through the hit points (the mean ray
    angle for fewer than 3 rays)."""
    u = np.stack([np.cos(ang[idx]), np.sin(ang[idx])], -1)
    if len(idx) < 3:
        m = u.mean(0)
        return float(np.arctan2(m[1], m[0]) % (2 * np.pi))
    h = d[idx, None] * u
    c = h.mean(0)
    _, _, vt = np.linalg.svd(h - c)
    n = vt[-1]
    if n @ c < 0:
        n = -n
    return float(np.arctan2(n[1], n[0]) % (2 * np.pi))


def obstacle_directions(d, near: float, tol: float,
                        merge_deg: float = 30.0) -> list[tuple[float, float]]:
    """Obstacle directions of one ray profile d (R,) (ray i at angle 2 pi i / R), by
    line extraction from the "laser scan" of hit points within `near`:
    1. the rays with d <= near form circular runs of consecutive rays (a fully near
       circle is cut after its farthest ray);
    2. each run is split into single-wall pieces (`_split`: runs over half the circle
       are cut in the middle, then split at concave vertices deviating more than tol
       beyond the chord, so the two walls of a concave corner separate while a flat
       (also rasterised, staircase) wall or a convex obstacle stays one piece);
    3. each piece gives a direction: the normal, towards the obstacle, of the
       total-least-squares line through its hit points, with the piece's smallest
       distance;
    4. directions closer than merge_deg degrees are merged (one wall seen through a gap
       or cut in the middle), keeping the closest.
    Returns [(theta rad in [0, 2 pi), distance m), ...], closest first."""
    d = np.asarray(d, np.float64)
    R = len(d)
    ang = 2 * np.pi * np.arange(R) / R
    near_ = d <= near
    if not near_.any():
        return []
    if near_.all():
        start = int(np.argmax(d))
        runs = [[(start + 1 + k) % R for k in range(R - 1)]]
    else:
        start = int(np.flatnonzero(~near_)[0])  # begin after a far ray
        runs, cur = [], []
        for k in range(1, R + 1):
            i = (start + k) % R
            if near_[i]:
                cur.append(i)
            elif cur:
                runs.append(cur)
                cur = []
        if cur:
            runs.append(cur)
    h = np.where(near_, d, 0.0)[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    dirs = []
    for run in runs:
        for piece in _split(run, h, tol, R // 2):
            dirs.append((_normal(piece, d, ang), float(d[piece].min())))
    dirs.sort(key=lambda x: x[1])
    merged: list[tuple[float, float]] = []
    for th, r in dirs:
        if all(_angle_between(th, m[0]) >= merge_deg for m in merged):
            merged.append((th, r))
    return merged


def _angle_between(a: float, b: float) -> float:
    """Unsigned angle between two directions in degrees, in [0, 180]."""
    return float(np.degrees(abs((a - b + np.pi) % (2 * np.pi) - np.pi)))


def location_types(free, cell: float, points, near: float = 0.75, open_radius: float = 1.25,
                   rays: int = 72, tol: float | None = None) -> np.ndarray:
    """Location type (N,) int (`TYPE_NAMES` indices) of points (N, 2) metres (x, y) in the
    navigable mask free (H, W) bool with cells of `cell` m (the frame of `ray_profile`).

    Rule (deterministic, rotation invariant up to the ray spacing and the map's
    rasterisation), from the ray profile d (`rays` exact rays cast to open_radius) and its
    obstacle directions within `near` (`obstacle_directions`: walls extracted from the
    hit points as lines; the vertex tolerance tol defaults to one cell, the
    rasterisation's scale; directions within 30 degrees merged):
    1. the point's cell is blocked or off the map -> none;
    2. no ray hits anything within open_radius -> open space;
    3. no obstacle direction within near (something lies between near and open_radius)
       -> none (ambiguous: neither open nor against anything);
    4. one direction -> wall;
    5. two directions at angle delta (degrees): 60 <= delta <= 120 -> (concave) corner;
       delta >= 150 and both ends along the corridor axis (the rays perpendicular to the
       first direction) free beyond near -> hallway (doorways count as hallways);
       otherwise -> none;
    6. three or more directions -> crowded space (many obstacles around the point; a
       dead end closed within near on three sides counts as crowded too).
    Defaults (metres) suit the paper's scale (0.25 m steps, labels up to 2.5 m)."""
    free = np.asarray(free, bool)
    pts = _as_points(points)
    tol = float(cell) if tol is None else float(tol)
    if not 0 < near <= open_radius:
        raise ValueError("need 0 < near <= open_radius")
    prof = ray_profile(free, cell, pts, rays, open_radius)
    H, W = free.shape
    col = np.floor(pts[:, 0] / cell).astype(np.int64)
    row = np.floor(pts[:, 1] / cell).astype(np.int64)
    inside = (row >= 0) & (row < H) & (col >= 0) & (col < W)
    out = np.full(len(pts), NONE, np.int64)
    quarter = rays // 4
    for n in range(len(pts)):
        if not inside[n] or not free[row[n], col[n]]:
            continue
        d = prof[n]
        if np.all(np.isinf(d)):
            out[n] = OPEN
            continue
        dirs = obstacle_directions(d, near, tol)
        if len(dirs) == 0:
            continue
        if len(dirs) == 1:
            out[n] = WALL
        elif len(dirs) == 2:
            delta = _angle_between(dirs[0][0], dirs[1][0])
            if 60 <= delta <= 120:
                out[n] = CORNER
            elif delta >= 150:
                i = int(round(dirs[0][0] / (2 * np.pi) * rays)) % rays
                ends = d[[(i + quarter) % rays, (i - quarter) % rays]]
                if np.all(ends > near):
                    out[n] = HALLWAY
        else:
            out[n] = CROWDED
    return out


# --------------------------------------------------------------------------- AUROC
def _average_ranks(x: np.ndarray) -> np.ndarray:
    """1-based ranks of x with ties given the mean of the ranks they span."""
    uniq, inv, counts = np.unique(x, return_inverse=True, return_counts=True)
    start = np.cumsum(counts) - counts  # 0-based first rank of each distinct value
    return (start + (counts + 1) / 2.0)[inv]


def auroc(scores, labels) -> float:
    """Area under the ROC curve of `scores` for boolean `labels` (True = positive):
    P(score of a random positive > score of a random negative) + P(tie) / 2, by the
    Mann-Whitney rank sum with average ranks for ties: AUROC = U / (n1 n0),
    U = (sum of the positives' ranks) - n1 (n1 + 1) / 2. NaN if either class is empty."""
    s = np.asarray(scores, np.float64).ravel()
    y = np.asarray(labels).ravel().astype(bool)
    if s.shape != y.shape:
        raise ValueError("scores and labels must have the same size")
    if np.any(np.isnan(s)):
        raise ValueError("scores must not be NaN")
    n1 = int(y.sum())
    n0 = len(y) - n1
    if n1 == 0 or n0 == 0:
        return float("nan")
    r = _average_ranks(s)
    u = r[y].sum() - n1 * (n1 + 1) / 2.0
    return float(u / (n1 * n0))


def same_type_auroc(D, types, names: Sequence[str] = TYPE_NAMES,
                    exclude: Sequence[int] = (NONE,), pair_mask=None) -> dict[str, float]:
    """How well -D predicts that two points share a location type (AUROC).

    Protocol: points whose type is in `exclude` (default: none/ambiguous) or negative are
    dropped; every unordered pair i < j of the remaining points (optionally only those
    with pair_mask[i, j] True, e.g. pairs from different scenes) is a sample with score
    -D[i, j] and label "types[i] == types[j]".
    - "all": AUROC over all such pairs;
    - "A vs B" for each pair of types present (order of `names`): only pairs whose two
      points are both of type A or B; positives: both A or both B, negatives: one A and
      one B. NaN where a side has no pairs.
    Returns a dict of floats."""
    D = np.asarray(D, np.float64)
    t = np.asarray(types, np.int64).ravel()
    N = len(t)
    if D.shape != (N, N):
        raise ValueError(f"D must be ({N}, {N}), got {D.shape}")
    keep = (t >= 0) & ~np.isin(t, np.asarray(tuple(exclude), np.int64))
    i, j = np.triu_indices(N, 1)
    ok = keep[i] & keep[j]
    if pair_mask is not None:
        ok &= np.asarray(pair_mask, bool)[i, j]
    i, j = i[ok], j[ok]
    score = -D[i, j]
    ti, tj = t[i], t[j]
    out = {"all": auroc(score, ti == tj)}
    present = sorted(set(t[keep].tolist()))
    for a, b in combinations(present, 2):
        sel = np.isin(ti, (a, b)) & np.isin(tj, (a, b))
        out[f"{names[a]} vs {names[b]}"] = auroc(score[sel], ti[sel] == tj[sel])
    return out


def nearest_neighbours(D, k: int, groups=None) -> np.ndarray:
    """(N, k) indices of each point's k nearest points by D (N, N), nearest first,
    never the point itself; ties broken by the lower index. groups (N,), optional:
    also exclude every point of the query's own group (e.g. the same scene, as in the
    paper's Fig. 6). Raises if fewer than k candidates remain."""
    D = np.asarray(D, np.float64)
    N = D.shape[0]
    if D.shape != (N, N):
        raise ValueError("D must be square")
    ban = np.eye(N, dtype=bool)
    if groups is not None:
        g = np.asarray(groups).ravel()
        ban |= g[:, None] == g[None, :]
    if int((~ban).sum(1).min(initial=N)) < k:
        raise ValueError(f"fewer than k={k} candidates for some point")
    Dm = np.where(ban, np.inf, D)
    return np.argsort(Dm, axis=1, kind="stable")[:, :k]
