"""`train_and_evaluate(config, data_dir, workdir)`: the training loop.

    workdir/
      config.json            the TrainConfig (+ dataset fingerprint) of this run
      checkpoints/<step>/    orbax checkpoints (state + the same config as JSON)
      metrics.jsonl          one JSON object per logged step / evaluation
      events.out.tfevents.*  TensorBoard scalars (same numbers)
      final.json             written atomically when training has finished

In a multi-process run (`crjax.cluster`) every process runs this loop on the global mesh
of all processes' devices and makes its own part of each global batch (so the run is
the one-process run with as many devices, up to the order of the gradient's sums);
orbax reads and writes the checkpoints from all of them, process 0 alone writes the
other files and logs, and a lost process stops the others with `TrainError` at their
next collective.

A run restores the latest checkpoint if there is one (after a kill it continues where
it stopped and ends with the same parameters as an uninterrupted run, since the data of
step s is a function of (seed, s)); a workdir holding a different run is refused unless
`force`. A non-finite loss, gradient or update stops training with `TrainError`; the
last good checkpoint stays. The steps' metrics stay on the device until a log line
(every `log_every` steps), an evaluation, a checkpoint or the last step needs them, and
are checked there, before anything past a non-finite step is logged or saved.
"""
from __future__ import annotations

import collections
import dataclasses
import json
import math
import shutil
import time
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as PS

from crjax.datasets.dataset import load_manifest

from .. import cluster
from ..atomic import atomic_write_bytes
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


def same_run(saved, record: dict) -> bool:
    """Whether a saved run record (a workdir's config.json, a checkpoint's) is the run
    `record` describes: equal, or equal once its config is read by this version
    (`TrainConfig.current_form`: a run begun before a config field existed resumes
    after an upgrade)."""
    if saved == record:
        return True
    if not isinstance(saved, dict) or set(saved) != set(record) or \
            saved.get("dataset_fingerprint") != record.get("dataset_fingerprint"):
        return False
    now = TrainConfig.current_form(saved.get("config"))
    return now is not None and now == json.loads(json.dumps(record["config"]))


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
    if not same_run(saved_record, record):
        raise TrainError(f"checkpoint {where} belongs to a different run (config or "
                         f"dataset differ); use another workdir or --force")
    # restore onto this process's devices (replicated), whatever devices saved it
    rep = NamedSharding(cluster.data_mesh(), PS())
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
    """metrics.jsonl and TensorBoard; with `enabled` False (a process other than 0) it
    writes nothing."""

    def __init__(self, workdir: Path, restored_step: int, tensorboard: bool = True,
                 enabled: bool = True):
        self.path, self.f, self.tb = workdir / METRICS_FILE, None, None
        if enabled:
            self._open(workdir, restored_step, tensorboard)

    def _open(self, workdir: Path, restored_step: int, tensorboard: bool) -> None:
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
        if tensorboard:
            from tensorboardX import SummaryWriter

            self.tb = SummaryWriter(str(workdir), purge_step=restored_step + 1)

    def write(self, step: int, kind: str, values: dict) -> None:
        if self.f is None:
            return
        rec = {"step": step, "kind": kind, **{k: float(v) for k, v in values.items()}}
        self.f.write(json.dumps(rec) + "\n")
        self.f.flush()
        if self.tb is not None:
            for k, v in values.items():
                self.tb.add_scalar(f"{kind}/{k}", float(v), step)

    def close(self) -> None:
        if self.f is not None:
            self.f.close()
        if self.tb is not None:
            self.tb.close()


