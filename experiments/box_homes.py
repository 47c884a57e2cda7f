"""A folder of home meshes (GLB) to try `crjax data --scenes` on, built the way exported
homes are and not by crjax's generator: every part a closed, outward-wound box (a slab
floor with everything standing on its top, outer and partition walls with door openings
under lintels, furniture: beds, sofas, wardrobes, shelves, tables on legs), z up, metres,
each home turned by a random angle and moved off the cell lattice.

    python experiments/box_homes.py OUT [--homes 40] [--seed 0] [--force]

Home i is a function of (seed, i) alone. Footprints 6-11 x 5-9 m in 2-4 rooms; slabs
2 cm to 30 cm thick at a random height.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import trimesh

HEIGHT = 2.6  # floor to the top of the walls, m
DOOR_HEIGHT = 2.05
# name: (x size, y size, height) m; "table" stands on four legs
FURNITURE = {"bed": (2.0, 1.5, 0.55), "sofa": (1.9, 0.9, 0.8), "wardrobe": (1.2, 0.6, 2.0),
             "shelf": (0.9, 0.35, 1.8), "table": (1.2, 0.8, 0.75), "desk": (1.4, 0.7, 0.75)}


def box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo,
                                transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def wall(a0: float, a1: float, b: float, t: float, f: float, doors, along_x: bool) -> list:
    """A wall of thickness t from a0 to a1 along x (at y = b) or along y (at x = b), on
    the floor at height f, with door openings (centre, width) under lintels."""
    parts, start = [], a0
    pieces = []
    for c, w in sorted(doors):
        pieces.append((start, c - w / 2, f))
        pieces.append((c - w / 2, c + w / 2, f + DOOR_HEIGHT))  # the lintel over the door
        start = c + w / 2
    pieces.append((start, a1, f))
    for lo, hi, z in pieces:
        if hi - lo > 1e-6:
            p0, p1 = (lo, b - t / 2, z), (hi, b + t / 2, f + HEIGHT)
            if not along_x:
                p0, p1 = (b - t / 2, lo, z), (b + t / 2, hi, f + HEIGHT)
            parts.append(box(p0, p1))
    return parts


def furniture(kind: str, x: float, y: float, turned: bool, f: float) -> list:
    sx, sy, h = FURNITURE[kind]
    sx, sy = (sy, sx) if turned else (sx, sy)
    if kind not in ("table", "desk"):
        return [box((x, y, f), (x + sx, y + sy, f + h))]
    leg = 0.05
    legs = [box((x + dx, y + dy, f), (x + dx + leg, y + dy + leg, f + h - 0.03))
            for dx in (0.02, sx - leg - 0.02) for dy in (0.02, sy - leg - 0.02)]
    return legs + [box((x, y, f + h - 0.03), (x + sx, y + sy, f + h))]


def _rooms(rng, w: float, d: float):
    """Partition walls along y at x cuts (each with a door), and one more across the
    widest strip; returns (rooms as (x0, y0, x1, y1), [(a0, a1, b, along_x, door)])."""
    cuts = [0.0, w]
    for _ in range(rng.integers(1, 3)):
        x = rng.uniform(2.4, w - 2.4)
        if all(abs(x - c) >= 2.4 for c in cuts):
            cuts = sorted(cuts + [x])
    walls, rooms = [], []
    for x0, x1 in zip(cuts[:-1], cuts[1:]):
        if x0 > 0:
            walls.append((0.0, d, x0, False, rng.uniform(0.8, d - 0.8)))
        rooms.append((x0, 0.0, x1, d))
    i = int(np.argmax([r[2] - r[0] for r in rooms]))
    x0, _, x1, _ = rooms[i]
    if d >= 5.0 and x1 - x0 >= 2.4 and rng.random() < 0.7:
        y = rng.uniform(2.4, d - 2.4)
        walls.append((x0, x1, y, True, rng.uniform(x0 + 0.7, x1 - 0.7)))
        rooms[i:i + 1] = [(x0, 0.0, x1, y), (x0, y, x1, d)]
    return rooms, walls


def _furnish(rng, rooms, doors, f: float) -> list:
    parts, placed = [], []
    for x0, y0, x1, y1 in rooms:
        for _ in range(rng.integers(1, 4)):
            kind = rng.choice(sorted(FURNITURE))
            turned = bool(rng.random() < 0.5)
            sx, sy, _ = FURNITURE[kind]
            sx, sy = (sy, sx) if turned else (sx, sy)
            for _try in range(20):
                x = rng.uniform(x0 + 0.15, x1 - 0.15 - sx) if x1 - x0 > sx + 0.3 else None
                y = rng.uniform(y0 + 0.15, y1 - 0.15 - sy) if y1 - y0 > sy + 0.3 else None
                if x is None or y is None:
                    break
                rect = (x - 0.1, y - 0.1, x + sx + 0.1, y + sy + 0.1)
                near_door = any(rect[0] - 1.0 < cx < rect[2] + 1.0 and
                                rect[1] - 1.0 < cy < rect[3] + 1.0 for cx, cy in doors)
                overlaps = any(rect[0] < r[2] and r[0] < rect[2] and rect[1] < r[3] and
                               r[1] < rect[3] for r in placed)
                if not near_door and not overlaps:
                    placed.append(rect)
                    parts += furniture(kind, x, y, turned, f)
                    break
    return parts


def home(seed: int, i: int) -> tuple[trimesh.Trimesh, float]:
    """Home i of `seed` (module docstring) and its floor's height."""
    rng = np.random.default_rng([seed, i])
    w, d = rng.uniform(6.0, 11.0), rng.uniform(5.0, 9.0)
    t = rng.uniform(0.1, 0.2)
    z0, slab = rng.uniform(-1.0, 1.0), float(rng.choice([0.02, 0.1, 0.3]))
    f = z0 + slab
    parts = [box((-t, -t, z0), (w + t, d + t, f))]
    parts += wall(-t, w + t, -t / 2, t, f, (), True) + wall(-t, w + t, d + t / 2, t, f, (), True)
    parts += wall(0, d, -t / 2, t, f, (), False) + wall(0, d, w + t / 2, t, f, (), False)
    rooms, inner = _rooms(rng, w, d)
    doors = []
    for a0, a1, b, along_x, c in inner:
        width = rng.uniform(0.85, 1.0)
        parts += wall(a0, a1, b, 0.1, f, [(c, width)], along_x)
        doors.append((c, b) if along_x else (b, c))
    parts += _furnish(rng, rooms, doors, f)
    mesh = trimesh.util.concatenate(parts)
    turn = trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * np.pi), (0, 0, 1))
    mesh.apply_transform(turn)
    mesh.apply_translation((rng.uniform(-5, 5), rng.uniform(-5, 5), 0.0))
    return mesh, f


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", metavar="OUT", help="folder for home_NNN.glb")
    ap.add_argument("--homes", type=int, default=40, help="number of homes (default 40)")
    ap.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    ap.add_argument("--force", action="store_true", help="overwrite homes already in OUT")
    args = ap.parse_args(argv)
    if args.homes < 1:
        ap.error(f"--homes must be >= 1, got {args.homes}")
    from crjax.atomic import atomic_write_bytes

    out = Path(args.out)
    names = [out / f"home_{i:03d}.glb" for i in range(args.homes)]
    there = [p.name for p in names if p.exists()]
    if there and not args.force:
        print(f"error: {out} already holds {len(there)} of these homes ({there[0]}, ...); "
              "pass --force to overwrite them", file=sys.stderr)
        return 2
    for i, p in enumerate(names):
        atomic_write_bytes(p, home(args.seed, i)[0].export(file_type="glb"))
        print(f"\r{i + 1}/{args.homes} homes", end="", file=sys.stderr, flush=True)
    print(f"\nwrote {args.homes} homes to {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
