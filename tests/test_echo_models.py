"""The echo models: what they hear is mirrored with the frame (the features of a mirrored
room are the original's with the ears exchanged), the echo and fused egocentric models
take the features beside the image, and an egocentric run that hears trains and is
evaluated end to end."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.echo.features import feature_shape, features, swap_ears
from crjax.models import dummy_inputs, init_params, make_model
from crjax.models.config import ModelConfig
from crjax.scene import make_scene
from helpers import TINY_EGO, eval_data, tiny

FEATURES = jax.jit(features)


def _room(flip: bool):
    h = np.zeros((50, 60), np.float32)
    h[6:14, 30:40] = 0.9  # a table on one side of the agent
    h[38:44, 10:16] = 3.0  # a pillar on the other, further along
    return make_scene(h[::-1] if flip else h, cell=0.1, ceiling=2.6)


def test_a_mirrored_room_sounds_as_the_original_with_the_ears_exchanged():
    x, y = 2.55, 2.45
    f = np.asarray(FEATURES(_room(False), jnp.array([x, y, 0.3])))
    g = np.asarray(FEATURES(_room(True), jnp.array([x, 5.0 - y, -0.3])))
    assert f.shape == feature_shape() == (129, 42, 2)
    loud = f > f.max() - 6.0  # within 6 nepers of the loudest bin
    assert loud.mean() > 0.05
    np.testing.assert_allclose(g[loud[..., ::-1]], swap_ears(f, True)[loud[..., ::-1]],
                               atol=0.05)
    assert np.abs(f[..., 0] - f[..., 1])[loud[..., 0]].mean() > 0.05  # the ears differ
    np.testing.assert_array_equal(np.asarray(swap_ears(f, False)), f)


def test_the_sensor_is_checked():
    with pytest.raises(ValueError, match="sensor"):
        ModelConfig(kind="egocentric", sensor="sonar")
    with pytest.raises(ValueError, match="only an egocentric model hears"):
        ModelConfig(kind="remote", sensor="echo")


@pytest.mark.parametrize("sensor", ["echo", "fused"])
def test_models_that_hear_take_the_features(sensor):
    cfg = ModelConfig(**{**TINY_EGO, "sensor": sensor, "num_classes": 5})
    variables = init_params(cfg, jax.random.key(0))
    images, echo = dummy_inputs(cfg, (2, 32, 32, 3))
    out = make_model(cfg).apply(variables, images, echo + 1.0)
    assert out["logits"].shape == (2, 3, 5) and out["regression"].shape == (2, 3)
    assert ("backbone" in variables["params"]) == (sensor == "fused")
    with pytest.raises(ValueError, match="needs the echo features"):
        make_model(cfg).apply(variables, images)


def test_walks_for_a_model_that_hears_keep_each_scenes_clearance(tmp_path_factory):
    """The echoes of every training frame walk its scene's grid: the walk data keep each
    scene's clearance once (the Chebyshev clearance of tests/test_echo_trace.py, of the
    heights cut at the ceiling), and the Grid made from it is the one computed afresh."""
    from crjax.echo import trace
    from crjax.scene.core import index_scene
    from crjax.train.data import load_walk_data

    data = eval_data(tmp_path_factory)
    hears = tiny(task="egocentric", model={**TINY_EGO, "sensor": "echo"})
    walks = load_walk_data(data, "train", hears)
    assert load_walk_data(data, "train", tiny(task="egocentric", model=TINY_EGO)).clear is None
    assert walks.clear.dtype == jnp.int8
    assert walks.clear.shape == walks.scenes.height.shape
    for s in range(walks.clear.shape[0]):
        scene = index_scene(walks.scenes, s)
        fresh = trace.prepare(scene)
        np.testing.assert_array_equal(np.asarray(walks.clear[s]), np.asarray(fresh.clear))
        kept = trace.prepare(scene, walks.clear[s])
        for a, b in zip(kept, fresh, strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_an_egocentric_run_that_hears_trains_and_is_evaluated(tmp_path_factory):
    from crjax.evaluate.run import evaluate_run
    from crjax.train import train_and_evaluate

    data = eval_data(tmp_path_factory)
    wd = tmp_path_factory.mktemp("fused_run")
    cfg = tiny(task="egocentric", model={**TINY_EGO, "sensor": "fused"}, steps=2,
               checkpoint_every=2)
    train_and_evaluate(cfg, data, wd, progress=False, tensorboard=False, force=True)
    # a batch split over the devices (shard_map, as a run on several devices makes it) is
    # the batch made in one piece, bit for bit
    from crjax.train.data import load_walk_data, make_batch_fn, step_key

    walks, key = load_walk_data(data, "train", cfg), step_key(0, 1)
    whole, split = make_batch_fn(cfg)(walks, key), make_batch_fn(cfg, sharded=True)(walks, key)
    assert whole.keys() == split.keys() and "echo" in whole
    for k in whole:
        np.testing.assert_array_equal(np.asarray(split[k]), np.asarray(whole[k]), err_msg=k)
    res = evaluate_run(wd, data, frames=8, grid=16, headings=8, progress=False)
    assert res["task"] == "egocentric" and res["metrics"]["count"] == 8
    assert np.isfinite(res["metrics"]["mae"]) and np.isfinite(res["chance"]["mae"])
    from PIL import Image

    from crjax.report.paper_figures import echo_figure

    png = echo_figure(wd, data, wd / "fig_echolocation.png")
    w, h = Image.open(png).size
    assert w > 1000 and h > 500  # six frames across, three rows
