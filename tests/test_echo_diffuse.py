"""`crjax.echo.diffuse`: the reverberation time of a diffuse shoebox against Eyring's
formula, T = 0.161 V / (-S ln(1 - alpha)). Measured with keys 0-2: 0.448-0.453 s against
Eyring's 0.432 (Sabine 0.482) at absorption 0.2, 0.205-0.206 s against 0.189 (Sabine
0.241: outside 10 %) at 0.4."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.echo import diffuse
from crjax.scene import make_scene


@pytest.mark.parametrize("alpha", [0.2, 0.4])
def test_a_diffuse_shoebox_decays_as_eyring_says(alpha):
    h, w, ceiling = 42, 52, 2.6  # 5.0 x 4.0 x 2.6 m inside
    scene = make_scene(np.zeros((h, w), np.float32), cell=0.1, ceiling=ceiling)
    absorption = jnp.full((33, 1), alpha, jnp.float32)
    hist = jax.jit(lambda k: diffuse.energy_histogram(
        scene, jnp.array([1.6, 1.7, 1.5]), jnp.array([3.9, 2.8, 1.2]), k, absorption,
        rays=4096, bounces=80, scattering=1.0))(jax.random.key(0))
    v, s = 5.0 * 4.0 * 2.6, 2 * (5.0 * 4.0 + 5.0 * 2.6 + 4.0 * 2.6)
    eyring = 0.161 * v / (-s * np.log(1.0 - alpha))
    got = float(diffuse.t30(hist, 1e-3)[0])
    assert got == pytest.approx(eyring, rel=0.10), (got, eyring)
