"""The render function: its output, the stages in order, and its chunked vmap.

`render_pose` runs the stages for one pose: `march.march_pose` (plane constants, blocking
slopes), `hit.cell_hit` (each pixel's blocking cell), `hit.classify` (against the
ceiling), `shade.shade`. `make_renderer` closes it over a `plan.RenderPlan`. Under vmap
the batch runs as `lax.map` over vmapped chunks of `chunk` poses so the intermediates
stay in cache (a `custom_vmap` rule; results are identical to a plain vmap). The
renderer is not differentiable (custom_vmap has no JVP; outputs are discrete).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from crjax.config import CameraConfig
from crjax.scene.core import Scene

from .hit import cell_hit, classify, decode, packed_cells, world_dirs
from .march import march, march_pose, plane_setup
from .plan import RenderPlan, make_plan
from .shade import floor_points, hit_points, shade


@struct.dataclass
class RenderOutput:
    """rgb: (H, W, 3) uint8. depth: (H, W) float32 z-depth in m (max_depth where nothing
    is hit). floor: (H, W) bool, the first hit is the floor plane. floor_xy: (H, W, 2)
    float32 world (x, y) of the floor point seen (valid where `floor`)."""

    rgb: jax.Array
    depth: jax.Array
    floor: jax.Array
    floor_xy: jax.Array


def render_pose(plan: RenderPlan, scene: Scene, pose: jax.Array) -> RenderOutput:
    """The frame of `plan`'s camera at pose (3,) (x, y, yaw) in an unbatched scene."""
    pose = jnp.asarray(pose, jnp.float32)
    ps, thr, tc = march_pose(plan, scene, pose)
    pxy = pose[0], pose[1]
    dxw, dyw = world_dirs(plan, ps)
    r = cell_hit(plan, scene, packed_cells(scene), ps, thr, tc, pose, dxw, dyw)
    t, code = classify(plan, scene, r)
    f = decode(code)
    depth = jnp.where(f["hit"], t, plan.max_depth)
    hx, hy, hz = hit_points(plan, pxy, t, dxw, dyw)
    floor_xy = floor_points(f, hx, hy)
    rgb = shade(plan, f, hx, hy, hz, depth, dxw, dyw)
    return RenderOutput(rgb=rgb, depth=depth.astype(jnp.float32), floor=f["floor"],
                        floor_xy=floor_xy.astype(jnp.float32))


def make_renderer(camera: CameraConfig, *, march_cells: int | None = None,
                  planes: int | None = None, chunk: int | None = None):
    """A pure render function `render_fn(scene, pose) -> RenderOutput` for `camera`.

    scene: an unbatched `Scene`; pose: (3,) float32 (x, y, yaw) in m and radians.
    march_cells: grid cells each plane's ray crosses (fixed trip count; default 256, at
    least 9 m at 5 cm cells; rounded up to a multiple of 16). Rays that cross no blocking
    cell within the march see nothing (depth max_depth). planes: vertical planes marched
    when pitch != 0 (default about PLANE_OVERSAMPLE per pixel of azimuth); ignored at
    pitch 0 (one per column). chunk: poses per chunk under vmap (default: automatic).

    jit and vmap it freely (over poses and/or scenes; it closes over constants only).
    Under vmap it runs the batch in chunks of `chunk` poses (`lax.map` over vmapped
    chunks) so intermediates stay in cache; outputs are identical. Attributes: core (the
    same function without the chunked vmap rule), march(scene, pose) (blocking slopes,
    chunk maxima and reach per plane), plan, camera, march_cells, planes, chunk.
    """
    plan = make_plan(camera, march_cells, planes, chunk)

    def core(scene: Scene, pose: jax.Array) -> RenderOutput:
        return render_pose(plan, scene, pose)

    render_fn = chunked_vmap(core, plan.chunk)
    render_fn.core = core
    render_fn.march = lambda scene, pose: march(plan, scene, plane_setup(plan, scene, pose))
    render_fn.plan = plan
    render_fn.camera = camera
    render_fn.march_cells = plan.march_cells
    render_fn.planes = plan.planes
    render_fn.chunk = plan.chunk
    return render_fn


def _batch_leaves(tree, batched, axis_size: int):
    """Every leaf of `tree` batched (unbatched ones broadcast to axis_size)."""
    return jax.tree.map(lambda x, bb: x if bb else jnp.broadcast_to(x, (axis_size,) + x.shape),
                        tree, batched)


def _split(x, n: int, cs: int):
    """x (B, ...) padded (repeating x[0]) to n * cs and reshaped to (n, cs, ...)."""
    pad = n * cs - x.shape[0]
    if pad:
        x = jnp.concatenate([x, jnp.broadcast_to(x[:1], (pad,) + x.shape[1:])])
    return x.reshape((n, cs) + x.shape[1:])


def _chunked_map(inner, scene, pose, any_scene: bool, axis_size: int, cs: int):
    """`inner` over the batch as `lax.map` over chunks of cs elements."""
    n = -(-axis_size // cs)
    poses = _split(pose, n, cs)
    if any_scene:
        scenes = jax.tree.map(lambda x: _split(x, n, cs), scene)
        out = jax.lax.map(lambda a: inner(a[0], a[1]), (scenes, poses))
    else:
        out = jax.lax.map(lambda q: inner(scene, q), poses)
    return jax.tree.map(lambda x: x.reshape((n * cs,) + x.shape[2:])[:axis_size], out)


def chunked_vmap(core, chunk: int):
    """`core(scene, pose)` whose vmap runs `lax.map` over vmapped chunks of `chunk`
    elements (one plain vmap when the batch fits one chunk).

    `core` and its two vmaps (over poses; over poses and scenes) are traced through
    `jax.jit`s made once here, so every program that renders with the same shapes reuses
    their traces instead of tracing the renderer again (XLA inlines them: the compiled
    code is the same)."""
    inners = {axes: jax.jit(jax.vmap(core, in_axes=(axes, 0))) for axes in (0, None)}
    fn = jax.custom_batching.custom_vmap(jax.jit(core))

    @fn.def_vmap
    def _rule(axis_size, in_batched, scene, pose):
        scene_b, pose_b = in_batched
        if not pose_b:
            pose = jnp.broadcast_to(pose, (axis_size,) + pose.shape)
        any_scene = any(jax.tree.leaves(scene_b))
        if any_scene:  # batch every scene leaf so the chunks can slice them
            scene = _batch_leaves(scene, scene_b, axis_size)
        inner = inners[0 if any_scene else None]
        cs = min(chunk, axis_size)
        if cs >= axis_size:
            out = inner(scene, pose)
        else:
            out = _chunked_map(inner, scene, pose, any_scene, axis_size, cs)
        return out, jax.tree.map(lambda _: True, out)

    return fn
