"""Procedural homes: determinism, splits, value ranges, connectivity, doorways, furniture."""
import numpy as np
import pytest
from scipy import ndimage

from crjax.scene import make_scene, navigable
from crjax.scene import materials as mat
from crjax.scene.procedural import (
    PRESETS,
    SPLITS,
    generate_home,
    home_style,
    min_grid_cells,
    navigable_cells,
    procedural_scene,
    procedural_scenes,
    split_seeds,
)

CELL = 0.05
CEIL = 2.6
VALID_IDS = {mat.VOID, *mat.WALLS, *mat.FLOORS, *mat.FURNITURE}
CONN_SEEDS = list(range(20))


@pytest.fixture(scope="module", params=sorted(PRESETS))
def style(request):
    return PRESETS[request.param]


@pytest.fixture(scope="module")
def homes256(style):
    """30 homes of the preset at its own dataset grid (288 gibson, 256 compact)."""
    g = (style.grid, style.grid)
    return {s: generate_home(s, g, homes=style, return_layout=True) for s in range(30)}


@pytest.fixture(scope="module")
def homes128(style):
    return {s: generate_home(s, (128, 128), homes=style, return_layout=True) for s in CONN_SEEDS}


# ------------------------------------------------------------------------ seeds
def test_deterministic_and_seed_dependent():
    for s in (0, 7, 12345):
        h1, m1 = generate_home(s, (128, 128))
        h2, m2, _ = generate_home(s, (128, 128), return_layout=True)
        np.testing.assert_array_equal(h1, h2)
        np.testing.assert_array_equal(m1, m2)
    homes = [generate_home(s, (128, 128)) for s in range(6)]
    for i in range(len(homes)):
        for j in range(i + 1, len(homes)):
            assert not np.array_equal(homes[i][0], homes[j][0])
            assert not np.array_equal(homes[i][1], homes[j][1])


def test_split_seeds_disjoint_and_validated():
    sets = {sp: set(split_seeds(sp, 1000)) for sp in SPLITS}
    assert all(len(v) == 1000 for v in sets.values())
    for a in SPLITS:
        for b in SPLITS:
            if a < b:
                assert not sets[a] & sets[b]
    # ranges stay disjoint however far into a split one goes
    assert max(split_seeds("train", 5, start=9_999_995)) < min(split_seeds("val", 1))
    assert max(split_seeds("val", 5, start=9_999_995)) < min(split_seeds("test", 1))
    assert split_seeds("val", 3, start=2) == split_seeds("val", 5)[2:]
    assert split_seeds("test", 0) == []
    with pytest.raises(ValueError, match="bogus"):
        split_seeds("bogus", 3)
    with pytest.raises(ValueError, match="train"):
        split_seeds("train", -1)


# ----------------------------------------------------------------- value ranges
@pytest.mark.parametrize("grid", [(128, 128), (96, 160), (256, 200)])
def test_dtypes_shapes_ranges_border(grid):
    for s in range(4):
        h, m = generate_home(s, grid, CELL, CEIL)
        assert h.dtype == np.float32 and m.dtype == np.int32
        assert h.shape == grid and m.shape == grid
        assert np.all(np.isfinite(h)) and h.min() >= 0 and h.max() <= CEIL + 1e-6
        assert set(np.unique(m).tolist()) <= VALID_IDS
        ring = np.zeros(grid, bool)
        ring[0, :] = ring[-1, :] = ring[:, 0] = ring[:, -1] = True
        assert np.all(m[ring] == mat.VOID) and np.all(h[ring] == np.float32(CEIL))
        # outside is full-height void, walls full height, open floor carries a floor id
        assert np.all(h[m == mat.VOID] == np.float32(CEIL))
        assert np.all(h[np.isin(m, mat.WALLS)] == np.float32(CEIL))
        assert np.all(np.isin(m[h == 0], mat.FLOORS))
        assert np.all(h[np.isin(m, mat.FLOORS)] == 0)
        assert np.all(h[np.isin(m, mat.FURNITURE)] > 0.05)
        # the home is one blob of non-void cells, not touching the grid edge
        lab, n = ndimage.label(m != mat.VOID)
        assert n == 1