# ------------------------------------------------------------------ step metrics
class StepMetrics:
    """The train steps' metrics, kept on the device until `fetch` brings all of them to
    the host in one transfer (the one device sync of the steps in between), and the
    host's timing of those steps: how many, how long, and how long they waited for
    their input batches (`wait_for`)."""

    def __init__(self):
        self._pending: list[tuple[int, dict]] = []
        self._steps, self._wait, self._t0 = 0, 0.0, time.perf_counter()

    def wait_for(self, batch) -> None:
        """Block until `batch` is ready, counting the time as input wait."""
        t = time.perf_counter()
        jax.block_until_ready(batch)
        self._wait += time.perf_counter() - t

    def add(self, step: int, metrics: dict) -> None:
        """The (device) metrics of step `step` (counted from 1: the steps done once it
        has run)."""
        self._pending.append((step, metrics))
        self._steps += 1

    def fetch(self) -> list[tuple[int, dict]]:
        """[(step, metrics on the host)] of the steps added since the last fetch, in
        order ([] if none)."""
        if not self._pending:
            return []
        steps = [s for s, _ in self._pending]
        host = jax.device_get([m for _, m in self._pending])
        self._pending = []
        return list(zip(steps, host, strict=True))

    def lap(self) -> tuple[int, float, float]:
        """(steps added, seconds, seconds waiting for input) since the last lap (or the
        start), and start the next lap now."""
        now = time.perf_counter()
        out = (self._steps, now - self._t0, self._wait)
        self._steps, self._wait, self._t0 = 0, 0.0, now
        return out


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
        if not same_run(old, record):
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


@dataclasses.dataclass
class _Run:
    """What the steps of one training run share."""

    config: TrainConfig
    workdir: Path
    record: dict
    train: WalkData
    val: WalkData
    prior: np.ndarray
    load_seconds: float
    mngr: object
    log: _Log
    probe: Callable | None

    def __post_init__(self):
        self.eval_step = make_eval_step(self.config)
        self.eval_batch = make_batch_fn(self.config, train=False)


def _load_data(config: TrainConfig, data_dir: str | Path, max_scenes: int | None):
    """(train, val, label prior, seconds): the walks of both splits, replicated onto the
    devices, and the training split's label prior."""
    t0 = time.perf_counter()
    train = load_walk_data(data_dir, "train", config, max_scenes=max_scenes)
    val = load_walk_data(data_dir, "val", config, max_scenes=max_scenes)
    prior = label_prior(train, config)
    load_s = time.perf_counter() - t0
    replicated = NamedSharding(cluster.data_mesh(), PS())
    return jax.device_put(train, replicated), jax.device_put(val, replicated), prior, load_s


def _start_state(mngr, config: TrainConfig, record: dict) -> TrainState:
    """The latest checkpoint's state, or a fresh one; replicated onto the devices."""
    latest = mngr.latest_step()
    if latest is not None:
        state = restore_checkpoint(mngr, config, record, latest)
    else:
        state = init_state(config, jax.random.fold_in(jax.random.key(config.seed),
                                                      -1 & 0x7FFFFFFF))
    return jax.device_put(state, NamedSharding(cluster.data_mesh(), PS()))


def _validate(run: _Run, state: TrainState, step: int) -> dict:
    """Evaluate `state` on the validation frames (+ the probe's numbers) and log it."""
    out = evaluate(run.config, state, run.val, run.prior, run.eval_step, run.eval_batch)
    out.update(run.probe(state) if run.probe is not None else {})
    run.log.write(step, "val", out)
    return out


def _log_train(run: _Run, metrics: StepMetrics, step: int, bar) -> None:
    """The train log line of `step`: its own metrics (fetched here) and the frames/s and
    input-wait share of the steps since the last line."""
    last = _fetch_finite(run, metrics)[-1][1]
    steps, seconds, wait = metrics.lap()
    seconds = max(seconds, 1e-9)
    rate = steps * run.config.batch_frames / seconds
    run.log.write(step, "train", {**last, "frames_per_s": rate,
                                  "input_wait_frac": wait / seconds})
    if bar is not None:
        bar.set_postfix(loss=f"{float(last['loss']):.3f}", fps=f"{rate:.0f}")


