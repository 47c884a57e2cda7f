import numpy as np
import pytest
import trimesh

from crjax.scene import make_scene
from crjax.scene import materials as mat
from crjax.scene.export import MATERIAL_COLORS, export_glb, to_mesh


def _scene(seed=0, shape=(12, 15), cell=0.1, origin=(-0.3, 0.7)):
    rng = np.random.default_rng(seed)
    h = np.zeros(shape)
    h[3:6, 4:9] = 0.75  # table
    h[8, 2:12] = 2.6  # wall
    h[2, 11] = 1.8  # shelf
    h += (rng.random(shape) < 0.05) * rng.uniform(0.1, 0.5, shape)  # clutter
    m = np.where(h > 0, mat.WALL_BRICK, mat.FLOOR_TILE)
    m[3:6, 4:9] = mat.TABLE
    return make_scene(h, m, cell=cell, origin=origin, require_start=False)


def _side_area_expected(h, c):
    hp = np.pad(h, 1)
    return c * (np.abs(np.diff(hp, axis=1)).sum() + np.abs(np.diff(hp, axis=0)).sum())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_areas_and_bounds(seed):
    s = _scene(seed)
    h = np.asarray(s.height, np.float64)
    c = float(s.cell)
    mesh = to_mesh(s, floor=False, ceiling=False)
    n = mesh.face_normals
    area = mesh.area_faces
    top = n[:, 2] > 0.5
    side = np.abs(n[:, 2]) < 1e-6
    assert np.all(top | side)
    np.testing.assert_allclose(area[top].sum(), (h > 0).sum() * c * c, rtol=1e-9)
    np.testing.assert_allclose(area[side].sum(), _side_area_expected(h, c), rtol=1e-9)
    ox, oy = np.asarray(s.origin, np.float64)
    ny, nx = h.shape
    np.testing.assert_allclose(mesh.bounds, [[ox, oy, 0.0], [ox + nx * c, oy + ny * c, h.max()]],
                               atol=1e-6)

    full = to_mesh(s)
    nf = full.face_normals
    ext = nx * ny * c * c
    assert full.faces.shape[0] == mesh.faces.shape[0] + 4
    zf = full.vertices[full.faces].mean(axis=1)[:, 2]
    floor = (nf[:, 2] > 0.5) & (np.abs(zf) < 1e-9)
    ceil = nf[:, 2] < -0.5
    np.testing.assert_allclose(full.area_faces[floor].sum(), ext, rtol=1e-9)
    np.testing.assert_allclose(full.area_faces[ceil].sum(), ext, rtol=1e-9)
    np.testing.assert_allclose(zf[ceil], float(s.ceiling), atol=1e-6)
    np.testing.assert_allclose(full.bounds[1, 2], float(s.ceiling), atol=1e-6)


def test_side_faces_face_the_lower_cell():
    s = _scene(3)
    h = np.asarray(s.height, np.float64)
    c = float(s.cell)
    ox, oy = np.asarray(s.origin, np.float64)
    mesh = to_mesh(s, floor=False, ceiling=False)
    n = mesh.face_normals
    side = np.abs(n[:, 2]) < 1e-6
    cen = mesh.triangles_center[side]
    probe = cen[:, :2] + 0.25 * c * n[side, :2]  # a point just in front of the face
    back = cen[:, :2] - 0.25 * c * n[side, :2]
    hp = np.pad(h, 1)

    def height_at(p):
        ix = np.floor((p[:, 0] - ox) / c).astype(int) + 1
        iy = np.floor((p[:, 1] - oy) / c).astype(int) + 1
        return hp[iy, ix]

    z = cen[:, 2]
    assert np.all(height_at(probe) < z)  # open space in front of the face
    assert np.all(height_at(back) > z)  # solid behind it


def test_colors_by_material():
    s = _scene(0)
    mesh = to_mesh(s, floor=False, ceiling=False)
    fc = mesh.visual.face_colors[:, :3].astype(int)
    assert fc.shape[0] == mesh.faces.shape[0]
    top = mesh.face_normals[:, 2] > 0.5
    # table tops are lighter than the table's base colour, but the same hue family
    cen = mesh.triangles_center
    c = float(s.cell)
    ox, oy = np.asarray(s.origin)
    ix = np.floor((cen[:, 0] - ox) / c).astype(int)
    iy = np.floor((cen[:, 1] - oy) / c).astype(int)
    table = top & (iy >= 3) & (iy < 6) & (ix >= 4) & (ix < 9)
    assert table.any()
    assert np.all(fc[table].sum(1) > MATERIAL_COLORS[mat.TABLE].astype(int).sum())
    assert len({tuple(v) for v in fc}) >= 3


def test_empty_scene_and_flags():
    s = make_scene(np.zeros((6, 6)), require_start=False)  # border becomes walls
    mesh = to_mesh(s, floor=False, ceiling=False)
    assert mesh.faces.shape[0] > 0
    s2 = to_mesh(s)
    assert s2.faces.shape[0] == mesh.faces.shape[0] + 4


def test_export_glb_roundtrip(tmp_path):
    s = _scene(1)
    path = tmp_path / "sub" / "scene.glb"
    out = export_glb(s, path)
    assert out == str(path) and path.exists()
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".tmp-")]
    loaded = trimesh.load(path, force="mesh")
    ref = to_mesh(s)
    assert loaded.faces.shape[0] == ref.faces.shape[0]
    # glTF is y-up; trimesh keeps the coordinates it wrote, so the bounds agree up to axes
    np.testing.assert_allclose(np.sort(np.ptp(loaded.bounds, axis=0)),
                               np.sort(np.ptp(ref.bounds, axis=0)), rtol=1e-5)
    export_glb(s, path)  # overwrite works
