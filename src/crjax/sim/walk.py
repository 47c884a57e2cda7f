"""Policies and parallel rollouts: one time loop over all walks of all scenes (the step
vmapped over walks), the walks split over all local devices.

    import jax
    from crjax import walk
    from crjax.scene import procedural, stack_scenes
    scenes = stack_scenes(procedural.procedural_scenes("train", 4))
    traj = walk.rollout(jax.random.key(0), scenes, walk.WalkConfig(steps=500))
    traj.pose.shape  # (4 scenes, 10 walks, 500 steps, 3)

Walk keys are `fold_in(fold_in(key, scene_id), walk_id)`, so walk i of scene s is the same
whatever the batch it runs in. One walk by hand, bit for bit the walk `rollout` runs:
`seed, state = walk.start(walk_key, scene, params)`, then `walk.step(seed, scene, state,
params, spec)` step after step (e.g. in a `lax.scan`).

Speed (CPU): the time loop runs over all walks of all scenes at once, walks as the minor
axis of every array (a `lax.scan` over a vmapped step). Each walk's randomness is drawn
inside the loop from a counter-based generator (`noise.step_words`: Threefry-2x32 of the
walk's seed and the step index, 4 words a step), so nothing is precomputed or stored per
step, and a walk's numbers depend on neither the batch nor the walk length. Collision
tests gather from one flat table of all scenes' packed clearance codes (`dynamics.Grid`,
built once per rollout for the walks' radius); the step's stages are
`dynamics.materialize`d so XLA computes each once (the step's 'cpu' form; on other
backends the 'plain' form leaves fusion to XLA: `dynamics.WALK_FORMS`, `default_form`,
chosen per rollout with `form=`). Records are written walk-major in
blocks of `OUT_BLOCK` steps. With several local devices the walks are split
over them (`shard_map`; on CPU start JAX with
XLA_FLAGS=--xla_force_host_platform_device_count=<cores>, see `crjax.bench.walk`).
"""
from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import Mesh, PartitionSpec

from crjax.config import TURN_AROUND, AgentConfig, CameraConfig, WalkConfig  # noqa: F401 (re-exported)
from crjax.scene.core import Scene, SceneError
from crjax.sim.dynamics import (
    Grid,
    StepSpec,
    WalkParams,
    WalkState,
    default_form,
    is_free,
    pack_clearance,
    stage,
    step_spec,
    step_with,
    walk_params,
)
from crjax.sim.noise import (
    rand_from_words,
    stack_rand,
    step_word_list,
    step_words,
    uniform_from_bits,
    walk_seed,
    words_per_step,
)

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


