import numpy as np
import pytest
import trimesh

from crjax.scene import SceneError, make_scene
from crjax.scene import materials as mat
from crjax.scene.export import export_glb, to_mesh
from crjax.scene.mesh import UP_AXES, UP_ROTATIONS, from_heightmap, from_mesh

CELL = 0.05


# --------------------------------------------------------------------- helpers
def _box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo,
                                transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _room_parts(ceiling_slab=False, slab=True):
    """A 5 x 4 m room: floor slab, four 1 cm walls 2.5 m tall, a table box to 0.75 m,
    a box hanging at 1.8-2.0 m with nothing below it, a tall shelf to 2.0 m and a
    diagonal 1 cm wall."""
    parts = [
        _box((0, 0, -0.1), (5, 4, 0)) if slab else  # floor slab, top at z = 0
        trimesh.Trimesh([[0, 0, 0], [5, 0, 0], [5, 4, 0], [0, 4, 0]], [[0, 1, 2], [0, 2, 3]]),
        _box((0, 0, 0), (5, 0.01, 2.5)), _box((0, 3.99, 0), (5, 4, 2.5)),
        _box((0, 0, 0), (0.01, 4, 2.5)), _box((4.99, 0, 0), (5, 4, 2.5)),
        _box((1.02, 0.52, 0), (2.03, 1.13, 0.75)),  # table
        _box((3.02, 2.52, 1.8), (3.53, 3.03, 2.0)),  # hanging box
        _box((3.52, 0.52, 0), (4.03, 0.83, 2.0)),  # tall shelf
    ]
    diag = trimesh.creation.box(extents=(1.5, 0.01, 2.5))
    diag.apply_transform(trimesh.transformations.rotation_matrix(np.radians(35), (0, 0, 1)))
    diag.apply_translation((1.5, 2.8, 1.25))
    parts.append(diag)
    if ceiling_slab:
        parts.append(_box((0, 0, 2.4), (5, 4, 2.5)))
    return parts


def _room(**kw):
    return trimesh.util.concatenate(_room_parts(**kw))


def _cells_inside(scene, lo, hi, shrink=0.0):
    """Mask of cells whose centre lies inside the xy rectangle [lo, hi] shrunk by `shrink`."""
    h, w = scene.grid_shape
    c = float(scene.cell)
    ox, oy = np.asarray(scene.origin, np.float64)
    xc = ox + c * (np.arange(w) + 0.5)
    yc = oy + c * (np.arange(h) + 0.5)
    inx = (xc > lo[0] + shrink) & (xc < hi[0] - shrink)
    iny = (yc > lo[1] + shrink) & (yc < hi[1] - shrink)
    return iny[:, None] & inx[None, :]


def _hand_scene(origin=(0.35, -1.2)):
    h = np.zeros((48, 60))
    h[12, 4:56] = 2.6  # wall
    h[12:40, 30] = 2.6  # wall
    h[20:26, 8:20] = 0.5  # low table
    h[34:37, 40:52] = 2.0  # tall shelf
    h[2:7, 2:10] = 2.6  # a thick block
    h[44, 44] = 1.2  # a single post
    m = np.where(h > 0, mat.WALL_BRICK, mat.FLOOR_TILE)
    m[20:26, 8:20] = mat.TABLE
    return make_scene(h, m, cell=CELL, origin=origin)


def _assert_same_world(a, b):
    """Two scenes agree on the heights of the cells they share in world coordinates."""
    c = float(a.cell)
    off = np.rint((np.asarray(b.origin, np.float64) - np.asarray(a.origin, np.float64)) / c)
    dx, dy = int(off[0]), int(off[1])
    ha, hb = np.asarray(a.height), np.asarray(b.height)
    # b cell (iy, ix) is a cell (iy + dy, ix + dx)
    y0, x0 = max(0, -dy), max(0, -dx)
    y1 = min(hb.shape[0], ha.shape[0] - dy)
    x1 = min(hb.shape[1], ha.shape[1] - dx)
    np.testing.assert_allclose(hb[y0:y1, x0:x1], ha[y0 + dy:y1 + dy, x0 + dx:x1 + dx], atol=1e-5)


