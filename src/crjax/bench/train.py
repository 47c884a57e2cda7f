"""Training throughput: samples per second per model and the share of step time spent
waiting for input (goal: under 5 %), measured on the CPU-scale configs.

`python -m crjax.bench.train` prints a table; `bench_train()` returns its rows. For each
config it builds a small dataset (procedural homes, the default walks), then measures,
as medians of repeats after a warm-up:

- `batch_ms`: one batch alone (render the frames on the fly + collision-replay samples +
  augmentation), `block_until_ready`;
- `step_ms`: one jitted train step alone on a ready batch;
- rows `...@paper_width` use the paper's ResNet-18 width (64, FPN 256) at the same
  image size and batch, to show the input share at a realistic model cost;
- the training loop as `crjax.train` runs it (batches are dispatched 2 steps ahead of
  the step, the time the step waits for its batch is summed, and the steps' metrics
  reach the host every `log_every` steps of the config and at the last step):
  `frames_per_s`, `points_per_s` (remote: valid floor points trained on) and
  `input_wait_frac` = waiting time / loop time;
- the same loop fetching the metrics after every step (as with log_every = 1; what the
  loop did at any log_every before they stayed on the device): `frames_per_s_fetch1`,
  and `fetch_speedup` = frames_per_s / frames_per_s_fetch1 (the two loops alternate;
  medians of `repeats` runs each);
- `wait_frac_prefetch1`: the input wait share with one batch in flight, for reference;
- `input_share` = 1 - step_ms / loop_ms: the share of the loop's time beyond the train
  step alone, i.e. what making the batches costs the loop (the goal's measure).
  `input_wait_frac` is not: it is how long the host blocks on a batch, and on a device
  that runs programs in the order they were dispatched that batch queues behind the
  step before it, so the wait mostly covers steps while the device is never idle.
"""
from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np

from crjax.bench.util import cpu_model, median_time, table

CONFIGS = ("cpu/remote_classification.json", "cpu/egocentric_classification.json",
           "cpu/remote_classification.json@paper_width")
HEARING = ("cpu/egocentric_echo_classification.json", "cpu/egocentric_fused_classification.json")
"""The egocentric models that hear (`--configs`; not run by default): their batches
compute the echo features of every frame."""
PAPER_CONFIG = "paper/remote_classification.json"  # 256 x 256, batch 64: for accelerators
# name@paper_width: the same config with the paper's ResNet-18 width (64) and FPN (256)
PAPER_WIDTH = {"base_width": 64, "fpn_dim": 256, "mlp": [512, 256, 128]}


def bench_dataset(root: Path, scenes: int, egocentric: bool) -> Path:
    """A small dataset in root/remote (or root/ego) of `scenes` training homes, the default
    walks (the egocentric ones with `egocentric`)."""
    from crjax.config import WalkConfig
    from crjax.datasets.dataset import generate

    cfg = WalkConfig.egocentric() if egocentric else WalkConfig()
    return generate(root / ("ego" if egocentric else "remote"),
                    splits={"train": scenes, "val": 1, "test": 1}, config=cfg,
                    progress=False)


def _loop(step_fn, batch_fn, state, data, steps: int, depth: int, fetch_every: int):
    """`steps` train steps as `crjax.train` runs them: `depth` batches in flight, the
    metrics fetched every `fetch_every` steps and after the last. (state, input wait s,
    valid points, loop s)."""
    import collections

    from crjax.train.data import step_key
    from crjax.train.loop import StepMetrics

    metrics = StepMetrics()
    q = collections.deque(batch_fn(data, step_key(0, 100 + k)) for k in range(depth))
    points = 0.0
    for s in range(steps):
        b = q.popleft()
        metrics.wait_for(b)
        state, mm = step_fn(state, b)
        if s + depth < steps:
            q.append(batch_fn(data, step_key(0, 100 + s + depth)))
        metrics.add(s + 1, mm)
        if (s + 1) % fetch_every == 0 or s + 1 == steps:
            points += sum(float(m["count"]) for _, m in metrics.fetch())
    _, loop_s, wait = metrics.lap()
    return state, wait, points, loop_s


