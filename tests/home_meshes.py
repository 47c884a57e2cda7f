"""A corpus of home-like meshes built the way exported homes are (not crjax's own
heightfield export): every part a closed, outward-wound box (trimesh.creation.box), the
floor a slab with walls, door lintels and furniture standing on its top, z up, metres.
Each home comes with the truth it was built from, so the importer can be judged against
it: the floor's height, whether the mesh is inverted, the up axis, and boxes (xy) that
must be free or blocked."""
from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

WALL = 0.1  # wall thickness, m
HEIGHT = 2.6  # storey height (floor to the ceiling's underside), m
DOOR = (0.9, 2.05)  # door width, opening height (m)


def box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo,
                                transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


@dataclasses.dataclass
class Home:
    """mesh, and the truth: floor (z of the chosen storey's floor in the z-up frame),
    up_axis to import with, level, inverted, free / blocked: xy rectangles (x0, y0, x1,
    y1) in the z-up frame that must be navigable floor / obstacles."""

    mesh: trimesh.Trimesh
    floor: float
    up_axis: str = "z"
    level: int = 0
    inverted: bool = False
    free: list = dataclasses.field(default_factory=list)
    blocked: list = dataclasses.field(default_factory=list)
    placed: tuple = (0.0, 0.0, 0.0)  # the plan was turned by this (rad) about z, then moved

    def plan_xy(self, x, y):
        """World (x, y) of the imported scene -> the plan's (x, y), where free and blocked
        are given (the inverse of `placed`)."""
        a, dx, dy = self.placed
        x, y = np.asarray(x) - dx, np.asarray(y) - dy
        return np.cos(a) * x + np.sin(a) * y, -np.sin(a) * x + np.cos(a) * y


def placed(home: Home, angle: float, dx: float, dy: float) -> Home:
    """The home turned by `angle` (rad) about z and moved by (dx, dy): its walls at
    arbitrary positions and angles inside the cells."""
    mesh = home.mesh.copy()
    mesh.apply_transform(trimesh.transformations.rotation_matrix(angle, (0, 0, 1)))
    mesh.apply_translation((dx, dy, 0.0))
    return dataclasses.replace(home, mesh=mesh, placed=(angle, dx, dy))


def _wall_x(x0, x1, y, z0, doors=(), lintel=True):
    """A wall along x at y (thickness WALL) from x0 to x1 standing on z0, with doors
    (centre x) cut out below DOOR[1] and a lintel above each."""
    parts, cur = [], x0
    for cx in sorted(doors):
        a, b = cx - DOOR[0] / 2, cx + DOOR[0] / 2
        parts.append(box((cur, y - WALL / 2, z0), (a, y + WALL / 2, z0 + HEIGHT)))
        if lintel:
            parts.append(box((a, y - WALL / 2, z0 + DOOR[1]), (b, y + WALL / 2, z0 + HEIGHT)))
        cur = b
    parts.append(box((cur, y - WALL / 2, z0), (x1, y + WALL / 2, z0 + HEIGHT)))
    return parts


def _swap():
    """The reflection (x, y, z) -> (y, x, z): walls along x become walls along y
    (trimesh re-winds the faces of a reflected mesh, so they stay outward)."""
    m = np.eye(4)
    m[:2, :2] = [[0, 1], [1, 0]]
    return m


