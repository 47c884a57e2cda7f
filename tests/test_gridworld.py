import os

import jax
import numpy as np
import pytest

from crjax.datasets.replay import steps_to_collision
from crjax.report import figures
from crjax.sim import gridworld as gw


def _random_map(seed, h=9, w=11, p=0.2):
    rng = np.random.default_rng(seed)
    return rng.random((h, w)) > p


def _symmetric_turn_matrix(f):
    """Hand-derived M for probs (f, p, p), p = (1 - f) / 2: M is circulant with
    eigenvalues lambda_j = f / (1 - 2 p cos(pi j / 2)) = 1, f, f / (1 + 2 p), f, so
    M[h, h] = (1 + 2 f + g) / 4, M[h, h +- 1] = (1 - g) / 4, M[h, h + 2] = (1 - 2 f + g) / 4
    with g = f / (1 + 2 p)."""
    p = (1 - f) / 2
    g = f / (1 + 2 * p)
    row = np.array([(1 + 2 * f + g) / 4, (1 - g) / 4, (1 - 2 * f + g) / 4, (1 - g) / 4])
    return np.stack([np.roll(row, h) for h in range(4)])


def test_turn_matrix():
    for probs in [(0.6, 0.2, 0.2), (0.5, 0.3, 0.2), (0.2, 0.5, 0.3), (1.0, 0.0, 0.0)]:
        M = gw.turn_matrix(probs)
        np.testing.assert_allclose(M.sum(1), 1, atol=1e-14)
        # the geometric series over the number of turns, summed term by term
        pf, pl, pr = probs
        T = np.zeros((4, 4))
        for h in range(4):
            T[h, (h + 1) % 4] += pl
            T[h, (h - 1) % 4] += pr
        series, Tn = np.zeros((4, 4)), np.eye(4)
        for _ in range(400):
            series += pf * Tn
            Tn = Tn @ T
        np.testing.assert_allclose(M, series, atol=1e-12)
    np.testing.assert_allclose(gw.turn_matrix((0.6, 0.2, 0.2)), _symmetric_turn_matrix(0.6),
                               atol=1e-14)
    # (0.6, 0.2, 0.2) by hand: g = 0.6 / 1.4
    np.testing.assert_allclose(gw.turn_matrix((0.6, 0.2, 0.2))[0],
                               [0.657142857142857, 0.142857142857143, 0.057142857142857,
                                0.142857142857143], atol=1e-12)


@pytest.mark.parametrize("probs", [(0.6, 0.2, 0.2), (0.5, 0.35, 0.15)])
def test_distributions_are_normalised(probs):
    for free in [gw.fig2_map(), _random_map(1)]:
        P = gw.exact_hitting_distribution(free, probs, t_max=25)
        assert P.shape == free.shape + (4, 26)
        assert P.min() >= 0
        np.testing.assert_allclose(P.sum(-1)[free], 1, atol=1e-12)
        assert np.all(P[~free] == 0)
        # a longer horizon agrees on the common classes and splits the tail
        P2 = gw.exact_hitting_distribution(free, probs, t_max=40)
        np.testing.assert_allclose(P2[..., :25], P[..., :25], atol=1e-15)
        np.testing.assert_allclose(P2[..., 25:].sum(-1), P[..., 25], atol=1e-13)


def test_corridor_facing_a_wall_is_a_point_mass():
    L = 9
    free = np.ones((1, L), bool)
    P = gw.exact_hitting_distribution(free, (1.0, 0.0, 0.0), t_max=12)
    for c in range(L):
        np.testing.assert_array_equal(P[0, c, 0], np.eye(13)[L - 1 - c])  # east: L-1-c moves
        np.testing.assert_array_equal(P[0, c, 2], np.eye(13)[c])  # west: c moves
        np.testing.assert_array_equal(P[0, c, 1], np.eye(13)[0])  # north: bump at once
    # beyond t_max the mass is in the tail class
    P = gw.exact_hitting_distribution(free, (1.0, 0.0, 0.0), t_max=4)
    assert P[0, 0, 0, 4] == 1 and P[0, 0, 0, :4].sum() == 0


