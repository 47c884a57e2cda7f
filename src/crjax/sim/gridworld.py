"""The paper's simplified grid world (Sec. 3.1, Fig. 2): hitting times, exactly and by sampling.

World. `free` is an (H, W) bool array, True = navigable; cells outside the array are
blocked. Row index = y (up), column index = x (right); figures draw it with
`origin="lower"`, so heading 90 deg points up. An agent state is (cell, heading) with
heading index k in {0, 1, 2, 3} meaning k * 90 deg: 0 = east (+x, +column), 1 = north
(+y, +row), 2 = west, 3 = south (`HEADING_NAMES`, `DIRECTIONS`).

Policy. Every action is drawn independently: forward with probs[0], turn left (+90 deg,
k -> k + 1) with probs[1], turn right (-90 deg, k -> k - 1) with probs[2]; the paper's
random walk is (0.6, 0.2, 0.2), `crjax.config.WalkConfig.probs`. Motion is noiseless: a
forward move goes one cell along the heading, unless that cell is blocked, which is a
collision (the agent stays).

Hitting time t of a state = the number of forward moves until the first collision, turns
not counted and the colliding move itself counting 0: the label of
`crjax.datasets.replay.steps_to_collision` at the walk's first step (with an unlimited cap).

Exact distribution (`exact_hitting_distribution`). Turns do not change t, they only
change the heading with which the next forward move is made; the heading of the next
forward move given the current heading h is the 4 x 4 matrix

    M = pf (I - T)^-1 = pf sum_n T^n,   T[h, h + 1] = pl, T[h, h - 1] = pr  (mod 4),

(the geometric series over any number of turns, solved exactly; rows sum to 1 when
pf > 0). Then with g the forward move's heading, b(c, g) "the cell ahead is blocked" and
c + g the cell ahead,

    P(t | c, h) = sum_g M[h, g] (b(c, g) [t = 0] + (1 - b(c, g)) P(t - 1 | c + g, g)),

a dynamic programme over t on all states at once (float64). The tail mass P(t >= t_max)
is propagated by the same recursion (P(t >= 0) = 1) rather than taken as 1 - sum, so it
is non-negative and exact. Mean hitting times (`exact_mean_hitting_time`) solve the
absorbing chain's linear system E = M (1 - b) (1 + E(ahead)) with a sparse solver.

Estimates of the distance function (Eq. 1): DF_min(x) = the first t with
max_alpha P(t | x, alpha) > eps (eps = 0: the support's minimum); because turns are free
and possible this is the same for every heading, and equals the 4-connected (city-block,
around obstacles) number of moves to the nearest cell with a blocked 4-neighbour
(`min_moves_to_collision`; for a straight wall it is the Euclidean cell distance to the
wall cell minus 1, the moves before the bump). DF_mean(x) = min over alpha of the mean
E[t | x, alpha], what an L2 regressor of t per heading decodes to; DF_mean >= DF_min, the
mean overestimates the distance (Sec. 3.2).

Sampling (`sample_hitting_times`, `sampled_estimates`, `convergence_curves`). A small
jitted JAX sampler of this grid world itself (not `crjax.sim.walk.rollout` on a Scene built
from the map: that simulates a disc agent in metres with its own collision geometry,
and tests/test_walk.py already checks it against this chain). Walk i draws one uniform
u_s = jax.random.uniform(fold_in(key, s), (N,))[i] per action s and maps it to an action
as `crjax.sim.walk.random_walk` does (forward if u < pf, left if u < pf + pl, else right).
`sample_walks` returns the same walks as fixed-length (action, collided) records in the
`crjax.sim.walk.Trajectory` convention, so `replay.steps_to_collision` labels can be
compared with the sampler's counts.

    from crjax.sim import gridworld as gw
    free = gw.fig2_map()
    P = gw.exact_hitting_distribution(free, (0.6, 0.2, 0.2), t_max=30)   # (H, W, 4, 31)

The paper's Fig. 2 of it is `crjax.report.figures.figure_2("fig2.png")`.
"""
from __future__ import annotations

