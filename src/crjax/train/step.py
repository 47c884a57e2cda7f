"""The learning-rate schedule, the train state and the pure, jitted train step.

    state = init_state(config, key)                        # TrainState pytree
    step_fn = make_train_step(config)                      # jit, donates the state
    state, metrics = step_fn(state, batch)

`batch` is a dict of arrays (see `crjax.train.data`): remote batches carry floor points
(pixel, heading, depth, label, collided, mask), egocentric ones a next action per frame,
supervised ones a dense floorplan target and mask per frame.
The compiled steps are built from the fields `STEP_FIELDS` alone; the learning-rate
schedule is an operand, so runs that differ in schedule, length, seed or
bookkeeping share one compilation (and compute what a program of their own would, bit
for bit).
The step logs the loss and the l2 norms of gradients, parameters and updates; the loop
stops with a clear error when any of them is non-finite.

The steps are memoised with `crjax.train.memo.cached` on `STEP_FIELDS`.
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct
from jax.flatten_util import ravel_pytree

from ..models import init_params, make_model
from ..models import losses as L
from .config import STEP_FIELDS, TrainConfig
from .memo import cached


# ------------------------------------------------------------------ schedule
def schedule_params(config: TrainConfig) -> np.ndarray:
    """The schedule of `config` as the (7,) float32 operand of the compiled steps:
    lr_init, half the rise, lr_end, half the fall, the warmup step and the lengths of
    the rise and the fall (at least 1). The halves are computed in Python floats, as
    the schedule always was, so a step given them computes the same lr bit for bit."""
    total, warm = config.steps, max(config.warmup_steps, 0)
    a, b, c = config.lr_init, config.lr_peak, config.lr_end
    return np.array([a, (b - a) * 0.5, c, (b - c) * 0.5, warm, max(warm, 1),
                     max(total - warm, 1)], np.float32)


def _lr(step, p):
    """lr at `step` of the schedule `p` (`schedule_params`; traced or constant)."""
    a, rise_half, c, fall_half, warm, rise_len, fall_len = (p[i] for i in range(7))
    s = jnp.asarray(step, jnp.float32)
    up = jnp.clip(s / rise_len, 0.0, 1.0)
    down = jnp.clip((s - warm) / fall_len, 0.0, 1.0)
    rise = a + rise_half * (1.0 - jnp.cos(jnp.pi * up))
    fall = c + fall_half * (1.0 + jnp.cos(jnp.pi * down))
    return jnp.where(s < warm, rise, fall)


def schedule(config: TrainConfig):
    """lr(step): `lr_init` rising along a half cosine to `lr_peak` at `warmup_frac` of
    training, then a half cosine down to `lr_end` at the last step (the paper: 2e-5,
    2e-4 at 30 %, 1e-5)."""
    p = jnp.asarray(schedule_params(config))
    return lambda step: _lr(step, p)


def _adam(grad_clip: float, lr) -> optax.GradientTransformation:
    """Adam with the learning rate `lr(count)`, after an optional global-norm clip."""
    parts = [optax.clip_by_global_norm(grad_clip)] if grad_clip > 0 else []
    return optax.chain(*parts, optax.adam(lr))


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
    # the optimiser state's structure and initial values do not depend on the schedule
    opt_state = _adam(config.grad_clip, lambda count: 0.0).init(params)
    return TrainState(step=jnp.zeros((), jnp.int32), params=params,
                      batch_stats=batch_stats, opt_state=opt_state)


def init_state(config: TrainConfig, key: jax.Array) -> TrainState:
    """A fresh state: parameters from `key` (`crjax.models.init_params`), Adam moments
    at zero. One compiled program per `STEP_FIELDS` (bit-identical to the eager init,
    checked on every model kind at the default and the suite's XLA flags; a repeated
    init takes milliseconds instead of 0.2-2.8 s)."""
    return _init_program(config)(key)


@cached(fields=STEP_FIELDS)
def _init_program(config: TrainConfig):
    return jax.jit(lambda key: _init(config, key))


@cached(fields=STEP_FIELDS)
def abstract_state(config: TrainConfig) -> TrainState:
    """Shapes and dtypes of `init_state` without computing it (for restoring); memoised,
    as tracing the model's init takes ~0.5 s and every load of a run needs it."""
    return jax.eval_shape(_init_program(config), jax.random.key(0))


