"""Throughput of the JAX renderer against trimesh + embree ray casting of the same mesh.

`python -m crjax.bench.render` prints a table; `bench_render()` returns its rows. Both
sides render the same poses of one scene at the same resolution:

- crjax: `jax.jit(jax.vmap(make_renderer(camera)))` over a batch of poses, full RGB-D
  output (rgb, depth, floor, floor_xy), median wall time of several repeats after a
  warm-up, `block_until_ready`. `crjax_fps` shards the batch over all JAX devices
  (`python -m crjax.bench.render` starts one XLA host device per CPU core, the usual way to
  use several cores with JAX on CPU); `crjax_1dev_fps` is the same on one device.
- embree (`embree_fps`): trimesh's embree-backed `RayMeshIntersector.intersects_location`
  on `to_mesh(scene)`, depth only, every ray of every pose in one call, z-depth computed
  from the hit locations.
- embree raw (`embree_raw_fps`): the same rays through embreex's scene directly
  (`EmbreeScene.run(..., output=1)`, hit distance only), the cheapest path trimesh's
  embree backend has, as a stricter baseline.

Both embree paths run on one thread (embreex casts rays one by one in a single thread);
XLA runs its fusions on its own thread pool (all cores).

With `steady_malloc` (default) glibc is told to keep freed memory instead of returning
every large buffer to the OS (`mallopt` of the mmap and trim thresholds), so neither side
pays page faults for fresh multi-megabyte output buffers on every call; both sides
allocate large arrays per call, so this applies to both.
"""
from __future__ import annotations

import argparse

import numpy as np

from crjax.bench.util import bench_scene, median_time, steady_malloc, table, write_rows

_CACHE_DIR = ".cache/jax"


def _setup_jax():
    import jax

    jax.config.update("jax_compilation_cache_dir", _CACHE_DIR)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    return jax


def bench_poses(scene, n: int, seed: int = 0, *, rng: np.random.Generator | None = None,
                jitter: float = 0.6) -> np.ndarray:
    """(n, 3) float32 camera poses: uniform in reachable cells (positions within the
    middle `jitter` fraction of the cell), uniform yaw. `rng` overrides `seed`."""
    rng = np.random.default_rng(seed) if rng is None else rng
    iy, ix = np.nonzero(np.asarray(scene.reachable))
    sel = rng.integers(0, len(iy), n)
    c = float(scene.cell)
    o = np.asarray(scene.origin, np.float64)
    lo = 0.5 - jitter / 2
    x = o[0] + (ix[sel] + lo + jitter * rng.random(n)) * c
    y = o[1] + (iy[sel] + lo + jitter * rng.random(n)) * c
    return np.stack([x, y, rng.uniform(-np.pi, np.pi, n)], 1).astype(np.float32)


def _rays(camera, poses):
    from crjax.render import ray_directions

    dirs = np.stack([ray_directions(camera, float(p[2])) for p in poses]).reshape(-1, 3)
    hw = camera.width * camera.height
    org = np.repeat(np.concatenate([poses[:, :2], np.full((len(poses), 1), camera.height_m)], 1),
                    hw, axis=0)
    return org, dirs


