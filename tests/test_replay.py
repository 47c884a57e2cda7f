"""Collision-replay labels: hand-worked walks (censoring, turns, collisions at step 0 and in
a row, turn-around masking), egocentric classes, remote candidates on hand-placed poses,
the floor projection as the exact inverse of the renderer, uniform sampling without
replacement, occlusion flags, jit and vmap."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.config import CameraConfig, ConfigError
from crjax.datasets import replay as rp
from crjax.render import render
from crjax.scene import make_scene
from helpers import room_scene_arrays

F, L, R, A = 0, 1, 2, 3  # forward, turn_left, turn_right, turn_around
U = rp.UNKNOWN

# walk A: turns between moves, a collision at step 3, then censoring after it
ACT_A = [F, L, F, F, A, F, R, F, F, L, F, F]
COL_A = [0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0]
# walk B: collision at step 0, clipping before a collision, consecutive bumps (7 and 9)
ACT_B = [F, A, F, F, F, L, F, F, A, F, A, R]
COL_B = [1, 0, 0, 0, 0, 0, 0, 1, 0, 1, 0, 0]


def _arr(act, col):
    return jnp.asarray(act, jnp.int32), jnp.asarray(col, bool)


def test_labels_walk_a_cap3():
    label, known = rp.steps_to_collision(*_arr(ACT_A, COL_A), cap=3)
    # t=0: forwards 0, 2 before the bump at 3; t=1: only 2 (the turn does not count);
    # after the bump 5 forwards remain from t=4 (5,7,8,10,11): >= 3 -> "3 or more" known
    # down to t=8 (8,10,11); from t=9 only 2 remain -> censored
    np.testing.assert_array_equal(label, [2, 1, 1, 0, 3, 3, 3, 3, 3, U, U, U])
    np.testing.assert_array_equal(known, [1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0])
    assert label.dtype == jnp.int32 and known.dtype == jnp.bool_
    mask = rp.sample_mask(jnp.asarray(ACT_A), known)
    np.testing.assert_array_equal(mask, [1, 1, 1, 1, 0, 1, 1, 1, 1, 0, 0, 0])


def test_labels_walk_b():
    act, col = _arr(ACT_B, COL_B)
    label, known = rp.steps_to_collision(act, col, cap=3)
    # bump at 0 -> 0; t=1..3 see 4 / 4 / 3 forwards (2,3,4,6) before the bump at 7 -> 3;
    # t=4: 4,6 -> 2; t=5, 6: 6 -> 1; bumps at 7 and 9 -> 0; t=8 (turn around): no
    # forward before the bump at 9 -> 0; t=10, 11: no bump and no forward left -> censored
    np.testing.assert_array_equal(label, [0, 3, 3, 3, 2, 1, 1, 0, 0, 0, U, U])
    np.testing.assert_array_equal(known, [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0])
    np.testing.assert_array_equal(rp.sample_mask(act, known), [1, 0, 1, 1, 1, 1, 1, 1, 0, 1, 0, 0])
    label10, known10 = rp.steps_to_collision(act, col, cap=10)
    np.testing.assert_array_equal(label10, [0, 4, 4, 3, 2, 1, 1, 0, 0, 0, U, U])
    np.testing.assert_array_equal(known10, known)


def test_labels_no_collision_censoring():
    act = jnp.zeros((12,), jnp.int32)  # 12 forward moves, no bump
    label, known = rp.steps_to_collision(act, jnp.zeros((12,), bool), cap=10)
    # 12, 11, 10 forward moves remain at t = 0, 1, 2: "10 or more" is known; then unknown
    np.testing.assert_array_equal(label, [10, 10, 10] + [U] * 9)
    np.testing.assert_array_equal(known, [1, 1, 1] + [0] * 9)


def test_labels_batched_match_single_and_reference():
    act = jnp.stack([jnp.asarray(ACT_A), jnp.asarray(ACT_B)])
    col = jnp.stack([jnp.asarray(COL_A, bool), jnp.asarray(COL_B, bool)])
    lab, kn = rp.steps_to_collision(act, col, cap=3)
    for b, (a_, c_) in enumerate([(ACT_A, COL_A), (ACT_B, COL_B)]):
        l1, k1 = rp.steps_to_collision(*_arr(a_, c_), cap=3)
        np.testing.assert_array_equal(lab[b], l1)
        np.testing.assert_array_equal(kn[b], k1)
    # random walks against a loop reference
    rng = np.random.default_rng(0)
    act = rng.choice(4, size=(3, 5, 40), p=[0.6, 0.15, 0.15, 0.1])
    col = (act == F) & (rng.random(act.shape) < 0.15)
    lab, kn = map(np.asarray, rp.steps_to_collision(jnp.asarray(act), jnp.asarray(col), cap=4))
    for idx in np.ndindex(act.shape[:-1]):
        a_, c_ = act[idx], col[idx]
        for t in range(act.shape[-1]):
            n, hit = 0, False
            for s in range(t, act.shape[-1]):
                if c_[s]:
                    hit = True
                    break
                n += a_[s] == F
            want_known = hit or n >= 4
            assert bool(kn[idx][t]) == want_known
            assert int(lab[idx][t]) == (min(n, 4) if want_known else U)


def test_egocentric_samples():
    ego = rp.egocentric_samples(*_arr(ACT_A, COL_A), cap=3)
    assert (rp.EGO_LEFT, rp.EGO_FORWARD, rp.EGO_RIGHT) == (0, 1, 2)
    np.testing.assert_array_equal(ego.next_action, [1, 0, 1, 1, -1, 1, 2, 1, 1, 0, 1, 1])
    np.testing.assert_array_equal(ego.label, [2, 1, 1, 0, 3, 3, 3, 3, 3, U, U, U])
    np.testing.assert_array_equal(ego.valid, [1, 1, 1, 1, 0, 1, 1, 1, 1, 0, 0, 0])
    assert ego.next_action.dtype == jnp.int32


def test_replay_config_validation():
    c = rp.ReplayConfig()
    assert (c.cap, c.square_near, c.square_size, c.num_classes) == (10, 0.5, 4.0, 11)
    for kw, field in [(dict(cap=0), "replay.cap"), (dict(cap=2.5), "replay.cap"),
                      (dict(square_near=-0.1), "replay.square_near"),
                      (dict(square_size=0.0), "replay.square_size"),
                      (dict(square_size=float("nan")), "replay.square_size")]:
        with pytest.raises(ConfigError, match=field):
            rp.ReplayConfig(**kw)
    with pytest.raises(ConfigError, match="cap"):
        rp.steps_to_collision(jnp.zeros(3, jnp.int32), jnp.zeros(3, bool), cap=0)


# ------------------------------------------------------------------ geometry
CAM0 = CameraConfig(width=32, height=32, hfov_deg=90.0, height_m=1.5, pitch_deg=0.0)  # f = 16


def _world(cam, fwd, left):
    """World (x, y) of ground-frame (forward, left) for camera pose cam."""
    c, s = math.cos(cam[2]), math.sin(cam[2])
    return cam[0] + c * fwd - s * left, cam[1] + s * fwd + c * left


def test_ground_frame_and_projection_by_hand():
    cam = (1.0, 2.0, math.pi / 2)  # looking along +y: forward = y - 2, left = 1 - x
    pts = np.array([[0.5, 4.0, math.pi / 2 + 0.3], [1.0, 1.0, math.pi], [3.0, 3.0, -math.pi / 2]])
    fwd, left, head = rp.ground_frame(jnp.asarray(cam), jnp.asarray(pts, jnp.float32))
    np.testing.assert_allclose(fwd, [2.0, -1.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(left, [0.5, 0.0, -2.0], atol=1e-6)
    np.testing.assert_allclose(head, [0.3, math.pi / 2, math.pi], atol=1e-6)  # -pi -> +pi
    pix, z, ok = rp.floor_projection(jnp.asarray(cam), jnp.asarray(pts[:, :2], jnp.float32), CAM0)
    # pitch 0: x = 16 - 16 left / fwd, y = 16 + 16 * 1.5 / fwd, z = fwd
    np.testing.assert_allclose(pix[0], [12.0, 28.0], atol=1e-5)
    np.testing.assert_allclose(z, [2.0, -1.0, 1.0], atol=1e-6)
    np.testing.assert_array_equal(ok, [True, False, False])  # behind; below the image
    # pitched camera against an independent rotation
    cam_p = CameraConfig(width=32, height=32, hfov_deg=90.0, height_m=1.5, pitch_deg=-30.0)
    p = math.radians(-30.0)
    # camera axes in (forward, left, up): optical o, right r, down d
    o = np.array([math.cos(p), 0.0, math.sin(p)])
    r = np.array([0.0, -1.0, 0.0])
    d = np.cross(o, r)  # o x r points down for a right-handed (x right, y down, z fwd) frame
    q = np.array([2.0, 0.5, -1.5])  # the point at (forward 2, left 0.5) relative to the camera
    zz = q @ o
    want = (16 * (q @ r) / zz + 16, 16 * (q @ d) / zz + 16)
    pix, z, ok = rp.floor_projection(jnp.asarray(cam),
                                     jnp.asarray(_world(cam, 2.0, 0.5), jnp.float32), cam_p)
    np.testing.assert_allclose(pix, want, atol=1e-4)
    np.testing.assert_allclose(z, zz, rtol=1e-6)
    assert bool(ok)


def _remote_walk():
    """A walk of 9 steps, camera step i = 2 at (1, 2) looking along +y (est poses)."""
    cam = (1.0, 2.0, math.pi / 2)
    fl = [(2.0, 0.0), (2.0, 0.0), (0.0, 0.0), (2.0, 0.5), (1.0, 0.0), (-1.0, 0.0),
          (1.6, 1.8), (4.0, -1.0), (3.0, -1.9)]
    dyaw = [0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0, -3.0, 3.5]
    est = np.array([_world(cam, f, left) + (cam[2] + dy,)
                    for (f, left), dy in zip(fl, dyaw, strict=True)], np.float32)
    label = np.array([5, 4, 3, 2, 1, 9, 0, 7, 6], np.int32)
    valid = np.array([1, 1, 1, 1, 1, 1, 1, 0, 1], bool)
    collided = np.array([0, 0, 0, 0, 0, 0, 1, 0, 0], bool)
    return est, label, valid, collided


def test_remote_candidates_by_hand():
    est, label, valid, collided = _remote_walk()
    cfg = rp.ReplayConfig()
    fn = jax.jit(rp.remote_candidates, static_argnames=("camera", "config"))
    c = fn(est, label, valid, collided, jnp.int32(2), camera=CAM0, config=cfg)
    c = jax.tree.map(np.asarray, c)
    # j=0,1: in the square and view but before i; j=2: i itself (forward 0); j=3: inside;
    # j=4: in the square but below the image (y = 40); j=5: behind the camera; j=6: in
    # the square, left of the view (x = -2); j=7: inside but not a valid sample;
    # j=8: near the square's side (left -1.9), in view
    np.testing.assert_array_equal(c.mask, [0, 0, 0, 1, 0, 0, 0, 0, 1])
    np.testing.assert_allclose(c.ground[3], [2.0, 0.5], atol=1e-5)
    np.testing.assert_allclose(c.ground[8], [3.0, -1.9], atol=1e-5)
    np.testing.assert_allclose(c.pixel[3], [12.0, 28.0], atol=1e-4)
    np.testing.assert_allclose(c.pixel[4], [16.0, 40.0], atol=1e-4)
    np.testing.assert_allclose(c.pixel[6], [-2.0, 31.0], atol=1e-4)
    np.testing.assert_allclose(c.pixel[8], [16 + 16 * 1.9 / 3, 24.0], atol=1e-4)
    np.testing.assert_allclose(c.depth[[3, 4, 5, 8]], [2.0, 1.0, -1.0, 3.0], atol=1e-5)
    np.testing.assert_allclose(c.heading[[3, 7, 8]], [0.3, -3.0, 3.5 - 2 * math.pi], atol=1e-5)
    np.testing.assert_array_equal(c.label, label)
    np.testing.assert_array_equal(c.collided, collided)
    # camera step i = 0: step 1 stands where step 0 does (forward 0) -> not in the square
    c0 = fn(est, label, valid, collided, jnp.int32(0), camera=CAM0, config=cfg)
    assert not bool(c0.mask[0]) and not bool(c0.mask[1])
    # a smaller square drops j=8 (forward 3 > 0.5 + 2) and keeps j=3
    c_small = fn(est, label, valid, collided, jnp.int32(2), camera=CAM0,
                 config=rp.ReplayConfig(square_size=2.0))
    np.testing.assert_array_equal(c_small.mask, [0, 0, 0, 1, 0, 0, 0, 0, 0])


# ------------------------------------------------------------------ renderer round trip
def _room():
    return make_scene(room_scene_arrays(), cell=0.05)


def _cam(pitch):
    return CameraConfig(width=32, height=32, hfov_deg=90.0, height_m=1.5, pitch_deg=pitch)


@pytest.mark.parametrize("pitch", [0.0, -20.0, -30.0])
def test_floor_projection_inverts_renderer(pitch):
    cam = _cam(pitch)
    poses = np.array([[0.6, 0.6, 0.7], [2.6, 1.2, 2.6], [1.5, 2.9, -1.9], [0.5, 1.6, -0.1]],
                     np.float32)
    room = _room()
    outs = [render(room, q, cam) for q in poses]  # unbatched: one compile per camera
    out = jax.tree.map(lambda *x: jnp.stack(x), *outs)
    jj, ii = np.meshgrid(np.arange(32) + 0.5, np.arange(32) + 0.5)  # (x col, y row) centres
    centres = np.stack([jj, ii], -1)
    @jax.jit
    def project(pose, o):
        pix, z, ok = rp.floor_projection(pose, o.floor_xy, cam)
        return (pix, z, ok, rp.visible(o.depth, pix, z), rp.visible(o.depth, pix, z, camera=cam),
                rp.floor_depth_at_rows(pix[..., 1], cam))

    n_floor = 0
    for k in range(len(poses)):
        floor = np.asarray(out.floor[k])
        o = jax.tree.map(lambda x: x[k], out)  # noqa: B023 (called at once)
        pix, z, ok, vis, vis_cam, zrow = map(np.asarray, project(jnp.asarray(poses[k]), o))
        assert ok[floor].all()
        np.testing.assert_allclose(pix[floor], centres[floor], atol=1e-3)
        np.testing.assert_allclose(z[floor], np.asarray(out.depth[k])[floor], rtol=1e-4)
        # and every such floor point counts as visible in its own frame
        assert vis[floor].all() and vis_cam[floor].all()
        np.testing.assert_allclose(zrow[floor], z[floor], rtol=1e-4)
        n_floor += floor.sum()
    assert n_floor > 150


def test_visible_occlusion():
    cam = _cam(-30.0)
    h = room_scene_arrays() * 0
    h[:, 40:42] = 2.6  # a full wall across the room at x = 2.0 .. 2.1 m
    scene = make_scene(h, cell=0.05)
    pose = np.array([[0.5, 1.6, 0.0]], np.float32)  # looking along +x at the wall 1.5 m ahead
    out = jax.tree.map(lambda x: x[None], render(scene, pose[0], cam))
    pts = jnp.asarray([[1.5, 1.8],    # open floor 1 m ahead
                       [2.7, 1.6],    # free floor behind the wall (forward 2.2 m)
                       [0.0, 1.6]],   # behind the camera
                      jnp.float32)
    pix, z, ok = rp.floor_projection(jnp.asarray(pose[0]), pts, cam)
    np.testing.assert_array_equal(ok, [True, True, False])
    for camera in (None, cam):
        vis = rp.visible(out.depth[0], pix, z, camera=camera)
        np.testing.assert_array_equal(vis, [True, False, False])
    # random floor points: open floor in front of the wall is visible (up to pixels that
    # straddle the wall's base), everything behind the wall is occluded
    rng = np.random.default_rng(1)
    front = np.stack([rng.uniform(0.6, 1.9, 4000), rng.uniform(0.15, 3.05, 4000)], -1)
    back = np.stack([rng.uniform(2.2, 3.05, 4000), rng.uniform(0.15, 3.05, 4000)], -1)
    for pts, want in ((front, True), (back, False)):
        pix, z, ok = map(np.asarray, rp.floor_projection(jnp.asarray(pose[0]),
                                                         jnp.asarray(pts, jnp.float32), cam))
        assert ok.sum() > 500
        vis = np.asarray(rp.visible(out.depth[0], pix, z, camera=cam))[ok]
        assert (vis == want).mean() > (0.99 if want else 1.0 - 1e-9), (want, vis.mean())


# ------------------------------------------------------------------ sampling
def _cands(mask):
    mask = jnp.asarray(mask, bool)
    T = mask.shape[0]
    t = jnp.arange(T, dtype=jnp.float32)
    return rp.RemoteCandidates(pixel=jnp.stack([t, t], -1), heading=t, depth=t,
                               label=jnp.arange(T, dtype=jnp.int32), collided=mask,
                               ground=jnp.stack([t, -t], -1), mask=mask)


def test_sample_remote_masked_without_replacement_deterministic():
    mask = np.array([0, 1, 1, 0, 1, 0, 1, 1, 0, 1], bool)
    c = _cands(mask)
    s = rp.sample_remote(jax.random.key(3), c, 4)
    s2 = rp.sample_remote(jax.random.key(3), c, 4)
    np.testing.assert_array_equal(s.index, s2.index)
    assert s.mask.all() and mask[np.asarray(s.index)].all()
    assert len(set(np.asarray(s.index).tolist())) == 4
    np.testing.assert_array_equal(s.label, s.index)  # fields gathered at index
    np.testing.assert_allclose(s.ground[:, 1], -np.asarray(s.index, np.float32))
    # fewer candidates than n: all of them, then padding
    few = rp.sample_remote(jax.random.key(1), _cands([0, 0, 1, 0, 0, 0, 1, 0, 0, 0]), 4)
    np.testing.assert_array_equal(few.mask, [1, 1, 0, 0])
    assert set(np.asarray(few.index)[:2].tolist()) == {2, 6}
    none = rp.sample_remote(jax.random.key(1), _cands(np.zeros(10, bool)), 3)
    assert not np.asarray(none.mask).any()
    with pytest.raises(ValueError, match="n must be"):
        rp.sample_remote(jax.random.key(0), c, 11)


def test_sample_remote_uniform():
    mask = np.array([0, 1, 1, 0, 1, 0, 1, 1, 0, 1], bool)  # 6 candidates, 15 pairs
    c = _cands(mask)
    keys = jax.random.split(jax.random.key(7), 3000)
    idx = np.asarray(jax.jit(jax.vmap(lambda k: rp.sample_remote(k, c, 2).index))(keys))
    assert mask[idx].all() and (idx[:, 0] != idx[:, 1]).all()
    pairs = np.sort(idx, 1)
    _, counts = np.unique(pairs[:, 0] * 10 + pairs[:, 1], return_counts=True)
    assert len(counts) == 15
    expected = len(keys) / 15
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 45, chi2  # 14 dof: mean 14, p(chi2 > 45) ~ 4e-5


# ------------------------------------------------------------------ jit / vmap
def test_jit_vmap_over_walks():
    act = jnp.stack([jnp.asarray(ACT_A), jnp.asarray(ACT_B)])
    col = jnp.stack([jnp.asarray(COL_A, bool), jnp.asarray(COL_B, bool)])
    est, _, _, _ = _remote_walk()
    est = jnp.stack([jnp.asarray(np.concatenate([est, est[-3:]])),
                     jnp.asarray(np.concatenate([est[-3:], est]))])

    @jax.jit
    def pipeline(key, act, col, est):
        def one(key, a, c, e):
            ego = rp.egocentric_samples(a, c, 3)
            label, known = rp.steps_to_collision(a, c, 3)
            valid = rp.sample_mask(a, known)
            cands = jax.vmap(lambda i: rp.remote_candidates(e, label, valid, c, i, CAM0))(
                jnp.arange(12))
            keys = jax.random.split(key, 12)
            samples = jax.vmap(lambda k, cc: rp.sample_remote(k, cc, 3))(keys, cands)
            return ego, cands, samples

        return jax.vmap(one)(jax.random.split(key, 2), act, col, est)

    ego, cands, samples = pipeline(jax.random.key(0), act, col, est)
    assert ego.label.shape == (2, 12) and cands.pixel.shape == (2, 12, 12, 2)
    assert samples.index.shape == (2, 12, 3) and samples.mask.shape == (2, 12, 3)
    np.testing.assert_array_equal(ego.label[1], [0, 3, 3, 3, 2, 1, 1, 0, 0, 0, U, U])
    direct = rp.remote_candidates(est[0], ego.label[0], ego.valid[0], col[0], 2, CAM0)
    np.testing.assert_array_equal(cands.mask[0, 2], direct.mask)
    np.testing.assert_allclose(cands.pixel[0, 2], direct.pixel, atol=1e-5)
    # drawn samples are masked candidates of their own camera step
    m = np.asarray(cands.mask)
    for w in range(2):
        for i in range(12):
            sel = np.asarray(samples.index[w, i])[np.asarray(samples.mask[w, i])]
            assert m[w, i][sel].all()
            assert np.asarray(samples.mask[w, i]).sum() == min(3, m[w, i].sum())
