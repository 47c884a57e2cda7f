"""One pure step of one agent: action -> noisy motion -> collision -> new state.

Write for one agent, vmap at the call site (brax/gymnax style):

    state, info = step(key, scene, state, action, params, spec)

Collisions: the agent is a cylinder of `params.radius`. A motion translates the body
along a straight segment (and rotates it, which never collides for a cylinder). The
segment is swept at `spec.samples` evenly spaced points (at most `sweep_spacing`, 5 cm,
apart) with a conservative clearance bound: `scene.clearance_lower_bound` minus the
radius, rounded down to byte codes packed four to a uint32 per lattice vertex
(`pack_clearance`, `is_free`), so a test is one scalar gather, no square roots. If one
is blocked, `spec.bisections` bisection steps between the last free and the first
blocked sample locate the contact to within `collision_resolution` (1 cm); the body
stops at the free end of that bracket and the step's collision flag is set. The
rotation is always executed. Because the bound never exceeds the true clearance, no
pose ever ends with the cylinder overlapping an obstacle; between sweep samples an
obstacle corner can graze the swept body by at most spacing^2 / (8 radius) (1.7 mm at
5 cm and 0.18 m) unnoticed. The rounding stops a body at most 0.14 mm (at 5 cm cells)
earlier than the unrounded bound would.
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from crjax.config import FORWARD, AgentConfig, WalkConfig
from crjax.scene.core import Scene
from crjax.sim.noise import (
    NoiseParams,
    commanded,
    draw,
    make_noise_params,
    sample_actuation,
    sample_odometry_error,
)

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


WALK_FORMS = ("cpu", "plain")
"""The forms of the step's program: 'cpu' stores every stage of the step (`materialize`)
and picks table rows with chains of selects, which XLA's CPU backend needs to vectorise
the step and to compute each stage once (docs/speed.md); 'plain' leaves fusion to XLA
and picks rows with gathers. The same walks either way: bit for bit on the CPU at XLA's
default optimisation (`crjax.bench.walk` checks it wherever it times both), the same
actions and bumps and poses to float rounding where a fused transcendental rounds
differently (tests/test_walk.py, compiled at level 0)."""


def default_form(platform: str | None = None) -> str:
    """The walk step's form for a JAX platform ('cpu', 'gpu', 'tpu'; default: that of the
    local devices): 'cpu' on the CPU, where its tricks were measured to pay; 'plain'
    elsewhere, where they were tuned for no backend (`python -m crjax.bench.walk --forms
    cpu plain` measures both on the machine at hand)."""
    platform = platform or jax.local_devices()[0].platform
    return "cpu" if platform == "cpu" else "plain"


@dataclasses.dataclass(frozen=True)
class StepSpec:
    """Static (shape-fixing) settings of a step: noise/odometry model names, the
    number of collision samples along a motion and the program's form (`WALK_FORMS`)."""

    noise: str
    odometry: str
    samples: int
    bisections: int
    form: str = "cpu"

    def __post_init__(self):
        if self.form not in WALK_FORMS:
            raise ValueError(f"unknown walk form {self.form!r}: expected one of {WALK_FORMS}")


@struct.dataclass
class WalkState:
    """pose, est_pose: (3,) x m, y m, yaw rad (true and estimated);
    collided: () bool, the previous step's motion collided; t: () int32 step index."""

    pose: jax.Array
    est_pose: jax.Array
    collided: jax.Array
    t: jax.Array


def max_translation(agent: AgentConfig) -> float:
    """A bound (m) on the translation of a sampled motion, to size the collision sweep
    (0.2835 m for the default 'ans' model). A longer motion (ever more unlikely) is
    swept with proportionally wider spacing."""
    if agent.noise == "pyrobot":
        from crjax.sim.noise import pyrobot_arrays

        mean, std, lo, hi = pyrobot_arrays(agent)
        n = max(abs(lo[:, :2]).max(), abs(hi[:, :2]).max()) * agent.noise_multiplier
        return agent.forward_m + math.sqrt(2) * n
    if agent.noise == "ans":  # 10 sigma beyond the mean of every mixture component
        from crjax.sim.noise import ans_actuation

        w, mu, cov = ans_actuation(agent)
        sd = np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1))
        reach = np.hypot(np.abs(mu[..., 0]) + 10 * sd[..., 0], np.abs(mu[..., 1]) + 10 * sd[..., 1])
        return float(reach[w > 0].max())
    return agent.forward_m