def _flip_x_y(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    return mesh.apply_transform(_swap())


def apartment(z0: float = 0.0, slab: float = 0.02, furniture: str = "some",
              floor: str = "slab") -> tuple[list, float]:
    """Parts of a 8 x 6 m two-room flat whose slab's underside is at z0 and top (the
    floor) at z0 + slab: outer walls, a partition wall at x = 4.5 with a door at y = 3
    (lintel above), furniture on the floor. floor: 'slab' (a closed box), 'plane_up' /
    'plane_down' (a single-sided plane at the floor height, wound up / down)."""
    f = z0 + slab
    if floor == "slab":
        parts = [box((0, 0, z0), (8, 6, f))]
    else:
        quad = trimesh.Trimesh([[0, 0, f], [8, 0, f], [8, 6, f], [0, 6, f]],
                               [[0, 1, 2], [0, 2, 3]])
        if floor == "plane_down":
            quad.invert()
        parts = [quad]
    parts += _wall_x(0, 8, WALL / 2, f) + _wall_x(0, 8, 6 - WALL / 2, f)
    for x, doors in ((WALL / 2, ()), (8 - WALL / 2, ()), (4.5, (3.0,))):
        parts += [_flip_x_y(p) for p in _wall_x(0, 6, x, f, doors)]
    parts += _furniture(f, furniture)
    return parts, f


def _furniture(f: float, how: str) -> list:
    if how == "none":
        return []
    parts = [box((0.6, 0.6, f), (2.6, 1.5, f + 0.45)),  # couch
             box((5.2, 0.2, f), (7.8, 0.8, f + 0.9)),  # counter along a wall
             box((6.0, 4.0, f), (7.9, 5.9, f + 2.0))]  # wardrobe
    if how == "heavy":  # a furniture-heavy plan: half the floor under furniture
        for i in range(4):
            for j in range(3):
                x, y = 0.4 + 1.0 * i, 2.2 + 1.2 * j
                parts.append(box((x, y, f), (x + 0.7, y + 0.8, f + 0.4 + 0.2 * ((i + j) % 4))))
        parts.append(box((5.0, 1.2, f), (7.8, 3.6, f + 0.6)))  # beds
    return parts


def table_on_legs(f: float, x0=2.5, y0=3.5) -> list:
    """A 1.2 x 0.8 m table, top 0.72-0.75 m, on four 5 cm legs."""
    legs = [box((x, y, f), (x + 0.05, y + 0.05, f + 0.72))
            for x in (x0, x0 + 1.15) for y in (y0, y0 + 0.75)]
    return legs + [box((x0, y0, f + 0.72), (x0 + 1.2, y0 + 0.8, f + 0.75))]


def rug_and_threshold(f: float) -> list:
    """A 1 cm rug in the first room and a 2 cm threshold in the door."""
    return [box((1.0, 3.5, f), (2.2, 5.0, f + 0.01)),
            box((4.5 - WALL / 2, 3.0 - DOOR[0] / 2, f),
                (4.5 + WALL / 2, 3.0 + DOOR[0] / 2, f + 0.02))]


def two_storeys() -> tuple[list, float, float]:
    """Two flats on top of each other: the upper slab (0.25 m thick, its top at 2.87) has a
    stairwell, steps climb to it, a mezzanine of 2 x 2 m stands at 1.6 m in the upper
    flat, and a roof slab covers it all. Returns (parts, lower floor, upper floor)."""
    lower, f0 = apartment(0.0, 0.02, "some")
    z1 = f0 + HEIGHT
    slab = [box((0, 0, z1), (1.5, 6, z1 + 0.25)), box((1.5, 0, z1), (8, 4.8, z1 + 0.25)),
            box((2.7, 4.8, z1), (8, 6, z1 + 0.25))]  # stairwell at x 1.5-2.7, y 4.8-6
    f1 = z1 + 0.25  # steps of 0.2 m rising in y climb to the stairwell
    steps = [box((1.5, 4.8 + 0.1 * k, f0), (2.7, 4.8 + 0.1 * (k + 1), f0 + 0.2 * (k + 1)))
             for k in range(12)]
    upper, _ = apartment(f1 - 0.02, 0.02, "some", floor="slab")
    upper = upper[1:]  # its walls and furniture stand on our slab
    mezz = [box((5.0, 0.5, f1 + 1.6), (7.0, 2.5, f1 + 1.7)),
            box((5.0, 0.5, f1), (5.1, 0.6, f1 + 1.6))]  # deck and a post
    roof = [box((0, 0, f1 + HEIGHT), (8, 6, f1 + HEIGHT + 0.3))]
    return lower + slab + steps + upper + mezz + roof, f0, f1


def corpus() -> dict[str, Home]:
    """name -> Home (module docstring)."""
    homes = {}
    door_free = [(4.5 - 0.05, 2.75, 4.5 + 0.05, 3.25)]
    wall_blocked = [(4.46, 0.5, 4.54, 2.2), (0.0, 0.0, 8.0, 0.05)]
    base_free = [(3.0, 1.8, 4.0, 2.8), (5.5, 2.0, 6.5, 3.2)]
    for name, kw in (("thin_slab", dict(z0=0.37, slab=0.02)),
                     ("thick_slab", dict(z0=-1.0, slab=0.3)),
                     ("plane_up", dict(floor="plane_up")),
                     ("plane_down", dict(floor="plane_down")),
                     ("heavy_furniture", dict(slab=0.02, furniture="heavy"))):
        parts, f = apartment(**kw)
        free = [(4.7, 3.8, 5.8, 5.8)] if name == "heavy_furniture" else base_free
        homes[name] = Home(trimesh.util.concatenate(parts), f, free=free + door_free,
                           blocked=wall_blocked + [(0.7, 0.7, 2.5, 1.4)])
    parts, f = apartment(slab=0.02)
    parts += table_on_legs(f) + rug_and_threshold(f)
    homes["legs_rug_threshold"] = Home(
        trimesh.util.concatenate(parts), f, free=base_free + door_free + [(1.1, 3.6, 2.1, 4.9)],
        blocked=wall_blocked + [(2.55, 3.55, 3.65, 4.25)])
    inv = homes["thin_slab"].mesh.copy()
    inv.invert()
    homes["inverted"] = dataclasses.replace(homes["thin_slab"], mesh=inv, inverted=True)
    yup = homes["thin_slab"].mesh.copy()
    yup.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, (1, 0, 0)))
    homes["y_up"] = dataclasses.replace(homes["thin_slab"], mesh=yup, up_axis="y")
    homes["offset"] = placed(homes["thin_slab"], 0.0, 0.0137, 0.0311)
    homes["turned"] = placed(homes["legs_rug_threshold"], np.radians(17.0), 0.41, -0.23)
    parts, f0, f1 = two_storeys()
    two = trimesh.util.concatenate(parts)
    homes["storey_0"] = Home(two, f0, free=base_free + door_free, blocked=wall_blocked)
    homes["storey_1"] = Home(two, f1, level=1, free=[(3.0, 1.8, 4.0, 2.8)],
                             blocked=wall_blocked + [(4.99, 0.49, 5.11, 0.61)])
    return homes
