"""Training batches rendered on the fly from stored walks.

A dataset holds scenes and poses only; every batch renders its frames with the same
jitted renderer that `crjax data --images` uses (so the pixels are bit-identical to
materialised images) and computes its collision-replay samples with `crjax.datasets.replay`.
A batch is a pure function of (walk data, key) and the key of step s is
`fold_in(key(seed), s)`: a resumed run sees exactly the data an uninterrupted one
would, whatever the number of devices.

Remote batch (B frames, P points each): image (B,H,W,3) uint8; pixel (B,P,2) float32
(x col, y row; pixel k's centre at k + 0.5); heading (B,P) rad, in camera i's frame;
depth (B,P) m, z-depth of the floor point; label (B,P) int32 steps to collision
(0..cap, cap = "cap or more"); collided (B,P) bool (free-space target); mask (B,P) bool
(valid collision-replay sample); free_mask (B,P) bool (valid free-space sample);
visible (B,P) bool (the point is not occluded in the frame); frame (B,3) int32 the
(scene, walk, step) the frame was rendered from.
Egocentric batch: image (B,h,w,3) uint8; action (B,) int32 next action (0 left,
1 forward, 2 right); label (B,) int32; mask (B,) bool; frame (B,3) int32; and for a
model that hears (`model.sensor` echo or fused) echo (B,F,T,2) float32, the binaural
spectrogram at the frame's pose (`crjax.echo.features`), its ears exchanged where the
frame is mirrored.
Supervised batch (the encoder-decoder baseline, n = model.out_size): image (B,H,W,3)
uint8; target (B,n,n) float32 = 1 - gt_free: 1 where the `crjax.evaluate.eval_grid`
point (of the run's replay square, same orientation: row 0 far, column 0 left) is not
navigable, following the project's convention for `floorplan_bce` / SupervisedModel
(sigmoid(logit) = P(occupied)); free (B,n,n) bool = `frame_targets(...)["gt_free"]`
itself; mask (B,n,n) bool, all True: every point of the square is supervised (the paper
decodes the whole square; ground truth exists everywhere, also where the floor is
occluded or, at the near corners, outside the view); covered (B,n,n) bool, the point
projects into the image (the evaluation mask); frame (B,3) int32. Its frames are drawn
uniformly over all (scene, walk, step) and rendered at the true pose, which is also
where the ground truth is taken (the dense target needs no collision labels). The flip
mirrors the image and the target's columns together (the grid is symmetric about the
optical axis, so column c of the mirrored frame is column n - 1 - c); there is no image
shift for this task (a shifted image would no longer match its target; `shift_frac` is
ignored).
Depth batch (the predicted-depthmap baseline's network): image (B,H,W,3) uint8; depth
(B,H,W) float32 the renderer's z-depth (m) of the same frame, mirrored and shifted
with the image; mask (B,H,W) bool, False on the columns an image shift uncovers;
frame (B,3) int32. Frames uniform over all (scene, walk, step), at the true pose.
"""
from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from crjax.datasets import replay
from crjax.datasets.dataset import load_split, scenes_from_chunk
from crjax.datasets.grid import eval_grid, frame_targets

from ..config import TURN_AROUND
from ..echo.features import features, swap_ears
from ..echo.trace import prepare, scene_clearance
from ..render import cached_renderer
from ..scene.core import Scene, index_scene
from .config import BATCH_FIELDS, TrainConfig
from .memo import cached

_KEYS = ("pose", "est_pose", "action", "collided")


@struct.dataclass
class WalkData:
    """One split's walks on the device. scenes: stacked `Scene` (S scenes); pose,
    est_pose: (S,N,T,3); action (S,N,T) int32; collided (S,N,T) bool; label (S,N,T)
    int32 steps to collision; valid (S,N,T) bool usable collision-replay samples;
    free_valid (S,N,T) bool usable free-space samples (every step but turn-arounds);
    ego_index (F,) int32 flat indices of the frames with a valid egocentric sample;
    clear (S, gh, gw) int8 each scene's `crjax.echo.trace.scene_clearance`, kept for a
    model that hears (the echoes of every frame walk its scene's grid), else None."""

    scenes: Scene
    pose: jax.Array
    est_pose: jax.Array
    action: jax.Array
    collided: jax.Array
    label: jax.Array
    valid: jax.Array
    free_valid: jax.Array
    ego_index: jax.Array
    clear: jax.Array | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.action.shape)  # type: ignore[return-value]


