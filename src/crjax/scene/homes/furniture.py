"""Furniture groups and the room programs: what goes into each kind of room.

A group is a list of parts (u0, v0, u1, v1, height, material, kind) in cells, in a local
frame where u runs along the wall the group stands against and v away from it (a bed with
its nightstands, a table with its chairs, a counter run with its stove and fridge). The
builders draw their sizes from the home's generator; `PROGRAMS[style.programs][kind]`
lists, per room kind, the groups to try and how many (`crjax.scene.homes.placement`
places them).
"""
from __future__ import annotations

import numpy as np

from .. import materials as mat


class _Group(list):
    """Parts of one furniture group. `corner_ok` is False for groups with internal free
    slots (couch + coffee table): in a corner, a slot and the gap to the side wall could
    meet in a small navigable pocket, so such groups keep >= gap to the side walls."""
    corner_ok = True


def _box(ctx, kind, mtl, ln, d, h, u0=0, v0=0):
    return (u0, v0, u0 + ln, v0 + d, float(min(h, ctx.ceiling)), mtl, kind)


def _g_bed(ctx, single: bool = False):
    """Bed with its head against the wall and 0-2 nightstands beside the head."""
    r = ctx.rng
    w = ctx.u(0.9, 1.0) if single else ctx.u(0.9, 1.8)
    ln = ctx.u(1.9, 2.1)
    ns = ctx.u(0.4, 0.5)
    n = 0 if single else int(r.choice([0, 1, 2], p=[0.25, 0.35, 0.4]))
    off = ns if n == 2 or (n == 1 and r.random() < 0.5) else 0
    parts = [_box(ctx, "bed", mat.BED, w, ln, r.uniform(0.4, 0.6), off)]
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
    ln, d = ctx.u(1.6, 2.6), ctx.u(0.8, 1.0)
    parts = [_box(ctx, "couch", mat.COUCH, ln, d, r.uniform(0.7, 1.0))]
    if r.random() < 0.75:
        tl, td = min(ln, ctx.u(0.8, 1.2)), ctx.u(0.5, 0.7)
        parts.append(_box(ctx, "coffee_table", mat.TABLE, tl, td, r.uniform(0.4, 0.5),
                          (ln - tl) // 2, d + ctx.u(0.35, 0.45)))
        parts = _Group(parts)
        parts.corner_ok = False
    return parts


def _g_armchair(ctx):
    s = ctx.u(0.8, 0.95)
    return [_box(ctx, "armchair", mat.COUCH, s, s, ctx.rng.uniform(0.8, 1.0))]


def _g_desk(ctx):
    r = ctx.rng
    ln, d = ctx.u(1.0, 1.6), ctx.u(0.6, 0.75)
    cs = ctx.u(0.45, 0.5)
    parts = [_box(ctx, "desk", mat.TABLE, ln, d, r.uniform(0.72, 0.78))]
    if r.random() < 0.85:
        parts.append(_box(ctx, "chair", mat.CHAIR, cs, cs, r.uniform(0.8, 1.0),
                          int(r.integers(0, ln - cs + 1)), d + ctx.u(0.05, 0.15)))
    return parts


def _g_dining(ctx, against_wall: bool = False):
    """Dining table with chairs around it (none on the wall side when against a wall)."""
    r = ctx.rng
    ln, d = ctx.u(0.9, 1.8), ctx.u(0.75, 1.0)
    cs, g = ctx.u(0.42, 0.48), ctx.u(0.05, 0.1)
    top = cs + g
    v_table = 0 if against_wall else top
    parts = [_box(ctx, "dining_table", mat.TABLE, ln, d, r.uniform(0.72, 0.78), top, v_table)]
    n_side = max(1, min(3, ln // (cs + ctx.c(0.15))))
    for side_v in ((v_table + d + g,) if against_wall else (0, v_table + d + g)):
        k = int(r.integers(1, n_side + 1))
        us = [top + (ln - cs) / 2] if k == 1 else np.linspace(top, top + ln - cs, k)
        for u in us:
            parts.append(_box(ctx, "chair", mat.CHAIR, cs, cs, r.uniform(0.8, 1.0),
                              int(round(u)), side_v))
    ends = r.random() < 0.5
    for side_u in (0, top + ln + g):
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
    ln = ctx.u(0.9, 1.5) if short else ctx.u(1.4, 3.2)
    d, h = ctx.u(0.58, 0.65), r.uniform(0.86, 0.94)
    parts = []
    fs = ctx.u(0.65, 0.8)
    u = 0
    if r.random() < (0.4 if corner else 0.8):  # fridge at the corner end
        parts.append(_box(ctx, "fridge", mat.APPLIANCE, fs, max(d, fs), r.uniform(1.7, 2.0), 0))
        u = fs
    sl = min(ln, ctx.u(0.55, 0.65))
    s0 = u + int(r.integers(0, ln - sl + 1))
    if s0 - u < ctx.c(0.3):  # no slivers of counter beside the stove
        s0 = u
    if u + ln - (s0 + sl) < ctx.c(0.3):
        s0 = u + ln - sl
    if s0 > u:
        parts.append(_box(ctx, "counter", mat.COUNTER, s0 - u, d, h, u))
    parts.append(_box(ctx, "stove", mat.APPLIANCE, sl, d, h, s0))
    if u + ln > s0 + sl:
        parts.append(_box(ctx, "counter", mat.COUNTER, u + ln - s0 - sl, d, h, s0 + sl))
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
PROGRAMS = {"compact": _COMPACT, "open": _OPEN}