def _fetch_finite(run: _Run, metrics: StepMetrics) -> list[tuple[int, dict]]:
    """`metrics.fetch()`, raising `TrainError` at the first step with a non-finite loss,
    gradient, parameter or update norm."""
    fetched = metrics.fetch()
    for step, m in fetched:
        bad = [k for k in _FINITE_KEYS if not math.isfinite(float(m[k]))]
        if bad:
            raise TrainError(f"non-finite {', '.join(bad)} at step {step} (loss "
                             f"{float(m['loss'])}); stopped; the last good checkpoint "
                             f"in {run.workdir / CKPT_DIR} is kept")
    return fetched


def _after_step(run: _Run, state: TrainState, metrics: StepMetrics, done: int, end: int,
                bar) -> None:
    """Log, evaluate and checkpoint after step `done` where the config says so. Each of
    them first fetches the metrics of the steps before it and checks them, so nothing
    is logged, evaluated or saved past a non-finite step."""
    cfg = run.config
    if done % cfg.log_every == 0 or done == end:
        _log_train(run, metrics, done, bar)
    if done % cfg.eval_every == 0 and done != cfg.steps:
        _fetch_finite(run, metrics)
        _validate(run, state, done)
    if done % cfg.checkpoint_every == 0 or done == end:
        _fetch_finite(run, metrics)
        save_checkpoint(run.mngr, state, run.record)
    if bar is not None:
        bar.update(1)


def _train_steps(run: _Run, state: TrainState, start: int, end: int, prefetch: int,
                 bar) -> TrainState:
    """Steps start+1 .. end. Batches are dispatched `prefetch` steps ahead, so one is
    always being made while the step runs (the data of step s is a function of
    (seed, s) only); the steps' metrics stay on the device until `_after_step` needs
    them."""
    cfg = run.config
    ndev = len(jax.devices())
    sharded = ndev > 1 and cfg.batch_frames % ndev == 0
    batch_fn = make_batch_fn(cfg, train=True, sharded=sharded)
    step_fn = make_train_step(cfg, sharded=sharded)
    metrics = StepMetrics()
    queue = collections.deque(batch_fn(run.train, step_key(cfg.seed, s))
                              for s in range(start, min(start + prefetch, end)))
    for s in range(start, end):
        batch = queue.popleft()
        metrics.wait_for(batch)
        state, m = step_fn(state, batch)
        if s + prefetch < end:
            queue.append(batch_fn(run.train, step_key(cfg.seed, s + prefetch)))
        metrics.add(s + 1, m)
        _after_step(run, state, metrics, s + 1, end, bar)
    return state


def _finish(run: _Run, state: TrainState, train_s: float, final: bool) -> dict:
    """The run's summary; once all steps are done (and `final`), also the final
    evaluation and workdir/final.json."""
    cfg = run.config
    summary = {"step": int(jax.device_get(state.step)), "steps": cfg.steps,
               "train_seconds": train_s, "load_seconds": run.load_seconds,
               "devices": len(jax.devices()), "processes": cluster.process_count(),
               "prior_logp": [float(x) for x in run.prior]}
    if final and summary["step"] >= cfg.steps:
        last_eval = _validate(run, state, summary["step"])
        summary["val"] = last_eval
        if "nll" in last_eval:
            summary["beats_prior"] = bool(last_eval["nll"] < last_eval["prior_nll"])
        if cluster.is_main():
            atomic_write_bytes(run.workdir / FINAL_FILE, _json(summary))
    return summary


def _finished_run(workdir: Path, config: TrainConfig, record: dict) -> dict | None:
    """The summary of a run in `workdir` that has trained all of `config.steps` and
    written final.json, with its last checkpoint's state and `already_trained` True;
    None when there is still something to do. So running a finished run again neither
    evaluates it again nor rewrites its summary (whose train_seconds would read 0). In
    one process only: a run of several processes goes through the loop (zero steps and
    the final evaluation), as every process must take the same path."""
    final = workdir / FINAL_FILE
    if cluster.process_count() > 1 or not final.is_file():
        return None
    summary = json.loads(final.read_text())
    if summary.get("step", -1) < config.steps or summary.get("steps") != config.steps:
        return None
    mngr = checkpoint_manager(workdir, config)
    try:
        if mngr.latest_step() != summary["step"]:
            return None
        state = _start_state(mngr, config, record)
    finally:
        mngr.close()
    return {**summary, "state": state, "already_trained": True}


