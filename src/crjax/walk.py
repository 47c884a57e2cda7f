"""Policies and parallel rollouts: `lax.scan` over time for one walk, vmap over walks and
scenes, the batch axis sharded over all local devices.

    import jax
    from crjax import walk
    from crjax.scene import procedural, stack_scenes
    scenes = stack_scenes(procedural.procedural_scenes("train", 4))
    traj = walk.rollout(jax.random.key(0), scenes, walk.WalkConfig(steps=500))
    traj.pose.shape  # (4 scenes, 10 walks, 500 steps, 3)

Walk keys are `fold_in(fold_in(key, scene_id), walk_id)`, so walk i of scene s is the same
whatever the batch it runs in.
"""
from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .config import FORWARD, TURN_AROUND, WalkConfig, AgentConfig, CameraConfig  # noqa: F401
from .dynamics import (StepSpec, WalkParams, WalkState, draw_step, is_free, step_spec, step_with,
                       walk_params)
from .scene.core import Scene, SceneError

Policy = Callable[[jax.Array, WalkState, WalkParams], jax.Array]
"""A policy is a pure function `(u, state, params) -> action` where `u` holds
`policy.num_uniforms` (default 1) uniform numbers in [0, 1) drawn for this step (drawn in
bulk per walk, which is much faster than a key per step)."""


def random_walk(u: jax.Array, state: WalkState, params: WalkParams) -> jax.Array:
    """Forward / left / right with `params.probs`; turn around right after a collision."""
    c = jnp.cumsum(params.probs)
    a = (u[0] >= c[0]).astype(jnp.int32) + (u[0] >= c[1]).astype(jnp.int32)
    return jnp.where(state.collided, TURN_AROUND, a).astype(jnp.int32)


random_walk.num_uniforms = 1


@struct.dataclass
class Trajectory:
    """Walks of T steps (leading batch axes: scenes, walks).

    pose, est_pose: (..., T, 3) true and estimated (x, y, yaw) at the start of each step,
        i.e. where frame t is seen. action: (..., T) int32. collided: (..., T) bool, the
        step's motion was stopped by an obstacle. final_pose, final_est_pose: (..., 3)
        after the last step. rgb (..., T, H, W, 3) uint8 and depth (..., T, H, W) float32
        only when rendering was asked for (else None).
    """

    pose: jax.Array
    est_pose: jax.Array
    action: jax.Array
    collided: jax.Array
    final_pose: jax.Array
    final_est_pose: jax.Array
    rgb: jax.Array | None = None
    depth: jax.Array | None = None