# ------------------------------------------------------------------ heightmaps
def test_from_heightmap_round_trip():
    s = _hand_scene()
    h = np.asarray(s.height, np.float64)
    r = from_heightmap(h, CELL, np.asarray(s.material), origin=np.asarray(s.origin))
    for f in ("height", "material", "obstacle_dist", "reachable", "origin", "cell"):
        np.testing.assert_array_equal(np.asarray(getattr(r, f)), np.asarray(getattr(s, f)))


def test_from_heightmap_grid_keeps_world_position():
    s = _hand_scene()
    h = np.asarray(s.height, np.float64)
    r = from_heightmap(h, CELL, origin=np.asarray(s.origin), grid=(64, 71))
    assert r.grid_shape == (64, 71)
    _assert_same_world(s, r)
    hr, mr = np.asarray(r.height), np.asarray(r.material)
    assert np.all(hr[:8] == pytest.approx(2.6)) and np.all(mr[:8] == mat.VOID)
    with pytest.raises(SceneError, match="larger than the grid"):
        from_heightmap(h, CELL, grid=(40, 80))


@pytest.mark.parametrize("bad, words", [
    (np.zeros(5), "2-D"), (np.zeros((0, 4)), "2-D"), (np.full((4, 4), np.nan), "NaN"),
    (-np.ones((4, 4)), ">= 0"), ("abc", "numeric")])
def test_from_heightmap_errors(bad, words):
    with pytest.raises(SceneError, match=words):
        from_heightmap(bad, CELL)


@pytest.mark.parametrize("cell", [0, -0.1, float("nan")])
def test_from_heightmap_bad_cell(cell):
    with pytest.raises(SceneError, match="cell"):
        from_heightmap(np.zeros((5, 5)), cell)


# -------------------------------------------------------------- mesh round trip
def test_to_mesh_round_trip_exact():
    s = _hand_scene()
    r = from_mesh(to_mesh(s), cell=CELL)
    h0 = np.asarray(s.height)
    h1 = np.asarray(r.height)
    assert r.grid_shape == (h0.shape[0] + 2, h0.shape[1] + 2)
    np.testing.assert_allclose(np.asarray(r.origin), np.asarray(s.origin) - CELL, atol=1e-6)
    np.testing.assert_allclose(float(r.ceiling), float(s.ceiling), atol=1e-6)
    np.testing.assert_allclose(h1[1:-1, 1:-1], h0, atol=1e-5)
    m1 = np.asarray(r.material)
    assert np.all(m1[0] == mat.VOID) and np.all(m1[:, -1] == mat.VOID)  # outside the mesh
    assert np.all(m1[1:-1, 1:-1][20:26, 8:20] == mat.TABLE)
    assert np.all(m1[1:-1, 1:-1][34:37, 40:52] == mat.SHELF)
    np.testing.assert_array_equal(np.asarray(r.reachable)[1:-1, 1:-1], np.asarray(s.reachable))


def test_glb_round_trip_and_fixed_grid(tmp_path):
    s = _hand_scene(origin=(-2.0, 3.15))
    path = export_glb(s, tmp_path / "scene.glb")
    r = from_mesh(path, cell=CELL)
    np.testing.assert_allclose(np.asarray(r.height)[1:-1, 1:-1], np.asarray(s.height), atol=1e-5)
    # a fixed grid: padded, same world geometry; exact fit drops the extra border
    g = from_mesh(path, cell=CELL, grid=(60, 75))
    assert g.grid_shape == (60, 75)
    _assert_same_world(s, g)
    e = from_mesh(path, cell=CELL, grid=s.grid_shape)
    np.testing.assert_allclose(np.asarray(e.origin), np.asarray(s.origin), atol=1e-6)
    np.testing.assert_allclose(np.asarray(e.height), np.asarray(s.height), atol=1e-5)
    with pytest.raises(SceneError, match="larger than the grid") as ei:
        from_mesh(path, cell=CELL, grid=(40, 75))
    assert "scene.glb" in str(ei.value)


def test_random_scenes_round_trip():
    rng = np.random.default_rng(7)
    for _ in range(3):
        h = np.where(rng.random((30, 36)) < 0.15,
                     rng.choice([0.3, 0.75, 1.2, 2.0, 2.6], (30, 36)), 0.0)
        h[10:20, 10:20] = 0.0
        s = make_scene(h, cell=0.1, origin=tuple(rng.uniform(-3, 3, 2).round(1)))
        r = from_mesh(to_mesh(s), cell=0.1)
        np.testing.assert_allclose(np.asarray(r.height)[1:-1, 1:-1], np.asarray(s.height),
                                   atol=1e-5)