def param_count(params) -> int:
    return int(sum(x.size for x in jax.tree.leaves(params)))


# ------------------------------------------------------------------ losses
def apply_model(config: TrainConfig, model, variables, batch: dict, train: bool):
    """Model outputs for `batch`; returns (outputs, new batch_stats or None)."""
    if config.task == "remote":
        args = (batch["image"], batch["pixel"], batch["heading"], batch["depth"])
    elif "echo" in batch:
        args = (batch["image"], batch["echo"])
    else:
        args = (batch["image"],)
    if train and "batch_stats" in variables:
        out, upd = model.apply(variables, *args, train=True, mutable=["batch_stats"])
        return out, upd["batch_stats"]
    return model.apply(variables, *args, train=train), None


def task_loss(config: TrainConfig, out: dict, batch: dict, denom=None):
    """(mean loss over valid samples, number of valid samples) for the config's loss;
    with `denom`, the sum over the valid samples divided by it (`crjax.models.losses`)."""
    if config.task == "supervised":  # one sample per grid cell
        return L.floorplan_bce(out["floorplan_logits"], batch["target"], batch["mask"], denom)
    if config.task == "depth":  # one sample per pixel
        return L.depth_l1(out["log_depth"], batch["depth"], batch["mask"], denom)
    if config.task == "egocentric":  # pick the output of the frame's next action
        a = batch["action"]
        logits = jnp.take_along_axis(out["logits"], a[:, None, None], axis=1)[:, 0]
        reg = jnp.take_along_axis(out["regression"], a[:, None], axis=1)[:, 0]
    else:
        logits, reg = out["logits"], out["regression"]
    label, mask = batch["label"], batch["mask"]
    if config.loss == "classification":
        return L.classification_nll(logits, label, mask, denom)
    if config.loss == "regression_l1":
        return L.regression_l1(reg, label, mask, denom)
    if config.loss == "regression_l2":
        return L.regression_l2(reg, label, mask, denom)
    if config.loss == "free_space":
        return L.free_space_bce(out["free_logit"], batch["collided"], batch["free_mask"], denom)
    raise ValueError(f"unknown loss {config.loss!r}")


def _norm(tree) -> jax.Array:
    return optax.global_norm(tree)


@cached
def make_train_step(config: TrainConfig, *, sharded: bool = False):
    """`train_step(state, batch) -> (state, metrics)`: the compiled `train_program` of
    the config, shared by every config of the same `STEP_FIELDS`, given this config's
    `schedule_params`. sharded: the batch is split over all devices (`make_batch_fn(...,
    sharded=True)`). When they belong to several processes, each device takes the
    gradient of its part and they are summed in one all-reduce of one flat buffer
    (`train_program(flat=True)`); in one process XLA partitions the step as it is, whose
    sum per parameter tensor costs nothing there (the flat form's step was 1.09-1.11x
    slower in one process of 2 host devices, three runs alternating both forms, on the
    default and SSE4.2 instruction sets of a 2-core AMD EPYC).

    metrics: loss, count (valid samples), lr, grad_norm, param_norm, update_norm (all
    () float32)."""
    from crjax.cluster import process_count

    program = train_program(config, flat=sharded and process_count() > 1)
    sched = jnp.asarray(schedule_params(config))

    def train_step(state: TrainState, batch: dict):
        return program(state, batch, sched)

    return train_step


