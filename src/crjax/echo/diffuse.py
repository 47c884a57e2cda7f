"""The diffuse tail of a room's response: stochastic ray tracing of sound energy, and the
reverberation time it decays at.

`energy_histogram` sends `rays` rays from the source in random directions, each with
an equal share of the energy in every band, for `bounces` reflections. At each surface a
ray loses the material's absorption (and on the way the air's) and leaves specularly, or
with probability `scattering` in a direction drawn from Lambert's cosine law about the
surface's normal. Every leg that passes within `radius` of the receiver adds the ray's
energy, divided by the sphere's cross-section, to the time bin of its arrival there:
the energy density's decay, the room's energy impulse response in bands. A pure function
of fixed shapes (bounces batches of `rays` traces), deterministic for a given key.

`t30` reads the reverberation time from a histogram's Schroeder integral: the fit of
its decay from -5 to -35 dB, extended to 60 dB.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .specular import off_surface, reflect
from .trace import CEILING, prepare, trace_rays


def _lambert(key, axis, sign):
    """A unit vector from Lambert's cosine law about the normal (axis, sign)."""
    u1, u2 = jax.random.uniform(key, (2,))
    r, phi = jnp.sqrt(u1), 2 * jnp.pi * u2
    local = jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), jnp.sqrt(1.0 - u1)])
    # the local z along the normal: rotate (x, y, z) so that z lands on `axis`
    v = jnp.roll(local, axis + 1)
    return v * jnp.where(jnp.arange(3) == axis, sign, 1.0)


def energy_histogram(scene, source, receiver, key, absorption, *, rays: int = 4096,
                     bounces: int = 60, scattering: float = 0.5, radius: float = 0.5,
                     bin_s: float = 1e-3, bins: int = 2000, speed: float = 343.0,
                     air_m=None) -> jax.Array:
    """(bands, bins) energy arriving at `receiver` in bins of `bin_s` seconds (module
    docstring). absorption: (materials + 1, bands) energy absorption per material id,
    the ceiling's last row; air_m: (bands,) the air's energy attenuation per metre
    (default none)."""
    nb = absorption.shape[1]
    air_m = jnp.zeros(nb) if air_m is None else jnp.asarray(air_m)
    grid = prepare(scene)
    dirs = jax.random.normal(key, (rays, 3))
    dirs = dirs / jnp.linalg.norm(dirs, axis=1, keepdims=True)
    keys = jax.random.split(jax.random.fold_in(key, 1), (rays, bounces))

    def leg(p, d, energy, travelled, hit, k):
        """One ray's leg to `hit`: (what it adds and where, its state after the bounce)."""
        # the receiver's distance to this leg, and where along it that is
        along = jnp.clip(jnp.dot(receiver - p, d), 0.0, hit.t)
        miss = jnp.linalg.norm(p + d * along - receiver)
        at = travelled + along
        seen = (miss < radius) & jnp.isfinite(hit.t)
        arrive = energy * jnp.exp(-air_m * along)
        b = jnp.clip((at / speed / bin_s).astype(jnp.int32), 0, bins)
        mat = jnp.where(hit.material == CEILING, -1, hit.material)
        energy = energy * jnp.exp(-air_m * hit.t) * (1.0 - absorption[mat])
        k1, k2 = jax.random.split(k)
        diffuse = jax.random.uniform(k1) < scattering
        d = jnp.where(diffuse, _lambert(k2, hit.axis, hit.sign), reflect(d, hit.axis))
        return (b, jnp.where(seen, arrive, 0.0)), (off_surface(hit), d, energy,
                                                     travelled + hit.t)

    def bounce(carry, ks):
        p, d, energy, travelled = carry
        hit = trace_rays(grid, p, d)
        out, carry = jax.vmap(leg)(p, d, energy, travelled, hit, ks)
        return carry, out

    # the energies and lengths start from the drawn directions' zeros, so that under
    # shard_map (poses split over devices) the carry is device-varying, as its updates are
    zero = jnp.zeros_like(dirs[:, 0])
    init = (jnp.broadcast_to(source, (rays, 3)), dirs,
            jnp.broadcast_to(zero[:, None] + 1.0 / rays, (rays, nb)), zero)
    b, e = jax.lax.scan(bounce, init, jnp.swapaxes(keys, 0, 1))[1]  # (bounces, rays, ...)
    hist = jnp.zeros((nb, bins + 1)).at[:, b.reshape(-1)].add(e.reshape(-1, nb).T)
    return hist[:, :bins] / (np.pi * radius ** 2)


def t30(hist, bin_s: float) -> np.ndarray:
    """(bands,) reverberation time (s) of energy histograms (bands, bins): the Schroeder
    integral's least-squares decay from -5 to -35 dB, extended to 60 dB (nan where the
    histogram does not decay by 35 dB)."""
    h = np.asarray(hist, np.float64)
    edc = np.cumsum(h[:, ::-1], axis=1)[:, ::-1]
    db = 10 * np.log10(np.maximum(edc / edc[:, :1], 1e-30))
    t = np.arange(h.shape[1]) * bin_s
    out = []
    for row in db:
        sel = (row <= -5) & (row >= -35)
        if row.min() > -35 or sel.sum() < 3:
            out.append(np.nan)
            continue
        slope = np.polyfit(t[sel], row[sel], 1)[0]
        out.append(-60.0 / slope)
    return np.array(out)