# ------------------------------------------------------------------- hand-made room
def test_room_rasterises_as_expected():
    r = from_mesh(_room(), cell=CELL)
    h = np.asarray(r.height)
    m = np.asarray(r.material)
    assert float(r.ceiling) == pytest.approx(2.6)  # no ceiling in the mesh: default
    np.testing.assert_allclose(np.asarray(r.origin), [-CELL, -CELL], atol=1e-9)
    assert r.grid_shape == (82, 102)

    table = _cells_inside(r, (1.02, 0.52), (2.03, 1.13))
    np.testing.assert_allclose(h[table], 0.75, atol=1e-6)
    assert np.all(m[table] == mat.TABLE)
    near_table = _cells_inside(r, (1.02 - CELL, 0.52 - CELL), (2.03 + CELL, 1.13 + CELL))
    assert not np.any(np.isclose(h, 0.75) & ~near_table)

    hanging = _cells_inside(r, (3.02 - CELL, 2.52 - CELL), (3.53 + CELL, 3.03 + CELL))
    assert np.all(h[hanging] == 0) and np.all(m[hanging] == mat.FLOOR_WOOD)

    shelf = _cells_inside(r, (3.52, 0.52), (4.03, 0.83))
    np.testing.assert_allclose(h[shelf], 2.0, atol=1e-6)

    # 1 cm walls: every cell column along each wall is closed, at the wall's height
    inside = _cells_inside(r, (0, 0), (5, 4))
    rows = [0 + 1, 79 + 1]  # y = 0..0.05 and 3.95..4.0
    for iy in rows:
        np.testing.assert_allclose(h[iy, 1:-1], 2.5, atol=1e-6)
    for ix in (1, 100):
        np.testing.assert_allclose(h[1:-1, ix], 2.5, atol=1e-6)
    # outside the footprint: VOID at full height
    assert np.all(m[~inside] == mat.VOID) and np.allclose(h[~inside], 2.6)

    # the diagonal wall: cells on its centre line occupied, none far from it
    c = float(r.cell)
    yy, xx = np.mgrid[0:82, 0:102]
    px, py = -c + c * (xx + 0.5), -c + c * (yy + 0.5)
    u = np.array([np.cos(np.radians(35)), np.sin(np.radians(35))])
    rel_x, rel_y = px - 1.5, py - 2.8
    along = rel_x * u[0] + rel_y * u[1]
    across = -rel_x * u[1] + rel_y * u[0]
    on = (np.abs(along) < 0.7) & (np.abs(across) < 0.45 * c)  # the wall crosses these cells
    assert on.sum() > 20 and np.allclose(h[on], 2.5)
    far = (np.abs(along) < 0.8) & (np.abs(across) > 1.5 * c) & (np.abs(across) < 0.3)
    assert np.all(h[far] == 0)
    # the diagonal wall blocks: no 4-connected path through it between its two sides
    from scipy import ndimage
    free = (h <= float(r.floor_clearance)) & (np.abs(along) < 0.6) & (np.abs(across) < 0.3)
    lab, _ = ndimage.label(free)
    a = lab[(np.abs(along) < 0.5) & (np.abs(across - 0.1) < 0.02)]
    b = lab[(np.abs(along) < 0.5) & (np.abs(across + 0.1) < 0.02)]
    assert a.size and b.size and not (set(a.ravel()) & set(b.ravel()))


def test_room_ceiling_detected_and_table_under_lamp():
    parts = _room_parts(ceiling_slab=True)
    parts.append(_box((1.3, 0.7, 1.6), (1.6, 0.9, 1.7)))  # lamp above the table
    r = from_mesh(trimesh.util.concatenate(parts), cell=CELL)
    assert float(r.ceiling) == pytest.approx(2.4, abs=1e-6)
    h = np.asarray(r.height)
    np.testing.assert_allclose(h[2:-2, 1], 2.4, atol=1e-6)  # walls capped at the ceiling
    table = _cells_inside(r, (1.02, 0.52), (2.03, 1.13))
    np.testing.assert_allclose(h[table], 0.75, atol=1e-6)
    r2 = from_mesh(trimesh.util.concatenate(parts), cell=CELL, ceiling=3.0)
    assert float(r2.ceiling) == pytest.approx(3.0)
    np.testing.assert_allclose(np.asarray(r2.height)[1, 1:-1], 2.5, atol=1e-6)


