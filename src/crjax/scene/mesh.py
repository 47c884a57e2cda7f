"""Import scenes from heightmaps and triangle meshes.

`from_heightmap` wraps an array of heights (`crjax.scene.heightmap`, re-exported here);
`from_mesh` turns a mesh file (OBJ, GLB, GLTF, PLY, STL) or a `trimesh.Trimesh` into a
`Scene` heightfield:

1. **Up axis.** The mesh is rotated so that `up_axis` becomes +z (proper rotations
   only, so face winding is kept; Y-up maps (x, y, z) -> (x, -z, y) as Blender does
   for glTF).
2. **Orientation and floor** (`crjax.scene.levels`). Closed components of negative
   volume are inverted and flipped; the storeys' floors are the large upward horizontal
   levels with a body height of room between them, lowest first, and `level` picks one
   (default 0, the lowest). The mesh is shifted so that floor lies at z = 0.
3. **Ceiling.** Unless given, the lowest horizontal level (either facing) above
   `body_height` holding at least half the floor's area; otherwise 2.6 m.
4. **Rasterisation.** Every triangle is sampled deterministically: rows parallel to its
   longest edge at most `cell / 2` apart, points along each row at most `cell / 2`
   apart, plus its other two edges (so vertices, edges and thin or vertical faces all
   get samples, about one per (cell/2)^2 of area). Each sample is binned into its cell
   after a tiny nudge (1e-3 cell) against the face normal and towards the triangle's
   centroid, so faces lying exactly on cell boundaries (lattice-aligned meshes, such as
   `export.to_mesh` output) fall into the solid side. Per cell:

   - *floor*: an upward sample within max(floor_clearance, 2 cm) of z = 0;
   - *occupied*: a sample in the agent's band (floor_clearance, min(body_height,
     ceiling)], or the band lies inside a solid: the nearest non-vertical surface above
     the band faces up (its outward normal points up, so solid is beneath it; at equal
     heights upward wins, so wall tops flush with a ceiling stay solid);
   - *height* of an occupied cell: start at the highest in-band sample (or the band top)
     and climb the column's sorted samples while they are connected: gaps up to
     1.5 cells, or a gap under an upward face or over a downward face (inside a solid).
     The top reached, capped at the ceiling, is the height. So a table top at 0.75 m gives
     0.75 even with a lamp hanging above it, a wall gives the ceiling height, and a box
     hanging entirely above the band is not an obstacle.

   With `subcells` > 1 (default 2) this is done on subcells of cell / subcells, and a
   cell takes the verdict of its subcells (`crjax.scene.raster.rasterise`): thick solids by a
   bias-corrected majority, so their faces fall to the nearest cell boundary rather than
   the outer one, thinner features wherever they enter the band. Collisions, start cells
   and the DF ground truth then use the exact distance to the blocked subcells
   (`crjax.scene.collision`), so they stay conservative to within one subcell.

   Unoccupied cells without floor (outside the mesh's footprint, holes) become VOID at
   full height. The grid is the mesh's xy bounds snapped outwards to multiples of `cell`
   plus a one-cell border, with the origin chosen so world x, y equal the rotated,
   floor-shifted mesh's x, y.

Errors are `SceneError`s whose message names the problem and the source.
"""
from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from . import materials as mat
from .collision import fine_obstacle_dist, valid_subcells, with_obstacle_dist
from .core import (
    DEFAULT_CEILING,
    DEFAULT_FLOOR_CLEARANCE,
    DEFAULT_MAX_DIST,
    Scene,
    SceneError,
    make_scene,
)
from .heightmap import check_grid, from_heightmap, pad_to_grid, positive
from .levels import Level, find_ceiling, floor_levels, orient, turn_floor_up
from .raster import rasterise

MESH_SUFFIXES = (".obj", ".glb", ".gltf", ".ply", ".stl")
UP_AXES = ("x", "y", "z", "-x", "-y", "-z")

# rotations taking the named axis to +z (rows: new x, y, z in old coordinates)
UP_ROTATIONS = {
    "z": np.eye(3),
    "-z": np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], float),
    "y": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float),
    "-y": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float),
    "x": np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float),
    "-x": np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float),
}

MAX_CELLS = 32_000_000  # refuse grids larger than this (mesh probably not in metres)

__all__ = ["MESH_SUFFIXES", "UP_AXES", "UP_ROTATIONS", "MAX_CELLS", "from_heightmap",
           "load_mesh", "import_mesh", "from_mesh", "explain"]