def load_walk_data(path: str | Path, split: str, config: TrainConfig, *,
                   max_scenes: int | None = None) -> WalkData:
    """Scenes, walks and labels of `split` of the dataset at `path` (first `max_scenes`)."""
    arrays = load_split(path, split)
    if max_scenes is not None:
        arrays = {k: v[:max_scenes] for k, v in arrays.items()}
    if arrays["pose"].shape[0] == 0:
        from crjax.datasets.dataset import DatasetError

        raise DatasetError(f"{path}: split {split!r} has no scenes to train on")
    scenes = scenes_from_chunk(arrays)
    rc = config.replay_config()
    action = jnp.asarray(arrays["action"], jnp.int32)
    collided = jnp.asarray(arrays["collided"], bool)
    label, known = replay.steps_to_collision(action, collided, rc.cap)
    valid = replay.sample_mask(action, known)
    ego = replay.egocentric_samples(action, collided, rc.cap)
    ego_index = np.flatnonzero(np.asarray(ego.valid).reshape(-1)).astype(np.int32)
    if ego_index.size == 0:
        ego_index = np.zeros((1,), np.int32)
    clear = None
    if config.model_config().sensor != "rgb":
        clear = jax.jit(lambda sc: jax.lax.map(scene_clearance, sc))(scenes)
    return WalkData(scenes=scenes, pose=jnp.asarray(arrays["pose"]),
                    est_pose=jnp.asarray(arrays["est_pose"]), action=action,
                    collided=collided, label=label, valid=valid,
                    free_valid=action != TURN_AROUND, ego_index=jnp.asarray(ego_index),
                    clear=clear)


# ------------------------------------------------------------------ augmentation
def _augment_image(img: jax.Array, flip: jax.Array, dx: jax.Array) -> jax.Array:
    """(H,W,C) mirrored left-right if `flip`, then shifted right by integer dx pixels
    (uncovered columns black). One gather of the source columns, so XLA computes every
    rendered pixel once (a `where` between the image and its mirror would render twice)."""
    W = img.shape[1]
    src = jnp.arange(W) - dx
    ok = (src >= 0) & (src < W)
    src = jnp.clip(src, 0, W - 1)
    src = jnp.where(flip, W - 1 - src, src)
    out = jnp.take(img, src, axis=1)
    return jnp.where(ok[None, :, None], out, jnp.zeros_like(out))


def _flip_shift(key, config: TrainConfig, train: bool):
    """(flip bool, dx int32) for one frame; no augmentation when not training."""
    kf, ks = jax.random.split(key)
    if not train:
        return jnp.bool_(False), jnp.int32(0)
    flip = jax.random.bernoulli(kf) if config.flip else jnp.bool_(False)
    sd = config.shift_frac * config.camera.width
    dx = jnp.round(sd * jax.random.normal(ks)).astype(jnp.int32) if sd > 0 else jnp.int32(0)
    return flip, dx


# ------------------------------------------------------------------ batches
FRAME_PROPOSALS = 8


def _valid_for(data: WalkData, config: TrainConfig) -> jax.Array:
    return data.free_valid if config.loss == "free_space" else data.valid


