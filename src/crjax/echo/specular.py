"""The specular part of a room's response: image sources, found by rays and checked
path by path.

Every surface of a heightfield scene lies in an axis-aligned plane, so a specular
reflection is an image source: the source mirrored in the planes of its reflections in
turn. Which sequences of planes a sound can actually follow depends on the room (walls
end, furniture hides a wall), so they are found and checked in four steps, all of
fixed shapes:

1. `ray_planes`: `rays` rays from the source in directions spread evenly over the sphere
   (`sphere_directions`), each reflected specularly `order` times (`trace.trace`): the
   planes each ray meets are the candidate plane sequences, of every order up to
   `order`.
2. `image_sources`: each candidate's images (the source mirrored in its planes in turn).
3. `distinct`: the distinct plane sequences of each order (many rays follow the same
   planes), at most `paths` of the highest order and half as many of each order below,
   the nearest images first.
4. `arrivals`: for a receiver, each candidate's path is traced back from the receiver
   towards its last image: the first surface met must be that plane where the straight
   line meets it, from there towards the previous image the previous plane, and so on,
   and the last leg must reach the source unobstructed. A candidate that passes is a
   sound path; its length is the receiver's distance to the last image, its amplitude
   1 / (4 pi length) times the reflection coefficient sqrt(1 - absorption) of the
   material at each reflection point. Candidates of the same image (perpendicular
   planes in the other order give the same image) are kept once. The direct path is
   order 0.

A path is found if one of the rays follows its sequence of planes; with rays spread
over the sphere that holds for every path whose bundle of rays from the source is wider
than the rays' spacing (about 4.5 degrees for 2048 rays).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .trace import CEILING, prepare, trace_rays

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
    scene = prepare(scene)
    p = jnp.broadcast_to(source, directions.shape)
    d, axes, coords, found = directions, [], [], []
    for _ in range(order):
        hit = trace_rays(scene, p, d)
        axes.append(hit.axis)
        coords.append(jnp.take_along_axis(hit.point, hit.axis[:, None], axis=1)[:, 0])
        found.append(jnp.isfinite(hit.t))
        p, d = jax.vmap(off_surface)(hit), jax.vmap(reflect)(d, hit.axis)
    return jnp.stack(axes, 1), jnp.stack(coords, 1), jnp.stack(found, 1)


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
    """Trace from each `start` (k, 3) towards its `target`: (the first surface is the
    plane (axis, coord) where the line meets it, the hit), (k,) each."""
    u = target - start
    u = u / jnp.linalg.norm(u, axis=-1, keepdims=True)
    hit = trace_rays(scene, start, u)
    along = jnp.take_along_axis(u, axis[:, None], axis=1)[:, 0]
    s0 = jnp.take_along_axis(start, axis[:, None], axis=1)[:, 0]
    t_star = (coord - s0) / jnp.where(along != 0, along, 1.0)
    ok = (hit.axis == axis) & (along != 0) & (t_star > 0) & (jnp.abs(hit.t - t_star) < TOL)
    return ok, hit


def _paths(scene, source, receiver, cand, reflection):
    """(valid, amplitude factors (k, bands)) of the order-n candidates `cand` (step 4)."""
    k, n = cand.axis.shape
    ok = jnp.ones(k, bool)
    gain = jnp.ones((k,) + reflection.shape[1:], jnp.float32)
    q = jnp.broadcast_to(receiver, (k, 3))
    for m in range(n - 1, -1, -1):
        good, hit = _leg(scene, q, cand.images[:, m], cand.axis[:, m], cand.coord[:, m])
        ok = ok & good
        gain = gain * reflection[jnp.where(hit.material == CEILING, -1, hit.material)]
        q = jax.vmap(off_surface)(hit)
    u = source - q
    dist = jnp.linalg.norm(u, axis=-1)
    last = trace_rays(scene, q, u / dist[:, None])
    return ok & (last.t >= dist - TOL), gain


def _first_valid(images: jax.Array, ok: jax.Array) -> jax.Array:
    """(rays,) True for the first candidate path of each distinct image (rays that found
    the same image, or mirrored it in perpendicular planes in the other order, which
    gives the same image)."""
    same = (jnp.abs(images[:, None] - images[None, :]) < TOL).all(-1)
    earlier = jnp.tril(same & ok[None, :], k=-1)  # [k, j]: a valid j < k, the same image
    return ok & ~earlier.any(axis=1)


class Candidates(NamedTuple):
    """The distinct plane sequences of one order n that the rays found (`distinct`):
    axis, coord (k, n), the planes in turn; images (k, n, 3), the source mirrored in
    them in turn; ok (k,), a candidate (False: padding)."""

    axis: jax.Array
    coord: jax.Array
    images: jax.Array
    ok: jax.Array


def _plane_keys(axis: jax.Array, coord: jax.Array) -> jax.Array:
    """(rays, n) int32 keys, equal for the same plane (its axis, its coordinate to TOL)."""
    return axis.astype(jnp.int32) + 4 * jnp.round(coord / TOL).astype(jnp.int32)


def distinct(source: jax.Array, axis: jax.Array, coord: jax.Array, found: jax.Array,
             paths: int) -> list[Candidates]:
    """For each order n = 1..N of the rays' planes (`ray_planes`: axis, coord, found,
    (rays, N)), the distinct sequences of n planes (rays that met the same planes in the
    same order count once), at most paths / 2^(N - n) of them (fewer sequences of
    fewer planes exist): those whose last image lies nearest the source (the shortest,
    loudest paths) where there are more."""
    rays, order = axis.shape
    images = image_sources(source, axis, coord)
    out = []
    for n in range(1, order + 1):
        k = min(max(1, int(paths) >> (order - n)), rays)
        ok = found[:, :n].all(axis=1)
        keys = jnp.where(ok[:, None], _plane_keys(axis[:, :n], coord[:, :n]),
                         jnp.iinfo(jnp.int32).max)
        perm = jnp.lexsort(tuple(keys[:, m] for m in range(n - 1, -1, -1)))
        ks = keys[perm]
        first = jnp.concatenate([jnp.ones(1, bool), (ks[1:] != ks[:-1]).any(axis=1)])
        dist = jnp.where(first & ok[perm],
                         jnp.linalg.norm(images[perm, n - 1] - source, axis=-1), jnp.inf)
        neg, idx = jax.lax.top_k(-dist, k)
        sel = perm[idx]
        out.append(Candidates(axis[sel, :n], coord[sel, :n], images[sel, :n],
                              jnp.isfinite(neg)))
    return out


def arrivals(scene, source: jax.Array, receiver: jax.Array, candidates: list[Candidates],
             reflection: jax.Array) -> Arrivals:
    """The sound paths from `source` to `receiver` (3,) among `candidates` (`distinct`,
    one entry per order), with `reflection` (materials + 1, bands), the amplitude
    reflection coefficient of each material id per band (its last row the ceiling's).
    `scene` may be its `trace.Grid`."""
    scene = prepare(scene)
    d0 = jnp.linalg.norm(source - receiver)
    direct = jax.tree.map(lambda a: a[0], trace_rays(scene, receiver[None],
                                                     ((source - receiver) / d0)[None]))
    bands = reflection.shape[1:]
    ends = [source[None]]
    lengths, gains, orders = [d0[None]], [jnp.ones((1,) + bands)], [jnp.zeros(1, jnp.int32)]
    valids = [(direct.t >= d0 - TOL)[None]]
    for n, cand in enumerate(candidates, start=1):
        ok, g = _paths(scene, source, receiver, cand, reflection)
        last = cand.images[:, -1]
        ends.append(last)
        lengths.append(jnp.linalg.norm(last - receiver, axis=-1))
        gains.append(g)
        orders.append(jnp.full(cand.ok.shape[0], n, jnp.int32))
        valids.append(_first_valid(last, ok & cand.ok))
    length = jnp.concatenate(lengths)
    direction = (jnp.concatenate(ends) - receiver) / length[:, None]
    return Arrivals(length, jnp.concatenate(gains) / (4.0 * jnp.pi * length[:, None]),
                    direction, jnp.concatenate(orders), jnp.concatenate(valids))