# ---------------------------------------------------------------------- loading
def _describe(source: Any) -> str:
    if isinstance(source, (str, os.PathLike)):
        return os.fspath(source)
    return f"<{type(source).__name__}>"


def load_mesh(source: Any):
    """`(trimesh.Trimesh, name)` from a path or a trimesh object; scenes are concatenated
    with their node transforms applied. Raises `SceneError` naming the source."""
    import trimesh

    name = _describe(source)
    if isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        if not os.path.exists(path):
            raise SceneError(f"mesh file not found: {path}")
        if os.path.isdir(path):
            raise SceneError(f"mesh path is a directory, not a file: {path}")
        suffix = os.path.splitext(path)[1].lower()
        if suffix not in MESH_SUFFIXES:
            raise SceneError(f"unsupported mesh format {suffix!r} for {path}; "
                             f"expected one of {', '.join(MESH_SUFFIXES)}")
        try:
            loaded = trimesh.load(path, force="mesh", process=False)
        except Exception as e:  # trimesh raises many types for bad files
            raise SceneError(f"cannot read mesh file {path} (corrupt or unreadable "
                             f"{suffix[1:].upper()}): {type(e).__name__}: {e}") from None
    else:
        loaded = source
    if isinstance(loaded, trimesh.Scene):
        try:
            loaded = loaded.to_mesh()
        except Exception as e:
            raise SceneError(f"cannot combine the meshes of scene {name}: {e}") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise SceneError(f"{name} holds no triangle mesh (got {type(loaded).__name__}); "
                         f"corrupt file or point cloud / line data")
    if len(loaded.faces) == 0 or len(loaded.vertices) == 0:
        raise SceneError(f"empty mesh: no triangles in {name} (corrupt or empty file)")
    return loaded, name


def _classify(height, occupied, has_floor, body_height, ceiling, floor_material):
    m = np.full(height.shape, floor_material, np.int32)
    m[occupied & (height <= body_height)] = mat.TABLE
    m[occupied & (height > body_height)] = mat.SHELF
    m[occupied & (height >= ceiling - 1e-3)] = mat.WALL_PLAIN
    m[~occupied & ~has_floor] = mat.VOID
    return m


def _check_options(name, cell, up_axis, body_height, floor_clearance, ceiling, level,
                   subcells, grid, make_scene_kwargs) -> tuple:
    """Validated (cell, axis, body_height, fc, ceiling, level, subcells, grid) of
    `import_mesh`."""
    where = f" (mesh {name})"
    cell = positive("cell", cell, where)
    axis = up_axis.strip().lower().removeprefix("+") if isinstance(up_axis, str) else None
    if axis not in UP_ROTATIONS:
        raise SceneError(f"bad up_axis {up_axis!r} for mesh {name}: expected one of "
                         f"{', '.join(UP_AXES)}")
    body_height = positive("body_height", body_height, where)
    try:
        fc = float(floor_clearance)
    except (TypeError, ValueError):
        fc = float("nan")
    if not (math.isfinite(fc) and 0 <= fc < body_height):
        raise SceneError(f"floor_clearance must be in [0, body_height={body_height}) m, got "
                         f"{floor_clearance!r}{where}")
    if ceiling is not None:
        ceiling = positive("ceiling", ceiling, where)
        if ceiling <= fc:
            raise SceneError(f"ceiling {ceiling} m must be above floor_clearance {fc} m{where}")
    if not valid_subcells(subcells):
        raise SceneError(f"subcells must be 1 or an even number >= 2, got {subcells!r}{where}")
    if not (isinstance(level, (int, np.integer)) and not isinstance(level, bool) and level >= 0):
        raise SceneError(f"level must be a storey index >= 0 (0: the lowest), got "
                         f"{level!r}{where}")
    for k in ("cell", "origin", "ceiling"):
        if k in make_scene_kwargs:
            raise SceneError(f"from_mesh sets {k!r} itself; do not pass it{where}")
    return cell, axis, body_height, fc, ceiling, int(level), int(subcells), (
        None if grid is None else check_grid(grid))


