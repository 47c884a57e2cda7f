"""A trained run on disk, as the evaluations see it: `load_run` (its config, the latest
checkpoint's state and its run record), `run_variables` (the model variables of a
state), the run's eval directory (`EVAL_DIR`, `CALIBRATION_FILE`) and `write_json`, the
atomic JSON writer of what is stored there; `EvalError` and the argument checks every
evaluation shares (`check_split`, `check_positive`).

Callers look `load_run` up on this module when they run (`runs.load_run(...)`), so a
test can replace it in one place."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ..atomic import atomic_write_bytes

EVAL_DIR = "eval"
"""The run's subdirectory evaluations write to (workdir/eval)."""
CALIBRATION_FILE = "calibration.json"
"""The stored validation choices, in EVAL_DIR."""
SPLITS = ("train", "val", "test")


class EvalError(ValueError):
    """An evaluation cannot run: no run or no checkpoint in the workdir, a bad split, a
    grid that does not match a supervised model's output."""


def load_run(workdir):
    """(TrainConfig, TrainState, record) of the latest checkpoint of the run in `workdir`
    (record: the run's {"config", "dataset_fingerprint"} from workdir/config.json); the
    state is restored once and kept while unchanged (`RECENT_RUNS`).
    `EvalError` if the directory holds no run or no checkpoint; `TrainError` if the
    checkpoint is unreadable or belongs to another run."""
    import jax

    from ..config import ConfigError
    from ..train.config import TrainConfig
    from ..train.loop import CKPT_DIR, CONFIG_FILE, checkpoint_manager, restore_checkpoint

    workdir = Path(workdir)
    cfg_file = workdir / CONFIG_FILE
    if not cfg_file.is_file():
        raise EvalError(f"{workdir} holds no crjax training run (no {CONFIG_FILE})")
    try:
        record = json.loads(cfg_file.read_text())
        config = TrainConfig.from_dict(record["config"])
    except (json.JSONDecodeError, KeyError, TypeError, ConfigError) as e:
        raise EvalError(f"{cfg_file} is not a crjax run record: {e}") from None
    ckpt = workdir / CKPT_DIR
    if not ckpt.is_dir() or not any(p.name.isdigit() for p in ckpt.iterdir()):
        raise EvalError(f"{workdir} holds no checkpoint yet (train first)")
    mngr = checkpoint_manager(workdir, config)
    try:
        step = mngr.latest_step()
        if step is None:
            raise EvalError(f"{workdir} holds no checkpoint yet (train first)")
        key = (str(workdir.resolve()), step, json.dumps(record, sort_keys=True),
               _files_of(Path(mngr.directory) / str(step)))
        state = _RECENT.pop(key, None)
        if state is None or any(x.is_deleted() for x in jax.tree.leaves(state)):
            state = restore_checkpoint(mngr, config, record, step)
    finally:
        mngr.close()
    _RECENT[key] = state
    while len(_RECENT) > RECENT_RUNS:
        del _RECENT[next(iter(_RECENT))]
    return config, state, record


RECENT_RUNS = 2
"""How many restored states `load_run` keeps (the most recently loaded), so that the
evaluations of one run (calibration, test metrics, breakdown, figures) restore its
checkpoint once. A kept state is reused only while its run record and every file of its
checkpoint (path, size, modification time, inode) are unchanged and none of its arrays
was deleted (donated to a train step)."""
_RECENT: dict = {}


def _files_of(step_dir: Path) -> tuple:
    """(relative path, size, mtime_ns, inode) of every file under `step_dir`, sorted."""
    out = []
    for root, _, files in os.walk(step_dir):
        for name in files:
            st = os.stat(os.path.join(root, name))
            out.append((os.path.relpath(os.path.join(root, name), step_dir), st.st_size,
                        st.st_mtime_ns, st.st_ino))
    return tuple(sorted(out))


def run_variables(state) -> dict:
    """The model variables of a `TrainState`: {"params"} and, for models with BatchNorm,
    "batch_stats"."""
    v = {"params": state.params}
    if state.batch_stats:
        v["batch_stats"] = state.batch_stats
    return v


def check_split(split: str) -> None:
    """`EvalError` unless `split` is one of train, val, test."""
    if split not in SPLITS:
        raise EvalError(f"unknown split {split!r}; expected train, val or test")


def check_positive(**values) -> None:
    """`EvalError` naming the first of `values` (name=value) that is not a positive
    integer."""
    for name, v in values.items():
        if not (isinstance(v, (int, np.integer)) and v >= 1):
            raise EvalError(f"{name} must be a positive integer (got {v!r})")


def _clean(x):
    """JSON-safe copy: NaN / inf -> None, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def write_json(path: Path, obj) -> None:
    """Write `obj` to `path` (parents made) atomically as indented, key-sorted JSON, NaN
    and infinities as null and numpy scalars as Python numbers."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(_clean(obj), indent=1, sort_keys=True) + "\n").encode())
