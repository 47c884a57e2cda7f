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
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from . import materials as mat
from .core import (DEFAULT_AGENT_RADIUS, DEFAULT_CEILING, DEFAULT_CELL,
                   DEFAULT_FLOOR_CLEARANCE, Scene, make_scene)

__all__ = ["SPLITS", "split_seeds", "generate_home", "procedural_scene", "procedural_scenes",
           "HomeStyle", "PRESETS", "DEFAULT_HOMES", "home_style",
           "HomeLayout", "Room", "Doorway", "Furniture", "navigable_cells", "min_grid_cells"]

# ----------------------------------------------------------------------------- seeds
SPLITS = ("train", "val", "test")
_SPLIT_BASE = {"train": 0, "val": 10_000_000, "test": 20_000_000}
_SPLIT_SIZE = 10_000_000


def split_seeds(split: str, n: int, start: int = 0) -> list[int]:
    """`n` seeds of `split`, from its `start`-th on; the splits' seed ranges are disjoint
    (train [0, 1e7), val [1e7, 2e7), test [2e7, 3e7))."""
    if split not in _SPLIT_BASE:
        raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
    n, start = int(n), int(start)
    if n < 0:
        raise ValueError(f"split {split!r}: number of seeds must be >= 0, got {n}")
    if start < 0 or start + n > _SPLIT_SIZE:
        raise ValueError(f"split {split!r}: seeds [{start}, {start + n}) leave the split's "
                         f"range of {_SPLIT_SIZE} seeds")
    base = _SPLIT_BASE[split]
    return list(range(base + start, base + start + n))


# ----------------------------------------------------------------------------- styles
@dataclass(frozen=True)
class HomeStyle:
    """The knobs of the generator that make one kind of home (a named preset of `PRESETS`).

    grid: the grid side (cells) datasets of these homes use by default. fill: smallest footprint side as a fraction of the grid's (the side is uniform in
    [fill, 1] of it). room_area: m^2 per room, lo..hi (the target room count is the
    footprint's area over a uniform draw from it), clipped to `rooms` (lo, hi).
    l_shape: probability of an L-shaped footprint. hall: probability of a hallway (homes
    of >= 4 rooms); hall_width, door_width: (lo, hi) m. loops: probability that each
    adjacency beyond the spanning tree also gets a doorway. open_plan: probability that a
    doorway between two rooms of `open_kinds` is a wide opening of at least `open_min`
    of the shared wall. free_standing: probability that a piece placed "anywhere" stands
    free of the walls. programs: the furniture programs per room type (`_PROGRAMS` key).
    """
    name: str
    grid: int = 256
    fill: float = 0.6
    room_area: tuple[float, float] = (9.0, 20.0)
    rooms: tuple[int, int] = (3, 8)
    l_shape: float = 0.4
    hall: float = 0.75
    hall_width: tuple[float, float] = (1.0, 1.6)
    door_width: tuple[float, float] = (0.8, 1.2)
    loops: float = 0.2
    open_plan: float = 0.35
    open_kinds: tuple[str, ...] = ("living", "kitchen", "hall")
    open_min: float = 0.5
    free_standing: float = 0.35
    programs: str = "compact"


PRESETS = {
    # larger, open homes whose evaluation-square statistics match the paper's Gibson
    # figures (`crjax stats`): big rooms, open-plan living areas, few hallways, furniture
    # along the walls
    "gibson": HomeStyle("gibson", grid=288, fill=0.85, room_area=(14.0, 28.0), rooms=(4, 8),
                        l_shape=0.3, hall=0.3, hall_width=(1.2, 1.8), door_width=(0.9, 1.3),
                        loops=0.4, open_plan=0.6,
                        open_kinds=("living", "kitchen", "hall", "study"), open_min=0.5,
                        free_standing=0.1, programs="open"),
    # the original built-in homes: small rooms, hallways, furniture anywhere
    "compact": HomeStyle("compact"),
}
DEFAULT_HOMES = "gibson"


def home_style(homes: str | HomeStyle) -> HomeStyle:
    """The `HomeStyle` of a preset name (or the style itself); ValueError naming the
    presets for an unknown name."""
    if isinstance(homes, HomeStyle):
        return homes
    if homes not in PRESETS:
        raise ValueError(f"unknown home preset {homes!r}; the presets are "
                         f"{', '.join(PRESETS)}")
    return PRESETS[homes]


# ----------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class Room:
    """Room interior (floor cells) [y0, y1) x [x0, x1) in grid cells (row, column)."""
    index: int
    kind: str  # living, kitchen, bedroom, bathroom, study, hall
    y0: int
    x0: int
    y1: int
    x1: int
    floor: int
    wall: int

    @property
    def rect(self) -> tuple[int, int, int, int]:
        return (self.y0, self.x0, self.y1, self.x1)


@dataclass(frozen=True)
class Doorway:
    """An opening carved through the wall between rooms `rooms[0]` and `rooms[1]`.

    [y0, y1) x [x0, x1) are the carved wall cells; `along` is the axis the wall runs
    along (1: x, the wall separates rooms above/below; 0: y), `width` the opening's extent
    along it in cells. `zones` are the clear rectangles kept free of furniture in front of
    the opening on each side (in each room).
    """
    rooms: tuple[int, int]
    y0: int
    x0: int
    y1: int
    x1: int
    along: int
    width: int
    zones: tuple[tuple[int, int, int, int], ...]


@dataclass(frozen=True)
class Furniture:
    kind: str
    y0: int
    x0: int
    y1: int
    x1: int
    height: float
    material: int
    room: int
    group: int  # pieces of one group (bed + nightstands, table + chairs) share an id