def test_floor_offset_and_inverted_winding():
    room = _room()
    base = from_mesh(room, cell=CELL)
    lifted = room.copy()
    lifted.apply_translation((0, 0, 12.34))
    np.testing.assert_allclose(np.asarray(from_mesh(lifted, cell=CELL).height),
                               np.asarray(base.height), atol=1e-5)
    # a floor plane instead of a slab: same scene; with all faces inverted: still the same
    room = _room(slab=False)
    np.testing.assert_allclose(np.asarray(from_mesh(room, cell=CELL).height),
                               np.asarray(base.height), atol=1e-5)
    inv = room.copy()
    inv.invert()
    np.testing.assert_allclose(np.asarray(from_mesh(inv, cell=CELL).height),
                               np.asarray(base.height), atol=1e-5)


def test_y_up_matches_z_up():
    room = _room()
    base = from_mesh(room, cell=CELL)
    # glTF / Blender convention: Z-up (x, y, z) is Y-up (x, z, -y)
    yup = room.copy()
    yup.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, (1, 0, 0)))
    np.testing.assert_allclose(yup.bounds[:, 1], [-0.1, 2.5], atol=1e-9)
    r = from_mesh(yup, cell=CELL, up_axis="y")
    np.testing.assert_array_equal(np.asarray(r.height), np.asarray(base.height))
    np.testing.assert_allclose(np.asarray(r.origin), np.asarray(base.origin), atol=1e-9)
    for axis in UP_AXES:
        m = room.copy()
        rot = np.eye(4)
        rot[:3, :3] = UP_ROTATIONS[axis].T  # our rotation undone: axis points up
        m.apply_transform(rot)
        np.testing.assert_allclose(np.asarray(from_mesh(m, cell=CELL, up_axis=axis).height),
                                   np.asarray(base.height), atol=1e-6, err_msg=axis)
    np.testing.assert_array_equal(np.asarray(from_mesh(yup, cell=CELL, up_axis="+Y").height),
                                  np.asarray(base.height))


@pytest.mark.parametrize("suffix", ["obj", "glb", "gltf", "ply", "stl"])
def test_file_formats_load(tmp_path, suffix):
    room = _room()
    base = from_mesh(room, cell=CELL)
    path = tmp_path / f"room.{suffix}"
    room.export(path)
    r = from_mesh(path, cell=CELL)
    np.testing.assert_allclose(np.asarray(r.height), np.asarray(base.height), atol=1e-5)
    r2 = from_mesh(str(path), cell=CELL)
    np.testing.assert_array_equal(np.asarray(r2.height), np.asarray(r.height))


def test_scene_graph_file_is_concatenated(tmp_path):
    sc = trimesh.Scene()
    for i, part in enumerate(_room_parts()):
        centre = part.bounds.mean(axis=0)
        part = part.copy()
        part.apply_translation(-centre)  # geometry at the origin, placed by the node
        sc.add_geometry(part, node_name=f"n{i}", geom_name=f"g{i}",
                        transform=trimesh.transformations.translation_matrix(centre))
    path = tmp_path / "graph.glb"
    sc.export(path)
    r = from_mesh(path, cell=CELL)
    np.testing.assert_allclose(np.asarray(r.height),
                               np.asarray(from_mesh(_room(), cell=CELL).height), atol=1e-5)
    r2 = from_mesh(sc, cell=CELL)
    np.testing.assert_allclose(np.asarray(r2.height), np.asarray(r.height), atol=1e-5)


# ------------------------------------------------------------------------ errors
def test_missing_file(tmp_path):
    p = tmp_path / "nope.glb"
    with pytest.raises(SceneError, match="not found") as ei:
        from_mesh(p)
    assert str(p) in str(ei.value)


