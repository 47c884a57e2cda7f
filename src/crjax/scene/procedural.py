"""Seeded procedural indoor homes as 2.5D heightfields (host-side NumPy).

`generate_home(seed, grid, cell, ceiling)` builds one home on a fixed grid:

1. a random footprint (a rectangle or an L shape) filling a random fraction of the grid,
   with at least one cell of full-height VOID around it;
2. rooms by recursive partition (BSP) of the footprint with walls 10-15 cm thick,
   optionally a hallway (1.0-1.6 m wide) running along the home;
3. doorways 0.8-1.2 m wide (a few wider open-plan openings) along a random spanning tree
   of the room adjacency graph plus a few extra loops, so all rooms are connected;
4. per-room floor materials (distinct between rooms) and wall materials painted on the
   wall faces bounding each room;
5. furniture by room type (beds, couches, tables, counters, chairs, shelves, wardrobes,
   appliances, plants, clutter), placed as rectangles that are either flush against the
   walls or free-standing, never inside the clear zone in front of a doorway.

Connectivity by construction: every furniture group keeps a gap of either 0 (flush) or at
least `gap` cells (wider than the agent's diameter) to each room wall, at least `gap`
cells to every other group, and never touches two opposite walls. Groups attached to the
boundary then cannot enclose free space and free-standing groups are islands, so the
navigable set of each room stays connected and reaches its doorways. A final check on the
exact navigable mask (the same criterion as `make_scene`: a cell centre is navigable when
its Euclidean distance to every obstacle cell is >= the agent radius) drops any furniture
group next to a stray component, as a safety net.

Everything is integer cell rectangles and NumPy slicing: a 256x256 home takes a few ms.

This module puts the steps together; each lives in `crjax.scene.homes` (style and seeds,
floor plan, doors, furniture, placement, painting), whose public names the generator's
users need are re-exported here.
"""
from __future__ import annotations

import numpy as np

from . import materials as mat
from .core import DEFAULT_AGENT_RADIUS, DEFAULT_CEILING, DEFAULT_CELL, Scene, make_scene
from .homes.doors import doors as choose_doors
from .homes.floor_plan import floor_plan, room_kinds
from .homes.geometry import HomeContext, min_grid_cells
from .homes.layout import Doorway, Furniture, HomeLayout, Room
from .homes.navmask import navigable_cells
from .homes.paint import draw_furniture, paint
from .homes.placement import furnish
from .homes.style import DEFAULT_HOMES, PRESETS, SPLITS, HomeStyle, home_style, split_seeds

__all__ = ["SPLITS", "split_seeds", "generate_home", "procedural_scene", "procedural_scenes",
           "HomeStyle", "PRESETS", "DEFAULT_HOMES", "home_style",
           "HomeLayout", "Room", "Doorway", "Furniture", "navigable_cells", "min_grid_cells"]


def _check_home_args(grid, cell, ceiling) -> tuple[int, int]:
    """The grid (H, W) of `generate_home`'s arguments; ValueError naming a bad one."""
    if not (np.isfinite(cell) and cell > 0):
        raise ValueError(f"cell must be a positive number of metres, got {cell!r}")
    if not (np.isfinite(ceiling) and ceiling > 0):
        raise ValueError(f"ceiling must be a positive number of metres, got {ceiling!r}")
    gh, gw = (int(v) for v in grid)
    need = min_grid_cells(cell)
    if min(gh, gw) < need:
        raise ValueError(f"grid {gh}x{gw} is too small for a home at cell {cell} m: each side "
                         f"needs at least {need} cells ({need * cell:.2f} m)")
    return gh, gw


def _footprint(ctx: HomeContext, gh: int, gw: int, full: bool):
    """The footprint's interior box: a random size (all of the grid but its border when
    `full`) at a random place, inside its outer walls."""
    rng, t = ctx.rng, ctx.t
    size = []  # footprint (with outer walls) in cells, per axis
    for avail in (gh - 2, gw - 2):
        lo = max(ctx.min_room + 2 * t, int(ctx.style.fill * avail))
        size.append(avail if full else int(rng.integers(lo, avail + 1)))
    oy = 1 + int(rng.integers(0, gh - 2 - size[0] + 1))
    ox = 1 + int(rng.integers(0, gw - 2 - size[1] + 1))
    return (oy + t, ox + t, oy + size[0] - t, ox + size[1] - t)