def sample_start(key: jax.Array, scene: Scene, radius: jax.Array) -> jax.Array:
    """A random collision-free pose (3,) in the scene's largest navigable component."""
    k_cell, k_jit, k_yaw = jax.random.split(key, 3)
    ok = scene.reachable.reshape(-1)
    cdf = jnp.cumsum(ok.astype(jnp.float32))
    u = jax.random.uniform(k_cell) * cdf[-1]
    idx = jnp.clip(jnp.searchsorted(cdf, u, side="right"), 0, ok.size - 1)
    w = scene.height.shape[-1]
    centre = scene.origin + (jnp.stack([idx % w, idx // w]).astype(jnp.float32) + 0.5) * scene.cell
    jittered = centre + (jax.random.uniform(k_jit, (2,)) - 0.5) * scene.cell
    xy = jnp.where(is_free(scene, jittered, radius), jittered, centre)
    yaw = jax.random.uniform(k_yaw, (), minval=-jnp.pi, maxval=jnp.pi)
    return jnp.concatenate([xy, yaw[None]])


def walk_one(key: jax.Array, scene: Scene, params: WalkParams, spec: StepSpec, steps: int,
             policy: Policy, start_pose: jax.Array | None = None) -> Trajectory:
    """One walk of `steps` steps in one scene (no images)."""
    key_start, key_policy, key_noise = jax.random.split(key, 3)
    pose0 = sample_start(key_start, scene, params.radius) if start_pose is None else start_pose
    state = WalkState(pose=pose0, est_pose=pose0, collided=jnp.array(False), t=jnp.int32(0))
    u_policy = jax.random.uniform(key_policy, (steps, getattr(policy, "num_uniforms", 1)))
    rand = draw_step(key_noise, spec, (steps,))

    def body(state, xs):
        u, r = xs
        action = policy(u, state, params)
        new, info = step_with(r, scene, state, action, params, spec)
        return new, (state.pose, state.est_pose, action, info["collided"])

    final, (pose, est, action, coll) = jax.lax.scan(body, state, (u_policy, rand))
    return Trajectory(pose=pose, est_pose=est, action=action, collided=coll,
                      final_pose=final.pose, final_est_pose=final.est_pose)


def walk_keys(key: jax.Array, scene_ids: jax.Array, walk_ids: jax.Array) -> jax.Array:
    """(S, N) per-walk keys fold_in(fold_in(key, scene_id), walk_id)."""
    per_scene = jax.vmap(lambda s: jax.random.fold_in(key, s))(scene_ids)
    return jax.vmap(lambda ks: jax.vmap(lambda w: jax.random.fold_in(ks, w))(walk_ids))(per_scene)


@functools.lru_cache(maxsize=32)
def _compiled(config: WalkConfig, policy: Policy, with_start: bool):
    spec = step_spec(config)
    steps = config.steps
    renderer = None
    if config.render:
        from .render import make_renderer

        renderer = make_renderer(config.camera)

    def run(key, scenes, params, scene_ids, walk_ids, start_poses):
        keys = walk_keys(key, scene_ids, walk_ids)

        def per_scene(scene, ks, starts):
            def per_walk(k, s):
                return walk_one(k, scene, params, spec, steps, policy, s if with_start else None)

            traj = jax.vmap(per_walk)(ks, starts)
            if renderer is not None:
                out = jax.vmap(jax.vmap(lambda p: renderer(scene, p)))(traj.pose)
                traj = traj.replace(rgb=out.rgb, depth=out.depth)
            return traj

        return jax.vmap(per_scene)(scenes, keys, start_poses)

    return jax.jit(run)


def _batch_sharding(s: int, n: int):
    devs = jax.local_devices()
    if len(devs) == 1:
        return None, None
    mesh = Mesh(np.array(devs), ("batch",))
    if s % len(devs) == 0:
        return NamedSharding(mesh, PartitionSpec("batch")), NamedSharding(mesh, PartitionSpec("batch"))
    if n % len(devs) == 0:
        return NamedSharding(mesh, PartitionSpec()), NamedSharding(mesh, PartitionSpec(None, "batch"))
    return None, None


def rollout(key: jax.Array, scenes: Scene, config: WalkConfig = WalkConfig(), *,
            policy: Policy = random_walk, params: WalkParams | None = None,
            scene_ids=None, walk_ids=None, start_poses=None) -> Trajectory:
    """Run `config.walks_per_scene` walks of `config.steps` steps in every scene.

    key: typed PRNG key (`jax.random.key`). scenes: a `Scene` stacked along a leading
    axis (S scenes) or a single scene (then the output has no scene axis).
    scene_ids: (S,) ints folded into the key per scene (default 0..S-1; pass the scene
    seeds so a scene's walks do not depend on which batch it is in).
    walk_ids: (N,) ints per walk (default 0..walks_per_scene-1).
    start_poses: optional (S, N, 3) start poses (default: random, collision-free, in the
    largest navigable component). policy: a pure `(key, state, params) -> action`.
    Returns a `Trajectory` with leading axes (S, N).
    """
    single = scenes.height.ndim == 2
    if single:
        scenes = jax.tree.map(lambda x: x[None], scenes)
        if start_poses is not None:
            start_poses = jnp.asarray(start_poses)[None]
    s = scenes.height.shape[0]
    if not isinstance(scenes.reachable, jax.core.Tracer):
        empty = ~np.asarray(jnp.any(scenes.reachable, axis=(-2, -1)))
        if empty.any():
            raise SceneError(f"no free start position in scene(s) {np.flatnonzero(empty).tolist()}")
    scene_ids = jnp.arange(s) if scene_ids is None else jnp.asarray(scene_ids)
    walk_ids = jnp.arange(config.walks_per_scene) if walk_ids is None else jnp.asarray(walk_ids)
    if scene_ids.shape != (s,):
        raise ValueError(f"scene_ids must have shape ({s},), got {scene_ids.shape}")
    n = walk_ids.shape[0]
    with_start = start_poses is not None
    if with_start:
        start_poses = jnp.asarray(start_poses, jnp.float32)
        if start_poses.shape != (s, n, 3):
            raise ValueError(f"start_poses must have shape ({s}, {n}, 3), got {start_poses.shape}")
    else:
        start_poses = jnp.zeros((s, n, 3), jnp.float32)
    params = walk_params(config) if params is None else params
    sh_scene, sh_walk = _batch_sharding(s, n)
    if sh_scene is not None:
        scenes = jax.device_put(scenes, sh_scene)
        start_poses = jax.device_put(start_poses, sh_walk)
    out = _compiled(config, policy, with_start)(key, scenes, params, scene_ids, walk_ids, start_poses)
    if single:
        out = jax.tree.map(lambda x: x[0], out)
    return out