def _grads(config: TrainConfig, model, unravel, batch_stats, axis: str | None = None):
    """fn(params, batch) -> (loss, count, gradient, new batch_stats or None): the
    config's loss, the mean over the batch's valid samples, and its gradient, for
    parameters in any form `unravel` turns into the model's tree (the tree itself, or
    one flat vector with `axis`). With
    `axis` (inside `shard_map`, the batch split over that mesh axis), each device divides
    the sum over its part by the count of the whole batch, so the samples get the same
    weights as one device would give them, and the devices' gradients are summed in one
    all-reduce of one buffer, the flat gradient. (XLA's own partitioning of the step
    sums each parameter's gradient in a buffer of its own, which costs a round trip
    each between processes: 90 buffers took 126 ms against 6 ms for one of the same
    size, two processes on one 2-core machine.)"""
    def grads(flat, batch: dict):
        def loss_fn(flat_params):
            variables = {"params": unravel(flat_params)}
            if batch_stats:
                variables["batch_stats"] = batch_stats
            out, new_bs = apply_model(config, model, variables, batch, train=True)
            loss, count = task_loss(config, out, batch)
            if axis is not None:
                count = jax.lax.psum(jax.lax.stop_gradient(count), axis)
                loss, _ = task_loss(config, out, batch, denom=jnp.maximum(count, 1.0))
            return loss, (count, new_bs)

        if axis is not None:  # this device's own gradient, not JAX's implicit sum
            flat = jax.lax.pcast(flat, axis, to="varying")
        (loss, (count, new_bs)), g = jax.value_and_grad(loss_fn, has_aux=True)(flat)
        if axis is not None:
            # the barrier keeps XLA from splitting the sum back into one per parameter
            both = jax.lax.optimization_barrier(jnp.concatenate([g, loss[None]]))
            both = jax.lax.psum(both, axis)
            g, loss = both[:-1], both[-1]
        return loss, count.astype(jnp.float32), g, new_bs

    return grads


def _data_parallel(grads, mesh):
    """`grads` (made with axis "data", for a model without BatchNorm) on each device's
    part of the batch."""
    from jax.sharding import PartitionSpec as PS

    return jax.shard_map(grads, mesh=mesh, in_specs=(PS(), PS("data")),
                         out_specs=(PS(), PS(), PS(), None))


@cached(fields=STEP_FIELDS)
def train_program(config: TrainConfig, *, flat: bool = False):
    """The jitted `(state, batch, schedule_params) -> (state, metrics)`, the state
    donated. One compilation per `STEP_FIELDS` and batch shapes. flat (and a model
    without BatchNorm, whose statistics span the whole batch): the batch is split over
    `cluster.data_mesh()` and the gradient summed over its devices explicitly, as one
    flat vector (`_grads`, `_data_parallel`); else XLA partitions the step as the batch
    is sharded."""
    model = make_model(config.model_config())

    def train_step(state: TrainState, batch: dict, sched: jax.Array):
        if flat and not state.batch_stats:
            from crjax.cluster import data_mesh

            params, unravel = ravel_pytree(state.params)  # one flat vector
            grads = _data_parallel(_grads(config, model, unravel, {}, axis="data"),
                                   data_mesh())
        else:  # the parameters' own tree
            params, unravel = state.params, lambda p: p
            grads = _grads(config, model, unravel, state.batch_stats)
        loss, count, g, new_bs = grads(params, batch)
        grads = unravel(g)
        tx = _adam(config.grad_clip, lambda count: _lr(count, sched))
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        metrics = {"loss": loss, "count": count,
                   "lr": _lr(state.step, sched), "grad_norm": _norm(grads),
                   "param_norm": _norm(params), "update_norm": _norm(updates)}
        new = TrainState(step=state.step + 1, params=params,
                         batch_stats=new_bs if new_bs is not None else state.batch_stats,
                         opt_state=opt_state)
        return new, metrics

    return jax.jit(train_step, donate_argnums=0)


@cached(fields=STEP_FIELDS)
def make_eval_step(config: TrainConfig):
    """`eval_step(state, batch) -> dict(loss_sum, count, nll_sum, prior_nll_sum)`:
    sums over the valid samples of `batch` (no augmentation, no state change).
    `batch["prior_logp"]` ((K,) log label frequencies) gives the prior's NLL on the
    same samples (classification only; the supervised task gives the loss alone).
    Compiled once per `STEP_FIELDS`."""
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
