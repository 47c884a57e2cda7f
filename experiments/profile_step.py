"""Where the train step's time goes: XLA:CPU's per-kernel profile of one training config.

    .venv/bin/python experiments/profile_step.py [--config cpu/remote_classification.json]
        [--host-devices 2] [--frames 32] [--steps 5] [--top 25] [--trace-dir DIR]

Builds a small dataset (as `crjax.bench.train` does), compiles the config's train step
for `--host-devices` XLA devices (the batch sharded over them, as `crjax train` runs
it; `--frames` overrides the batch), times `--steps` steps (their median), then traces
as many with `jax.profiler` (XLA_FLAGS gets `--xla_cpu_enable_xprof_traceme`; the
trace is deleted unless `--trace-dir` keeps it) and prints, per device
and step: the total kernel time and count, the top kernels by op kind (the HLO name
without its number: `dot`, `copy_bitcast_fusion`, `all-reduce`, ...) by time and by
count. Kernels that XLA:CPU hands to its thread pool (convolutions, larger dots) are
timed at their dispatch only, so the kernel total falls short of the step by their
work. For a clean profile pin it to one core (`taskset -c 1 ... --host-devices 1
--frames 16`) or pause other jobs first.
"""
from __future__ import annotations

import argparse
import collections
import contextlib
import glob
import gzip
import json
import os
import re
import sys
import tempfile
from pathlib import Path

_NOT_KERNELS = ("ThunkExecutor", "$", "Wait", "Pjit", "Common", "Rendezvous", "cpp_",
                "shard_args", "[", "Thread", "end:", "Handle", "ParseArguments",
                "InvokeRendezvous")


def kernel_times(trace_file: str) -> tuple[collections.Counter, collections.Counter]:
    """({op kind: total µs}, {op kind: count}) of the kernels in a perfetto trace."""
    data = json.load(gzip.open(trace_file))
    events = data["traceEvents"] if isinstance(data, dict) else data
    total, count = collections.Counter(), collections.Counter()
    for e in events:
        if e.get("ph") == "X" and not e["name"].startswith(_NOT_KERNELS):
            kind = re.sub(r"\.\d+$", "", e["name"])
            total[kind] += e.get("dur", 0)
            count[kind] += 1
    return total, count


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="cpu/remote_classification.json")
    ap.add_argument("--host-devices", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--frames", type=int, default=0, help="batch frames (0: the config's)")
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--trace-dir", default=None, help="keep the trace here")
    args = ap.parse_args(argv)
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                               " --xla_cpu_enable_xprof_traceme").strip()
    from crjax.hostflags import set_xla_flags

    set_xla_flags(host_devices=args.host_devices)
    import dataclasses

    import jax

    from crjax.bench.train import bench_dataset
    from crjax.bench.util import cpu_model, median_time
    from crjax.train.config import TrainConfig, configs_dir
    from crjax.train.data import load_walk_data, make_batch_fn, step_key
    from crjax.train.step import init_state, make_train_step

    cfg = TrainConfig.load(configs_dir() / args.config)
    if args.frames:
        cfg = dataclasses.replace(cfg, batch_frames=args.frames)
    ndev = len(jax.devices())
    if cfg.batch_frames % ndev:
        sys.exit(f"--frames {cfg.batch_frames} does not split over {ndev} devices")
    with tempfile.TemporaryDirectory(prefix="crjax-profile-") as tmp:
        data_dir = bench_dataset(Path(tmp), 2, cfg.task == "egocentric")
        data = load_walk_data(data_dir, "train", cfg)
        sharded = ndev > 1
        batch = jax.block_until_ready(
            make_batch_fn(cfg, train=True, sharded=sharded)(data, step_key(0, 0)))
    step = make_train_step(cfg, sharded=sharded)
    state = init_state(cfg, jax.random.key(0))
    holder = {"state": state}

    def one_step():
        holder["state"], m = step(holder["state"], batch)
        jax.block_until_ready(m)

    for _ in range(3):
        one_step()
    step_ms = 1e3 * median_time(one_step, args.steps)
    with contextlib.ExitStack() as stack:
        trace_dir = args.trace_dir or stack.enter_context(
            tempfile.TemporaryDirectory(prefix="crjax-trace-"))
        with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
            for _ in range(args.steps):
                one_step()
        total, count = kernel_times(
            glob.glob(f"{trace_dir}/**/*.trace.json.gz", recursive=True)[0])
    n = args.steps * ndev
    print(f"{args.config}, {cfg.batch_frames} frames on {ndev} device(s), {cpu_model()} "
          f"({os.cpu_count()} cores): step {step_ms:.1f} ms untraced (median); per device and step "
          f"{sum(total.values()) / n / 1e3:.1f} ms in {sum(count.values()) / n:.0f} kernels")
    print("by time:")
    for kind, us in total.most_common(args.top):
        print(f"  {us / n / 1e3:7.2f} ms {count[kind] / n:7.1f}x  {kind}")
    print("by count:")
    for kind, c in count.most_common(args.top):
        print(f"  {c / n:7.1f}x {total[kind] / n / 1e3:7.2f} ms  {kind}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
