"""Evaluating a trained run on a dataset split (the paper's Sec. 4.2 and 4.4 metrics).

    from crjax.evaluate.run import evaluate_run, format_table
    res = evaluate_run("out/train/remote_classification", "data")      # the test split
    print(format_table(res))

or `crjax eval --workdir W --data DATA`. Results go to W/eval/<split>_metrics.json, the
validation choices to W/eval/calibration.json (both written atomically).

Frames. The evaluated camera frames are `eval_frames(shape, frames, seed, split)`: a
seeded random subset, without replacement, of all (scene, walk, step) triples of the
split (every step of every walk is equally likely, turn-arounds and the last step
included), a pure function of (shape, seed, split); the first k of `frames` frames are
the set of `k` frames. Each frame is rendered with the run's camera at the true pose.

Remote models (task 'remote'). Per frame: one encoding of the image, then the decoder at
the n x n `grid.eval_grid(n, config.replay_config())` points (pixels and depths from
`grid.frame_targets`) x A headings (`decode.headings(A)`; A = 1, heading 0, for a
model without angle conditioning and for free-space models). The model's pixel and
depth inputs and the coverage mask come from `grid.project_grid` (pose independent, so
every frame scores the same points); the ground truth (gt_distance, gt_free, occluded)
from `grid.frame_targets` with the rendered depth. Decoding:
  classification: DF = `decode.df_from_distribution` of the softmax probabilities with
    epsilon chosen on the validation split (`decode.choose_epsilon` over EPS_CANDIDATES,
    DF MAE on covered points); floorplan: free where DF' > threshold, DF' decoded with
    the floorplan's own epsilon: (floorplan_epsilon, threshold) of FLOORPLAN_EPS (plus
    the DF epsilon) x DF_THRESHOLDS with the best mean per-frame IoU on val
    (`decode.choose_threshold`). One epsilon does not serve both: the MAE-optimal one is
    small (about 0.1: the DF is 0 at 70 % of the points), and with it almost every point
    decodes to 0 steps and the floorplan is nearly empty;
  regression_l1 / regression_l2: steps = `losses.decode_regression(out)` (log space) /
    max(out, 0); DF = `decode.df_from_regression` (min over headings); floorplan: free
    where DF > threshold (DF_THRESHOLDS, best val IoU);
  free_space: P(free) = 1 - sigmoid(free_logit); floorplan: free where P(free) >
    threshold (P_THRESHOLDS, best val IoU); DF = `baselines.floorplan_df` of the
    floorplan P(free) > df_threshold (P_DF_THRESHOLDS, best val DF MAE: a distance
    transform turns a few wrongly free cells into long distances, so the IoU's threshold
    makes a poor DF); uncovered cells count as free / unknown for the transform, like
    the outside of the square (`floorplan_df`: on the ground-truth floorplan this gives
    DF MAE 0.010 m against 0.021 m with a blocked boundary).
Only covered points (projecting inside the image) are scored. Metrics
(`metrics.Accumulator`, pooled over all covered points of all test frames): MAE, RMSE,
within (|err| < 0.25 m), overestimate, floorplan IoU (`iou`: the mean per-frame IoU, the
paper's headline; `pooled_iou` beside it), precision, recall; `occluded_free`: the same
DF metrics on covered points that are occluded in the rendered view and free
(the paper's ~22 % subset), with their share of the covered points; `chance`: the DF
metrics of the constant prediction of the training-set mean GT distance, measured over
the covered grid points of CHANCE_FRAMES seeded train frames (`eval_frames(..., seed,
'train')`); `zero`: the DF metrics of predicting 0 everywhere (all blocked: the GT DF is 0
at most points of the square in the built-in homes, so this is the bar to beat);
`all_free`: the floorplan metrics of calling every covered point free (the IoU to beat).

Supervised baseline (task 'supervised', Table 1 "Supervised"). Per frame the model's
`floorplan_logits` (B, n, n), n = model.out_size, which must equal the evaluation grid
`grid` (`EvalError` otherwise: the model has no geometry of its own, its cells are the
`eval_grid(out_size)` cells it was trained on); P(free) = `baselines.supervised_prob_free`;
floorplan: free where P(free) > threshold, DF = `baselines.floorplan_df` of the whole
predicted floorplan P(free) > df_threshold (the model predicts every cell of the square,
covered or not), both thresholds chosen on val as for the free-space model (IoU, DF MAE)
and stored in calibration.json.
Scored like the remote models: covered points only, the same metrics, occluded_free and
chance; headings = 1.

Egocentric models (task 'egocentric'). Per frame the GT is the DF at the camera,
`scene.core.distance_at(scene, pose_xy)`; classification: DF = 0.25 m x the first t at
which the maximum over the 3 next actions of the cumulative probability reaches epsilon
(`df_from_distribution` with A = 3; epsilon chosen on val); regression: 0.25 m x the
minimum over actions of the decoded steps. Metrics: MAE, RMSE, within 0.25 m,
overestimate; chance = the mean DF at the camera over CHANCE_FRAMES train frames.

Calibration (epsilon, floorplan_epsilon, threshold, df_threshold, the chance mean) is
stored in calibration.json and reused by later evaluations of the same checkpoint with
the same grid, headings, frames, seed and CALIBRATION_VERSION; `recalibrate=True`
recomputes it; a stored calibration made for anything else is recomputed (and replaced)
automatically.

The compiled per-batch functions are cached per (config, grid, headings, batch,
outputs hook); frames go through them in fixed batches of EVAL_BATCH (the last batch is
padded and masked) and remote decoder queries in chunks of at most QUERY_CHUNK, so memory
stays bounded whatever `frames` and `grid` are.

`outputs_fn` (keyword of `evaluate_run`) replaces the model's outputs, for oracles and
baselines: remote `outputs_fn(decode, query) -> dict` with decode(pixel, heading, depth)
the model's decoder on this batch's features and query a dict of (B, Q) arrays (one chunk
of Q = points x headings queries, the heading fastest) pixel (+2), heading, depth,
gt_distance, gt_free, covered, frame (+3, the (scene, walk, step) of the query's frame);
egocentric `outputs_fn(decode, query)` with decode() the model's outputs and query
dict(image, gt_distance); supervised `outputs_fn(decode, query)` with decode() the
model's outputs and query dict(image, frame (B, 3), gt_free, gt_distance, covered
(B, n, n)). It returns the model's output dict (logits / regression / free_logit /
floorplan_logits). Without a hook (`model_outputs`) the remote model is queried through
`models.pifu.decode_at_headings`: the same outputs (to float rounding) in the same
layout, with each point's heading-independent terms computed once for all its headings.

Simulated depthmap (`evaluate_depthmap`, Table 1 "Simulated depthmap"): no model and no
calibration. Per frame the ground-truth depth is rendered with the given camera at the
true pose and `baselines.depthmap_free` gives the floorplan and DF on the grid (pixels
and depths of the grid points from `grid.project_grid`, as for the remote models; see
`baselines` for the method). Scored with the same frames (`eval_frames` of the same
split, frames and seed), points (covered), accumulator and keys as `evaluate_run`
results, so rows of one table share frames; `depthmap_frame` is its per-frame function.
"""
from __future__ import annotations