def sample_start(key: jax.Array, scene: Scene, radius: jax.Array,
                 grid: Grid | None = None) -> jax.Array:
    """A random collision-free pose (3,) in the scene's largest navigable component.
    grid: the scene's `dynamics.grid_of(scene, radius)` when the caller has it (else the
    clearance table is packed here)."""
    k_cell, k_jit, k_yaw = jax.random.split(key, 3)
    ok = scene.reachable.reshape(-1)
    cdf = jnp.cumsum(ok.astype(jnp.float32))
    u = jax.random.uniform(k_cell) * cdf[-1]
    idx = jnp.clip(jnp.searchsorted(cdf, u, side="right"), 0, ok.size - 1)
    w = scene.height.shape[-1]
    centre = scene.origin + (jnp.stack([idx % w, idx // w]).astype(jnp.float32) + 0.5) * scene.cell
    jittered = centre + (jax.random.uniform(k_jit, (2,)) - 0.5) * scene.cell
    xy = jnp.where(is_free(scene if grid is None else grid, jittered, radius), jittered, centre)
    yaw = jax.random.uniform(k_yaw, (), minval=-jnp.pi, maxval=jnp.pi)
    return jnp.concatenate([xy, yaw[None]])


def _num_uniforms(policy: Policy) -> int:
    return int(getattr(policy, "num_uniforms", 1))


_STATE_AXES = WalkState(pose=1, est_pose=1, collided=0, t=0)  # walks minor: pose (3, B)
OUT_BLOCK = 16  # steps per block of recorded poses (see `_walks`)
MIN_WALKS_PER_DEVICE = 64  # smaller batches run on one device (splitting costs more)


def _walks(seeds: jax.Array, pose0: jax.Array, base: jax.Array, origin: jax.Array,
           half: jax.Array, table: jax.Array, shape: tuple[int, int], params: WalkParams,
           spec: StepSpec, steps: int, policy: Policy):
    """The time loop for B walks. seeds (B, 2) uint32, pose0 (B, 3); base (B,) int32,
    origin (B, 2), half (B,) locate each walk's scene lattice in the flat `table`.
    Returns (pose (B, T, 3), est (B, T, 3), action (B, T), collided (B, T), final pose,
    final est pose)."""
    def agent(seed, state, base, origin, half):
        g = Grid(table=table, base=base, origin=origin, half=half, shape=shape)
        return step(seed, g, state, params, spec, policy)

    vstep = jax.vmap(agent, in_axes=(1, _STATE_AXES, 0, 1, 0), out_axes=(_STATE_AXES, 0, 0))
    seeds_t, origin_t = seeds.T, origin.T
    b = seeds.shape[0]

    # The loop carries the state as rows (x, y, yaw, est x, est y, est yaw, collided, t),
    # each (B,): the (3, B) poses the policy and step see are stacked and sliced inside
    # the step, where XLA folds them away, instead of being stored every step.
    def to_state(c):
        return WalkState(pose=jnp.stack(c[0:3]), est_pose=jnp.stack(c[3:6]), collided=c[6], t=c[7])

    def from_state(st):
        return (st.pose[0], st.pose[1], st.pose[2], st.est_pose[0], st.est_pose[1], st.est_pose[2],
                st.collided, st.t)

    def body(j, cr):
        c, rec = cr
        new, action, coll = vstep(seeds_t, to_state(c), base, origin_t, half)
        # the new state, action and bump flag in one loop (not one per row)
        new, action, coll = stage((from_state(new), action, coll), spec)
        # records go into a block buffer carried by the loop (scan outputs would be
        # freshly allocated and zero-filled for every block)
        row = (jnp.stack(c[0:6]), action, coll)
        rec = tuple(jax.lax.dynamic_update_index_in_dim(r, x, j, 0)
                    for r, x in zip(rec, row, strict=True))
        return new, rec

    # Steps run in blocks of OUT_BLOCK; each block's records (time-major, cache-sized) are
    # transposed to walk-major and written into the (B, T, ...) outputs. One transpose of
    # the whole (T, ...) record costs ~3x more: its strided reads miss cache and TLB.
    def block(c, t0, k, bufs, rec):
        c, rec = jax.lax.fori_loop(0, k, body, (c, rec))
        rows, action, coll = (r[:k] for r in rec)
        ys = (jnp.transpose(rows[:, 0:3], (2, 0, 1)), jnp.transpose(rows[:, 3:6], (2, 0, 1)),
              action.T, coll.T)
        bufs = tuple(jax.lax.dynamic_update_slice(bf, y, (0, t0) + (0,) * (y.ndim - 2))
                     for bf, y in zip(bufs, ys, strict=True))
        return c, bufs, rec

    kb = min(OUT_BLOCK, steps)
    rec = (jnp.zeros((kb, 6, b), jnp.float32), jnp.zeros((kb, b), jnp.int32),
           jnp.zeros((kb, b), bool))
    bufs = (jnp.zeros((b, steps, 3), jnp.float32), jnp.zeros((b, steps, 3), jnp.float32),
            jnp.zeros((b, steps), jnp.int32), jnp.zeros((b, steps), bool))
    c = (tuple(pose0[:, i] for i in range(3)) * 2
         + (jnp.zeros((b,), bool), jnp.zeros((b,), jnp.int32)))
    n_full, rest = divmod(steps, kb)
    if n_full:
        c, bufs, rec = jax.lax.fori_loop(
            0, n_full, lambda j, cb: block(cb[0], j * kb, kb, cb[1], cb[2]), (c, bufs, rec))
    if rest:
        c, bufs, rec = block(c, n_full * kb, rest, bufs, rec)
    return bufs + (jnp.stack(c[0:3], -1), jnp.stack(c[3:6], -1))


def start(key: jax.Array, scene: Scene, params: WalkParams,
          grid: Grid | None = None) -> tuple[jax.Array, WalkState]:
    """(seed, state) at the start of the walk whose key is `key` (`walk_keys`): the walk
    `rollout` runs for that key. `split(key)` gives the start pose's key (`sample_start`)
    and the step key, whose `noise.walk_seed` feeds every `step`."""
    key_start, key_steps = jax.random.split(key)
    pose0 = sample_start(key_start, scene, params.radius, grid)
    return walk_seed(key_steps), WalkState(pose=pose0, est_pose=pose0,
                                           collided=jnp.zeros((), bool),
                                           t=jnp.zeros((), jnp.int32))


def step(seed: jax.Array, scene, state: WalkState, params: WalkParams, spec: StepSpec,
         policy: Policy = random_walk) -> tuple[WalkState, jax.Array, jax.Array]:
    """One step of one walk exactly as `rollout` runs it: (new state, action, collided).

    The random numbers are counter-based: Threefry words of the walk's `seed` (`start`)
    and the step index `state.t` (`noise.step_word_list`), first the policy's uniforms,
    then the step's noise (`dynamics.step_with`). So a `lax.scan` of `step` from `start`
    gives `rollout`'s walk bit for bit (tests/test_walk.py). scene: an unbatched `Scene`
    or its `dynamics.grid_of(scene, params.radius)` (pass the grid when stepping one
    scene many times). `dynamics.step(key, ...)` is another generator: it draws the step's
    numbers from `jax.random` with a key per step."""
    m = _num_uniforms(policy)
    words = step_word_list(seed, state.t, m + words_per_step(spec.noise, spec.odometry))
    u = jnp.stack([uniform_from_bits(w) for w in words[:m]])
    action = jnp.asarray(policy(u, state, params), jnp.int32)
    # one pass for the step's random numbers and action (threefry, erfinv) instead of one
    # per consumer (see `dynamics.materialize`; the 'cpu' form)
    action, rand = stage((action, rand_from_words(words[m:], spec.noise, spec.odometry,
                                                   stacked=False)), spec)
    new, info = step_with(stack_rand(rand), scene, state, action, params, spec)
    return new, action, info["collided"]


def walk_keys(key: jax.Array, scene_ids: jax.Array, walk_ids: jax.Array) -> jax.Array:
    """(S, N) per-walk keys fold_in(fold_in(key, scene_id), walk_id)."""
    per_scene = jax.vmap(lambda s: jax.random.fold_in(key, s))(scene_ids)
    return jax.vmap(lambda ks: jax.vmap(lambda w: jax.random.fold_in(ks, w))(walk_ids))(per_scene)


def policy_uniforms(key: jax.Array, steps: int, scene_ids, walk_ids, policy: Policy = random_walk):
    """(S, N, steps, num_uniforms) the uniforms `rollout` hands `policy` (for references
    and tests that replay a walk outside crjax)."""
    m = _num_uniforms(policy)
    keys = walk_keys(key, jnp.asarray(scene_ids), jnp.asarray(walk_ids))

    def one(k):
        seed = walk_seed(jax.random.split(k)[1])
        return jax.vmap(lambda t: uniform_from_bits(step_words(seed, t, m)))(jnp.arange(steps))

    return jax.vmap(jax.vmap(one))(keys)


def _local_mesh():
    devs = jax.local_devices()
    return Mesh(np.array(devs), ("walks",)) if len(devs) > 1 else None


@functools.lru_cache(maxsize=32)
def _default_params(config: WalkConfig) -> WalkParams:
    # computed now even when the first rollout of `config` is traced by a user's jit, so
    # the cache never holds a tracer (as `render.cache` does for its renderers)
    with jax.ensure_compile_time_eval():
        return walk_params(config)


@functools.lru_cache(maxsize=32)
def _compiled(config: WalkConfig, policy: Policy, with_start: bool, single: bool, form: str):
    spec = step_spec(config, form)
    steps = config.steps
    renderer = None
    if config.render:
        from crjax.render import cached_renderer

        renderer = cached_renderer(config.camera)
    mesh = _local_mesh()

    def run(key, scenes, params, scene_ids, walk_ids, start_poses):
        if single:
            scenes = jax.tree.map(lambda x: x[None], scenes)
            start_poses = None if start_poses is None else start_poses[None]
        s_, n_ = scene_ids.shape[0], walk_ids.shape[0]
        keys = walk_keys(key, scene_ids, walk_ids)
        split = jax.vmap(jax.vmap(jax.random.split))(keys)  # (S, N, 2): start, steps
        na, nb = scenes.obstacle_dist.shape[-2:]
        shape = (int(na), int(nb))
        bases = jnp.arange(s_, dtype=jnp.int32) * (na * nb)
        # all scenes' packed clearance codes in one flat table, scene s at bases[s]
        table = pack_clearance(scenes.obstacle_dist, scenes.cell * 0.5, params.radius).reshape(-1)
        if with_start:
            pose0 = start_poses
        else:
            def starts(sc, ks, base):
                g = Grid(table=table, base=base, origin=sc.origin, half=sc.cell * 0.5, shape=shape)
                return jax.vmap(lambda k: sample_start(k, sc, params.radius, g))(ks)

            pose0 = jax.vmap(starts)(scenes, split[:, :, 0], bases)
        seeds = jax.vmap(jax.vmap(walk_seed))(split[:, :, 1])
        b = s_ * n_
        per_walk = lambda x: jnp.broadcast_to(  # noqa: E731
            x[:, None], (s_, n_) + x.shape[1:]).reshape((b,) + x.shape[1:])
        lanes = [seeds.reshape(b, 2), pose0.reshape(b, 3).astype(jnp.float32), per_walk(bases),
                 per_walk(scenes.origin), per_walk(scenes.cell * 0.5)]
        kernel = functools.partial(_walks, shape=shape, spec=spec, steps=steps, policy=policy)
        if mesh is None or b < MIN_WALKS_PER_DEVICE * mesh.devices.size:
            out = kernel(*lanes, table=table, params=params)
        else:
            nd = mesh.devices.size
            pad = (-b) % nd
            if pad:  # walks are independent: pad with copies of walk 0, dropped below
                lanes = [jnp.concatenate([x, jnp.broadcast_to(x[:1], (pad,) + x.shape[1:])])
                         for x in lanes]
            lane, rep = PartitionSpec("walks"), PartitionSpec()
            f = jax.shard_map(lambda *a: kernel(*a[:5], table=a[5], params=a[6]), mesh=mesh,
                              in_specs=(lane,) * 5 + (rep, rep), out_specs=lane, check_vma=False)
            out = [x[:b] for x in f(*lanes, table, params)]
        pose, est, action, coll, fp, fe = (x.reshape((s_, n_) + x.shape[1:]) for x in out)
        traj = Trajectory(pose=pose, est_pose=est, action=action, collided=coll, final_pose=fp,
                          final_est_pose=fe)
        if renderer is not None:
            out = jax.vmap(lambda sc, p: jax.vmap(jax.vmap(lambda q: renderer(sc, q)))(p))(
                scenes, traj.pose)
            traj = traj.replace(rgb=out.rgb, depth=out.depth)
        return jax.tree.map(lambda x: x[0], traj) if single else traj

    return jax.jit(run)


def rollout(key: jax.Array, scenes: Scene, config: WalkConfig = WalkConfig(), *,
            policy: Policy = random_walk, params: WalkParams | None = None,
            scene_ids=None, walk_ids=None, start_poses=None, form: str | None = None) -> Trajectory:
    """Run `config.walks_per_scene` walks of `config.steps` steps in every scene.

    key: typed PRNG key (`jax.random.key`). scenes: a `Scene` stacked along a leading
    axis (S scenes) or a single scene (then the output has no scene axis).
    scene_ids: (S,) ints folded into the key per scene (default 0..S-1; pass the scene
    seeds so a scene's walks do not depend on which batch it is in).
    walk_ids: (N,) ints per walk (default 0..walks_per_scene-1).
    start_poses: optional (S, N, 3) start poses ((N, 3) for a single scene; default:
    random, collision-free, in the largest navigable component).
    policy: a pure `(u, state, params) -> action`.
    form: the step's program, 'cpu' or 'plain' (`dynamics.WALK_FORMS`; the same walks
    either way), default `dynamics.default_form()` of the local devices.
    Returns a `Trajectory` with leading axes (S, N).
    """
    single = scenes.height.ndim == 2
    s = 1 if single else scenes.height.shape[0]
    if not isinstance(scenes.reachable, jax.core.Tracer):
        reach = np.asarray(scenes.reachable).reshape(s, -1)
        empty = ~reach.any(axis=1)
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
        want = (n, 3) if single else (s, n, 3)
        if start_poses.shape != want:
            raise ValueError(f"start_poses must have shape {want}, got {start_poses.shape}")
    params = _default_params(config) if params is None else params
    # the single-scene axis is added and removed inside the compiled function (adding it
    # here would dispatch one op per scene field and output)
    form = default_form() if form is None else form
    return _compiled(config, policy, with_start, single, form)(key, scenes, params, scene_ids,
                                                               walk_ids, start_poses)
