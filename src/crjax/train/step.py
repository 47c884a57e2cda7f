"""The learning-rate schedule, the train state and the pure, jitted train step.

    state = init_state(config, key)                        # TrainState pytree
    step_fn = make_train_step(config)                      # jit, donates the state
    state, metrics = step_fn(state, batch)

`batch` is a dict of arrays (see `crjax.train.data`): remote batches carry floor points
(pixel, heading, depth, label, collided, mask), egocentric ones a next action per frame,
supervised ones a dense floorplan target and mask per frame.
The step logs the loss and the l2 norms of gradients, parameters and updates; the loop
stops with a clear error when any of them is non-finite.

`cached` memoises factories of compiled functions (the train and eval steps, the batch
functions of `crjax.train.data`, the inference and scoring functions of
`crjax.evaluate`), so equal arguments share one compilation per process.
"""
from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from ..models import losses as L
from ..models import init_params, make_model
from .config import TrainConfig


# ------------------------------------------------------------------ schedule
def schedule(config: TrainConfig):
    """lr(step): `lr_init` rising along a half cosine to `lr_peak` at `warmup_frac` of
    training, then a half cosine down to `lr_end` at the last step (the paper: 2e-5,
    2e-4 at 30 %, 1e-5)."""
    total = config.steps
    warm = max(config.warmup_steps, 0)
    a, b, c = config.lr_init, config.lr_peak, config.lr_end

    def lr(step):
        s = jnp.asarray(step, jnp.float32)
        up = jnp.clip(s / max(warm, 1), 0.0, 1.0)
        down = jnp.clip((s - warm) / max(total - warm, 1), 0.0, 1.0)
        rise = a + (b - a) * 0.5 * (1.0 - jnp.cos(jnp.pi * up))
        fall = c + (b - c) * 0.5 * (1.0 + jnp.cos(jnp.pi * down))
        return jnp.where(s < warm, rise, fall)

    return lr


def optimizer(config: TrainConfig) -> optax.GradientTransformation:
    """Adam with `schedule(config)`, after an optional global-norm clip."""
    parts = [optax.clip_by_global_norm(config.grad_clip)] if config.grad_clip > 0 else []
    return optax.chain(*parts, optax.adam(schedule(config)))


# ------------------------------------------------------------------ state
@struct.dataclass
class TrainState:
    """step: () int32 optimiser steps done. params / batch_stats (empty dict without
    BatchNorm) / opt_state: pytrees of arrays. Everything a checkpoint holds."""

    step: jax.Array
    params: Any
    batch_stats: Any
    opt_state: Any


def example_inputs(config: TrainConfig, batch: int = 1) -> tuple:
    cam = config.camera
    img = jnp.zeros((batch, cam.height, cam.width, 3), jnp.uint8)
    if config.task == "remote":
        p = config.points_per_frame
        return (img, jnp.zeros((batch, p, 2), jnp.float32), jnp.zeros((batch, p), jnp.float32),
                jnp.ones((batch, p), jnp.float32))
    return (img,)


def _init(config: TrainConfig, key: jax.Array) -> TrainState:
    mc = config.model_config()
    variables = init_params(mc, key, (1, config.camera.height, config.camera.width, 3))
    params = variables["params"]
    batch_stats = variables.get("batch_stats", {})
    opt_state = optimizer(config).init(params)
    return TrainState(step=jnp.zeros((), jnp.int32), params=params,
                      batch_stats=batch_stats, opt_state=opt_state)


def cached(build):
    """Memoise a factory of compiled functions on its arguments, so calls with equal
    arguments in one process (resumes, tests, sweeps, evaluations) share one build and
    its compilations. A `TrainConfig` argument counts by its canonical `key()` (equal
    configs, not only the same object); every other argument, positional or keyword,
    must be hashable (ints, bools, frozen configs such as `CameraConfig`, functions by
    identity). Positional and keyword spellings of one call are distinct entries. The
    one memoiser of crjax's compiled functions (`crjax.train`, `crjax.evaluate`)."""
    cache: dict = {}

    @functools.wraps(build)
    def get(*args, **kw):
        k = (tuple(_cache_key(a) for a in args),
             tuple(sorted((name, _cache_key(v)) for name, v in kw.items())))
        if k not in cache:
            cache[k] = build(*args, **kw)
        return cache[k]

    return get


def _cache_key(x):
    return ("TrainConfig", x.key()) if isinstance(x, TrainConfig) else x


def init_state(config: TrainConfig, key: jax.Array) -> TrainState:
    """A fresh state: parameters from `key` (`crjax.models.init_params`), Adam moments
    at zero."""
    return _init(config, key)