@pytest.mark.parametrize("suffix", ["obj", "glb", "gltf", "ply", "stl"])
def test_corrupt_files(tmp_path, suffix):
    p = tmp_path / f"junk.{suffix}"
    p.write_bytes(np.random.default_rng(1).bytes(4096))
    with pytest.raises(SceneError, match="cannot read|empty mesh") as ei:
        from_mesh(p)
    assert str(p) in str(ei.value)


def test_empty_and_unsupported(tmp_path):
    p = tmp_path / "empty.obj"
    p.write_text("# nothing here\n")
    with pytest.raises(SceneError, match="empty mesh") as ei:
        from_mesh(p)
    assert str(p) in str(ei.value)
    q = tmp_path / "room.fbx"
    q.write_bytes(b"x")
    with pytest.raises(SceneError, match="unsupported mesh format"):
        from_mesh(q)
    with pytest.raises(SceneError, match="empty mesh"):
        from_mesh(trimesh.Trimesh())


@pytest.mark.parametrize("which", ["plane", "thin_box", "icosphere", "uv_sphere"])
def test_no_floor(tmp_path, which):
    if which == "plane":
        m = trimesh.Trimesh([[0, 0, 0], [3, 0, 0], [3, 0, 2.5], [0, 0, 2.5]],
                            [[0, 1, 2], [0, 2, 3]])
    elif which == "thin_box":
        m = _box((0, 0, 0), (3, 0.01, 2.5))
    elif which == "icosphere":
        m = trimesh.creation.icosphere(subdivisions=4, radius=1.5)
    else:
        m = trimesh.creation.uv_sphere(radius=2.0, count=[48, 48])
    path = tmp_path / f"{which}.ply"
    m.export(path)
    with pytest.raises(SceneError, match="no floor") as ei:
        from_mesh(path)
    assert str(path) in str(ei.value)


def test_scene_larger_than_grid(tmp_path):
    p = tmp_path / "room.obj"
    _room().export(p)
    with pytest.raises(SceneError, match="larger than the grid") as ei:
        from_mesh(p, grid=(50, 200))
    assert str(p) in str(ei.value)


@pytest.mark.parametrize("axis", ["w", "up", "", None, "+q"])
def test_bad_up_axis(tmp_path, axis):
    p = tmp_path / "room.stl"
    _room().export(p)
    with pytest.raises(SceneError, match="up_axis") as ei:
        from_mesh(p, up_axis=axis)
    assert str(p) in str(ei.value)


@pytest.mark.parametrize("cell", [0, -0.05, float("inf")])
def test_bad_cell(tmp_path, cell):
    p = tmp_path / "room.stl"
    _room().export(p)
    with pytest.raises(SceneError, match="cell") as ei:
        from_mesh(p, cell=cell)
    assert str(p) in str(ei.value)


def test_bad_band_and_material():
    room = _room()
    with pytest.raises(SceneError, match="floor_clearance"):
        from_mesh(room, floor_clearance=2.0, body_height=1.5)
    with pytest.raises(SceneError, match="body_height"):
        from_mesh(room, body_height=0)
    with pytest.raises(SceneError, match="material shape"):
        from_mesh(room, material=np.zeros((3, 3), np.int32))
    r = from_mesh(room, material=mat.FLOOR_TILE)
    m = np.asarray(r.material)
    assert np.sum(m == mat.FLOOR_TILE) > 1000 and not np.any(m == mat.FLOOR_WOOD)


@pytest.mark.parametrize("ncell", [1, 300, 1 << 16, (1 << 16) + 1, 5_000_000])
def test_samples_are_ordered_as_numpy_lexsort_orders_them(ncell):
    """The rasteriser's sample order (by cell, then z, ties in input order) is
    `np.lexsort((z, cell))`'s, with repeated cells and heights, over one or two 16-bit
    digits of the cell id."""
    from crjax.scene.raster import cell_then_z_order

    rng = np.random.default_rng(ncell)
    n = 20_000
    cid = rng.integers(0, ncell, n)
    cid[rng.random(n) < 0.3] = ncell - 1  # many samples in one cell
    z = rng.choice(rng.uniform(0.05, 2.5, 50), n)  # equal heights in a cell: ties
    np.testing.assert_array_equal(cell_then_z_order(cid, z, ncell), np.lexsort((z, cid)))
