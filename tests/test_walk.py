import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.config import AgentConfig, ConfigError, WalkConfig
from crjax.scene import SceneError, make_scene, stack_scenes
from crjax.sim import walk
from helpers import exact_clearance, room_scene_arrays


@pytest.fixture(scope="module")
def scenes():
    h = room_scene_arrays()
    h2 = h.copy()
    h2[30:34, 20:60] = 2.6
    return stack_scenes([make_scene(h), make_scene(h2)])


CFG = WalkConfig(steps=64, walks_per_scene=8)


def test_determinism_and_batch_invariance(scenes):
    a = walk.rollout(jax.random.key(3), scenes, CFG, scene_ids=jnp.array([11, 12]))
    b = walk.rollout(jax.random.key(3), scenes, CFG, scene_ids=jnp.array([11, 12]))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
    # walk 5 of scene 12 alone, in a batch of one scene and one walk
    one = walk.rollout(jax.random.key(3), jax.tree.map(lambda x: x[1:2], scenes),
                       WalkConfig(steps=64, walks_per_scene=1), scene_ids=jnp.array([12]),
                       walk_ids=jnp.array([5]))
    for x, y in zip(jax.tree.leaves(one), jax.tree.leaves(a), strict=True):
        assert np.array_equal(np.asarray(x)[0, 0], np.asarray(y)[1, 5])
    # and in a big batch of 512 walks
    big = walk.rollout(jax.random.key(3), scenes, WalkConfig(steps=64, walks_per_scene=512),
                       scene_ids=jnp.array([11, 12]))
    assert np.array_equal(np.asarray(big.pose)[1, 5], np.asarray(a.pose)[1, 5])
    # a different key gives different walks
    c = walk.rollout(jax.random.key(4), scenes, CFG, scene_ids=jnp.array([11, 12]))
    assert not np.array_equal(np.asarray(c.pose), np.asarray(a.pose))


def test_a_scan_of_the_public_step_is_rollouts_walk_bit_for_bit(scenes):
    """The random-number contract: walk w of scene s is `start` on its walk key, then
    `step` after `step` (a `lax.scan`), exactly as `rollout` runs it."""
    from crjax.sim.dynamics import grid_of, step_spec, walk_params

    key, sid, w = jax.random.key(3), 12, 5
    traj = walk.rollout(key, scenes, CFG, scene_ids=jnp.array([11, sid]))
    scene = jax.tree.map(lambda x: x[1], scenes)
    params, spec = walk_params(CFG), step_spec(CFG)
    grid = grid_of(scene, params.radius)
    k = walk.walk_keys(key, jnp.array([sid]), jnp.array([w]))[0, 0]

    @jax.jit
    def scanned(k):
        seed, state = walk.start(k, scene, params, grid)

        def body(st, _):
            new, action, coll = walk.step(seed, grid, st, params, spec)
            return new, (st.pose, st.est_pose, action, coll)

        last, rec = jax.lax.scan(body, state, None, length=CFG.steps)
        return rec, last

    (pose, est, action, coll), last = scanned(k)
    for name, got, want in (("pose", pose, traj.pose), ("est_pose", est, traj.est_pose),
                            ("action", action, traj.action), ("collided", coll, traj.collided)):
        assert np.asarray(got).tobytes() == np.asarray(want)[1, w].tobytes(), name
    assert np.asarray(last.pose).tobytes() == np.asarray(traj.final_pose)[1, w].tobytes()
    assert np.asarray(coll).any() and len(set(np.asarray(action).tolist())) >= 3


def test_start_poses_free_and_reachable(scenes):
    tr = walk.rollout(jax.random.key(0), scenes, WalkConfig(steps=1, walks_per_scene=2000))
    h = np.asarray(scenes.height[0])
    p0 = np.asarray(tr.pose[0, :, 0])
    assert exact_clearance(h, 0.05, (0, 0), p0[:, :2]).min() >= 0.18
    reach = np.asarray(scenes.reachable[0])
    ij = np.floor(p0[:, :2] / 0.05).astype(int)
    assert reach[ij[:, 1], ij[:, 0]].all()
    # starts cover the free space (not a few fixed cells) and yaw is uniform
    assert len({tuple(x) for x in ij}) > 500
    assert abs(np.mean(np.cos(p0[:, 2]))) < 0.1 and abs(np.mean(np.sin(p0[:, 2]))) < 0.1