def _plan_rooms(ctx: HomeContext, gh: int, gw: int, need: int):
    """(rooms, kinds, doors) of a connected floor plan: up to 20 attempts, from the 11th
    on filling the whole grid, from the 16th on a single room."""
    doors = None
    for attempt in range(20):
        full = min(gh, gw) < 2 * need or attempt >= 10  # small grids: use all of it
        box = _footprint(ctx, gh, gw, full)
        rooms, hall = floor_plan(ctx, box)
        if attempt >= 15:  # give up on variety: one room
            rooms, hall = [box], [False]
        kinds = room_kinds(ctx, rooms, hall)
        doors = choose_doors(ctx, rooms, hall, kinds)
        if doors is not None:
            break
    assert doors is not None
    return rooms, kinds, doors


def _materials(rng: np.random.Generator, n: int):
    """(floor per room, all distinct; wall per room; the rug material: FLOOR_RUG if no
    room has it, else another unused floor, None when every floor is used)."""
    floors = [int(f) for f in rng.permutation(mat.FLOORS)[:n]]
    walls = [int(rng.choice(mat.WALLS)) for _ in range(n)]
    unused = [f for f in mat.FLOORS if f not in floors]
    rug_mat = (mat.FLOOR_RUG if mat.FLOOR_RUG in unused else unused[0]) if unused else None
    return floors, walls, rug_mat


def _layout(ctx: HomeContext, grid, rooms, kinds, floors, walls, doors, groups, keep,
            dropped: int) -> HomeLayout:
    furniture = []
    for gi, ((ri, placed), k) in enumerate(zip(groups, keep, strict=True)):
        if k:
            for (y0, x0, y1, x1), h, m, kind in placed:
                furniture.append(Furniture(kind, y0, x0, y1, x1, float(h), int(m), ri, gi))
    return HomeLayout(
        grid=grid, cell=ctx.cell, ceiling=ctx.ceiling, wall_cells=ctx.t, gap_cells=ctx.gap,
        rooms=tuple(Room(i, kinds[i], *rooms[i], floors[i], walls[i])
                    for i in range(len(rooms))),
        doorways=tuple(doors), furniture=tuple(furniture), dropped=dropped)


def generate_home(seed: int, grid: tuple[int, int] = (256, 256), cell: float = DEFAULT_CELL,
                  ceiling: float = DEFAULT_CEILING, *, agent_radius: float = DEFAULT_AGENT_RADIUS,
                  homes: str | HomeStyle = DEFAULT_HOMES, return_layout: bool = False):
    """One seeded random home of preset `homes` (`PRESETS`) on a `grid` of `cell` m cells.

    Returns (height, material): float32 (H, W) occupied height in m (0 = open floor,
    walls and outside = `ceiling`) and int32 (H, W) material ids; with
    `return_layout=True` also a `HomeLayout` (rooms, doorways, furniture). A pure function
    of its arguments. Raises ValueError if the grid cannot hold a single room
    (side < `min_grid_cells(cell)`).
    """
    gh, gw = _check_home_args(grid, cell, ceiling)
    style = home_style(homes)
    rng = np.random.default_rng(seed)
    ctx = HomeContext(rng, float(cell), float(ceiling), float(agent_radius), style)
    rooms, kinds, doors = _plan_rooms(ctx, gh, gw, min_grid_cells(cell))
    floors, walls, rug_mat = _materials(rng, len(rooms))
    height, material = paint(ctx, (gh, gw), rooms, floors, walls, doors, kinds, rug_mat)
    groups = furnish(ctx, rooms, kinds, doors)
    keep, dropped = draw_furniture(height, material, groups, cell, agent_radius)
    if not return_layout:
        return height, material
    return height, material, _layout(ctx, (gh, gw), rooms, kinds, floors, walls, doors,
                                     groups, keep, dropped)


def procedural_scene(seed: int, grid: tuple[int, int] = (256, 256), cell: float = DEFAULT_CELL,
                     *, homes: str | HomeStyle = DEFAULT_HOMES, **make_scene_kwargs) -> Scene:
    """`make_scene` of `generate_home(seed, grid, cell, homes=homes)`; `ceiling` and
    `agent_radius` in the keyword arguments are used by both."""
    gen = {k: make_scene_kwargs[k] for k in ("ceiling", "agent_radius") if k in make_scene_kwargs}
    height, material = generate_home(seed, grid, cell, homes=homes, **gen)
    return make_scene(height, material, cell=cell, **make_scene_kwargs)


def procedural_scenes(split: str, n: int, grid: tuple[int, int] = (256, 256),
                      cell: float = DEFAULT_CELL, start: int = 0, *,
                      homes: str | HomeStyle = DEFAULT_HOMES, **make_scene_kwargs) -> list[Scene]:
    """Scenes of preset `homes` for seeds `split_seeds(split, n, start)`."""
    return [procedural_scene(s, grid, cell, homes=homes, **make_scene_kwargs)
            for s in split_seeds(split, n, start)]
