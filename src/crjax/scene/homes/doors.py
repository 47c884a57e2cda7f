"""The doorways of a home: a random spanning tree of the room adjacency graph (hallway
edges preferred) plus a few extra loops, each carved as an opening in the shared wall
with a clear zone in front of it on both sides."""
from __future__ import annotations

import numpy as np

from .geometry import HomeContext
from .layout import Doorway


def adjacency(rooms, t: int, need: int):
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


def _spanning_tree(ctx: HomeContext, rooms, hall, edges):
    """(tree edges, the other edges) of a random spanning tree, or None when the rooms
    are not all connected."""
    keys = ctx.rng.random(len(edges)) - np.array([0.6 if (hall[e[0]] or hall[e[1]]) else 0.0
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
    return chosen, rest


def doors(ctx: HomeContext, rooms, hall, kinds):
    """Choose doorways: random spanning tree (hallway edges preferred) plus extra loops.
    Returns a list of Doorway, or None if the rooms cannot all be connected."""
    edges = adjacency(rooms, ctx.t, ctx.door_min + 2 * ctx.jamb)
    tree = _spanning_tree(ctx, rooms, hall, edges)
    if tree is None:
        return None
    chosen, rest = tree
    chosen += [e for e in rest if ctx.rng.random() < ctx.style.loops]
    return [_doorway(ctx, rooms, kinds, e) for e in chosen]


def _doorway(ctx: HomeContext, rooms, kinds, edge) -> Doorway:
    """The opening of one adjacency: a door of random width at a random place along the
    shared wall, or a wide open-plan opening between two rooms of `open_kinds`."""
    rng, st = ctx.rng, ctx.style
    i, j, along, lo, hi, o0, o1 = edge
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
    zones = tuple(_zone(ctx, r, along, d0, w, before)
                  for r, before in ((rooms[i], True), (rooms[j], False)))
    return Doorway(rooms=(i, j), y0=rect[0], x0=rect[1], y1=rect[2], x1=rect[3],
                   along=along, width=w, zones=zones)


def _zone(ctx: HomeContext, r, along: int, d0: int, w: int, before: bool):
    """The clear rectangle in front of an opening [d0, d0 + w) in room `r`; `before`:
    the room lies before the wall (the zone at its high side)."""
    zl, zh = max(r[along], d0 - ctx.zone_margin), min(r[along + 2], d0 + w + ctx.zone_margin)
    across = 1 - along
    if before:
        al, ah = max(r[across], r[across + 2] - ctx.zone_depth), r[across + 2]
    else:
        al, ah = r[across], min(r[across + 2], r[across] + ctx.zone_depth)
    return (al, zl, ah, zh) if across == 0 else (zl, al, zh, ah)
