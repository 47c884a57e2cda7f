"""crjax.models: shapes, parameter counts, pixel-aligned sampling, losses, training."""
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from scipy import ndimage

from crjax.config import ConfigError
from crjax.models import (
    EgocentricModel,
    ModelConfig,
    RemoteModel,
    SupervisedModel,
    init_params,
    losses,
    make_model,
)
from crjax.models.initialize import variables_like
from crjax.models.pifu import decode_at_headings, encode_depth, encode_heading
from crjax.models.resnet import ResNet, normalize_images, num_groups
from crjax.models.sampling import bilinear_sample, pixel_to_feature_coords, sample_at_pixels

# ResNet-10 layout at width 8: the structure of ResNet-18 is checked with eval_shape.
TINY_REMOTE = dict(kind="remote", base_width=8, fpn_dim=16, mlp=(32, 32),
                   stage_sizes=(1, 1, 1, 1))


# Test inputs come from NumPy: eager jax.random compiles a program per shape.
def _normal(seed, shape):
    return jnp.asarray(np.random.default_rng(seed).normal(size=shape), jnp.float32)


def _images(seed, b, h, w):
    return jnp.asarray(np.random.default_rng(seed).integers(0, 256, (b, h, w, 3), np.uint8))


def _points(seed, b, p, hw):
    """pixel (b, p, 2) inside an image of hw, heading (b, p) rad, depth (b, p) m."""
    rng = np.random.default_rng(seed)
    pixel = rng.uniform(size=(b, p, 2)) * np.array([hw[1], hw[0]])
    heading = rng.uniform(-math.pi, math.pi, (b, p))
    depth = rng.uniform(0.3, 5.0, (b, p))
    return tuple(jnp.asarray(a, jnp.float32) for a in (pixel, heading, depth))


def _jit(model, method=None, static=(), **kw):
    """model.apply under jit (eager flax compiles op by op, far slower)."""
    def f(variables, *args):
        return model.apply(variables, *args, method=method, **kw)
    return jax.jit(f, static_argnums=static)


def _decode(model, static_size=(64, 64)):
    return jax.jit(lambda v, f, p, h, d: model.apply(v, f, p, h, d, static_size,
                                                     method=RemoteModel.decode))


def _randomise_heads(variables, seed, scale=0.3):
    """Output heads start at zero (every output constant); give them random weights so
    the outputs depend on the inputs."""
    rng = np.random.default_rng(seed)

    def f(path, x):
        is_head = any(getattr(p, "key", "").startswith("head") for p in path)
        return x + jnp.asarray(scale * rng.normal(size=x.shape), x.dtype) if is_head else x

    return jax.tree_util.tree_map_with_path(f, variables)


@pytest.fixture(scope="module")
def remote():
    cfg = ModelConfig(**TINY_REMOTE)
    model = make_model(cfg)
    variables = _randomise_heads(init_params(cfg, jax.random.key(0), (64, 64)),
                                 9)
    return cfg, model, variables


# ---------------------------------------------------------------- config


def test_config_defaults_resolve_per_kind_and_round_trip():
    r = ModelConfig()
    assert (r.kind, r.stage_sizes, r.stem, r.image_size, r.num_classes) == (
        "remote", (2, 2, 2, 2), "imagenet", (64, 64), 11)
    assert r.norm == "group" and r.use_angle and r.use_depth and r.total_stride == 32
    e = ModelConfig(kind="egocentric")
    assert (e.stage_sizes, e.stem, e.image_size, e.total_stride) == ((2, 2, 2), "small",
                                                                     (32, 32), 4)
    for cfg in (r, e, ModelConfig(kind="supervised", out_size=32, mlp=[8, 8])):
        d = json.loads(json.dumps(cfg.to_dict()))
        assert ModelConfig.from_dict(d) == cfg
    with pytest.raises(ConfigError, match="unknown fields"):
        ModelConfig.from_dict({"kind": "remote", "depth": 3})