from functools import partial
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from crjax.config import FORWARD, TURN_LEFT, TURN_RIGHT

__all__ = [
    "HEADING_NAMES", "DIRECTIONS", "DEFAULT_PROBS", "FIG2_LOCATIONS", "CENSORED",
    "fig2_map", "parse_map", "turn_matrix", "exact_hitting_distribution",
    "exact_mean_hitting_time", "min_moves_to_collision", "distance_transform", "df_min",
    "df_mean", "exact_estimates", "all_states", "sample_hitting_times", "sample_walks",
    "empirical_distribution", "SampledEstimates", "sampled_estimates",
    "estimates_from_samples", "convergence_curves", "check_free",
]

HEADING_NAMES = ("E", "N", "W", "S")
DIRECTIONS = np.array([(0, 1), (1, 0), (0, -1), (-1, 0)], np.int64)
"""(d_row, d_col) of a forward move for heading k = 0..3 (east, north, west, south)."""
DEFAULT_PROBS = (0.6, 0.2, 0.2)
CENSORED = -1
"""`sample_hitting_times` value for walks without a collision within `max_actions`."""

_FIG2 = (  # drawn north up; the array's row 0 is the bottom line
    "########################",
    "#.........#............#",
    "#.........#............#",
    "#.........#............#",
    "#..###....#............#",
    "#..###.................#",
    "#..###....#............#",
    "#.........#............#",
    "#.........#............#",
    "#.........######....####",
    "#.........######....####",
    "#.........######....####",
    "#......................#",
    "#......................#",
    "#......................#",
    "########################",
)
FIG2_LOCATIONS = ((10, 17), (5, 17), (11, 22), (14, 1))
"""(row, col) of Fig. 2's locations 1-4 in `fig2_map()`: 1 open space in the right room,
2 in the north-south hallway one cell closer to its west wall (1 move) than to its east
wall (2 moves), 3 against the right room's east wall, 4 the left room's north-west
corner."""


def parse_map(lines: Sequence[str]) -> np.ndarray:
    """Text map drawn north up ('#' blocked, anything else free) -> (H, W) bool free mask
    with row 0 = the last line (y up)."""
    w = {len(s) for s in lines}
    if len(w) != 1:
        raise ValueError("map lines must have equal length")
    return np.array([[c != "#" for c in s] for s in lines][::-1], bool)


def fig2_map() -> np.ndarray:
    """(16, 24) bool free mask like the paper's Fig. 2: a room with an obstacle (left), a
    door to a second room (top right), a hallway 4 cells wide running south from it to a
    corridor 3 cells wide along the bottom. See `FIG2_LOCATIONS`."""
    return parse_map(_FIG2)


def check_free(free) -> np.ndarray:
    free = np.asarray(free)
    if free.ndim != 2 or free.dtype != bool:
        raise ValueError(f"free must be an (H, W) bool array, got {free.dtype} {free.shape}")
    return free


def _check_probs(probs) -> tuple[float, float, float]:
    p = tuple(float(x) for x in probs)
    if len(p) != 3 or any(not np.isfinite(x) or x < 0 for x in p) or abs(sum(p) - 1) > 1e-6:
        raise ValueError(f"probs must be three non-negative numbers summing to 1, got {probs}")
    if p[0] <= 0:
        raise ValueError("probs[0] (forward) must be positive: otherwise no collision ever happens")
    return p


def turn_matrix(probs=DEFAULT_PROBS) -> np.ndarray:
    """(4, 4) float64 M[h, g] = P(the next forward move is made with heading g | heading h
    now): pf (I - T)^-1 with T the one-turn transition matrix (all numbers of turns
    before the forward move, summed exactly)."""
    pf, pl, pr = _check_probs(probs)
    T = np.zeros((4, 4))
    for h in range(4):
        T[h, (h + 1) % 4] += pl
        T[h, (h - 1) % 4] += pr
    return pf * np.linalg.solve(np.eye(4) - T, np.eye(4))


