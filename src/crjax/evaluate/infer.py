"""Running a trained model over evaluation frames: the compiled per-batch inference
functions of each task and `infer_batches`, which feeds a split's frames through them.

Remote models (task 'remote', `remote_fn`). Per frame: one encoding of the image, then
the decoder at the n x n `grid.eval_grid(n, config.replay_config())` points x A headings
(`decode.headings(A)`; A = 1, heading 0, for a model without angle conditioning and for
free-space models: `num_headings`). The model's pixel and depth inputs and the coverage
mask come from `grid.project_grid` (pose independent, so every frame scores the same
points: `grid_inputs`); the ground truth (gt_distance, gt_free, occluded) from
`grid.frame_targets` with the rendered depth. The outputs are reduced per point to what
decoding needs (`summary`: the max over headings of the cumulative probability, the min
over headings of the steps, P(occupied)) or kept per heading (`per_heading=True`, for
the figures and the topography analysis, `evaluate.predict`).

Supervised and depth models (`supervised_fn`, `depth_fn`): the model of the whole image
at the true pose; summary: P(free) (B, n*n) of the supervised model's
`floorplan_logits` (B, n, n), which must be the evaluation grid (`EvalError`
otherwise), or the depth network's predicted z-depth (B, H, W). Egocentric models
(`ego_fn`): the softmax (B, 3, K) or decoded steps (B, 3) per next action, and the DF at
the camera, `scene.core.distance_at(scene, pose_xy)`.

`outputs_fn` replaces the model's outputs, for oracles and baselines: remote
`outputs_fn(decode, query) -> dict` with decode(pixel, heading, depth) the model's
decoder on this batch's features and query a dict of (B, Q) arrays (one chunk of Q =
points x headings queries, the heading fastest) pixel (+2), heading, depth,
gt_distance, gt_free, covered, frame (+3, the (scene, walk, step) of the query's frame);
egocentric `outputs_fn(decode, query)` with decode() the model's outputs and query
dict(image, gt_distance); supervised and depth `outputs_fn(decode, query)` with decode()
the model's outputs and query dict(image, frame (B, 3), gt_free, gt_distance, covered
(B, n, n)). It returns the model's output dict (logits / regression / free_logit /
floorplan_logits / log_depth). Without a hook (`model_outputs`) the remote model is
queried through `models.pifu.decode_at_headings`: the same outputs (to float rounding)
in the same layout, with each point's heading-independent terms computed once for all
its headings.

The compiled functions are memoised (`train.memo.cached`, on `EVAL_FIELDS`) per
(config, grid, headings, batch, outputs hook); frames go through them in fixed batches
of `frames.EVAL_BATCH` (the last batch padded and masked) and remote decoder queries in
chunks of at most QUERY_CHUNK, so memory stays bounded whatever the number of frames and
the grid are.
"""
from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp

from crjax.datasets.grid import eval_grid, frame_targets, project_grid

from ..scene.core import distance_at, index_scene
from ..train.config import EVAL_FIELDS
from ..train.memo import cached
from .baselines import supervised_prob_free
from .decode import headings as heading_grid
from .frames import EVAL_BATCH, batches, progress_bar
from .runs import EvalError

QUERY_CHUNK = 1 << 15
"""At most this many remote decoder queries (frames x points x headings) at once."""

project = jax.jit(project_grid, static_argnums=1)
"""`grid.project_grid`, compiled once per camera."""


def model_outputs(decode: Callable, query: dict) -> dict:
    """The default outputs hook: the model itself."""
    if "pixel" in query:
        return decode(query["pixel"], query["heading"], query["depth"])
    return decode()


def num_headings(config, A: int) -> int:
    """The headings a grid model is decoded at: A, or 1 for models that ignore the
    heading (supervised, depth, free space, no angle conditioning)."""
    if config.task in ("supervised", "depth"):
        return 1
    if config.loss == "free_space" or not config.model_config().use_angle:
        return 1
    return int(A)


def decode_steps(config, reg):
    """Step counts of a regression model's raw output: `losses.decode_regression` (log
    space) for regression_l1, max(out, 0) otherwise."""
    from ..models.losses import decode_regression

    reg = jnp.asarray(reg, jnp.float32)
    if config.loss == "regression_l1":
        return decode_regression(reg)
    return jnp.maximum(reg, 0.0)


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
    return jnp.min(decode_steps(config, out["regression"]).reshape(B, Q, A), axis=2)


def _per_heading(config, out: dict, shape):
    """Per-query model outputs (B, Q', ...) -> every heading's value (B, Q, A, ...):
    probabilities (classification), P(occupied) (free space) or steps (regression).
    shape = (B, Q, A)."""
    if config.loss == "classification":
        v = jax.nn.softmax(out["logits"].astype(jnp.float32), -1)
    elif config.loss == "free_space":
        v = jax.nn.sigmoid(out["free_logit"].astype(jnp.float32))
    else:
        v = decode_steps(config, out["regression"])
    return v.reshape(tuple(shape) + v.shape[2:])