@pytest.mark.parametrize("kw,field", [
    (dict(kind="bev"), "model.kind"),
    (dict(norm="layer"), "model.norm"),
    (dict(stem="big"), "model.stem"),
    (dict(base_width=0), "model.base_width"),
    (dict(stage_sizes=(2, 0)), "model.stage_sizes"),
    (dict(mlp=()), "model.mlp"),
    (dict(use_angle=1), "model.use_angle"),
    (dict(num_classes=1), "model.num_classes"),
    (dict(angle_harmonics=0), "model.angle_harmonics"),
    (dict(image_size=(48, 64)), "model.image_size"),
    (dict(out_size=48), "model.out_size"),
])
def test_config_errors_name_the_field(kw, field):
    with pytest.raises(ConfigError, match=field):
        ModelConfig(**kw)


# ---------------------------------------------------------------- encoder


@pytest.mark.parametrize("norm", ["batch", "group"])
def test_resnet18_parameter_count_matches_torchvision(norm):
    # torchvision resnet18: 11,689,512 parameters, minus its fc layer (512 * 1000 + 1000).
    net = ResNet(stage_sizes=(2, 2, 2, 2), base_width=64, norm=norm)
    shapes = jax.eval_shape(lambda k: net.init(k, jnp.zeros((1, 64, 64, 3), jnp.uint8)),
                            jax.random.key(0))
    n = sum(x.size for x in jax.tree.leaves(shapes["params"]))
    assert n == 11_689_512 - 513_000 == 11_176_512
    # the full remote model at the paper's width holds the same encoder
    cfg = ModelConfig(norm=norm)
    full = jax.eval_shape(lambda k: init_params(cfg, k), jax.random.key(0))
    assert sum(x.size for x in jax.tree.leaves(full["params"]["backbone"])) == 11_176_512


def test_images_are_pixel_values_whatever_the_dtype():
    img = _images(0, 1, 4, 4)
    a = normalize_images(img)
    np.testing.assert_allclose(a, normalize_images(img.astype(jnp.float32)), atol=1e-6)
    np.testing.assert_allclose(a[0, 0, 0], (np.asarray(img[0, 0, 0]) / 255.0
                                             - np.array([0.485, 0.456, 0.406]))
                               / np.array([0.229, 0.224, 0.225]), rtol=1e-5)


def test_group_counts():
    assert [num_groups(c) for c in (8, 16, 64, 256, 6)] == [4, 8, 32, 32, 3]


def test_resnet_feature_strides_and_small_stem():
    net = ResNet(stage_sizes=(1, 1, 1, 1), base_width=8)
    x = jnp.zeros((2, 64, 96, 3), jnp.uint8)
    feats = jax.eval_shape(lambda: net.init_with_output(jax.random.key(0), x)[0])
    assert [f.shape for f in feats] == [(2, 16, 24, 8), (2, 8, 12, 16), (2, 4, 6, 32),
                                        (2, 2, 3, 64)]
    small = ResNet(stage_sizes=(1, 1, 1), base_width=8, stem="small")
    feats = jax.eval_shape(lambda: small.init_with_output(
        jax.random.key(0), jnp.zeros((1, 32, 32, 3)))[0])
    assert [f.shape for f in feats] == [(1, 32, 32, 8), (1, 16, 16, 16), (1, 8, 8, 32)]


# ---------------------------------------------------------------- sampling


def test_bilinear_sample_matches_scipy_map_coordinates():
    rng = np.random.default_rng(0)
    b, h, w, c, p = 2, 5, 7, 3, 40
    feats = rng.normal(size=(b, h, w, c)).astype(np.float32)
    uv = np.stack([rng.uniform(-1.5, w + 0.5, (b, p)), rng.uniform(-1.5, h + 0.5, (b, p))],
                  -1).astype(np.float32)
    uv[0, :4] = [[0, 0], [w - 1, h - 1], [2, 3], [6.0, 0.25]]  # exact cells and an edge
    got = np.asarray(bilinear_sample(jnp.asarray(feats), jnp.asarray(uv)))
    ref = np.stack([np.stack([ndimage.map_coordinates(feats[i, :, :, k], [uv[i, :, 1],
                                                                          uv[i, :, 0]],
                                                      order=1, mode="nearest")
                              for k in range(c)], -1) for i in range(b)])
    np.testing.assert_allclose(got, ref, atol=1e-5)