def step_spec(config: WalkConfig, form: str | None = None) -> StepSpec:
    """The static settings of `config`'s step; form: one of `WALK_FORMS` (default:
    `default_form()`)."""
    a = config.agent
    n = max(1, math.ceil(max_translation(a) / a.sweep_spacing))
    spacing = max_translation(a) / n
    b = max(0, math.ceil(math.log2(spacing / a.collision_resolution)))
    return StepSpec(noise=a.noise, odometry=a.odometry, samples=n, bisections=b,
                    form=default_form() if form is None else form)


def walk_params(config: WalkConfig) -> WalkParams:
    probs = POLICY_PROBS.get(config.policy) or config.probs
    return WalkParams(probs=jnp.asarray(probs, jnp.float32),
                      radius=jnp.asarray(config.agent.radius, jnp.float32),
                      noise=make_noise_params(config.agent))


# ------------------------------------------------------------------ fusion control
def _lowest(dtype) -> np.ndarray:
    dtype = np.dtype(dtype)
    if np.issubdtype(dtype, np.floating):
        return np.array(-np.inf, dtype)
    return np.array(np.iinfo(dtype).min, dtype)


def _materialize_impl(xs: list[jax.Array]) -> list[jax.Array]:
    """max over [x, lowest] for every leaf, in one variadic reduction (needs equal shapes:
    leaves that extend the smallest leaf's shape are split along their trailing axes)."""
    base = min((x.shape for x in xs), key=len)
    if any(x.shape[:len(base)] != base for x in xs):  # unrelated shapes: one pass per shape
        out = {}
        for shape in {x.shape for x in xs}:
            idx = [i for i, x in enumerate(xs) if x.shape == shape]
            out.update(zip(idx, _materialize_impl([xs[i] for i in idx]), strict=True))
        return [out[i] for i in range(len(xs))]
    nb = len(base)
    parts = [[x] if x.shape == base else
             [x.reshape(base + (-1,))[..., j] for j in range(int(np.prod(x.shape[nb:])))]
             for x in xs]
    flat = [e for p in parts for e in p]
    kinds = [x.dtype for x in flat]
    flat = [x.astype(jnp.uint8) if x.dtype == jnp.bool_ else x for x in flat]
    lows = [jnp.asarray(_lowest(x.dtype)) for x in flat]
    # (XLA's simplifier removes a reduction over [x, x], not one over [x, lowest])
    ops = tuple(jnp.stack([x, jnp.broadcast_to(lo, x.shape)])
                for x, lo in zip(flat, lows, strict=True))
    inits = tuple(lows)
    red = jax.lax.reduce(
        ops, inits, lambda a, b: tuple(jnp.maximum(u, v) for u, v in zip(a, b, strict=True)), (0,))
    red = iter([r.astype(jnp.bool_) if k == jnp.bool_ else r
                for r, k in zip(red, kinds, strict=True)])
    return [next(red) if x.shape == base else
            jnp.stack([next(red) for _ in p], axis=-1).reshape(x.shape)
            for x, p in zip(xs, parts, strict=True)]


@jax.custom_batching.custom_vmap
def _materialize_leaves(xs):
    return tuple(_materialize_impl(list(xs)))


@_materialize_leaves.def_vmap
def _materialize_vmap(axis_size, in_batched, xs):
    # batched leaves carry the batch as their leading axis: materialise them as they are
    # (walks stay the vectorised axis); unbatched leaves need nothing
    idx = [i for i, b in enumerate(in_batched[0]) if b]
    out = list(xs)
    for i, v in zip(idx, _materialize_leaves(tuple(xs[i] for i in idx)), strict=True):
        out[i] = v
    return tuple(out), tuple(in_batched[0])