def pick_remote_frame(key, data: WalkData, config: TrainConfig):
    """(s, n, i, candidates) of one camera frame, drawn with probability close to
    proportional to its number of remote candidates (among FRAME_PROPOSALS uniform
    proposals), so that sampling frame then point approximates sampling the (frame,
    point) pairs of the dataset uniformly, as an epoch over all pairs would."""
    S, N, T = data.shape
    cam, rc = config.camera, config.replay_config()
    valid = _valid_for(data, config)
    k_s, k_n, k_i, k_c = jax.random.split(key, 4)
    K = FRAME_PROPOSALS
    s = jax.random.randint(k_s, (K,), 0, S)
    n = jax.random.randint(k_n, (K,), 0, N)
    i = jax.random.randint(k_i, (K,), 0, T - 1)
    cands = jax.vmap(lambda s_, n_, i_: replay.remote_candidates(
        data.est_pose[s_, n_], data.label[s_, n_], valid[s_, n_], data.collided[s_, n_], i_,
        cam, rc))(s, n, i)
    count = cands.mask.sum(-1).astype(jnp.float32)
    logits = jnp.where(count > 0, jnp.log(jnp.maximum(count, 1.0)), -1e9)
    k = jax.random.categorical(k_c, logits)
    return s[k], n[k], i[k], jax.tree.map(lambda x: x[k], cands)


def _sample(key, cand, n: int):
    """`replay.sample_remote` of n points, padded (mask False) when walks are shorter
    than n steps."""
    T = cand.mask.shape[-1]
    smp = replay.sample_remote(key, cand, min(n, T))
    if n <= T:
        return smp
    pad = lambda x: jnp.concatenate([x, jnp.zeros((n - T,) + x.shape[1:], x.dtype)])  # noqa: E731
    return jax.tree.map(pad, smp)


def _occupied_samples(key, scene: Scene, pose: jax.Array, config: TrainConfig):
    """The `occupied_points` diagnostic (`TrainConfig`): points uniform on the square,
    labelled 0 steps at a random heading where truly occupied and in view (privileged
    ground truth), masked out elsewhere. (ground (M,2), heading (M,), label (M,), mask (M,))."""
    rc, M = config.replay_config(), config.occupied_points
    k_g, k_h = jax.random.split(key)
    lo = jnp.array([rc.square_near, -rc.square_size / 2], jnp.float32)
    ground = lo + rc.square_size * jax.random.uniform(k_g, (M, 2))
    tg = frame_targets(scene, pose, config.camera, ground)
    heading = jax.random.uniform(k_h, (M,), minval=-jnp.pi, maxval=jnp.pi)
    return ground, heading, jnp.zeros((M,), jnp.int32), tg["covered"] & ~tg["gt_free"]


def _remote_frame(key, data: WalkData, config: TrainConfig, render_fn, train: bool):
    cam, rc = config.camera, config.replay_config()
    k_f, k_pts, k_aug, k_jit = jax.random.split(key, 4)
    s, n, i, cand = pick_remote_frame(k_f, data, config)
    scene = index_scene(data.scenes, s)
    out = render_fn(scene, data.pose[s, n, i])
    smp = _sample(k_pts, cand, config.points_per_frame)
    ground = smp.ground
    if train and config.jitter_m > 0:
        ground = ground + config.jitter_m * jax.random.normal(k_jit, ground.shape)
    pixel, depth, in_img = replay.floor_projection(jnp.zeros(3, jnp.float32), ground, cam)
    inside = replay.in_square(ground[..., 0], ground[..., 1], rc)
    mask = smp.mask & in_img & inside
    heading, label, collided = smp.heading, smp.label, smp.collided
    if config.occupied_points:
        k_occ = jax.random.fold_in(key, 1)  # the method's own keys stay as they were
        g_o, h_o, l_o, m_o = _occupied_samples(k_occ, scene, data.pose[s, n, i], config)
        p_o, d_o, _ = replay.floor_projection(jnp.zeros(3, jnp.float32), g_o, cam)
        pixel, depth = jnp.concatenate([pixel, p_o]), jnp.concatenate([depth, d_o])
        heading, label = jnp.concatenate([heading, h_o]), jnp.concatenate([label, l_o])
        collided = jnp.concatenate([collided, jnp.zeros_like(m_o)])
        mask = jnp.concatenate([mask, m_o])
    visible = replay.visible(out.depth, pixel, depth, camera=cam)
    flip, dx = _flip_shift(k_aug, config, train)
    W = cam.width
    px = jnp.where(flip, W - pixel[..., 0], pixel[..., 0]) + dx.astype(jnp.float32)
    heading = jnp.where(flip, -heading, heading)
    mask = mask & (px >= 0) & (px < W)
    image = _augment_image(out.rgb, flip, dx)
    return {"image": image, "pixel": jnp.stack([px, pixel[..., 1]], -1),
            "heading": heading, "depth": depth, "label": label,
            "collided": collided, "mask": mask, "free_mask": mask, "visible": visible,
            "frame": jnp.stack([s, n, i]).astype(jnp.int32)}