import functools
import json
import math
import zlib
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..atomic import atomic_write_bytes
from ..scene.core import DEFAULT_AGENT_RADIUS, distance_at, index_scene
from . import domain
from .baselines import depthmap_free, floorplan_df, supervised_prob_free
from .decode import (STEP, choose_epsilon, choose_threshold, df_from_distribution,
                     df_from_regression, floorplan_from_df)
from .decode import headings as heading_grid
from crjax.datasets.grid import eval_grid, frame_targets, grid_cell, project_grid
from .metrics import DEFAULT_WITHIN, Accumulator, batch_sums, df_sums, frame_iou

EVAL_DIR = "eval"
CALIBRATION_FILE = "calibration.json"
EVAL_BATCH = 8
"""Frames per compiled evaluation batch."""
QUERY_CHUNK = 1 << 15
"""At most this many remote decoder queries (frames x points x headings) at once."""
CHANCE_FRAMES = 256
"""Train frames the chance baseline's mean GT distance is measured on."""
EPS_CANDIDATES = tuple(round(k / 100, 2) for k in range(1, 100))
DF_THRESHOLDS = tuple(round(k * 0.0625, 4) for k in range(0, 41))
P_THRESHOLDS = tuple(round(k / 20, 2) for k in range(1, 20))
P_DF_THRESHOLDS = P_THRESHOLDS + (0.975, 0.99, 0.995)
"""P(free) thresholds tried for a binary model's DF (the MAE favours high ones)."""
FLOORPLAN_EPS = tuple(round(k / 20, 2) for k in range(1, 20))
"""Epsilons tried for a classification model's floorplan (with its DF epsilon)."""
CALIBRATION_VERSION = 2
"""Bumped when the calibration rules change (older calibration.json files are redone)."""
DEPTHMAP_METHOD = "Simulated depthmap"
SUPERVISED_METHOD = "Supervised"
PREDICTED_DEPTH_METHOD = "Predicted depthmap"
DEPTH_REL_TOLS = (0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3)
"""Visibility slacks the predicted-depthmap baseline chooses from on val (best DF MAE):
a predicted depth is never exactly the floor's, unlike the renderer's."""


class EvalError(ValueError):
    """An evaluation cannot run: no run or no checkpoint in the workdir, a bad split, a
    grid that does not match a supervised model's output."""


# ------------------------------------------------------------------ runs
def load_run(workdir):
    """(TrainConfig, TrainState, record) of the latest checkpoint of the run in `workdir`
    (record: the run's {"config", "dataset_fingerprint"} from workdir/config.json).
    `EvalError` if the directory holds no run or no checkpoint; `TrainError` if the
    checkpoint is unreadable or belongs to another run."""
    from ..config import ConfigError
    from ..train.config import TrainConfig
    from ..train.loop import CKPT_DIR, CONFIG_FILE, checkpoint_manager, restore_checkpoint

    workdir = Path(workdir)
    cfg_file = workdir / CONFIG_FILE
    if not cfg_file.is_file():
        raise EvalError(f"{workdir} holds no crjax training run (no {CONFIG_FILE})")
    try:
        record = json.loads(cfg_file.read_text())
        config = TrainConfig.from_dict(record["config"])
    except (json.JSONDecodeError, KeyError, TypeError, ConfigError) as e:
        raise EvalError(f"{cfg_file} is not a crjax run record: {e}") from None
    ckpt = workdir / CKPT_DIR
    if not ckpt.is_dir() or not any(p.name.isdigit() for p in ckpt.iterdir()):
        raise EvalError(f"{workdir} holds no checkpoint yet (train first)")
    mngr = checkpoint_manager(workdir, config)
    try:
        step = mngr.latest_step()
        if step is None:
            raise EvalError(f"{workdir} holds no checkpoint yet (train first)")
        state = restore_checkpoint(mngr, config, record, step)
    finally:
        mngr.close()
    return config, state, record


def _variables(state) -> dict:
    v = {"params": state.params}
    if state.batch_stats:
        v["batch_stats"] = state.batch_stats
    return v


# ------------------------------------------------------------------ frames
def eval_frames(shape, frames: int, seed: int = 0, split: str = "test") -> np.ndarray:
    """(F, 3) int32 (scene, walk, step) of F = min(frames, S*N*T) frames of a split of
    shape (S, N, T): a seeded uniform subset without replacement of all steps of all
    walks (prefix of one permutation: fewer frames give a subset), a pure function of
    (shape, frames, seed, split), sorted by (scene, walk, step)."""
    S, N, T = (int(x) for x in shape)
    total = S * N * T
    if total == 0:
        raise EvalError(f"split {split!r} has no frames")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(split.encode())])
    idx = np.sort(rng.permutation(total)[:max(int(frames), 0)])
    s, rem = np.divmod(idx, N * T)
    n, i = np.divmod(rem, T)
    return np.stack([s, n, i], -1).astype(np.int32)


def _batches(frames: np.ndarray, B: int):
    """(frames (B,3), valid (B,) bool) batches; the last one padded with frame 0."""
    for k in range(0, len(frames), B):
        f = frames[k:k + B]
        valid = np.zeros(B, bool)
        valid[:len(f)] = True
        if len(f) < B:
            f = np.concatenate([f, np.repeat(frames[:1], B - len(f), 0)])
        yield jnp.asarray(f), jnp.asarray(valid)


# ------------------------------------------------------------------ outputs
def model_outputs(decode: Callable, query: dict) -> dict:
    """The default outputs hook: the model itself."""
    if "pixel" in query:
        return decode(query["pixel"], query["heading"], query["depth"])
    return decode()


def _num_headings(config, A: int) -> int:
    if config.task in ("supervised", "depth"):
        return 1
    if config.loss == "free_space" or not config.model_config().use_angle:
        return 1
    return int(A)


_CACHE: dict = {}
# one compilation each, not one per operation
_project = jax.jit(project_grid, static_argnums=1)
_choose_epsilon = jax.jit(choose_epsilon, static_argnames=("step", "cumulative"))
_choose_threshold = jax.jit(choose_threshold, static_argnames=("per_frame",))
_df_dist = jax.jit(df_from_distribution, static_argnames=("step", "cumulative"))


class SplitData:
    """What evaluation needs of a split: scenes (stacked `Scene`), pose (S, N, T, 3) true
    poses (the frames are rendered and scored there), shape (S, N, T)."""

    def __init__(self, scenes, pose):
        self.scenes, self.pose = scenes, pose

    @property
    def shape(self):
        return tuple(self.pose.shape[:3])


def load_split_data(data_dir, split: str) -> SplitData:
    """Scenes and true poses of `split` of the dataset at `data_dir` (no labels needed)."""
    from crjax.datasets.dataset import DatasetError, load_split, scenes_from_chunk

    a = load_split(data_dir, split)
    if a["pose"].shape[0] == 0:
        raise DatasetError(f"{data_dir}: split {split!r} has no scenes to evaluate on")
    return SplitData(scenes_from_chunk(a), jnp.asarray(a["pose"], jnp.float32))


def _cached(kind, config, *args):
    k = (kind, config.key()) + args
    if k not in _CACHE:
        _CACHE[k] = _BUILDERS[kind](config, *args)
    return _CACHE[k]


