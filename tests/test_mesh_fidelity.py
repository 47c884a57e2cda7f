"""Imported homes against their ORIGINAL meshes (`home_meshes`, walls at sub-cell offsets
and angles among them), with references that do not use crjax's geometry: embree ray
casting of the mesh for depth (camera 1.5 m above the true floor), and trimesh's planar
sections of the mesh through the agent's body band for how close 10^5 noisy steps in
each home come to it."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import cKDTree

from crjax.bench.render import bench_poses
from crjax.config import CameraConfig
from crjax.render import make_renderer, ray_directions
from crjax.scene.mesh import UP_ROTATIONS, import_mesh
from home_meshes import corpus

CELL = 0.05
GRID = (200, 200)  # one grid for all, so the walks run as one rollout
CAM = CameraConfig(width=48, height=48)
BODY = 1.5  # the import's body height
HOMES = corpus()


def _z_up(home):
    """The original mesh in the z-up frame the scene's x, y are in."""
    m = home.mesh.copy()
    rot = np.eye(4)
    rot[:3, :3] = UP_ROTATIONS[home.up_axis]
    return m.apply_transform(rot)


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """The corpus imported once per session (every xdist worker loads the scene files the
    first one wrote; `load_scene` rebuilds them exactly, tests/test_dataset.py)."""
    from crjax.scene.files import load_scene, save_scene
    from helpers import once, shared_root

    def make(d):
        d.mkdir()
        for name, h in HOMES.items():
            save_scene(import_mesh(h.mesh, cell=CELL, up_axis=h.up_axis, level=h.level,
                                   grid=GRID)[0], d / f"{name}.npz")

    d = once(shared_root(tmp_path_factory, "mesh_fidelity"), "corpus", make)
    return {name: load_scene(d / f"{name}.npz") for name in HOMES}


def _embree_depth(mesh, poses, z):
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    n = len(poses)
    dirs = np.stack([ray_directions(CAM, float(p[2])) for p in poses])
    org = np.broadcast_to(np.concatenate([poses[:, :2], np.full((n, 1), z)], 1)[:, None, None],
                          dirs.shape).reshape(-1, 3)
    d = dirs.reshape(-1, 3)
    loc, ray, _ = RayMeshIntersector(mesh).intersects_location(
        np.ascontiguousarray(org), d / np.linalg.norm(d, axis=1, keepdims=True),
        multiple_hits=False)
    t = np.full(len(d), np.inf)
    t[ray] = np.einsum("ij,ij->i", loc - org[ray], d[ray]) / np.einsum("ij,ij->i", d[ray], d[ray])
    pts = np.full((len(d), 3), np.nan)  # hit points, NaN where a ray hit nothing
    pts[ray] = loc
    return t.reshape(dirs.shape[:3]), pts.reshape(dirs.shape[:3] + (3,))


def _overhang(mesh, points, floor, band_top):
    """Hit points above the body band with nothing below them down to the floor's band
    (a mezzanine's underside, a lintel): a heightfield neither draws nor blocks them."""
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    high = np.flatnonzero(points[:, 2] > floor + band_top)
    o = points[high] - np.array([0.0, 0.0, 1e-3])
    loc, ray, _ = RayMeshIntersector(mesh).intersects_location(
        o, np.tile([0.0, 0.0, -1.0], (len(o), 1)), multiple_hits=False)
    below = np.full(len(o), -np.inf)
    below[ray] = loc[:, 2]
    out = np.zeros(len(points), bool)
    out[high] = below <= floor + 0.05
    return out


def depth_errors(home, scene, poses: int = 24) -> np.ndarray:
    """crjax's depth minus embree's (m) at the pixels the heightfield stands for."""
    poses = bench_poses(scene, poses, rng=np.random.default_rng(3), jitter=0.7)
    ours = np.asarray(jax.jit(jax.vmap(make_renderer(CAM), in_axes=(None, 0)))(
        scene, jnp.asarray(poses)).depth)
    mesh = _z_up(home)
    ref, pts = _embree_depth(mesh, poses, home.floor + CAM.height_m)
    # misses (no ceiling in most homes) say nothing, and neither do what lies below the
    # floor (the upper storey's stairwell: a heightfield holds no way down, so the
    # importer walls a hole off as VOID) and overhangs above the body band (a
    # heightfield cannot hold them; they are not obstacles)
    over = _overhang(mesh, np.nan_to_num(pts.reshape(-1, 3), nan=-1e9), home.floor,
                     BODY).reshape(ref.shape)
    hit = (ref <= CAM.max_depth) & (pts[..., 2] >= home.floor - 0.01) & ~over
    assert hit.mean() > 0.4  # below the horizon at least (above it walls end, or overhang)
    return (ours - ref)[hit]


@pytest.mark.parametrize("name", sorted(HOMES))
def test_depth_matches_embree_of_the_original_mesh(imported, name):
    err = depth_errors(HOMES[name], imported[name])
    assert np.median(np.abs(err)) <= 0.02, np.median(np.abs(err))
    assert abs(np.median(err)) <= 0.015, np.median(err)
    assert np.mean(np.abs(err) < 0.05) >= 0.90, np.mean(np.abs(err) < 0.05)


