"""One pure step of one agent: action -> noisy motion -> collision -> new state.

Write for one agent, vmap at the call site (brax/gymnax style):

    state, info = step(key, scene, state, action, params, spec)

Collisions: the agent is a cylinder of `params.radius`. A motion translates the body
along a straight segment (and rotates it, which never collides for a cylinder). The
segment is swept at `spec.samples` evenly spaced points (at most `sweep_spacing`, 5 cm,
apart) with a conservative clearance bound (`scene.clearance_lower_bound`). If one is
blocked, `spec.bisections` bisection steps between the last free and the first blocked
sample locate the contact to within `collision_resolution` (1 cm); the body stops at the
free end of that bracket and the step's collision flag is set. The rotation is always
executed. Because the bound never exceeds the true clearance, no pose ever ends with the
cylinder overlapping an obstacle; between sweep samples an obstacle corner can graze the
swept body by at most spacing^2 / (8 radius) (1.7 mm at 5 cm and 0.18 m) unnoticed.
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from flax import struct

from .config import FORWARD, AgentConfig, WalkConfig
from .noise import NoiseParams, draw, make_noise_params, sample_actuation, sample_odometry_error
from .scene.core import Scene, clearance_lower_bound

POLICY_PROBS = {"random": None, "rotation_heavy": (0.2, 0.4, 0.4), "laser": (1.0, 0.0, 0.0)}


@struct.dataclass
class WalkParams:
    """Traced walk parameters (vmap over them for sweeps).

    probs: (3,) forward / left / right probabilities of the random-walk policy.
    radius: () agent radius (m). noise: `NoiseParams`.
    """

    probs: jax.Array
    radius: jax.Array
    noise: NoiseParams


@dataclasses.dataclass(frozen=True)
class StepSpec:
    """Static (shape-fixing) settings of a step: noise/odometry model names and the
    number of collision samples along a motion."""

    noise: str
    odometry: str
    samples: int
    bisections: int


@struct.dataclass
class WalkState:
    """pose, est_pose: (3,) x m, y m, yaw rad (true and estimated);
    collided: () bool, the previous step's motion collided; t: () int32 step index."""

    pose: jax.Array
    est_pose: jax.Array
    collided: jax.Array
    t: jax.Array


def max_translation(agent: AgentConfig) -> float:
    """A bound (m) on the translation of any sampled motion, to size the collision test."""
    if agent.noise == "pyrobot":
        from .noise import _pyrobot_arrays

        mean, std, lo, hi = _pyrobot_arrays(agent)
        n = max(abs(lo[:, :2]).max(), abs(hi[:, :2]).max()) * agent.noise_multiplier
        return agent.forward_m + math.sqrt(2) * n
    if agent.noise == "ans":
        return 1.1 * agent.forward_m + 0.03  # 0.25 m +- >10 sigma of the fitted spread
    return agent.forward_m


def step_spec(config: WalkConfig) -> StepSpec:
    a = config.agent
    n = max(1, math.ceil(max_translation(a) / a.sweep_spacing))
    spacing = max_translation(a) / n
    b = max(0, math.ceil(math.log2(spacing / a.collision_resolution)))
    return StepSpec(noise=a.noise, odometry=a.odometry, samples=n, bisections=b)


def walk_params(config: WalkConfig) -> WalkParams:
    probs = POLICY_PROBS.get(config.policy) or config.probs
    return WalkParams(probs=jnp.asarray(probs, jnp.float32),
                      radius=jnp.asarray(config.agent.radius, jnp.float32),
                      noise=make_noise_params(config.agent))


def wrap_angle(a: jax.Array) -> jax.Array:
    """Wrap radians into [-pi, pi)."""
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def compose(pose: jax.Array, motion: jax.Array) -> jax.Array:
    """Apply a relative motion (forward, left, yaw) in `pose`'s frame: (3,) -> (3,)."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    return jnp.stack([pose[0] + c * motion[0] - s * motion[1],
                      pose[1] + s * motion[0] + c * motion[1],
                      wrap_angle(pose[2] + motion[2])])


def relative(pose0: jax.Array, pose1: jax.Array) -> jax.Array:
    """The motion (forward, left, yaw) taking pose0 to pose1, in pose0's frame."""
    d = pose1[:2] - pose0[:2]
    c, s = jnp.cos(pose0[2]), jnp.sin(pose0[2])
    return jnp.stack([c * d[0] + s * d[1], -s * d[0] + c * d[1], wrap_angle(pose1[2] - pose0[2])])


