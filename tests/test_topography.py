import numpy as np
import pytest
from scipy.stats import mannwhitneyu

from crjax.evaluate import topography as topo
from crjax.evaluate.topography import CORNER, CROWDED, HALLWAY, NONE, OPEN, WALL
from crjax.sim import gridworld as gw

LOG2 = np.log(2)


def _rand_P(seed, n=12, A=8, K=11):
    return np.random.default_rng(seed).dirichlet(np.full(K, 0.7), size=(n, A))


# ----------------------------------------------------------------------- divergences
@pytest.mark.parametrize("kind", ["js", "skl"])
def test_divergence_properties(kind):
    P = _rand_P(0)
    for s in range(8):  # identical and rotated copies are at distance 0, the shift is found
        d, shift = topo.aligned_divergence(P[0], np.roll(P[0], s, axis=0), kind, return_shift=True)
        assert d < 1e-12 and shift == s  # p2[(a + s) mod A] = p1[a]
    D = topo.pairwise_divergence(P, kind)
    assert D.shape == (12, 12)
    np.testing.assert_array_equal(D, D.T)
    assert np.all(np.diag(D) == 0) and np.all(D >= 0)
    assert D[~np.eye(12, dtype=bool)].min() > 1e-3
    # the matrix agrees with the pairwise function, and is invariant to rotating points
    ref = np.array([[topo.aligned_divergence(P[i], P[j], kind) for j in range(12)]
                    for i in range(12)])
    np.fill_diagonal(ref, 0)
    np.testing.assert_allclose(D, ref, atol=1e-12)
    rot = np.stack([np.roll(P[i], i, axis=0) for i in range(12)])
    np.testing.assert_allclose(topo.pairwise_divergence(rot, kind), D, atol=1e-12)
    # the minimum over shifts is at most the unaligned divergence
    assert np.all(D <= topo.divergence(P[:, None], P[None], kind).mean(-1) + 1e-12)
    # chunking does not change the result
    np.testing.assert_allclose(topo.pairwise_divergence(P, kind, max_chunk_elems=100), D,
                               atol=1e-14)


def test_js_bounds_and_known_values():
    p, q = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    # disjoint supports: JS = log 2 (up to the eps smoothing), SKL large but finite
    assert topo.divergence(p, q, "js") == pytest.approx(LOG2, abs=1e-4)
    skl = topo.divergence(p, q, "skl")
    assert np.isfinite(skl) and skl > 20
    # hand-worked: p = (1/2, 1/2), q = (1, 0) -> m = (3/4, 1/4)
    # JS = 1/2 [1/2 log(2/3) + 1/2 log 2] + 1/2 log(4/3)
    js = 0.5 * (0.5 * np.log(0.5 / 0.75) + 0.5 * np.log(0.5 / 0.25)) + 0.5 * np.log(1 / 0.75)
    assert topo.divergence([0.5, 0.5], [1, 0], "js") == pytest.approx(js, abs=1e-5)
    # hand-worked SKL: p = (0.8, 0.2), q = (0.4, 0.6): sum (p - q) log(p / q)
    skl = 0.4 * np.log(2) - 0.4 * np.log(1 / 3)
    assert topo.divergence([0.8, 0.2], [0.4, 0.6], "skl") == pytest.approx(skl, rel=1e-5)
    # unnormalised inputs are normalised
    assert topo.divergence([4, 1], [2, 3], "skl") == pytest.approx(skl, rel=1e-5)
    P = _rand_P(1, n=30, K=5)
    D = topo.pairwise_divergence(P, "js")
    assert D.max() <= LOG2
    # two headings: the alignment picks the better of the two assignments
    a = np.array([[0.8, 0.2], [0.4, 0.6]])
    b = a[::-1]
    assert topo.aligned_divergence(a, b, "skl") < 1e-12
    c = np.array([[0.8, 0.2], [0.8, 0.2]])
    assert topo.aligned_divergence(a, c, "skl") == pytest.approx(skl / 2, rel=1e-5)


def test_divergence_bad_input():
    with pytest.raises(ValueError, match="kind"):
        topo.aligned_divergence(_rand_P(0)[0], _rand_P(0)[1], "kl")
    with pytest.raises(ValueError, match="non-negative"):
        topo.divergence([-0.1, 1.1], [0.5, 0.5])
    with pytest.raises(ValueError, match="positive sum"):
        topo.divergence([0.0, 0.0], [0.5, 0.5])
    with pytest.raises(ValueError, match="differ"):
        topo.aligned_divergence(np.ones((4, 3)), np.ones((8, 3)))