def test_policy_statistics(scenes):
    tr = walk.rollout(jax.random.key(1), scenes, WalkConfig(steps=400, walks_per_scene=64))
    a = np.asarray(tr.action)
    c = np.asarray(tr.collided)
    after = np.zeros_like(c)
    after[..., 1:] = c[..., :-1]
    assert np.all(a[after] == 3), "turn around right after a collision"
    free = a[~after]
    frac = np.bincount(free, minlength=4)[:3] / free.size
    np.testing.assert_allclose(frac, [0.6, 0.2, 0.2], atol=0.01)
    assert np.all(a[~after] != 3)
    laser = walk.rollout(jax.random.key(1), scenes,
                         WalkConfig(steps=100, walks_per_scene=4, policy="laser"))
    la = np.asarray(laser.action)
    lafter = np.zeros_like(la, bool)
    lafter[..., 1:] = np.asarray(laser.collided)[..., :-1]
    assert np.all(la[~lafter] == 0)


def test_egomotion_estimates(scenes):
    exact = walk.rollout(jax.random.key(2), scenes, WalkConfig(steps=50, walks_per_scene=4,
                                                              agent=AgentConfig(noise="none")))
    # without noise, dead reckoning is exact up to the first bump (a bumped move is
    # assumed not to have moved, while the body moved up to the contact)
    coll = np.asarray(exact.collided)
    first = np.where(coll.any(-1), np.argmax(coll, -1), coll.shape[-1] - 1)
    t = np.arange(coll.shape[-1])
    before = t <= first[..., None]
    err = np.abs(np.asarray(exact.est_pose) - np.asarray(exact.pose)).max(-1)
    assert err[before].max() < 1e-4 and coll.any()
    noisy = walk.rollout(jax.random.key(2), scenes, WalkConfig(steps=200, walks_per_scene=4))
    drift = np.abs(np.asarray(noisy.est_pose)[..., :2] - np.asarray(noisy.pose)[..., :2]).max()
    assert drift > 1e-3  # actuation noise makes dead reckoning drift
    odo = walk.rollout(jax.random.key(2), scenes, WalkConfig(steps=200, walks_per_scene=4,
                                                            agent=AgentConfig(odometry="ans")))
    assert not np.allclose(np.asarray(odo.est_pose), np.asarray(noisy.est_pose))


