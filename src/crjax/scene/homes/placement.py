"""Furniture placement in the rooms of a home (`furnish`), under the connectivity rules.

Connectivity by construction: every furniture group keeps a gap of either 0 (flush) or at
least `gap` cells (wider than the agent's diameter) to each room wall, at least `gap`
cells to every other group, and never touches two opposite walls. Groups attached to the
boundary then cannot enclose free space and free-standing groups are islands, so the
navigable set of each room stays connected and reaches its doorways. No group enters the
clear zone in front of a doorway. (`crjax.scene.homes.paint.drop_stray` is the safety
net on the exact navigable mask.)
"""
from __future__ import annotations

from .furniture import PROGRAMS
from .geometry import HomeContext, gap, intersects


class RoomPlacer:
    """Places furniture groups in one room under the connectivity rules (module doc)."""

    def __init__(self, ctx: HomeContext, rect, zones):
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
        if any(intersects(box, z) for z in self.zones):
            return False
        return all(gap(box, b) >= g for b in self.boxes)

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

    def _offsets(self, m: str, wall_len: int, depth: int, lu: int, lv: int,
                 corner_ok: bool, mirror: bool):
        """(v offset from the wall, u offset along it, mirror) of a group of extent
        (lu, lv) placed in mode `m` ("free", "corner" or "wall"); None if it cannot be."""
        rng, g = self.ctx.rng, self.ctx.gap
        if m == "free":
            lo_v, hi_v = g, depth - lv - g
            lo_u, hi_u = g, wall_len - lu - g
            if hi_v < lo_v or hi_u < lo_u:
                return None
            voff = int(rng.integers(lo_v, hi_v + 1))
            return voff, int(rng.integers(lo_u, hi_u + 1)), mirror
        if m == "corner":
            at_end = bool(rng.random() < 0.5)
            # corner-anchored parts (u = 0) go into the corner
            return 0, wall_len - lu if at_end else 0, at_end
        r = rng.random() if corner_ok else 1.0
        if r < 0.3:
            return 0, 0, mirror
        if r < 0.6:
            return 0, wall_len - lu, mirror
        lo_u, hi_u = g, wall_len - lu - g
        if hi_u < lo_u:
            return None
        return 0, int(rng.integers(lo_u, hi_u + 1)), mirror

    def _anchor(self, side: int, voff: int, uoff: int) -> tuple[int, int]:
        """Where local (u=0, v=0) lands for a group against wall `side` (`_transform`)."""
        ry0, rx0, ry1, rx1 = self.r
        if side == 0:
            return ry0 + voff, rx0 + uoff
        if side == 1:
            return ry1 - voff, rx0 + uoff
        if side == 2:
            return ry0 + uoff, rx0 + voff
        return ry0 + uoff, rx1 - voff

    def place(self, parts, mode: str, tries: int = 10):
        """Try to place a group; returns [(box, height, material, kind)] or None."""
        ctx, rng = self.ctx, self.ctx.rng
        ry0, rx0, ry1, rx1 = self.r
        lu = max(p[2] for p in parts)
        lv = max(p[3] for p in parts)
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
            off = self._offsets(m, wall_len, depth, lu, lv, corner_ok, mirror)
            if off is None:
                continue
            voff, uoff, mirror = off
            placed = self._transform(parts, side, *self._anchor(side, voff, uoff), mirror, lu)
            bbox = (min(p[0][0] for p in placed), min(p[0][1] for p in placed),
                    max(p[0][2] for p in placed), max(p[0][3] for p in placed))
            if self._ok(bbox):
                self.boxes.append(bbox)
                return placed
        return None


def _place_one(ctx: HomeContext, placer: RoomPlacer, alternatives):
    """The first of a program entry's alternatives that fits (each builder drawn twice,
    a few positions each), or None."""
    for builder, mode in alternatives:
        for _ in range(2):  # a few sizes of the piece, each at a few positions
            placed = placer.place(builder(ctx), mode, tries=6)
            if placed is not None:
                return placed
    return None


def furnish(ctx: HomeContext, rooms, kinds, doors) -> list[tuple[int, list]]:
    """The furniture groups of every room by its kind's program: [(room index,
    [(box, height, material, kind)])], in placement order."""
    rng = ctx.rng
    zones = [[] for _ in rooms]
    for d in doors:
        for ri, z in zip(d.rooms, d.zones, strict=True):
            zones[ri].append(z)
    groups = []
    for ri, (rect, kind) in enumerate(zip(rooms, kinds, strict=True)):
        placer = RoomPlacer(ctx, rect, zones[ri])
        for alternatives, how in PROGRAMS[ctx.style.programs][kind]:
            if isinstance(how, tuple):
                n = int(rng.integers(how[0], how[1] + 1))
            else:
                n = int(rng.random() < how)
            for _ in range(n):
                placed = _place_one(ctx, placer, alternatives)
                if placed is not None:
                    groups.append((ri, placed))
    return groups
