"""The binaural response: the bands split a spectrum without changing it, a wall on the
agent's left reaches the left ear first and louder, and an echo moves 2 m / 343 m/s
earlier when the agent walks 1 m towards its wall (worked by hand)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.echo import bands, response, specular
from crjax.echo.signal import EchoConfig
from crjax.scene import make_scene

CFG = EchoConfig(rays=512)  # every first-order path of these rooms is found
ROOM = make_scene(np.zeros((82, 82), np.float32), cell=0.1, ceiling=2.6)  # 8 x 8 m inside
IR = jax.jit(jax.vmap(lambda p: response.binaural_ir(ROOM, p, CFG)))


def test_the_bands_split_a_spectrum_without_changing_it():
    f = np.fft.rfftfreq(CFG.samples, 1 / CFG.fs)
    w = bands.band_weights(f)
    np.testing.assert_allclose(w.sum(0), 1.0, atol=1e-6)
    assert (w >= 0).all() and w[3, np.argmin(np.abs(f - 1000))] > 0.99
    # equal gains in every band: the broadband fractional-delay impulse, unchanged
    ir = response.impulse_response(jnp.array([1.0]), jnp.ones((1, 7)), CFG)
    at = 1.0 / CFG.speed * CFG.fs
    k = int(np.floor(at))
    want = np.zeros(CFG.samples)
    want[k], want[k + 1] = 1 - (at - k), at - k
    np.testing.assert_allclose(np.asarray(ir), want, atol=1e-5)
    assert bands.absorption_table().shape == (33, 7)
    assert float(bands.head_shadow(np.float32(1.0))[-1]) > 1.9  # facing: +6 dB
    assert float(bands.head_shadow(np.float32(-0.866))[-1]) < 0.2  # behind: -14.7 dB at 8 kHz


@jax.jit
def _paths(pose):
    """Both ears' arrivals and band amplitudes at `pose` (one compile)."""
    src, ears, axes = response.ears(pose, CFG)
    cands = specular.distinct(src, *specular.ray_planes(ROOM, src, jnp.asarray(
        specular.sphere_directions(CFG.rays)), CFG.max_order), CFG.paths)

    def one(ear, ear_axis):
        arr = specular.arrivals(ROOM, src, ear, cands, jnp.asarray(bands.reflection_table()))
        return arr, response.band_gains(arr, ear_axis, CFG)

    return jax.vmap(one)(ears, axes)


def _wall_path(pose, ear):
    """(length, band amplitudes) of the first-order path from the wall at y = 8.1 m."""
    arr, g = _paths(jnp.asarray(pose, jnp.float32))
    valid, order, direction = (np.asarray(x)[ear] for x in (arr.valid, arr.order,
                                                              arr.direction))
    pick = np.flatnonzero(valid & (order == 1) & (direction[:, 1] > 0.9))
    assert len(pick) == 1
    return float(np.asarray(arr.length)[ear, pick[0]]), np.asarray(g)[ear, pick[0]]


def test_a_wall_on_the_left_reaches_the_left_ear_first_and_louder():
    pose = [4.1, 7.1, 0.0]  # facing +x: the wall y = 8.1 is 1 m to the left
    (l_len, l_gain), (r_len, r_gain) = _wall_path(pose, 0), _wall_path(pose, 1)
    assert l_len == pytest.approx(2 * 1.0 - 0.1, abs=1e-4)  # to the left ear 0.1 m nearer
    assert r_len == pytest.approx(2 * 1.0 + 0.1, abs=1e-4)
    assert (l_gain > r_gain).all()
    assert l_gain[-1] > 5 * r_gain[-1]  # the head shadows the right ear at 8 kHz: 16.8 dB
    ir = np.asarray(IR(jnp.array([pose, pose], jnp.float32)))[0]  # the shape compiled below
    kl, kr = (int(round(n / CFG.speed * CFG.fs)) for n in (l_len, r_len))
    # in the left ear the wall's echo is the loudest sound within +-20 samples
    assert abs(int(np.argmax(np.abs(ir[0, kl - 20:kl + 21]))) - 20) <= 1
    assert np.abs(ir[0, kl - 3:kl + 4]).max() > 2 * np.abs(ir[1, kr - 3:kr + 4]).max()