def materialize(tree):
    """The same values, computed once and stored: a fusion barrier for XLA's CPU backend.

    XLA's CPU fusion emits one loop per output array and copies cheap producers into
    every consumer, so a value read by several later stages (a sampled motion, the
    collision bracket, a random word) is recomputed by each. Its optimization barrier is
    dropped before fusion; a variadic reduction is not: max over [x, lowest value] is x
    exactly (also for NaN and -0.0) and becomes ONE multi-output loop that computes every
    leaf once.
    Under vmap the batch stays the leading (vectorised) axis.
    """
    leaves, treedef = jax.tree.flatten(tree)
    if not leaves:
        return tree
    out = _materialize_leaves(tuple(jnp.asarray(x) for x in leaves))
    return jax.tree.unflatten(treedef, list(out))


def stage(tree, spec: StepSpec):
    """The end of a stage of the step: `materialize(tree)` in the 'cpu' form, `tree` as
    it is in the 'plain' form."""
    return materialize(tree) if spec.form == "cpu" else tree


# ------------------------------------------------------------------- geometry
_TWO_PI = np.float32(2 * np.pi)
_PI = np.float32(np.pi)


def wrap_angle(a: jax.Array) -> jax.Array:
    """Wrap radians into [-pi, pi): (a + pi) mod 2 pi - pi, by floor (XLA's float
    remainder is a scalar libm call on CPU)."""
    x = a + _PI
    m = x - _TWO_PI * jnp.floor(x * np.float32(1 / (2 * np.pi)))
    m = jnp.where(m < 0, m + _TWO_PI, m)
    m = jnp.where(m >= _TWO_PI, m - _TWO_PI, m)
    return m - _PI


# Cody-Waite split of pi/2 and Cephes' single-precision minimax polynomials on
# [-pi/4, pi/4]; XLA's CPU sin/cos are scalar libm calls, this vectorises (about 1 ulp).
_PIO2 = (np.float32(1.5703125), np.float32(4.837512969970703125e-4),
         np.float32(7.54978995489188216e-8))
_SIN = (np.float32(-1.9515295891e-4), np.float32(8.3321608736e-3), np.float32(-1.6666654611e-1))
_COS = (np.float32(2.443315711809948e-5), np.float32(-1.388731625493765e-3),
        np.float32(4.166664568298827e-2))


