"""Binaural echo responses per second: `crjax.echo` against pyroomacoustics, same room.

    python -m crjax.bench.echo [--repeats 3] [--batch 64] [--host-devices N]

Rows (median wall time of repeats after a warm-up; responses/s):

- shoebox: the 5 x 4 x 2.6 m room pyroomacoustics builds natively (every surface
  absorbing 0.2), agent poses in its reachable cells (`bench.render.bench_poses`), two
  ears 0.2 m apart. crjax:
  `jax.jit(jax.vmap(binaural_ir))` over a batch of poses, image sources to order 2
  found by `rays` rays (and with `tail_rays` the diffuse tail), on one XLA host device
  (`crjax_1dev_per_s`) and with the poses split over all of them by `shard_map`, one
  per core by default (`crjax_per_s`; the same responses, checked before timing);
  pyroomacoustics 0.11,
  one process: a room per pose with the source at the agent and two microphones at the
  ears, `compute_rir()`, image sources to the same order, alone and with its ray tracer
  given the same number of rays (the closest thing it has to the rays crjax spends).
  The ratio is crjax's rate on all devices over pyroomacoustics' (one process) for the
  same order and rays.
- home: a gibson-preset home (288 x 288 cells of 5 cm), poses in its reachable cells,
  the model's settings (`EchoConfig()` with `rays` as given); pyroomacoustics has no
  room of this shape (it needs a polygon floor and no furniture), so no reference.

Both sides sample at the model's 44.1 kHz and record 60 ms.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from crjax.bench.render import bench_poses
from crjax.bench.util import cpu_model, median_time, table

SHOEBOX = (5.0, 4.0, 2.6)
ALPHA = 0.2


def shoebox_scene(cell: float = 0.1):
    """The shoebox as a crjax scene: open floor inside a sealed border one cell thick, in
    make_scene's default materials (their absorption differs from pyroomacoustics'
    uniform ALPHA; the rate does not depend on it)."""
    from crjax.scene import make_scene

    w, h = (int(round(s / cell)) + 2 for s in SHOEBOX[:2])
    return make_scene(np.zeros((h, w), np.float32), cell=cell, ceiling=SHOEBOX[2])


def crjax_rates(scene, poses: np.ndarray, config, repeats: int) -> tuple[float, float]:
    """(responses/s on one JAX device, responses/s with the poses split over every
    device), after checking that both give the same responses (to 1e-5 of the largest
    sample: the diffuse tail's sums may round differently in batches of other sizes;
    the specular paths agree bit for bit)."""
    import jax
    import jax.numpy as jnp
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as PS

    from crjax.echo.response import binaural_ir

    keys = jax.random.split(jax.random.PRNGKey(0), len(poses))
    batched = jax.vmap(lambda p, k, s: binaural_ir(s, p, config, k), (0, 0, None))
    one = jax.jit(batched)
    p = jnp.asarray(poses)
    ndev = jax.device_count() if len(poses) % jax.device_count() == 0 else 1
    mesh = Mesh(np.array(jax.devices()[:ndev]), ("b",))
    split = jax.jit(jax.shard_map(batched, mesh=mesh, in_specs=(PS("b"), PS("b"), PS()),
                                  out_specs=PS("b")))
    ps, ks = (jax.device_put(a, NamedSharding(mesh, PS("b"))) for a in (p, keys))
    a, b = np.asarray(one(p, keys, scene)), np.asarray(split(ps, ks, scene))
    if not np.allclose(a, b, rtol=0.0, atol=1e-5 * np.abs(a).max()):
        raise AssertionError(f"the responses split over {ndev} devices differ from one "
                             f"device's (max {np.abs(a - b).max():.3g})")
    rate = [len(poses) / median_time(lambda f=f, x=x, k=k: jax.block_until_ready(
        f(x, k, scene)), repeats) for f, x, k in ((one, p, keys), (split, ps, ks))]
    return rate[0], rate[1]


def pra_rate(poses: np.ndarray, config, order: int, rays: int, repeats: int) -> float:
    """pyroomacoustics' binaural responses/s in the shoebox (`rays` 0: image sources
    alone)."""
    import pyroomacoustics as pra

    def one(pose):
        x, y, yaw = (float(v) for v in pose)
        room = pra.ShoeBox(list(SHOEBOX), fs=config.fs, materials=pra.Material(ALPHA),
                           max_order=order, ray_tracing=rays > 0, air_absorption=True)
        if rays:
            room.set_ray_tracing(n_rays=rays, receiver_radius=0.5)
        room.add_source([x, y, config.ear_height])
        half = 0.5 * config.ear_spacing
        left = np.array([-np.sin(yaw), np.cos(yaw), 0.0]) * half
        centre = np.array([x, y, config.ear_height])
        room.add_microphone_array(np.stack([centre + left, centre - left], 1))
        room.compute_rir()

    def run():
        for pose in poses:
            one(pose)

    run()
    return len(poses) / median_time(run, repeats)


def bench_echo(rays=(512, 2048), batch: int = 64, pra_poses: int = 8,
               repeats: int = 3) -> list[dict]:
    from crjax.echo.signal import EchoConfig
    from crjax.scene.procedural import procedural_scene

    rows = []
    box = shoebox_scene()
    poses = bench_poses(box, batch)
    try:
        import pyroomacoustics  # noqa: F401
        have_pra = True
    except ImportError:
        have_pra = False
    for r in rays:
        for tail in (0, r):
            cfg = EchoConfig(rays=r, tail_rays=tail)
            dev1, ours = crjax_rates(box, poses, cfg, repeats)
            ref = (pra_rate(poses[:pra_poses], cfg, cfg.max_order, tail, repeats)
                   if have_pra else float("nan"))
            rows.append({"room": "shoebox 5x4x2.6 m", "order": cfg.max_order, "rays": r,
                         "tail_rays": tail, "crjax_1dev_per_s": round(dev1, 1),
                         "crjax_per_s": round(ours, 1), "pra_per_s": round(ref, 1),
                         "ratio": round(ours / ref, 1)})
            print(table(rows[-1:]), flush=True)
    home = procedural_scene(3, (288, 288), 0.05, homes="gibson")
    hp = bench_poses(home, batch)
    for r in rays:
        cfg = EchoConfig(rays=r)
        dev1, ours = crjax_rates(home, hp, cfg, repeats)
        rows.append({"room": "gibson home 14.4x14.4 m", "order": cfg.max_order, "rays": r,
                     "tail_rays": 0, "crjax_1dev_per_s": round(dev1, 1),
                     "crjax_per_s": round(ours, 1), "pra_per_s": float("nan"),
                     "ratio": float("nan")})
        print(table(rows[-1:]), flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crjax.bench.echo",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, default=64, help="poses per crjax call")
    ap.add_argument("--rays", type=int, nargs="+", default=[512, 2048])
    ap.add_argument("--host-devices", type=int, default=os.cpu_count() or 1,
                    help="split the CPU into N XLA host devices (one per core by default, as "
                         "in `make bench`); set before JAX starts")
    args = ap.parse_args(argv)
    from crjax.hostflags import set_xla_flags

    set_xla_flags(host_devices=args.host_devices)
    import jax

    jax.config.update("jax_compilation_cache_dir", ".cache/jax")
    print(f"CPU: {cpu_model()} ({os.cpu_count()} cores), {jax.device_count()} JAX device(s); "
          f"binaural responses per second", flush=True)
    t0 = time.perf_counter()
    rows = bench_echo(tuple(args.rays), args.batch, repeats=args.repeats)
    print(table(rows))
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