def test_walking_one_metre_towards_a_wall_brings_its_echo_5_8_ms_earlier():
    far, near = [4.1, 6.1, 0.0], [4.1, 7.1, 0.0]
    shift = (_wall_path(far, 0)[0] - _wall_path(near, 0)[0]) / CFG.speed
    assert shift * 1e3 == pytest.approx(2.0 / 0.343, abs=1e-3)  # 5.83 ms
    irs = np.asarray(IR(jnp.array([far, near], jnp.float32)))
    peaks = []
    for ir, pose in zip(irs, (far, near), strict=True):
        k = int(round(_wall_path(pose, 0)[0] / CFG.speed * CFG.fs))
        peaks.append(k - 20 + int(np.argmax(np.abs(ir[0, k - 20:k + 21]))))
    assert abs((peaks[0] - peaks[1]) / CFG.fs - shift) <= 1.5 / CFG.fs


def test_a_pose_outside_the_grid_is_refused():
    with pytest.raises(ValueError, match="outside the scene's grid"):
        response.check_pose(ROOM, [9.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="finite numbers"):
        response.check_pose(ROOM, [np.nan, 1.0, 0.0])
    response.check_pose(ROOM, [4.0, 4.0, 0.3])


def test_the_spectrogram_is_scipys_stft():
    from scipy.signal import stft

    rng = np.random.default_rng(0)
    x = rng.normal(size=(2, CFG.samples)).astype(np.float32)
    ours = np.asarray(response.spectrogram(jnp.asarray(x)))
    _, _, z = stft(x, window="hann", nperseg=256, noverlap=256 - 64, boundary="zeros",
                   padded=False, scaling="spectrum", detrend=False)
    ref = np.log(np.abs(z) * 128 + 1e-6)  # scipy scales by the window's sum (128)
    assert ours.shape == ref.shape == (2, 129, CFG.samples // 64 + 1)
    np.testing.assert_allclose(ours, ref, atol=2e-3)
    rec = response.record(IR(jnp.array([[4.1, 7.1, 0.0]] * 2, jnp.float32))[0], CFG)
    assert rec.shape == (2, CFG.samples) and np.isfinite(np.asarray(rec)).all()


def test_the_diffuse_tail_decays_as_its_energy_histogram():
    from crjax.echo import diffuse

    cfg = EchoConfig(duration_s=0.4)
    room = make_scene(np.zeros((42, 52), np.float32), cell=0.1, ceiling=2.6)
    absorption = jnp.tile(jnp.asarray([0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55]), (33, 1))
    hist = jax.jit(lambda k: diffuse.energy_histogram(
        room, jnp.array([1.6, 1.7, 1.5]), jnp.array([3.9, 2.8, 1.2]), k, absorption,
        rays=2048, bounces=64, scattering=1.0, bins=400))(jax.random.key(0))
    want = diffuse.t30(hist, 1e-3)
    m = int(1e-3 * cfg.fs)
    tail = jax.jit(lambda h: response.diffuse_tail(h, 1e-3, jax.random.key(1), cfg,
                                                   start_s=0.0, fade_s=1e-4))
    for b in (0, 3, 6):  # one band at a time: its tail's energy per millisecond decays so
        p = np.asarray(tail(hist * (jnp.arange(7) == b)[:, None]))
        e = (p[: (cfg.samples // m) * m] ** 2).reshape(1, -1, m).sum(-1)
        assert float(diffuse.t30(e, m / cfg.fs)[0]) == pytest.approx(want[b], rel=0.10), b
    # and its level: the tail's energy is the histogram's over 4 pi
    p = np.asarray(tail(hist))
    assert float((p ** 2).sum()) == pytest.approx(float(hist.sum()) / (4 * np.pi), rel=0.15)


def test_the_tail_joins_the_response_deterministically_for_a_key():
    cfg = EchoConfig(rays=256, tail_rays=128, tail_bounces=12, max_order=1)  # (compiles sooner)
    fn = jax.jit(lambda k: response.binaural_ir(ROOM, jnp.array([4.1, 7.1, 0.0]), cfg, k))
    a, b = np.asarray(fn(jax.random.key(3))), np.asarray(fn(jax.random.key(3)))
    np.testing.assert_array_equal(a, b)
    dry = np.asarray(IR(jnp.array([[4.1, 7.1, 0.0]] * 2, jnp.float32))[0])
    late = slice(int(0.03 * cfg.fs), None)  # where the paths of order <= 2 thin out
    assert (dry[:, late] ** 2).sum() < 0.05 * (a[:, late] ** 2).sum()  # the tail dominates
    assert np.abs(a - np.asarray(fn(jax.random.key(4)))).max() > 0
    with pytest.raises(ValueError, match="needs a key"):
        response.binaural_ir(ROOM, jnp.array([4.1, 7.1, 0.0]), cfg)
