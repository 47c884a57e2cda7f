"""`train_and_evaluate(config, data_dir, workdir)`: the training loop.

    workdir/
      config.json            the TrainConfig (+ dataset fingerprint) of this run
      checkpoints/<step>/    orbax checkpoints (state + the same config as JSON)
      metrics.jsonl          one JSON object per logged step / evaluation
      events.out.tfevents.*  TensorBoard scalars (same numbers)
      final.json             written atomically when training has finished

A run restores the latest checkpoint if there is one (after a kill it continues where
it stopped and ends with the same parameters as an uninterrupted run, since the data of
step s is a function of (seed, s)); a workdir holding a different run is refused unless
`force`. A non-finite loss, gradient or update stops training with `TrainError`; the
last good checkpoint stays.
"""
from __future__ import annotations

import collections
import json
import math
import shutil
import time
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as PS

from ..atomic import atomic_write_bytes
from crjax.datasets.dataset import load_manifest
from .config import TrainConfig
from .data import WalkData, label_prior, load_walk_data, make_batch_fn, step_key, val_key
from .step import TrainState, abstract_state, init_state, make_eval_step, make_train_step

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.jsonl"
FINAL_FILE = "final.json"
TRAINED_ON_FILE = "trained_on.json"  # where the training data was (for cross-domain eval)
CKPT_DIR = "checkpoints"
_FINITE_KEYS = ("loss", "grad_norm", "param_norm", "update_norm")


class TrainError(RuntimeError):
    """Training cannot go on: a non-finite value, a bad or foreign checkpoint, a workdir
    that holds another run."""


def _json(obj) -> bytes:
    return (json.dumps(obj, indent=1, sort_keys=True) + "\n").encode()


def run_record(config: TrainConfig, data_dir: str | Path) -> dict:
    """What identifies a run: its config and the dataset's fingerprint."""
    m = load_manifest(data_dir)
    return {"config": config.to_dict(), "dataset_fingerprint": m.get("fingerprint")}


def trained_on(workdir: str | Path) -> Path | None:
    """Where the run in `workdir` found its training dataset (`TRAINED_ON_FILE`), or None
    (runs from before it was recorded). Not part of the run's identity: the dataset may
    move; its fingerprint is what counts."""
    f = Path(workdir) / TRAINED_ON_FILE
    try:
        return Path(json.loads(f.read_text())["data_dir"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


# ------------------------------------------------------------------ checkpoints
def checkpoint_manager(workdir: Path, config: TrainConfig):
    import orbax.checkpoint as ocp

    opts = ocp.CheckpointManagerOptions(max_to_keep=config.keep_checkpoints, create=True,
                                        enable_async_checkpointing=False)
    return ocp.CheckpointManager((workdir / CKPT_DIR).absolute(), options=opts,
                                 item_names=("state", "record"))


def save_checkpoint(mngr, state: TrainState, record: dict) -> None:
    import orbax.checkpoint as ocp

    step = int(jax.device_get(state.step))
    if step in mngr.all_steps():
        return
    mngr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                            record=ocp.args.JsonSave(record)))
    mngr.wait_until_finished()


def restore_checkpoint(mngr, config: TrainConfig, record: dict, step: int) -> TrainState:
    """The state saved at `step`; `TrainError` if it is unreadable or from another run."""
    import orbax.checkpoint as ocp

    where = Path(mngr.directory) / str(step)
    try:
        saved = mngr.restore(step, args=ocp.args.Composite(record=ocp.args.JsonRestore()))
        saved_record = saved.record
    except Exception as e:  # orbax raises many types for unreadable files
        raise TrainError(f"checkpoint {where} is corrupt or unreadable: "
                         f"{type(e).__name__}: {str(e).splitlines()[0][:200]}") from None
    if saved_record != record:
        raise TrainError(f"checkpoint {where} belongs to a different run (config or "
                         f"dataset differ); use another workdir or --force")
    # restore onto this process's devices (replicated), whatever devices saved it
    rep = NamedSharding(_mesh(), PS())
    target = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=rep),
                          abstract_state(config))
    try:
        restored = mngr.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(target)))
        state = restored.state
    except Exception as e:
        raise TrainError(f"checkpoint {where} is corrupt or incompatible with the model: "
                         f"{type(e).__name__}: {str(e).splitlines()[0][:200]}") from None
    if int(state.step) != step:
        raise TrainError(f"checkpoint {where} holds step {int(state.step)}, not {step}")
    return state