def _corridor_reference(L, f, t_max):
    """1-wide corridor of L cells, probs (f, p, p), by hand: the next forward move keeps
    the heading with a = M[h, h], reverses it with b = M[h, h + 2] and turns sideways (a
    bump at once) with c = 2 M[h, h + 1]; a move off either end is a bump. A persistent
    1-D walk with killing (the gambler's ruin with sideways absorption). Returns
    R[x, heading (E, N, W, S), t] with the tail at t_max."""
    M = _symmetric_turn_matrix(f)
    a, b, c = M[0, 0], M[0, 2], 2 * M[0, 1]
    # P[t][x, d] for d = +1 (index 0, east) and -1 (index 1, west)
    P = np.zeros((t_max + 1, L, 2))
    S = np.zeros((t_max + 2, L, 2))  # survival P(T >= t)
    S[0] = 1

    def go(arr, x, d):  # value of the forward move from x along d: bump (None) or the next state
        y = x + d
        return None if y < 0 or y >= L else arr[y, 0 if d > 0 else 1]

    for t in range(t_max + 1):
        for x in range(L):
            for di, d in enumerate((1, -1)):
                p, s = c * (t == 0), 0.0
                for w, dd in ((a, d), (b, -d)):
                    nxt = go(P[t - 1] if t else np.zeros((L, 2)), x, dd)
                    if nxt is None:
                        p += w * (t == 0)
                    else:
                        p += w * nxt
                    nxs = go(S[t], x, dd)
                    s += 0.0 if nxs is None else w * nxs
                P[t, x, di] = p
                S[t + 1, x, di] = s
    R = np.zeros((L, 4, t_max + 1))
    R[:, 0, :t_max] = P[:t_max, :, 0].T
    R[:, 2, :t_max] = P[:t_max, :, 1].T
    R[:, 0, t_max] = S[t_max, :, 0]
    R[:, 2, t_max] = S[t_max, :, 1]
    # facing north/south: the wall is ahead and behind, the corridor's two ways sideways
    side = c / 2
    for x in range(L):
        for k in (1, 3):
            for di, d in enumerate((1, -1)):
                y = x + d
                if y < 0 or y >= L:
                    R[x, k, 0] += side
                else:
                    R[x, k, 1:t_max] += side * P[:t_max - 1, y, di]
                    R[x, k, t_max] += side * S[t_max - 1, y, di]
            R[x, k, 0] += a + b
    return R