def _ahead(free: np.ndarray):
    """blocked (H, W, 4) bool: the cell ahead is blocked (or off the map); and a function
    shifting an (H, W, 4) array so out[r, c, k] = x[cell ahead of (r, c) along k, k]
    (0 where blocked)."""
    H, W = free.shape
    fp = np.pad(free, 1, constant_values=False)
    blocked = np.stack([~fp[1 + dr:1 + dr + H, 1 + dc:1 + dc + W] for dr, dc in DIRECTIONS], -1)

    def shift(x):
        xp = np.pad(x, ((1, 1), (1, 1), (0, 0)))
        out = np.stack([xp[1 + dr:1 + dr + H, 1 + dc:1 + dc + W, k]
                        for k, (dr, dc) in enumerate(DIRECTIONS)], -1)
        return np.where(blocked, 0.0, out)

    return blocked, shift


def exact_hitting_distribution(free, probs=DEFAULT_PROBS, t_max: int = 30) -> np.ndarray:
    """P(t | cell, heading), exact (float64): (H, W, 4, t_max + 1), index t < t_max is
    P(t) and index t_max is the tail P(t >= t_max) (the same layout as the capped labels
    with cap = t_max). Blocked cells are all zeros; every free state sums to 1 (up to
    float rounding). See the module docstring for the recursion."""
    free = check_free(free)
    if int(t_max) < 1:
        raise ValueError("t_max must be >= 1")
    t_max = int(t_max)
    M = turn_matrix(probs)
    blocked, shift = _ahead(free)
    b = blocked.astype(np.float64)
    mask = free[..., None, None].astype(np.float64)
    out = np.zeros(free.shape + (4, t_max + 1))
    f = b @ M.T  # P(0)
    out[..., 0] = f
    q = np.ones(free.shape + (4,))  # P(t >= 0)
    q = shift(q) @ M.T  # P(t >= 1)
    for t in range(1, t_max):
        f = shift(f) @ M.T
        out[..., t] = f
        q = shift(q) @ M.T
    out[..., t_max] = q
    return out * mask


