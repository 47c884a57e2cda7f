"""`crjax.echo.diffuse`: the reverberation time of a diffuse shoebox against Eyring's
formula, T = 0.161 V / (-S ln(1 - alpha)). Measured (4096 rays, 80 bounces, keys 0-2):
0.448-0.453 s against Eyring's 0.432 (Sabine 0.482) at absorption 0.2, 0.205-0.206 s
against 0.189 (Sabine 0.241: outside 10 %) at 0.4."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.echo import diffuse
from crjax.scene import make_scene

SCENE = make_scene(np.zeros((42, 52), np.float32), cell=0.1, ceiling=2.6)  # 5 x 4 x 2.6 m
INNER = np.array([0.1, 0.1, 0.0])  # where pyroomacoustics' room starts in the scene


@jax.jit
def _t30_hist(src, mic, absorption):
    """The energy histogram of SCENE (one compile per number of bands)."""
    return diffuse.energy_histogram(SCENE, src, mic, jax.random.key(0), absorption, rays=2048,
                                    bounces=64, scattering=1.0)


@pytest.mark.parametrize("alpha", [0.2, 0.4])
def test_a_diffuse_shoebox_decays_as_eyring_says(alpha):
    hist = _t30_hist(jnp.array([1.6, 1.7, 1.5]), jnp.array([3.9, 2.8, 1.2]),
                     jnp.full((33, 1), alpha, jnp.float32))
    v, s = 5.0 * 4.0 * 2.6, 2 * (5.0 * 4.0 + 5.0 * 2.6 + 4.0 * 2.6)
    eyring = 0.161 * v / (-s * np.log(1.0 - alpha))
    got = float(diffuse.t30(hist, 1e-3)[0])
    assert got == pytest.approx(eyring, rel=0.10), (got, eyring)


def test_t30_matches_pyroomacoustics_ray_tracer_in_the_same_room():
    """The same room, materials (absorption 0.3, fully scattering) and receiver sphere
    (0.5 m) as pyroomacoustics' ray tracer (its image sources off); its T30 is the
    median of 3 runs."""
    pra = pytest.importorskip("pyroomacoustics")
    alpha, src, mic = 0.3, np.array([1.5, 1.6, 1.5]), np.array([3.8, 2.7, 1.2])
    ref = []
    for seed in range(3):
        np.random.seed(seed)
        room = pra.ShoeBox([5.0, 4.0, 2.6], fs=16000, materials=pra.Material(alpha, 1.0),
                           max_order=0, ray_tracing=True, air_absorption=False)
        room.set_ray_tracing(n_rays=20000, receiver_radius=0.5, energy_thres=1e-9,
                             time_thres=2.0)
        room.add_source(src)
        room.add_microphone(mic)
        room.compute_rir()
        ref.append(float(room.measure_rt60(decay_db=30)[0, 0]))
    hist = _t30_hist(jnp.asarray(src + INNER, jnp.float32), jnp.asarray(mic + INNER, jnp.float32),
                     jnp.full((33, 1), alpha, jnp.float32))
    got = float(diffuse.t30(hist, 1e-3)[0])
    assert got == pytest.approx(float(np.median(ref)), rel=0.10), (got, ref)


def test_t30_per_octave_band_matches_pyroomacoustics_energy_histograms():
    """Absorption rising from 0.15 at 125 Hz to 0.45 at 8 kHz on every surface: each
    band's T30 within 10 % of the one read (the same Schroeder fit) from
    pyroomacoustics' ray-traced energy histograms of that band."""
    pra = pytest.importorskip("pyroomacoustics")
    coeffs = [0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45]  # at 125, 250, ..., 8000 Hz
    src, mic = np.array([1.5, 1.6, 1.5]), np.array([3.8, 2.7, 1.2])
    np.random.seed(0)
    m = pra.Material(energy_absorption={"coeffs": coeffs, "center_freqs": [
        125, 250, 500, 1000, 2000, 4000, 8000]}, scattering=1.0)
    room = pra.ShoeBox([5.0, 4.0, 2.6], fs=16000, materials=m, max_order=0, ray_tracing=True,
                       air_absorption=False)
    room.set_ray_tracing(n_rays=20000, receiver_radius=0.5, energy_thres=1e-9, time_thres=2.0,
                         hist_bin_size=1e-3)
    room.add_source(src)
    room.add_microphone(mic)
    room.compute_rir()
    ref = diffuse.t30(np.asarray(room.rt_histograms[0][0])[0], 1e-3)
    hist = _t30_hist(jnp.asarray(src + INNER, jnp.float32), jnp.asarray(mic + INNER, jnp.float32),
                     jnp.tile(jnp.asarray(coeffs, jnp.float32), (33, 1)))
    got = diffuse.t30(hist, 1e-3)
    assert ref.shape == got.shape == (7,) and (np.diff(ref) < 0).all()
    np.testing.assert_allclose(got, ref, rtol=0.10)


def test_the_histogram_runs_split_over_devices_as_in_one_piece():
    """Under shard_map (a batch of sources split over the devices, as a training batch
    that hears is made on several devices) the ray state the bounces carry must be
    device-varying; its histograms are the vmapped ones."""
    from jax.sharding import Mesh
    from jax.sharding import PartitionSpec as PS

    src = jnp.array([[1.6, 1.7, 1.5], [3.1, 2.2, 1.0]])
    keys = jax.random.split(jax.random.key(3), 2)
    absorption = jnp.full((33, 2), 0.3, jnp.float32)

    def hists(s, k):
        return jax.vmap(lambda s1, k1: diffuse.energy_histogram(
            SCENE, s1, jnp.array([3.9, 2.8, 1.2]), k1, absorption, rays=16, bounces=3,
            bins=40))(s, k)

    mesh = Mesh(np.array(jax.devices()[:1]), ("b",))
    split = jax.jit(jax.shard_map(hists, mesh=mesh, in_specs=(PS("b"), PS("b")),
                                  out_specs=PS("b")))(src, keys)
    whole = jax.jit(hists)(src, keys)
    assert float(whole.sum()) > 0
    np.testing.assert_allclose(np.asarray(split), np.asarray(whole), rtol=1e-6, atol=0)
