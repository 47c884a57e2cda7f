"""The one renderer cache of the package and its users.

`cached_renderer(camera)` is the render function (`make_renderer`) made once per camera
and march length: training batches, evaluation, statistics and walk rollouts trace it
into their own jitted functions. `jitted_renderer` is its jitted form, made once per
(camera, march length, batched, fields): one pose, or a vmapped batch of poses of one
scene, optionally returning only some `RenderOutput` fields as a tuple (dataset images
take rgb and depth). `render` renders through it.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from crjax.config import CameraConfig
from crjax.scene.core import Scene

from .renderer import RenderOutput, make_renderer


@functools.lru_cache(maxsize=16)
def _renderer(camera: CameraConfig, march_cells: int | None):
    # its constant arrays are computed now even when the first call comes from inside a
    # trace (a user's jit of `depthmap_frame`), so the cache never holds a tracer
    with jax.ensure_compile_time_eval():
        return make_renderer(camera, march_cells=march_cells)


def cached_renderer(camera: CameraConfig, march_cells: int | None = None):
    """`make_renderer(camera, march_cells=march_cells)` with the other settings default,
    made once per (camera, march_cells): the one renderer training batches, evaluation,
    statistics and datasets share (not jitted itself; `jitted_renderer` is)."""
    return _renderer(camera, march_cells)


def _fields_of(fn, fields: tuple[str, ...]):
    def select(scene, pose):
        out = fn(scene, pose)
        return tuple(getattr(out, k) for k in fields)

    return select


@functools.lru_cache(maxsize=32)
def _jitted(camera: CameraConfig, march_cells: int | None, batched: bool,
            fields: tuple[str, ...] | None):
    fn = cached_renderer(camera, march_cells)
    if fields is not None:
        fn = _fields_of(fn, fields)
    return jax.jit(jax.vmap(fn, in_axes=(None, 0)) if batched else fn)


def jitted_renderer(camera: CameraConfig, march_cells: int | None = None, *,
                    batched: bool = False, fields=None):
    """`jax.jit` of `cached_renderer(camera, march_cells)`, made once per arguments:
    fn(scene, pose) for one pose (3,), or with `batched` for poses (N, 3) of one
    unbatched scene (vmapped). fields: names of `RenderOutput` fields to return, as a
    tuple in that order (default: the whole `RenderOutput`)."""
    return _jitted(camera, march_cells, bool(batched),
                   None if fields is None else tuple(fields))


def render(scene: Scene, pose, camera: CameraConfig = CameraConfig(), *,
           march_cells: int | None = None) -> RenderOutput:
    """Render one pose (3,) or a batch of poses (N, 3) of one unbatched scene with the
    cached jitted renderer (`jitted_renderer`) of (camera, march_cells)."""
    pose = jnp.asarray(pose, jnp.float32)
    return jitted_renderer(camera, march_cells, batched=pose.ndim == 2)(scene, pose)
