"""The binaural response of a scene at a pose: what each ear records of the chirp.

The agent at pose (x, y, yaw) emits from (x, y, ear_height); its ears sit ear_spacing
apart on the line through it perpendicular to its heading, the left one on the left.
Each ear is a receiver of the specular paths (`specular.arrivals`), so the delay between
the ears comes from the geometry; each path's amplitude in each octave band is its
reflection coefficients' product over 4 pi times its length, the air's absorption over
that length (`bands.air`) and the head's shadow for the direction it arrives from
(`bands.head_shadow`). The impulse response is built per band, a fractional-delay
impulse (linear interpolation between the two nearest samples) per path, and the bands
are joined by `bands.band_weights` in the frequency domain. With `tail_rays`, the
diffuse tail (`diffuse_tail`) is added from `tail_from_s` on. The recording is the impulse
response convolved with the chirp.

    ir = binaural_ir(scene, pose, config)           # (2, samples): left, right
    rec = record(ir, config)                          # (2, samples), the chirp's echo

Pure and of fixed shapes: jit it, vmap it over poses (and scenes of one grid).
`check_pose` refuses, with the reason, a pose outside the scene's grid.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import bands, diffuse, specular, trace
from .signal import EchoConfig, chirp


def check_pose(scene, pose) -> None:
    """ValueError naming the problem for a pose (3,) (concrete) outside the scene's grid
    or an ear height outside the room."""
    p = np.asarray(pose, np.float64)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise ValueError(f"a pose is (x, y, yaw) of finite numbers (got {p!r})")
    x0, y0 = (float(v) for v in np.asarray(scene.origin))
    gh, gw = scene.height.shape[-2:]
    c = float(scene.cell)
    if not (x0 < p[0] < x0 + gw * c and y0 < p[1] < y0 + gh * c):
        raise ValueError(f"the pose ({p[0]:.3f}, {p[1]:.3f}) m lies outside the scene's grid "
                         f"x in ({x0:.3f}, {x0 + gw * c:.3f}), y in ({y0:.3f}, {y0 + gh * c:.3f})")


def ears(pose: jax.Array, config: EchoConfig):
    """(source (3,), ears (2, 3): left then right, their outward axes (2, 3))."""
    x, y, yaw = pose[0], pose[1], pose[2]
    src = jnp.stack([x, y, jnp.float32(config.ear_height)])
    left = jnp.stack([-jnp.sin(yaw), jnp.cos(yaw), jnp.float32(0.0)])
    axes = jnp.stack([left, -left])
    return src, src + 0.5 * config.ear_spacing * axes, axes


def band_gains(arr: specular.Arrivals, axis: jax.Array, config: EchoConfig) -> jax.Array:
    """(paths, bands) amplitude of each path at an ear of outward `axis`, 0 where it is
    not a sound path."""
    g = arr.gain * bands.air(arr.length, jnp) * bands.head_shadow(
        arr.direction @ axis, config.speed, jnp)
    return jnp.where(arr.valid[:, None], g, 0.0)


def impulse_response(length: jax.Array, gains: jax.Array, config: EchoConfig) -> jax.Array:
    """(samples,) of paths of `length` (m) and amplitudes `gains` (paths, bands)."""
    n = config.samples
    at = length / config.speed * config.fs
    k = jnp.floor(at).astype(jnp.int32)
    frac = at - k
    per_band = jnp.zeros((gains.shape[1], n + 1), jnp.float32)
    k0, k1 = jnp.clip(k, 0, n), jnp.clip(k + 1, 0, n)  # beyond the recording: sample n
    per_band = per_band.at[:, k0].add((gains * (1.0 - frac)[:, None]).T)
    per_band = per_band.at[:, k1].add((gains * frac[:, None]).T)
    per_band = per_band[:, :n]
    w = jnp.asarray(bands.band_weights(np.fft.rfftfreq(n, 1.0 / config.fs)))
    return jnp.fft.irfft((jnp.fft.rfft(per_band, axis=-1) * w).sum(0), n)


def binaural_ir(scene, pose: jax.Array, config: EchoConfig, key=None) -> jax.Array:
    """(2, samples): the left and right ears' impulse responses at `pose` (x, y, yaw):
    the specular paths, and with config.tail_rays > 0 the diffuse tail
    (`diffuse.energy_histogram` to each ear, `diffuse_tail`), drawn from `key`."""
    src, ear_pos, axes = ears(jnp.asarray(pose, jnp.float32), config)
    grid = trace.prepare(scene)
    dirs = jnp.asarray(specular.sphere_directions(config.rays))
    cands = specular.distinct(src, *specular.ray_planes(grid, src, dirs, config.max_order),
                              config.paths)
    refl = jnp.asarray(bands.reflection_table())

    def one(ear, ear_axis):
        arr = specular.arrivals(grid, src, ear, cands, refl)
        return impulse_response(arr.length, band_gains(arr, ear_axis, config), config)

    ir = jax.vmap(one)(ear_pos, axes)
    if config.tail_rays == 0:
        return ir
    if key is None:
        raise ValueError("binaural_ir: a diffuse tail (tail_rays > 0) needs a key")
    return ir + jax.vmap(lambda ear, k: _tail(grid, src, ear, k, config))(
        ear_pos, jax.random.split(key, 2))


def _tail(grid, src, ear, key, config: EchoConfig) -> jax.Array:
    """One ear's diffuse tail: its energy histogram in the scene's materials and air
    (`grid`: the scene's `trace.Grid`, prepared once for both ears and the specular part)."""
    bin_s = 1e-3
    hist = diffuse.energy_histogram(grid, src, ear, key, jnp.asarray(bands.absorption_table()),
                            rays=config.tail_rays, bounces=config.tail_bounces,
                            scattering=config.scattering, bin_s=bin_s,
                            bins=int(np.ceil(config.duration_s / bin_s)), speed=config.speed,
                            air_m=jnp.asarray(bands.AIR_DB_PER_KM) * 1e-3 * np.log(10) / 10)
    return diffuse_tail(hist, bin_s, jax.random.fold_in(key, 7), config,
                        start_s=config.tail_from_s)


def record(ir: jax.Array, config: EchoConfig) -> jax.Array:
    """(..., samples): the impulse responses (..., samples) convolved with the chirp, cut
    to the recording's length."""
    x = jnp.asarray(chirp(config))
    n = ir.shape[-1] + x.shape[0]
    y = jnp.fft.irfft(jnp.fft.rfft(ir, n) * jnp.fft.rfft(x, n), n)
    return y[..., :ir.shape[-1]]


def spectrogram(x: jax.Array, n_fft: int = 256, hop: int = 64, floor: float = 1e-6) -> jax.Array:
    """(..., n_fft // 2 + 1, frames) log-magnitude spectrogram log(|STFT| + floor) of
    recordings x (..., samples): periodic Hann windows of n_fft samples every hop
    samples, the signal padded with n_fft // 2 zeros at both ends (frames = samples //
    hop + 1), what the echo models take."""
    n = x.shape[-1]
    pad = [(0, 0)] * (x.ndim - 1) + [(n_fft // 2, n_fft // 2)]
    xp = jnp.pad(x, pad)
    frames = n // hop + 1
    idx = jnp.arange(frames)[:, None] * hop + jnp.arange(n_fft)[None, :]
    window = 0.5 - 0.5 * jnp.cos(2 * jnp.pi * jnp.arange(n_fft) / n_fft)
    spec = jnp.fft.rfft(xp[..., idx] * window, axis=-1)
    return jnp.log(jnp.abs(spec) + floor).swapaxes(-1, -2)


def diffuse_tail(hist: jax.Array, bin_s: float, key, config: EchoConfig,
                 start_s: float = 0.010, fade_s: float = 0.002) -> jax.Array:
    """(samples,) pressure of an energy histogram (bands, bins of bin_s seconds;
    `diffuse.energy_histogram`): per band, white noise limited to the band
    (`bands.band_weights`, scaled to unit power), times the square root of the band's
    energy per sample in each bin over 4 pi (pressure squared relative to 1 m from the
    source, as the specular paths' amplitudes are), faded in from start_s over fade_s
    (the specular paths stand before it). Deterministic for a given key."""
    n = config.samples
    nb = hist.shape[0]
    w = jnp.asarray(bands.band_weights(np.fft.rfftfreq(n, 1.0 / config.fs)))
    noise = jnp.fft.irfft(jnp.fft.rfft(jax.random.normal(key, (nb, n)), axis=-1) * w, n)
    noise = noise / jnp.sqrt(jnp.mean(noise ** 2, axis=-1, keepdims=True))
    per_bin = max(1, int(round(bin_s * config.fs)))
    k = jnp.clip(jnp.arange(n) // per_bin, 0, hist.shape[1] - 1)
    env = jnp.sqrt(jnp.maximum(hist[:, k], 0.0) / (4.0 * jnp.pi * per_bin))
    t = jnp.arange(n) / config.fs
    fade = jnp.clip((t - start_s) / fade_s, 0.0, 1.0)
    return (noise * env).sum(0) * fade