# --------------------------------------------------------------------------- AUROC
def test_auroc_hand_worked_and_scipy():
    # positives 0.9, 0.4, 0.4; negatives 0.4, 0.1: pairs (pos > neg) = 2 + 1 + 1,
    # ties (0.4, 0.4) twice count 1/2 each -> (4 + 1) / 6
    assert topo.auroc([0.9, 0.4, 0.4, 0.4, 0.1], [1, 1, 1, 0, 0]) == pytest.approx(5 / 6)
    assert topo.auroc([1, 2, 3], [0, 0, 1]) == 1.0
    assert topo.auroc([1, 2, 3], [1, 0, 0]) == 0.0
    assert topo.auroc([5, 5, 5, 5], [1, 0, 1, 0]) == 0.5
    assert np.isnan(topo.auroc([1, 2], [1, 1]))
    rng = np.random.default_rng(0)
    for _ in range(5):
        s = np.round(rng.normal(size=300), 1)  # many ties
        y = rng.random(300) < 0.3 + 0.2 * (s > 0)
        u = mannwhitneyu(s[y], s[~y], alternative="two-sided").statistic
        assert topo.auroc(s, y) == pytest.approx(u / (y.sum() * (~y).sum()), abs=1e-12)


def test_same_type_auroc_protocol():
    types = np.array([OPEN, OPEN, CROWDED, CROWDED, WALL, NONE])
    # a distance that separates open/crowded perfectly but not walls
    D = np.array([
        [0, 1, 5, 5, 1, 0],
        [1, 0, 5, 5, 1, 0],
        [5, 5, 0, 1, 1, 0],
        [5, 5, 1, 0, 1, 0],
        [1, 1, 1, 1, 0, 0],
        [0, 0, 0, 0, 0, 0],
    ], float)
    res = topo.same_type_auroc(D, types)
    assert res["open vs crowded"] == 1.0
    # all pairs of the 5 typed points: same = (0,1), (2,3) at distance 1; different: 4
    # at 5, 4 at 1 -> P(same closer) = (4 + 4 / 2) / 8 = 0.75
    assert res["all"] == pytest.approx(0.75)
    assert set(res) == {"all", "open vs wall", "open vs crowded", "wall vs crowded"}
    # open vs wall: same (0,1) at 1; different (0,4), (1,4) at 1: all ties
    assert res["open vs wall"] == 0.5
    # "none" points are dropped (their zero distances would otherwise count)
    assert "none" not in " ".join(res)
    # against the brute-force definition on random data, with a pair mask
    rng = np.random.default_rng(1)
    t = rng.integers(0, 5, 40)
    X = rng.normal(size=(40, 3)) + t[:, None]
    D = np.linalg.norm(X[:, None] - X[None], axis=-1)
    scene = np.arange(40) % 4
    mask = scene[:, None] != scene[None, :]
    res = topo.same_type_auroc(D, t, pair_mask=mask)
    i, j = np.triu_indices(40, 1)
    ok = mask[i, j]
    pos = -D[i, j][ok][t[i][ok] == t[j][ok]]
    neg = -D[i, j][ok][t[i][ok] != t[j][ok]]
    brute = np.mean((pos[:, None] > neg[None]) + 0.5 * (pos[:, None] == neg[None]))
    assert res["all"] == pytest.approx(brute, abs=1e-12)
    assert res["all"] > 0.6


def test_nearest_neighbours():
    x = np.array([0.0, 1.0, 3.0, 3.5, 10.0])
    D = np.abs(x[:, None] - x[None])
    nn = topo.nearest_neighbours(D, 2)
    np.testing.assert_array_equal(nn, [[1, 2], [0, 2], [3, 1], [2, 1], [3, 2]])
    assert not np.any(nn == np.arange(5)[:, None])
    g = np.array([0, 0, 1, 1, 2])
    np.testing.assert_array_equal(topo.nearest_neighbours(D, 1, groups=g)[:, 0], [2, 2, 1, 1, 3])
    with pytest.raises(ValueError, match="candidates"):
        topo.nearest_neighbours(D, 5)


# ------------------------------------------------------------------ location types
CELL = 0.05
N = 160  # 8 m square maps


def _frame(phi):
    yy, xx = (np.mgrid[0:N, 0:N] + 0.5) * CELL
    u = (xx - 4) * np.cos(phi) + (yy - 4) * np.sin(phi)
    v = -(xx - 4) * np.sin(phi) + (yy - 4) * np.cos(phi)
    return u, v


def _pt(phi, a, b):
    return (4 + a * np.cos(phi) - b * np.sin(phi), 4 + a * np.sin(phi) + b * np.cos(phi))


