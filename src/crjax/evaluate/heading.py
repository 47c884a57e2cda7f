"""How much a remote classification run takes from the heading it is conditioned on.

    r = heading_information(workdir, data_dir)
    r["nll_true"], r["nll_random"], r["gain"], r["samples"]

The run's validation NLL (its fixed validation frames and points, exactly as training
evaluates them) once with the true headings of the collision-replay samples and once
with headings drawn uniformly at random for the same points. The difference (nats per
sample) is what the model has learned from the heading: 0 for a model that ignores it,
and the larger, the more the angle can change its decoded distance function. It is the
measurement behind the paper suite's "angle helps" statement (`crjax.paper_breakdown`).
"""
from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp

HEADING_KEY = 0x4EAD  # folds the batch key into the random headings' key


def _random_headings(batch_fn):
    """batch_fn with every point's heading replaced by one uniform in [-pi, pi)."""

    def fn(data, key):
        b = dict(batch_fn(data, key))
        k = jax.random.fold_in(key, HEADING_KEY)
        b["heading"] = jax.random.uniform(k, b["heading"].shape, minval=-jnp.pi,
                                          maxval=jnp.pi)
        return b

    return fn


def heading_information(workdir: str | Path, data_dir: str | Path) -> dict:
    """{"nll_true", "nll_random", "gain" (= random - true), "samples", "use_angle",
    "step"} of the remote classification run in `workdir` on the val split of
    `data_dir`. `EvalError` for any other kind of run."""
    from ..train.data import load_walk_data, make_batch_fn
    from ..train.loop import evaluate
    from .run import EvalError, load_run

    config, state, _ = load_run(workdir)
    if config.task != "remote" or config.loss != "classification":
        raise EvalError(f"{workdir}: heading information needs a remote classification "
                        f"run (this one is {config.task} / {config.loss})")
    val = load_walk_data(data_dir, "val", config)
    prior = jnp.zeros((config.replay_config().cap + 1,), jnp.float32)  # unused here
    base = make_batch_fn(config, train=False)
    true = evaluate(config, state, val, prior, batch_fn=base)
    rand = evaluate(config, state, val, prior, batch_fn=_random_headings(base))
    return {"nll_true": true["nll"], "nll_random": rand["nll"],
            "gain": rand["nll"] - true["nll"], "samples": true["samples"],
            "use_angle": bool(config.model_config().use_angle), "step": int(state.step)}
