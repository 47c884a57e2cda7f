"""The `Scene` pytree and its ground truth.

A scene is a 2.5D heightfield on a regular grid: `height[iy, ix]` is the occupied
height (m) above the floor of the cell covering
x in [origin_x + ix * cell, origin_x + (ix + 1) * cell) and
y in [origin_y + iy * cell, origin_y + (iy + 1) * cell); 0 is open floor. Every
column is solid from the floor up to its height. A flat ceiling closes the scene at
`ceiling` m; full-height walls reach it.

Collision and ground-truth geometry use one exact quantity: `obstacle_dist`, the
Euclidean distance (m) from each vertex of the half-cell lattice to the nearest point of
any obstacle cell (a cell taller than `floor_clearance`). Because obstacle cells are
lattice-aligned squares, the nearest point of an obstacle to a half-lattice vertex is
itself a half-lattice vertex, so this distance is an exact Euclidean distance transform of
the lattice's obstacle vertices (`make_scene` computes it on the host from scipy's
nearest points, `lattice_edt` inside compiled code by our own separable transform; the
tests compare both with scipy's distances and with each other, bit for bit).
Half-lattice vertex (a, b) lies at (origin_x + b * cell / 2, origin_y + a * cell / 2);
cell centres are the odd vertices.
"""
from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from . import materials as mat

DEFAULT_CELL = 0.05
DEFAULT_CEILING = 2.6
DEFAULT_FLOOR_CLEARANCE = 0.05
DEFAULT_AGENT_RADIUS = 0.18
DEFAULT_MAX_DIST = 4.0


@struct.dataclass
class Scene:
    """One scene (or a stack of scenes along leading axes).

    height: (H, W) float32, m of occupied height above the floor, 0 = open floor.
    material: (H, W) int32 material id (`crjax.scene.materials`).
    obstacle_dist: (2H+1, 2W+1) float32, m from each half-cell lattice vertex to the
        nearest obstacle cell, exact up to `max_dist` (clipped there).
    reachable: (H, W) bool, cells whose centre is navigable for `agent_radius` and that
        belong to the largest 4-connected navigable component: where walks start.
    cell: () float32, cell size in m.
    origin: (2,) float32, world (x, y) of the grid's lower corner in m.
    ceiling: () float32, ceiling height in m.
    floor_clearance: () float32, obstacles are cells taller than this (m).
    agent_radius: () float32, the radius `reachable` was computed for (m).
    """

    height: jax.Array
    material: jax.Array
    obstacle_dist: jax.Array
    reachable: jax.Array
    cell: jax.Array
    origin: jax.Array
    ceiling: jax.Array
    floor_clearance: jax.Array
    agent_radius: jax.Array

    @property
    def grid_shape(self) -> tuple[int, int]:
        return tuple(self.height.shape[-2:])

    @property
    def extent(self) -> np.ndarray:
        """(x0, x1, y0, y1) in m of an unbatched scene, for plotting."""
        c = float(self.cell)
        ox, oy = (float(v) for v in np.asarray(self.origin))
        h, w = self.grid_shape
        return np.array([ox, ox + w * c, oy, oy + h * c])


class SceneError(ValueError):
    """A scene or its source data is unusable; the message names the problem."""


# --------------------------------------------------------------------------- EDT
@jax.jit
def _column_dist(mask: jax.Array) -> jax.Array:
    """Per column, lattice distance (in vertices) to the nearest True entry of `mask`."""
    n = mask.shape[0]
    idx = jnp.arange(n, dtype=jnp.float32)[:, None]
    big = jnp.float32(1e9)
    last = jax.lax.cummax(jnp.where(mask, idx, -big), axis=0)
    nxt = jax.lax.cummin(jnp.where(mask, idx, big), axis=0, reverse=True)
    return jnp.minimum(idx - last, nxt - idx)


def _edt_impl(mask: jax.Array, spacing: float, max_dist: float) -> jax.Array:
    g = _column_dist(mask)
    kmax = int(np.ceil(max_dist / spacing)) + 1
    cap = jnp.float32(kmax * kmax)
    g2 = jnp.minimum(g * g, cap)
    n_b = mask.shape[1]
    pad = jnp.full((g2.shape[0], kmax), cap, jnp.float32)
    gp = jnp.concatenate([pad, g2, pad], axis=1)

    def body(k, best):
        shifted = jax.lax.dynamic_slice_in_dim(gp, k, n_b, axis=1)
        off = (k - kmax).astype(jnp.float32)
        return jnp.minimum(best, shifted + off * off)

    best = jax.lax.fori_loop(0, 2 * kmax + 1, body, jnp.full_like(g2, cap))
    return jnp.minimum(jnp.sqrt(best) * spacing, max_dist)