def _loops(step_fn, batch_fn, state, data, config, steps: int, repeats: int,
           prefetch: int) -> dict:
    """Medians of the loop variants of the row: {name: (wait frac, points/s, frames/s)}:
    "log" fetches every config.log_every steps, "fetch1" every step (the two alternate,
    `repeats` times), "prefetch1" has one batch in flight (run once)."""
    runs: dict[str, list] = {"log": [], "fetch1": [], "prefetch1": []}
    plan = [("log", prefetch, config.log_every), ("fetch1", prefetch, 1)] * repeats
    for name, depth, every in plan + [("prefetch1", 1, config.log_every)]:
        state, wait, points, loop_s = _loop(step_fn, batch_fn, state, data, steps, depth,
                                            every)
        runs[name].append((wait / loop_s, points / loop_s,
                           steps * config.batch_frames / loop_s))
    return {k: tuple(float(x) for x in np.median(np.array(v), axis=0))
            for k, v in runs.items()}


def bench_one(config, data_dir: Path, *, steps: int = 12, repeats: int = 5,
              prefetch: int = 2) -> dict:
    import jax

    from crjax.train.data import load_walk_data, make_batch_fn, step_key
    from crjax.train.step import init_state, make_train_step

    ndev = len(jax.devices())
    sharded = ndev > 1 and config.batch_frames % ndev == 0
    data = load_walk_data(data_dir, "train", config)
    batch_fn = make_batch_fn(config, train=True, sharded=sharded)
    step_fn = make_train_step(config, sharded=sharded)
    state = init_state(config, jax.random.key(0))
    n_params = int(sum(x.size for x in jax.tree.leaves(state.params)))
    batch = jax.block_until_ready(batch_fn(data, step_key(0, 0)))
    state, m = step_fn(state, batch)  # compile
    jax.block_until_ready(m)
    k = iter(range(1, 10 ** 6))
    batch_s = median_time(lambda: jax.block_until_ready(batch_fn(data, step_key(0, next(k)))),
                          repeats)
    holder = {"state": state}

    def one_step():
        holder["state"], mm = step_fn(holder["state"], batch)
        jax.block_until_ready(mm)

    step_s = median_time(one_step, repeats)
    loops = _loops(step_fn, batch_fn, holder["state"], data, config, steps, repeats,
                   prefetch)
    row = {"model": config.task + "/" + config.loss,
           "params": n_params,
           "image": f"{config.camera.height}x{config.camera.width}",
           "batch": config.batch_frames, "devices": ndev,
           "batch_ms": 1e3 * batch_s, "step_ms": 1e3 * step_s,
           "log_every": config.log_every,
           "loop_ms": 1e3 * config.batch_frames / loops["log"][2],
           "frames_per_s": loops["log"][2],
           "frames_per_s_fetch1": loops["fetch1"][2],
           "fetch_speedup": loops["log"][2] / loops["fetch1"][2],
           "input_wait_frac": loops["log"][0],
           "input_share": max(0.0, 1.0 - step_s * loops["log"][2] / config.batch_frames),
           "wait_frac_prefetch1": loops["prefetch1"][0]}
    if config.task == "remote":
        row["points_per_s"] = loops["log"][1]
    return row


def bench_train(configs=CONFIGS, *, scenes: int = 8, steps: int = 12,
                repeats: int = 5) -> list[dict]:
    from crjax.train.config import TrainConfig, configs_dir

    rows = []
    with tempfile.TemporaryDirectory(prefix="crjax-bench-train-") as tmp:
        made: dict[bool, Path] = {}
        for name in configs:
            file, _, variant = name.partition("@")
            cfg = TrainConfig.load(configs_dir() / file)
            if variant == "paper_width":
                import dataclasses

                cfg = dataclasses.replace(cfg, model={**cfg.model, **PAPER_WIDTH})
            ego = cfg.task == "egocentric"
            if ego not in made:
                made[ego] = bench_dataset(Path(tmp), scenes, ego)
            rows.append({"config": name, **bench_one(cfg, made[ego], steps=steps,
                                                     repeats=repeats)})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crjax.bench.train",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--scenes", type=int, default=8, help="training scenes of the dataset")
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS),
                    choices=CONFIGS + HEARING + (PAPER_CONFIG,), metavar="CONFIG",
                    help=f"any of {', '.join(CONFIGS + HEARING + (PAPER_CONFIG,))}")
    ap.add_argument("--host-devices", type=int, default=os.cpu_count() or 1,
                    help="split the CPU into N XLA host devices (one per core by default, as "
                         "in `make bench` and `crjax train`); set before JAX starts")
    args = ap.parse_args(argv)
    from crjax.hostflags import set_xla_flags

    set_xla_flags(host_devices=args.host_devices)
    import jax

    print(f"CPU: {cpu_model()} ({os.cpu_count()} cores), {len(jax.devices())} JAX device(s)",
          flush=True)
    rows = bench_train(args.configs, scenes=args.scenes, steps=args.steps,
                       repeats=args.repeats)
    print(table(rows, list(rows[0].keys())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
