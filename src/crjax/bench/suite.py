"""`make bench`: agent steps/s and RGB-D frames/s, each beside a reference measured in the
same run (a NumPy loop doing the same walk; trimesh + embree ray casting of the same mesh),
training throughput per model with the share of time spent waiting for input, the
multi-process training path against one process, and the evaluation's point decoding in
its factored form against the plain one.

    python -m crjax.bench [--out out/bench.json] [--quick]

Prints a table and writes it as JSON (atomically). Figures are medians of repeats; the
machine is shared, so compare the ratios.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys

from crjax.bench.util import cpu_model, table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="crjax bench", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench.json", help="where to write the JSON table")
    ap.add_argument("--quick", action="store_true", help="fewer repeats and smaller batches")
    ap.add_argument("--host-devices", type=int, default=os.cpu_count() or 1,
                    help="split the CPU into N XLA host devices, one per core by default, so "
                         "the batch axis is sharded over all cores (set before JAX starts)")
    args = ap.parse_args(argv)
    from crjax.hostflags import set_xla_flags

    set_xla_flags(host_devices=args.host_devices)
    import jax

    jax.config.update("jax_compilation_cache_dir", os.path.join(".cache", "jax"))
    from crjax.bench.walk import bench_walk
    from crjax.bench.render import bench_render

    result = {"machine": {"cpu": cpu_model(), "platform": platform.platform(),
                          "cpus": os.cpu_count(),
                          "jax": jax.__version__, "devices": [str(d) for d in jax.devices()]}}
    walks = (1, 1024) if args.quick else (1, 1024, 16384)
    print(f"CPU: {result['machine']['cpu']} ({os.cpu_count()} cores), devices: "
          f"{len(jax.devices())} x {jax.devices()[0].platform}", flush=True)
    print("agent steps per second without rendering (median of repeats)", flush=True)
    result["walk"] = bench_walk(walks=walks)
    print(table(result["walk"]), flush=True)
    print("\nRGB-D frames per second", flush=True)
    result["render"] = bench_render()
    print(table(result["render"]), flush=True)
    print("\ntraining throughput (CPU-scale configs; input wait = share of loop time the "
          "step waits for its batch)", flush=True)
    from crjax.bench.train import bench_train

    result["train"] = bench_train(steps=6 if args.quick else 12, repeats=3 if args.quick else 5)
    print(table(result["train"]), flush=True)
    print("\nmulti-process training: `crjax train` as two processes joined on localhost "
          "against one process with every core as a device (goal: ratio >= 0.8)", flush=True)
    from crjax.bench.processes import bench_processes

    result["processes"] = bench_processes(steps=40 if args.quick else 60,
                                          rounds=1 if args.quick else 2)
    print(table(result["processes"]), flush=True)
    print("\nevaluation decoding, queries (point x heading) per second: every hidden layer "
          "per query against the heading-independent terms once per point", flush=True)
    from crjax.bench.eval import bench_eval

    result["eval_decode"] = bench_eval(repeats=3 if args.quick else 5)
    print(table(result["eval_decode"]), flush=True)
    from crjax.atomic import atomic_write_bytes

    atomic_write_bytes(args.out, json.dumps(result, indent=1).encode())
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
