"""The importer on home-like meshes built as exported homes are (`home_meshes`): the
floor found within 5 mm of the height the home was built with, the winding flipped only
where the mesh is truly inverted, the chosen storey, and the cells that must be floor or
obstacle by construction."""
import numpy as np
import pytest

from crjax.scene import SceneError
from crjax.scene.mesh import import_mesh
from home_meshes import corpus

CELL = 0.05
HOMES = corpus()


def _cells(scene, home, rect):
    """Mask of the cells whose centre lies inside rect (x0, y0, x1, y1) of the plan."""
    h, w = scene.grid_shape
    ox, oy = np.asarray(scene.origin, np.float64)
    x, y = home.plan_xy(*np.meshgrid(ox + CELL * (np.arange(w) + 0.5),
                                     oy + CELL * (np.arange(h) + 0.5)))
    x0, y0, x1, y1 = rect
    return (y > y0) & (y < y1) & (x > x0) & (x < x1)


@pytest.mark.parametrize("name", sorted(HOMES))
def test_home_imports_with_its_true_floor_and_winding(name):
    home = HOMES[name]
    scene, info = import_mesh(home.mesh, cell=CELL, up_axis=home.up_axis, level=home.level)
    assert abs(info["floor_z"] - home.floor) <= 0.005, info
    assert info["flipped"] == home.inverted, info
    assert info["level"] == home.level and len(info["levels"]) > home.level
    h = np.asarray(scene.height)
    fc = float(scene.floor_clearance)
    for rect in home.free:
        m = _cells(scene, home, rect)
        assert m.sum() > 0 and np.all(h[m] <= fc), (rect, h[m].max())
    for rect in home.blocked:
        m = _cells(scene, home, rect)
        assert m.sum() > 0 and np.all(h[m] > fc), (rect, h[m].min())


def test_two_storeys_are_found_and_a_missing_one_is_refused():
    home = HOMES["storey_0"]
    _, info = import_mesh(home.mesh, cell=0.1)
    z = [lv["z"] for lv in info["levels"]]
    assert z == pytest.approx([HOMES["storey_0"].floor, HOMES["storey_1"].floor], abs=0.005)
    assert info["ceiling"] == pytest.approx(2.6, abs=0.005) and info["ceiling_detected"]
    with pytest.raises(SceneError, match="2 storey.*level 2 does not exist"):
        import_mesh(home.mesh, cell=0.1, level=2)
    with pytest.raises(SceneError, match="level must be a storey index"):
        import_mesh(home.mesh, cell=0.1, level=-1)


def test_cli_import_explains_and_stores_its_decisions(tmp_path, capsys):
    from crjax import cli
    from crjax.datasets.dataset import load_scene, load_scene_info

    mesh = tmp_path / "flat.glb"
    HOMES["inverted"].mesh.export(mesh)
    out = tmp_path / "flat.npz"
    assert cli.main(["scene", "import", str(mesh), str(out), "--explain"]) == 0
    text = capsys.readouterr().out
    assert "floor: level 0, z = 0.3900 m" in text and "flipped" in text
    info = load_scene_info(out)
    assert info["flipped"] and info["floor_z"] == pytest.approx(0.39, abs=0.005)
    assert info["source"] == str(mesh) and info["grid"] == list(load_scene(out).grid_shape)
    assert cli.main(["scene", "import", str(mesh), str(tmp_path / "b.npz"), "--level", "1"]) == 2
    assert "1 storey(s)" in capsys.readouterr().err