def _ego_frame(key, data: WalkData, config: TrainConfig, render_fn, train: bool):
    S, N, T = data.shape
    k_f, k_aug = jax.random.split(key)
    j = jax.random.randint(k_f, (), 0, data.ego_index.shape[0])
    flat = data.ego_index[j]
    s, rem = flat // (N * T), flat % (N * T)
    n, i = rem // T, rem % T
    rc = config.replay_config()
    ego = replay.egocentric_samples(data.action[s, n], data.collided[s, n], rc.cap)
    out = render_fn(index_scene(data.scenes, s), data.pose[s, n, i])
    flip, dx = _flip_shift(k_aug, config, train)
    a = ego.next_action[i]
    a = jnp.where(flip, 2 - a, a)  # mirrored: a left turn looks like a right turn
    batch = {"image": _augment_image(out.rgb, flip, dx), "action": a.astype(jnp.int32),
             "label": ego.label[i], "mask": ego.valid[i],
             "frame": jnp.stack([s, n, i]).astype(jnp.int32)}
    if config.model_config().sensor != "rgb":  # mirrored: the ears change places
        scene = index_scene(data.scenes, s)
        heard = scene if data.clear is None else prepare(scene, data.clear[s])
        batch["echo"] = swap_ears(features(heard, data.pose[s, n, i]), flip)
    return batch


def supervised_grid(config: TrainConfig) -> jax.Array:
    """(n, n, 2) ground-frame points of the supervised task's floorplan: `eval_grid` with
    n = model.out_size on the run's replay square."""
    return eval_grid(config.model_config().out_size, config.replay_config())


def _uniform_frame(key, data: WalkData):
    """(s, n, i) of a frame drawn uniformly over all (scene, walk, step)."""
    S, N, T = data.shape
    k_s, k_n, k_i = jax.random.split(key, 3)
    return (jax.random.randint(k_s, (), 0, S), jax.random.randint(k_n, (), 0, N),
            jax.random.randint(k_i, (), 0, T))


def _supervised_frame(key, data: WalkData, config: TrainConfig, render_fn, train: bool):
    k_f, k_aug = jax.random.split(key)
    s, n, i = _uniform_frame(k_f, data)
    scene, pose = index_scene(data.scenes, s), data.pose[s, n, i]
    out = render_fn(scene, pose)
    tg = frame_targets(scene, pose, config.camera, supervised_grid(config))
    flip, _ = _flip_shift(k_aug, config, train)  # no shift: the target cannot follow it
    free = jnp.where(flip, tg["gt_free"][:, ::-1], tg["gt_free"])
    covered = jnp.where(flip, tg["covered"][:, ::-1], tg["covered"])
    return {"image": _augment_image(out.rgb, flip, jnp.int32(0)),
            "target": (~free).astype(jnp.float32), "free": free,
            "mask": jnp.ones(free.shape, bool), "covered": covered,
            "frame": jnp.stack([s, n, i]).astype(jnp.int32)}


def _depth_frame(key, data: WalkData, config: TrainConfig, render_fn, train: bool):
    k_f, k_aug = jax.random.split(key)
    s, n, i = _uniform_frame(k_f, data)
    out = render_fn(index_scene(data.scenes, s), data.pose[s, n, i])
    flip, dx = _flip_shift(k_aug, config, train)
    depth = _augment_image(out.depth[..., None], flip, dx)[..., 0]
    return {"image": _augment_image(out.rgb, flip, dx), "depth": depth,
            "mask": depth > 0, "frame": jnp.stack([s, n, i]).astype(jnp.int32)}


