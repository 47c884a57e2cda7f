"""Convolution as patches and the stem's max pool, against direct NumPy loops."""
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.models.conv import Conv, conv2d, use_patches
from crjax.models.resnet import max_pool_3x3_s2


def _np_conv(x, k, stride, pad):
    """Direct cross-correlation (what every deep-learning 'convolution' is), by loops."""
    (pt, pb), (pl, pr) = pad
    x = np.pad(x, ((0, 0), (pt, pb), (pl, pr), (0, 0)))
    kh, kw, cin, f = k.shape
    oh = (x.shape[1] - kh) // stride[0] + 1
    ow = (x.shape[2] - kw) // stride[1] + 1
    y = np.zeros((x.shape[0], oh, ow, f))
    for i in range(oh):
        for j in range(ow):
            win = x[:, i * stride[0]:i * stride[0] + kh, j * stride[1]:j * stride[1] + kw, :]
            y[:, i, j, :] = np.einsum("bhwc,hwcf->bf", win, k)
    return y


@pytest.mark.parametrize("impl", ["patches", "xla"])
@pytest.mark.parametrize("kernel,stride,pad", [(3, 1, 1), (3, 2, 1), (1, 2, 0), (7, 2, 3)])
def test_conv2d_matches_direct_loops(impl, kernel, stride, pad):
    rng = np.random.default_rng(kernel * 10 + stride)
    x = rng.normal(size=(2, 9, 7, 3)).astype(np.float32)
    k = rng.normal(size=(kernel, kernel, 3, 4)).astype(np.float32)
    p = ((pad, pad), (pad, pad))
    got = np.asarray(conv2d(jnp.asarray(x), jnp.asarray(k), (stride, stride), p, impl))
    np.testing.assert_allclose(got, _np_conv(x, k, (stride, stride), p), rtol=1e-4, atol=1e-4)


def test_patches_gradients_equal_xla_convolution():
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(4, 4, 4, 8)), jnp.float32)
    k = jnp.asarray(rng.normal(size=(3, 3, 8, 8)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(4, 2, 2, 8)), jnp.float32)

    def loss(x, k, impl):
        return jnp.sum(conv2d(x, k, (2, 2), ((1, 1), (1, 1)), impl) * w)

    gp = jax.grad(loss, argnums=(0, 1))(x, k, "patches")
    gx = jax.grad(loss, argnums=(0, 1))(x, k, "xla")
    for a, b in zip(gp, gx, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-4)


def test_conv_module_has_flax_conv_parameters_and_auto_rule():
    x = jnp.ones((1, 8, 8, 3))
    ours = Conv(5, (3, 3), padding=((1, 1), (1, 1))).init(jax.random.key(0), x)
    theirs = nn.Conv(5, (3, 3), padding=((1, 1), (1, 1))).init(jax.random.key(0), x)
    assert jax.tree.map(jnp.shape, ours) == jax.tree.map(jnp.shape, theirs)
    # same parameters -> same outputs as flax's own convolution
    np.testing.assert_allclose(
        np.asarray(Conv(5, (3, 3), padding=((1, 1), (1, 1))).apply(theirs, x)),
        np.asarray(nn.Conv(5, (3, 3), padding=((1, 1), (1, 1))).apply(theirs, x)),
        rtol=1e-5, atol=1e-5)
    assert use_patches("patches", 64) and not use_patches("xla", 1)
    assert use_patches("auto", 4) == (jax.default_backend() == "cpu") and not use_patches("auto", 8)
    with pytest.raises(ValueError, match="unknown convolution implementation 'cudnn'"):
        use_patches("cudnn")


def test_max_pool_matches_loops_and_flax():
    rng = np.random.default_rng(1)
    for shape in ((2, 8, 8, 3), (1, 7, 9, 2)):
        x = rng.normal(size=shape).astype(np.float32)
        xp = np.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)), constant_values=-np.inf)
        oh, ow = (shape[1] - 1) // 2 + 1, (shape[2] - 1) // 2 + 1
        want = np.array([[[xp[b, 2 * i:2 * i + 3, 2 * j:2 * j + 3].max(axis=(0, 1))
                           for j in range(ow)] for i in range(oh)] for b in range(shape[0])])
        got = np.asarray(max_pool_3x3_s2(jnp.asarray(x)))
        np.testing.assert_array_equal(got, want)
        ref = nn.max_pool(jnp.asarray(x), (3, 3), strides=(2, 2), padding=((1, 1), (1, 1)))
        np.testing.assert_array_equal(got, np.asarray(ref))
        # without ties the gradient goes to each window's maximum, as select-and-scatter's
        g = jax.grad(lambda v: jnp.sum(max_pool_3x3_s2(v) * jnp.arange(oh * ow).reshape(  # noqa: B023 (differentiated at once)
            1, oh, ow, 1)))(jnp.asarray(x))  # noqa: B023 (differentiated at once)
        gr = jax.grad(lambda v: jnp.sum(nn.max_pool(v, (3, 3), strides=(2, 2), padding=(
            (1, 1), (1, 1))) * jnp.arange(oh * ow).reshape(1, oh, ow, 1)))(jnp.asarray(x))  # noqa: B023 (differentiated at once)
        np.testing.assert_allclose(np.asarray(g), np.asarray(gr))