def _band_points(home, fc, top, step=0.005):
    """Points every `step` m along the segments where trimesh cuts the original mesh with
    planes every 2 cm through the body band (fc, top] above the true floor: (P, 2) xy."""
    from trimesh.intersections import mesh_plane

    mesh = _z_up(home)
    segs = np.concatenate([mesh_plane(mesh, (0, 0, 1), (0, 0, z))[:, :, :2]
                           for z in home.floor + np.arange(fc + 0.01, top + 1e-9, 0.02)])
    k = np.maximum(np.ceil(np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1) / step), 1)
    k = k.astype(np.int64) + 1  # points per segment, both ends included
    seg = np.repeat(np.arange(len(segs)), k)
    u = (np.arange(seg.size) - np.repeat(np.cumsum(k) - k, k)) / (k[seg] - 1)
    pts = segs[seg, 0] + u[:, None] * (segs[seg, 1] - segs[seg, 0])
    # vertical faces give the same points at every height: keep one per 1 mm (one int64
    # key per point, as np.unique over rows sorts ~20x slower)
    mm = np.round(pts / 1e-3).astype(np.int64)
    mm -= mm.min(axis=0)
    _, first = np.unique(mm[:, 0] * (mm[:, 1].max() + 1) + mm[:, 1], return_index=True)
    return pts[first]


_CHILD = """
import sys
import jax
import numpy as np
from crjax import walk
from crjax.datasets.dataset import load_scene
from crjax.scene import stack_scenes
d, names = sys.argv[1], sys.argv[2:]
scenes = stack_scenes([load_scene(f"{d}/{n}.npz") for n in names])
traj = walk.rollout(jax.random.key(7), scenes, walk.WalkConfig(steps=1000, walks_per_scene=100))
np.save(f"{d}/poses.npy", np.asarray(traj.pose))
"""


def _walk_poses(tmp_path, scenes: dict) -> np.ndarray:
    """(scenes, 100 walks, 1000 steps, 3) noisy walks in the scenes, saved and loaded as
    scene files (so their collision fields go through the file), run in a child process
    with XLA's default optimisation (the suite's level 0 runs this loop ~40x slower)."""
    import os
    import subprocess
    import sys

    from conftest import _FAST_COMPILE
    from crjax.datasets.dataset import save_scene

    for name, scene in scenes.items():
        save_scene(scene, tmp_path / f"{name}.npz")
    env = dict(os.environ)
    flags = " ".join(env.pop("XLA_FLAGS", "").replace(_FAST_COMPILE, "").split())
    if flags:
        env["XLA_FLAGS"] = flags
    subprocess.run([sys.executable, "-c", _CHILD, str(tmp_path), *scenes], env=env, check=True,
                   timeout=600)
    return np.load(tmp_path / "poses.npy")


def clearances(names, scenes: dict, tmp_path, near: float = 0.25) -> dict:
    """{name: (10^5,) distance (m) of each walk pose to the original geometry's band},
    exact up to `near` m (inf beyond: the tests need the least clearance, about the
    agent radius, and a k-d tree search bounded at 0.25 m runs ~20x faster)."""
    pose = _walk_poses(tmp_path, {n: scenes[n] for n in names})
    out = {}
    for i, name in enumerate(names):
        scene = scenes[name]
        tree = cKDTree(_band_points(HOMES[name], float(scene.floor_clearance), BODY))  # corpus
        out[name] = tree.query(pose[i].reshape(-1, 3)[:, :2], distance_upper_bound=near)[0]
    return out


def test_noisy_walks_keep_the_agent_radius_from_the_original_geometry(imported, tmp_path):
    for name, d in clearances(sorted(HOMES), imported, tmp_path).items():
        r = float(imported[name].agent_radius)
        assert d.size == 100_000
        # the sampled sections stand for the surface to within half a 5 mm step (and the
        # 1 mm rounding)
        assert d.min() >= r - 0.003, (name, d.min())


def _table(homes: dict, sub: int, grid, clearance: bool) -> None:
    """Print the per-mesh figures (the table of docs/simulator.md)."""
    import tempfile
    from pathlib import Path

    scenes, info = {}, {}
    for name, h in homes.items():
        scenes[name], info[name] = import_mesh(h.mesh, cell=CELL, up_axis=h.up_axis,
                                               level=h.level, grid=grid, subcells=sub)
    with tempfile.TemporaryDirectory() as tmp:
        clear = clearances(sorted(homes), scenes, Path(tmp)) if clearance and sub > 1 else {}
    print(f"subcells {sub}: | mesh | floor error (mm) | flipped | depth median abs error (cm) "
          "| median signed (cm) | within 5 cm | least clearance - radius (cm) |")
    for name in sorted(homes):
        e = depth_errors(homes[name], scenes[name])
        c = clear.get(name)
        print(f"| {name} | {1e3 * (info[name]['floor_z'] - homes[name].floor):+.2f} | "
              f"{info[name]['flipped']} | {100 * np.median(np.abs(e)):.2f} | "
              f"{100 * np.median(e):+.2f} | {np.mean(np.abs(e) < 0.05):.3f} | "
              f"{'-' if c is None else f'{100 * (c.min() - 0.18):+.2f}'} |", flush=True)


def _box_homes(n: int) -> dict:
    """The first n homes of experiments/box_homes.py (seed 0), as `Home`s."""
    import sys
    from pathlib import Path

    from home_meshes import Home

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from box_homes import home

    return {f"home_{i:03d}": Home(*home(0, i)) for i in range(n)}


if __name__ == "__main__":
    # python tests/test_mesh_fidelity.py [SUBCELLS] [--box-homes N]: the per-mesh figures
    # of the corpus, or of the first N homes of experiments/box_homes.py (no clearances)
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("subcells", type=int, nargs="?", default=2)
    ap.add_argument("--box-homes", type=int, default=0)
    args = ap.parse_args()
    if args.box_homes:
        _table(_box_homes(args.box_homes), args.subcells, None, clearance=False)
    else:
        _table(HOMES, args.subcells, GRID, clearance=True)