_FRAME_FNS = {"remote": _remote_frame, "egocentric": _ego_frame,
              "supervised": _supervised_frame, "depth": _depth_frame}


@cached(fields=BATCH_FIELDS)
def make_batch_fn(config: TrainConfig, *, train: bool = True, batch: int | None = None,
                  sharded: bool = False):
    """A jitted `batch_fn(data: WalkData, key) -> batch dict` of `batch` (default
    `config.batch_frames`) frames. With `train`, augmentations are applied. sharded:
    the batch axis of the outputs is split over all devices, of every process of a
    multi-process run (data parallel; each device makes its own frames)."""
    B = int(batch or config.batch_frames)
    render_fn = cached_renderer(config.camera)
    frame = _FRAME_FNS[config.task]

    def frames(keys: jax.Array, data: WalkData) -> dict:
        return jax.vmap(lambda k: frame(k, data, config, render_fn, train))(keys)

    if not sharded:
        return jax.jit(lambda data, key: frames(jax.random.split(key, B), data))
    from jax.sharding import PartitionSpec

    from crjax.cluster import data_mesh

    # each device makes the frames of its keys from its own copy of the data: a program
    # without collectives (XLA's partitioning of the plain vmap inserted an all-gather
    # and 8 scalar all-reduces, which cost a round trip each between processes)
    local = jax.shard_map(frames, mesh=data_mesh(),
                          in_specs=(PartitionSpec("data"), PartitionSpec()),
                          out_specs=PartitionSpec("data"))
    return jax.jit(lambda data, key: local(jax.random.split(key, B), data))


def step_key(seed: int, step) -> jax.Array:
    """The data key of optimiser step `step` (the same on every resume)."""
    return jax.random.fold_in(jax.random.key(seed), step)


def val_key(seed: int) -> jax.Array:
    return jax.random.fold_in(jax.random.key(seed ^ 0x5EED), 0)


# ------------------------------------------------------------------ label prior
def label_prior(data: WalkData, config: TrainConfig, *, batches: int = 64,
                key: jax.Array | None = None) -> np.ndarray:
    """(cap+1,) log frequencies of the training labels, measured on samples drawn the
    way training draws them (add-one smoothed): the label-frequency prior.
    The supervised and depth tasks have no step labels: they get the uniform prior
    log(1 / K) (harmless; their evaluation reports no NLL)."""
    rc = config.replay_config()
    K = rc.cap + 1
    if config.task in ("supervised", "depth"):
        return np.full((K,), -np.log(K), np.float32)
    key = jax.random.key(config.seed + 1) if key is None else key
    if config.task == "egocentric":
        lab = np.asarray(data.label).reshape(-1)[np.asarray(data.ego_index)]
        counts = np.bincount(np.clip(lab, 0, K - 1), minlength=K).astype(np.float64)
    else:
        lab, m = (np.asarray(x) for x in _label_sampler(config, batches)(data, key))
        counts = np.bincount(np.clip(lab[m], 0, K - 1), minlength=K).astype(np.float64)
    p = (counts + 1.0) / (counts.sum() + K)
    return np.log(p).astype(np.float32)


@cached(fields=BATCH_FIELDS)
def _label_sampler(config: TrainConfig, batches: int):
    """jit fn(data, key) -> (labels, mask), each (batches, B, P): the labels of batch b
    drawn from `fold_in(key, b)` as a training batch draws them, the batches in one
    program (`lax.map`, one batch's memory at a time) instead of one call each."""
    B, P = config.batch_frames, config.points_per_frame

    def one(key, data):
        k_f, k_pts = jax.random.split(key)
        s, n, i, cand = pick_remote_frame(k_f, data, config)
        smp = _sample(k_pts, cand, P)
        return smp.label, smp.mask

    def batch(data, key):
        return jax.vmap(lambda k: one(k, data))(jax.random.split(key, B))

    return jax.jit(lambda data, key: jax.lax.map(
        lambda b: batch(data, jax.random.fold_in(key, b)), jnp.arange(batches)))
