"""The specular part of a room's response: image sources, found by rays and checked
path by path.

Every surface of a heightfield scene lies in an axis-aligned plane, so a specular
reflection is an image source: the source mirrored in the planes of its reflections in
turn. Which sequences of planes a sound can actually follow depends on the room (walls
end, furniture hides a wall), so they are found and checked in three steps, all of
fixed shapes:

1. `ray_planes`: `rays` rays from the source in directions spread evenly over the sphere
   (`sphere_directions`), each reflected specularly `order` times (`trace.trace`): the
   planes each ray meets are the candidate plane sequences, of every order up to
   `order`.
2. `image_sources`: each candidate's images (the source mirrored in its planes in turn).
3. `arrivals`: for a receiver, each candidate's path is traced back from the receiver
   towards its last image: the first surface met must be that plane where the straight
   line meets it, from there towards the previous image the previous plane, and so on,
   and the last leg must reach the source unobstructed. A candidate that passes is a
   sound path; its length is the receiver's distance to the last image, its amplitude
   1 / (4 pi length) times the reflection coefficient sqrt(1 - absorption) of the
   material at each reflection point. Candidates of the same image (rays that found the
   same planes, or perpendicular planes in the other order) are kept once. The direct
   path is order 0.

A path is found if one of the rays follows its sequence of planes; with rays spread
over the sphere that holds for every path whose bundle of rays from the source is wider
than the rays' spacing (about 4.5 degrees for 2048 rays).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .trace import CEILING, trace

NUDGE = 1e-4
"""m: a reflected ray starts this far off its surface, back in the air."""
TOL = 1e-3
"""m: how far a traced reflection point may lie from the image line's crossing of its
plane (and how close two candidates' planes are the same plane)."""


class Arrivals(NamedTuple):
    """The sound paths from the source to one receiver, one entry per candidate (the
    direct path first, then every ray's candidates of order 1 to N): length (m), gain
    (..., bands: the amplitude relative to 1 m from the source in free field, 1 / (4 pi
    length) times the reflection coefficients, per band of `reflection`), direction (the
    unit vector from the receiver towards where the sound comes from: its last image),
    order, valid (a sound path, kept once)."""

    length: jax.Array
    gain: jax.Array
    direction: jax.Array
    order: jax.Array
    valid: jax.Array


def sphere_directions(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread evenly over the sphere (a Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + 5.0 ** 0.5) * k
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1).astype(np.float32)


def reflect(v: jax.Array, axis: jax.Array) -> jax.Array:
    """v mirrored in a plane normal to `axis` (its component along it negated)."""
    return v * jnp.where(jnp.arange(3) == axis, -1.0, 1.0)


def off_surface(hit) -> jax.Array:
    """The hit point moved NUDGE back into the air along the surface's normal."""
    return hit.point + jnp.where(jnp.arange(3) == hit.axis, hit.sign * NUDGE, 0.0)


def ray_planes(scene, source: jax.Array, directions: jax.Array, order: int):
    """(axis, coordinate, found) of the planes each ray meets, (rays, order) each: the
    candidate plane sequences (module docstring, step 1)."""

    def one(d):
        p, axes, coords, found = source, [], [], []
        for _ in range(order):
            hit = trace(scene, p, d)
            axes.append(hit.axis)
            coords.append(hit.point[hit.axis])
            found.append(jnp.isfinite(hit.t))
            p, d = off_surface(hit), reflect(d, hit.axis)
        return jnp.stack(axes), jnp.stack(coords), jnp.stack(found)

    return jax.vmap(one)(directions)


def image_sources(source: jax.Array, axis: jax.Array, coord: jax.Array) -> jax.Array:
    """(rays, order, 3): the source mirrored in each ray's planes in turn (step 2)."""

    def one(ax, c):
        def mirror(img, plane):
            a, x = plane
            img = jnp.where(jnp.arange(3) == a, 2.0 * x - img, img)
            return img, img

        return jax.lax.scan(mirror, source, (ax, c))[1]

    return jax.vmap(one)(axis, coord)


def _leg(scene, start, target, axis, coord):
    """Trace from `start` towards `target`: (the first surface is the plane (axis,
    coord) where the line meets it, the hit)."""
    u = target - start
    u = u / jnp.linalg.norm(u)
    hit = trace(scene, start, u)
    along = u[axis]
    t_star = (coord - start[axis]) / jnp.where(along != 0, along, 1.0)
    ok = (hit.axis == axis) & (along != 0) & (t_star > 0) & (jnp.abs(hit.t - t_star) < TOL)
    return ok, hit


def _path(scene, source, receiver, images, axis, coord, n: int, reflection):
    """(valid, amplitude factor) of the order-n candidate whose images and planes are
    given (step 3)."""
    ok, gain, q = jnp.bool_(True), jnp.ones(reflection.shape[1:], jnp.float32), receiver
    for m in range(n - 1, -1, -1):
        good, hit = _leg(scene, q, images[m], axis[m], coord[m])
        ok = ok & good
        gain = gain * reflection[jnp.where(hit.material == CEILING, -1, hit.material)]
        q = off_surface(hit)
    u = source - q
    dist = jnp.linalg.norm(u)
    last = trace(scene, q, u / dist)
    return ok & (last.t >= dist - TOL), gain


def _first_valid(images: jax.Array, ok: jax.Array) -> jax.Array:
    """(rays,) True for the first candidate path of each distinct image (rays that found
    the same image, or mirrored it in perpendicular planes in the other order, which
    gives the same image)."""
    same = (jnp.abs(images[:, None] - images[None, :]) < TOL).all(-1)
    earlier = jnp.tril(same & ok[None, :], k=-1)  # [k, j]: a valid j < k, the same image
    return ok & ~earlier.any(axis=1)


def arrivals(scene, source: jax.Array, receiver: jax.Array, axis, coord, found,
             reflection: jax.Array) -> Arrivals:
    """The sound paths from `source` to `receiver` (3,) among the candidates of
    `ray_planes` (axis, coord, found), with `reflection` (materials + 1, bands), the
    amplitude reflection coefficient of each material id per band (its last row the
    ceiling's)."""
    order = axis.shape[1]
    images = image_sources(source, axis, coord)
    d0 = jnp.linalg.norm(source - receiver)
    direct = trace(scene, receiver, (source - receiver) / d0)
    bands = reflection.shape[1:]
    ends = [source[None]]
    lengths, gains, orders = [d0[None]], [jnp.ones((1,) + bands)], [jnp.zeros(1, jnp.int32)]
    valids = [(direct.t >= d0 - TOL)[None]]
    for n in range(1, order + 1):
        ok, g = jax.vmap(lambda im, ax, c, n=n: _path(scene, source, receiver, im, ax, c, n,
                                                       reflection))(images, axis, coord)
        ends.append(images[:, n - 1])
        lengths.append(jnp.linalg.norm(images[:, n - 1] - receiver, axis=-1))
        gains.append(g)
        orders.append(jnp.full(axis.shape[0], n, jnp.int32))
        valids.append(_first_valid(images[:, n - 1], ok & found[:, :n].all(axis=1)))
    length = jnp.concatenate(lengths)
    direction = (jnp.concatenate(ends) - receiver) / length[:, None]
    return Arrivals(length, jnp.concatenate(gains) / (4.0 * jnp.pi * length[:, None]),
                    direction, jnp.concatenate(orders), jnp.concatenate(valids))
