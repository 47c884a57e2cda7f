"""XLA helpers of the renderer: in-bounds gathers and a materialisation barrier.

XLA:CPU recomputes a fused producer for every element of a broadcast or slice that reads
it, and drops `optimization_barrier` before fusion, so the renderer's stages are
materialised with `barrier` (an identity conditional on a data-dependent predicate, which
fusion cannot cross). Under vmap `barrier` stays one unbatched-looking identity (a
`custom_vmap` rule), so it adds no per-element work.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def take(x: jax.Array, idx) -> jax.Array:
    """x[idx] for indices known to be in bounds (no negative-index wrapping or clamping
    code around XLA's gather)."""
    return x.at[idx].get(mode="promise_in_bounds", wrap_negative_indices=False)


def identity_cond(tree):
    """`tree` unchanged, through a conditional whose predicate depends on the data
    (zeros instead where the first element of its first leaf is NaN), which XLA can
    neither fold nor fuse across."""
    leaf = jax.tree.leaves(tree)[0]
    pred = jnp.isnan(jnp.ravel(leaf)[0].astype(jnp.float32))
    return jax.lax.cond(pred, lambda t: jax.tree.map(jnp.zeros_like, t), lambda t: t, tree)


@jax.custom_batching.custom_vmap
def barrier(tree):
    """Identity that makes XLA materialise `tree` (fusion cannot cross a conditional with
    a data-dependent predicate; `optimization_barrier` is dropped before fusion on CPU).
    Stops XLA from recomputing costly producers for every element of broadcasts/slices."""
    return identity_cond(tree)


@barrier.def_vmap
def _barrier_vmap(axis_size, in_batched, tree):
    return barrier(tree), in_batched[0]