def exact_mean_hitting_time(free, probs=DEFAULT_PROBS) -> np.ndarray:
    """E[t | cell, heading] (H, W, 4) float64, NaN at blocked cells: the absorbing chain's
    linear system E(c, h) = sum_g M[h, g] (1 - b(c, g)) (1 + E(c + g, g)), solved sparse."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    free = check_free(free)
    M = turn_matrix(probs)
    blocked, _ = _ahead(free)
    H, W = free.shape
    idx = -np.ones((H, W), np.int64)
    cells = np.argwhere(free)
    idx[free] = np.arange(len(cells))
    n = 4 * len(cells)
    rows, cols, vals = [], [], []
    bvec = np.zeros(n)
    for g, (dr, dc) in enumerate(DIRECTIONS):
        ok = ~blocked[cells[:, 0], cells[:, 1], g]
        src = np.nonzero(ok)[0]
        dst = idx[cells[src, 0] + dr, cells[src, 1] + dc]
        for h in range(4):
            rows.append(4 * src + h)
            cols.append(4 * dst + g)
            vals.append(np.full(len(src), M[h, g]))
            bvec[4 * src + h] += M[h, g]
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n, n))
    e = spla.spsolve((sp.identity(n, format="csr") - A).tocsc(), bvec)
    out = np.full((H, W, 4), np.nan)
    out[cells[:, 0], cells[:, 1]] = e.reshape(-1, 4)
    return out


def min_moves_to_collision(free) -> np.ndarray:
    """(H, W) int64: the fewest forward moves before a collision from each free cell (any
    heading, turns free): the 4-connected breadth-first distance to the nearest cell with
    a blocked 4-neighbour (which then bumps at 0). -1 at blocked cells. This is the true
    DF_min of the grid world whenever turns have positive probability."""
    from collections import deque

    free = check_free(free)
    blocked, _ = _ahead(free)
    dist = np.full(free.shape, -1, np.int64)
    dq = deque()
    for r, c in np.argwhere(free & blocked.any(-1)):
        dist[r, c] = 0
        dq.append((r, c))
    H, W = free.shape
    while dq:
        r, c = dq.popleft()
        for dr, dc in DIRECTIONS:
            rr, cc = r + dr, c + dc
            if 0 <= rr < H and 0 <= cc < W and free[rr, cc] and dist[rr, cc] < 0:
                dist[rr, cc] = dist[r, c] + 1
                dq.append((rr, cc))
    return dist


def distance_transform(free) -> np.ndarray:
    """(H, W) float64: Euclidean distance (in cells, centre to centre) from each cell to
    the nearest blocked cell, off-map cells counting as blocked; 0 at blocked cells
    (scipy.ndimage.distance_transform_edt on host; a figure helper). A free cell at
    distance d from a straight wall makes d - 1 forward moves before bumping into it."""
    from scipy.ndimage import distance_transform_edt

    free = check_free(free)
    return distance_transform_edt(np.pad(free, 1, constant_values=False))[1:-1, 1:-1]


def df_min(P, eps: float = 0.0) -> np.ndarray:
    """Eq. 1: the first t with max over headings of P(t | x, alpha) > eps.

    P: (..., A, K) distributions (the last class may be a tail). Returns (...) int64;
    K - 1 (the last class) where no class passes, i.e. "K - 1 or more"."""
    P = np.asarray(P)
    ok = P.max(-2) > eps
    return np.where(ok.any(-1), np.argmax(ok, -1), P.shape[-1] - 1)


def df_mean(mean) -> np.ndarray:
    """DF_mean: min over headings (axis -1) of the mean hitting time (..., A) -> (...)."""
    return np.min(np.asarray(mean), -1)


def exact_estimates(free, probs=DEFAULT_PROBS, t_max: int = 64):
    """(DF_min, DF_mean), each (H, W) float64, NaN at blocked cells, from the exact
    distribution (support minimum over t < t_max) and the exact mean."""
    free = check_free(free)
    P = exact_hitting_distribution(free, probs, t_max)
    mn = np.where(free, df_min(P).astype(np.float64), np.nan)
    me = np.where(free, df_mean(exact_mean_hitting_time(free, probs)), np.nan)
    return mn, me


# ------------------------------------------------------------------------- sampling
def all_states(free) -> np.ndarray:
    """(n, 3) int32 (row, col, heading) of every free cell and heading, cells in row-major
    order, headings innermost."""
    cells = np.argwhere(check_free(free))
    s = np.repeat(cells, 4, 0)
    return np.concatenate([s, np.tile(np.arange(4), len(cells))[:, None]], 1).astype(np.int32)


def _action(u, cdf):
    return (u >= cdf[0]).astype(jnp.int32) + (u >= cdf[1]).astype(jnp.int32)


def _step(freep, state, u, cdf):
    """One action of every walk. state: r, c, k (int32, unpadded coords), t (forward moves
    so far), done (bool). Returns the new state, the action and the collided flag."""
    r, c, k, t, done = state
    a = _action(u, cdf)
    d = jnp.asarray(DIRECTIONS, jnp.int32)[k]
    rr, cc = r + d[:, 0], c + d[:, 1]
    blocked = ~freep[rr + 1, cc + 1]
    fwd = (a == FORWARD) & ~done
    coll = fwd & blocked
    move = fwd & ~blocked
    r = jnp.where(move, rr, r)
    c = jnp.where(move, cc, c)
    k = jnp.where(done, k, jnp.where(a == TURN_LEFT, (k + 1) % 4,
                                     jnp.where(a == TURN_RIGHT, (k + 3) % 4, k)))
    t = t + move.astype(jnp.int32)
    return (r, c, k, t, done | coll), a, coll


@partial(jax.jit, static_argnames=("max_actions",))
def _sample(freep, starts, key, cdf, max_actions: int):
    n = starts.shape[0]
    state = (starts[:, 0], starts[:, 1], starts[:, 2], jnp.zeros(n, jnp.int32),
             jnp.zeros(n, bool))

    def cond(carry):
        s, st = carry
        return (s < max_actions) & ~jnp.all(st[4])

    def body(carry):
        s, st = carry
        u = jax.random.uniform(jax.random.fold_in(key, s), (n,))
        st, _, _ = _step(freep, st, u, cdf)
        return s + 1, st

    _, st = jax.lax.while_loop(cond, body, (jnp.int32(0), state))
    return st[3], st[4]


@partial(jax.jit, static_argnames=("n_actions",))
def _trace(freep, starts, key, cdf, n_actions: int):
    n = starts.shape[0]
    state = (starts[:, 0], starts[:, 1], starts[:, 2], jnp.zeros(n, jnp.int32),
             jnp.zeros(n, bool))

    def body(st, s):
        u = jax.random.uniform(jax.random.fold_in(key, s), (n,))
        r, c, k = st[0], st[1], st[2]
        # record as a walk that keeps going: after a collision it is not "done" here
        st2, a, coll = _step(freep, (r, c, k, st[3], jnp.zeros(n, bool)), u, cdf)
        return st2, (a, coll)

    _, (a, coll) = jax.lax.scan(body, state, jnp.arange(n_actions))
    return a.T, coll.T


def _prep(free, probs, starts):
    free = check_free(free)
    pf, pl, pr = _check_probs(probs)
    starts = np.asarray(starts, np.int32).reshape(-1, 3)
    if len(starts) and not free[starts[:, 0], starts[:, 1]].all():
        raise ValueError("every start must be a free cell")
    freep = jnp.asarray(np.pad(free, 1, constant_values=False))
    cdf = jnp.asarray([pf, pf + pl], jnp.float32)
    return freep, jnp.asarray(starts), cdf


def sample_hitting_times(free, probs=DEFAULT_PROBS, starts=None, samples: int = 1,
                         key=None, max_actions: int = 4096):
    """Sampled hitting times of independent walks.

    starts: (n, 3) int (row, col, heading), default `all_states(free)`; each start gets
    `samples` walks. Returns (times (n, samples) int32, censored (n, samples) bool):
    times = forward moves before the first collision; walks still without a collision
    after `max_actions` actions are censored and get the forward moves made so far (a
    lower bound). The loop stops as soon as every walk has collided."""
    if starts is None:
        starts = all_states(free)
    key = jax.random.key(0) if key is None else key
    freep, st, cdf = _prep(free, probs, starts)
    n = st.shape[0]
    rep = jnp.repeat(st, int(samples), 0)
    t, done = _sample(freep, rep, key, cdf, int(max_actions))
    return (np.asarray(t).reshape(n, samples), ~np.asarray(done).reshape(n, samples))


def sample_walks(free, probs=DEFAULT_PROBS, starts=None, key=None, n_actions: int = 256):
    """Fixed-length walk records (action (n, n_actions) int32 `config.FORWARD`/`TURN_LEFT`
    /`TURN_RIGHT`, collided (n, n_actions) bool), one walk per start, with the same
    random numbers as `sample_hitting_times(..., samples=1)`: its times equal
    `replay.steps_to_collision(action, collided, cap)[0][:, 0]` for walks that collide
    within n_actions. After a collision these walks just go on (no turn-around)."""
    if starts is None:
        starts = all_states(free)
    key = jax.random.key(0) if key is None else key
    freep, st, cdf = _prep(free, probs, starts)
    a, c = _trace(freep, st, key, cdf, int(n_actions))
    return np.asarray(a), np.asarray(c)


def empirical_distribution(times, K: int) -> np.ndarray:
    """(..., n) sampled times -> (..., K) frequencies, the last class "K - 1 or more"."""
    t = np.minimum(np.asarray(times), K - 1)
    return (t[..., None] == np.arange(K)).mean(-2)


class SampledEstimates(NamedTuple):
    n: int
    df_min: np.ndarray  # (H, W) float64, NaN at blocked cells
    df_mean: np.ndarray  # (H, W) float64, NaN at blocked cells
    censored: float  # fraction of the walks used that were censored


def estimates_from_samples(free, times, censored) -> SampledEstimates:
    """DF estimates from sampled times (n_free_cells * 4, n) in `all_states` order:
    DF_min = min over headings and samples (censored samples ignored; the minimum of the
    empirical distribution's support, `df_min` of it); DF_mean = min over headings of the
    sample mean (censored samples enter with their lower bound)."""
    free = check_free(free)
    times = np.asarray(times)
    censored = np.asarray(censored, bool)
    n = times.shape[-1]
    tm = np.where(censored, np.iinfo(np.int32).max, times).reshape(-1, 4, n)
    mn = tm.min((-1, -2)).astype(np.float64)
    mn[mn == np.iinfo(np.int32).max] = np.nan
    me = times.reshape(-1, 4, n).mean(-1).min(-1)
    out_min = np.full(free.shape, np.nan)
    out_mean = np.full(free.shape, np.nan)
    out_min[free] = mn
    out_mean[free] = me
    return SampledEstimates(n, out_min, out_mean, float(censored.mean()) if censored.size else 0.0)


def sampled_estimates(free, probs=DEFAULT_PROBS, samples: int = 16, key=None,
                      max_actions: int = 4096) -> SampledEstimates:
    """DF_min and DF_mean estimated from `samples` independent walks per (cell, heading)
    (the paper's Fig. 2(C) setting: independent walks from every cell)."""
    t, c = sample_hitting_times(free, probs, None, samples, key, max_actions)
    return estimates_from_samples(free, t, c)


def convergence_curves(free, probs=DEFAULT_PROBS, sample_counts=(1, 2, 4, 8, 16, 32, 64, 128),
                       key=None, cells=None, max_actions: int = 4096) -> dict:
    """Estimates from the first n of max(sample_counts) walks per (cell, heading), for
    each n, against the exact values, over the free cells in `cells` ((H, W) bool,
    default all free cells).

    Returns a dict of float64 arrays over n: "n", "min_est" / "mean_est" (the estimates
    averaged over the cells), "min_mae" / "mean_mae" (mean absolute error against the
    exact DF_min / DF_mean), and scalars "exact_min" / "exact_mean" (exact values averaged
    over the cells), "censored" (fraction of censored walks)."""
    free = check_free(free)
    counts = sorted({int(n) for n in sample_counts})
    if counts[0] < 1:
        raise ValueError("sample counts must be >= 1")
    sel = free if cells is None else (free & np.asarray(cells, bool))
    if not sel.any():
        raise ValueError("no free cell selected")
    ex_min, ex_mean = exact_estimates(free, probs)
    t, c = sample_hitting_times(free, probs, None, counts[-1], key, max_actions)
    out = {k: [] for k in ("min_est", "mean_est", "min_mae", "mean_mae")}
    for n in counts:
        e = estimates_from_samples(free, t[:, :n], c[:, :n])
        out["min_est"].append(np.nanmean(e.df_min[sel]))
        out["mean_est"].append(np.mean(e.df_mean[sel]))
        out["min_mae"].append(np.nanmean(np.abs(e.df_min - ex_min)[sel]))
        out["mean_mae"].append(np.mean(np.abs(e.df_mean - ex_mean)[sel]))
    res = {k: np.asarray(v) for k, v in out.items()}
    res["n"] = np.asarray(counts, np.float64)
    res["exact_min"] = float(ex_min[sel].mean())
    res["exact_mean"] = float(ex_mean[sel].mean())
    res["censored"] = float(c.mean())
    return res