def test_pixel_coordinates_to_feature_cells_hand_worked():
    # 8 x 8 image, 2 x 2 feature map: stride 4, cell c covers pixels [4c, 4c + 4),
    # centre 4c + 2. Feature values: f[v, u] = 10 v + u.
    f = jnp.array([[0.0, 1.0], [10.0, 11.0]])[None, :, :, None]
    uv = pixel_to_feature_coords(jnp.array([[2.0, 2.0], [6.0, 2.0], [4.0, 4.0]]), (8, 8),
                                 (2, 2))
    np.testing.assert_allclose(uv, [[0, 0], [1, 0], [0.5, 0.5]])
    pix = jnp.array([[[2.0, 2.0], [6.0, 6.0], [4.0, 2.0], [4.0, 4.0], [3.0, 2.0],
                      [0.0, 0.0], [8.0, 2.0], [-5.0, 7.9]]])
    got = sample_at_pixels(f, pix, (8, 8))[0, :, 0]
    np.testing.assert_allclose(got, [0, 11, 0.5, 5.5, 0.25, 0, 1, 10], atol=1e-6)
    # non-square strides: 8 rows x 16 columns image on a 2 x 2 map (s_y = 4, s_x = 8)
    got = sample_at_pixels(f, jnp.array([[[12.0, 2.0], [8.0, 6.0]]]), (8, 16))[0, :, 0]
    np.testing.assert_allclose(got, [1, 10.5], atol=1e-6)


def test_sampling_gradient_reaches_only_the_four_neighbours():
    f = jnp.zeros((1, 4, 4, 1))
    g = jax.grad(lambda f: bilinear_sample(f, jnp.array([[[1.25, 2.5]]])).sum())(f)[0, :, :, 0]
    expected = np.zeros((4, 4))
    expected[2, 1], expected[2, 2], expected[3, 1], expected[3, 2] = 0.375, 0.125, 0.375, 0.125
    np.testing.assert_allclose(g, expected, atol=1e-6)


# ---------------------------------------------------------------- remote model


def test_remote_output_shapes_and_encode_decode(remote):
    cfg, model, variables = remote
    assert set(variables) == {"params"}
    images = _images(1, 2, 64, 64)
    pixel, heading, depth = _points(2, 2, 5, (64, 64))

    @jax.jit
    def run(variables, images, pixel, heading, depth):
        feats = model.apply(variables, images, False, method=RemoteModel.encode)
        out = model.apply(variables, feats, pixel, heading, depth, (64, 64),
                          method=RemoteModel.decode)
        both = model.apply(variables, images, pixel, heading, depth)
        return feats, out, both

    feats, out, both = run(variables, images, pixel, heading, depth)
    assert feats.shape == (2, 16, 16, cfg.fpn_dim)
    assert {k: v.shape for k, v in out.items()} == {
        "logits": (2, 5, 11), "regression": (2, 5), "free_logit": (2, 5)}
    for k in out:
        np.testing.assert_allclose(both[k], out[k], atol=1e-5)
    # other image sizes work too (e.g. 96 x 128: a 24 x 32 feature map)
    shapes = jax.eval_shape(model.apply, variables, jnp.zeros((1, 96, 128, 3), jnp.uint8),
                            *_points(4, 1, 3, (96, 128)))
    assert shapes["logits"].shape == (1, 3, 11)