def _summary(config, out: dict, shape):
    """Per-query model outputs (B, Q', ...) -> the per-point summary (B, Q, ...) that
    decoding needs: classification: max over headings of the cumulative probability
    (B, Q, K); regression: min over headings of the steps (B, Q); free space:
    P(occupied) (B, Q). shape = (B, Q, A)."""
    B, Q, A = shape
    if config.loss == "classification":
        p = jax.nn.softmax(out["logits"].astype(jnp.float32), -1)
        p = p.reshape(B, Q, A, -1)
        return jnp.max(jnp.cumsum(p, -1), axis=2)
    if config.loss == "free_space":
        return jax.nn.sigmoid(out["free_logit"].astype(jnp.float32)).reshape(B, Q, A)[..., 0]
    return jnp.min(_steps(config, out["regression"]).reshape(B, Q, A), axis=2)


def _steps(config, reg):
    from ..models.losses import decode_regression

    reg = jnp.asarray(reg, jnp.float32)
    if config.loss == "regression_l1":
        return decode_regression(reg)
    return jnp.maximum(reg, 0.0)


def grid_inputs(config, n: int):
    """The remote model's inputs at the n x n evaluation grid points: pixel (n*n, 2)
    clipped to the image, depth (n*n,), covered (n*n,) bool (projects inside the image).

    They do not depend on the pose, so they are computed once from the ground frame
    (exact for the grid's symmetric points, e.g. the ones on the field of view's edge,
    whose coverage would otherwise flip with the rounding of each pose's world
    coordinates)."""
    cam = config.camera
    grid = eval_grid(n, config.replay_config()).reshape(-1, 2)
    g_pix, g_depth, g_cov = _project(grid, cam)
    g_pix = jnp.stack([jnp.clip(g_pix[..., 0], 0.0, cam.width),
                       jnp.clip(g_pix[..., 1], 0.0, cam.height)], -1)
    return g_pix, g_depth, g_cov


def _frame_fn(render, camera, grid):
    """fn(scenes, pose, f) -> (rgb, `frame_targets` at `grid`) of frame f = (scene, walk,
    step), rendered with `render` at the true pose."""
    def fn(scenes, pose, f):
        scene = index_scene(scenes, f[0])
        p = pose[f[0], f[1], f[2]]
        out = render(scene, p)
        return out.rgb, frame_targets(scene, p, camera, grid, out.depth)
    return fn


