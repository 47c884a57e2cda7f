"""What a procedural home is drawn from: the splits' disjoint seed ranges (`split_seeds`)
and the named presets of the generator's knobs (`HomeStyle`, `PRESETS`)."""
from __future__ import annotations

from dataclasses import dataclass

SPLITS = ("train", "val", "test")
SPLIT_BASE = {"train": 0, "val": 10_000_000, "test": 20_000_000}
SPLIT_SIZE = 10_000_000


def split_seeds(split: str, n: int, start: int = 0) -> list[int]:
    """`n` seeds of `split`, from its `start`-th on; the splits' seed ranges are disjoint
    (train [0, 1e7), val [1e7, 2e7), test [2e7, 3e7))."""
    if split not in SPLIT_BASE:
        raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
    n, start = int(n), int(start)
    if n < 0:
        raise ValueError(f"split {split!r}: number of seeds must be >= 0, got {n}")
    if start < 0 or start + n > SPLIT_SIZE:
        raise ValueError(f"split {split!r}: seeds [{start}, {start + n}) leave the split's "
                         f"range of {SPLIT_SIZE} seeds")
    base = SPLIT_BASE[split]
    return list(range(base + start, base + start + n))


@dataclass(frozen=True)
class HomeStyle:
    """The knobs of the generator that make one kind of home (a named preset of `PRESETS`).

    grid: the grid side (cells) datasets of these homes use by default. fill: smallest
    footprint side as a fraction of the grid's (the side is uniform in [fill, 1] of it).
    room_area: m^2 per room, lo..hi (the target room count is the footprint's area over a
    uniform draw from it), clipped to `rooms` (lo, hi).
    l_shape: probability of an L-shaped footprint. hall: probability of a hallway (homes
    of >= 4 rooms); hall_width, door_width: (lo, hi) m. loops: probability that each
    adjacency beyond the spanning tree also gets a doorway. open_plan: probability that a
    doorway between two rooms of `open_kinds` is a wide opening of at least `open_min`
    of the shared wall. free_standing: probability that a piece placed "anywhere" stands
    free of the walls. programs: the furniture programs per room type
    (`crjax.scene.homes.furniture.PROGRAMS` key).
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