def test_heading_and_depth_encodings():
    a = jnp.array([0.0, math.pi / 2])
    np.testing.assert_allclose(encode_heading(a, 2), [[0, 0, 1, 1], [1, 0, 0, -1]], atol=1e-6)
    np.testing.assert_allclose(encode_heading(a, 1, use=False), np.zeros((2, 2)))
    np.testing.assert_allclose(encode_depth(jnp.array([2.0, 0.01])),
                               [[0.5, math.log(2.0)], [0.0025, math.log(0.1)]], rtol=1e-6)


@pytest.mark.parametrize("switch", ["use_angle", "use_depth"])
def test_switching_off_a_condition_removes_the_dependence(remote, switch):
    _, _, variables = remote
    feats = _normal(1, (1, 16, 16, 16))
    pixel, heading, depth = _points(2, 1, 6, (64, 64))
    other = dict(heading=(heading + 1.3, depth), depth=(heading, depth * 2.0 + 0.5))
    name = "heading" if switch == "use_angle" else "depth"
    for on in (True, False):
        m = make_model(ModelConfig(**TINY_REMOTE, **{switch: on}))  # same parameter shapes
        decode = _decode(m)
        a = decode(variables, feats, pixel, heading, depth)
        b = decode(variables, feats, pixel, *other[name])
        diff = max(float(jnp.abs(a[k] - b[k]).max()) for k in a)
        assert (diff > 1e-4) if on else (diff == 0.0), (name, on, diff)


@pytest.mark.parametrize("kw", [{}, {"angle_harmonics": 2, "mlp": (24, 16, 8)},
                                {"use_angle": False, "use_depth": False}])
def test_decoding_many_headings_at_once_equals_decoding_each(kw):
    """`decode_at_headings` (heading-independent terms once per point) gives what
    `RemoteModel.decode` gives on the points repeated against the tiled headings."""
    cfg = ModelConfig(**{**TINY_REMOTE, **kw})
    model = make_model(cfg)
    variables = _randomise_heads(init_params(cfg, jax.random.key(1), (64, 64)), 4)
    feats = _normal(3, (2, 16, 16, cfg.fpn_dim))
    pixel, _, depth = _points(5, 2, 7, (64, 64))
    headings = jnp.asarray(np.linspace(-math.pi, math.pi, 5, endpoint=False), jnp.float32)
    rep = lambda x: jnp.repeat(x, 5, axis=1)  # noqa: E731
    want = _decode(model)(variables, feats, rep(pixel), jnp.tile(headings, (2, 7)),
                          rep(depth))
    got = jax.jit(lambda v, f, p, h, d: decode_at_headings(v, cfg, f, p, h, d, (64, 64)))(
        variables, feats, pixel, headings, depth)
    for k in want:
        assert got[k].shape == want[k].shape, k
        np.testing.assert_allclose(got[k], want[k], rtol=1e-5, atol=1e-5)
    assert float(jnp.abs(want["logits"]).max()) > 0.1  # the heads are not all zero


def test_decoder_output_depends_only_on_the_pixel_neighbourhood(remote):
    _, model, variables = remote
    feats = _normal(5, (1, 16, 16, 16))
    # image pixel (10.3, 20.7) at stride 4 -> feature (u, v) = (2.075, 4.675):
    # neighbours u in {2, 3}, v in {4, 5}
    pixel = jnp.array([[[10.3, 20.7], [50.0, 50.0]]])
    heading, depth = jnp.zeros((1, 2)), jnp.ones((1, 2))

    def decode(f):
        return _decode(model)(variables, f, pixel, heading, depth)

    base = decode(feats)
    near = np.zeros((16, 16), bool)
    near[4:6, 2:4] = True
    far = feats + jnp.where(jnp.asarray(near)[None, :, :, None], 0.0, 3.0)
    moved = decode(far)
    for k in base:
        np.testing.assert_allclose(moved[k][:, 0], base[k][:, 0], atol=1e-6)
        assert float(jnp.abs(moved[k][:, 1] - base[k][:, 1]).max()) > 1e-4
    touched = decode(feats.at[0, 4, 2].add(3.0))
    assert float(jnp.abs(touched["logits"][:, 0] - base["logits"][:, 0]).max()) > 1e-4
    np.testing.assert_allclose(touched["logits"][:, 1], base["logits"][:, 1], atol=1e-6)