def _embree_raw_scene(mesh):
    """embreex's own scene of the mesh (the cheapest path of trimesh's embree backend)."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    raw_scene = rtcore_scene.EmbreeScene()
    TriangleMesh(raw_scene, np.ascontiguousarray(mesh.vertices[mesh.faces], np.float32))
    return raw_scene


def _embree_casters(scene, raw: bool):
    """(trimesh's embree intersector of the scene's mesh, embreex's raw scene of it or
    None unless `raw`)."""
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    from crjax.scene.export import to_mesh

    mesh = to_mesh(scene)
    return RayMeshIntersector(mesh), _embree_raw_scene(mesh) if raw else None


def _time_crjax(jax, batched, scene, jposes, ndev: int, repeats: int) -> tuple[float, float]:
    """(seconds on one device, seconds sharded over `ndev` devices) of one batch, each
    the median of `repeats` after compiling and a warm-up."""
    fn1 = jax.jit(batched)
    jax.block_until_ready(fn1(scene, jposes))  # compile + warm-up
    jax.block_until_ready(fn1(scene, jposes))
    t_1dev = median_time(lambda: jax.block_until_ready(fn1(scene, jposes)), repeats)
    if ndev <= 1:
        return t_1dev, t_1dev
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as PS

    mesh = Mesh(np.array(jax.devices()[:ndev]), ("b",))
    fnd = jax.jit(jax.shard_map(batched, mesh=mesh, in_specs=(PS(), PS("b")),
                                out_specs=PS("b")))
    sp = jax.device_put(jposes, NamedSharding(mesh, PS("b")))
    jax.block_until_ready(fnd(scene, sp))
    jax.block_until_ready(fnd(scene, sp))
    return t_1dev, median_time(lambda: jax.block_until_ready(fnd(scene, sp)), repeats)


def _time_embree(intersector, raw_scene, cam, poses, repeats: int) -> tuple[float, float | None]:
    """(seconds of trimesh's embree depth casting, seconds of embreex's raw casting or
    None without `raw_scene`) of every ray of every pose, medians of `repeats`."""
    org, d = _rays(cam, poses)
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    unit = d / norm

    def cast():
        loc, ray, _ = intersector.intersects_location(org, unit, multiple_hits=False)
        depth = np.full(len(d), cam.max_depth)
        depth[ray] = np.minimum(np.einsum("ij,ij->i", loc - org[ray], unit[ray]) / norm[ray, 0],
                                cam.max_depth)
        return depth

    cast()
    t_embree = median_time(cast, repeats)
    if raw_scene is None:
        return t_embree, None
    o32, u32 = org.astype(np.float32), unit.astype(np.float32)

    def cast_raw():
        r = raw_scene.run(o32, u32, output=1)
        return np.minimum(np.where(r["geomID"] >= 0, r["tfar"] / norm[:, 0], cam.max_depth),
                          cam.max_depth)

    cast_raw()
    return t_embree, median_time(cast_raw, repeats)


def bench_render(resolutions=((32, 32), (64, 64), (128, 128), (160, 120), (256, 256)),
                 n_poses: int = 256, seed: int = 0, repeats: int = 7,
                 embree_repeats: int = 3, raw: bool = True, scene=None,
                 steady: bool = True, embree: bool = True) -> list[dict]:
    """RGB-D frames per second of the jitted, vmapped renderer and of embree depth ray
    casting, per (width, height) in `resolutions`, for `n_poses` poses of one scene.

    Returns rows {resolution, crjax_fps, embree_fps, ratio} (ratio = crjax / embree), plus
    crjax_1dev_fps (one device), and embree_raw_fps and ratio_raw when `raw`; with
    `embree=False` the crjax figures alone.
    """
    if steady:
        steady_malloc()
    jax = _setup_jax()
    import jax.numpy as jnp

    from crjax.config import CameraConfig
    from crjax.render import make_renderer

    if scene is None:
        scene, _ = bench_scene(seed, grid=(128, 128))
    poses = bench_poses(scene, n_poses, seed)
    intersector, raw_scene = _embree_casters(scene, raw) if embree else (None, None)
    jposes = jnp.asarray(poses)
    ndev = len(jax.devices()) if n_poses % len(jax.devices()) == 0 else 1
    rows = []
    for (w, h) in resolutions:
        cam = CameraConfig(width=int(w), height=int(h))
        batched = jax.vmap(make_renderer(cam), in_axes=(None, 0))
        t_1dev, t_crjax = _time_crjax(jax, batched, scene, jposes, ndev, repeats)
        row = dict(resolution=f"{w}x{h}", crjax_fps=n_poses / t_crjax,
                   crjax_1dev_fps=n_poses / t_1dev, devices=ndev)
        if intersector is None:
            rows.append(row)
            continue
        t_embree, t_raw = _time_embree(intersector, raw_scene, cam, poses, embree_repeats)
        row.update(embree_fps=n_poses / t_embree, ratio=t_embree / t_crjax)
        if t_raw is not None:
            row.update(embree_raw_fps=n_poses / t_raw, ratio_raw=t_raw / t_crjax)
        rows.append(row)
    return rows


TABLE_COLUMNS = ["resolution", "crjax_fps", "embree_fps", "ratio", "crjax_1dev_fps",
                 "embree_raw_fps", "ratio_raw", "devices"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--res", nargs="*",
                    default=["32x32", "64x64", "128x128", "160x120", "256x256"],
                    help="resolutions as WIDTHxHEIGHT")
    ap.add_argument("--devices", type=int, default=None,
                    help="XLA host devices to start (default: one per CPU core); only "
                         "effective when jax is not initialised yet")
    ap.add_argument("--no-embree", action="store_true",
                    help="crjax's figures alone, without the embree reference")
    ap.add_argument("--out", default=None, help="also write the rows here as JSON (atomically)")
    args = ap.parse_args(argv)
    import os
    import sys

    if "jax" not in sys.modules and "xla_force_host_platform_device_count" not in \
            os.environ.get("XLA_FLAGS", ""):
        n = args.devices or os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                                   f" --xla_force_host_platform_device_count={n}").strip()
    res = [tuple(int(v) for v in r.lower().split("x")) for r in args.res]
    scene, desc = bench_scene(args.seed, grid=(128, 128))
    rows = bench_render(res, n_poses=args.poses, seed=args.seed, repeats=args.repeats, scene=scene,
                        embree=not args.no_embree)
    import jax

    print(f"scene: {desc}; {args.poses} poses per batch; {len(jax.devices())} x "
          f"{jax.devices()[0].device_kind} device(s); crjax_fps uses {rows[0]['devices']}")
    print(table(rows, [c for c in TABLE_COLUMNS if any(c in r for r in rows)]))
    if args.out:
        write_rows(args.out, rows)
    return rows


if __name__ == "__main__":
    main()
