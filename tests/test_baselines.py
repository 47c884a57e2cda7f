"""Baselines (Table 1 "Supervised" and "Simulated depthmap"): the depthmap projection on
a hand-made scene against ground truth, the supervised task's batches (target = ground
truth, flip), one train step, overfitting and a short end-to-end run."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.config import CameraConfig
from crjax.datasets.grid import eval_grid, frame_targets, grid_cell
from crjax.datasets.replay import ReplayConfig
from crjax.evaluate.baselines import (
    depthmap_free,
    floorplan_df,
    supervised_df,
    supervised_free,
    supervised_prob_free,
)
from crjax.evaluate.decode import df_from_floorplan
from crjax.models.config import ModelConfig
from crjax.render import render
from crjax.scene.core import make_scene, stack_scenes
from crjax.train import TrainConfig
from crjax.train.config import REMOTE_REPLAY
from crjax.train.data import WalkData, label_prior, make_batch_fn, step_key, supervised_grid
from crjax.train.step import init_state, make_eval_step, make_train_step

RC = ReplayConfig(**REMOTE_REPLAY)          # square: forward 1.5 .. 5.5 m, left -2 .. 2 m
N = 64
CELL = grid_cell(N, RC)
TINY_SUP = dict(kind="supervised", base_width=4, stage_sizes=(1, 1, 1, 1), embed_dim=16,
                out_size=16, decoder_channels=8)
POSE = jnp.array([1.0, 4.0, 0.0])           # camera at (1, 4) facing +x


def _wall_scene():
    """8 m x 8 m of open floor (sealed border) with a full-height wall 3.5 .. 3.7 m in
    front of POSE (x 4.5 .. 4.7 m) spanning left -1.5 .. 1.5 m."""
    h = np.zeros((160, 160), np.float32)
    h[50:110, 90:94] = 2.6
    return make_scene(h, cell=0.05)


def _camera(res):
    return CameraConfig(width=res, height=res, hfov_deg=90.0, height_m=1.5, pitch_deg=0.0)


@pytest.fixture(scope="module")
def wall_scene():
    return _wall_scene()


# ------------------------------------------------------------------ depthmap baseline
@pytest.mark.parametrize("res", [64, 256])
def test_depthmap_marks_visible_floor_free_and_matches_gt_df(wall_scene, res):
    cam = _camera(res)
    grid = eval_grid(N, RC)
    out = render(wall_scene, POSE, cam)
    tg = jax.jit(frame_targets, static_argnums=(2,))(wall_scene, POSE, cam, grid, out.depth)
    r = jax.jit(lambda d, p, z: depthmap_free(d, cam, p, z, cell=CELL))(
        out.depth, tg["pixel"], tg["depth"])
    g = np.asarray(grid)
    f, left = g[..., 0], g[..., 1]
    obs, free, df = (np.asarray(r[k]) for k in ("observed_free", "free", "df"))
    gt_free, gt_d = np.asarray(tg["gt_free"]), np.asarray(tg["gt_distance"])
    cov, occ = np.asarray(tg["covered"]), np.asarray(tg["occluded"])
    # visible open floor well clear of the wall is observed free and navigable
    open_near = (f > 1.7) & (f < 3.1) & (np.abs(left) < 0.9)
    assert obs[open_near].all() and free[open_near].all()
    # the wall itself and everything behind it is not free
    assert not obs[(f >= 3.5) & (f <= 3.7) & (np.abs(left) < 1.5)].any()
    behind = (f > 3.95) & (np.abs(left) < 1.2)   # occluded, navigable floor
    assert occ[behind].all() and not free[behind].any() and gt_free[behind].all()
    # floor outside the view (the near corners) is unknown, so not free
    assert not free[~cov].any()
    # beside the wall's ends the floor beyond its shadow is seen again
    assert obs[(f > 4.0) & (f < 4.3) & (np.abs(left) > 1.9)].all()
    # never free where ground truth is not (a depthmap only under-estimates free space)
    assert not (free & ~gt_free).any()
    assert np.all((df > 0) <= free)
    # DF within a few cm of ground truth on visible open floor whose nearest
    # non-navigable point is the wall (not the unseen near corners)
    sel = (f > 2.5) & (f < 3.3) & (np.abs(left) < 0.8)
    err = df[sel] - gt_d[sel]
    assert np.abs(err).mean() < 0.03 and np.abs(err).max() < 0.05, (err.mean(), err.max())
    # free and DF are one erosion: the DF of the floorplan is the returned DF (up to
    # the grid's quantisation of the eroded boundary)
    d2 = np.asarray(floorplan_df(free, CELL))
    assert np.abs(d2 - df)[sel].max() < CELL


def test_floorplan_df_half_cell_and_supervised_decoding():
    free = np.ones((1, 8, 8), bool)
    free[0, :, 0] = False                     # column 0 blocked
    d = np.asarray(floorplan_df(free, 0.5))
    raw = np.asarray(df_from_floorplan(free, 0.5))
    np.testing.assert_allclose(d[free], raw[free] - 0.25)
    np.testing.assert_allclose(d[0, 3, 1:4], [0.25, 0.75, 1.25])
    assert (d[~free] == 0).all()
    # logits are log-odds of occupied: negative logit = free
    logits = jnp.where(jnp.asarray(free), -3.0, 3.0)
    np.testing.assert_array_equal(np.asarray(supervised_free(logits)), free)
    p = np.asarray(supervised_prob_free(logits))
    assert p[free].min() > 0.9 and p[~free].max() < 0.1
    assert not np.asarray(supervised_free(logits, 0.99)).any()
    np.testing.assert_allclose(np.asarray(supervised_df(logits, 0.5)), d)


# ------------------------------------------------------------------ supervised task
def _walk_data(scene, T=8, seed=0):
    """WalkData of one hand-made scene: T random camera poses in open floor (the
    supervised batches use scenes and poses only)."""
    rng = np.random.default_rng(seed)
    free = np.asarray(scene.reachable)
    ys, xs = np.nonzero(free)
    idx = rng.choice(len(xs), T, replace=False)
    pose = np.stack([(xs[idx] + 0.5) * 0.05, (ys[idx] + 0.5) * 0.05,
                     rng.uniform(-np.pi, np.pi, T)], -1).astype(np.float32)
    pose = jnp.asarray(pose[None, None])
    z = jnp.zeros((1, 1, T), jnp.int32)
    return WalkData(scenes=stack_scenes([scene]), pose=pose, est_pose=pose, action=z,
                    collided=z.astype(bool), label=z, valid=z.astype(bool),
                    free_valid=z.astype(bool), ego_index=jnp.zeros((1,), jnp.int32))


def _room_scene():
    h = np.zeros((120, 120), np.float32)
    h[30:34, 20:70] = 2.6
    h[70:90, 60:75] = 0.6
    h[50:52, 80:118] = 2.6
    h[90:95, 15:30] = 1.2
    return make_scene(h, cell=0.05)


def sup_config(**kw):
    base = dict(task="supervised", model=TINY_SUP, steps=4, batch_frames=4,
                checkpoint_every=2, eval_every=100, log_every=1, val_frames=4)
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture(scope="module")
def room_walks():
    return _walk_data(_room_scene())


def test_config_and_batch_target_is_ground_truth(room_walks):
    cfg = sup_config()
    assert cfg.loss == "floorplan" and cfg.model_config().kind == "supervised"
    assert TrainConfig().loss == "classification"  # remote default unchanged
    with pytest.raises(Exception, match="train.loss"):
        TrainConfig(task="supervised", loss="classification", model=TINY_SUP)
    assert supervised_grid(cfg).shape == (16, 16, 2)
    batch = make_batch_fn(cfg, train=False)(room_walks, step_key(0, 0))
    assert batch["image"].shape == (4, 64, 64, 3)
    assert batch["target"].shape == batch["mask"].shape == (4, 16, 16)
    assert batch["mask"].all()
    grid = supervised_grid(cfg)
    scene = jax.tree.map(lambda x: x[0], room_walks.scenes)
    targets = jax.jit(frame_targets, static_argnums=(2,))  # one program, not op by op
    for b, (s, n, i) in enumerate(np.asarray(batch["frame"])):
        tg = targets(scene, room_walks.pose[s, n, i], cfg.camera, grid)
        np.testing.assert_array_equal(np.asarray(batch["free"][b]), np.asarray(tg["gt_free"]))
        np.testing.assert_array_equal(np.asarray(batch["target"][b]),
                                      1.0 - np.asarray(tg["gt_free"], np.float32))
        rgb = render(scene, room_walks.pose[s, n, i], cfg.camera).rgb
        np.testing.assert_array_equal(np.asarray(batch["image"][b]), np.asarray(rgb))
    t = np.asarray(batch["target"])
    assert 0 < t.mean() < 1  # both classes present
    # the label prior is harmless (uniform) and the eval step gives the loss only
    prior = label_prior(room_walks, cfg)
    np.testing.assert_allclose(np.exp(prior).sum(), 1.0, rtol=1e-5)
    state = init_state(cfg, jax.random.key(0))
    res = make_eval_step(cfg)(state, {**batch, "prior_logp": jnp.asarray(prior)})
    assert set(res) == {"loss_sum", "count"} and float(res["count"]) == 4 * 16 * 16
    np.testing.assert_allclose(float(res["loss_sum"]) / float(res["count"]), np.log(2.0),
                               rtol=1e-4)  # zero-initialised head: logit 0 everywhere
    # (rtol: a float32 sum of 1024 terms, in an order the compiler chooses)


def test_flip_mirrors_image_and_target_together_without_shift(room_walks):
    cfg = sup_config(shift_frac=0.3, batch_frames=8)
    plain = make_batch_fn(cfg, train=False)(room_walks, step_key(3, 0))
    aug = make_batch_fn(cfg, train=True)(room_walks, step_key(3, 0))
    np.testing.assert_array_equal(np.asarray(plain["frame"]), np.asarray(aug["frame"]))
    flipped = 0
    for b in range(cfg.batch_frames):
        pi, ai = np.asarray(plain["image"][b]), np.asarray(aug["image"][b])
        pt, at = np.asarray(plain["target"][b]), np.asarray(aug["target"][b])
        if np.array_equal(ai, pi):  # not flipped, and no shift despite shift_frac
            np.testing.assert_array_equal(at, pt)
            continue
        flipped += 1
        np.testing.assert_array_equal(ai, pi[:, ::-1])
        np.testing.assert_array_equal(at, pt[:, ::-1])
        np.testing.assert_array_equal(np.asarray(aug["free"][b]),
                                      np.asarray(plain["free"][b])[:, ::-1])
    assert 1 <= flipped < cfg.batch_frames


def test_one_supervised_step_changes_params(room_walks):
    cfg = sup_config()
    assert ModelConfig(**TINY_SUP).out_size == 16
    batch = make_batch_fn(cfg)(room_walks, step_key(0, 0))
    state = init_state(cfg, jax.random.key(0))
    p0 = jax.tree.map(np.asarray, state.params)
    state, m = make_train_step(cfg)(state, batch)
    assert int(state.step) == 1
    assert np.isfinite(float(m["loss"])) and float(m["count"]) == 4 * 16 * 16
    assert float(m["grad_norm"]) > 0 and float(m["update_norm"]) > 0
    changed = jax.tree.map(lambda a, b: not np.array_equal(a, np.asarray(b)), p0, state.params)
    assert any(jax.tree.leaves(changed))


def test_tiny_supervised_batch_overfits(room_walks):
    cfg = sup_config(steps=100, lr_init=1e-2, lr_peak=1e-2, lr_end=1e-2)
    batch = make_batch_fn(cfg, train=False)(room_walks, step_key(0, 1))
    p = float(np.asarray(batch["target"]).mean())
    prior = -(p * np.log(p) + (1 - p) * np.log(1 - p))  # best constant prediction's loss
    state = init_state(cfg, jax.random.key(0))
    step = make_train_step(cfg)
    losses = []
    for _ in range(100):
        state, m = step(state, batch)
        losses.append(float(m["loss"]))
    assert losses[0] == pytest.approx(np.log(2.0), rel=1e-4)
    # far below what any image-blind prediction can reach: the model fits these four images
    assert losses[-1] < 0.5 * prior, (prior, losses[-1])