def test_batchnorm_variant_updates_running_statistics():
    # the egocentric model (small, cheap to compile) shares the encoder's Norm layers
    cfg = ModelConfig(kind="egocentric", base_width=8, stage_sizes=(1, 1), norm="batch")
    model = make_model(cfg)
    variables = init_params(cfg, jax.random.key(0), (2, 32, 32, 3))
    assert set(variables) == {"params", "batch_stats"}
    images = _images(1, 2, 32, 32)
    out, upd = _jit(model, train=True, mutable=["batch_stats"])(variables, images)
    assert out["logits"].shape == (2, 3, 11)
    # the remote model's BatchNorm variant has the same parameter tree plus batch_stats
    rcfg = ModelConfig(**TINY_REMOTE, norm="batch")
    shapes = jax.eval_shape(lambda k: init_params(rcfg, k), jax.random.key(0))
    assert set(shapes) == {"params", "batch_stats"}
    old = jax.tree.leaves(variables["batch_stats"])
    new = jax.tree.leaves(upd["batch_stats"])
    assert any(float(jnp.abs(a - b).max()) > 0 for a, b in zip(old, new, strict=True))


# ---------------------------------------------------------------- other models


def test_egocentric_shapes():
    cfg = ModelConfig(kind="egocentric", base_width=8, stage_sizes=(1, 1, 1))
    model = make_model(cfg)
    assert isinstance(model, EgocentricModel)
    variables = init_params(cfg, jax.random.key(0))
    out = _jit(model)(variables, _images(1, 3, 32, 32))
    assert {k: v.shape for k, v in out.items()} == {"logits": (3, 3, 11),
                                                     "regression": (3, 3)}
    # zero-initialised heads: a fresh model predicts the uniform distribution
    assert float(jnp.abs(out["logits"]).max()) == 0.0
    # the default ResNet-14 at the paper's width, by shape only
    full = ModelConfig(kind="egocentric")
    shapes = jax.eval_shape(lambda k: make_model(full).apply(
        init_params(full, k), jnp.zeros((5, 32, 32, 3), jnp.uint8)), jax.random.key(0))
    assert shapes["logits"].shape == (5, 3, 11) and shapes["regression"].shape == (5, 3)


def test_supervised_shapes():
    kw = dict(kind="supervised", base_width=8, embed_dim=32, decoder_channels=16,
              stage_sizes=(1, 1))
    cfg = ModelConfig(**kw, out_size=16)
    model = make_model(cfg)
    assert isinstance(model, SupervisedModel)
    variables = init_params(cfg, jax.random.key(0), (2, 64, 64, 3))
    out = _jit(model)(variables, _images(1, 2, 64, 64))
    assert out["floorplan_logits"].shape == (2, 16, 16)
    assert bool(jnp.isfinite(out["floorplan_logits"]).all())
    big = make_model(ModelConfig(**kw))  # the default 64 x 64 grid
    shapes = jax.eval_shape(lambda: big.init_with_output(
        jax.random.key(0), jnp.zeros((2, 64, 64, 3), jnp.uint8))[0])
    assert shapes["floorplan_logits"].shape == (2, 64, 64)


def test_paper_supervised_embedding_is_2048():
    cfg = ModelConfig(kind="supervised")
    shapes = jax.eval_shape(lambda k: init_params(cfg, k), jax.random.key(0))
    assert shapes["params"]["embed"]["kernel"].shape == (512, 2048)