@dataclass(frozen=True)
class HomeLayout:
    grid: tuple[int, int]
    cell: float
    ceiling: float
    wall_cells: int  # wall thickness in cells
    gap_cells: int  # minimal gap between furniture groups / non-flush walls
    rooms: tuple[Room, ...]
    doorways: tuple[Doorway, ...]
    furniture: tuple[Furniture, ...]
    dropped: int  # furniture groups removed by the final connectivity check


def min_grid_cells(cell: float = DEFAULT_CELL) -> int:
    """Smallest grid side (cells) that `generate_home` accepts at this cell size."""
    t_max = max(1, int(round(0.15 / cell)))
    return 2 + 2 * t_max + _min_room(cell)


def _min_room(cell: float) -> int:
    return int(math.ceil(1.6 / cell))


# --------------------------------------------------------------------- navigability
def _disk_rects(radius: float, cell: float) -> list[tuple[int, int]]:
    """Obstacle offsets that block a cell centre, as a union of centred rectangles
    (half-height, half-width) in cells: an obstacle cell at offset (dy, dx) is closer than
    `radius` to the centre iff (max(|dy|-1/2, 0)^2 + max(|dx|-1/2, 0)^2) cell^2 < radius^2."""
    r2 = (radius / cell) ** 2
    rows = []
    while True:
        ey = max(len(rows) - 0.5, 0.0)
        if ey * ey >= r2:
            break
        rows.append(int(math.ceil(math.sqrt(r2 - ey * ey) + 0.5)) - 1)
    return [(k, rows[k]) for k in range(len(rows)) if k + 1 == len(rows) or rows[k + 1] != rows[k]]


def navigable_cells(height: np.ndarray, cell: float, radius: float = DEFAULT_AGENT_RADIUS,
                    floor_clearance: float = DEFAULT_FLOOR_CLEARANCE) -> np.ndarray:
    """(H, W) bool: cell centres whose distance to every obstacle cell (taller than
    `floor_clearance`) is >= `radius`: `make_scene`'s navigable mask, computed on the host
    with summed-area tables (cells off the grid count as obstacles)."""
    obst = np.asarray(height) > floor_clearance
    h, w = obst.shape
    rects = _disk_rects(radius, cell)
    if not rects:
        return np.ones_like(obst)
    k = max(max(a, b) for a, b in rects)
    p = np.ones((h + 2 * k, w + 2 * k), np.int32)
    p[k:k + h, k:k + w] = obst
    s = np.zeros((h + 2 * k + 1, w + 2 * k + 1), np.int32)
    np.cumsum(np.cumsum(p, axis=0), axis=1, out=s[1:, 1:])
    nav = ~obst
    for hy, hx in rects:
        y0, y1, x0, x1 = k - hy, k + hy + 1, k - hx, k + hx + 1
        cnt = (s[y1:y1 + h, x1:x1 + w] - s[y0:y0 + h, x1:x1 + w]
               - s[y1:y1 + h, x0:x0 + w] + s[y0:y0 + h, x0:x0 + w])
        nav &= cnt == 0
    return nav


# ------------------------------------------------------------------------- helpers
def _gap(a, b) -> int:
    """Chebyshev gap in cells between rectangles (negative when they overlap)."""
    return max(b[0] - a[2], a[0] - b[2], b[1] - a[3], a[1] - b[3])