def _triangles(mesh, name: str, axis: str, scale: float = 1.0):
    """(tris (T, 3, 3) scaled by `scale` (to metres) and rotated so `axis` is +z, normals
    from the winding, areas)."""
    verts = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces, np.int64)
    if not np.all(np.isfinite(verts)):
        raise SceneError(f"mesh {name} has NaN or infinite vertex coordinates")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise SceneError(f"mesh {name} has face indices outside its vertex list")
    tris = (scale * verts @ UP_ROTATIONS[axis].T)[faces]
    cr = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    dbl = np.linalg.norm(cr, axis=1)
    if not np.any(dbl > 0):
        raise SceneError(f"empty mesh: all {len(faces)} triangles of {name} have zero area")
    normals = np.where(dbl[:, None] > 0, cr / np.maximum(dbl, 1e-300)[:, None], 0.0)
    return tris, normals, 0.5 * dbl


def _pick_floor(tris, orientation, areas, body_height, level: int, name: str,
                up_axis) -> tuple[list[Level], Level]:
    levels = floor_levels(tris, orientation, areas, body_height)
    if not levels:
        raise SceneError(
            f"no floor found in mesh {name}: no upward-facing horizontal surface holds "
            f">= 50% of the largest one's area, >= 5% of the footprint and >= 0.25 m^2 "
            f"(is up_axis={up_axis!r} right?)")
    if level >= len(levels):
        found = ", ".join(f"{i}: z = {lv.z:.3f} m" for i, lv in enumerate(levels))
        raise SceneError(f"mesh {name} has {len(levels)} storey(s) ({found}); level "
                         f"{level} does not exist")
    return levels, levels[level]


def _grid_frame(tris, cell: float, grid, name: str):
    """(shape (H, W), origin (2,)) of the mesh's footprint: its xy bounds snapped
    outwards to the cell lattice with one cell of border (unless a fixed grid leaves no
    room for it)."""
    lo = tris[:, :, :2].reshape(-1, 2).min(0)
    hi = tris[:, :, :2].reshape(-1, 2).max(0)
    n0 = np.floor(lo / cell + 1e-3).astype(np.int64)
    n1 = np.maximum(np.ceil(hi / cell - 1e-3).astype(np.int64), n0 + 1)
    fw, fh = (int(v) for v in (n1 - n0))  # footprint in cells (x, y)
    if grid is not None and (fh > grid[0] or fw > grid[1]):
        raise SceneError(f"mesh {name} footprint of {fh}x{fw} cells ({fh * cell:.2f} x "
                         f"{fw * cell:.2f} m) is larger than the grid {grid[0]}x{grid[1]}; use "
                         f"a larger grid or a coarser cell")
    by = 1 if grid is None or fh + 2 <= grid[0] else 0
    bx = 1 if grid is None or fw + 2 <= grid[1] else 0
    shape = (fh + 2 * by, fw + 2 * bx)
    if shape[0] * shape[1] > MAX_CELLS:
        raise SceneError(f"mesh {name} spans {fw * cell:.1f} x {fh * cell:.1f} m = "
                         f"{shape[0]}x{shape[1]} cells at cell {cell} m, more than {MAX_CELLS}; "
                         f"is it in metres? use a coarser cell or scale it")
    return shape, (n0 - np.array([bx, by])) * cell


def _materials(material, height, occupied, has_floor, body_height, ceiling, origin, cell,
               grid, name):
    """(height, material, origin) on the final grid (`from_mesh`'s `material`)."""
    where = f" (mesh {name})"
    if material is None or isinstance(material, (int, np.integer)):
        fm = mat.FLOOR_WOOD if material is None else int(material)
        if not 0 <= fm < mat.NUM_MATERIALS:
            raise SceneError(f"material id {fm} outside [0, {mat.NUM_MATERIALS}){where}")
        m = _classify(height, occupied, has_floor, body_height, ceiling, fm)
        if grid is not None:
            height, m, origin = pad_to_grid(height, m, origin, cell, grid, ceiling, f"mesh {name}")
        return height, m, origin
    if grid is not None:
        height, _, origin = pad_to_grid(height, np.zeros(height.shape, np.int32), origin, cell,
                                        grid, ceiling, f"mesh {name}")
    m = np.asarray(material)
    if m.shape != height.shape:
        raise SceneError(f"material shape {m.shape} differs from the scene grid "
                         f"{height.shape}{where}")
    return height, m, origin