def is_free(scene: Scene, xy: jax.Array, radius: jax.Array) -> jax.Array:
    """True if a cylinder of `radius` at `xy` (2,) certainly overlaps no obstacle."""
    return clearance_lower_bound(scene, xy) >= radius


def resolve_motion(scene: Scene, pose: jax.Array, motion: jax.Array, radius: jax.Array,
                   spec: StepSpec) -> tuple[jax.Array, jax.Array]:
    """Execute `motion` from `pose`, stopping before the first contact.

    Returns (new pose (3,), collided ()). Fixed trip count: `samples + bisections`
    clearance tests, no data-dependent loops.
    """
    target = compose(pose, motion)
    delta = target[:2] - pose[:2]
    free_at = lambda f: is_free(scene, pose[:2] + f * delta, radius)  # noqa: E731
    n = spec.samples
    frac = jnp.arange(1, n + 1, dtype=jnp.float32) / n
    free = jax.vmap(free_at)(frac)
    k = jnp.sum(jnp.cumprod(free.astype(jnp.int32)))
    collided = k < n
    lo = k.astype(jnp.float32) / n
    hi = lo + 1.0 / n
    for _ in range(spec.bisections):
        mid = 0.5 * (lo + hi)
        ok = free_at(mid)
        lo = jnp.where(ok, mid, lo)
        hi = jnp.where(ok, hi, mid)
    f = jnp.where(collided, lo, 1.0)
    return jnp.concatenate([pose[:2] + f * delta, target[2:]]), collided


def draw_step(key: jax.Array, spec: StepSpec, shape: tuple[int, ...] = ()) -> dict:
    """The random numbers `step_with` needs for `shape` steps (see `noise.draw`)."""
    return draw(key, spec.noise, spec.odometry, shape)


def step_with(rand: dict, scene: Scene, state: WalkState, action: jax.Array,
              params: WalkParams, spec: StepSpec) -> tuple[WalkState, dict]:
    """One step of one agent given its random numbers (`draw_step`).

    Returns the new state and info {'motion': sampled motion (3,), 'collided': a forward
    move was stopped by an obstacle, 'clipped': any motion was stopped}.
    scene: unbatched `Scene`; action: () int32 in 0..3.
    """
    motion = sample_actuation(rand, action, params.noise, spec.noise)
    pose, clipped = resolve_motion(scene, state.pose, motion, params.radius, spec)
    # The bump sensor reports forward moves that were stopped. A turn's small noisy
    # translation is clipped the same way (the body never enters an obstacle) but a
    # robot turning in place against a wall does not register a bump.
    collided = clipped & (action == FORWARD)
    if spec.odometry == "ans":
        reading = relative(state.pose, pose) + sample_odometry_error(rand, action, params.noise)
    else:
        # dead reckoning from the commanded motion; a forward move that bumped is assumed
        # not to have moved (the bump sensor tells the agent it was stopped)
        cmd = params.noise.commanded[action]
        reading = jnp.where(collided, cmd * jnp.array([0.0, 0.0, 1.0]), cmd)
    est = compose(state.est_pose, reading)
    new = WalkState(pose=pose, est_pose=est, collided=collided, t=state.t + 1)
    return new, {"motion": motion, "collided": collided, "clipped": clipped}


def step(key: jax.Array, scene: Scene, state: WalkState, action: jax.Array,
         params: WalkParams, spec: StepSpec) -> tuple[WalkState, dict]:
    """One step of one agent: `step_with(draw_step(key, spec), ...)`."""
    return step_with(draw_step(key, spec), scene, state, action, params, spec)
