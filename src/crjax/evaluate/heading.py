"""How much a remote classification run takes from the heading it is conditioned on, and
how much of it the paper's decoding keeps; how much an egocentric one takes from the
next action.

    r = heading_information(workdir, data_dir)
    r["nll_true"], r["nll_random"], r["gain"], r["samples"]
    a = action_information(workdir, data_dir)    # an egocentric classification run
    a["nll_true"], a["nll_other"], a["gain"]
    d = decode_rules(workdir, data_dir, frames=256)
    d["rules"]["paper"]["mae"], d["rules"]["mean over headings"]["mae"], d["zero_mae"]

The run's validation NLL (its fixed validation frames and points, exactly as training
evaluates them) once with the true headings of the collision-replay samples and once
with headings drawn uniformly at random for the same points. The difference (nats per
sample) is what the model has learned from the heading: 0 for a model that ignores it,
and the larger, the more the angle can change its decoded distance function. It is the
measurement behind the paper suite's "angle helps" statement (`crjax.report.paper_breakdown`).

`action_information` is the same measurement for an egocentric classification run,
whose outputs are one distribution per next action (turn left, forward, turn right):
the validation NLL read at each frame's true next action and at each of the other two
(the mean of both). A model that predicts the same distribution whatever it does next
(one that hears how far the nearest surface is but not where) has gain 0.

`decode_rules` decodes the run's per-heading distributions on `frames` val and test
frames two ways, each with its own epsilon chosen on val (`decode.choose_epsilon` over
`calibrate.EPS_CANDIDATES`, as calibration chooses it): "paper", the DF is
the first t at which the max over headings of the cumulative P reaches epsilon
(`decode.df_from_distribution`, what `crjax eval` reports), and "mean over headings",
the headings' distributions averaged first and then the same rule (what a model
without the angle input is decoded from). Test DF MAE over covered points.
"""
from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

HEADING_KEY = 0x4EAD  # folds the batch key into the random headings' key
RULES = {"paper": lambda p: p, "mean over headings": lambda p: p.mean(-2, keepdims=True)}


def random_headings(batch_fn):
    """batch_fn with every point's heading replaced by one uniform in [-pi, pi)."""

    def fn(data, key):
        b = dict(batch_fn(data, key))
        k = jax.random.fold_in(key, HEADING_KEY)
        b["heading"] = jax.random.uniform(k, b["heading"].shape, minval=-jnp.pi,
                                          maxval=jnp.pi)
        return b

    return fn


def _val_nlls(workdir, data_dir, task: str, what: str, variants) -> tuple:
    """(config, state, [evaluate result of each variant]) of the `task` classification
    run in `workdir` on the val split of `data_dir`: its validation NLL with the batches
    of `variant(base batch_fn)` for each of `variants`. `EvalError` naming `what` for
    any other kind of run."""
    from ..train.data import load_walk_data, make_batch_fn
    from ..train.loop import evaluate
    from . import runs
    from .runs import EvalError

    config, state, _ = runs.load_run(workdir)
    if config.task != task or config.loss != "classification":
        article = "an" if task[0] in "aeiou" else "a"
        raise EvalError(f"{workdir}: {what} needs {article} {task} classification run (this "
                        f"one is {config.task} / {config.loss})")
    val = load_walk_data(data_dir, "val", config)
    prior = jnp.zeros((config.replay_config().cap + 1,), jnp.float32)  # unused here
    base = make_batch_fn(config, train=False)
    return config, state, [evaluate(config, state, val, prior, batch_fn=v(base))
                           for v in variants]


def heading_information(workdir: str | Path, data_dir: str | Path) -> dict:
    """{"nll_true", "nll_random", "gain" (= random - true), "samples", "use_angle",
    "step"} of the remote classification run in `workdir` on the val split of
    `data_dir`. `EvalError` for any other kind of run."""
    config, state, (true, rand) = _val_nlls(workdir, data_dir, "remote", "heading information",
                                            (lambda b: b, random_headings))
    return {"nll_true": true["nll"], "nll_random": rand["nll"],
            "gain": rand["nll"] - true["nll"], "samples": true["samples"],
            "use_angle": bool(config.model_config().use_angle), "step": int(state.step)}