def _fine_collisions(scene: Scene, fine: np.ndarray, shape, sub: int, kw: dict) -> Scene:
    """`scene` with the collision field of its blocked subcells (`scene.collision`),
    padded as the heightfield was (centred in a fixed grid, VOID around)."""
    gh, gw = scene.grid_shape
    top, left = (gh - shape[0]) // 2, (gw - shape[1]) // 2
    pad = np.ones((gh * sub, gw * sub), bool)
    pad[top * sub:(top + shape[0]) * sub, left * sub:(left + shape[1]) * sub] = fine
    dist = fine_obstacle_dist(pad, sub, float(scene.cell), kw.get("max_dist", DEFAULT_MAX_DIST))
    scene = with_obstacle_dist(scene, dist)
    if kw.get("require_start", True) and not np.asarray(scene.reachable).any():
        raise SceneError(f"no free start position: no cell is navigable for an agent of "
                         f"radius {float(scene.agent_radius)} m")
    return scene


def _floor_frame(tris, normals, areas, body_height, level, name, up_axis, ceiling):
    """Orient the faces, pick the floor of storey `level` and shift it to z = 0, and
    find the ceiling unless given: (tris, normals, orientation, levels, floor, ceiling,
    detected)."""
    orientation = orient(tris, normals, areas)
    levels, floor = _pick_floor(tris, orientation, areas, body_height, level, name, up_axis)
    normals = turn_floor_up(tris, orientation, floor.z)
    tris = tris.copy()
    tris[:, :, 2] -= floor.z
    detected = ceiling is None
    if detected:
        ceiling = find_ceiling(tris, normals, areas, floor.area, body_height)
        detected = ceiling is not None
        ceiling = DEFAULT_CEILING if ceiling is None else ceiling
    return tris, normals, orientation, levels, floor, ceiling, detected


def _heightfield(tris, normals, cell, grid, name, fc, body_height, ceiling, subcells):
    """(occupied, height with VOID at the ceiling, has_floor, blocked subcells or None,
    shape, origin) of the floor-shifted mesh on its grid frame."""
    shape, origin = _grid_frame(tris, cell, grid, name)
    occupied, height, has_floor, fine = rasterise(tris, normals, origin, cell, shape, fc,
                                                  min(body_height, ceiling), ceiling, subcells)
    height = np.where(occupied, height, 0.0)
    height[~occupied & ~has_floor] = ceiling  # VOID
    return occupied, height, has_floor, fine, shape, origin


def _info(name, axis, scale, cell, subcells, level, levels, floor, orientation, ceiling,
          detected, body_height, fc, scene, origin) -> dict:
    """`import_mesh`'s record of what it decided (JSON-ready)."""
    return {"source": name, "up_axis": axis, "scale": scale, "cell": cell,
            "subcells": subcells,
            "level": level,
            "levels": [{"z": round(lv.z, 6), "area": round(lv.area, 4)} for lv in levels],
            "floor_z": round(floor.z, 6), "flipped": orientation.inverted_share > 0.5,
            **orientation.summary(), "ceiling": round(float(ceiling), 6),
            "ceiling_detected": detected, "body_height": body_height,
            "floor_clearance": fc, "grid": list(scene.grid_shape),
            "origin": [round(float(v), 6) for v in origin]}


def import_mesh(source: Any, *, cell: float = 0.05, up_axis: str = "z", level: int = 0,
                subcells: int = 2, scale: float = 1.0, grid: tuple[int, int] | None = None,
                floor_clearance: float = DEFAULT_FLOOR_CLEARANCE, body_height: float = 1.5,
                ceiling: float | None = None, material: Any = None,
                **make_scene_kwargs: Any) -> tuple[Scene, dict]:
    """`(scene, info)`: `from_mesh`'s scene and what the import decided (JSON-ready):
    source, up_axis, cell, level, levels (every storey's floor z in the rotated mesh's
    frame and its area), floor_z (the chosen one), flipped (most of the closed surface
    area was inverted) and the orientation counts, ceiling (m above the floor) and
    whether it was detected, body_height, floor_clearance, grid, origin."""
    name = _describe(source)
    cell, axis, body_height, fc, ceiling, level, subcells, grid = _check_options(
        name, cell, up_axis, body_height, floor_clearance, ceiling, level, subcells, grid,
        make_scene_kwargs)
    scale = positive("scale", scale, f" (mesh {name})")
    mesh, name = load_mesh(source)
    tris, normals, areas = _triangles(mesh, name, axis, scale)
    tris, normals, orientation, levels, floor, ceiling, detected = _floor_frame(
        tris, normals, areas, body_height, level, name, up_axis, ceiling)
    occupied, height, has_floor, fine, shape, origin = _heightfield(
        tris, normals, cell, grid, name, fc, body_height, ceiling, subcells)
    height, m, origin = _materials(material, height, occupied, has_floor, body_height,
                                   ceiling, origin, cell, grid, name)
    try:
        scene = make_scene(height, m, cell=cell, origin=tuple(float(v) for v in origin),
                           ceiling=ceiling, floor_clearance=fc, **make_scene_kwargs)
        if fine is not None:
            scene = _fine_collisions(scene, fine, shape, subcells, make_scene_kwargs)
    except SceneError as e:
        floor_m2 = float(has_floor.sum()) * cell * cell
        raise SceneError(f"{e} (mesh {name}; floor taken at z = {floor.z:.3f} m in the "
                         f"mesh's frame, {floor_m2:.1f} m^2 of it under the grid: is there a "
                         f"floor, and is up_axis {axis!r} right?)") from None
    return scene, _info(name, axis, scale, cell, subcells, level, levels, floor, orientation,
                        ceiling, detected, body_height, fc, scene, origin)