# ------------------------------------------------------------------ logging
class _Log:
    def __init__(self, workdir: Path, restored_step: int, tensorboard: bool = True):
        self.path = workdir / METRICS_FILE
        keep = []
        if self.path.exists():  # drop what a killed run logged after its last checkpoint
            for line in self.path.read_text().splitlines():
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if rec.get("step", 0) <= restored_step:
                    keep.append(line)
        atomic_write_bytes(self.path, "".join(x + "\n" for x in keep).encode())
        self.f = open(self.path, "a")
        self.tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self.tb = SummaryWriter(str(workdir), purge_step=restored_step + 1)

    def write(self, step: int, kind: str, values: dict) -> None:
        rec = {"step": step, "kind": kind, **{k: float(v) for k, v in values.items()}}
        self.f.write(json.dumps(rec) + "\n")
        self.f.flush()
        if self.tb is not None:
            for k, v in values.items():
                self.tb.add_scalar(f"{kind}/{k}", float(v), step)

    def close(self) -> None:
        self.f.close()
        if self.tb is not None:
            self.tb.close()


# ------------------------------------------------------------------ evaluation
def evaluate(config: TrainConfig, state: TrainState, val: WalkData, prior_logp,
             eval_step: Callable | None = None, batch_fn: Callable | None = None) -> dict:
    """Mean validation loss (and NLL + the label prior's NLL on the same samples) over
    the fixed validation frames (`config.val_frames`, no augmentation)."""
    eval_step = eval_step or make_eval_step(config)
    B = config.batch_frames
    batch_fn = batch_fn or make_batch_fn(config, train=False, batch=B)
    sums: dict[str, float] = {}
    nb = -(-config.val_frames // B)
    k = val_key(config.seed)
    for b in range(nb):
        batch = batch_fn(val, jax.random.fold_in(k, b))
        batch["prior_logp"] = jnp.asarray(prior_logp)
        r = jax.device_get(eval_step(state, batch))
        for key, v in r.items():
            sums[key] = sums.get(key, 0.0) + float(v)
    n = max(sums.get("count", 0.0), 1.0)
    out = {"loss": sums["loss_sum"] / n, "samples": sums.get("count", 0.0)}
    if "nll_sum" in sums:
        out["nll"] = sums["nll_sum"] / n
        out["prior_nll"] = sums["prior_nll_sum"] / n
    return out


# ------------------------------------------------------------------ the loop
def _check_workdir(workdir: Path, record: dict, force: bool) -> None:
    cfg_file = workdir / CONFIG_FILE
    if cfg_file.exists():
        try:
            old = json.loads(cfg_file.read_text())
        except json.JSONDecodeError:
            old = None
        if old != record:
            if not force:
                raise TrainError(f"{workdir} holds a different training run (config or "
                                 f"dataset differ); use another workdir or --force")
            for p in (CKPT_DIR,):
                shutil.rmtree(workdir / p, ignore_errors=True)
            for p in workdir.glob("events.out.tfevents.*"):
                p.unlink()
            for p in (METRICS_FILE, FINAL_FILE):
                (workdir / p).unlink(missing_ok=True)
    elif workdir.exists() and any(workdir.iterdir()) and not force:
        raise TrainError(f"{workdir} is not empty and holds no crjax training run; "
                         f"choose another workdir or pass --force")
    workdir.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(cfg_file, _json(record))


def _mesh():
    return Mesh(np.array(jax.devices()), ("data",))


def train_and_evaluate(config: TrainConfig, data_dir: str | Path, workdir: str | Path, *,
                       force: bool = False, progress: bool = True,
                       stop_after: int | None = None, tensorboard: bool = True,
                       max_scenes: int | None = None, prefetch: int = 2,
                       probe: Callable | None = None) -> dict:
    """Train `config` on the dataset at `data_dir`, checkpointing into `workdir`.

    Resumes from the latest checkpoint. stop_after: return after this many optimiser
    steps in total (for tests and time-boxed runs; the final evaluation is skipped).
    probe: fn(state) -> dict of extra validation numbers recorded with every evaluation
    (`crjax.evaluate.run.val_probe`: the decoded val DF MAE; the CLI passes it).
    prefetch: batches in flight ahead of the step (>= 1; 2 keeps the step from ever
    waiting for its input on a 2-core CPU; results do not depend on it).
    Returns the final summary (also written to workdir/final.json)."""
    workdir = Path(workdir)
    if not (isinstance(prefetch, int) and prefetch >= 1):
        raise ValueError(f"prefetch must be a positive integer (got {prefetch!r})")
    record = run_record(config, data_dir)
    _check_workdir(workdir, record, force)
    atomic_write_bytes(workdir / TRAINED_ON_FILE,
                       _json({"data_dir": str(Path(data_dir).resolve())}))
    t_load = time.perf_counter()
    train = load_walk_data(data_dir, "train", config, max_scenes=max_scenes)
    val = load_walk_data(data_dir, "val", config, max_scenes=max_scenes)
    prior = label_prior(train, config)
    load_s = time.perf_counter() - t_load

    mesh = _mesh()
    ndev = mesh.devices.size
    B = config.batch_frames
    batch_sharding = NamedSharding(mesh, PS("data")) if B % ndev == 0 else None
    replicated = NamedSharding(mesh, PS())
    train = jax.device_put(train, replicated)
    val = jax.device_put(val, replicated)

    mngr = checkpoint_manager(workdir, config)
    latest = mngr.latest_step()
    if latest is not None:
        state = restore_checkpoint(mngr, config, record, latest)
    else:
        state = init_state(config, jax.random.fold_in(jax.random.key(config.seed), -1 & 0x7FFFFFFF))
    state = jax.device_put(state, replicated)
    start = int(jax.device_get(state.step))
    log = _Log(workdir, start, tensorboard)

    batch_fn = make_batch_fn(config, train=True, sharded=batch_sharding is not None)
    step_fn = make_train_step(config)
    eval_step = make_eval_step(config)
    eval_batch = make_batch_fn(config, train=False)
    end = config.steps if stop_after is None else min(config.steps, stop_after)

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=config.steps, initial=start, desc=f"train {config.task}/{config.loss}",
                   unit="step", dynamic_ncols=True)
    t0 = time.perf_counter()
    t_log, n_log = t0, 0
    last_eval: dict = {}
    try:
        # batches are dispatched `prefetch` steps ahead, so one is always being made
        # while the step runs (the data of step s is a function of (seed, s) only)
        queue = collections.deque(batch_fn(train, step_key(config.seed, s))
                                  for s in range(start, min(start + prefetch, end)))
        wait = 0.0
        for s in range(start, end):
            batch = queue.popleft()
            tw = time.perf_counter()  # time the step waits for its input batch
            jax.block_until_ready(batch)
            wait += time.perf_counter() - tw
            state, metrics = step_fn(state, batch)
            if s + prefetch < end:
                queue.append(batch_fn(train, step_key(config.seed, s + prefetch)))
            m = jax.device_get(metrics)
            bad = [k for k in _FINITE_KEYS if not math.isfinite(float(m[k]))]
            if bad:
                raise TrainError(f"non-finite {', '.join(bad)} at step {s + 1} (loss "
                                 f"{float(m['loss'])}); stopped; the last good checkpoint "
                                 f"in {workdir / CKPT_DIR} is kept")
            n_log += 1
            done = s + 1
            if done % config.log_every == 0 or done == end:
                now = time.perf_counter()
                rate = n_log * B / max(now - t_log, 1e-9)
                log.write(done, "train", {**m, "frames_per_s": rate,
                                          "input_wait_frac": wait / max(now - t_log, 1e-9)})
                wait = 0.0
                if bar is not None:
                    bar.set_postfix(loss=f"{float(m['loss']):.3f}", fps=f"{rate:.0f}")
                t_log, n_log = now, 0
            if done % config.eval_every == 0 and done != config.steps:
                last_eval = evaluate(config, state, val, prior, eval_step, eval_batch)
                last_eval.update(probe(state) if probe is not None else {})
                log.write(done, "val", last_eval)
            if done % config.checkpoint_every == 0 or done == end:
                save_checkpoint(mngr, state, record)
            if bar is not None:
                bar.update(1)
        train_s = time.perf_counter() - t0
        summary = {"step": int(jax.device_get(state.step)), "steps": config.steps,
                   "train_seconds": train_s, "load_seconds": load_s, "devices": ndev,
                   "prior_logp": [float(x) for x in prior]}
        if summary["step"] >= config.steps:
            last_eval = evaluate(config, state, val, prior, eval_step, eval_batch)
            last_eval.update(probe(state) if probe is not None else {})
            log.write(summary["step"], "val", last_eval)
            summary["val"] = last_eval
            if "nll" in last_eval:
                summary["beats_prior"] = bool(last_eval["nll"] < last_eval["prior_nll"])
            atomic_write_bytes(workdir / FINAL_FILE, _json(summary))
    finally:
        if bar is not None:
            bar.close()
        log.close()
        mngr.close()
    summary["state"] = state
    return summary