_edt_jit = jax.jit(_edt_impl, static_argnums=(1, 2))


def lattice_edt(mask: np.ndarray | jax.Array, spacing: float, max_dist: float) -> jax.Array:
    """Exact Euclidean distance (m) from every lattice point to the nearest True point.

    mask: (A, B) bool on a square lattice of `spacing` m. Distances above `max_dist`
    are clipped to `max_dist`. Felzenszwalb-style separable transform: exact column
    distances by cumulative scans, then a min-plus pass over row offsets.
    """
    return _edt_jit(jnp.asarray(mask, bool), float(spacing), float(max_dist))


def host_lattice_edt(mask: np.ndarray, spacing: float, max_dist: float) -> np.ndarray:
    """`lattice_edt` on the host, bit for bit: (A, B) float32.

    scipy's exact transform names each lattice point's nearest True point; their
    squared distance in lattice units is an integer (exact in float32), rooted and
    scaled in float32 as the device transform does, with its cap: points farther than
    `max_dist` get `max_dist`. `make_scene` uses it (one scipy call instead of a
    compiled loop, 25-40x faster on the suite's scenes at XLA's optimisation level 0);
    the device transform stays for batches of masks inside compiled code."""
    from scipy import ndimage

    mask = np.asarray(mask, bool)
    kmax = int(np.ceil(max_dist / spacing)) + 1
    if not mask.any():
        d2 = np.full(mask.shape, kmax * kmax, np.int64)
    else:
        near = ndimage.distance_transform_edt(~mask, return_distances=False,
                                              return_indices=True)
        rows, cols = np.indices(mask.shape)
        d2 = np.minimum((near[0] - rows) ** 2 + (near[1] - cols) ** 2, kmax * kmax)
    d = np.sqrt(d2.astype(np.float32)) * np.float32(spacing)
    return np.minimum(d, np.float32(max_dist))


def obstacle_vertices(obstacle: np.ndarray) -> np.ndarray:
    """(2H+1, 2W+1) bool: half-lattice vertices that touch an obstacle cell."""
    h, w = obstacle.shape
    v = np.zeros((2 * h + 1, 2 * w + 1), bool)
    for da in range(3):
        for db in range(3):
            v[da:da + 2 * h:2, db:db + 2 * w:2] |= obstacle
    return v