def from_mesh(source: Any, *, cell: float = 0.05, up_axis: str = "z", level: int = 0,
              subcells: int = 2, grid: tuple[int, int] | None = None,
              floor_clearance: float = DEFAULT_FLOOR_CLEARANCE, body_height: float = 1.5,
              ceiling: float | None = None, material: Any = None,
              **make_scene_kwargs: Any) -> Scene:
    """A `Scene` heightfield from a mesh file (OBJ/GLB/GLTF/PLY/STL) or a trimesh object.

    cell: cell size (m). up_axis: the mesh's up direction, one of x, y, z, -x, -y, -z
    (case-insensitive, "+" allowed; "y" for typical GLB/OBJ from Y-up tools: trimesh
    does not convert glTF's Y-up). level: which storey's floor (0, the lowest; see
    `crjax.scene.levels`). subcells: each cell is judged from subcells x subcells
    subcells (1 or even; default 2; module docstring, step 4). grid: optional fixed
    (H, W); the mesh is
    centred in it with VOID around (SceneError if its footprint does not fit).
    floor_clearance, body_height: the agent's height band (m above the floor); a cell is
    an obstacle if geometry lies in (floor_clearance, body_height]. ceiling: m above the
    floor; None detects it (see the module docstring) and falls back to 2.6.
    material: None (VOID outside the floor, TABLE for obstacles up to body_height, SHELF
    for taller ones, WALL_PLAIN at ceiling height, FLOOR_WOOD floor), an int id for the
    open-floor cells (obstacles classified as for None) or an int array of the final grid
    shape. Other keywords go to `make_scene` (agent_radius, max_dist, require_start).
    World x, y of the scene equal the rotated mesh's x, y; z = 0 is the detected floor.
    `import_mesh` gives the same scene with what the import decided, and takes `scale`
    (the factor from the file's units to metres).
    """
    return import_mesh(source, cell=cell, up_axis=up_axis, level=level, subcells=subcells,
                       grid=grid,
                       floor_clearance=floor_clearance, body_height=body_height,
                       ceiling=ceiling, material=material, **make_scene_kwargs)[0]


def explain(info: dict) -> str:
    """`import_mesh`'s decisions as a few lines of text (`crjax scene import --explain`)."""
    lv = ", ".join(f"{v['z']:.3f} m ({v['area']:.1f} m^2)" for v in info["levels"])
    return "\n".join([
        f"mesh {info['source']}, up axis {info['up_axis']}",
        f"storeys (floor z in the mesh's frame, upward area): {lv}",
        f"floor: level {info['level']}, z = {info['floor_z']:.4f} m in the mesh's frame "
        "(z = 0 in the scene)",
        f"winding: {info['components']} components, {info['closed_components']} closed, "
        f"{info['inverted_components']} of them inverted ({100 * info['inverted_share']:.0f} "
        f"% of their area): {'flipped' if info['flipped'] else 'kept'}",
        f"ceiling: {info['ceiling']:.3f} m above the floor "
        f"({'detected' if info['ceiling_detected'] else 'given or default'})",
        f"agent band: {info['floor_clearance']:g}-{info['body_height']:g} m; grid "
        f"{info['grid'][0]} x {info['grid'][1]} cells of {info['cell']:g} m, origin "
        f"({info['origin'][0]:g}, {info['origin'][1]:g}) m"])
