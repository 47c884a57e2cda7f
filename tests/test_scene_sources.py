"""Scene sources for datasets of your own scenes (`crjax.scene.sources`): folders and
list files, splits from names, the errors that name the scene, and `scale`."""
import json

import numpy as np
import pytest

from crjax.scene import SceneError
from crjax.scene.files import save_scene
from crjax.scene.mesh import import_mesh
from crjax.scene.sources import DEFAULTS, assign_split, read, require_splits
from home_meshes import corpus

HOME = corpus()["thin_slab"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("homes")
    HOME.mesh.export(d / "flat_a.glb")
    HOME.mesh.export(d / "flat_b.ply")
    save_scene(import_mesh(HOME.mesh, cell=0.1)[0], d / "flat_c.npz")
    (d / "notes.txt").write_text("not a scene")
    return d


def test_folder_gives_every_scene_with_its_hash_and_a_split_from_its_name(folder):
    import hashlib

    specs = read(folder, val_frac=0.3, test_frac=0.3)
    assert [s.name for s in specs] == ["flat_a", "flat_b", "flat_c"]
    for s in specs:
        assert s.sha256 == hashlib.sha256(s.path.read_bytes()).hexdigest()
        assert s.split == assign_split(s.name, 0.3, 0.3)
    assert specs[0].settings == DEFAULTS and specs[2].settings == {}


def test_split_shares_follow_the_fractions_and_never_depend_on_the_rest():
    names = [f"home_{i:04d}" for i in range(4000)]
    got = [assign_split(n, 0.1, 0.2) for n in names]
    for split, p in (("test", 0.2), ("val", 0.1), ("train", 0.7)):
        share = got.count(split) / len(names)
        assert abs(share - p) < 4 * np.sqrt(p * (1 - p) / len(names)), (split, share)
    assert assign_split("home_0007", 0.1, 0.2) == got[7]


def test_list_files_give_names_splits_and_settings(folder, tmp_path):
    lst = tmp_path / "homes.json"
    lst.write_text(json.dumps({"scenes": [
        {"file": str(folder / "flat_a.glb"), "name": "kitchen", "split": "test",
         "cell": 0.1, "up_axis": "+Z", "level": 0, "scale": 1.0},
        {"file": str(folder / "flat_c.npz"), "split": "val"}]}))
    c, a = read(lst)  # sorted by name: flat_c, kitchen
    assert (a.name, a.split, a.settings["cell"], a.settings["up_axis"]) == \
        ("kitchen", "test", 0.1, "z")
    assert (c.name, c.split) == ("flat_c", "val")
    csv_file = folder / "list.csv"
    csv_file.write_text("file,split,cell\nflat_a.glb,train,0.05\nflat_b.ply,,0.1\n")
    specs = read(csv_file)
    assert [s.settings["cell"] for s in specs] == [0.05, 0.1]
    assert specs[1].split == assign_split("flat_b", 0.1, 0.1)
    csv_file.unlink()


@pytest.mark.parametrize("entries, words", [
    ([{"file": "missing.glb"}], "entry 1: file not found"),
    ([{"file": "flat_a.glb"}, {"file": "flat_b.ply", "name": "flat_a"}],
     "duplicate scene name 'flat_a'"),
    ([{"file": "flat_a.glb", "split": "holdout"}], "split 'holdout' is not one of"),
    ([{"file": "flat_a.glb", "cell": -1}], "cell must be a positive number"),
    ([{"file": "flat_a.glb", "up_axis": "w"}], "up_axis 'w' is not one of"),
    ([{"file": "flat_c.npz", "cell": 0.1}], "a scene .npz takes no import settings"),
    ([{"file": "flat_a.glb", "colour": "red"}], "unknown field(s) colour"),
    ([{"file": "notes.txt"}], "neither a mesh"),
    ([], "names no scenes"),
])
def test_bad_lists_are_refused_naming_the_entry(folder, entries, words):
    lst = folder / "bad.json"
    lst.write_text(json.dumps(entries))
    try:
        with pytest.raises(SceneError, match=words.replace("(", r"\(").replace(")", r"\)")):
            read(lst)
    finally:
        lst.unlink()


def test_empty_sources_and_empty_splits_are_refused(tmp_path, folder):
    with pytest.raises(SceneError, match="scene source not found"):
        read(tmp_path / "nowhere")
    with pytest.raises(SceneError, match="holds no scenes"):
        read(tmp_path)
    specs = [s for s in read(folder) if s.split == "train"][:0]
    with pytest.raises(SceneError, match="no scene is in the train split"):
        require_splits(specs)


def test_scale_turns_centimetres_into_metres():
    cm = HOME.mesh.copy()
    cm.apply_scale(100.0)
    a, ia = import_mesh(HOME.mesh, cell=0.05)
    b, ib = import_mesh(cm, cell=0.05, scale=0.01)
    np.testing.assert_array_equal(np.asarray(a.height), np.asarray(b.height))
    assert ib["floor_z"] == pytest.approx(ia["floor_z"], abs=1e-6) and ib["scale"] == 0.01


def test_fit_scene_keeps_the_world_and_the_collision_field(folder):
    from crjax.datasets.own_scenes import own_scene
    from crjax.scene.core import distance_at, make_scene
    from crjax.scene.sources import fit_scene

    specs = {s.name: s for s in read(folder)}
    imported = own_scene(specs["flat_a"], cell=0.05, agent_radius=0.18)
    h, w = imported.grid_shape
    fitted = fit_scene(imported, (h + 9, w + 4), "flat_a")
    rng = np.random.default_rng(0)
    xy = np.stack([rng.uniform(0.2, 7.8, 500), rng.uniform(0.2, 5.8, 500)], 1)
    np.testing.assert_allclose(np.asarray(distance_at(fitted, xy, 0.0)),
                               np.asarray(distance_at(imported, xy, 0.0)), atol=1e-6)
    assert int(np.asarray(fitted.reachable).sum()) == int(np.asarray(imported.reachable).sum())
    # a plain heightfield: the pasted field is the one make_scene computes on the padded grid
    hf = np.zeros((40, 30))
    hf[10:14, 5:25] = 1.0
    small = make_scene(hf, cell=0.05, origin=(1.0, 2.0))
    big = fit_scene(small, (47, 41), "box")
    pad = np.full((47, 41), float(small.ceiling))
    pad[3:43, 5:35] = np.asarray(small.height)
    ref = make_scene(pad, cell=0.05, origin=(1.0 - 5 * 0.05, 2.0 - 3 * 0.05))
    np.testing.assert_allclose(np.asarray(big.obstacle_dist), np.asarray(ref.obstacle_dist),
                               atol=1e-5)
    np.testing.assert_allclose(np.asarray(big.origin), np.asarray(ref.origin), atol=1e-6)
    with pytest.raises(SceneError, match="scene box needs a grid of at least 40x30 cells"):
        fit_scene(small, (39, 60), "box")


def test_unloadable_scene_files_are_named(tmp_path):
    from crjax.datasets.own_scenes import own_scene

    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"not a zip")
    [spec] = read(tmp_path)
    with pytest.raises(SceneError, match="scene broken: cannot load"):
        own_scene(spec, cell=0.05, agent_radius=0.18)