@pytest.mark.parametrize("L,f", [(1, 0.6), (2, 0.6), (6, 0.6), (7, 0.8)])
def test_corridor_matches_hand_worked_1d_chain(L, f):
    free = np.ones((1, L), bool)
    probs = (f, (1 - f) / 2, (1 - f) / 2)
    P = gw.exact_hitting_distribution(free, probs, t_max=15)
    R = _corridor_reference(L, f, 15)
    np.testing.assert_allclose(P[0], R, atol=1e-13)
    # closed forms: bump at once from an end facing out, or sideways
    M = _symmetric_turn_matrix(f)
    a, b, c = M[0, 0], M[0, 2], 2 * M[0, 1]
    if L >= 2:
        assert P[0, L - 1, 0, 0] == pytest.approx(a + c)
        if L >= 3:
            assert P[0, L // 2, 0, 0] == pytest.approx(c)
        assert P[0, L - 1, 0, 1] == pytest.approx(b * (a + c) if L == 2 else b * c)
    else:
        assert P[0, 0, :, 0] == pytest.approx(np.ones(4))


def test_exact_distribution_matches_monte_carlo():
    free = gw.fig2_map()
    K = 40
    for probs, starts, key in [
        ((0.6, 0.2, 0.2),
         [(r, c, k) for (r, c), k in zip(gw.FIG2_LOCATIONS, (0, 2, 1, 3), strict=True)], 0),
        ((0.5, 0.35, 0.15), [(10, 17, 1), (5, 17, 0)], 1),
    ]:
        P = gw.exact_hitting_distribution(free, probs, t_max=K - 1)
        t, cens = gw.sample_hitting_times(free, probs, starts, 25000, jax.random.key(key))
        assert not cens.any()
        emp = gw.empirical_distribution(t, K)
        for i, (r, c, k) in enumerate(starts):
            tv = 0.5 * np.abs(emp[i] - P[r, c, k]).sum()
            assert tv < 0.02, (probs, (r, c, k), tv)
        # the sample means agree with the exact means within 5 standard errors
        E = gw.exact_mean_hitting_time(free, probs)
        for i, (r, c, k) in enumerate(starts):
            se = t[i].std() / np.sqrt(t.shape[1])
            assert abs(t[i].mean() - E[r, c, k]) < 5 * se


def test_sampled_times_are_steps_to_collision_labels():
    free = gw.fig2_map()
    starts = gw.all_states(free)[::7]
    key = jax.random.key(5)
    t, cens = gw.sample_hitting_times(free, starts=starts, samples=1, key=key)
    action, collided = gw.sample_walks(free, starts=starts, key=key, n_actions=400)
    label, known = steps_to_collision(action, collided, cap=10_000)
    hit = collided.any(1)
    assert hit.mean() > 0.99
    np.testing.assert_array_equal(np.asarray(label)[hit, 0], t[hit, 0])
    # the policy's action frequencies
    np.testing.assert_allclose(np.bincount(action.ravel(), minlength=3) / action.size,
                               [0.6, 0.2, 0.2], atol=0.01)


def test_df_min_is_the_distance_in_steps():
    room = np.ones((7, 7), bool)
    P = gw.exact_hitting_distribution(room, t_max=20)
    dm = gw.df_min(P)
    # centre: 3 forward moves reach the edge cell, the 4th bumps (counted 0)
    assert dm[3, 3] == 3 and dm[0, 0] == 0 and dm[1, 3] == 1 and dm[2, 4] == 2
    # with turns free the support starts at the same t for every heading
    assert np.all(gw.df_min(P[..., None, :]) == dm[..., None])
    edt = gw.distance_transform(room)
    np.testing.assert_array_equal(dm, edt - 1)  # a rectangle: nearest wall is axis-aligned
    # a laser (no turns): the support's minimum is the distance ahead
    Pl = gw.exact_hitting_distribution(room, (1.0, 0.0, 0.0), t_max=20)
    assert [int(gw.df_min(Pl[1, 2, k][None])) for k in range(4)] == [4, 5, 2, 1]
    # any map: equals the 4-connected moves to the nearest cell next to an obstacle
    for free in [gw.fig2_map(), _random_map(3), _random_map(4, 12, 8, 0.35)]:
        P = gw.exact_hitting_distribution(free, (0.5, 0.3, 0.2), t_max=40)
        bfs = gw.min_moves_to_collision(free)
        np.testing.assert_array_equal(gw.df_min(P)[free], bfs[free])
        assert np.all(bfs[free] >= gw.distance_transform(free)[free] - 1 - 1e-12)


def test_mean_overestimates_the_distance():
    for free in [gw.fig2_map(), _random_map(2)]:
        mn, me = gw.exact_estimates(free)
        assert np.all(me[free] > mn[free])
        # the mean agrees with the one of a long exact distribution
        P = gw.exact_hitting_distribution(free, t_max=600)
        E = gw.exact_mean_hitting_time(free)
        assert P[..., -1].max() < 1e-12
        np.testing.assert_allclose((P[..., :-1] * np.arange(600)).sum(-1)[free], E[free], rtol=1e-9)
        assert np.all(np.isnan(E[~free]))
    # the paper's example: the same wall ahead, a wall close behind vs far behind
    near = np.ones((3, 7), bool)
    far = np.ones((3, 27), bool)
    # the agent in the middle row, 3 cells from the east wall, facing east
    En = gw.exact_mean_hitting_time(near)[1, 7 - 4, 0]
    Ef = gw.exact_mean_hitting_time(far)[1, 27 - 4, 0]
    Pn = gw.exact_hitting_distribution(near, t_max=30)[1, 3]
    Pf = gw.exact_hitting_distribution(far, t_max=30)[1, 23]
    assert gw.df_min(Pn) == gw.df_min(Pf) == 1  # the side walls: 1 move, then a bump
    assert En < Ef


def test_distance_transform_brute_force():
    for free in [gw.fig2_map(), _random_map(6), np.ones((1, 5), bool), np.ones((3, 3), bool)]:
        H, W = free.shape
        rr, cc = np.mgrid[-1:H + 1, -1:W + 1]
        blk = np.ones((H + 2, W + 2), bool)
        blk[1:-1, 1:-1] = ~free
        br, bc = rr[blk], cc[blk]
        ref = np.zeros((H, W))
        for r in range(H):
            for c in range(W):
                ref[r, c] = np.sqrt((br - r) ** 2 + (bc - c) ** 2).min()
        np.testing.assert_allclose(gw.distance_transform(free), ref, atol=1e-12)
    assert gw.distance_transform(np.ones((3, 3), bool))[1, 1] == 2


def test_sampled_estimates_and_convergence():
    free = gw.fig2_map()
    est = gw.sampled_estimates(free, samples=8, key=jax.random.key(2))
    assert est.n == 8 and est.censored == 0
    mn, me = gw.exact_estimates(free)
    assert np.all(est.df_min[free] >= mn[free])  # a sampled minimum never undershoots
    assert np.all(np.isnan(est.df_min[~free]))
    cv = gw.convergence_curves(free, sample_counts=(1, 4, 16, 64), key=jax.random.key(3))
    assert list(cv["n"]) == [1, 4, 16, 64]
    assert np.all(np.diff(cv["min_mae"]) <= 0) and cv["min_mae"][-1] < 0.05
    assert np.all(cv["min_est"] >= cv["exact_min"] - 1e-12)
    assert cv["mean_mae"][-1] < 0.5 * cv["mean_mae"][0]
    assert cv["exact_mean"] > cv["exact_min"]
    corner = np.zeros_like(free)
    corner[10:, :5] = True
    cc = gw.convergence_curves(free, sample_counts=(1, 2), key=jax.random.key(3), cells=corner)
    assert cc["exact_min"] == pytest.approx(np.mean(mn[corner & free]))


def test_figure_2(tmp_path):
    path = tmp_path / "fig" / "fig2.png"
    out = figures.figure_2(path, sample_counts=(1, 4, 16), t_show=12, dpi=60)
    assert out == os.fspath(path)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.size[0] > 300 and im.size[1] > 200
    assert [p.name for p in path.parent.iterdir()] == ["fig2.png"]


def test_bad_input():
    free = gw.fig2_map()
    with pytest.raises(ValueError, match="sum"):
        gw.exact_hitting_distribution(free, (0.5, 0.2, 0.2))
    with pytest.raises(ValueError, match="forward"):
        gw.turn_matrix((0.0, 0.5, 0.5))
    with pytest.raises(ValueError, match="bool"):
        gw.exact_hitting_distribution(free.astype(int))
    with pytest.raises(ValueError, match="free cell"):
        gw.sample_hitting_times(free, starts=[(0, 0, 0)])
    with pytest.raises(ValueError, match="equal length"):
        gw.parse_map(["###", "#.##"])
