"""`crjax.echo.trace` against a brute-force march written here (NumPy, tiny steps along
the ray, the occupancy rule of a heightfield), and against distances worked by hand in
a box room."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.echo.trace import CEILING, clearance, trace, trace_rays
from crjax.scene import make_scene

CELL = 0.1
TRACE = jax.jit(jax.vmap(trace, in_axes=(None, 0, 0)))  # one compile per grid shape
TRACE_RAYS = jax.jit(trace_rays)


def _box(h=30, w=40, ceiling=2.5):
    height = np.zeros((h, w), np.float32)
    return make_scene(height, cell=CELL, ceiling=ceiling)


def test_a_box_room_by_hand():
    scene = _box()  # the sealed border: walls at x = 0.1 and 3.9, y = 0.1 and 2.9 (m)
    fn = jax.jit(lambda o, d: trace(scene, o, d))
    o = jnp.array([1.0, 1.2, 1.5])
    cases = [((1, 0, 0), 2.9, 0, -1), ((-1, 0, 0), 0.9, 0, 1), ((0, 1, 0), 1.7, 1, -1),
             ((0, -1, 0), 1.1, 1, 1), ((0, 0, 1), 1.0, 2, -1), ((0, 0, -1), 1.5, 2, 1)]
    for d, t, axis, sign in cases:
        hit = fn(o, jnp.array(d, jnp.float32))
        assert float(hit.t) == pytest.approx(t, abs=1e-5), d
        assert (int(hit.axis), int(hit.sign)) == (axis, sign), d
    assert int(fn(o, jnp.array([0.0, 0.0, 1.0])).material) == CEILING
    # a diagonal ray to the corner region: the wall it reaches first
    d = jnp.array([3.0, 1.0, 0.0]) / jnp.sqrt(10.0)
    hit = fn(o, d)
    assert float(hit.t) == pytest.approx(2.9 * np.sqrt(10.0) / 3.0, abs=1e-5)
    assert int(hit.axis) == 0


def _reference(height, material, cell, ceiling, o, d, dt=2e-4, t_max=12.0):
    """(t, axis, sign, material) of the first occupied sample along the ray."""
    prev = o
    for k in range(1, int(t_max / dt)):
        p = o + d * (k * dt)
        i, j = int(np.floor(p[1] / cell)), int(np.floor(p[0] / cell))
        if p[2] >= ceiling:
            return k * dt, 2, -1, CEILING
        h = height[i, j]
        if p[2] <= 0.0 or p[2] < h:
            pi, pj = int(np.floor(prev[1] / cell)), int(np.floor(prev[0] / cell))
            if (pi, pj) != (i, j) and prev[2] >= 0 and prev[2] < h:
                axis = 0 if pj != j else 1
                sign = -int(np.sign(d[axis]))
            else:
                axis, sign = 2, 1
            return k * dt, axis, sign, int(material[i, j])
        prev = p
    return np.inf, -1, 0, -1


def test_clearance_is_the_chebyshev_distance_to_the_nearest_column_rounded_down():
    h = np.zeros((30, 41), np.float32)
    h[2, 3] = h[17, 29] = h[25, 5] = 0.5
    i, j = np.indices(h.shape)
    dist = np.min([np.maximum(np.abs(i - a), np.abs(j - b))
                   for a, b in ((2, 3), (17, 29), (25, 5))], axis=0)
    for cap in (4, 8, 32):
        r = np.asarray(clearance(jnp.asarray(h), cap=cap))
        want = np.where(dist == 0, 0, 2 ** np.floor(np.log2(np.maximum(dist, 1))))
        np.testing.assert_array_equal(r, np.minimum(want, cap).astype(int), err_msg=str(cap))


def _rays(rng, height, n: int, z_max: float, level: int):
    """(origins, unit directions) (n, 3) of n rays from random points above free cells
    of `height` up to z_max; the first `level` nearly level: long rays across the room."""
    free = np.argwhere(height == 0)
    pick = free[rng.integers(0, len(free), n)]
    origins = np.stack([(pick[:, 1] + rng.uniform(0.1, 0.9, n)) * CELL,
                        (pick[:, 0] + rng.uniform(0.1, 0.9, n)) * CELL,
                        rng.uniform(0.05, z_max, n)], axis=1).astype(np.float32)
    dirs = rng.normal(size=(n, 3)).astype(np.float32)
    dirs[:level, 2] *= 0.02
    return origins, dirs / np.linalg.norm(dirs, axis=1, keepdims=True)


@pytest.mark.parametrize("room", [0, 1, 2, 3])
def test_random_rooms_against_a_brute_force_march(room):
    """Cluttered rooms (rays cross one cell at a time) and an open one (rays leap across
    open floor), by `trace` and by `trace_rays`."""
    rng = np.random.default_rng(room)
    if room < 3:
        h = rng.choice([0.0] * 6 + [0.4, 0.9, 3.0], size=(20, 24)).astype(np.float32)
    else:
        h = rng.choice([0.0] * 200 + [0.4, 0.9, 3.0], size=(60, 70)).astype(np.float32)
    mat = rng.integers(1, 30, size=h.shape).astype(np.int32)
    scene = make_scene(h, mat, cell=CELL, ceiling=2.4, agent_radius=0.04)
    height, material = np.asarray(scene.height), np.asarray(scene.material)
    n = 40
    origins, dirs = _rays(rng, height, n, z_max=2.3, level=n // 4)
    for hits in (TRACE(scene, origins, dirs), TRACE_RAYS(scene, origins, dirs)):
        for k in range(n):
            t, axis, sign, m = _reference(height, material, CELL, 2.4, origins[k], dirs[k])
            assert float(hits.t[k]) == pytest.approx(t, abs=5e-4), (room, k)
            assert (int(hits.axis[k]), int(hits.sign[k]), int(hits.material[k])) == \
                (axis, sign, m), (room, k)
            np.testing.assert_allclose(np.asarray(hits.point[k]),
                                       origins[k] + dirs[k] * float(hits.t[k]), atol=1e-5)


def _room_rays(room, n=24):
    """A cluttered 20 x 24 room of seed `room` and n rays from its free cells."""
    rng = np.random.default_rng(10 + room)
    h = rng.choice([0.0] * 6 + [0.4, 0.9, 3.0], size=(20, 24)).astype(np.float32)
    scene = make_scene(h, rng.integers(1, 30, size=h.shape).astype(np.int32), cell=CELL,
                       ceiling=2.0 + 0.2 * room, agent_radius=0.04)
    return (scene,) + _rays(rng, np.asarray(scene.height), n, z_max=1.9, level=n // 3)


def test_trace_rays_under_vmap_gives_each_batch_element_its_own_hits():
    """vmapped, `trace_rays` walks the rays of every element as one batch (over poses of
    one scene, and over scenes with their own ceilings, nested as the echo models' batches
    are): each element's hits are those of `trace` on that element alone."""
    rooms = [_room_rays(r) for r in range(3)]
    stack = jax.tree.map(lambda *a: jnp.stack(a), *[s for s, _, _ in rooms])
    origins = np.stack([o for _, o, _ in rooms])
    dirs = np.stack([d for _, _, d in rooms])
    per_pose = jax.jit(jax.vmap(trace_rays, (None, 0, 0)))(rooms[0][0], origins, dirs)
    nested = jax.jit(jax.vmap(jax.vmap(trace_rays, (None, 0, 0)), (0, 0, 0)))(
        stack, origins.reshape(3, 4, 6, 3), dirs.reshape(3, 4, 6, 3))
    nested = jax.tree.map(lambda a: a.reshape((3, 24) + a.shape[3:]), nested)
    for r, (scene, o, d) in enumerate(rooms):
        alone = TRACE(rooms[0][0], origins[r], dirs[r])  # the poses' rays in room 0
        for got, ref in ((per_pose, alone), (nested, TRACE(scene, o, d))):
            for f in ("t", "axis", "sign", "material"):
                np.testing.assert_array_equal(np.asarray(getattr(got, f)[r]),
                                              np.asarray(getattr(ref, f)), err_msg=f"{r} {f}")
