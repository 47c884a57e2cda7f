"""The NumPy reference of `crjax.bench.walk` does the same walk as crjax."""
import jax
import numpy as np

from crjax.sim import walk
from crjax.bench.walk import bench_walk, numpy_walks
from crjax.config import AgentConfig, WalkConfig
from crjax.scene import make_scene
from helpers import room_scene_arrays


def test_numpy_reference_matches_crjax_without_noise():
    scene = make_scene(room_scene_arrays(), cell=0.05)
    n, steps = 48, 80
    cfg = WalkConfig(steps=steps, walks_per_scene=n, agent=AgentConfig(noise="none"))
    key = jax.random.key(5)
    tr = walk.rollout(key, scene, cfg)
    u = np.asarray(walk.policy_uniforms(key, steps, [0], np.arange(n)))[0, :, :, 0]
    ref = numpy_walks(scene, cfg, np.asarray(tr.pose[:, 0]), uniforms=u)
    assert np.asarray(tr.collided).any(), "the walks should bump into things"
    np.testing.assert_array_equal(np.asarray(tr.action), ref["action"])
    np.testing.assert_array_equal(np.asarray(tr.collided), ref["collided"])
    for name in ("pose", "est_pose"):
        a, b = np.asarray(getattr(tr, name), np.float64), ref[name]
        np.testing.assert_allclose(a[..., :2], b[..., :2], atol=1e-4)
        dyaw = (a[..., 2] - b[..., 2] + np.pi) % (2 * np.pi) - np.pi
        assert np.abs(dyaw).max() < 1e-4
    np.testing.assert_allclose(np.asarray(tr.final_pose)[:, :2], ref["final_pose"][:, :2], atol=1e-4)


def test_numpy_reference_ans_noise_runs_and_never_overlaps():
    from helpers import exact_clearance

    h = room_scene_arrays()
    scene = make_scene(h, cell=0.05)
    cfg = WalkConfig(steps=100, walks_per_scene=64)
    tr = walk.rollout(jax.random.key(1), scene, cfg)
    ref = numpy_walks(scene, cfg, np.asarray(tr.pose[:, 0]), rng=np.random.default_rng(1))
    clear = exact_clearance(h, 0.05, (0, 0), ref["pose"].reshape(-1, 3)[:, :2], window=5)
    assert clear.min() >= 0.18 - 1e-6
    # similar bump rates (same policy, noise model and collision rule)
    assert abs(ref["collided"].mean() - np.asarray(tr.collided).mean()) < 0.05


def test_bench_walk_rows():
    scene = make_scene(room_scene_arrays(), cell=0.05)
    rows = bench_walk(walks=(1, 8), steps=20, repeats=1, numpy_repeats=1, scene=scene)
    assert [r["walks"] for r in rows] == [1, 8]
    for r in rows:
        assert set(r) >= {"walks", "steps", "devices", "crjax_steps_per_s", "numpy_steps_per_s", "ratio"}
        assert r["crjax_steps_per_s"] > 0 and r["numpy_steps_per_s"] > 0
        assert abs(r["ratio"] - r["crjax_steps_per_s"] / r["numpy_steps_per_s"]) < 1e-9


# ------------------------------------------------ building blocks of the fast rollout
def test_fast_path_building_blocks():
    import jax.numpy as jnp
    from jax.extend.random import threefry_2x32

    from crjax.sim import dynamics, noise

    # our fused Threefry-2x32 is the real one
    k = jnp.array([7, 99], jnp.uint32)
    c = jnp.arange(64, dtype=jnp.uint32)
    assert np.array_equal(np.asarray(threefry_2x32(k, c)),
                          np.concatenate([np.asarray(x) for x in noise.threefry2x32(k[0], k[1], c[:32], c[32:])]))
    # materialize is the identity (NaN, -0, ints, bools, vectors), also under vmap
    x = jnp.array([np.nan, -0.0, 1.5, -np.inf], jnp.float32)
    tree = (x, jnp.array([3, -7, 0, 2 ** 31 - 1], jnp.int32), jnp.array([True, False, True, False]),
            jnp.arange(12.0).reshape(4, 3))
    for out in (dynamics.materialize(tree), jax.jit(jax.vmap(dynamics.materialize))(tree)):
        for a, b in zip(tree, out):
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    # vectorised sincos / wrap
    a = np.random.default_rng(0).uniform(-100, 100, 10000).astype(np.float32)
    s, co = jax.jit(dynamics.sincos)(a)
    assert np.abs(np.asarray(s) - np.sin(a.astype(np.float64))).max() < 3e-7
    assert np.abs(np.asarray(co) - np.cos(a.astype(np.float64))).max() < 3e-7
    w = np.asarray(jax.jit(dynamics.wrap_angle)(a))
    assert w.min() >= -np.pi - 1e-6 and w.max() < np.pi + 1e-6
    assert np.abs(np.sin(w) - np.sin(a)).max() < 1e-4