def test_the_plain_form_is_another_program_with_the_same_walks(scenes):
    """`form='plain'` (no fusion barriers, gathers for table rows) and the CPU form are
    different programs giving the same walks: the same actions and bumps, poses to float
    rounding. (Bit for bit at XLA's default optimisation, which `crjax.bench.walk`
    checks where it times both; the tests compile at level 0, where a fused
    transcendental can round differently.) The rows the two forms pick from every noise
    model's tables are compared in tests/test_noise.py."""
    key, ids = jax.random.key(3), jnp.array([11, 12])
    a, b = (walk.rollout(key, scenes, CFG, scene_ids=ids, form=f) for f in ("cpu", "plain"))
    for name in ("action", "collided"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("pose", "est_pose", "final_pose", "final_est_pose"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=2e-6,
                                   err_msg=name)
    assert np.asarray(a.collided).any()

    def ops(form):
        text = jax.jit(lambda k: walk.rollout(k, scenes, CFG, scene_ids=ids, form=form)).lower(
            key).as_text()
        return text.count("stablehlo.reduce"), text.count("stablehlo.gather")

    (reduce_cpu, gather_cpu), (reduce_plain, gather_plain) = ops("cpu"), ops("plain")
    assert reduce_plain < reduce_cpu and gather_plain > gather_cpu
    with pytest.raises(ValueError, match="unknown walk form 'gpu'"):
        walk.rollout(key, scenes, CFG, form="gpu")


def test_bad_input(scenes):
    with pytest.raises(ConfigError, match="sum to 1"):
        WalkConfig(probs=(0.5, 0.2, 0.2))
    with pytest.raises(ConfigError, match="walk.policy"):
        WalkConfig(policy="spin")
    with pytest.raises(ValueError, match="start_poses"):
        walk.rollout(jax.random.key(0), scenes, CFG, start_poses=jnp.zeros((2, 3, 3)))
    blocked = make_scene(np.zeros((6, 6)), require_start=False)
    with pytest.raises(SceneError, match="no free start"):
        walk.rollout(jax.random.key(0), blocked, CFG)


# ---------------------------------------------------------------- exact hitting times
GRID = [
    "##########",
    "#....#...#",
    "#....#...#",
    "#........#",
    "#....#####",
    "#....#...#",
    "#........#",
    "##########",
]


def _grid_world():
    occ = np.array([[c == "#" for c in row] for row in GRID])[::-1]  # row 0 = y lowest
    return occ


def exact_hitting(occ, probs, tmax):
    """P(t forward moves before the first collision | start cell, heading) of the noiseless
    grid walk, by the absorbing Markov chain: returns (H, W, 4, tmax + 1)."""
    pf, pl, pr = probs
    h, w = occ.shape
    dirs = [(1, 0), (0, 1), (-1, 0), (0, -1)]  # heading k = k * 90 deg (dx, dy)
    free = [(y, x) for y in range(h) for x in range(w) if not occ[y, x]]
    states = [(y, x, k) for (y, x) in free for k in range(4)]
    idx = {s: i for i, s in enumerate(states)}
    n = len(states)
    turn = np.zeros((n, n))
    for (y, x, k), i in idx.items():
        turn[i, idx[(y, x, (k + 1) % 4)]] += pl
        turn[i, idx[(y, x, (k - 1) % 4)]] += pr
    a = np.eye(n) - turn
    f = np.zeros((tmax + 1, n))
    blocked = np.array([occ[y + dirs[k][1], x + dirs[k][0]] for (y, x, k) in states])
    nxt = np.array([idx.get((y + dirs[k][1], x + dirs[k][0], k), -1) for (y, x, k) in states])
    for t in range(tmax + 1):
        rhs = np.where(blocked, pf * (t == 0), 0.0)
        if t > 0:
            rhs = rhs + np.where(blocked, 0.0, pf * f[t - 1][np.maximum(nxt, 0)])
        f[t] = np.linalg.solve(a, rhs)
    return {s: f[:, i] for s, i in idx.items()}


def test_hitting_times_match_absorbing_markov_chain():
    occ = _grid_world()
    cell = 0.25  # one grid-world cell = 5 x 5 scene cells of 5 cm
    fine = np.kron(np.where(occ, 2.6, 0.0), np.ones((5, 5)))
    scene = make_scene(fine, cell=0.05, agent_radius=0.1)
    cfg = WalkConfig(steps=120, walks_per_scene=20000,
                     agent=AgentConfig(noise="none", radius=0.1, forward_m=cell, turn_deg=90.0))
    exact = exact_hitting(occ, cfg.probs, 60)
    starts = [(1, 1, 0), (3, 4, 0), (6, 7, 2), (5, 2, 1)]  # (row y, col x, heading)
    poses = jnp.array([[[(x + 0.5) * cell, (y + 0.5) * cell, k * np.pi / 2]] * cfg.walks_per_scene
                       for (y, x, k) in starts], jnp.float32)
    tr = walk.rollout(jax.random.key(0), stack_scenes([scene] * len(starts)), cfg,
                      start_poses=poses)
    act = np.asarray(tr.action)
    coll = np.asarray(tr.collided)
    for i, s in enumerate(starts):
        first = np.argmax(coll[i], axis=1)
        assert coll[i].any(axis=1).mean() > 0.999  # censoring is negligible
        fwd_before = np.array([(act[i, w, :first[w]] == 0).sum() for w in range(act.shape[1])])
        emp = np.bincount(fwd_before, minlength=61)[:61] / len(fwd_before)
        tv = 0.5 * np.abs(emp - exact[s]).sum() + 0.5 * max(0.0, 1 - exact[s].sum())
        print("hitting-time TV at", s, "= %.4f" % tv)
        assert tv < 0.02, (s, tv)
        assert abs(exact[s].sum() - 1) < 1e-3


def test_sharded_over_two_host_devices_gives_the_same_walks(scenes, tmp_path):
    """The batch axis is sharded over all local devices; results do not depend on it."""
    import os
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        # the parent's compiler flags plus two host devices: bitwise equality is only
        # meaningful under the same compiler settings
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                   + " --xla_force_host_platform_device_count=2")
        import jax, numpy as np
        from crjax import walk
        from crjax.config import WalkConfig
        from crjax.scene import make_scene, stack_scenes
        from helpers import room_scene_arrays
        assert len(jax.devices()) == 2
        h = room_scene_arrays(); h2 = h.copy(); h2[30:34, 20:60] = 2.6
        sc = stack_scenes([make_scene(h), make_scene(h2)])
        tr = walk.rollout(jax.random.key(3), sc, WalkConfig(steps=64, walks_per_scene=128))
        assert len(tr.pose.sharding.device_set) == 2
        np.save({str(tmp_path / "pose.npy")!r}, np.asarray(tr.pose))
    """)
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    subprocess.run([sys.executable, "-c", script], check=True, env=env, timeout=300)
    here = walk.rollout(jax.random.key(3), scenes, WalkConfig(steps=64, walks_per_scene=128))
    assert np.array_equal(np.load(tmp_path / "pose.npy"), np.asarray(here.pose))


def test_first_rollout_of_a_config_inside_a_jit_holds_no_tracer():
    """A config's walk parameters made first inside a user's jit (its constants would be
    tracers of that trace) still serve the next rollout, outside it, unchanged."""
    scene = make_scene(room_scene_arrays())
    cfg = WalkConfig(steps=5, walks_per_scene=3, agent=AgentConfig(radius=0.171))  # no other test's
    inside = jax.jit(lambda k: walk.rollout(k, scene, cfg).pose)(jax.random.key(0))
    after = walk.rollout(jax.random.key(0), scene, cfg).pose  # raised UnexpectedTracerError
    np.testing.assert_allclose(np.asarray(after), np.asarray(inside), atol=1e-5)