# ------------------------------------------------------------------- construction
def _largest_component(nav: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    labels, n = ndimage.label(nav)
    if n == 0:
        return np.zeros_like(nav)
    sizes = np.bincount(labels.ravel())[1:]
    return labels == (1 + int(np.argmax(sizes)))


def make_scene(
    height: np.ndarray,
    material: np.ndarray | None = None,
    *,
    cell: float = DEFAULT_CELL,
    origin: Sequence[float] = (0.0, 0.0),
    ceiling: float = DEFAULT_CEILING,
    floor_clearance: float = DEFAULT_FLOOR_CLEARANCE,
    agent_radius: float = DEFAULT_AGENT_RADIUS,
    max_dist: float = DEFAULT_MAX_DIST,
    require_start: bool = True,
) -> Scene:
    """Build a `Scene` from a heightfield (host-side, NumPy in, device arrays out).

    height: (H, W) m of occupied height per cell (0 = open floor); values are clipped
    to `ceiling`. material: (H, W) int ids, default plain floor/wall by height.
    The outermost ring of cells is sealed at full height (open cells there become VOID)
    so no walk and no camera ray leaves the grid.
    Raises `SceneError` naming the problem for bad shapes, values or (with
    `require_start`) a scene with no navigable start cell.
    """
    height = np.array(height, dtype=np.float64, copy=True)
    if height.ndim != 2 or min(height.shape) < 3:
        raise SceneError("height must be a 2-D array of at least 3x3 cells, got shape "
                         f"{height.shape}")
    if not np.all(np.isfinite(height)):
        raise SceneError("height contains NaN or infinite values")
    if np.any(height < 0):
        raise SceneError(f"height must be >= 0 m above the floor (min {height.min():.3f})")
    for name, v in (("cell", cell), ("ceiling", ceiling), ("agent_radius", agent_radius),
                    ("max_dist", max_dist)):
        if not (np.isfinite(v) and v > 0):
            raise SceneError(f"{name} must be a positive number of metres, got {v!r}")
    if not (np.isfinite(floor_clearance) and 0 <= floor_clearance < ceiling):
        raise SceneError(f"floor_clearance must be in [0, ceiling), got {floor_clearance!r}")
    if material is None:
        material = np.where(height > floor_clearance, mat.WALL_PLAIN, mat.FLOOR_WOOD)
    material = np.asarray(material)
    if material.shape != height.shape:
        raise SceneError(f"material shape {material.shape} differs from height shape "
                         f"{height.shape}")
    if not np.issubdtype(material.dtype, np.integer):
        raise SceneError(f"material must hold integer ids, got dtype {material.dtype}")
    if material.size and (material.min() < 0 or material.max() >= mat.NUM_MATERIALS):
        raise SceneError(f"material ids must lie in [0, {mat.NUM_MATERIALS}), got "
                         f"[{material.min()}, {material.max()}]")
    material = material.astype(np.int32).copy()
    height = np.minimum(height, ceiling)
    # seal the border
    border = np.zeros(height.shape, bool)
    border[0, :] = border[-1, :] = border[:, 0] = border[:, -1] = True
    open_border = border & (height <= floor_clearance)
    material[open_border] = mat.VOID
    height[border] = ceiling  # full height, so no ray leaves the grid over low border cells

    obstacle = height > floor_clearance
    dist = host_lattice_edt(obstacle_vertices(obstacle), cell / 2.0, max_dist)
    nav = dist[1::2, 1::2] >= agent_radius
    reach = _largest_component(nav)
    if require_start and not reach.any():
        raise SceneError(f"no free start position: no cell is navigable for an agent of radius "
                         f"{agent_radius} m (grid {height.shape}, cell {cell} m)")
    f32 = np.float32
    return Scene(
        height=jnp.asarray(height, f32), material=jnp.asarray(material),
        obstacle_dist=jnp.asarray(dist, f32), reachable=jnp.asarray(reach),
        cell=jnp.asarray(cell, f32), origin=jnp.asarray(np.asarray(origin, f32).reshape(2)),
        ceiling=jnp.asarray(ceiling, f32), floor_clearance=jnp.asarray(floor_clearance, f32),
        agent_radius=jnp.asarray(agent_radius, f32))


def fit_to_grid(height: np.ndarray, material: np.ndarray, grid: tuple[int, int], *,
                ceiling: float = DEFAULT_CEILING) -> tuple[np.ndarray, np.ndarray]:
    """Pad a heightfield (and materials) to `grid` cells with full-height VOID, centred.

    Raises `SceneError` if the scene is larger than the grid.
    """
    h, w = height.shape
    gh, gw = grid
    if h > gh or w > gw:
        raise SceneError(f"scene of {h}x{w} cells is larger than the grid {gh}x{gw}; "
                         f"use a larger grid or a coarser cell")
    top, left = (gh - h) // 2, (gw - w) // 2
    hp = np.full((gh, gw), ceiling, np.float32)
    mp = np.full((gh, gw), mat.VOID, np.int32)
    hp[top:top + h, left:left + w] = height
    mp[top:top + h, left:left + w] = material
    return hp, mp


def stack_scenes(scenes: Sequence[Scene]) -> Scene:
    """Stack unbatched scenes of one grid shape along a new leading axis."""
    if not scenes:
        raise SceneError("cannot stack an empty list of scenes")
    shapes = {s.grid_shape for s in scenes}
    if len(shapes) != 1:
        raise SceneError(f"scenes must share one grid shape to stack, got {sorted(shapes)}")
    return jax.tree.map(lambda *xs: jnp.stack(xs), *scenes)


def index_scene(scenes: Scene, i: int) -> Scene:
    """The i-th scene of a stack."""
    return jax.tree.map(lambda x: x[i], scenes)


# ------------------------------------------------------------------ ground truth
def obstacle_mask(scene: Scene) -> jax.Array:
    """(H, W) bool: cells occupied at the agent's body height (taller than clearance)."""
    return scene.height > scene.floor_clearance


def centre_clearance(scene: Scene) -> jax.Array:
    """(H, W) m from each cell centre to the nearest obstacle (exact, clipped at max_dist)."""
    return scene.obstacle_dist[..., 1::2, 1::2]


def navigable(scene: Scene, radius: float | jax.Array = DEFAULT_AGENT_RADIUS) -> jax.Array:
    """(H, W) bool: cell centres where a cylinder of `radius` m overlaps no obstacle."""
    return centre_clearance(scene) >= radius


def distance_function(scene: Scene, radius: float | jax.Array = DEFAULT_AGENT_RADIUS) -> jax.Array:
    """(H, W) m from each cell centre to the nearest non-navigable point; 0 where not navigable.

    The non-navigable set is the obstacle set dilated by `radius`, so for the Euclidean
    metric this is exactly max(0, clearance - radius).
    """
    return jnp.maximum(centre_clearance(scene) - radius, 0.0)


def world_to_lattice(scene: Scene, xy: jax.Array) -> jax.Array:
    """(..., 2) world (x, y) m -> (..., 2) fractional half-lattice (a, b) = (row, col)."""
    rel = (xy - scene.origin) / (scene.cell * 0.5)
    return jnp.stack([rel[..., 1], rel[..., 0]], axis=-1)


def clearance_lower_bound(scene: Scene, xy: jax.Array) -> jax.Array:
    """A lower bound (m) on the distance from point `xy` (2,) to the nearest obstacle.

    The distance is 1-Lipschitz, so max over the 4 surrounding lattice vertices v of
    dist(v) - |xy - v| never exceeds it; it is exact at vertices and typically within a
    few millimetres elsewhere. Collisions use it, so a cylinder of radius r at a point
    with bound >= r never overlaps an obstacle. Points off the grid get -1.
    (`crjax.sim.dynamics.is_free` evaluates `bound >= r`, the bound rounded down to byte
    codes, without square roots.)
    """
    half = scene.cell * 0.5
    na, nb = scene.obstacle_dist.shape[-2:]
    inv = 1.0 / half  # the same lattice coordinates as `crjax.sim.dynamics.is_free`
    a = (xy[1] - scene.origin[1]) * inv
    b = (xy[0] - scene.origin[0]) * inv
    a0 = jnp.clip(jnp.floor(a).astype(jnp.int32), 0, na - 2)
    b0 = jnp.clip(jnp.floor(b).astype(jnp.int32), 0, nb - 2)
    # four scalar gathers from the flat lattice (much faster under vmap than a 2x2
    # dynamic_slice, which XLA's CPU backend turns into a slow row gather)
    flat = scene.obstacle_dist.reshape(-1)
    i = a0 * nb + b0
    fa = a - a0.astype(a.dtype)
    fb = b - b0.astype(b.dtype)
    ga, gb = fa - 1.0, fb - 1.0
    corner = lambda j, da, db: jnp.take(flat, j, mode="clip") - half * jnp.sqrt(da * da + db * db)  # noqa: E731
    lb = jnp.maximum(jnp.maximum(corner(i, fa, fb), corner(i + 1, fa, gb)),
                     jnp.maximum(corner(i + nb, ga, fb), corner(i + nb + 1, ga, gb)))
    inside = (a >= 0) & (a <= na - 1) & (b >= 0) & (b <= nb - 1)
    return jnp.where(inside, lb, -1.0)


def distance_at(scene: Scene, xy: jax.Array,
                radius: float | jax.Array = DEFAULT_AGENT_RADIUS) -> jax.Array:
    """Distance function (m) at world points `xy` (..., 2): bilinear in the exact lattice
    clearance, minus `radius`, floored at 0 (for evaluating remote floor points)."""
    ab = world_to_lattice(scene, xy)
    na, nb = scene.obstacle_dist.shape[-2:]
    a = jnp.clip(ab[..., 0], 0, na - 1.001)
    b = jnp.clip(ab[..., 1], 0, nb - 1.001)
    a0 = jnp.floor(a).astype(jnp.int32)
    b0 = jnp.floor(b).astype(jnp.int32)
    fa, fb = a - a0, b - b0
    d = scene.obstacle_dist
    v = (d[a0, b0] * (1 - fa) * (1 - fb) + d[a0 + 1, b0] * fa * (1 - fb)
         + d[a0, b0 + 1] * (1 - fa) * fb + d[a0 + 1, b0 + 1] * fa * fb)
    return jnp.maximum(v - radius, 0.0)
