"""The records of a generated home (`generate_home(..., return_layout=True)`): its rooms,
doorways and furniture pieces, in grid cells (row, column)."""
from __future__ import annotations

from dataclasses import dataclass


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
