"""Material ids shared by the scene generator, importers and the renderer.

A cell's material describes what the renderer paints there: for open floor cells
(height 0) it is the floor pattern of the room, for occupied cells the surface of the
obstacle (wall, furniture, clutter). The renderer keeps one colour/texture entry per id.
"""

VOID = 0  # outside the home: full-height, never walkable

# walls
WALL_PLAIN = 1
WALL_STRIPED = 2
WALL_BRICK = 3
WALL_PANEL = 4

# floors (one per room, so floor patterns differ between rooms)
FLOOR_WOOD = 8
FLOOR_TILE = 9
FLOOR_CARPET = 10
FLOOR_STONE = 11
FLOOR_PARQUET = 12
FLOOR_CONCRETE = 13
FLOOR_LINO = 14
FLOOR_RUG = 15

# furniture and clutter
TABLE = 16  # low, below camera height
BED = 17  # low
COUCH = 18
SHELF = 19  # full height
WARDROBE = 20  # full height
CLUTTER = 21  # small free-standing objects
CHAIR = 22
COUNTER = 23
PLANT = 24
APPLIANCE = 25

NUM_MATERIALS = 32

WALLS = (WALL_PLAIN, WALL_STRIPED, WALL_BRICK, WALL_PANEL)
FLOORS = tuple(range(FLOOR_WOOD, FLOOR_RUG + 1))
FURNITURE = tuple(range(TABLE, APPLIANCE + 1))

NAMES = {
    VOID: "void", WALL_PLAIN: "wall_plain", WALL_STRIPED: "wall_striped",
    WALL_BRICK: "wall_brick", WALL_PANEL: "wall_panel", FLOOR_WOOD: "floor_wood",
    FLOOR_TILE: "floor_tile", FLOOR_CARPET: "floor_carpet", FLOOR_STONE: "floor_stone",
    FLOOR_PARQUET: "floor_parquet", FLOOR_CONCRETE: "floor_concrete",
    FLOOR_LINO: "floor_lino", FLOOR_RUG: "floor_rug", TABLE: "table", BED: "bed",
    COUCH: "couch", SHELF: "shelf", WARDROBE: "wardrobe", CLUTTER: "clutter",
    CHAIR: "chair", COUNTER: "counter", PLANT: "plant", APPLIANCE: "appliance",
}
