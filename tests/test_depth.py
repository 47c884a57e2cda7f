"""The predicted-depthmap baseline: the depth network, its batches, its loss, and its
evaluation, whose projection onto the floor is the simulated depthmap's rule."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.evaluate.calibrate import DEPTH_REL_TOLS
from crjax.evaluate.depthmap import depthmap_frame
from crjax.evaluate.frames import eval_frames, load_split_data
from crjax.evaluate.run import PREDICTED_DEPTH_METHOD, evaluate_run
from crjax.evaluate.score import depth_decode
from crjax.models import init_params, make_model
from crjax.models.config import ModelConfig
from crjax.models.losses import depth_l1
from crjax.render import render
from crjax.scene.core import index_scene
from crjax.train import TrainConfig, train_and_evaluate
from crjax.train.data import load_walk_data, make_batch_fn, step_key
from helpers import eval_data

MODEL = {"kind": "depth", "base_width": 4, "stage_sizes": [1, 1, 1, 1], "fpn_dim": 8}


def _config(**kw):
    return TrainConfig(task="depth", model=MODEL, steps=2, batch_frames=4, checkpoint_every=2,
                       eval_every=100, log_every=1, val_frames=4, **kw)


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory):
    return eval_data(tmp_path_factory)


def test_depth_l1_hand_worked():
    log_d = jnp.log(jnp.array([[1.0, 2.0], [4.0, 8.0]]))
    depth = jnp.array([[1.0, 1.0], [8.0, 8.0]])
    mask = jnp.array([[True, True], [True, False]])
    loss, n = depth_l1(log_d, depth, mask)
    assert int(n) == 3 and float(loss) == pytest.approx((0 + math.log(2) + math.log(2)) / 3)


def test_fresh_model_predicts_its_prior_depth_at_image_size():
    cfg = ModelConfig(**MODEL)
    v = init_params(cfg, jax.random.key(0))
    out = jax.jit(make_model(cfg).apply)(v, jnp.zeros((2, 64, 64, 3), jnp.uint8))
    assert out["log_depth"].shape == (2, 64, 64)
    np.testing.assert_allclose(np.asarray(out["log_depth"]), math.log(3.0), rtol=1e-6)


def test_batches_hold_the_rendered_depth_of_their_frame(data_dir):
    cfg = _config()
    data = load_walk_data(data_dir, "train", cfg)
    b = jax.device_get(make_batch_fn(cfg, train=False)(data, step_key(0, 0)))
    for k in range(2):
        s, n, i = (int(v) for v in b["frame"][k])
        out = render(index_scene(data.scenes, s), data.pose[s, n, i], cfg.camera)
        np.testing.assert_array_equal(b["depth"][k], np.asarray(out.depth))
        np.testing.assert_array_equal(b["image"][k], np.asarray(out.rgb))
    assert b["mask"].all()
    # with augmentation, the depth is mirrored and shifted with the image
    bt = jax.device_get(make_batch_fn(cfg, train=True)(data, step_key(0, 3)))
    assert bt["depth"].shape == bt["image"].shape[:3] and (bt["depth"][~bt["mask"]] == 0).all()


def test_depth_decode_of_true_depth_is_the_simulated_depthmap(data_dir):
    """With the renderer's own depth and the simulated baseline's slack, the predicted-
    depthmap decoding gives exactly the simulated depthmap's floorplan and DF."""
    cfg = _config()
    data = load_split_data(data_dir, "test")
    fr = eval_frames(data.shape, 3, 0, "test")
    rc = cfg.replay_config()
    baseline = jax.jit(lambda scene, pose: depthmap_frame(scene, pose, cfg.camera, rc, 16))
    decode = jax.jit(lambda depth: depth_decode(cfg, depth, 16, 1e-3))  # one program each
    for f in fr:
        scene, pose = index_scene(data.scenes, int(f[0])), data.pose[f[0], f[1], f[2]]
        want = baseline(scene, pose)
        depth = render(scene, pose, cfg.camera).depth
        free, df = decode(depth[None])
        np.testing.assert_array_equal(np.asarray(free[0]), np.asarray(want["free"]))
        np.testing.assert_allclose(np.asarray(df[0]), np.asarray(want["df"]), atol=1e-6)


def test_depth_run_trains_and_evaluates(data_dir, tmp_path):
    cfg = _config()
    wd = tmp_path / "depth"
    train_and_evaluate(cfg, data_dir, wd, progress=False, tensorboard=False)
    res = evaluate_run(wd, data_dir, frames=8, grid=16, progress=False)
    assert res["method"] == PREDICTED_DEPTH_METHOD and res["task"] == "depth"
    assert res["calibration"]["rel_tol"] in DEPTH_REL_TOLS
    assert 0 <= res["metrics"]["mae"] < 5 and 0 <= res["metrics"]["iou"] <= 1
    assert {"abs_err", "count", "zero_abs_err", "chance_abs_err", "iou"} <= set(res["per_frame"])
    assert sum(res["per_frame"]["count"]) == res["metrics"]["count"]