def test_init_params_matches_flax_init_structure_and_distributions():
    cfg = ModelConfig(kind="supervised", base_width=16, norm="batch", embed_dim=512)
    model = make_model(cfg)
    ref = jax.eval_shape(lambda k: model.init(k, jnp.zeros((1, 64, 64, 3), jnp.uint8)),
                         jax.random.key(0))
    got = init_params(cfg, jax.random.key(0))
    assert jax.tree.structure(got) == jax.tree.structure(jax.tree.map(lambda x: 0, ref))
    assert jax.tree.map(lambda x: (x.shape, x.dtype), got) == jax.tree.map(
        lambda x: (x.shape, x.dtype), ref)
    p, bs = got["params"], got["batch_stats"]
    k = p["backbone"]["stage4_block2"]["conv2"]["kernel"]  # 3 x 3 x 128 x 128
    assert float(k.std()) == pytest.approx(math.sqrt(2 / (9 * 128)), rel=0.02)
    assert abs(float(k.mean())) < 1e-3
    d = p["embed"]["kernel"]  # 128 x 512
    assert float(d.std()) == pytest.approx(math.sqrt(1 / 128), rel=0.02)
    assert float(jnp.abs(p["head_floorplan"]["kernel"]).max()) == 0.0
    assert float(jnp.abs(p["embed"]["bias"]).max()) == 0.0
    norm = p["backbone"]["stem_norm"]["BatchNorm_0"]
    assert float(norm["scale"].min()) == float(norm["scale"].max()) == 1.0
    assert float(bs["backbone"]["stem_norm"]["BatchNorm_0"]["var"].min()) == 1.0
    # deterministic per key, different across keys
    again = init_params(cfg, jax.random.key(0))["params"]["embed"]["kernel"]
    other = init_params(cfg, jax.random.key(1))["params"]["embed"]["kernel"]
    assert bool((again == d).all()) and not bool((other == d).all())
    with pytest.raises(ValueError, match="no initialisation rule"):
        variables_like({"params": {"x": {"embedding": jax.ShapeDtypeStruct((3, 4),
                                                                           jnp.float32)}}},
                       jax.random.key(0))


def test_init_params_rejects_bad_image_shapes():
    with pytest.raises(ValueError, match="stride"):
        init_params(ModelConfig(**TINY_REMOTE), jax.random.key(0), (48, 64))
    with pytest.raises(ValueError, match="image_shape"):
        init_params(ModelConfig(**TINY_REMOTE), jax.random.key(0), (1, 64, 64, 1))


# ---------------------------------------------------------------- losses

# jitted: one compilation per call instead of one per eager op
L = type("JitLosses", (), {n: staticmethod(jax.jit(getattr(losses, n))) for n in (
    "classification_nll", "regression_l1", "regression_l2", "free_space_bce",
    "floorplan_bce", "decode_regression")})


def test_classification_nll_known_values_and_mask():
    loss, n = L.classification_nll(jnp.zeros((2, 3, 11)), jnp.zeros((2, 3), int),
                                        jnp.ones((2, 3), bool))
    assert float(n) == 6 and float(loss) == pytest.approx(math.log(11), rel=1e-6)
    logits = jnp.array([[0.0, math.log(3.0)], [0.0, math.log(3.0)], [50.0, -50.0]])
    label = jnp.array([1, 0, -1])  # the masked-out entry holds an invalid label
    loss, n = L.classification_nll(logits, label, jnp.array([True, True, False]))
    assert float(n) == 2
    assert float(loss) == pytest.approx((-math.log(0.75) - math.log(0.25)) / 2, rel=1e-6)
    # labels above K - 1 fall in the last ("K - 1 or more") class
    a, _ = L.classification_nll(logits[:1], jnp.array([7]), jnp.array([True]))
    assert float(a) == pytest.approx(-math.log(0.75), rel=1e-6)


