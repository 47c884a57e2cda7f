"""`make bench`: agent steps/s and RGB-D frames/s, each beside a reference measured in the
same run (a NumPy loop doing the same walk; trimesh + embree ray casting of the same mesh),
training throughput per model with the share of time spent waiting for input, the
multi-process training path against one process, the evaluation's point decoding in its
factored form against the plain one, and binaural echo responses against pyroomacoustics.

    python -m crjax.bench [--out out/bench.json] [--quick] [--sections walk render ...]
                          [--against-cpu]

On any backend other than the CPU (a GPU), the walk and the renderer are also measured on
the same machine's CPU, in a child process of the run (`crjax.bench.backends`), and
their ratios printed against the goals (walks >= 50x, rendering at 64 x 64 >= 10x);
walks then also run in batches of 262144, and training also times the paper-scale
remote model.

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

SECTIONS = ("walk", "render", "train", "processes", "eval", "echo")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="crjax bench", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench.json", help="where to write the JSON table")
    ap.add_argument("--quick", action="store_true", help="fewer repeats and smaller batches")
    ap.add_argument("--host-devices", type=int, default=os.cpu_count() or 1,
                    help="split the CPU into N XLA host devices, one per core by default, so "
                         "the batch axis is sharded over all cores (set before JAX starts)")
    ap.add_argument("--sections", nargs="+", default=list(SECTIONS), choices=SECTIONS,
                    metavar="SECTION", help=f"what to measure, of {', '.join(SECTIONS)}")
    ap.add_argument("--against-cpu", action="store_true",
                    help="measure the walk and the renderer again on the CPU in a child "
                         "process, as is done by default on any other backend")
    args = ap.parse_args(argv)
    from crjax.hostflags import set_xla_flags

    set_xla_flags(host_devices=args.host_devices)
    import jax

    jax.config.update("jax_compilation_cache_dir", os.path.join(".cache", "jax"))
    backend = jax.default_backend()
    result = {"machine": {"cpu": cpu_model(), "platform": platform.platform(),
                          "cpus": os.cpu_count(), "backend": backend,
                          "jax": jax.__version__, "devices": [str(d) for d in jax.devices()]}}
    print(f"CPU: {result['machine']['cpu']} ({os.cpu_count()} cores), devices: "
          f"{len(jax.devices())} x {jax.devices()[0].device_kind}", flush=True)
    for name in args.sections:
        _SECTIONS[name](result, args.quick)
    if args.against_cpu or backend != "cpu":
        _against_cpu(result)
    from crjax.atomic import atomic_write_bytes

    atomic_write_bytes(args.out, json.dumps(result, indent=1).encode())
    print(f"\nwrote {args.out}")
    return 0


def _walk_sizes(quick: bool) -> tuple[int, ...]:
    import jax

    if jax.default_backend() != "cpu":  # an accelerator needs more walks in flight
        return (1, 1024, 16384, 262144)
    return (1, 1024) if quick else (1, 1024, 16384)


def _walk(result: dict, quick: bool) -> None:
    from crjax.bench.walk import bench_walk
    from crjax.sim.dynamics import WALK_FORMS, default_form

    first = default_form()
    forms = (first,) + tuple(f for f in WALK_FORMS if f != first)
    print(f"\nagent steps per second without rendering (median of repeats), each form of "
          f"the step ({', '.join(forms)}; this backend's is {first})", flush=True)
    # the NumPy side's cost per step does not depend on the walk's length: 20 steps
    result["walk"] = bench_walk(walks=_walk_sizes(quick), forms=forms, numpy_steps=20)
    print(table(result["walk"]), flush=True)


def _render(result: dict, quick: bool) -> None:
    from crjax.bench.render import bench_render

    print("\nRGB-D frames per second", flush=True)
    result["render"] = bench_render()
    print(table(result["render"]), flush=True)


def _train(result: dict, quick: bool) -> None:
    import jax

    from crjax.bench.train import CONFIGS, PAPER_CONFIG, bench_train

    configs = CONFIGS + ((PAPER_CONFIG,) if jax.default_backend() != "cpu" else ())
    print("\ntraining throughput (CPU-scale configs, and the paper-scale one on an "
          "accelerator; input wait = share of loop time the step waits for its batch)",
          flush=True)
    result["train"] = bench_train(configs, steps=6 if quick else 12, repeats=3 if quick else 5)
    print(table(result["train"]), flush=True)
    for r in result["train"]:  # the goal (on a GPU): input under 5 % of the loop's time
        print(f"{r['config']}: making the batches takes {100 * r['input_share']:.1f} % of the "
              f"loop, the step waits for them {100 * r['input_wait_frac']:.1f} % "
              f"(goal on a GPU: under 5 %)", flush=True)


def _processes(result: dict, quick: bool) -> None:
    from crjax.bench.processes import bench_processes

    print("\nmulti-process training on the CPU: `crjax train` as two processes joined on "
          "localhost against one process with every core as a device (goal: ratio >= 0.8)",
          flush=True)
    result["processes"] = bench_processes(steps=40 if quick else 60, rounds=1 if quick else 2)
    print(table(result["processes"]), flush=True)


def _eval(result: dict, quick: bool) -> None:
    from crjax.bench.eval import bench_eval

    print("\nevaluation decoding, queries (point x heading) per second: every hidden layer "
          "per query against the heading-independent terms once per point", flush=True)
    result["eval_decode"] = bench_eval(repeats=3 if quick else 5)
    print(table(result["eval_decode"]), flush=True)


def _echo(result: dict, quick: bool) -> None:
    from crjax.bench.echo import bench_echo

    print("\nbinaural echo responses per second (crjax.echo) against pyroomacoustics in the "
          "same shoebox, same image-source order and rays; a gibson home at the model's "
          "settings", flush=True)
    result["echo"] = bench_echo(rays=(512,) if quick else (512, 2048),
                                repeats=2 if quick else 3)
    print(table(result["echo"]), flush=True)


_SECTIONS = {"walk": _walk, "render": _render, "train": _train, "processes": _processes,
             "eval": _eval, "echo": _echo}


def _against_cpu(result: dict) -> None:
    """The walk and the renderer measured again on this machine's CPU (a child process of
    its own), beside this run's rows, with the goals' ratios."""
    from crjax.bench import backends

    print(f"\nthis backend against the same machine's CPU ({os.cpu_count()} cores as "
          "XLA host devices, in a child process)", flush=True)
    if "walk" in result:
        sizes = sorted({r["walks"] for r in result["walk"]})
        cpu = backends.run_on_cpu("walk", ["--walks", *map(str, sizes), "--forms", "cpu",
                                           "--repeats", "3", "--no-reference"])
        result["walk_vs_cpu"] = backends.walk_against_cpu(result["walk"], cpu["rows"])
        print(table(result["walk_vs_cpu"]), flush=True)
    if "render" in result:
        res = ["64x64", "128x128", "256x256"]
        cpu = backends.run_on_cpu("render", ["--res", *res, "--no-embree", "--repeats", "3"])
        result["render_vs_cpu"] = backends.render_against_cpu(result["render"], cpu["rows"])
        print(table(result["render_vs_cpu"]), flush=True)
    lines = backends.goal_lines(result.get("walk_vs_cpu", []), result.get("render_vs_cpu", []))
    result["goals_vs_cpu"] = lines
    print("\n".join(lines), flush=True)


if __name__ == "__main__":
    sys.exit(main())
