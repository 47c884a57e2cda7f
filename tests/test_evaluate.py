"""Evaluation core: grid geometry and ground truth, decoding, metrics, accumulation."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage

from crjax.config import CameraConfig
from crjax.datasets import replay as rp
from crjax.evaluate import (
    Accumulator,
    batch_sums,
    chance_baseline,
    choose_epsilon,
    choose_threshold,
    coverage,
    df_from_distribution,
    df_from_floorplan,
    df_from_regression,
    df_metrics,
    eval_grid,
    first_step,
    floorplan_from_df,
    floorplan_iou,
    frame_iou,
    frame_points,
    frame_targets,
    grid_cell,
    headings,
    mean_frame_iou,
    project_grid,
)
from crjax.render import render
from crjax.scene import make_scene

# explicit cameras (not the training default, which may change): pitched down 30 degrees
# with the square from 0.5 m (the ReplayConfig default), and the paper's forward-facing
# camera with the square from 1.5 m
PITCHED = CameraConfig(width=64, height=64, hfov_deg=90.0, height_m=1.5, pitch_deg=-30.0)
FORWARD = CameraConfig(width=64, height=64, hfov_deg=90.0, height_m=1.5, pitch_deg=0.0)
NEAR = {PITCHED: 0.5, FORWARD: 1.5}

K = 11


def _onehot(t, k=K):
    p = np.zeros(k, np.float32)
    p[t] = 1.0
    return p


# ------------------------------------------------------------------ decoding
def test_point_masses_min_over_headings():
    probs = np.stack([_onehot(3), _onehot(7)])[None]            # (1, A=2, K)
    np.testing.assert_allclose(df_from_distribution(probs, 0.5), [0.75])
    np.testing.assert_allclose(df_from_distribution(probs[:, 1:], 0.5), [1.75])
    # with point masses any eps in (0, 1] gives the same answer
    for eps in (1e-3, 0.3, 1.0):
        np.testing.assert_allclose(df_from_distribution(probs, eps), [0.75])


def test_eps_sweep_cumulative_and_pointwise():
    h0 = np.zeros(K, np.float32)
    h0[2], h0[5] = 0.3, 0.7
    h1 = _onehot(4)
    probs = np.stack([h0, h1])                                   # (A, K): max cum 0,0,.3,.3,1
    for eps, t in ((0.1, 2), (0.3, 2), (0.31, 4), (0.99, 4), (1.0, 4)):
        assert int(first_step(probs, eps)) == t, eps
    np.testing.assert_allclose(df_from_distribution(probs, 0.31), 1.0)
    # the draft's rule on the point probabilities: max_alpha P(t) = 0,0,.3,0,1,.7
    for eps, t in ((0.3, 2), (0.5, 4), (1.0, 4), (1.01, K - 1)):
        assert int(first_step(probs, eps, cumulative=False)) == t, eps


def test_uniform_and_saturating():
    uni = np.full((1, K), 1.0 / K, np.float32)                   # cum (t + 1) / 11
    for eps, t in ((0.05, 0), (0.5, 5), (0.95, 10)):
        np.testing.assert_allclose(df_from_distribution(uni, eps), t * 0.25, err_msg=str(eps))
    sat = np.stack([_onehot(K - 1)] * 4)                        # all mass on "10 or more"
    for eps in (0.01, 0.5, 1.0, 1.5):                           # 1.5: never reached -> K-1
        np.testing.assert_allclose(df_from_distribution(sat, eps), 2.5)
    # rounding: a cumulative sum that ends just below 1 still decodes to K-1 at eps = 1
    p = np.full((3, K), 0.1 / (K - 1), np.float32)
    p[:, -1] = 0.9 - 1e-6
    np.testing.assert_allclose(df_from_distribution(p, 1.0), 2.5)


def test_decode_matches_brute_force_batched():
    rng = np.random.default_rng(0)
    probs = rng.dirichlet(np.full(K, 0.3), size=(2, 5, 8)).astype(np.float32)   # (2, 5, A, K)
    eps = rng.uniform(0.05, 0.95, (2, 5)).astype(np.float32)
    got = np.asarray(df_from_distribution(probs, eps))
    assert got.shape == (2, 5)
    cum = np.cumsum(probs, -1).max(-2)
    for i in np.ndindex(2, 5):
        want = next((t for t in range(K) if cum[i][t] >= eps[i]), K - 1)
        assert got[i] == pytest.approx(want * 0.25)


def test_regression_and_headings_and_floorplan():
    steps = np.array([[4.0, 2.5, 7.0], [-1.0, 3.0, 3.0]], np.float32)
    np.testing.assert_allclose(df_from_regression(steps), [0.625, 0.0])
    np.testing.assert_allclose(df_from_regression(steps[:, :1]), [1.0, 0.0])
    np.testing.assert_allclose(df_from_regression(steps, step=1.0), [2.5, 0.0])
    h = np.asarray(headings(32))
    assert h.shape == (32,) and h.max() == pytest.approx(math.pi) and h.min() > -math.pi
    np.testing.assert_allclose(np.diff(h), 2 * math.pi / 32, rtol=1e-5)
    assert np.any(np.abs(h) < 1e-6)
    np.testing.assert_array_equal(floorplan_from_df(np.array([0.0, 0.1, 0.3]), 0.1),
                                  [False, False, True])


@pytest.mark.parametrize("shape", [(64, 64), (2, 20, 30)])
def test_df_from_floorplan_matches_scipy(shape):
    rng = np.random.default_rng(1)
    free = rng.random(shape) < 0.9
    free[..., 3, 4] = False                                      # at least one obstacle
    cell = 0.0625
    got = np.asarray(df_from_floorplan(free, cell))
    got_pad = np.asarray(df_from_floorplan(free, cell, outside_free=False))
    for i in np.ndindex(shape[:-2]):
        ref = ndimage.distance_transform_edt(free[i]) * cell
        np.testing.assert_allclose(got[i], ref, atol=1e-5)
        ref_pad = ndimage.distance_transform_edt(np.pad(free[i], 1))[1:-1, 1:-1] * cell
        np.testing.assert_allclose(got_pad[i], ref_pad, atol=1e-5)
    assert np.all(got_pad <= got + 1e-6) and np.all(got[~free] == 0)
    # no obstacle at all: the clip value (default the grid diagonal, or max_dist)
    allfree = np.ones((16, 16), bool)
    assert np.all(np.asarray(df_from_floorplan(allfree, 0.1, max_dist=2.5)) == pytest.approx(2.5))
    assert np.asarray(df_from_floorplan(allfree, 0.1)).min() > math.hypot(1.6, 1.6)
    # a thresholded DF round-trips through the transform (jit-able)
    jitted = jax.jit(df_from_floorplan, static_argnums=(1, 2, 3))
    np.testing.assert_allclose(jitted(free[..., :, :], cell, None, True), got, atol=1e-6)


# ------------------------------------------------------------------ metrics
def test_df_metrics_hand_computed():
    pred = np.array([0.5, 1.0, 2.0, 0.0, 9.0], np.float32)
    gt = np.array([0.5, 0.5, 1.0, 0.2, np.nan], np.float32)
    mask = np.array([1, 1, 1, 1, 0], bool)
    m = df_metrics(pred, gt, mask)
    assert int(m["count"]) == 4
    assert float(m["mae"]) == pytest.approx(1.7 / 4)
    assert float(m["rmse"]) == pytest.approx(math.sqrt(1.29 / 4))
    assert float(m["within"]) == pytest.approx(0.5)                # errors 0 and 0.2 (< 0.25)
    assert float(m["overestimate"]) == pytest.approx(0.5)
    assert float(df_metrics(pred, gt, mask, t=0.6)["within"]) == pytest.approx(0.75)
    empty = df_metrics(pred, gt, np.zeros(5, bool))
    assert int(empty["count"]) == 0 and math.isnan(float(empty["mae"]))
    # chance: a constant broadcast against the ground truth
    c = df_metrics(chance_baseline(0.5), gt, mask)
    assert float(c["mae"]) == pytest.approx((0 + 0 + 0.5 + 0.3) / 4)
    assert chance_baseline(0.5, (2, 3)).shape == (2, 3)


def test_floorplan_iou_hand_computed():
    pred = np.array([1, 1, 0, 0, 1, 0], bool)
    gt = np.array([1, 0, 1, 0, 1, 1], bool)
    mask = np.array([1, 1, 1, 1, 1, 0], bool)
    m = floorplan_iou(pred, gt, mask)
    assert (int(m["tp"]), int(m["fp"]), int(m["fn"])) == (2, 1, 1)
    assert float(m["iou"]) == pytest.approx(0.5)
    assert float(m["precision"]) == pytest.approx(2 / 3)
    assert float(m["recall"]) == pytest.approx(2 / 3)
    assert float(floorplan_iou(pred, gt)["iou"]) == pytest.approx(2 / 5)
    # per frame: frame 1 has no free point at all (empty union) and is left out
    p2 = np.stack([pred.reshape(2, 3), np.zeros((2, 3), bool)])
    g2 = np.stack([gt.reshape(2, 3), np.zeros((2, 3), bool)])
    fr = frame_iou(p2, g2)
    assert float(fr["iou"][0]) == pytest.approx(0.4) and math.isnan(float(fr["iou"][1]))
    assert float(mean_frame_iou(p2, g2)) == pytest.approx(0.4)


def test_accumulator_equals_metrics_on_concatenated_data():
    rng = np.random.default_rng(2)
    F, n = 7, 8
    gt = rng.uniform(0, 2.5, (F, n, n)).astype(np.float32)
    pred = (gt + rng.normal(0, 0.3, gt.shape)).astype(np.float32)
    mask = rng.random(gt.shape) < 0.8
    gt_free = gt > 0.4
    pred_free = pred > 0.4
    acc = Accumulator()
    step = jax.jit(batch_sums)
    for sl in (slice(0, 3), slice(3, 4), slice(4, 7)):
        acc.add(step(pred[sl], gt[sl], mask[sl], pred_free[sl], gt_free[sl], mask[sl]))
    r = acc.result()
    want = df_metrics(pred, gt, mask)
    for k in ("mae", "rmse", "within", "overestimate"):
        assert r[k] == pytest.approx(float(want[k]), rel=1e-5), k
    assert r["count"] == int(want["count"])
    fp = floorplan_iou(pred_free, gt_free, mask)
    assert r["pooled_iou"] == pytest.approx(float(fp["iou"]), rel=1e-6)
    assert r["pooled_precision"] == pytest.approx(float(fp["precision"]), rel=1e-6)
    assert r["iou"] == pytest.approx(float(mean_frame_iou(pred_free, gt_free, mask)), rel=1e-5)
    assert r["frames"] == F
    # merging two accumulators = one over all batches; an empty one gives NaN
    a, b = Accumulator(), Accumulator()
    a.add(batch_sums(pred[:2], gt[:2], mask[:2], pred_free[:2], gt_free[:2], mask[:2]))
    b.add(batch_sums(pred[2:], gt[2:], mask[2:], pred_free[2:], gt_free[2:], mask[2:]))
    assert (a + b).result()["mae"] == pytest.approx(r["mae"], rel=1e-6)
    assert math.isnan(Accumulator().result()["mae"])


def test_choose_epsilon_and_threshold():
    rng = np.random.default_rng(3)
    t_true = rng.integers(2, 8, size=(4, 16))
    probs = np.zeros((4, 16, 2, K), np.float32)
    i, j = np.indices(t_true.shape)
    probs[i, j, 0, t_true - 2] = 0.15                           # cum: .15 @ t-2, .65 @ t, 1
    probs[i, j, 0, t_true] = 0.5
    probs[i, j, 0, t_true + 3] = 0.35
    probs[..., 1, K - 1] = 1.0                                  # a heading facing open space
    gt = t_true * 0.25
    mask = np.ones(gt.shape, bool)
    cands = np.array([0.05, 0.1, 0.4, 0.8, 0.95], np.float32)
    best, maes = choose_epsilon(probs, gt, mask, cands)
    assert float(best) == pytest.approx(0.4)
    np.testing.assert_allclose(maes, [0.5, 0.5, 0.0, 0.75, 0.75], atol=1e-6)
    for e, m in zip(cands, np.asarray(maes), strict=True):
        mae = df_metrics(df_from_distribution(probs, e), gt, mask)["mae"]
        assert float(mae) == pytest.approx(m, abs=1e-6)
    # thresholds: free points have df >= 0.3, occupied ones <= 0.1
    gt_free = rng.random((5, 8, 8)) < 0.6
    df = np.where(gt_free, rng.uniform(0.3, 2, gt_free.shape), rng.uniform(0, 0.1, gt_free.shape))
    thr = np.array([0.0, 0.05, 0.2, 0.5], np.float32)
    for per_frame in (True, False):
        best, ious = choose_threshold(df, gt_free, None, thr, per_frame=per_frame)
        assert float(best) == pytest.approx(0.2) and float(ious[2]) == pytest.approx(1.0)
        ref = [float(mean_frame_iou(df > c, gt_free) if per_frame
                     else floorplan_iou(df > c, gt_free)["iou"]) for c in thr]
        np.testing.assert_allclose(ious, ref, rtol=1e-6)


# ------------------------------------------------------------------ grid geometry
def test_eval_grid_corners_and_orientation():
    g = np.asarray(eval_grid(64))
    c = grid_cell(64)
    assert g.shape == (64, 64, 2) and c == pytest.approx(0.0625)
    np.testing.assert_allclose(g[0, 0], [4.5 - c / 2, 2.0 - c / 2], atol=1e-6)     # far left
    np.testing.assert_allclose(g[0, -1], [4.5 - c / 2, -2.0 + c / 2], atol=1e-6)   # far right
    np.testing.assert_allclose(g[-1, 0], [0.5 + c / 2, 2.0 - c / 2], atol=1e-6)    # near left
    np.testing.assert_allclose(g[-1, -1], [0.5 + c / 2, -2.0 + c / 2], atol=1e-6)  # near right
    assert np.all(rp.in_square(g[..., 0], g[..., 1], rp.ReplayConfig()))
    g4 = np.asarray(eval_grid(4, rp.ReplayConfig(square_near=1.0, square_size=2.0)))
    np.testing.assert_allclose(g4[:, 0, 0], [2.75, 2.25, 1.75, 1.25])
    np.testing.assert_allclose(g4[0, :, 1], [0.75, 0.25, -0.25, -0.75])


def test_frame_points_and_projection():
    g = eval_grid(64)
    pose = jnp.asarray([1.3, -0.7, 2.1], jnp.float32)
    world = frame_points(pose, g)
    f, left, _ = rp.ground_frame(
        pose, jnp.concatenate([world, jnp.zeros(world.shape[:-1] + (1,))], -1))
    np.testing.assert_allclose(np.stack([f, left], -1), g, atol=1e-5)
    # projection does not depend on the pose; image-like layout
    pix, z, ok = map(np.asarray, rp.floor_projection(pose, world, PITCHED))
    pix0, z0, ok0 = map(np.asarray, project_grid(g, PITCHED))
    edge = np.any((np.abs(pix0) < 1e-3) | (np.abs(pix0 - 64) < 1e-3), -1)  # rounding there
    np.testing.assert_array_equal(ok[~edge], ok0[~edge])
    np.testing.assert_allclose(pix[ok & ok0], pix0[ok & ok0], atol=2e-3)
    assert ok[0].all() and ok[:, 31:33].all()                    # far row, centre columns
    assert not ok[-1, 0] and not ok[-1, -1]                      # near corners out of view
    assert np.all(np.diff(pix0[:, 32, 1]) > 0)                   # rows go down the image
    assert np.all(np.diff(pix0[0, :, 0]) > 0)                    # columns go right
    assert np.all(np.diff(z0[:, 32]) < 0)                        # nearer rows, less depth
    frac = coverage(PITCHED)
    assert frac == pytest.approx(ok0.mean()) and 0.94 < frac < 0.96     # 3898 / 4096
    # the forward-facing camera sees the floor from 1.5 m ahead (not the default square)
    assert coverage(FORWARD) < 0.8
    frac = coverage(FORWARD, eval_grid(64, rp.ReplayConfig(square_near=1.5)))
    assert 0.97 < frac < 0.99                                           # 4032 / 4096


# ------------------------------------------------------------------ ground truth on a scene
def _wall_scene():
    """7 m (x) by 6 m (y) of open floor, sealed border, a full-height wall at x in
    [4.0, 4.1] m."""
    h = np.zeros((120, 140), np.float32)
    h[:, 80:82] = 2.6
    return make_scene(h, cell=0.05)


@pytest.mark.parametrize("cam", [PITCHED, FORWARD], ids=["pitched", "forward"])
def test_frame_targets_distance_free_and_occlusion(cam):
    scene = _wall_scene()
    pose = jnp.asarray([0.5, 3.0, 0.0], jnp.float32)            # facing +x, the wall 3.5 m ahead
    out = render(scene, pose, cam)
    g = eval_grid(64, rp.ReplayConfig(square_near=NEAR[cam]))
    targets = jax.jit(frame_targets, static_argnums=(2,))  # one program, not op by op
    tg = targets(scene, pose, cam, g, out.depth)
    assert {k: v.shape for k, v in tg.items()} == {
        "world_xy": (64, 64, 2), "pixel": (64, 64, 2), "depth": (64, 64), "covered": (64, 64),
        "gt_distance": (64, 64), "gt_free": (64, 64), "occluded": (64, 64)}
    x, y = np.asarray(tg["world_xy"][..., 0]), np.asarray(tg["world_xy"][..., 1])
    d = np.asarray(tg["gt_distance"])
    free = np.asarray(tg["gt_free"])
    # hand-made truth: distance to the wall face (or the sealed border), minus 0.18 m
    clear = np.minimum.reduce([np.where(x < 4.0, 4.0 - x, np.where(x > 4.1, x - 4.1, 0.0)),
                               x - 0.05, 6.95 - x, y - 0.05, 5.95 - y])
    # (bilinear interpolation of the lattice clearance is exact where the distance is
    # linear, and undershoots by < 5 mm on the creases where two walls are equidistant)
    want = np.maximum(clear - 0.18, 0.0)
    np.testing.assert_allclose(d, want, atol=5e-3)
    assert np.mean(np.abs(d - want) < 1e-4) > 0.95
    sure = np.abs(clear - 0.18) > 5e-3
    np.testing.assert_array_equal(free[sure], (clear >= 0.18)[sure])
    assert not free[(x > 3.83) & (x < 4.27)].any()
    # a few points by hand (custom points work too)
    # ground frame (forward, left): world x = 0.5 + forward, y = 3 + left
    pts = jnp.asarray([[2.0, 0.0], [3.0, 0.0], [3.4, 0.0], [3.55, 0.0], [4.4, 0.5]], jnp.float32)
    tp = targets(scene, pose, cam, pts)
    np.testing.assert_allclose(tp["world_xy"][-1], [4.9, 3.5], atol=1e-6)
    np.testing.assert_allclose(tp["gt_distance"], [1.32, 0.32, 0.0, 0.0, 0.62], atol=1e-4)
    np.testing.assert_array_equal(tp["gt_free"], [True, True, False, False, True])
    assert "occluded" not in tp
    # occlusion: everything covered behind the wall is occluded, open floor in front is not
    cov = np.asarray(tg["covered"])
    occ = np.asarray(tg["occluded"])
    assert not occ[~cov].any()
    # (a pixel that sees the wall's base also contains floor just behind it: a margin of
    # a pixel's footprint, about 0.3 m at 3.5 m for the forward camera)
    behind = cov & (x > 4.5)
    front = cov & (x < 3.5)
    assert behind.sum() > 100 and occ[behind].all()
    assert front.sum() > 1000 and (~occ[front]).mean() > 0.99
    # vmap over frames (here the same frame twice) gives the per-frame result
    poses = jnp.stack([pose, pose])
    tv = jax.vmap(lambda q, d: frame_targets(scene, q, cam, g, d))(poses,
                                                                   jnp.stack([out.depth] * 2))
    np.testing.assert_allclose(tv["gt_distance"][1], tg["gt_distance"], atol=1e-5)
    for k in ("occluded", "covered"):
        assert np.mean(np.asarray(tv[k][1]) == np.asarray(tg[k])) > 0.995, k


# ------------------------------------------------------------------ paired bootstrap
def test_paired_bootstrap_mae_against_the_normal_approximation():
    """Equal point counts per frame: the MAE difference is the mean of the per-frame
    differences d_f / c, so the bootstrap interval must match the normal approximation
    diff +- 1.96 sd(d) / sqrt(F) (to sampling error), and be one-sided when A is better
    on every frame; identical methods give [0, 0]."""
    from crjax.evaluate.metrics import paired_bootstrap_mae

    rng = np.random.default_rng(3)
    F, c = 400, 50
    b = rng.gamma(2.0, 2.0, F)                   # per-frame abs-error sums of method B
    a = b + rng.normal(-0.3, 1.0, F)              # A: 0.3 / 50 m better on average, noisy
    cnt = np.full(F, c)
    r = paired_bootstrap_mae(a, cnt, b, cnt, samples=4000, seed=1)
    d = (a - b) / c
    assert r["diff"] == pytest.approx(d.mean(), rel=1e-12)
    half = 1.96 * d.std(ddof=1) / np.sqrt(F)
    assert (r["hi"] - r["lo"]) / 2 == pytest.approx(half, rel=0.1)
    assert (r["lo"] + r["hi"]) / 2 == pytest.approx(d.mean(), abs=0.15 * half)
    assert r["frames"] == F and r["samples"] == 4000
    same = paired_bootstrap_mae(b, cnt, b, cnt, samples=200)
    assert same["diff"] == same["lo"] == same["hi"] == 0.0
    better = paired_bootstrap_mae(b - 1.0, cnt, b, cnt, samples=200)
    assert better["hi"] < 0 and better["diff"] == pytest.approx(-1.0 / c)
    with pytest.raises(ValueError, match="length"):
        paired_bootstrap_mae(a[:3], cnt, b, cnt)
