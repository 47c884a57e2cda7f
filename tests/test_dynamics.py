import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.config import FORWARD, TURN_AROUND, TURN_LEFT, TURN_RIGHT, AgentConfig, WalkConfig
from crjax.scene import make_scene, stack_scenes
from crjax.sim import dynamics, walk
from helpers import exact_clearance, room_scene_arrays


def scripted(actions):
    """A policy that plays a fixed action list (indexed by the step counter)."""
    acts = jnp.asarray(actions, jnp.int32)

    def policy(u, state, params):
        return acts[state.t]

    return policy


def corridor():
    """Open floor x in [0.05, 2.0), wall from x = 2.0 m (cell 0.05 m, 40 x 60 cells)."""
    h = np.zeros((40, 60), np.float32)
    h[:, 40:] = 2.6
    return h


def test_scripted_walk_exact_poses_and_flags():
    s = make_scene(corridor(), cell=0.05)
    cfg = WalkConfig(steps=9, walks_per_scene=1, agent=AgentConfig(noise="none"))
    acts = [FORWARD, FORWARD, FORWARD, FORWARD, TURN_AROUND, FORWARD, TURN_LEFT, TURN_RIGHT,
            FORWARD]
    start = jnp.array([[[1.0, 1.0, 0.0]]])
    tr = walk.rollout(jax.random.key(0), stack_scenes([s]), cfg, policy=scripted(acts),
                      start_poses=start)
    pose = np.asarray(tr.pose[0, 0])
    coll = np.asarray(tr.collided[0, 0])
    # three free moves: x = 1.25, 1.5, 1.75; the 4th is stopped by the wall at x = 2.0:
    # contact at x = 2.0 - 0.18 = 1.82, stopped within 1 cm before it
    np.testing.assert_allclose(pose[1:4, 0], [1.25, 1.5, 1.75], atol=1e-5)
    x_stop = pose[4, 0]
    assert 1.81 <= x_stop <= 1.82 + 1e-6
    assert coll.tolist() == [False, False, False, True, False, False, False, False, False]
    # turn around: yaw pi, then a free move back 0.25 m
    assert abs(abs(pose[5, 2]) - math.pi) < 1e-5 and pose[5, 0] == pytest.approx(x_stop, abs=1e-6)
    assert pose[6, 0] == pytest.approx(x_stop - 0.25, abs=1e-5)
    # left 10 deg then right 10 deg: yaw back to pi, no translation
    yaw_after_left = pose[7, 2]
    assert math.remainder(yaw_after_left - math.pi, 2 * math.pi) == pytest.approx(
        math.radians(10), abs=1e-5)
    np.testing.assert_allclose(pose[7, :2], pose[6, :2], atol=1e-6)
    final = np.asarray(tr.final_pose[0, 0])
    assert final[0] == pytest.approx(x_stop - 0.5, abs=1e-5)
    assert final[1] == pytest.approx(1.0, abs=1e-5)
    # dead reckoning: commanded motion, the bumped move counted as no translation
    est = np.asarray(tr.final_est_pose[0, 0])
    assert est[0] == pytest.approx(1.75 - 0.5, abs=1e-5)


def test_stop_point_is_within_1cm_of_first_contact():
    h = room_scene_arrays()
    s = make_scene(h, cell=0.05)
    cfg = WalkConfig(agent=AgentConfig(noise="none"))
    spec = dynamics.step_spec(cfg)
    rng = np.random.default_rng(0)
    n = 4000
    xy = rng.uniform(0.3, 2.9, size=(n, 2))
    ok = exact_clearance(h, 0.05, (0, 0), xy, window=8) >= 0.18
    xy = xy[ok]
    yaw = rng.uniform(-np.pi, np.pi, len(xy))
    poses = jnp.asarray(np.c_[xy, yaw], jnp.float32)
    motion = jnp.array([0.25, 0.0, 0.0])
    res = jax.jit(jax.vmap(
        lambda p: dynamics.resolve_motion(s, p, motion, jnp.float32(0.18), spec)))
    new, clipped = (np.asarray(a) for a in res(poses))
    # never overlapping
    assert exact_clearance(h, 0.05, (0, 0), new[:, :2], window=8).min() >= 0.18 - 1e-5
    # for blocked moves: the exact first contact along the segment, by fine brute force
    d = np.c_[np.cos(yaw), np.sin(yaw)]
    blocked = np.flatnonzero(clipped)
    assert 50 < len(blocked) < len(xy)
    fr = np.linspace(0, 1, 501)
    pts = xy[blocked, None, :] + 0.25 * fr[None, :, None] * d[blocked, None, :]
    free = exact_clearance(h, 0.05, (0, 0), pts.reshape(-1, 2),
                           window=8).reshape(len(blocked), -1) >= 0.18
    first_contact = np.where(free.all(1), 0.25, 0.25 * fr[np.argmin(free, axis=1)])
    travelled = np.einsum("ij,ij->i", new[blocked, :2] - xy[blocked], d[blocked])
    gap = first_contact - travelled
    print("gap median %.4f p98 %.4f max %.4f" % (np.median(gap), np.percentile(gap, 98), gap.max()))
    assert gap.min() > -1e-3  # never beyond the contact
    assert np.median(gap) < 0.01 and np.percentile(gap, 98) < 0.02
    # free moves went the whole way
    free_moves = np.flatnonzero(~clipped)
    np.testing.assert_allclose(new[free_moves, :2], xy[free_moves] + 0.25 * d[free_moves],
                               atol=1e-5)