@pytest.mark.parametrize("deg", [0, 22.5, 45, 60])
def test_location_types_hand_made_maps(deg):
    phi = np.radians(deg)
    u, v = _frame(phi)
    maps = {
        OPEN: np.ones((N, N), bool),
        WALL: v > -0.35,  # a wall 0.35 m to one side
        CORNER: (v > -0.3) & (u > -0.4),  # two walls at 0.3 m and 0.4 m
        HALLWAY: np.abs(v) < 0.5,  # a corridor 1 m wide
        CROWDED: np.ones((N, N), bool),
    }
    for a, b in [(0.45, 0.1), (-0.3, 0.4), (-0.2, -0.45), (0.3, -0.5)]:  # 4 pillars
        maps[CROWDED] &= ~((np.abs(u - a) < 0.1) & (np.abs(v - b) < 0.1))
    for want, free in maps.items():
        got = topo.location_types(free, CELL, [_pt(phi, 0.0, 0.0)])
        assert got[0] == want, (deg, topo.TYPE_NAMES[want], topo.TYPE_NAMES[got[0]])
    # a doorway (0.9 m wide, in a 0.2 m thick wall) is a hallway
    door = ~((np.abs(v) < 0.1) & (np.abs(u) > 0.45))
    assert topo.location_types(door, CELL, [_pt(phi, 0, 0)])[0] == HALLWAY
    # a convex corner (outside a box) is a wall; a dead end closed on three sides crowded
    box = ~((u < -0.3) & (v < -0.3))
    assert topo.location_types(box, CELL, [_pt(phi, 0, 0)])[0] == WALL
    dead = (np.abs(v) < 0.5) & (u < 0.4)
    assert topo.location_types(dead, CELL, [_pt(phi, 0, 0)])[0] == CROWDED


def test_location_types_ambiguous_and_blocked():
    room = np.ones((N, N), bool)
    # 1 m from a wall: not open (something within 1.25 m) but against nothing (0.75 m)
    assert topo.location_types(room, CELL, [(4.0, 1.0)])[0] == NONE
    # two walls at 45 degrees: neither a corner nor a hallway
    u, v = _frame(0.0)
    wedge = (v > -0.3) & (v * np.cos(np.radians(45)) - u * np.sin(np.radians(45)) > -0.3)
    d = topo.ray_profile(wedge, CELL, [(4.0, 4.0)], 72, 1.25)[0]
    assert len(topo.obstacle_directions(d, 0.75, CELL)) == 2
    assert topo.location_types(wedge, CELL, [(4.0, 4.0)])[0] == NONE
    # a blocked point, and a point off the map
    blk = room.copy()
    blk[80, 80] = False
    types = topo.location_types(blk, CELL, [(80.5 * CELL, 80.5 * CELL), (-1.0, 2.0)])
    assert list(types) == [NONE, NONE]


def test_ray_profile_is_exact():
    room = np.ones((40, 60), bool)  # 3 m x 2 m at 0.05 m
    d = topo.ray_profile(room, CELL, [(1.0, 0.7)], rays=8, max_dist=5.0)[0]
    np.testing.assert_allclose(d[[0, 2, 4, 6]], [2.0, 1.3, 1.0, 0.7], atol=1e-9)
    np.testing.assert_allclose(d[5], 0.7 * np.sqrt(2), atol=1e-9)  # to the floor, 225 deg
    d = topo.ray_profile(room, CELL, [(1.0, 0.7)], rays=8, max_dist=1.2)[0]
    assert np.isinf(d[0]) and np.isinf(d[2]) and d[4] == pytest.approx(1.0)


def test_location_types_are_deterministic_and_rotate_with_the_map():
    free = np.kron(gw.fig2_map(), np.ones((5, 5), bool))  # 0.5 m grid cells, 0.1 m map cells
    rr, cc = np.nonzero(free)
    sel = np.arange(0, len(rr), 7)
    rr, cc = rr[sel], cc[sel]
    pts = np.stack([(cc + 0.5) * 0.1, (rr + 0.5) * 0.1], 1)
    t1 = topo.location_types(free, 0.1, pts)
    assert np.array_equal(t1, topo.location_types(free, 0.1, pts))
    counts = np.bincount(t1, minlength=6)
    assert np.all(counts[:5] > 0), counts  # every type occurs on this map
    # the map turned by 90 degrees (x, y) -> (-y, x) gives the same types
    H = free.shape[0]
    rot = np.zeros(free.shape[::-1], bool)
    r_all, c_all = np.nonzero(free)
    rot[c_all, H - 1 - r_all] = True
    rot_pts = np.stack([(H - 1 - rr + 0.5) * 0.1, (cc + 0.5) * 0.1], 1)
    assert np.array_equal(topo.location_types(rot, 0.1, rot_pts), t1)


def test_grid_world_distributions_predict_location_types():
    """End to end on the exact grid-world P(t | x, alpha): same-type pairs are closer."""
    free = gw.fig2_map()
    P = gw.exact_hitting_distribution(free, t_max=10)
    rr, cc = np.nonzero(free)
    types = topo.location_types(free, 1.0, np.stack([cc + 0.5, rr + 0.5], 1), near=1.0,
                                open_radius=2.0)
    D = topo.pairwise_divergence(P[rr, cc], "js")
    res = topo.same_type_auroc(D, types)
    assert res["all"] > 0.8, res