def _progress_bar(config: TrainConfig, start: int):
    from tqdm.auto import tqdm

    return tqdm(total=config.steps, initial=start, desc=f"train {config.task}/{config.loss}",
                unit="step", dynamic_ncols=True)


def train_and_evaluate(config: TrainConfig, data_dir: str | Path, workdir: str | Path, *,
                       force: bool = False, progress: bool = True,
                       stop_after: int | None = None, tensorboard: bool = True,
                       max_scenes: int | None = None, prefetch: int = 2,
                       probe: Callable | None = None) -> dict:
    """Train `config` on the dataset at `data_dir`, checkpointing into `workdir`.

    Resumes from the latest checkpoint. stop_after: return after this many optimiser
    steps in total (for tests and time-boxed runs), without the final evaluation and
    final.json even when that is the last step (a later call without it makes them).
    probe: fn(state) -> dict of extra validation numbers recorded with every evaluation
    (`crjax.evaluate.run.val_probe`: the decoded val DF MAE; the CLI passes it).
    prefetch: batches in flight ahead of the step (>= 1; 2 keeps the step from ever
    waiting for its input on a 2-core CPU; results do not depend on it).
    The steps' metrics reach the host only at log lines, evaluations, checkpoints and
    the last step (a non-finite step is reported there, before anything is written).
    Returns the summary (the final one is also written to workdir/final.json; a run that
    has already finished returns that one with its state and `already_trained`, in one
    process without evaluating again).
    In a multi-process run (`crjax.cluster.join`) every process calls this with the same
    arguments; `TrainError` when another process is lost."""
    workdir = Path(workdir)
    if not (isinstance(prefetch, int) and prefetch >= 1):
        raise ValueError(f"prefetch must be a positive integer (got {prefetch!r})")
    try:
        return _train(config, data_dir, workdir, force=force, progress=progress,
                      stop_after=stop_after, tensorboard=tensorboard,
                      max_scenes=max_scenes, prefetch=prefetch, probe=probe)
    except Exception as e:
        if not cluster.lost_peer(e):
            raise
        raise TrainError(cluster.lost_message(
            e, f"the checkpoints in {workdir / CKPT_DIR} are kept")) from None


def _claim_workdir(workdir: Path, record: dict, data_dir, force: bool) -> None:
    """Check (and with `force` clear) the workdir and record the run and its data, on
    process 0; every process stops if that fails."""
    def claim():
        _check_workdir(workdir, record, force)
        atomic_write_bytes(workdir / TRAINED_ON_FILE,
                           _json({"data_dir": str(Path(data_dir).resolve())}))

    cluster.on_main(claim, TrainError)


def _train(config: TrainConfig, data_dir, workdir: Path, *, force, progress, stop_after,
           tensorboard, max_scenes, prefetch, probe) -> dict:
    record = run_record(config, data_dir)
    _claim_workdir(workdir, record, data_dir, force)
    if stop_after is None:
        done = _finished_run(workdir, config, record)
        if done is not None:
            return done
    train, val, prior, load_s = _load_data(config, data_dir, max_scenes)
    mngr = checkpoint_manager(workdir, config)
    state = _start_state(mngr, config, record)
    start = int(jax.device_get(state.step))
    main = cluster.is_main()
    run = _Run(config, workdir, record, train, val, prior, load_s, mngr,
               _Log(workdir, start, tensorboard, enabled=main), probe)
    end = config.steps if stop_after is None else min(config.steps, stop_after)
    bar = _progress_bar(config, start) if progress and main else None
    try:
        t0 = time.perf_counter()
        state = _train_steps(run, state, start, end, prefetch, bar)
        summary = _finish(run, state, time.perf_counter() - t0, final=stop_after is None)
    finally:
        if bar is not None:
            bar.close()
        run.log.close()
        mngr.close()
    summary["state"] = state
    return summary