def grid_inputs(config, n: int):
    """The remote model's inputs at the n x n evaluation grid points: pixel (n*n, 2)
    clipped to the image, depth (n*n,), covered (n*n,) bool (projects inside the image).

    They do not depend on the pose, so they are computed once from the ground frame
    (exact for the grid's symmetric points, e.g. the ones on the field of view's edge,
    whose coverage would otherwise flip with the rounding of each pose's world
    coordinates)."""
    cam = config.camera
    grid = eval_grid(n, config.replay_config()).reshape(-1, 2)
    g_pix, g_depth, g_cov = project(grid, cam)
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
    """What a remote inference function needs for (config, grid n, headings A, batch B):
    the model, the renderer, the grid and its pose-independent model inputs, the headings
    and the query chunking, and `frame` (render + ground truth of a frame)."""

    def __init__(self, config, n: int, A: int, B: int):
        from ..models import make_model
        from ..render import cached_renderer

        cam = config.camera
        self.model_config = config.model_config()
        self.model = make_model(self.model_config)
        self.render = cached_renderer(cam)
        self.camera = cam
        self.grid = eval_grid(n, config.replay_config()).reshape(-1, 2)
        self.B, self.A = B, A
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

    def queries(self, frames, targets: dict, covered) -> dict:
        """The per-point query arrays of a batch in chunks: {pixel, depth, gt_distance,
        gt_free, covered, frame} each (nc, B, pc, ...), the points padded to nc * pc."""
        B, Q, pc, nc = self.B, self.Q, self.pc, self.nc
        pad = nc * pc - Q
        padq = lambda x: jnp.pad(x, [(0, 0), (0, pad)] + [(0, 0)] * (x.ndim - 2))  # noqa: E731
        q = dict(pixel=padq(jnp.broadcast_to(self.pixel, (B, Q, 2))),
                 depth=padq(jnp.broadcast_to(self.depth, (B, Q))),
                 gt_distance=padq(targets["gt_distance"]), gt_free=padq(targets["gt_free"]),
                 covered=padq(covered),
                 frame=padq(jnp.broadcast_to(frames[:, None, :], (B, Q, 3))))
        return {k: jnp.moveaxis(v.reshape((B, nc, pc) + v.shape[2:]), 1, 0) for k, v in q.items()}

    def outputs(self, variables, feats, chunk: dict, outputs_fn: Callable) -> dict:
        """The model's (or the hook's) outputs for one chunk of `queries`: (B, pc) points x
        A headings -> (B, pc * A) queries, heading fastest."""
        if outputs_fn is model_outputs:
            return self.decode_headings(variables, feats, chunk["pixel"], chunk["depth"])
        B, pc, A = self.B, self.pc, self.A
        query = {k: jnp.repeat(v, A, axis=1) for k, v in chunk.items()}
        query["heading"] = jnp.tile(self.headings, (B, pc))

        def decode(pixel, heading, depth):
            return self.decode(variables, feats, pixel, heading, depth)

        return outputs_fn(decode, query)


@cached(fields=EVAL_FIELDS)
def remote_fn(config, n: int, A: int, B: int, outputs_fn: Callable = model_outputs,
              per_heading: bool = False):
    """jit fn(variables, scenes, pose, frames (B, 3)) -> dict(gt_distance, gt_free,
    covered, occluded (covered and hidden in the frame), each (B, n*n), and
      per_heading False: summary (B, n*n, ...), what decoding needs (module docstring);
      per_heading True: out, every heading's output: probabilities (B, n*n, A, K),
        steps (B, n*n, A) or P(occupied) (B, n*n) (free space); image (B, H, W, 3)
        uint8, the rendered frames; world_xy (B, n*n, 2) the grid points' world (x, y)).
    A remote model on the grid, `outputs_fn` its outputs hook (module docstring)."""
    su = RemoteSetup(config, n, A, B)
    reduce = functools.partial(_per_heading if per_heading else _summary, config)

    def fn(variables, scenes, pose, frames):
        rgb, t = jax.vmap(lambda f: su.frame(scenes, pose, f))(frames)
        feats = su.encode(variables, rgb)
        covered = jnp.broadcast_to(su.covered, (B, su.Q))

        def chunk(c):
            return reduce(su.outputs(variables, feats, c, outputs_fn), (B, su.pc, A))

        s = jax.lax.map(chunk, su.queries(frames, t, covered))      # (nc, B, pc, ...)
        s = jnp.moveaxis(s, 0, 1).reshape((B, su.nc * su.pc) + s.shape[3:])[:, :su.Q]
        res = dict(gt_distance=t["gt_distance"], gt_free=t["gt_free"], covered=covered,
                   occluded=t["occluded"] & covered)
        if not per_heading:
            return dict(summary=s, **res)
        return dict(out=s[:, :, 0] if config.loss == "free_space" else s, image=rgb,
                    world_xy=t["world_xy"], **res)

    return jax.jit(fn)