def test_regression_losses_known_values():
    steps = jnp.array([0.0, 3.0, 9.0, 2.0])
    r = jnp.array([0.5, 2.0, -3.0, 100.0])
    pred = jnp.log1p(steps) + r
    loss, n = L.regression_l1(pred, steps, jnp.array([1, 1, 1, 0], bool))
    assert float(n) == 3
    assert float(loss) == pytest.approx((0.125 + 1.5 + 2.5) / 3, rel=1e-5)
    np.testing.assert_allclose(L.decode_regression(jnp.log1p(steps)), steps, rtol=1e-5)
    assert float(L.decode_regression(-2.0)) == 0.0
    loss, n = L.regression_l2(jnp.array([1.0, 2.0, 5.0]), jnp.array([3.0, 2.0, jnp.nan]),
                                   jnp.array([True, True, False]))
    assert float(n) == 2 and float(loss) == pytest.approx(2.0)


def test_bce_losses_known_values():
    logit = jnp.array([0.0, 2.0, 2.0, -30.0])
    collided = jnp.array([True, False, True, False])
    loss, n = L.free_space_bce(logit, collided, jnp.ones(4, bool))
    expected = [math.log(2), math.log1p(math.exp(2)), math.log1p(math.exp(-2)),
                math.log1p(math.exp(-30))]
    assert float(n) == 4 and float(loss) == pytest.approx(np.mean(expected), rel=1e-6)
    grid = jnp.zeros((1, 4, 4))
    mask = jnp.zeros((1, 4, 4), bool).at[0, :2].set(True)
    loss, n = L.floorplan_bce(grid, jnp.ones((1, 4, 4)), mask)
    assert float(n) == 8 and float(loss) == pytest.approx(math.log(2), rel=1e-6)


def test_all_false_mask_gives_zero_loss_and_finite_gradient():
    fns = [
        (losses.classification_nll, jnp.zeros((3, 11)), jnp.array([-1, 99, 2])),
        (losses.regression_l1, jnp.zeros(3), jnp.array([-5.0, jnp.inf, 1.0])),
        (losses.regression_l2, jnp.zeros(3), jnp.array([jnp.nan, 1.0, 2.0])),
        (losses.free_space_bce, jnp.zeros(3), jnp.zeros(3)),
        (losses.floorplan_bce, jnp.zeros(3), jnp.ones(3)),
    ]
    for fn, pred, label in fns:
        off = jnp.zeros(3, bool)

        def value_and_grad(p, fn=fn, label=label, off=off):
            return fn(p, label, off), jax.grad(lambda q: fn(q, label, off)[0])(p)

        (loss, n), g = jax.jit(value_and_grad)(pred)
        assert float(loss) == 0.0 and float(n) == 0.0, fn.__name__
        assert bool(jnp.all(jnp.isfinite(g))) and float(jnp.abs(g).max()) == 0.0, fn.__name__


# ---------------------------------------------------------------- training


def test_tiny_batch_overfits_and_jit_traces_once():
    cfg = ModelConfig(**TINY_REMOTE)
    model = make_model(cfg)
    params = init_params(cfg, jax.random.key(0), (4, 64, 64, 3))["params"]
    batch = dict(images=_images(1, 4, 64, 64), label=jnp.asarray(
        np.random.default_rng(3).integers(0, 11, (4, 8))), mask=jnp.ones((4, 8), bool))
    batch["pixel"], batch["heading"], batch["depth"] = _points(2, 4, 8, (64, 64))
    opt = optax.adam(3e-3)
    traces = []

    @jax.jit
    def step(params, state, b):
        traces.append(1)  # runs once per trace

        def loss_fn(p):
            out = model.apply({"params": p}, b["images"], b["pixel"], b["heading"],
                              b["depth"], train=True)
            return losses.classification_nll(out["logits"], b["label"], b["mask"])[0]

        loss, g = jax.value_and_grad(loss_fn)(params)
        upd, state = opt.update(g, state, params)
        return optax.apply_updates(params, upd), state, loss

    state = opt.init(params)
    first = None
    for _ in range(100):
        params, state, loss = step(params, state, batch)
        first = float(loss) if first is None else first
    assert first == pytest.approx(math.log(11), abs=1e-5)  # zero-initialised heads
    assert float(loss) < 0.01, float(loss)  # about 1e-4 after 50 steps
    assert len(traces) == 1
