"""Collision-replay labels (the paper's Sec. 3.3): steps to the next collision, egocentric
samples, and remote samples by "unwinding twice".

Walk records follow `crjax.sim.walk.Trajectory`: step t starts at pose[t] / est_pose[t]
(x m, y m, yaw rad, yaw counter-clockwise), takes action[t] (`config.FORWARD`,
`TURN_LEFT`, `TURN_RIGHT`, `TURN_AROUND`) and collided[t] says its forward move was
stopped by an obstacle.

Labels. For step t let c be the first colliding step >= t. label(t) is the number of
forward moves in [t, c) (turns do not count; the colliding step itself is 0), clipped at
`cap` (class `cap` means "cap or more"; classes 0..cap, cap + 1 of them). After the last
collision of a walk the label is only known when at least `cap` forward moves remain
(then it is `cap`); otherwise the step is censored: known = False and label = UNKNOWN
(-1).

Remote samples ("unwinding twice"). For a camera step i and a later labelled step j > i,
the (dead-reckoned, i.e. estimated) position of step j is projected onto the floor in
the image of step i; that pixel gets step j's label, conditioned on step j's heading in
camera i's frame and the point's z-depth. Estimated poses are used on purpose, so
actuation noise reaches the labels as in the paper. Only points inside the evaluation
square in front of camera i that project into the image are candidates; occluded points
are kept (the paper labels them too), `visible` flags them.

Conventions:
- Ground frame of camera i: forward (m, along its yaw), left (m), heading = yaw_j - yaw_i
  wrapped to (-pi, pi], positive = counter-clockwise (to the left).
- Pixel coordinates are continuous (x = column, y = row, row downward) in pixel units;
  pixel k spans [k, k + 1) and its centre is k + 0.5 (the renderer's convention), so
  `floor(pixel)` is the containing pixel and pixel - 0.5 is a bilinear sampler's
  "centre-indexed" coordinate.
- Depth is z-depth along the camera's optical axis (as `RenderOutput.depth`).

Everything is a pure, jit- and vmap-compatible function of arrays with fixed shapes and
validity masks.
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from crjax.config import FORWARD, TURN_AROUND, TURN_LEFT, TURN_RIGHT, CameraConfig, ConfigError

UNKNOWN = -1
"""Label value of censored steps (known = False)."""

# egocentric next-action classes
EGO_LEFT, EGO_FORWARD, EGO_RIGHT = 0, 1, 2
EGO_ACTION_NAMES = ("turn_left", "forward", "turn_right")
EGO_INVALID = -1
"""Egocentric next-action class of a turn-around step (never a valid sample)."""


@dataclasses.dataclass(frozen=True)
class ReplayConfig:
    """Collision-replay label settings.

    cap: label cap k (classes 0..k-1 and k = "k or more"; the paper's k = 10).
    square_near: distance (m) in front of camera i where the label / evaluation square
        starts. square_size: its side (m): the square spans forward in
        [square_near, square_near + square_size] and left in [-size/2, size/2] in camera
        i's ground frame.
    """

    cap: int = 10
    square_near: float = 0.5
    square_size: float = 4.0

    def __post_init__(self):
        if not (isinstance(self.cap, (int, np.integer)) and not isinstance(self.cap, bool)
                and 1 <= self.cap <= 1000):
            raise ConfigError(f"replay.cap: must be an integer in [1, 1000] (got {self.cap!r})")
        for f, lo in (("square_near", 0.0), ("square_size", None)):
            v = getattr(self, f)
            ok = (isinstance(v, (int, float, np.floating)) and not isinstance(v, bool)
                  and math.isfinite(v))
            ok = ok and (v >= lo if lo is not None else v > 0)
            if not ok:
                what = ("a finite number >= 0 m" if lo is not None
                        else "a positive finite number of m")
                raise ConfigError(f"replay.{f}: must be {what} (got {v!r})")

    @property
    def num_classes(self) -> int:
        return self.cap + 1


# ------------------------------------------------------------------ labels
def _check_cap(cap) -> int:
    if not (isinstance(cap, (int, np.integer)) and not isinstance(cap, bool) and cap >= 1):
        raise ConfigError(f"replay.cap: must be an integer >= 1 (got {cap!r})")
    return int(cap)


def steps_to_collision(action: jax.Array, collided: jax.Array, cap: int = 10):
    """Forward moves until the next collision, per step.

    action: (..., T) int; collided: (..., T) bool (the step's forward move was stopped;
    any step flagged collided counts as a collision at 0 steps). cap: static int.
    Returns (label (..., T) int32 in [0, cap] or UNKNOWN = -1, known (..., T) bool):
    label(t) = min(cap, #forward moves in [t, c)) with c the first colliding step >= t;
    with no collision at or after t, label = cap and known if at least cap forward moves
    remain in [t, T), else censored (known False, label -1).
    Vectorised by reverse cumulative sums and a reverse cumulative min (no loop over T).
    """
    cap = _check_cap(cap)
    action = jnp.asarray(action)
    collided = jnp.asarray(collided, bool)
    T = action.shape[-1]
    fwd = ((action == FORWARD) & ~collided).astype(jnp.int32)
    # n[t] = # non-colliding forward moves in [t, T); n[T] = 0
    n = jnp.flip(jnp.cumsum(jnp.flip(fwd, -1), axis=-1), -1)
    n_ext = jnp.concatenate([n, jnp.zeros(n.shape[:-1] + (1,), jnp.int32)], -1)
    idx = jnp.broadcast_to(jnp.arange(T, dtype=jnp.int32), action.shape)
    cidx = jnp.where(collided, idx, T)
    nxt = jnp.flip(jax.lax.cummin(jnp.flip(cidx, -1), axis=cidx.ndim - 1), -1)  # first c >= t
    n_at_c = jnp.take_along_axis(n_ext, nxt, axis=-1)
    steps = n - n_at_c
    has_coll = nxt < T
    known = has_coll | (n >= cap)
    label = jnp.where(known, jnp.minimum(steps, cap), UNKNOWN).astype(jnp.int32)
    return label, known


def sample_mask(action: jax.Array, known: jax.Array) -> jax.Array:
    """(..., T) bool: steps usable as samples: known labels, excluding turn-around steps.

    action, known: (..., T). The policy forces a turn-around right after every collision:
    such a step starts facing the wall it just hit (its pose and image), but its label
    counts the moves made after turning 180 degrees away, and its action is not a
    random choice, so it would bias the labels (long times attached to headings that
    face a wall one step away)."""
    return jnp.asarray(known, bool) & (jnp.asarray(action) != TURN_AROUND)


@struct.dataclass
class EgoSamples:
    """Egocentric samples, one per step (..., T).

    next_action: int32 class of the step's action: EGO_LEFT 0 (turn_left), EGO_FORWARD 1
        (forward), EGO_RIGHT 2 (turn_right), EGO_INVALID -1 (turn_around).
    label: int32 steps to collision (UNKNOWN -1 where censored).
    valid: bool, `sample_mask` (known and not a turn-around).
    """

    next_action: jax.Array
    label: jax.Array
    valid: jax.Array


def egocentric_samples(action: jax.Array, collided: jax.Array, cap: int = 10) -> EgoSamples:
    """Egocentric samples (observation of step t, next action = action[t], label(t)) for
    walks action, collided (..., T). See `EgoSamples` for the class mapping."""
    action = jnp.asarray(action)
    label, known = steps_to_collision(action, collided, cap)
    table = jnp.full((4,), EGO_INVALID, jnp.int32)
    table = (table.at[FORWARD].set(EGO_FORWARD).at[TURN_LEFT].set(EGO_LEFT)
             .at[TURN_RIGHT].set(EGO_RIGHT))
    cls = table[jnp.clip(action, 0, 3)]
    cls = jnp.where((action >= 0) & (action <= 3), cls, EGO_INVALID)
    valid = sample_mask(action, known) & (cls != EGO_INVALID)
    return EgoSamples(next_action=cls, label=label, valid=valid)


# ------------------------------------------------------------------ geometry
def wrap_pi(a: jax.Array) -> jax.Array:
    """Wrap radians into (-pi, pi]."""
    a = jnp.asarray(a, jnp.float32)
    w = -(jnp.mod(-a + np.float32(np.pi), np.float32(2 * np.pi)) - np.float32(np.pi))
    return jnp.where((a > -np.float32(np.pi)) & (a <= np.float32(np.pi)), a, w)


def ground_frame(cam_pose: jax.Array, pose: jax.Array):
    """Pose(s) (..., 3) in the ground frame of camera pose cam_pose (3,).
    Returns (forward (...,) m, left (...,) m, heading (...,) rad = yaw - cam yaw wrapped to
    (-pi, pi], positive counter-clockwise)."""
    cam_pose = jnp.asarray(cam_pose, jnp.float32)
    pose = jnp.asarray(pose, jnp.float32)
    c, s = jnp.cos(cam_pose[2]), jnp.sin(cam_pose[2])
    dx, dy = pose[..., 0] - cam_pose[0], pose[..., 1] - cam_pose[1]
    return c * dx + s * dy, -s * dx + c * dy, wrap_pi(pose[..., 2] - cam_pose[2])


def _focal(camera: CameraConfig) -> float:
    return (camera.width / 2.0) / math.tan(math.radians(camera.hfov_deg) / 2.0)


def floor_projection(cam_pose: jax.Array, point_xy: jax.Array, camera: CameraConfig):
    """Project floor points (z = 0) into the image of a camera at cam_pose (3,) (x, y, yaw;
    the camera is camera.height_m above the floor, pitched by camera.pitch_deg), the exact
    inverse of `crjax.render`.

    point_xy: (..., 2) world (x, y) m.
    Returns (pixel (..., 2) float32 continuous (x column, y row), pixel k's centre at
    k + 0.5; depth (...,) float32 z-depth in m along the optical axis; in_image (...,)
    bool: in front of the camera (depth > 1e-6) and 0 <= x < W, 0 <= y < H).
    Pixel and depth are finite garbage where depth <= 0.
    """
    point_xy = jnp.asarray(point_xy, jnp.float32)
    cam_pose = jnp.asarray(cam_pose, jnp.float32)
    c, s = jnp.cos(cam_pose[2]), jnp.sin(cam_pose[2])
    dx, dy = point_xy[..., 0] - cam_pose[0], point_xy[..., 1] - cam_pose[1]
    fwd, left = c * dx + s * dy, -s * dx + c * dy
    p = math.radians(camera.pitch_deg)
    cp, sp = np.float32(math.cos(p)), np.float32(math.sin(p))
    h = np.float32(camera.height_m)
    # camera axes in (forward, right, up): optical o = (cos p, 0, sin p), right (0, 1, 0),
    # down d = (sin p, 0, -cos p); the point is (fwd, -left, -h)
    z = fwd * cp - h * sp
    ok = z > 1e-6
    zs = jnp.where(ok, z, 1.0)
    f = np.float32(_focal(camera))
    u = -left / zs
    v = (fwd * sp + h * cp) / zs
    x = u * f + np.float32(camera.width / 2.0)
    y = v * f + np.float32(camera.height / 2.0)
    in_image = ok & (x >= 0) & (x < camera.width) & (y >= 0) & (y < camera.height)
    return jnp.stack([x, y], -1), z, in_image


def floor_depth_at_rows(row: jax.Array, camera: CameraConfig) -> jax.Array:
    """z-depth (m) of the floor seen at continuous row coordinate(s) `row` (pixel centre
    k + 0.5) of an unoccluded floor; inf where the row looks at or above the horizon."""
    f = _focal(camera)
    p = math.radians(camera.pitch_deg)
    v = (jnp.asarray(row, jnp.float32) - camera.height / 2.0) / f
    den = v * math.cos(p) - math.sin(p)  # -dz of the unit-forward ray
    return jnp.where(den > 1e-9, camera.height_m / jnp.where(den > 1e-9, den, 1.0), jnp.inf)


def visible(depth_image: jax.Array, pixel: jax.Array, depth: jax.Array, rel_tol: float = 0.03,
            camera: CameraConfig | None = None) -> jax.Array:
    """Whether floor points are visible in a frame: the rendered depth of the pixel that
    contains the point (floor(pixel)) is not much smaller than the point's depth.

    depth_image: (H, W) z-depth m; pixel: (..., 2) continuous (x, y) as from
    `floor_projection`; depth: (...,) the point's z-depth m. rel_tol: relative slack.
    camera: pass it (recommended). Then the reference depth is min(point depth,
    unoccluded floor depth at the containing pixel's centre row, camera.max_depth): the
    renderer reports the floor at the pixel centre, and within one pixel the floor depth
    varies by about depth^2 cos(pitch) / (f h), 10-30 % several metres away, so without
    `camera` (reference = the point's own depth) far visible points are often flagged
    occluded at rel_tol 0.03 (use ~0.1 there).
    Returns (...,) bool, False outside the image. A flag, not a filter: the paper labels
    occluded points too.
    """
    depth_image = jnp.asarray(depth_image, jnp.float32)
    H, W = depth_image.shape[-2:]
    pixel = jnp.asarray(pixel, jnp.float32)
    col = jnp.floor(pixel[..., 0]).astype(jnp.int32)
    row = jnp.floor(pixel[..., 1]).astype(jnp.int32)
    inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
    d = depth_image[jnp.clip(row, 0, H - 1), jnp.clip(col, 0, W - 1)]
    ref = jnp.asarray(depth, jnp.float32)
    if camera is not None:
        centre = floor_depth_at_rows(row.astype(jnp.float32) + 0.5, camera)
        ref = jnp.minimum(jnp.minimum(ref, centre), np.float32(camera.max_depth))
    return inside & (d >= ref * (1.0 - rel_tol))


# ------------------------------------------------------------------ remote samples
@struct.dataclass
class RemoteCandidates:
    """Remote candidates of camera step i, one per step j (T,).

    pixel (T, 2) float32 continuous (x col, y row) of j's estimated position on the floor
    in image i; heading (T,) rad yaw_j - yaw_i wrapped to (-pi, pi] (ccw positive);
    depth (T,) z-depth m; label (T,) int32; collided (T,) bool (free-space baseline:
    step j's sample is "collided or not"); ground (T, 2) (forward, left) m in camera i's
    ground frame; mask (T,) bool: j > i, valid_j, inside the square, in the image.
    """

    pixel: jax.Array
    heading: jax.Array
    depth: jax.Array
    label: jax.Array
    collided: jax.Array
    ground: jax.Array
    mask: jax.Array


@struct.dataclass
class RemoteSamples:
    """n samples drawn from `RemoteCandidates`: index (n,) int32 step j (0 where not
    valid), the candidate fields gathered at index, and mask (n,) (False for padding
    when fewer than n candidates exist)."""

    index: jax.Array
    pixel: jax.Array
    heading: jax.Array
    depth: jax.Array
    label: jax.Array
    collided: jax.Array
    ground: jax.Array
    mask: jax.Array


def in_square(forward: jax.Array, left: jax.Array, config: ReplayConfig) -> jax.Array:
    """Whether ground-frame points lie in the label / evaluation square (bounds inclusive)."""
    half = config.square_size / 2.0
    return ((forward >= config.square_near) & (forward <= config.square_near + config.square_size)
            & (left >= -half) & (left <= half))


def remote_candidates(est_pose: jax.Array, label: jax.Array, valid: jax.Array,
                      collided: jax.Array, i, camera: CameraConfig,
                      config: ReplayConfig = ReplayConfig()) -> RemoteCandidates:
    """Remote candidates ("unwinding twice") for camera step i of one walk.

    est_pose: (T, 3) estimated (dead-reckoned) poses at the start of each step;
    label, valid, collided: (T,) from `steps_to_collision` / `sample_mask` and the walk;
    i: int scalar (may be traced). Step j's estimated position is taken into camera i's
    ground frame and projected onto the floor of image i. See `RemoteCandidates`.
    """
    est_pose = jnp.asarray(est_pose, jnp.float32)
    T = est_pose.shape[0]
    cam = jax.lax.dynamic_index_in_dim(est_pose, jnp.asarray(i, jnp.int32), 0, keepdims=False)
    fwd, left, heading = ground_frame(cam, est_pose)
    pixel, depth, in_img = floor_projection(cam, est_pose[:, :2], camera)
    later = jnp.arange(T) > jnp.asarray(i, jnp.int32)
    mask = later & jnp.asarray(valid, bool) & in_square(fwd, left, config) & in_img
    return RemoteCandidates(pixel=pixel, heading=heading, depth=depth,
                            label=jnp.asarray(label, jnp.int32),
                            collided=jnp.asarray(collided, bool),
                            ground=jnp.stack([fwd, left], -1), mask=mask)


def sample_remote(key: jax.Array, candidates: RemoteCandidates, n: int) -> RemoteSamples:
    """n candidates drawn uniformly without replacement among mask == True (Gumbel top-k
    on masked scores; deterministic per key). When fewer than n are available all of
    them are taken and the rest is padding with mask False. n: static int <= T."""
    T = candidates.mask.shape[-1]
    if not (isinstance(n, (int, np.integer)) and 1 <= n <= T):
        raise ValueError(f"n must be an integer in [1, T={T}] (got {n!r})")
    g = jax.random.gumbel(key, (T,), jnp.float32)
    score = jnp.where(candidates.mask, g, -jnp.inf)
    top, idx = jax.lax.top_k(score, int(n))
    ok = top > -jnp.inf
    idx = jnp.where(ok, idx, 0).astype(jnp.int32)
    take = lambda x: x[idx]  # noqa: E731
    return RemoteSamples(index=idx, pixel=take(candidates.pixel), heading=take(candidates.heading),
                         depth=take(candidates.depth), label=take(candidates.label),
                         collided=take(candidates.collided), ground=take(candidates.ground),
                         mask=ok)