def other_action(batch_fn, shift: int):
    """batch_fn with every frame's next action replaced by the one `shift` places on
    (mod 3): its distribution is then scored against the true action's label."""

    def fn(data, key):
        b = dict(batch_fn(data, key))
        b["action"] = (b["action"] + shift) % 3
        return b

    return fn


def action_information(workdir: str | Path, data_dir: str | Path) -> dict:
    """{"nll_true", "nll_other" (the mean over the other two actions), "gain" (= other -
    true), "samples", "step"} of the egocentric classification run in `workdir` on the
    val split of `data_dir` (module docstring). `EvalError` for any other kind of run."""
    _, state, nll = _val_nlls(workdir, data_dir, "egocentric", "action information",
                              [lambda b, k=k: other_action(b, k) for k in (0, 1, 2)])
    other = 0.5 * (nll[1]["nll"] + nll[2]["nll"])
    return {"nll_true": nll[0]["nll"], "nll_other": other, "gain": other - nll[0]["nll"],
            "samples": nll[0]["samples"], "step": int(state.step)}


def _split_probs(workdir, data_dir, split, frames, grid, headings, seed) -> dict:
    from .frames import eval_frames, load_split_data
    from .predict import predict_remote

    f = eval_frames(load_split_data(data_dir, split).shape, frames, seed, split)
    return predict_remote(workdir, data_dir, f, split=split, grid=grid, headings=headings,
                          calibrate=True)


def _errors(probs, eps, pred: dict) -> tuple[float, dict]:
    """(MAE over the covered points of every frame, per_frame {"abs_err": the sum of
    each frame's errors, "count": its covered points}) of the DF decoded from probs."""
    from .decode import df_from_distribution

    df = np.asarray(df_from_distribution(probs, float(eps)))
    err = np.abs(df - pred["gt"])[:, pred["covered"]]
    return float(err.mean()), {"abs_err": err.sum(1).astype(float).tolist(),
                               "count": [int(err.shape[1])] * int(err.shape[0])}


def decode_rules(workdir: str | Path, data_dir: str | Path, *, frames: int = 256,
                 grid: int = 32, headings: int = 8, seed: int = 0) -> dict:
    """{"rules": {rule: {"epsilon", "val_mae", "mae", "per_frame": {"abs_err", "count"}
    of the test frames (`_errors`)}}, "chosen" (the rule of the lowest val_mae),
    "zero_mae", "frames", "grid", "headings" (used), "seed", "step"} of the remote
    classification run in `workdir` (module docstring); `EvalError` for other runs."""
    from .calibrate import EPS_CANDIDATES
    from .decode import choose_epsilon
    from .runs import EvalError

    val = _split_probs(workdir, data_dir, "val", frames, grid, headings, seed)
    test = _split_probs(workdir, data_dir, "test", frames, grid, headings, seed)
    if val["probs"] is None:
        raise EvalError(f"{workdir}: decoding rules need a classification run")
    mask = np.broadcast_to(val["covered"], val["gt"].shape)
    rules = {}
    for name, reduce in RULES.items():
        _, maes = choose_epsilon(reduce(val["probs"]), val["gt"], mask, EPS_CANDIDATES)
        eps = EPS_CANDIDATES[int(np.argmin(maes))]  # the candidate, not its float32 image
        mae, per_frame = _errors(reduce(test["probs"]), eps, test)
        rules[name] = {"epsilon": eps, "val_mae": float(np.min(maes)), "mae": mae,
                       "per_frame": per_frame}
    return {"rules": rules, "chosen": min(rules, key=lambda r: rules[r]["val_mae"]),
            "zero_mae": float(test["gt"][:, test["covered"]].mean()),
            "frames": int(len(test["frames"])), "grid": int(grid),
            "headings": int(test["probs"].shape[-2]), "seed": int(seed),
            "step": int(test["step"])}
