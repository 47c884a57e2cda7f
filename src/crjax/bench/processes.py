"""The cost of the multi-process path: `crjax train` as two processes on this machine
against one process with as many devices (goal: at least 0.8x its frames/s).

`python -m crjax.bench.processes` prints a table; `bench_processes()` returns its rows.
Both sides run the real command (`python -m crjax train`, each process its share of the
CPU's cores as XLA host devices, the two processes joined on a localhost coordinator)
on the same small dataset and the CPU-scale remote model, logging every `log_every`
steps; a side's figure is the median of its logged frames/s after the first lap (which
compiles). The sides alternate, `rounds` times each, so drift of the shared machine
falls on both.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from crjax.bench.util import cpu_child_env, cpu_model, table

CONFIG = "cpu/remote_classification.json"


def _train(config: Path, data: Path, workdir: Path, processes: int, steps: int) -> float:
    """Median logged frames/s of `crjax train` in `processes` processes (after the first
    lap), the run stopped after `steps` steps."""
    cmd = [sys.executable, "-m", "crjax", "train", "--config", str(config), "--data",
           str(data), "--workdir", str(workdir), "--stop-after", str(steps), "--no-progress",
           "--force"]
    if processes > 1:
        from crjax.cluster import free_port

        port = free_port()
        cmd += ["--coordinator", f"localhost:{port}", "--num-processes", str(processes)]
    # on the CPU (the goal is the CPU's, also on a machine with a GPU), without a
    # host-device count: each `crjax train` sets its own
    procs = [subprocess.Popen(cmd + (["--process-id", str(i)] if processes > 1 else []),
                              env=cpu_child_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for i in range(processes)]
    errs = [p.communicate()[1] for p in procs]
    for p, err in zip(procs, errs, strict=True):
        if p.returncode != 0:
            raise RuntimeError(f"crjax train ({processes} processes) failed: {err[-2000:]}")
    rates = [r["frames_per_s"] for r in map(json.loads, (workdir / "metrics.jsonl").open())
             if r["kind"] == "train"]
    return float(np.median(rates[1:]))


def bench_processes(*, steps: int = 60, log_every: int = 10, rounds: int = 2,
                    scenes: int = 8) -> list[dict]:
    """Rows for one process with all cores as devices and for two processes sharing
    them: devices per process, frames/s (median over rounds) and the ratio to one
    process."""
    from crjax.datasets.dataset import generate
    from crjax.train.config import TrainConfig, configs_dir

    cfg = TrainConfig.load(configs_dir() / CONFIG)
    cfg = dataclasses.replace(cfg, log_every=log_every, eval_every=10 ** 9,
                              checkpoint_every=10 ** 9)
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="crjax-bench-processes-") as tmp:
        root = Path(tmp)
        data = generate(root / "data", splits={"train": scenes, "val": 1, "test": 1},
                        progress=False)
        config = root / "config.json"
        config.write_text(json.dumps(cfg.to_dict()))
        got: dict[int, list[float]] = {1: [], 2: []}
        for r in range(rounds):
            for n in (1, 2):
                got[n].append(_train(config, data, root / f"run{n}-{r}", n, steps))
    one = float(np.median(got[1]))
    return [{"processes": n, "devices_each": max(1, cores // n), "cpu": cpu_model(),
             "frames_per_s": float(np.median(got[n])),
             "rounds": ", ".join(f"{x:.0f}" for x in got[n]),
             "ratio_to_1": float(np.median(got[n])) / one} for n in (1, 2)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crjax.bench.processes",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--scenes", type=int, default=8, help="training scenes of the dataset")
    args = ap.parse_args(argv)
    rows = bench_processes(steps=args.steps, log_every=args.log_every, rounds=args.rounds,
                           scenes=args.scenes)
    print(table(rows, list(rows[0].keys())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