def _intersects(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


class _Ctx:
    """Per-home constants in cells, and the home style."""

    def __init__(self, rng: np.random.Generator, cell: float, ceiling: float, radius: float,
                 style: HomeStyle):
        self.rng = rng
        self.style = style
        self.cell = cell
        self.ceiling = ceiling
        self.radius = radius
        self.t = max(1, int(round(rng.uniform(0.10, 0.15) / cell)))
        self.min_room = _min_room(cell)
        self.hall_min = int(math.ceil(style.hall_width[0] / cell))
        self.hall_max = max(self.hall_min, int(math.floor(style.hall_width[1] / cell)))
        self.door_min = int(math.ceil(style.door_width[0] / cell))
        self.door_max = max(self.door_min, int(math.floor(style.door_width[1] / cell)))
        self.jamb = max(1, int(round(0.05 / cell)))
        self.zone_depth = int(math.ceil(0.7 / cell))
        self.zone_margin = int(round(0.1 / cell))
        passage = 2 * len(_disk_rects(radius, cell)) - 1  # free width an agent needs
        self.gap = max(passage + 2, int(math.ceil(0.5 / cell)))

    def c(self, m: float) -> int:
        """metres -> cells (at least 1)."""
        return max(1, int(round(m / self.cell)))

    def u(self, lo: float, hi: float) -> int:
        return self.c(self.rng.uniform(lo, hi))

    def tall(self) -> float:
        return self.ceiling if self.rng.random() < 0.5 else float(
            min(self.ceiling, self.rng.uniform(2.0, 2.4)))


# --------------------------------------------------------------------- floor plan
def _split(rect, axis: int, pos: int, t: int):
    y0, x0, y1, x1 = rect
    if axis == 0:
        return (y0, x0, pos, x1), (pos + t, x0, y1, x1)
    return (y0, x0, y1, pos), (y0, pos + t, y1, x1)


def _dims(rect):
    return rect[2] - rect[0], rect[3] - rect[1]


def _split_pos(ctx: _Ctx, rect, axis: int, lo_size: int, hi_size: int) -> int | None:
    """Wall position leaving >= lo_size before and >= hi_size after it."""
    a0, a1 = rect[axis], rect[axis + 2]
    lo, hi = a0 + lo_size, a1 - hi_size - ctx.t
    if hi < lo:
        return None
    return lo + int(round((hi - lo) * ctx.rng.beta(2.5, 2.5)))


def _floor_plan(ctx: _Ctx, box) -> tuple[list[tuple], list[bool]]:
    """Rooms (interior rects) and hallway flags partitioning the footprint interior `box`."""
    rng, t, mr, st = ctx.rng, ctx.t, ctx.min_room, ctx.style
    leaves: list[tuple] = [box]
    hall: list[bool] = [False]
    ih, iw = _dims(box)
    area = ih * iw * ctx.cell ** 2
    target = int(np.clip(round(area / rng.uniform(*st.room_area)), *st.rooms))

    # L shape: split along the long axis, then shorten one side across the other axis
    if rng.random() < st.l_shape:
        axis = 1 if iw >= ih else 0
        other = 1 - axis
        pos = _split_pos(ctx, box, axis, mr, mr)
        if pos is not None:
            a, b = _split(box, axis, pos, t)
            if rng.random() < 0.5:
                a, b = b, a
            d = _dims(b)[other]
            keep_min = max(mr, int(math.ceil(0.45 * d)))
            cut_lo, cut_hi = int(math.ceil(0.25 * d)), d - keep_min
            if cut_hi >= cut_lo:
                cut = int(rng.integers(cut_lo, cut_hi + 1))
                b = list(b)
                if rng.random() < 0.5:
                    b[other] += cut
                else:
                    b[other + 2] -= cut
                leaves, hall = [a, tuple(b)], [False, False]

    # hallway along the long axis of the largest region, possibly with an end room
    if target >= 4 and rng.random() < st.hall:
        i = int(np.argmax([_dims(r)[0] * _dims(r)[1] for r in leaves]))
        reg = leaves[i]
        h, w = _dims(reg)
        along = 1 if w >= h else 0  # the hall runs along this axis
        across = 1 - along
        width = int(rng.integers(ctx.hall_min, ctx.hall_max + 1))
        end = None
        if rng.random() < 0.4 and _dims(reg)[along] >= 3 * mr + 2 * t:
            if rng.random() < 0.5:  # the end room at either end
                reg, end = _split(reg, along, _split_pos(ctx, reg, along, 2 * mr + t, mr), t)
            else:
                end, reg = _split(reg, along, _split_pos(ctx, reg, along, mr, 2 * mr + t), t)
        rh = _dims(reg)[across]
        if _dims(reg)[along] >= 2 * mr + t and rh >= width + mr + t:
            sides = []
            two = rh >= 2 * mr + width + 2 * t
            if two and rng.random() < 0.8:
                p = _split_pos(ctx, reg, across, mr, mr + width + t)
                a, rest = _split(reg, across, p, t)
                lo = [rest[0], rest[1], rest[2], rest[3]]
                hp = lo[across] + width
                hallr, b = _split(tuple(lo), across, hp, t)
                sides = [a, b]
            else:
                if rng.random() < 0.5:
                    hallr, a = _split(reg, across, reg[across] + width, t)
                else:
                    a, hallr = _split(reg, across, reg[across + 2] - width - t, t)
                sides = [a]
            new = [r for j, r in enumerate(leaves) if j != i]
            newh = [f for j, f in enumerate(hall) if j != i]
            leaves = new + sides + [hallr] + ([end] if end is not None else [])
            hall = newh + [False] * len(sides) + [True] + ([False] if end is not None else [])

    # BSP of the remaining regions until the target room count
    while len(leaves) < target:
        cand, weights = [], []
        for j, r in enumerate(leaves):
            if hall[j]:
                continue
            h, w = _dims(r)
            axes = [ax for ax, d in ((0, h), (1, w)) if d >= 2 * mr + t]
            if axes:
                cand.append((j, axes))
                weights.append(float(h * w) ** 2)
        if not cand:
            break
        wts = np.asarray(weights)
        j, axes = cand[int(rng.choice(len(cand), p=wts / wts.sum()))]
        r = leaves[j]
        h, w = _dims(r)
        if len(axes) == 2:
            ratio = max(h, w) / min(h, w)
            if ratio > 1.3:
                axis = 0 if h > w else 1
            else:
                axis = int(rng.integers(0, 2))
        else:
            axis = axes[0]
        pos = _split_pos(ctx, r, axis, mr, mr)
        a, b = _split(r, axis, pos, t)
        leaves[j] = a
        leaves.append(b)
        hall.append(False)
    return leaves, hall


def _adjacency(rooms, t: int, need: int):
    """Pairs (i, j, along, wall_lo, wall_hi, o0, o1): rooms i, j separated by one wall of
    thickness t over the overlap [o0, o1) along axis `along` (wall cells [wall_lo, wall_hi)
    across it), with overlap >= need."""
    out = []
    for i in range(len(rooms)):
        for j in range(i + 1, len(rooms)):
            a, b = rooms[i], rooms[j]
            for across in (0, 1):
                along = 1 - across
                if a[across + 2] + t == b[across]:
                    lo, hi, first = a[across + 2], b[across], i
                elif b[across + 2] + t == a[across]:
                    lo, hi, first = b[across + 2], a[across], j
                else:
                    continue
                o0, o1 = max(a[along], b[along]), min(a[along + 2], b[along + 2])
                if o1 - o0 >= need:
                    second = j if first == i else i
                    out.append((first, second, along, lo, hi, o0, o1))
    return out


def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def _doors(ctx: _Ctx, rooms, hall, kinds):
    """Choose doorways: random spanning tree (hallway edges preferred) plus extra loops.
    Returns a list of Doorway, or None if the rooms cannot all be connected."""
    rng = ctx.rng
    edges = _adjacency(rooms, ctx.t, ctx.door_min + 2 * ctx.jamb)
    keys = rng.random(len(edges)) - np.array([0.6 if (hall[e[0]] or hall[e[1]]) else 0.0
                                              for e in edges])
    parent = list(range(len(rooms)))
    chosen, rest = [], []
    for k in np.argsort(keys, kind="stable"):
        e = edges[int(k)]
        ra, rb = _find(parent, e[0]), _find(parent, e[1])
        if ra != rb:
            parent[ra] = rb
            chosen.append(e)
        else:
            rest.append(e)
    if len({_find(parent, i) for i in range(len(rooms))}) != 1:
        return None
    st = ctx.style
    chosen += [e for e in rest if rng.random() < st.loops]
    doors = []
    for (i, j, along, lo, hi, o0, o1) in chosen:
        span = o1 - o0 - 2 * ctx.jamb
        open_plan = {kinds[i], kinds[j]} <= set(st.open_kinds) and rng.random() < st.open_plan
        if open_plan:
            w = int(rng.integers(min(span, max(ctx.door_min, int(span * st.open_min))), span + 1))
        else:
            w = int(rng.integers(ctx.door_min, min(ctx.door_max, span) + 1))
        d0 = int(rng.integers(o0 + ctx.jamb, o1 - ctx.jamb - w + 1))
        if along == 1:
            rect = (lo, d0, hi, d0 + w)
        else:
            rect = (d0, lo, d0 + w, hi)
        zones = []
        for r, before in ((rooms[i], True), (rooms[j], False)):
            zl, zh = max(r[along], d0 - ctx.zone_margin), min(r[along + 2], d0 + w + ctx.zone_margin)
            across = 1 - along
            if before:  # room i lies before the wall: zone at its high side
                al, ah = max(r[across], r[across + 2] - ctx.zone_depth), r[across + 2]
            else:
                al, ah = r[across], min(r[across + 2], r[across] + ctx.zone_depth)
            zones.append((al, zl, ah, zh) if across == 0 else (zl, al, zh, ah))
        doors.append(Doorway(rooms=(i, j), y0=rect[0], x0=rect[1], y1=rect[2], x1=rect[3],
                             along=along, width=w, zones=tuple(zones)))
    return doors


def _room_kinds(ctx: _Ctx, rooms, hall) -> list[str]:
    rng = ctx.rng
    kinds = ["hall" if h else "" for h in hall]
    others = sorted([i for i in range(len(rooms)) if not hall[i]],
                    key=lambda i: -_dims(rooms[i])[0] * _dims(rooms[i])[1])
    if not others:
        return kinds
    kinds[others[0]] = "living"
    rest = others[1:]
    if rest:
        small = rest[-1]
        if len(rest) >= 2 or rng.random() < 0.3:
            kinds[small] = "bathroom"
            rest = rest[:-1]
    if rest:
        k = int(rng.integers(0, min(2, len(rest))))  # kitchen: one of the larger rooms
        kinds[rest[k]] = "kitchen"
        rest = rest[:k] + rest[k + 1:]
    for i in rest:
        narrow = min(_dims(rooms[i])) * ctx.cell < 2.2  # too narrow for a double bed
        kinds[i] = "bedroom" if rng.random() < (0.3 if narrow else 0.75) else "study"
    return kinds


# ----------------------------------------------------------------------- furniture
# A group is a list of parts (u0, v0, u1, v1, height, material, kind) in cells, in a local
# frame where u runs along the wall the group stands against and v away from it.
class _Group(list):
    """Parts of one furniture group. `corner_ok` is False for groups with internal free
    slots (couch + coffee table): in a corner, a slot and the gap to the side wall could
    meet in a small navigable pocket, so such groups keep >= gap to the side walls."""
    corner_ok = True


def _box(ctx, kind, mtl, l, d, h, u0=0, v0=0):
    return (u0, v0, u0 + l, v0 + d, float(min(h, ctx.ceiling)), mtl, kind)


def _g_bed(ctx, single: bool = False):
    """Bed with its head against the wall and 0-2 nightstands beside the head."""
    r = ctx.rng
    w = ctx.u(0.9, 1.0) if single else ctx.u(0.9, 1.8)
    l = ctx.u(1.9, 2.1)
    ns = ctx.u(0.4, 0.5)
    n = 0 if single else int(r.choice([0, 1, 2], p=[0.25, 0.35, 0.4]))
    off = ns if n == 2 or (n == 1 and r.random() < 0.5) else 0
    parts = [_box(ctx, "bed", mat.BED, w, l, r.uniform(0.4, 0.6), off)]
    if off:
        parts.append(_box(ctx, "nightstand", mat.TABLE, ns, ns, r.uniform(0.45, 0.6), 0))
    if n == 2 or (n == 1 and not off):
        parts.append(_box(ctx, "nightstand", mat.TABLE, ns, ns, r.uniform(0.45, 0.6), off + w))
    return parts


def _g_bed_side(ctx):
    """A single bed with its long side against the wall."""
    return [_box(ctx, "bed", mat.BED, ctx.u(1.9, 2.1), ctx.u(0.9, 1.0), ctx.rng.uniform(0.4, 0.6))]


def _g_wardrobe(ctx):
    return [_box(ctx, "wardrobe", mat.WARDROBE, ctx.u(1.0, 2.4), ctx.u(0.55, 0.65), ctx.tall())]


def _g_shelf(ctx):
    return [_box(ctx, "shelf", mat.SHELF, ctx.u(0.6, 2.0), ctx.u(0.3, 0.4), ctx.tall())]


def _g_sideboard(ctx):
    r = ctx.rng
    return [_box(ctx, "sideboard", mat.SHELF if r.random() < 0.5 else mat.TABLE,
                 ctx.u(0.8, 2.0), ctx.u(0.35, 0.5), r.uniform(0.5, 1.2))]


def _g_couch(ctx):
    r = ctx.rng
    l, d = ctx.u(1.6, 2.6), ctx.u(0.8, 1.0)
    parts = [_box(ctx, "couch", mat.COUCH, l, d, r.uniform(0.7, 1.0))]
    if r.random() < 0.75:
        tl, td = min(l, ctx.u(0.8, 1.2)), ctx.u(0.5, 0.7)
        parts.append(_box(ctx, "coffee_table", mat.TABLE, tl, td, r.uniform(0.4, 0.5),
                          (l - tl) // 2, d + ctx.u(0.35, 0.45)))
        parts = _Group(parts)
        parts.corner_ok = False
    return parts


def _g_armchair(ctx):
    s = ctx.u(0.8, 0.95)
    return [_box(ctx, "armchair", mat.COUCH, s, s, ctx.rng.uniform(0.8, 1.0))]


def _g_desk(ctx):
    r = ctx.rng
    l, d = ctx.u(1.0, 1.6), ctx.u(0.6, 0.75)
    cs = ctx.u(0.45, 0.5)
    parts = [_box(ctx, "desk", mat.TABLE, l, d, r.uniform(0.72, 0.78))]
    if r.random() < 0.85:
        parts.append(_box(ctx, "chair", mat.CHAIR, cs, cs, r.uniform(0.8, 1.0),
                          int(r.integers(0, l - cs + 1)), d + ctx.u(0.05, 0.15)))
    return parts


def _g_dining(ctx, against_wall: bool = False):
    """Dining table with chairs around it (none on the wall side when against a wall)."""
    r = ctx.rng
    l, d = ctx.u(0.9, 1.8), ctx.u(0.75, 1.0)
    cs, g = ctx.u(0.42, 0.48), ctx.u(0.05, 0.1)
    top = cs + g
    v_table = 0 if against_wall else top
    parts = [_box(ctx, "dining_table", mat.TABLE, l, d, r.uniform(0.72, 0.78), top, v_table)]
    n_side = max(1, min(3, l // (cs + ctx.c(0.15))))
    for side_v in ((v_table + d + g,) if against_wall else (0, v_table + d + g)):
        k = int(r.integers(1, n_side + 1))
        us = [top + (l - cs) / 2] if k == 1 else np.linspace(top, top + l - cs, k)
        for u in us:
            parts.append(_box(ctx, "chair", mat.CHAIR, cs, cs, r.uniform(0.8, 1.0),
                              int(round(u)), side_v))
    ends = r.random() < 0.5
    for side_u in (0, top + l + g):
        if ends and r.random() < 0.6:
            parts.append(_box(ctx, "chair", mat.CHAIR, cs, cs, r.uniform(0.8, 1.0),
                              side_u, v_table + (d - cs) // 2))
    if min(p[0] for p in parts) > 0:  # no end chair at u = 0: shift the group to u = 0
        parts = [(u0 - top, v0, u1 - top, v1, h, m, k) for (u0, v0, u1, v1, h, m, k) in parts]
    return parts


def _g_counter(ctx, corner: bool, short: bool = False):
    """Kitchen counter run with a stove, a fridge at one end or (in a corner) a second run
    down the adjacent wall."""
    r = ctx.rng
    l = ctx.u(0.9, 1.5) if short else ctx.u(1.4, 3.2)
    d, h = ctx.u(0.58, 0.65), r.uniform(0.86, 0.94)
    parts = []
    fs = ctx.u(0.65, 0.8)
    u = 0
    if r.random() < (0.4 if corner else 0.8):  # fridge at the corner end
        parts.append(_box(ctx, "fridge", mat.APPLIANCE, fs, max(d, fs), r.uniform(1.7, 2.0), 0))
        u = fs
    sl = min(l, ctx.u(0.55, 0.65))
    s0 = u + int(r.integers(0, l - sl + 1))
    if s0 - u < ctx.c(0.3):  # no slivers of counter beside the stove
        s0 = u
    if u + l - (s0 + sl) < ctx.c(0.3):
        s0 = u + l - sl
    if s0 > u:
        parts.append(_box(ctx, "counter", mat.COUNTER, s0 - u, d, h, u))
    parts.append(_box(ctx, "stove", mat.APPLIANCE, sl, d, h, s0))
    if u + l > s0 + sl:
        parts.append(_box(ctx, "counter", mat.COUNTER, u + l - s0 - sl, d, h, s0 + sl))
    if corner and not u:  # second run down the adjacent wall from the corner
        parts.append(_box(ctx, "counter", mat.COUNTER, d, ctx.u(1.0, 2.0), h, 0, d))
    return parts


def _g_bathtub(ctx):
    return [_box(ctx, "bathtub", mat.APPLIANCE, ctx.u(1.5, 1.8), ctx.u(0.7, 0.8),
                 ctx.rng.uniform(0.55, 0.6))]


def _g_vanity(ctx):
    return [_box(ctx, "vanity", mat.COUNTER, ctx.u(0.6, 1.2), ctx.u(0.45, 0.55),
                 ctx.rng.uniform(0.82, 0.9))]


def _g_toilet(ctx):
    return [_box(ctx, "toilet", mat.APPLIANCE, ctx.u(0.38, 0.45), ctx.u(0.65, 0.72),
                 ctx.rng.uniform(0.4, 0.8))]


def _g_washer(ctx):
    s = ctx.u(0.58, 0.62)
    return [_box(ctx, "washer", mat.APPLIANCE, s, s, ctx.rng.uniform(0.82, 0.9))]


def _g_console(ctx):
    return [_box(ctx, "console", mat.TABLE, ctx.u(0.8, 1.2), ctx.u(0.3, 0.4),
                 ctx.rng.uniform(0.75, 0.9))]


def _g_plant(ctx):
    s = ctx.u(0.3, 0.6)
    return [_box(ctx, "plant", mat.PLANT, s, s, ctx.rng.uniform(0.4, 1.8))]


def _g_clutter(ctx):
    """A pile of 1-3 small boxes (0.1-0.3 m, 0.1-1.2 m tall) touching each other."""
    r = ctx.rng
    parts, u = [], 0
    for _ in range(int(r.integers(1, 4))):
        a, b = ctx.u(0.1, 0.3), ctx.u(0.1, 0.3)
        parts.append(_box(ctx, "clutter", mat.CLUTTER, a, b, r.uniform(0.1, 1.2), u))
        u += a
    return parts


# Room programs: (alternatives, how many). Alternatives are (group builder, placement mode)
# tried in order until one fits; how many is a probability of one or a (lo, hi) count.
# Modes: wall (flush against a wall), corner, free (>= gap from all walls), any.
def _one(builder, mode):
    return ((builder, mode),)


_COUNTER = ((lambda c: _g_counter(c, True), "corner"), (lambda c: _g_counter(c, False), "wall"),
            (lambda c: _g_counter(c, False, True), "wall"))
_DINING = ((_g_dining, "free"), (lambda c: _g_dining(c, True), "wall"))
_BED = ((_g_bed, "wall"), (_g_bed_side, "wall"), (lambda c: _g_bed(c, True), "wall"))
_COMPACT = {
    "living": [(_one(_g_couch, "wall"), 1.0), (_one(_g_armchair, "any"), 0.6),
               (_one(_g_sideboard, "wall"), 0.7), (_one(_g_shelf, "wall"), (0, 2)),
               (_one(_g_plant, "corner"), (0, 2)), (_one(_g_plant, "free"), 0.3),
               (_DINING, 0.3), (_one(_g_clutter, "any"), (1, 4))],
    "kitchen": [(_COUNTER, 1.0), (_DINING, 0.8), (_one(_g_shelf, "wall"), 0.3),
                (_one(_g_plant, "corner"), 0.3), (_one(_g_clutter, "any"), (0, 3))],
    "bedroom": [(_BED, 1.0), (_one(_g_wardrobe, "wall"), 0.85), (_one(_g_desk, "wall"), 0.4),
                (_one(_g_shelf, "wall"), 0.3), (_one(_g_plant, "corner"), 0.3),
                (_one(_g_clutter, "any"), (1, 4))],
    "bathroom": [(_one(_g_bathtub, "corner"), 0.7), (_one(_g_vanity, "wall"), 1.0),
                 (_one(_g_toilet, "wall"), 0.8), (_one(_g_washer, "wall"), 0.4),
                 (_one(_g_shelf, "wall"), 0.4), (_one(_g_clutter, "any"), (0, 2))],
    "study": [(_one(_g_desk, "wall"), 1.0), (_one(_g_shelf, "wall"), (1, 3)),
              (_one(_g_armchair, "any"), 0.5), (_one(_g_plant, "corner"), 0.5),
              (_one(_g_clutter, "any"), (1, 4))],
    "hall": [(_one(_g_wardrobe, "wall"), 0.3), (_one(_g_shelf, "wall"), 0.4),
             (_one(_g_console, "wall"), 0.5), (_one(_g_plant, "corner"), 0.4),
             (_one(_g_clutter, "wall"), (0, 2))],
}
# open homes: most pieces against the walls, little clutter, dining tables the only
# free-standing groups
_OPEN = {
    "living": [(_one(_g_couch, "wall"), 1.0), (_one(_g_armchair, "wall"), 0.5),
               (_one(_g_sideboard, "wall"), 0.6), (_one(_g_shelf, "wall"), (0, 2)),
               (_one(_g_plant, "corner"), (0, 2)), (_DINING, 0.4),
               (_one(_g_clutter, "wall"), (0, 1))],
    "kitchen": [(_COUNTER, 1.0), (_DINING, 0.5), (_one(_g_shelf, "wall"), 0.2),
                (_one(_g_plant, "corner"), 0.2), (_one(_g_clutter, "wall"), (0, 1))],
    "bedroom": [(_BED, 1.0), (_one(_g_wardrobe, "wall"), 0.8), (_one(_g_desk, "wall"), 0.3),
                (_one(_g_shelf, "wall"), 0.2), (_one(_g_plant, "corner"), 0.2),
                (_one(_g_clutter, "wall"), (0, 2))],
    "bathroom": _COMPACT["bathroom"],
    "study": [(_one(_g_desk, "wall"), 1.0), (_one(_g_shelf, "wall"), (1, 2)),
              (_one(_g_armchair, "wall"), 0.4), (_one(_g_plant, "corner"), 0.3),
              (_one(_g_clutter, "wall"), (0, 1))],
    "hall": [(_one(_g_shelf, "wall"), 0.2), (_one(_g_console, "wall"), 0.3),
             (_one(_g_plant, "corner"), 0.3)],
}
_PROGRAMS = {"compact": _COMPACT, "open": _OPEN}


class _RoomPlacer:
    """Places furniture groups in one room under the connectivity rules (module doc)."""

    def __init__(self, ctx: _Ctx, rect, zones):
        self.ctx, self.r, self.zones = ctx, rect, zones
        self.boxes: list[tuple] = []

    def _ok(self, box) -> bool:
        g = self.ctx.gap
        ry0, rx0, ry1, rx1 = self.r
        y0, x0, y1, x1 = box
        gaps = (y0 - ry0, x0 - rx0, ry1 - y1, rx1 - x1)
        if min(gaps) < 0 or any(0 < v < g for v in gaps):
            return False
        if (gaps[0] == 0 and gaps[2] == 0) or (gaps[1] == 0 and gaps[3] == 0):
            return False
        if any(_intersects(box, z) for z in self.zones):
            return False
        return all(_gap(box, b) >= g for b in self.boxes)

    @staticmethod
    def _transform(parts, side: int, base_y: int, base_x: int, mirror: bool, lu: int):
        """Local parts -> absolute boxes. side 0: wall at low y (v grows with y), 1: high y,
        2: low x, 3: high x; (base_y, base_x) is where local (u=0, v=0) lands."""
        out = []
        for (u0, v0, u1, v1, h, m, k) in parts:
            if mirror:
                u0, u1 = lu - u1, lu - u0
            if side == 0:
                b = (base_y + v0, base_x + u0, base_y + v1, base_x + u1)
            elif side == 1:
                b = (base_y - v1, base_x + u0, base_y - v0, base_x + u1)
            elif side == 2:
                b = (base_y + u0, base_x + v0, base_y + u1, base_x + v1)
            else:
                b = (base_y + u0, base_x - v1, base_y + u1, base_x - v0)
            out.append((b, h, m, k))
        return out

    def place(self, parts, mode: str, tries: int = 10):
        """Try to place a group; returns [(box, height, material, kind)] or None."""
        ctx, rng = self.ctx, self.ctx.rng
        ry0, rx0, ry1, rx1 = self.r
        lu = max(p[2] for p in parts)
        lv = max(p[3] for p in parts)
        g = ctx.gap
        corner_ok = getattr(parts, "corner_ok", True)
        if not corner_ok and mode == "corner":
            mode = "wall"
        for _ in range(tries):
            m = mode if mode != "any" else (
                "free" if rng.random() < ctx.style.free_standing else "wall")
            side = int(rng.integers(0, 4))
            mirror = bool(rng.random() < 0.5)
            wall_len = (rx1 - rx0) if side < 2 else (ry1 - ry0)
            depth = (ry1 - ry0) if side < 2 else (rx1 - rx0)
            if lu > wall_len or lv > depth:
                continue
            if m == "free":
                lo_v, hi_v = g, depth - lv - g
                lo_u, hi_u = g, wall_len - lu - g
                if hi_v < lo_v or hi_u < lo_u:
                    continue
                voff = int(rng.integers(lo_v, hi_v + 1))
                uoff = int(rng.integers(lo_u, hi_u + 1))
            else:
                voff = 0
                if m == "corner":
                    at_end = bool(rng.random() < 0.5)
                    uoff = wall_len - lu if at_end else 0
                    mirror = at_end  # corner-anchored parts (u = 0) go into the corner
                else:
                    r = rng.random() if corner_ok else 1.0
                    if r < 0.3:
                        uoff = 0
                    elif r < 0.6:
                        uoff = wall_len - lu
                    else:
                        lo_u, hi_u = g, wall_len - lu - g
                        if hi_u < lo_u:
                            continue
                        uoff = int(rng.integers(lo_u, hi_u + 1))
            if side == 0:
                by, bx = ry0 + voff, rx0 + uoff
            elif side == 1:
                by, bx = ry1 - voff, rx0 + uoff
            elif side == 2:
                by, bx = ry0 + uoff, rx0 + voff
            else:
                by, bx = ry0 + uoff, rx1 - voff
            placed = self._transform(parts, side, by, bx, mirror, lu)
            ys0 = min(p[0][0] for p in placed)
            xs0 = min(p[0][1] for p in placed)
            ys1 = max(p[0][2] for p in placed)
            xs1 = max(p[0][3] for p in placed)
            bbox = (ys0, xs0, ys1, xs1)
            if self._ok(bbox):
                self.boxes.append(bbox)
                return placed
        return None


def _furnish(ctx: _Ctx, rooms, kinds, doors):
    rng = ctx.rng
    zones = [[] for _ in rooms]
    for d in doors:
        for ri, z in zip(d.rooms, d.zones):
            zones[ri].append(z)
    groups = []  # (room, [(box, h, m, kind)])
    for ri, (rect, kind) in enumerate(zip(rooms, kinds)):
        placer = _RoomPlacer(ctx, rect, zones[ri])
        for alternatives, how in _PROGRAMS[ctx.style.programs][kind]:
            if isinstance(how, tuple):
                n = int(rng.integers(how[0], how[1] + 1))
            else:
                n = int(rng.random() < how)
            for _ in range(n):
                placed = None
                for builder, mode in alternatives:
                    for _ in range(2):  # a few sizes of the piece, each at a few positions
                        placed = placer.place(builder(ctx), mode, tries=6)
                        if placed is not None:
                            break
                    if placed is not None:
                        groups.append((ri, placed))
                        break
    return groups


# --------------------------------------------------------------------------- build
def _paint(ctx: _Ctx, grid, rooms, floors, walls, doors, kinds, rug_mat):
    h, w = grid
    height = np.full((h, w), ctx.ceiling, np.float32)
    material = np.full((h, w), mat.VOID, np.int32)
    t = ctx.t
    for (y0, x0, y1, x1), wm in zip(rooms, walls):
        material[y0 - t:y1 + t, x0 - t:x1 + t] = wm
    for (y0, x0, y1, x1), wm in zip(rooms, walls):  # the wall face each room sees
        material[y0 - 1:y1 + 1, x0 - 1:x1 + 1] = wm
    for (y0, x0, y1, x1), fm in zip(rooms, floors):
        height[y0:y1, x0:x1] = 0.0
        material[y0:y1, x0:x1] = fm
    for d in doors:
        height[d.y0:d.y1, d.x0:d.x1] = 0.0
        fa, fb = floors[d.rooms[0]], floors[d.rooms[1]]
        if d.along == 1:
            mid = d.y0 + (d.y1 - d.y0) // 2
            material[d.y0:mid, d.x0:d.x1] = fa
            material[mid:d.y1, d.x0:d.x1] = fb
        else:
            mid = d.x0 + (d.x1 - d.x0) // 2
            material[d.y0:d.y1, d.x0:mid] = fa
            material[d.y0:d.y1, mid:d.x1] = fb
    if rug_mat is not None:
        for (y0, x0, y1, x1), kind in zip(rooms, kinds):
            if kind in ("living", "bedroom") and ctx.rng.random() < 0.6:
                rh, rw = y1 - y0, x1 - x0
                a = int(rh * ctx.rng.uniform(0.35, 0.6))
                b = int(rw * ctx.rng.uniform(0.35, 0.6))
                oy = y0 + int(ctx.rng.integers(rh // 5, max(rh // 5, rh - a - rh // 5) + 1))
                ox = x0 + int(ctx.rng.integers(rw // 5, max(rw // 5, rw - b - rw // 5) + 1))
                material[oy:oy + a, ox:ox + b] = rug_mat
    return height, material


def _draw(height, material, groups, keep):
    for (ri, placed), k in zip(groups, keep):
        if k:
            for (y0, x0, y1, x1), h, m, _ in placed:
                height[y0:y1, x0:x1] = h
                material[y0:y1, x0:x1] = m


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
    if not (np.isfinite(cell) and cell > 0):
        raise ValueError(f"cell must be a positive number of metres, got {cell!r}")
    if not (np.isfinite(ceiling) and ceiling > 0):
        raise ValueError(f"ceiling must be a positive number of metres, got {ceiling!r}")
    gh, gw = (int(v) for v in grid)
    need = min_grid_cells(cell)
    if min(gh, gw) < need:
        raise ValueError(f"grid {gh}x{gw} is too small for a home at cell {cell} m: each side "
                         f"needs at least {need} cells ({need * cell:.2f} m)")
    style = home_style(homes)
    rng = np.random.default_rng(seed)
    ctx = _Ctx(rng, float(cell), float(ceiling), float(agent_radius), style)
    t, mr = ctx.t, ctx.min_room

    doors = None
    for attempt in range(20):
        full = min(gh, gw) < 2 * need or attempt >= 10  # small grids: use all of it
        size = []  # footprint (with outer walls) in cells, per axis
        for avail in (gh - 2, gw - 2):
            lo = max(mr + 2 * t, int(ctx.style.fill * avail))
            size.append(avail if full else int(rng.integers(lo, avail + 1)))
        oy = 1 + int(rng.integers(0, gh - 2 - size[0] + 1))
        ox = 1 + int(rng.integers(0, gw - 2 - size[1] + 1))
        box = (oy + t, ox + t, oy + size[0] - t, ox + size[1] - t)
        rooms, hall = _floor_plan(ctx, box)
        if attempt >= 15:  # give up on variety: one room
            rooms, hall = [box], [False]
        kinds = _room_kinds(ctx, rooms, hall)
        doors = _doors(ctx, rooms, hall, kinds)
        if doors is not None:
            break
    assert doors is not None

    n = len(rooms)
    floors = [int(f) for f in rng.permutation(mat.FLOORS)[:n]]
    walls = [int(rng.choice(mat.WALLS)) for _ in range(n)]
    unused = [f for f in mat.FLOORS if f not in floors]
    rug_mat = (mat.FLOOR_RUG if mat.FLOOR_RUG in unused else unused[0]) if unused else None
    height, material = _paint(ctx, (gh, gw), rooms, floors, walls, doors, kinds, rug_mat)

    groups = _furnish(ctx, rooms, kinds, doors)
    keep = [True] * len(groups)
    base_h, base_m = height.copy(), material.copy()
    _draw(height, material, groups, keep)

    # safety net: drop furniture groups next to navigable cells outside the main component
    dropped = 0
    reach = int(math.ceil(agent_radius / cell)) + 1
    for _ in range(6):
        nav = navigable_cells(height, cell, agent_radius)
        lab, nl = ndimage.label(nav)
        if nl <= 1:
            break
        sizes = np.bincount(lab.ravel())
        sizes[0] = 0
        stray = (lab != int(np.argmax(sizes))) & nav
        culprits = []
        for gi, (ri, placed) in enumerate(groups):
            if not keep[gi]:
                continue
            for (y0, x0, y1, x1), *_ in placed:
                if stray[max(0, y0 - reach):y1 + reach, max(0, x0 - reach):x1 + reach].any():
                    culprits.append(gi)
                    break
        if not culprits:
            break
        for gi in culprits:
            keep[gi] = False
            dropped += 1
        height[:], material[:] = base_h, base_m
        _draw(height, material, groups, keep)

    if not return_layout:
        return height, material
    furniture = []
    for gi, ((ri, placed), k) in enumerate(zip(groups, keep)):
        if k:
            for (y0, x0, y1, x1), h, m, kind in placed:
                furniture.append(Furniture(kind, y0, x0, y1, x1, float(h), int(m), ri, gi))
    layout = HomeLayout(
        grid=(gh, gw), cell=float(cell), ceiling=float(ceiling), wall_cells=t, gap_cells=ctx.gap,
        rooms=tuple(Room(i, kinds[i], *rooms[i], floors[i], walls[i]) for i in range(n)),
        doorways=tuple(doors), furniture=tuple(furniture), dropped=dropped)
    return height, material, layout


# -------------------------------------------------------------------------- scenes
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