def test_ceiling_parameter():
    h, m = generate_home(3, (128, 128), ceiling=3.0)
    assert h.max() == np.float32(3.0)
    assert np.all(h[np.isin(m, mat.WALLS)] == np.float32(3.0))


# ----------------------------------------------------------------- connectivity
def test_host_navigable_matches_make_scene(homes128):
    for s in CONN_SEEDS[:6]:
        h, m, _ = homes128[s]
        sc = make_scene(h, m, cell=CELL)
        np.testing.assert_array_equal(np.asarray(navigable(sc)), navigable_cells(h, CELL))


def test_connected_for_agent(homes128, homes256):
    cases = [homes128[s] for s in CONN_SEEDS] + [homes256[s] for s in range(4)]
    for h, m, lay in cases:
        sc = make_scene(h, m, cell=CELL)
        nav = np.asarray(navigable(sc))
        lab, n = ndimage.label(nav)
        sizes = np.bincount(lab.ravel())[1:]
        assert sizes.max() >= 0.95 * sizes.sum()
        reach = np.asarray(sc.reachable)
        for r in lay.rooms:  # every room is reached by the main component
            assert reach[r.y0:r.y1, r.x0:r.x1].any(), r


def _rooms_union_connected(layout):
    parent = list(range(len(layout.rooms)))

    def find(i):
        while parent[i] != i:
            i = parent[i]
        return i
    for d in layout.doorways:
        parent[find(d.rooms[0])] = find(d.rooms[1])
    return len({find(i) for i in range(len(layout.rooms))}) == 1


def test_doorways_wide_free_and_through_walls(homes256, homes128, style):
    t_seen = set()
    for h, _m, lay in list(homes256.values()) + list(homes128.values()):
        t = lay.wall_cells
        t_seen.add(t * CELL)
        assert _rooms_union_connected(lay)
        for d in lay.doorways:
            a, b = lay.rooms[d.rooms[0]], lay.rooms[d.rooms[1]]
            w_cells = (d.x1 - d.x0) if d.along == 1 else (d.y1 - d.y0)
            assert w_cells == d.width and style.door_width[0] - 1e-9 <= d.width * CELL
            # the opening is free floor over its whole width and the wall's thickness
            assert np.all(h[d.y0:d.y1, d.x0:d.x1] == 0)
            # it runs through the wall from room a's interior to room b's
            if d.along == 1:
                assert d.y0 == a.y1 and d.y1 == b.y0 and d.y1 - d.y0 == t
                assert max(a.x0, b.x0) <= d.x0 and d.x1 <= min(a.x1, b.x1)
            else:
                assert d.x0 == a.x1 and d.x1 == b.x0 and d.x1 - d.x0 == t
                assert max(a.y0, b.y0) <= d.y0 and d.y1 <= min(a.y1, b.y1)
            # clear zones of >= 0.6 m on both sides, covering the opening, free of furniture
            assert len(d.zones) == 2
            for z in d.zones:
                zy0, zx0, zy1, zx1 = z
                depth = (zy1 - zy0) if d.along == 1 else (zx1 - zx0)
                assert depth * CELL >= 0.6 - 1e-9
                if d.along == 1:
                    assert zx0 <= d.x0 and d.x1 <= zx1
                else:
                    assert zy0 <= d.y0 and d.y1 <= zy1
                assert np.all(h[zy0:zy1, zx0:zx1] == 0)
    assert all(0.1 - 1e-9 <= t <= 0.15 + 1e-9 for t in t_seen) and len(t_seen) >= 2


def test_furniture_inside_rooms_and_clear_of_zones(homes256):
    for h, m, lay in homes256.values():
        zones = [z for d in lay.doorways for z in d.zones]
        for f in lay.furniture:
            r = lay.rooms[f.room]
            assert r.y0 <= f.y0 < f.y1 <= r.y1 and r.x0 <= f.x0 < f.x1 <= r.x1
            assert np.all(h[f.y0:f.y1, f.x0:f.x1] == np.float32(f.height))
            assert np.all(m[f.y0:f.y1, f.x0:f.x1] == f.material)
            for zy0, zx0, zy1, zx1 in zones:
                assert not (f.y0 < zy1 and zy0 < f.y1 and f.x0 < zx1 and zx0 < f.x1)


