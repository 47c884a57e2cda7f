"""The NumPy reference of `crjax.bench_walk` does the same walk as crjax."""
import jax
import numpy as np

from crjax import walk
from crjax.bench_walk import bench_walk, numpy_walks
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