def sincos(a: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(sin a, cos a) in float32, within ~2e-7 of the exact values for |a| < 1e4."""
    a = jnp.asarray(a, jnp.float32)
    q = jnp.round(a * np.float32(2 / np.pi))
    r = ((a - q * _PIO2[0]) - q * _PIO2[1]) - q * _PIO2[2]
    z = r * r
    s = r + r * z * (_SIN[2] + z * (_SIN[1] + z * _SIN[0]))
    c = 1.0 - 0.5 * z + z * z * (_COS[2] + z * (_COS[1] + z * _COS[0]))
    k = q.astype(jnp.int32) & 3
    sin = jnp.where(k == 0, s, jnp.where(k == 1, c, jnp.where(k == 2, -s, -c)))
    cos = jnp.where(k == 0, c, jnp.where(k == 1, -s, jnp.where(k == 2, -c, s)))
    return sin, cos


def compose(pose: jax.Array, motion: jax.Array) -> jax.Array:
    """Apply a relative motion (forward, left, yaw) in `pose`'s frame: (3,) -> (3,)."""
    s, c = sincos(pose[2])
    return jnp.stack([pose[0] + c * motion[0] - s * motion[1],
                      pose[1] + s * motion[0] + c * motion[1],
                      wrap_angle(pose[2] + motion[2])])


def relative(pose0: jax.Array, pose1: jax.Array) -> jax.Array:
    """The motion (forward, left, yaw) taking pose0 to pose1, in pose0's frame."""
    d = pose1[:2] - pose0[:2]
    s, c = sincos(pose0[2])
    return jnp.stack([c * d[0] + s * d[1], -s * d[0] + c * d[1], wrap_angle(pose1[2] - pose0[2])])


# ------------------------------------------------------------------- collisions
CLEARANCE_LEVELS = 254
"""Codes 1..255 of the packed clearance table (see `pack_clearance`)."""
_CODE_MARGIN = np.float32(0.01)  # codes round down by at least 1/100 level (float safety)


@struct.dataclass
class Grid:
    """The collision view of one or several scenes: packed corner codes of their
    `obstacle_dist` lattices (`pack_clearance`) in one flat table.

    table: (L,) uint32 codes, row-major per lattice. base: () int32, offset of this
    scene's lattice in `table`. origin: (2,) world (x, y) of the lattice's vertex (0, 0).
    half: () half a cell (m), the lattice spacing. shape: (rows, cols) of the lattice
    (static). Rollouts put all scenes in one table with a per-walk `base`.
    """

    table: jax.Array
    base: jax.Array
    origin: jax.Array
    half: jax.Array
    shape: tuple = struct.field(pytree_node=False)


def pack_clearance(dist: jax.Array, half: jax.Array, radius: jax.Array) -> jax.Array:
    """Per lattice vertex (i, j), one uint32 holding a byte code for each corner of the
    lattice square whose lower corner it is: (i, j), (i, j+1), (i+1, j), (i+1, j+1) in
    bits 0-7, 8-15, 16-23, 24-31.

    A corner's code s says how far its distance D exceeds the radius: 0 if D < radius,
    else 1 + the excess in units of u = sqrt(2) * half / 254, rounded down and capped
    at 255 (an excess of at least sqrt(2) * half, the farthest a point of the square
    gets from a corner, frees every point of the square). So (s - 1) u never exceeds
    D - radius (by 1/100 of a unit at least: float rounding stays on the safe side) and
    falls short of it by less than u (0.14 mm at 5 cm cells) below the cap.
    dist: (..., rows, cols) lattice distances (m); half, radius: scalars or (...).
    Returns (..., rows, cols) uint32; the last row and column pack only what exists.
    """
    dist = jnp.asarray(dist, jnp.float32)
    half = jnp.asarray(half, jnp.float32)[..., None, None]
    unit = half * np.float32(math.sqrt(2.0) / CLEARANCE_LEVELS)
    x = (dist - jnp.asarray(radius, jnp.float32)) / unit - _CODE_MARGIN
    code = jnp.where(x >= 0, jnp.minimum(jnp.floor(x), np.float32(CLEARANCE_LEVELS)) + 1, 0)
    code = code.astype(jnp.uint32)
    right = jnp.pad(code[..., :, 1:], [(0, 0)] * (code.ndim - 1) + [(0, 1)])
    down = jnp.pad(code[..., 1:, :], [(0, 0)] * (code.ndim - 2) + [(0, 1), (0, 0)])
    diag = jnp.pad(right[..., 1:, :], [(0, 0)] * (code.ndim - 2) + [(0, 1), (0, 0)])
    return code | (right << 8) | (down << 16) | (diag << 24)


def grid_of(scene: Scene | Grid, radius: jax.Array | float | None = None) -> Grid:
    """The `Grid` of an (unbatched) scene for an agent of `radius`; a `Grid` is returned
    as it is (it was packed for its radius)."""
    if isinstance(scene, Grid):
        return scene
    if radius is None:
        raise ValueError("grid_of(scene): a radius is needed to pack the clearance table")
    na, nb = scene.obstacle_dist.shape[-2:]
    half = scene.cell * 0.5
    return Grid(table=pack_clearance(scene.obstacle_dist, half, radius).reshape(-1),
                base=jnp.int32(0), origin=scene.origin, half=half, shape=(int(na), int(nb)))


def _take1d(table: jax.Array, idx: jax.Array) -> jax.Array:
    """table[idx] for in-range int32 indices: a plain 1-D gather (no negative-index
    wrapping or clamping; callers clip their indices)."""
    dn = jax.lax.GatherDimensionNumbers(offset_dims=(), collapsed_slice_dims=(0,),
                                        start_index_map=(0,))
    return jax.lax.gather(table, idx[..., None], dn, (1,),
                          mode=jax.lax.GatherScatterMode.PROMISE_IN_BOUNDS)


_CODE_SCALE = np.float32(2.0 / CLEARANCE_LEVELS ** 2)  # ((s - 1) u / half)^2 = (s - 1)^2 * this


def _free(g: Grid, x: jax.Array, y: jax.Array) -> jax.Array:
    """Elementwise over points (x, y): the packed clearance bound says a cylinder of the
    grid's radius fits there.

    The bound is max over the 4 lattice vertices v around p of (s_v - 1) u - |p - v|
    (`pack_clearance`): `scene.clearance_lower_bound(p) - radius` rounded down by less
    than u. The point is free iff some corner has s >= 1 and ((s - 1) u)^2 >= |p - v|^2,
    in lattice units and without square roots. One scalar gather from the flat table
    per point (the index clipped to the lattice here, so the gather skips XLA's bounds
    handling); the four codes are unpacked with vector shifts.
    """
    na, nb = g.shape
    inv = 1.0 / g.half  # a multiply (a divide would be a separate XLA loop per test)
    a = (y - g.origin[1]) * inv
    b = (x - g.origin[0]) * inv
    a0 = jnp.clip(jnp.floor(a).astype(jnp.int32), 0, na - 2)
    b0 = jnp.clip(jnp.floor(b).astype(jnp.int32), 0, nb - 2)
    w = _take1d(g.table, g.base + a0 * nb + b0)
    fa = a - a0.astype(a.dtype)
    fb = b - b0.astype(b.dtype)
    ga, gb = fa - 1.0, fb - 1.0

    def corner(shift, da, db):
        s = ((w >> np.uint32(shift)) & np.uint32(0xFF)).astype(jnp.int32)
        e = (s - 1).astype(jnp.float32)
        return (s >= 1) & (e * e * _CODE_SCALE >= da * da + db * db)

    free = corner(0, fa, fb) | corner(8, fa, gb) | corner(16, ga, fb) | corner(24, ga, gb)
    inside = (a >= 0) & (a <= na - 1) & (b >= 0) & (b <= nb - 1)
    return free & inside


def is_free(scene: Scene | Grid, xy: jax.Array, radius: jax.Array) -> jax.Array:
    """True if a cylinder of `radius` at `xy` (2, ...) certainly overlaps no obstacle:
    `clearance_lower_bound(scene, xy) >= radius` up to the packing's rounding, which
    only ever says "blocked" (see `_free`, `pack_clearance`). With a `Grid`, `radius`
    must be the one it was packed for."""
    return _free(grid_of(scene, radius), xy[0], xy[1])


SWEEP_GROUP = 2  # sweep samples per materialised loop (more than ~2 and LLVM stops vectorising)


def resolve_motion(scene: Scene | Grid, pose: jax.Array, motion: jax.Array, radius: jax.Array,
                   spec: StepSpec) -> tuple[jax.Array, jax.Array]:
    """Execute `motion` from `pose`, stopping before the first contact.

    Returns (new pose (3,), collided ()). Fixed trip count: `samples + bisections`
    clearance tests, no data-dependent loops. The sweep counts the leading free samples
    k; the bisection then halves [k, k + 1] / samples `bisections` times, the bracket
    after j halvings being [q, q + 1] / (samples 2^j) for an integer q.

    Speed: in the 'cpu' form every stage (the motion, each pair of sweep samples, each
    bisection step) is `materialize`d (`stage`), so XLA computes it once, in its own
    vectorised loop, instead of inside every later gather that reads it (and one loop
    holding all the sweep's gathers does not vectorise).
    """
    g = grid_of(scene, radius)
    target = compose(pose, motion)
    yaw, dx, dy = stage((target[2], target[0] - pose[0], target[1] - pose[1]), spec)
    n = spec.samples
    k = jnp.int32(0)
    for i in range(n):  # the number of leading free samples
        f = np.float32(i + 1) / np.float32(n)
        ok = _free(g, pose[0] + f * dx, pose[1] + f * dy)
        k = k + ((k == i) & ok).astype(jnp.int32)
        if (i % SWEEP_GROUP == SWEEP_GROUP - 1) or i == n - 1:
            k = stage(k, spec)
    collided = k < n
    q = k
    for j in range(spec.bisections):
        mid = (2 * q + 1).astype(jnp.float32) / np.float32(n * 2 ** (j + 1))
        ok = _free(g, pose[0] + mid * dx, pose[1] + mid * dy)
        q = stage(2 * q + ok.astype(jnp.int32), spec)
    f = jnp.where(collided, q.astype(jnp.float32) / np.float32(n * 2 ** spec.bisections), 1.0)
    return jnp.stack([pose[0] + f * dx, pose[1] + f * dy, yaw]), collided


def draw_step(key: jax.Array, spec: StepSpec, shape: tuple[int, ...] = ()) -> dict:
    """The random numbers `step_with` needs for `shape` steps (see `noise.draw`)."""
    return draw(key, spec.noise, spec.odometry, shape)


def step_with(rand: dict, scene: Scene, state: WalkState, action: jax.Array,
              params: WalkParams, spec: StepSpec) -> tuple[WalkState, dict]:
    """One step of one agent given its random numbers (`draw_step`).

    Returns the new state and info {'motion': sampled motion (3,), 'collided': a forward
    move was stopped by an obstacle, 'clipped': any motion was stopped}.
    scene: unbatched `Scene`, or its `grid_of(scene, params.radius)`: a `Scene` has its
    clearance table packed on every call, so pass the `Grid` when stepping one scene
    many times. action: () int32 in 0..3.
    """
    gather = spec.form == "plain"
    motion = sample_actuation(rand, action, params.noise, spec.noise, gather=gather)
    pose, clipped = resolve_motion(scene, state.pose, motion, params.radius, spec)
    # The bump sensor reports forward moves that were stopped. A turn's small noisy
    # translation is clipped the same way (the body never enters an obstacle) but a
    # robot turning in place against a wall does not register a bump.
    collided = clipped & (action == FORWARD)
    if spec.odometry == "ans":
        reading = relative(state.pose, pose) + sample_odometry_error(rand, action, params.noise,
                                                                    gather=gather)
    else:
        # dead reckoning from the commanded motion; a forward move that bumped is assumed
        # not to have moved (the bump sensor tells the agent it was stopped)
        # (per component: a `where` over the stacked (3,) vector makes XLA's CPU backend
        # transpose it under vmap and run the step's last loop unvectorised)
        cmd = commanded(action, params.noise, gather=gather)
        moved = jnp.where(collided, 0.0, 1.0).astype(cmd.dtype)
        reading = jnp.stack([cmd[0] * moved, cmd[1] * moved, cmd[2]])
    est = compose(state.est_pose, reading)
    new = WalkState(pose=pose, est_pose=est, collided=collided, t=state.t + 1)
    return new, {"motion": motion, "collided": collided, "clipped": clipped}


def step(key: jax.Array, scene: Scene, state: WalkState, action: jax.Array,
         params: WalkParams, spec: StepSpec) -> tuple[WalkState, dict]:
    """One step of one agent: `step_with(draw_step(key, spec), ...)`, its random numbers
    drawn from `jax.random` with `key`. Not the generator `rollout` uses: for its walks,
    step with `walk.step` (counter-based words of the walk's seed and step index)."""
    return step_with(draw_step(key, spec), scene, state, action, params, spec)
