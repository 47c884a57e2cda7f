"""The floor plan of a home: its footprint interior partitioned into rooms (an optional L
shape, an optional hallway with an end room, then a binary space partition up to a target
room count), and the rooms' kinds (living, kitchen, bathroom, bedroom, study, hall)."""
from __future__ import annotations

import math

import numpy as np

from .geometry import HomeContext, dims, split_rect


def split_pos(ctx: HomeContext, rect, axis: int, lo_size: int, hi_size: int) -> int | None:
    """Wall position leaving >= lo_size before and >= hi_size after it."""
    a0, a1 = rect[axis], rect[axis + 2]
    lo, hi = a0 + lo_size, a1 - hi_size - ctx.t
    if hi < lo:
        return None
    return lo + int(round((hi - lo) * ctx.rng.beta(2.5, 2.5)))


def floor_plan(ctx: HomeContext, box) -> tuple[list[tuple], list[bool]]:
    """Rooms (interior rects) and hallway flags partitioning the footprint interior `box`."""
    rng, st = ctx.rng, ctx.style
    leaves: list[tuple] = [box]
    hall: list[bool] = [False]
    ih, iw = dims(box)
    area = ih * iw * ctx.cell ** 2
    target = int(np.clip(round(area / rng.uniform(*st.room_area)), *st.rooms))
    if rng.random() < st.l_shape:
        leaves, hall = _l_shape(ctx, box)
    if target >= 4 and rng.random() < st.hall:
        leaves, hall = _with_hallway(ctx, leaves, hall)
    _partition(ctx, leaves, hall, target)
    return leaves, hall


def _l_shape(ctx: HomeContext, box) -> tuple[list[tuple], list[bool]]:
    """Split along the long axis, then shorten one side across the other axis (the box
    itself when that leaves no room)."""
    rng, t, mr = ctx.rng, ctx.t, ctx.min_room
    ih, iw = dims(box)
    axis = 1 if iw >= ih else 0
    other = 1 - axis
    pos = split_pos(ctx, box, axis, mr, mr)
    if pos is None:
        return [box], [False]
    a, b = split_rect(box, axis, pos, t)
    if rng.random() < 0.5:
        a, b = b, a
    d = dims(b)[other]
    keep_min = max(mr, int(math.ceil(0.45 * d)))
    cut_lo, cut_hi = int(math.ceil(0.25 * d)), d - keep_min
    if cut_hi < cut_lo:
        return [box], [False]
    cut = int(rng.integers(cut_lo, cut_hi + 1))
    b = list(b)
    if rng.random() < 0.5:
        b[other] += cut
    else:
        b[other + 2] -= cut
    return [a, tuple(b)], [False, False]


def _with_hallway(ctx: HomeContext, leaves, hall) -> tuple[list[tuple], list[bool]]:
    """A hallway along the long axis of the largest region, possibly with an end room
    (the regions unchanged when the region is too small for it)."""
    rng, t, mr = ctx.rng, ctx.t, ctx.min_room
    i = int(np.argmax([dims(r)[0] * dims(r)[1] for r in leaves]))
    reg = leaves[i]
    h, w = dims(reg)
    along = 1 if w >= h else 0  # the hall runs along this axis
    across = 1 - along
    width = int(rng.integers(ctx.hall_min, ctx.hall_max + 1))
    end = None
    if rng.random() < 0.4 and dims(reg)[along] >= 3 * mr + 2 * t:
        if rng.random() < 0.5:  # the end room at either end
            reg, end = split_rect(reg, along, split_pos(ctx, reg, along, 2 * mr + t, mr), t)
        else:
            end, reg = split_rect(reg, along, split_pos(ctx, reg, along, mr, 2 * mr + t), t)
    if not (dims(reg)[along] >= 2 * mr + t and dims(reg)[across] >= width + mr + t):
        return leaves, hall
    sides, hallr = _hall_sides(ctx, reg, across, width)
    new = [r for j, r in enumerate(leaves) if j != i]
    newh = [f for j, f in enumerate(hall) if j != i]
    ends = [end] if end is not None else []
    return (new + sides + [hallr] + ends,
            newh + [False] * len(sides) + [True] + [False] * len(ends))


def _hall_sides(ctx: HomeContext, reg, across: int, width: int):
    """(rooms beside the hall, the hall) of a region: rooms on both sides of it, or on one."""
    rng, t, mr = ctx.rng, ctx.t, ctx.min_room
    two = dims(reg)[across] >= 2 * mr + width + 2 * t
    if two and rng.random() < 0.8:
        p = split_pos(ctx, reg, across, mr, mr + width + t)
        a, rest = split_rect(reg, across, p, t)
        hallr, b = split_rect(rest, across, rest[across] + width, t)
        return [a, b], hallr
    if rng.random() < 0.5:
        hallr, a = split_rect(reg, across, reg[across] + width, t)
    else:
        a, hallr = split_rect(reg, across, reg[across + 2] - width - t, t)
    return [a], hallr


def _partition(ctx: HomeContext, leaves: list, hall: list, target: int) -> None:
    """BSP of the non-hall regions (in place) until `target` rooms or none can split:
    the region drawn with weight area^2, across its long axis when it is elongated."""
    rng, t, mr = ctx.rng, ctx.t, ctx.min_room
    while len(leaves) < target:
        cand, weights = [], []
        for j, r in enumerate(leaves):
            if hall[j]:
                continue
            h, w = dims(r)
            axes = [ax for ax, d in ((0, h), (1, w)) if d >= 2 * mr + t]
            if axes:
                cand.append((j, axes))
                weights.append(float(h * w) ** 2)
        if not cand:
            break
        wts = np.asarray(weights)
        j, axes = cand[int(rng.choice(len(cand), p=wts / wts.sum()))]
        r = leaves[j]
        axis = _split_axis(ctx, r, axes)
        a, b = split_rect(r, axis, split_pos(ctx, r, axis, mr, mr), t)
        leaves[j] = a
        leaves.append(b)
        hall.append(False)


def _split_axis(ctx: HomeContext, rect, axes: list[int]) -> int:
    """The axis to split across: the only one possible, the long one of an elongated
    region (ratio > 1.3), else a coin flip."""
    if len(axes) != 2:
        return axes[0]
    h, w = dims(rect)
    if max(h, w) / min(h, w) > 1.3:
        return 0 if h > w else 1
    return int(ctx.rng.integers(0, 2))


def room_kinds(ctx: HomeContext, rooms, hall) -> list[str]:
    """The kind of every room: halls stay halls; the largest other room is the living room,
    the smallest a bathroom (always with >= 3 others), one of the two next largest the
    kitchen, the rest bedrooms or studies (narrow rooms mostly studies)."""
    rng = ctx.rng
    kinds = ["hall" if h else "" for h in hall]
    others = sorted([i for i in range(len(rooms)) if not hall[i]],
                    key=lambda i: -dims(rooms[i])[0] * dims(rooms[i])[1])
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
        narrow = min(dims(rooms[i])) * ctx.cell < 2.2  # too narrow for a double bed
        kinds[i] = "bedroom" if rng.random() < (0.3 if narrow else 0.75) else "study"
    return kinds