@cached
def abstract_state(config: TrainConfig) -> TrainState:
    """Shapes and dtypes of `init_state` without computing it (for restoring); memoised,
    as tracing the model's init takes ~0.5 s and every load of a run needs it."""
    return jax.eval_shape(lambda k: _init(config, k), jax.random.key(0))


def param_count(params) -> int:
    return int(sum(x.size for x in jax.tree.leaves(params)))


# ------------------------------------------------------------------ losses
def apply_model(config: TrainConfig, model, variables, batch: dict, train: bool):
    """Model outputs for `batch`; returns (outputs, new batch_stats or None)."""
    if config.task == "remote":
        args = (batch["image"], batch["pixel"], batch["heading"], batch["depth"])
    else:
        args = (batch["image"],)
    if train and "batch_stats" in variables:
        out, upd = model.apply(variables, *args, train=True, mutable=["batch_stats"])
        return out, upd["batch_stats"]
    return model.apply(variables, *args, train=train), None


def task_loss(config: TrainConfig, out: dict, batch: dict):
    """(mean loss over valid samples, number of valid samples) for the config's loss."""
    if config.task == "supervised":  # one sample per grid cell
        return L.floorplan_bce(out["floorplan_logits"], batch["target"], batch["mask"])
    if config.task == "depth":  # one sample per pixel
        return L.depth_l1(out["log_depth"], batch["depth"], batch["mask"])
    if config.task == "egocentric":  # pick the output of the frame's next action
        a = batch["action"]
        logits = jnp.take_along_axis(out["logits"], a[:, None, None], axis=1)[:, 0]
        reg = jnp.take_along_axis(out["regression"], a[:, None], axis=1)[:, 0]
    else:
        logits, reg = out["logits"], out["regression"]
    label, mask = batch["label"], batch["mask"]
    if config.loss == "classification":
        return L.classification_nll(logits, label, mask)
    if config.loss == "regression_l1":
        return L.regression_l1(reg, label, mask)
    if config.loss == "regression_l2":
        return L.regression_l2(reg, label, mask)
    if config.loss == "free_space":
        return L.free_space_bce(out["free_logit"], batch["collided"], batch["free_mask"])
    raise ValueError(f"unknown loss {config.loss!r}")


def _norm(tree) -> jax.Array:
    return optax.global_norm(tree)


@cached
def make_train_step(config: TrainConfig):
    """`train_step(state, batch) -> (state, metrics)`, jitted with the state donated.

    metrics: loss, count (valid samples), lr, grad_norm, param_norm, update_norm (all
    () float32)."""
    model = make_model(config.model_config())
    tx = optimizer(config)
    lr_fn = schedule(config)

    def train_step(state: TrainState, batch: dict):
        def loss_fn(params):
            variables = {"params": params}
            if state.batch_stats:
                variables["batch_stats"] = state.batch_stats
            out, new_bs = apply_model(config, model, variables, batch, train=True)
            loss, count = task_loss(config, out, batch)
            return loss, (count, new_bs)

        (loss, (count, new_bs)), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        metrics = {"loss": loss, "count": count.astype(jnp.float32),
                   "lr": lr_fn(state.step), "grad_norm": _norm(grads),
                   "param_norm": _norm(params), "update_norm": _norm(updates)}
        new = TrainState(step=state.step + 1, params=params,
                         batch_stats=new_bs if new_bs is not None else state.batch_stats,
                         opt_state=opt_state)
        return new, metrics

    return jax.jit(train_step, donate_argnums=0)


@cached
def make_eval_step(config: TrainConfig):
    """`eval_step(state, batch) -> dict(loss_sum, count, nll_sum, prior_nll_sum)`:
    sums over the valid samples of `batch` (no augmentation, no state change).
    `batch["prior_logp"]` ((K,) log label frequencies) gives the prior's NLL on the
    same samples (classification only; the supervised task gives the loss alone)."""
    model = make_model(config.model_config())

    @jax.jit
    def eval_step(state: TrainState, batch: dict):
        variables = {"params": state.params}
        if state.batch_stats:
            variables["batch_stats"] = state.batch_stats
        out, _ = apply_model(config, model, variables, batch, train=False)
        loss, count = task_loss(config, out, batch)
        res = {"loss_sum": loss * count, "count": count.astype(jnp.float32)}
        if config.loss == "classification":
            if config.task == "egocentric":
                logits = jnp.take_along_axis(out["logits"], batch["action"][:, None, None],
                                             axis=1)[:, 0]
            else:
                logits = out["logits"]
            nll, n = L.classification_nll(logits, batch["label"], batch["mask"])
            lab = jnp.clip(batch["label"], 0, logits.shape[-1] - 1)
            pr = -batch["prior_logp"][lab]
            m = batch["mask"].astype(jnp.float32)
            res["nll_sum"] = nll * n
            res["prior_nll_sum"] = jnp.sum(pr * m)
        return res

    return eval_step