@cached(fields=EVAL_FIELDS)
def ego_fn(config, B: int, outputs_fn: Callable = model_outputs):
    """fn(variables, scenes, pose, frames) -> dict(summary: probs (B, 3, K) or steps
    (B, 3), gt_distance (B,), image (B, h, w, 3) uint8, the frames it saw, and for a model
    that hears echo (B, F, T, 2), the features it heard) of an egocentric model. Each
    frame's scene and pose are picked before the jitted part, so one compiled program
    serves every split and dataset of the same grid (a model that hears compiles its
    echoes once, not per split)."""
    from ..echo.features import features
    from ..models import make_model
    from ..render import cached_renderer

    model = make_model(config.model_config())
    render = cached_renderer(config.camera)

    hears = config.model_config().sensor != "rgb"

    def one_frame(scene, p):
        echo = features(scene, p) if hears else jnp.zeros((0,))
        return render(scene, p).rgb, echo, distance_at(scene, p[:2])

    @jax.jit
    def core(variables, frame_scenes, frame_poses):
        rgb, echo, gt = jax.vmap(one_frame)(frame_scenes, frame_poses)
        args = (rgb, echo) if hears else (rgb,)
        out = outputs_fn(lambda: model.apply(variables, *args, train=False),
                         dict(image=rgb, gt_distance=gt))
        if config.loss == "classification":
            s = jax.nn.softmax(out["logits"].astype(jnp.float32), -1)
        else:
            s = decode_steps(config, out["regression"])
        return dict(summary=s, gt_distance=gt, image=rgb, **({"echo": echo} if hears else {}))

    def fn(variables, scenes, pose, frames):
        f = jnp.asarray(frames)
        return core(variables, jax.tree.map(lambda a: a[f[:, 0]], scenes),
                    pose[f[:, 0], f[:, 1], f[:, 2]])

    return fn


def _image_model_fn(config, n: int, B: int, outputs_fn, summarize: Callable):
    """jit fn(variables, scenes, pose, frames (B,3)) -> dict(summary, gt_distance,
    gt_free, covered, occluded (B, n*n)) of a model of the whole image (supervised,
    depth): summary = summarize(model outputs) of the frames rendered at the true pose."""
    from ..models import make_model
    from ..render import cached_renderer

    cam, rc = config.camera, config.replay_config()
    model = make_model(config.model_config())
    grid = eval_grid(n, rc)
    g_cov = project(grid, cam)[2]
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


@cached(fields=EVAL_FIELDS)
def supervised_fn(config, n: int, B: int, outputs_fn: Callable = model_outputs):
    """`_image_model_fn` of a supervised model: summary (B, n*n) P(free)."""
    def summarize(out):
        logits = out["floorplan_logits"]
        if tuple(logits.shape) != (B, n, n):
            raise EvalError(f"supervised floorplan_logits have shape {tuple(logits.shape)}, "
                            f"expected {(B, n, n)} (the evaluation grid)")
        return supervised_prob_free(logits).reshape(B, n * n)

    return _image_model_fn(config, n, B, outputs_fn, summarize)


@cached(fields=EVAL_FIELDS)
def depth_fn(config, n: int, B: int, outputs_fn: Callable = model_outputs):
    """`_image_model_fn` of a depth network: summary (B, H, W) predicted z-depth m."""
    return _image_model_fn(config, n, B, outputs_fn,
                           lambda out: jnp.exp(out["log_depth"].astype(jnp.float32)))


def task_fn(config, n: int, A: int, B: int, outputs_fn: Callable):
    """The inference function of the config's task for batches of B frames, output
    key "summary" (`remote_fn`, `supervised_fn`, `depth_fn`, `ego_fn`)."""
    if config.task == "remote":
        return remote_fn(config, n, A, B, outputs_fn)
    if config.task == "supervised":
        return supervised_fn(config, n, B, outputs_fn)
    if config.task == "depth":
        return depth_fn(config, n, B, outputs_fn)
    return ego_fn(config, B, outputs_fn)


def infer_batches(config, variables, data, frames, n: int, A: int, outputs_fn: Callable,
                  desc: str, progress: bool):
    """Run the model over `frames` of the split `data` (`SplitData`), EVAL_BATCH at a
    time: a generator of (batch output dict (on the device), valid (B,) bool)."""
    B = EVAL_BATCH
    fn = task_fn(config, n, A, B, outputs_fn)
    with progress_bar(len(frames), desc, progress) as bar:
        for f, valid in batches(frames, B):
            out = fn(variables, data.scenes, data.pose, f)
            yield out, valid
            bar.update(int(valid.sum()))