class RemoteSetup:
    """What every remote evaluation builder shares for (config, grid n, headings A,
    batch B): the model, the renderer, the grid and its pose-independent model inputs,
    the headings and the query chunking, and `frame` (render + ground truth of a frame)."""

    def __init__(self, config, n: int, A: int, B: int):
        from ..models import make_model
        from ..render import cached_renderer

        cam = config.camera
        self.model_config = config.model_config()
        self.model = make_model(self.model_config)
        self.render = cached_renderer(cam)
        self.camera = cam
        self.grid = eval_grid(n, config.replay_config()).reshape(-1, 2)
        self.Q = Q = n * n
        self.headings = heading_grid(A) if A > 1 else jnp.zeros((1,), jnp.float32)
        self.pc = pc = max(1, min(Q, QUERY_CHUNK // (B * A)))   # points per chunk
        self.nc = -(-Q // pc)                                    # chunks
        self.size = (cam.height, cam.width)
        self.pixel, self.depth, self.covered = grid_inputs(config, n)
        self.frame = _frame_fn(self.render, cam, self.grid)  # (scenes, pose, f) -> (rgb, targets)

    def encode(self, variables, rgb):
        from ..models.pifu import RemoteModel

        return self.model.apply(variables, rgb, False, method=RemoteModel.encode)

    def decode(self, variables, feats, pixel, heading, depth):
        from ..models.pifu import RemoteModel

        return self.model.apply(variables, feats, pixel, heading, depth, self.size,
                                method=RemoteModel.decode)

    def decode_headings(self, variables, feats, pixel, depth):
        """`decode` of points (B, P) at every one of `headings`: (B, P * A, ...) queries,
        heading fastest (`models.pifu.decode_at_headings`)."""
        from ..models.pifu import decode_at_headings

        return decode_at_headings(variables, self.model_config, feats, pixel,
                                  self.headings, depth, self.size)


def _build_remote(config, n: int, A: int, B: int, outputs_fn):
    """jit fn(variables, scenes, pose, frames (B,3)) -> dict(summary (B, n*n, ...),
    gt_distance, gt_free, covered, occluded (B, n*n))."""
    su = RemoteSetup(config, n, A, B)
    Q, hd, pc, nc = su.Q, su.headings, su.pc, su.nc
    g_pix, g_depth, g_cov = su.pixel, su.depth, su.covered

    def fn(variables, scenes, pose, frames):
        rgb, t = jax.vmap(lambda f: su.frame(scenes, pose, f))(frames)
        feats = su.encode(variables, rgb)
        pix = jnp.broadcast_to(g_pix, (B, Q, 2))
        covered = jnp.broadcast_to(g_cov, (B, Q))
        pad = nc * pc - Q
        padq = lambda x: jnp.pad(x, [(0, 0), (0, pad)] + [(0, 0)] * (x.ndim - 2))  # noqa: E731
        q = dict(pixel=padq(pix), depth=padq(jnp.broadcast_to(g_depth, (B, Q))),
                 gt_distance=padq(t["gt_distance"]), gt_free=padq(t["gt_free"]),
                 covered=padq(covered),
                 frame=padq(jnp.broadcast_to(frames[:, None, :], (B, Q, 3))))
        q = {k: jnp.moveaxis(v.reshape((B, nc, pc) + v.shape[2:]), 1, 0) for k, v in q.items()}

        def decode(pixel, heading, depth):
            return su.decode(variables, feats, pixel, heading, depth)

        def chunk(c):
            # (B, pc) points x A headings -> (B, pc * A) queries, heading fastest
            if outputs_fn is model_outputs:
                out = su.decode_headings(variables, feats, c["pixel"], c["depth"])
            else:
                rep = lambda x: jnp.repeat(x, A, axis=1)  # noqa: E731
                query = {k: rep(v) for k, v in c.items()}
                query["heading"] = jnp.tile(hd, (B, pc))
                out = outputs_fn(decode, query)
            return _summary(config, out, (B, pc, A))

        s = jax.lax.map(chunk, q)                                  # (nc, B, pc, ...)
        s = jnp.moveaxis(s, 0, 1).reshape((B, nc * pc) + s.shape[3:])[:, :Q]
        return dict(summary=s, gt_distance=t["gt_distance"], gt_free=t["gt_free"],
                    covered=covered, occluded=t["occluded"] & covered)

    return jax.jit(fn)


def _build_ego(config, B: int, outputs_fn):
    """jit fn(variables, scenes, pose, frames) -> dict(probs (B,3,K) or steps (B,3),
    gt_distance (B,))."""
    from ..models import make_model
    from ..render import cached_renderer

    model = make_model(config.model_config())
    render = cached_renderer(config.camera)

    def one_frame(scenes, pose, f):
        scene = index_scene(scenes, f[0])
        p = pose[f[0], f[1], f[2]]
        return render(scene, p).rgb, distance_at(scene, p[:2])

    def fn(variables, scenes, pose, frames):
        rgb, gt = jax.vmap(lambda f: one_frame(scenes, pose, f))(frames)
        out = outputs_fn(lambda: model.apply(variables, rgb, train=False),
                         dict(image=rgb, gt_distance=gt))
        if config.loss == "classification":
            s = jax.nn.softmax(out["logits"].astype(jnp.float32), -1)
        else:
            s = _steps(config, out["regression"])
        return dict(summary=s, gt_distance=gt)

    return jax.jit(fn)


def _build_image_model(config, n: int, B: int, outputs_fn, summarize: Callable):
    """jit fn(variables, scenes, pose, frames (B,3)) -> dict(summary, gt_distance,
    gt_free, covered, occluded (B, n*n)) of a model of the whole image (supervised,
    depth): summary = summarize(model outputs) of the frames rendered at the true pose."""
    from ..models import make_model
    from ..render import cached_renderer

    cam, rc = config.camera, config.replay_config()
    model = make_model(config.model_config())
    grid = eval_grid(n, rc)
    g_cov = _project(grid, cam)[2]
    one_frame = _frame_fn(cached_renderer(cam), cam, grid)

    def fn(variables, scenes, pose, frames):
        rgb, t = jax.vmap(lambda f: one_frame(scenes, pose, f))(frames)
        covered = jnp.broadcast_to(g_cov, (B, n, n))
        query = dict(image=rgb, frame=frames, gt_free=t["gt_free"],
                     gt_distance=t["gt_distance"], covered=covered)
        out = outputs_fn(lambda: model.apply(variables, rgb, train=False), query)
        flat = lambda x: x.reshape(B, n * n)  # noqa: E731
        return dict(summary=summarize(out), gt_distance=flat(t["gt_distance"]),
                    gt_free=flat(t["gt_free"]), covered=flat(covered),
                    occluded=flat(t["occluded"] & covered))

    return jax.jit(fn)


def _build_sup(config, n: int, B: int, outputs_fn):
    """`_build_image_model` of a supervised model: summary (B, n*n) P(free)."""
    def summarize(out):
        logits = out["floorplan_logits"]
        if tuple(logits.shape) != (B, n, n):
            raise EvalError(f"supervised floorplan_logits have shape {tuple(logits.shape)}, "
                            f"expected {(B, n, n)} (the evaluation grid)")
        return supervised_prob_free(logits).reshape(B, n * n)

    return _build_image_model(config, n, B, outputs_fn, summarize)


def _build_depth(config, n: int, B: int, outputs_fn):
    """`_build_image_model` of a depth network: summary (B, H, W) predicted z-depth m."""
    return _build_image_model(config, n, B, outputs_fn,
                              lambda out: jnp.exp(out["log_depth"].astype(jnp.float32)))


def depth_decode(config, depth, n: int, rel_tol):
    """(floorplan, DF) (B, n, n) of predicted depth images (B, H, W): the simulated
    depthmap's rule (`baselines.depthmap_free`) with visibility slack rel_tol."""
    cam, rc = config.camera, config.replay_config()
    g_pix, g_depth, _ = _project(eval_grid(n, rc), cam)
    cell = grid_cell(n, rc)
    d = jax.vmap(lambda im: depthmap_free(im, cam, g_pix, g_depth, DEFAULT_AGENT_RADIUS,
                                          cell=cell, rel_tol=rel_tol))(depth)
    return d["free"], d["df"]


_GEOM_CACHE: dict = {}


def _chance_fn(camera, rc, ego: bool, n: int, B: int):
    """jit fn(scenes, pose, frames, valid) -> (sum of GT distance over covered points
    (egocentric: at the camera), count), cached per geometry."""
    k = ("chance", camera, rc, bool(ego), int(n), int(B))
    if k not in _GEOM_CACHE:
        _GEOM_CACHE[k] = _build_chance_geom(camera, rc, ego, n)
    return _GEOM_CACHE[k]


def _build_chance_geom(camera, rc, ego: bool, n: int):
    cam = camera
    grid = eval_grid(n, rc)
    cov = _project(grid, cam)[2]

    def one(scenes, pose, f, ok):
        scene = index_scene(scenes, f[0])
        p = pose[f[0], f[1], f[2]]
        if ego:
            d = distance_at(scene, p[:2])
            return jnp.where(ok, d, 0.0), ok.astype(jnp.int32)
        t = frame_targets(scene, p, cam, grid)
        m = cov & ok
        return jnp.sum(jnp.where(m, t["gt_distance"], 0.0)), jnp.sum(m, dtype=jnp.int32)

    def fn(scenes, pose, frames, valid):
        s, c = jax.vmap(lambda f, ok: one(scenes, pose, f, ok))(frames, valid)
        return jnp.sum(s), jnp.sum(c)

    return jax.jit(fn)


def _grid_sums(df, free, gt, gt_free, covered, occluded, valid, chance, n: int):
    """(sums of all covered points, of the occluded-free ones, of the chance baseline, of
    the trivial predictions (DF 0, floorplan all free), per-frame {abs_err, count} (B,))
    of a batch: every array (B, n*n) (or (B, n, n)), valid (B,)."""
    B = gt.shape[0]
    g = lambda x: jnp.asarray(x).reshape(B, n, n)  # noqa: E731
    df, free, gt, gt_free = g(df), g(free), g(gt), g(gt_free)
    mask = g(covered) & valid[:, None, None]
    main = batch_sums(df, gt, mask, free, gt_free, mask)
    occ = df_sums(df, gt, mask & g(occluded) & gt_free)
    ch = df_sums(chance, gt, mask)
    per = lambda x: jnp.sum(jnp.where(mask, x, 0.0), axis=(1, 2))  # noqa: E731
    frame = {"abs_err": per(jnp.abs(df - gt)),
             "count": jnp.sum(mask, axis=(1, 2), dtype=jnp.int32),
             "zero_abs_err": per(gt), "chance_abs_err": per(jnp.abs(chance - gt)),
             "iou": frame_iou(free, gt_free, mask)["iou"],
             "all_free_iou": frame_iou(mask, gt_free, mask)["iou"]}
    # trivial references: DF = 0 everywhere (all blocked) and the all-free floorplan
    trivial = batch_sums(jnp.zeros_like(gt), gt, mask, mask, gt_free, mask)
    return main, occ, ch, trivial, frame


def _build_score(config, n: int):
    """jit fn(summary, gt_distance, gt_free, covered, occluded, valid, cp, chance) ->
    `_grid_sums` of the decoded batch; cp = `_score_params(calibration)`."""
    cell = grid_cell(n, config.replay_config())

    def fn(s, gt, gt_free, covered, occluded, valid, cp, chance):
        B = gt.shape[0]
        if config.task == "depth":
            free, df = depth_decode(config, s, n, cp["rel_tol"])
        elif config.task == "supervised" or config.loss == "free_space":
            # P(free): supervised s, free space 1 - P(occupied)
            p = s if config.task == "supervised" else 1.0 - s
            g = lambda x: x.reshape(B, n, n)  # noqa: E731
            free, df = binary_decode(g(p), g(_unknown(config, covered)), cp["threshold"],
                                     cp["df_threshold"], cell)
        elif config.loss == "classification":
            df = df_from_distribution(s[:, :, None, :], cp["epsilon"], cumulative=False)
            df_fp = df_from_distribution(s[:, :, None, :], cp["floorplan_epsilon"],
                                         cumulative=False)
            free = floorplan_from_df(df_fp, cp["threshold"])
        else:
            df = df_from_regression(s[..., None])
            free = floorplan_from_df(df, cp["threshold"])
        return _grid_sums(df, free, gt, gt_free, covered, occluded, valid, chance, n)

    return jax.jit(fn)


def binary_decode(p_free, unknown, threshold, df_threshold, cell: float):
    """(floorplan, DF) of a binary (free-space or supervised) model on (..., n, n) grids:
    floorplan = P(free) > threshold or unknown; DF = `baselines.floorplan_df` of the
    floorplan P(free) > df_threshold or unknown (cell static; thresholds chosen on val,
    see the module docstring)."""
    free = (p_free > threshold) | unknown
    return free, floorplan_df((p_free > df_threshold) | unknown, cell)


def _unknown(config, covered):
    """Cells a binary model says nothing about, free for its distance transform: the
    uncovered cells (no pixel) of a free-space model; none for the supervised model,
    which predicts every cell of the square."""
    covered = jnp.asarray(covered, bool)
    return jnp.zeros_like(covered) if config.task == "supervised" else ~covered


def _score_params(cal: dict) -> dict:
    """The calibrated decoding parameters (float32 scalars) the score functions take."""
    eps = float(cal.get("epsilon", 0.5))
    thr = float(cal.get("threshold", 0.0))
    return {"epsilon": jnp.float32(eps),
            "floorplan_epsilon": jnp.float32(cal.get("floorplan_epsilon", eps)),
            "threshold": jnp.float32(thr),
            "df_threshold": jnp.float32(cal.get("df_threshold", thr)),
            "rel_tol": jnp.float32(cal.get("rel_tol", 0.0))}


def _build_ego_score(config):
    def fn(s, gt, valid, eps, chance):
        if config.loss == "classification":
            df = df_from_distribution(s, eps)
        else:
            df = df_from_regression(s)
        frame = {"abs_err": jnp.where(valid, jnp.abs(df - gt), 0.0),
                 "count": valid.astype(jnp.int32),
                 "zero_abs_err": jnp.where(valid, gt, 0.0),
                 "chance_abs_err": jnp.where(valid, jnp.abs(chance - gt), 0.0),
                 "over": (valid & (df > gt)).astype(jnp.int32)}
        return (df_sums(df, gt, valid), df_sums(chance, gt, valid), df_sums(0.0, gt, valid),
                frame)

    return jax.jit(fn)


_BUILDERS = {"remote": _build_remote, "ego": _build_ego, "sup": _build_sup,
             "depth": _build_depth,
             "depth_decode": lambda config, n: jax.jit(
                 lambda depth, tol: depth_decode(config, depth, n, tol)),
             "score": _build_score, "ego_score": _build_ego_score}


# ------------------------------------------------------------------ passes
def _bar(total, desc, progress):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="frame", dynamic_ncols=True,
                disable=not progress, leave=False)


def _predict(config, variables, data, frames, n, A, outputs_fn, desc, progress):
    """Run the model over `frames`: a generator of (batch output dict (host), valid)."""
    B = EVAL_BATCH
    if config.task == "remote":
        fn = _cached("remote", config, n, A, B, outputs_fn)
    elif config.task == "supervised":
        fn = _cached("sup", config, n, B, outputs_fn)
    elif config.task == "depth":
        fn = _cached("depth", config, n, B, outputs_fn)
    else:
        fn = _cached("ego", config, B, outputs_fn)
    with _bar(len(frames), desc, progress) as bar:
        for f, valid in _batches(frames, B):
            out = fn(variables, data.scenes, data.pose, f)
            yield out, valid
            bar.update(int(valid.sum()))


def _train_mean(config, data_dir, n, seed, progress) -> dict:
    return _train_mean_geom(config.camera, config.replay_config(),
                            config.task == "egocentric", data_dir, n, seed, progress)


def _train_mean_geom(camera, rc, ego, data_dir, n, seed, progress) -> dict:
    """The chance baseline's training-set mean GT distance (module docstring)."""
    train = load_split_data(data_dir, "train")
    frames = eval_frames(train.shape, CHANCE_FRAMES, seed, "train")
    fn = _chance_fn(camera, rc, ego, n, EVAL_BATCH)
    total, count = 0.0, 0
    with _bar(len(frames), "chance (train)", progress) as bar:
        for f, valid in _batches(frames, EVAL_BATCH):
            s, c = fn(train.scenes, train.pose, f, valid)
            total += float(s)
            count += int(c)
            bar.update(int(valid.sum()))
    return {"train_mean": total / max(count, 1), "train_frames": int(len(frames)),
            "train_points": count}


def _calibrate(config, variables, val: SplitData, n, A, frames, seed, outputs_fn,
               progress) -> dict:
    """The validation choices (epsilon, floorplan threshold) of a remote or egocentric
    model, measured on `frames` seeded frames of the val split `val`."""
    vf = eval_frames(val.shape, frames, seed, "val")
    parts: dict[str, list] = {}
    for out, valid in _predict(config, variables, val, vf, n, A, outputs_fn, "calibrate (val)",
                               progress):
        v = np.asarray(valid)
        for k, x in out.items():
            parts.setdefault(k, []).append(np.asarray(x)[v])
    d = {k: np.concatenate(v) for k, v in parts.items()}
    cal: dict = {"val_frames": int(len(vf))}
    s, gt = d["summary"], d["gt_distance"]
    if config.task == "egocentric":
        if config.loss == "classification":
            eps, maes = _choose_epsilon(jnp.asarray(s), jnp.asarray(gt), None,
                                        jnp.asarray(EPS_CANDIDATES))
            cal["epsilon"] = round(float(eps), 6)
            cal["val_mae"] = float(np.min(np.asarray(maes)))
        else:
            cal["val_mae"] = float(np.mean(np.abs(np.asarray(df_from_regression(s)) - gt)))
        return cal
    F = s.shape[0]
    covered, gt_free = d["covered"], d["gt_free"]
    g = lambda x: jnp.asarray(x).reshape(F, n, n)  # noqa: E731
    if config.task == "depth":  # the visibility slack of the best val DF MAE
        best, decode = None, _cached("depth_decode", config, n)
        for tol in DEPTH_REL_TOLS:
            free, df = decode(jnp.asarray(s), jnp.float32(tol))
            mae = float(np.mean(np.abs(np.asarray(df) - np.asarray(g(gt)))[np.asarray(g(covered))]))
            if best is None or mae < best[0]:
                iou = _choose_threshold(free.astype(jnp.float32), g(gt_free), g(covered),
                                        jnp.asarray([0.5]))[1]
                best = (mae, tol, float(np.max(np.asarray(iou))))
        cal.update(rel_tol=best[1], val_mae=best[0], val_iou=best[2])
        return cal
    if config.loss == "classification":
        # s holds the max over headings of the cumulative probability: with
        # cumulative=False the rule "first t with s >= eps" is the published one
        eps, maes = _choose_epsilon(jnp.asarray(s)[:, :, None, :], jnp.asarray(gt),
                                    jnp.asarray(covered), jnp.asarray(EPS_CANDIDATES),
                                    cumulative=False)
        cal["epsilon"] = round(float(eps), 6)
        cal["val_mae"] = float(np.min(np.asarray(maes)))
        # the floorplan's own epsilon and DF threshold, jointly for the best val IoU
        best = (-1.0, None, None)
        for e in sorted(set(FLOORPLAN_EPS) | {cal["epsilon"]}):
            df = _df_dist(jnp.asarray(s)[:, :, None, :], e, cumulative=False)
            thr, ious = _choose_threshold(g(df), g(gt_free), g(covered),
                                          jnp.asarray(DF_THRESHOLDS))
            iou = float(np.max(np.asarray(ious)))
            if iou > best[0]:
                best = (iou, e, float(thr))
        cal["floorplan_epsilon"] = round(float(best[1]), 6)
        cal["threshold"] = round(best[2], 6)
        cal["val_iou"] = best[0]
        return cal
    if config.task == "supervised" or config.loss == "free_space":
        # p = P(free) (supervised: s; free space: s = P(occupied)); free = p > thr.
        # Floorplan threshold: best val IoU; DF threshold: best val DF MAE of
        # floorplan_df(p > thr) (the transform turns a few wrong free cells into large
        # distances, so the IoU's threshold is a poor one for the DF)
        p = g(s) if config.task == "supervised" else 1.0 - g(s)
        thr, ious = _choose_threshold(p, g(gt_free), g(covered), jnp.asarray(P_THRESHOLDS))
        cal["threshold"] = round(float(thr), 6)
        cal["val_iou"] = float(np.max(np.asarray(ious)))
        unknown = _unknown(config, g(covered))
        cell = grid_cell(n, config.replay_config())
        maes = [float(_floorplan_mae(p, g(gt), g(covered), unknown, jnp.float32(t), cell))
                for t in P_DF_THRESHOLDS]
        cal["df_threshold"] = float(P_DF_THRESHOLDS[int(np.argmin(maes))])
        cal["val_mae"] = float(np.min(maes))
        return cal
    df = df_from_regression(jnp.asarray(s)[..., None])
    cal["val_mae"] = float(np.mean(np.abs(np.asarray(df) - gt)[np.asarray(covered)]))
    thr, ious = _choose_threshold(g(df), g(gt_free), g(covered), jnp.asarray(DF_THRESHOLDS))
    cal["threshold"] = round(float(thr), 6)
    cal["val_iou"] = float(np.max(np.asarray(ious)))
    return cal


def val_probe(config, data_dir, *, frames: int = 64, grid: int = 32, headings: int = 32,
              seed: int = 0) -> Callable:
    """A learning-curve probe for `train.train_and_evaluate(..., probe=...)`: fn(state) ->
    {"df_mae", "df_zero_mae"} (+ "iou" for grid models) of the model in `state` on a
    fixed set of `frames` val frames (`eval_frames(..., seed, "val")`), decoded on a
    `grid` x `grid` grid with `headings` headings exactly as `evaluate_run` decodes, with
    its decoding choices (epsilon, thresholds) made on these same frames (so the numbers
    are slightly optimistic, equally at every step). df_zero_mae: predicting 0 on the same
    points. The val split is loaded once, when the probe is made."""
    val = load_split_data(data_dir, "val")
    ego = config.task == "egocentric"
    n = int(config.model_config().out_size) if config.task == "supervised" else int(grid)
    A = 3 if ego else _num_headings(config, headings)
    vf = eval_frames(val.shape, frames, seed, "val")
    fn = _chance_fn(config.camera, config.replay_config(), ego, n, EVAL_BATCH)
    total, count = 0.0, 0
    for f, valid in _batches(vf, EVAL_BATCH):
        s, c = fn(val.scenes, val.pose, f, valid)
        total, count = total + float(s), count + int(c)
    zero = total / max(count, 1)

    def probe(state) -> dict:
        cal = _calibrate(config, _variables(state), val, n, A, frames, seed, model_outputs,
                         False)
        out = {"df_mae": cal["val_mae"], "df_zero_mae": zero}
        if "val_iou" in cal:
            out["iou"] = cal["val_iou"]
        return out

    return probe


@functools.partial(jax.jit, static_argnames=("cell",))
def _floorplan_mae(p, gt, covered, unknown, thr, cell: float):
    """DF MAE on `covered` points of `binary_decode`'s DF at df_threshold thr; p, gt,
    covered, unknown (F, n, n)."""
    s = df_sums(binary_decode(p, unknown, thr, thr, cell)[1], gt, covered)
    return s["abs_err"] / jnp.maximum(s["count"], 1).astype(jnp.float32)


# ------------------------------------------------------------------ evaluation
def _clean(x):
    """JSON-safe copy: NaN / inf -> None, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(_clean(obj), indent=1, sort_keys=True) + "\n").encode())


def _df_part(r: dict) -> dict:
    return {k: r[k] for k in ("mae", "rmse", "within", "overestimate", "count")}


class _Totals:
    """The running totals of an evaluation (`evaluate_run`, `evaluate_depthmap`): the
    method's sums, the occluded-free ones (grid evaluations), the chance baseline's, the
    trivial predictions' (DF 0, all free) and the per-frame error sums."""

    def __init__(self, n: int | None):
        self.n = n  # grid size; None for egocentric evaluations
        self.main, self.occ, self.chance, self.trivial = (Accumulator() for _ in range(4))
        self.frames: dict = {}
        self.grid_points = 0

    def add(self, valid, main, chance, trivial, frame, occ=None) -> None:
        """One batch's outputs of a score function (`_grid_sums` or the egocentric one)."""
        v = np.asarray(valid, bool)
        for k in frame:
            self.frames.setdefault(k, []).append(np.asarray(jax.device_get(frame[k]))[v])
        self.main.add(jax.device_get(main))
        self.chance.add(jax.device_get(chance))
        self.trivial.add(jax.device_get(trivial))
        if occ is not None:
            self.occ.add(jax.device_get(occ))
        if self.n is not None:
            self.grid_points += int(v.sum()) * self.n * self.n

    def result(self, chance_mean: float) -> dict:
        """The result keys every evaluation shares: metrics, chance, zero, per_frame and,
        on a grid, occluded_free, points, covered_fraction, all_free."""
        r, z = self.main.result(), self.trivial.result()
        metrics = _df_part(r)
        res = {"metrics": metrics, "chance": {"train_mean": chance_mean,
                                              **_df_part(self.chance.result())},
               "zero": _df_part(z),
               "per_frame": {k: np.concatenate(v).tolist() for k, v in self.frames.items()}}
        if self.n is not None:
            metrics.update(iou=r["iou"], pooled_iou=r["pooled_iou"], precision=r["precision"],
                           recall=r["recall"], iou_frames=r["frames"])
            o = _df_part(self.occ.result())
            o["share"] = o["count"] / r["count"] if r["count"] else float("nan")
            gp = self.grid_points
            res.update(occluded_free=o, points=gp,
                       covered_fraction=r["count"] / gp if gp else float("nan"),
                       all_free={k: z[k] for k in ("iou", "pooled_iou", "precision", "recall")})
        return res


def evaluate_run(workdir, data_dir, *, split: str = "test", frames: int = 256,
                 grid: int | None = None,
                 headings: int = 32, seed: int = 0, recalibrate: bool = False,
                 progress: bool = True, outputs_fn: Callable | None = None,
                 calibration_data=None) -> dict:
    """Evaluate the latest checkpoint of the run in `workdir` on `split` of the dataset at
    `data_dir` (see the module docstring). calibration_data: the run's own training
    dataset, whose val and train splits make the decoding choices and the chance constant
    when `data_dir` is another one (`evaluate.domain`: cross-domain; default: where the
    run found it; `data_dir` itself: that dataset's own splits). Returns a dict:
      run, task, loss, step, split, frames, grid, headings (used), seed; method
        ("Supervised", supervised runs only);
      metrics: mae, rmse, within, overestimate, count (points) and, remote and
        supervised, iou (mean per-frame), pooled_iou, precision, recall, iou_frames;
      occluded_free (remote, supervised): mae, rmse, within, overestimate, count, share
        (of the covered points);
      chance: train_mean (m) and the DF metrics of predicting it; zero: the DF metrics
        of predicting 0 everywhere; all_free (grid models): iou, pooled_iou, precision,
        recall of the floorplan that calls every covered point free;
      per_frame: per evaluated frame (in `eval_frames` order): abs_err, the sum of |DF
        error| (m), count, the number of scored points, zero_abs_err / chance_abs_err,
        the same sums of predicting 0 / the chance constant, and on a grid iou /
        all_free_iou, the frame's floorplan IoU and that of calling every point free
        (None where undefined); egocentric: over, 1 where the DF is overestimated. For
        paired comparisons on the same frames (`metrics.paired_bootstrap_mae`,
        `metrics.paired_bootstrap_ratio`);
      calibration: epsilon / threshold and their validation scores, reused (bool);
      covered_fraction (remote, supervised: covered / all grid points of the test
        frames), points;
      dataset_fingerprint, trained_fingerprint, calibration_data (the dataset the
      choices were made on), foreign (data_dir is not the run's training dataset).
    Also written to workdir/eval/<split>_metrics.json (cross-domain, choices from the
    run's own data: <split>_metrics@<name>_choices@<own name>.json, `domain.suffix`)."""
    from crjax.datasets.dataset import load_manifest
    from ..train.loop import trained_on

    workdir = Path(workdir)
    config, state, record = load_run(workdir)
    if grid is None:  # the supervised model's own grid, else the paper's 64 x 64
        grid = config.model_config().out_size if config.task == "supervised" else 64
    if config.task not in ("remote", "egocentric", "supervised", "depth"):
        raise EvalError(f"evaluating task {config.task!r} is not supported (remote, "
                        f"egocentric, supervised and depth runs are)")
    if split not in ("train", "val", "test"):
        raise EvalError(f"unknown split {split!r}; expected train, val or test")
    for name, v in (("frames", frames), ("grid", grid), ("headings", headings)):
        if not (isinstance(v, (int, np.integer)) and v >= 1):
            raise EvalError(f"{name} must be a positive integer (got {v!r})")
    outputs_fn = outputs_fn or model_outputs
    variables = _variables(state)
    step = int(jax.device_get(state.step))
    n = int(grid)
    A = _num_headings(config, headings) if config.task != "egocentric" else 3
    if config.task == "supervised":
        out_size = int(config.model_config().out_size)
        if out_size != n:
            raise EvalError(f"the supervised model predicts a {out_size} x {out_size} "
                            f"floorplan; evaluate it with grid={out_size} (got grid={n})")
    manifest = load_manifest(data_dir)
    foreign = domain.foreign(manifest, record)
    try:
        cal_dir, own, suffix = domain.choice_data(workdir, data_dir, calibration_data,
                                                  manifest, record, trained_on(workdir))
    except ValueError as e:
        raise EvalError(str(e)) from None
    why = domain.incompatibility(manifest, own, config)
    if why:
        raise EvalError(f"cannot evaluate {workdir} on {data_dir}: {why}")

    # calibration: reuse when made for this checkpoint and these settings
    cal_file = workdir / EVAL_DIR / CALIBRATION_FILE
    want = {"version": CALIBRATION_VERSION, "step": step, "grid": n, "headings": A,
            "frames": int(frames), "seed": int(seed), "task": config.task, "loss": config.loss,
            "dataset_fingerprint": (own or manifest).get("fingerprint")}
    cal = None
    if cal_file.is_file() and not recalibrate:
        try:
            old = json.loads(cal_file.read_text())
        except json.JSONDecodeError:
            old = None
        if isinstance(old, dict) and old.get("settings") == want:
            cal = old
    reused = cal is not None
    if cal is None:
        cal = {"settings": want}
        cal.update(_calibrate(config, variables, load_split_data(cal_dir, "val"), n, A,
                              frames, seed, outputs_fn, progress))
        cal["chance"] = _train_mean(config, cal_dir, n, seed, progress)
        _write_json(cal_file, cal)
    cp = _score_params(cal)
    chance = float(cal["chance"]["train_mean"])

    data = load_split_data(data_dir, split)
    tf = eval_frames(data.shape, frames, seed, split)
    on_grid = config.task != "egocentric"
    tot = _Totals(n if on_grid else None)
    if on_grid:
        score = _cached("score", config, n)
    else:
        score = _cached("ego_score", config)
    for out, valid in _predict(config, variables, data, tf, n, A, outputs_fn,
                               f"eval ({split})", progress):
        if on_grid:
            m, o, c, z, pf = score(out["summary"], out["gt_distance"], out["gt_free"],
                                   out["covered"], out["occluded"], valid, cp, chance)
            tot.add(valid, m, c, z, pf, occ=o)
        else:
            tot.add(valid, *score(out["summary"], out["gt_distance"], valid, cp["epsilon"],
                                  chance))
    res = {"run": str(workdir), "task": config.task, "loss": config.loss, "step": step,
           "split": split, "frames": int(len(tf)), "seed": int(seed), **tot.result(chance),
           "calibration": {**{k: v for k, v in cal.items() if k != "chance"},
                           "reused": reused},
           "dataset_fingerprint": manifest.get("fingerprint"),
           "trained_fingerprint": record.get("dataset_fingerprint"),
           "calibration_data": str(cal_dir), "foreign": foreign,
           "within_m": DEFAULT_WITHIN, "step_m": STEP}
    if config.task == "supervised":
        res["method"] = SUPERVISED_METHOD
    if config.task == "depth":
        res["method"] = PREDICTED_DEPTH_METHOD
    if on_grid:
        res.update(grid=n, headings=A)
    else:
        res.update(points=int(len(tf)))
    _write_json(workdir / EVAL_DIR / f"{split}_metrics{suffix}.json", res)
    return res


# ------------------------------------------------------------------ simulated depthmap
def depthmap_frame(scene, pose, camera, replay, n: int, render=None,
                   radius: float = DEFAULT_AGENT_RADIUS) -> dict:
    """The simulated-depthmap baseline and the ground truth on one frame (pure; camera,
    replay (a `ReplayConfig`) and n static): the frame's depth rendered with `camera` at
    `pose` (render: a `render.make_renderer(camera)` function, default the cached one),
    `baselines.depthmap_free` on the `eval_grid(n, replay)` points projected with
    `grid.project_grid`. Returns dict(df, free, observed_free, gt_distance, gt_free,
    covered, occluded), each (n, n)."""
    from ..render import cached_renderer

    render = render or cached_renderer(camera)
    grid = eval_grid(n, replay)
    g_pix, g_depth, g_cov = _project(grid, camera)
    out = render(scene, pose)
    dm = depthmap_free(out.depth, camera, g_pix, g_depth, radius,
                       cell=grid_cell(n, replay))
    t = frame_targets(scene, pose, camera, grid, out.depth, radius=radius)
    return dict(df=dm["df"], free=dm["free"], observed_free=dm["observed_free"],
                gt_distance=t["gt_distance"], gt_free=t["gt_free"], covered=g_cov,
                occluded=t["occluded"] & g_cov)


def _depthmap_fn(camera, rc, n: int, B: int):
    """jit fn(scenes, pose, frames (B,3), valid (B,), chance) -> `_grid_sums` of a batch,
    cached per geometry."""
    k = ("depthmap", camera, rc, int(n), int(B))
    if k not in _GEOM_CACHE:
        from ..render import cached_renderer

        render = cached_renderer(camera)

        def fn(scenes, pose, frames, valid, chance):
            def one(f):
                return depthmap_frame(index_scene(scenes, f[0]), pose[f[0], f[1], f[2]],
                                      camera, rc, n, render)

            d = jax.vmap(one)(frames)
            return _grid_sums(d["df"], d["free"], d["gt_distance"], d["gt_free"],
                              d["covered"], d["occluded"], valid, chance, n)

        _GEOM_CACHE[k] = jax.jit(fn)
    return _GEOM_CACHE[k]


def evaluate_depthmap(data_dir, *, camera, replay=None, split: str = "test",
                      frames: int = 256, grid: int = 64, seed: int = 0, out=None,
                      progress: bool = True, chance_data=None) -> dict:
    """Evaluate the analytical "Simulated depthmap" baseline (module docstring) on `split`
    of the dataset at `data_dir`: no model, no calibration.

    camera: `CameraConfig` (or its dict) the depth is rendered with: the evaluated
    runs' camera geometry (hfov, height, pitch, so the grid's coverage matches), at the
    resolution the depth sensor is meant to have (the paper's simulator: 256 x 256).
    replay: `ReplayConfig` or dict, the evaluation square (default the remote runs'
    `train.config.REMOTE_REPLAY`, as their TrainConfig default). frames, grid, seed: as
    `evaluate_run` (the same `eval_frames`, so the rows of one table share frames).
    The chance baseline is measured on the train split as in `evaluate_run`, of
    `chance_data` (default `data_dir`; another dataset's: the one the runs it stands
    beside were trained on, `paper_domain`).
    out: optional JSON path the result is written to (atomically).

    Returns the keys of an `evaluate_run` result of a grid model: run (None), method
    ("Simulated depthmap"), task ("depthmap"), loss, step (None), split, frames, seed,
    grid, metrics (mae, rmse, within, overestimate, count, iou, pooled_iou, precision,
    recall, iou_frames), occluded_free, chance, calibration (None), points,
    covered_fraction, dataset_fingerprint, within_m, step_m, camera, replay."""
    import dataclasses

    from ..config import CameraConfig, ConfigError
    from crjax.datasets.dataset import load_manifest
    from crjax.datasets.replay import ReplayConfig
    from ..train.config import REMOTE_REPLAY

    try:
        if isinstance(camera, dict):
            camera = CameraConfig(**camera)
        if replay is None:
            replay = dict(REMOTE_REPLAY)
        if isinstance(replay, dict):
            replay = ReplayConfig(**replay)
    except (TypeError, ConfigError) as e:
        raise EvalError(f"bad depthmap camera / replay settings: {e}") from None
    if not isinstance(camera, CameraConfig):
        raise EvalError(f"camera must be a CameraConfig or dict (got {camera!r})")
    if not isinstance(replay, ReplayConfig):
        raise EvalError(f"replay must be a ReplayConfig or dict (got {replay!r})")
    if split not in ("train", "val", "test"):
        raise EvalError(f"unknown split {split!r}; expected train, val or test")
    for name, v in (("frames", frames), ("grid", grid)):
        if not (isinstance(v, (int, np.integer)) and v >= 1):
            raise EvalError(f"{name} must be a positive integer (got {v!r})")
    n = int(grid)
    manifest = load_manifest(data_dir)
    chance_cal = _train_mean_geom(camera, replay, False,
                                  data_dir if chance_data is None else chance_data, n, seed,
                                  progress)
    chance = float(chance_cal["train_mean"])

    data = load_split_data(data_dir, split)
    tf = eval_frames(data.shape, frames, seed, split)
    fn = _depthmap_fn(camera, replay, n, EVAL_BATCH)
    tot = _Totals(n)
    with _bar(len(tf), f"depthmap ({split})", progress) as bar:
        for f, valid in _batches(tf, EVAL_BATCH):
            m, o, c, z, pf = fn(data.scenes, data.pose, f, valid, chance)
            tot.add(valid, m, c, z, pf, occ=o)
            bar.update(int(valid.sum()))
    res = {"run": None, "method": DEPTHMAP_METHOD, "task": "depthmap", "loss": None,
           "step": None, "split": split, "frames": int(len(tf)), "seed": int(seed),
           "grid": n, **tot.result(chance),
           "chance_info": chance_cal, "calibration": None,
           "dataset_fingerprint": manifest.get("fingerprint"),
           "within_m": DEFAULT_WITHIN, "step_m": STEP,
           "camera": dataclasses.asdict(camera), "replay": dataclasses.asdict(replay)}
    if out is not None:
        _write_json(Path(out), res)
    return res


def current_result(res: dict, frames: int | None = None, grid: int | None = None) -> bool:
    """True if an `evaluate_run` result was made under the current calibration rules, carries
    the per-frame errors the trend statements' intervals need and, where given, was made
    on `frames` test frames and (for grid models) the `grid` the suite scores on (an
    evaluation made elsewhere, e.g. by `crjax breakdown` calibrating a run on its own
    grid, is redone rather than mixed into the tables)."""
    settings = (res.get("calibration") or {}).get("settings") or {}
    if frames is not None and res.get("frames") != frames:
        return False
    if grid is not None and "grid" in res and res["grid"] != grid:
        return False
    return (settings.get("version") == CALIBRATION_VERSION
            and "zero_abs_err" in (res.get("per_frame") or {}))


# ------------------------------------------------------------------ tables
def _fmt(x, digits=3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def _model_name(r: dict) -> str:
    return f"{r['task']}/{r['loss']}" if r.get("loss") else str(r["task"])


def format_table(results) -> str:
    """Markdown table of one or several `evaluate_run` / `evaluate_depthmap` results, one
    row each; a leading "method" column when any result names its method (rows without
    one show their task/loss there)."""
    if isinstance(results, dict):
        results = [results]
    with_method = any(r.get("method") for r in results)
    head = ["run", "model", "split", "frames", "MAE", "RMSE", "% <= 0.25 m", "over",
            "floor IoU", "pooled IoU", "occl.+free MAE (share)", "chance MAE", "all-0 MAE",
            "covered"]
    if with_method:
        head = ["method"] + head
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        m, o = r["metrics"], r.get("occluded_free")
        occ = f"{_fmt(o['mae'])} ({_fmt(o['share'], 2)})" if o else "-"
        run = Path(r["run"]).name if r.get("run") else "-"
        row = [run, _model_name(r), r["split"], str(r["frames"]),
               _fmt(m["mae"]), _fmt(m["rmse"]), _fmt(m["within"]), _fmt(m["overestimate"]),
               _fmt(m.get("iou")), _fmt(m.get("pooled_iou")), occ, _fmt(r["chance"]["mae"]),
               _fmt((r.get("zero") or {}).get("mae")), _fmt(r.get("covered_fraction"))]
        if with_method:
            row = [r.get("method") or _model_name(r)] + row
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)