# ------------------------------------------------------------- rooms, materials
def test_rooms_varied_and_materials(homes256, style):
    counts = []
    for h, m, lay in homes256.values():
        n = len(lay.rooms)
        counts.append(n)
        assert 3 <= n <= 8
        floors = [r.floor for r in lay.rooms]
        assert len(set(floors)) == n and set(floors) <= set(mat.FLOORS)
        assert all(r.wall in mat.WALLS for r in lay.rooms)
        for r in lay.rooms:
            inner = m[r.y0:r.y1, r.x0:r.x1]
            floor_cells = inner[h[r.y0:r.y1, r.x0:r.x1] == 0]
            # the room's floor id dominates its open floor (the rest: a rug)
            assert np.mean(floor_cells == r.floor) > 0.5
            # the wall face bounding the room carries the room's wall material
            ring = np.concatenate([m[r.y0 - 1, r.x0:r.x1], m[r.y1, r.x0:r.x1],
                                   m[r.y0:r.y1, r.x0 - 1], m[r.y0:r.y1, r.x1]])
            ring_h = np.concatenate([h[r.y0 - 1, r.x0:r.x1], h[r.y1, r.x0:r.x1],
                                     h[r.y0:r.y1, r.x0 - 1], h[r.y0:r.y1, r.x1]])
            assert np.all(ring[ring_h > 0] == r.wall)
        kinds = {r.kind for r in lay.rooms}
        assert "living" in kinds
    assert len(set(counts)) >= 3  # room counts vary with the seed
    assert any(r.kind == "hall" for _, _, lay in homes256.values() for r in lay.rooms)
    halls = [r for _, _, lay in homes256.values() for r in lay.rooms if r.kind == "hall"]
    for r in halls:
        w = min(r.y1 - r.y0, r.x1 - r.x0) * CELL
        assert style.hall_width[0] - 1e-9 <= w <= style.hall_width[1] + 1e-9
        assert max(r.y1 - r.y0, r.x1 - r.x0) >= 2 * min(r.y1 - r.y0, r.x1 - r.x0)
    # some homes are not rectangles (L shapes): the footprint's bounding box holds void
    l_shapes = 0
    for _h, m, _lay in homes256.values():
        ys, xs = np.nonzero(m != mat.VOID)
        box = m[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
        l_shapes += bool(np.any(box == mat.VOID))
    assert 3 <= l_shapes < len(homes256)


def test_furniture_heights_and_kinds(homes256, style):
    low = tall = 0
    kinds = set()
    counts = []
    for h, m, lay in homes256.values():
        furn = np.isin(m, mat.FURNITURE)
        low += int(np.sum(furn & (h > 0.05) & (h < 1.5)))
        tall += int(np.sum(furn & (h >= 2.0)))
        kinds |= {f.kind for f in lay.furniture}
        counts.append(len(lay.furniture))
        hs = {f.kind: [] for f in lay.furniture}
        for f in lay.furniture:
            hs[f.kind].append(f.height)
        for k, v in hs.items():
            lo, hi = {"bed": (0.4, 0.6), "couch": (0.7, 1.0), "counter": (0.85, 0.95),
                      "coffee_table": (0.4, 0.8), "dining_table": (0.4, 0.8),
                      "clutter": (0.1, 1.2), "chair": (0.45, 1.0),
                      "wardrobe": (2.0, CEIL), "shelf": (2.0, CEIL)}.get(k, (0.1, CEIL))
            assert lo - 1e-6 <= min(v) and max(v) <= hi + 1e-6, k
        for f in lay.furniture:
            if f.kind == "clutter":
                assert 2 <= min(f.y1 - f.y0, f.x1 - f.x0) and max(f.y1 - f.y0, f.x1 - f.x0) <= 6
    assert low > 0 and tall > 0
    assert {"bed", "couch", "counter", "chair", "shelf", "wardrobe", "clutter", "plant",
            "dining_table", "coffee_table"} <= kinds
    assert len(set(counts)) >= 10  # furniture counts vary with the seed
    # free-standing pieces exist: furniture not touching any wall of its room
    free = 0
    for _h, _m, lay in homes256.values():
        for f in lay.furniture:
            r = lay.rooms[f.room]
            free += (f.y0 > r.y0 and f.x0 > r.x0 and f.y1 < r.y1 and f.x1 < r.x1)
    # compact homes place a third of the 'anywhere' pieces free-standing, open (gibson)
    # homes a tenth: only dining tables and the odd armchair or plant stand free
    assert free > (30 if style.name == "compact" else 5)


def test_gibson_homes_are_larger_and_more_open():
    """The gibson preset's rooms are larger, fewer of its pieces stand free of the walls
    and fewer of its homes have a hallway than the compact preset's, on the same seeds."""
    area, free, halls = {}, {}, {}
    for name in ("gibson", "compact"):
        st = PRESETS[name]
        lays = [generate_home(s, (st.grid, st.grid), homes=name, return_layout=True)[2]
                for s in range(30)]
        rooms = [r for lay in lays for r in lay.rooms]
        area[name] = np.mean([(r.y1 - r.y0) * (r.x1 - r.x0) * CELL ** 2 for r in rooms])
        halls[name] = np.mean([any(r.kind == "hall" for r in lay.rooms) for lay in lays])
        n_free = sum(f.y0 > lay.rooms[f.room].y0 and f.x0 > lay.rooms[f.room].x0
                     and f.y1 < lay.rooms[f.room].y1 and f.x1 < lay.rooms[f.room].x1
                     for lay in lays for f in lay.furniture)
        free[name] = n_free / sum(len(lay.furniture) for lay in lays)
    assert area["gibson"] > 1.4 * area["compact"]
    assert free["gibson"] < 0.8 * free["compact"], free
    assert halls["gibson"] < halls["compact"]


def test_presets_named_and_unknown_rejected():
    assert home_style("gibson") is PRESETS["gibson"]
    assert home_style(PRESETS["compact"]).name == "compact"
    with pytest.raises(ValueError, match="unknown home preset 'loft'.*gibson, compact"):
        home_style("loft")
    with pytest.raises(ValueError, match="unknown home preset"):
        generate_home(0, (96, 96), homes="loft")
    a = generate_home(3, (128, 128), homes="gibson")[0]
    b = generate_home(3, (128, 128), homes="compact")[0]
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(generate_home(3, (128, 128))[0], a)  # gibson is the default


# ----------------------------------------------------------------- small grids
def test_small_grids_and_too_small():
    for grid in ((64, 64), (96, 96)):
        for s in range(5):
            h, m, lay = generate_home(s, grid, return_layout=True)
            assert h.shape == grid and len(lay.rooms) >= 1
            nav = navigable_cells(h, CELL)
            lab, n = ndimage.label(nav)
            sizes = np.bincount(lab.ravel())[1:]
            assert n >= 1 and sizes.max() >= 0.95 * sizes.sum()
    need = min_grid_cells(CELL)
    assert 40 <= need <= 50
    generate_home(0, (need, need))
    with pytest.raises(ValueError, match="too small"):
        generate_home(0, (need - 1, 128))
    with pytest.raises(ValueError, match="too small"):
        generate_home(0, (32, 32))
    # a coarser cell still gives a valid home
    h, m, lay = generate_home(1, (64, 64), cell=0.1, return_layout=True)
    assert len(lay.rooms) >= 2 and all(d.width * 0.1 >= 0.8 - 1e-9 for d in lay.doorways)


# ---------------------------------------------------------------------- scenes
def test_procedural_scene_and_scenes():
    sc = procedural_scene(5, (96, 96), CELL)
    h, m = generate_home(5, (96, 96), CELL)
    np.testing.assert_array_equal(np.asarray(sc.height), h)
    np.testing.assert_array_equal(np.asarray(sc.material), m)
    assert np.asarray(sc.reachable).any()
    sc2 = procedural_scene(5, (96, 96), CELL, ceiling=3.0, agent_radius=0.2)
    assert float(sc2.ceiling) == pytest.approx(3.0)
    assert float(np.asarray(sc2.height).max()) == pytest.approx(3.0)
    scs = procedural_scenes("val", 2, grid=(96, 96), start=1)
    assert len(scs) == 2
    want = generate_home(split_seeds("val", 1, start=2)[0], (96, 96))[0]
    np.testing.assert_array_equal(np.asarray(scs[1].height), want)