def test_packed_clearance_test_is_the_float_bound_rounded_down():
    """`is_free` (one packed uint32 per point) against the float bound
    `clearance_lower_bound` it rounds: never free where the bound is below the radius,
    always free where the bound clears it by one code unit (0.14 mm)."""
    from crjax.scene.core import clearance_lower_bound

    h = room_scene_arrays()
    s = make_scene(h, cell=0.05)
    rng = np.random.default_rng(3)
    bound = jax.jit(jax.vmap(lambda p: clearance_lower_bound(s, p)))
    unit = 0.025 * math.sqrt(2) / dynamics.CLEARANCE_LEVELS
    for r in (0.18, 0.1):
        xy = rng.uniform(-0.2, 3.4, size=(20000, 2)).astype(np.float32)
        near = xy[np.abs(np.asarray(bound(jnp.asarray(xy))) - r) < 0.02]  # points near the contour
        xy = np.concatenate([xy] + [near + rng.normal(0, sd, near.shape).astype(np.float32)
                                    for sd in (0.002, 0.0002)])
        lb = np.asarray(bound(jnp.asarray(xy)))
        free_at = jax.jit(lambda p: dynamics.is_free(s, p.T, jnp.float32(r)))  # noqa: B023 (called at once)
        free = np.asarray(free_at(jnp.asarray(xy)))
        assert not (free & (lb < r - 1e-6)).any()
        assert free[lb >= r + unit + 1e-6].all()
        assert 0.1 < free.mean() < 0.9 and (np.abs(lb - r) < unit).sum() > 10
    # the packing itself: corner bytes of a hand-made 2 x 3 lattice (half = 1, radius 1)
    unit = math.sqrt(2) / dynamics.CLEARANCE_LEVELS
    d = np.array([[0.5, 1 + 0.5 * unit, 1 + 10.5 * unit], [9.0, 1 + 3.5 * unit, 1.0]], np.float32)
    w = np.asarray(dynamics.pack_clearance(jnp.asarray(d), 1.0, 1.0))
    byte = lambda v, k: (int(v) >> (8 * k)) & 255  # noqa: E731
    # codes: D - r in [n u, (n+1) u) -> n + 1 (rounded down, with a 1/100 unit margin, so
    # D = r exactly -> 0, blocked); D < r -> 0; an excess >= 254 u -> 255; missing corners 0
    assert [byte(w[0, 0], k) for k in range(4)] == [0, 1, 255, 4]
    assert [byte(w[0, 1], k) for k in range(4)] == [1, 11, 4, 0]
    assert [byte(w[0, 2], k) for k in range(4)] == [11, 0, 0, 0]
    assert [byte(w[1, 0], k) for k in range(4)] == [255, 4, 0, 0]


def test_million_noisy_steps_never_overlap():
    h = room_scene_arrays()
    s = make_scene(h, cell=0.05)
    cfg = WalkConfig(steps=500, walks_per_scene=2000)
    tr = walk.rollout(jax.random.key(7), stack_scenes([s]), cfg)
    poses = np.asarray(tr.pose).reshape(-1, 3)
    assert len(poses) == 10 ** 6
    clear = exact_clearance(h, 0.05, (0, 0), poses[:, :2], window=5)
    assert clear.min() >= 0.18 - 1e-5, (
        f"cylinder overlapped an obstacle by {0.18 - clear.min():.4f} m")
    coll = np.asarray(tr.collided)
    assert 0.005 < coll.mean() < 0.3  # the walks do bump into things


def test_step_traces_once():
    s1 = make_scene(room_scene_arrays(), cell=0.05)
    s2 = make_scene(np.pad(corridor(), ((12, 12), (2, 2))), cell=0.05)
    cfg = WalkConfig()
    spec, params = dynamics.step_spec(cfg), dynamics.walk_params(cfg)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def f(key, scene, state, action):
        return dynamics.step(key, scene, state, action, params, spec)

    st = dynamics.WalkState(pose=jnp.array([1.0, 1.0, 0.3]), est_pose=jnp.array([1.0, 1.0, 0.3]),
                            collided=jnp.array(False), t=jnp.int32(0))
    for i, (sc, a) in enumerate([(s1, FORWARD), (s2, TURN_LEFT), (s1, TURN_RIGHT),
                                 (s2, TURN_AROUND)]):
        st, _ = f(jax.random.key(i), sc, st, jnp.int32(a))
    chex.clear_trace_counter()


def test_step_with_a_packed_grid_equals_step_with_the_scene():
    s = make_scene(room_scene_arrays(), cell=0.05)
    cfg = WalkConfig()
    spec, params = dynamics.step_spec(cfg), dynamics.walk_params(cfg)
    g = dynamics.grid_of(s, params.radius)
    st = dynamics.WalkState(pose=jnp.array([0.6, 0.6, 2.4]), est_pose=jnp.array([0.6, 0.6, 2.4]),
                            collided=jnp.array(False), t=jnp.int32(0))
    f = jax.jit(lambda sc, st, k: dynamics.step(k, sc, st, jnp.int32(FORWARD), params, spec))
    bumped = 0
    for i in range(12):
        a, info_a = f(s, st, jax.random.key(i))
        b, info_b = f(g, st, jax.random.key(i))
        np.testing.assert_array_equal(np.asarray(a.pose), np.asarray(b.pose))
        assert bool(info_a["collided"]) == bool(info_b["collided"])
        bumped += bool(info_a["collided"])
        st = a
    assert 0 < bumped < 12
    with pytest.raises(ValueError, match="radius"):
        dynamics.grid_of(s)
