"""Scene sources for datasets of your own scenes (`crjax.scene.sources`): folders and
list files, splits from names, the errors that name the scene, and `scale`."""
import json

import numpy as np
import pytest

from home_meshes import corpus
from crjax.dataset import save_scene
from crjax.scene import SceneError
from crjax.scene.mesh import import_mesh
from crjax.scene.sources import DEFAULTS, assign_split, read, require_splits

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
