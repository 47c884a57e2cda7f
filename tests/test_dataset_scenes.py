"""Datasets of scenes of your own (`crjax data OUT --scenes SOURCE`, crjax.datasets.own_scenes):
the manifest's records, one grid, scenes rebuilt exactly, walks that depend on the scene's
name alone, mixing with procedural homes, a changed file found on a re-run, resuming
without importing again, and the errors that name the scene."""
import hashlib
import json
import shutil

import numpy as np
import pytest
from scipy import ndimage

from crjax.config import WalkConfig
from crjax.datasets import dataset
from crjax.datasets import own_scenes as dataset_scenes
from crjax.datasets.dataset import DatasetError, generate, load_manifest, load_split
from crjax.scene import SceneError
from crjax.scene.core import distance_at, make_scene
from crjax.scene.files import save_scene
from crjax.scene.sources import fit_scene, read
from home_meshes import corpus

CELL = 0.1
# the shapes of the shared evaluation dataset (helpers.make_eval_dataset: 3/1/2 scenes of
# 96 x 96 cells, 2 walks of 120 steps, 8 scenes per chunk), so its compiled rollout,
# training step and evaluation serve these tests too
GRID = (96, 96)
CFG = WalkConfig(steps=120, walks_per_scene=2)
KW = dict(cell=CELL, config=CFG, progress=False, grid=GRID)
FILES = {"flat": ("flat.glb", "train"), "heavy": ("heavy.glb", "train"),
         "box": ("box.npz", "train"), "legs": ("legs.glb", "val"),
         "thick": ("thick.glb", "test"), "plane": ("plane.ply", "test")}


def box_scene():
    hf = np.zeros((30, 40))
    hf[10:12, 5:30] = 1.0
    return make_scene(hf, cell=CELL, origin=(-1.0, 2.0), agent_radius=0.25)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    d = tmp_path_factory.mktemp("own")
    homes = corpus()
    for name, home in (("flat", "thin_slab"), ("heavy", "heavy_furniture"),
                       ("legs", "legs_rug_threshold"), ("thick", "thick_slab"),
                       ("plane", "plane_up")):
        homes[home].mesh.export(d / FILES[name][0])
    save_scene(box_scene(), d / "box.npz")
    (d / "homes.json").write_text(json.dumps([{"file": f, "split": k}
                                              for f, k in FILES.values()]))
    return d


@pytest.fixture(scope="module")
def made(source, tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "own"
    generate(out, scenes=source / "homes.json", **KW)
    return out


def test_manifest_records_each_scene(source, made):
    m = load_manifest(made)
    assert m["status"] == "complete" and m["grid"] == list(GRID) and m["homes"] is None
    recs = {r["name"]: (split, r) for split, v in m["splits"].items() for r in v["scenes"]}
    assert {n: s for n, (s, _) in recs.items()} == {n: k for n, (_, k) in FILES.items()}
    for name, (_split, r) in recs.items():
        path = source / FILES[name][0]
        assert r["file"] == str(path.resolve())
        assert r["sha256"] == dataset.sha256_file(path)
        digest = hashlib.sha256(name.encode()).digest()  # the rule FORMAT.md states
        assert r["id"] == 2 ** 30 + int.from_bytes(digest[:8], "big") % 2 ** 30
    assert [m["splits"][k]["num_scenes"] for k in ("train", "val", "test")] == [3, 1, 2]
    assert recs["flat"][1]["settings"]["cell"] == CELL and recs["box"][1]["settings"] == {}
    assert recs["flat"][1]["footprint"] == [62, 82] and recs["box"][1]["footprint"] == [30, 40]
    a = load_split(made, "train")
    assert list(a["scene_name"]) == ["box", "flat", "heavy"]  # sorted by name
    assert a["scene_seed"][1] == recs["flat"][1]["id"]
    assert a["obstacle_dist"].shape == (3, 2 * GRID[0] + 1, 2 * GRID[1] + 1)


def test_chunks_rebuild_each_scene_exactly_on_the_dataset_grid(source, made):
    specs = {s.name: s for s in read(source / "homes.json", cell=CELL)}
    for name, (_, split) in FILES.items():
        a = load_split(made, split)
        got = dataset.scene_from_arrays(a, list(a["scene_name"]).index(name))
        own = dataset_scenes.own_scene(specs[name], cell=CELL, agent_radius=0.18)
        want = fit_scene(own, GRID, name)
        for f in ("height", "material", "obstacle_dist", "reachable", "origin"):
            np.testing.assert_array_equal(np.asarray(getattr(got, f)),
                                          np.asarray(getattr(want, f)), err_msg=f"{name} {f}")
    # the scene file was made for a 0.25 m radius: its start cells are those of the
    # dataset's 0.18 m (largest 4-connected component of the cells that far from obstacles)
    box = dataset.scene_from_arrays(load_split(made, "train"), 0)
    nav = np.asarray(box.obstacle_dist)[1::2, 1::2] >= 0.18
    lab, _ = ndimage.label(nav)
    biggest = lab == np.argmax(np.bincount(lab[lab > 0])) if lab.max() else nav
    np.testing.assert_array_equal(np.asarray(box.reachable), biggest)
    assert float(box.agent_radius) == pytest.approx(0.18)


def test_walks_keep_the_agent_radius_from_every_obstacle(made):
    for split in ("train", "val", "test"):
        a = load_split(made, split)
        for i in range(len(a["scene_name"])):
            scene = dataset.scene_from_arrays(a, i)
            xy = a["pose"][i].reshape(-1, 3)[:, :2]
            d = np.asarray(distance_at(scene, xy, 0.0))
            assert d.min() >= 0.18 - 1e-3, (split, i, d.min())


def test_walks_depend_on_the_name_alone_and_runs_are_byte_identical(source, made, tmp_path):
    again = tmp_path / "again"
    generate(again, scenes=source / "homes.json", **KW)
    assert load_manifest(again)["files"] == load_manifest(made)["files"]
    lone = tmp_path / "lone.json"  # the flat alone, under its name, beside other scenes
    lone.write_text(json.dumps([{"file": str(source / "flat.glb"), "split": "train"},
                                {"file": str(source / "box.npz"), "split": "val"}]))
    generate(tmp_path / "lone", scenes=lone, **KW)
    a, b = load_split(made, "train"), load_split(tmp_path / "lone", "train")
    assert list(b["scene_name"]) == ["flat"]
    for k in ("pose", "action", "collided", "height"):
        np.testing.assert_array_equal(a[k][1:2], b[k], err_msg=k)


def test_procedural_and_own_scenes_mix_and_the_procedural_ones_do_not_change(source, tmp_path):
    mixed, plain = tmp_path / "mixed", tmp_path / "plain"
    generate(mixed, splits={"train": 1}, homes="compact", scenes=source / "homes.json", **KW)
    generate(plain, splits={"train": 1}, homes="compact", **KW)
    m = load_manifest(mixed)
    assert m["homes"] == "compact" and m["splits"]["train"]["num_scenes"] == 4
    a, p = load_split(mixed, "train"), load_split(plain, "train")
    assert list(a["scene_name"]) == ["procedural-0", "box", "flat", "heavy"]
    assert a["scene_seed"][0] == 0 and "scene_name" not in p and "scenes" not in \
        load_manifest(plain)["splits"]["train"]
    for k in ("height", "pose", "action", "collided"):
        np.testing.assert_array_equal(a[k][:1], p[k], err_msg=k)
    assert [m["splits"][k]["num_scenes"] for k in ("val", "test")] == [1, 2]


def test_a_changed_file_is_found_and_a_resume_imports_only_what_it_needs(source, tmp_path,
                                                                       monkeypatch):
    src = tmp_path / "src"
    shutil.copytree(source, src)
    out = tmp_path / "ds"
    generate(out, scenes=src / "homes.json", **KW)
    calls = []
    real = dataset_scenes.own_scene
    monkeypatch.setattr(dataset_scenes, "own_scene",
                        lambda spec, **kw: calls.append(spec.name) or real(spec, **kw))
    generate(out, scenes=src / "homes.json", **KW)  # complete: verified, nothing imported
    assert calls == []
    (out / load_manifest(out)["splits"]["val"]["chunks"][0]["file"]).unlink()
    generate(out, scenes=src / "homes.json", **KW)
    assert calls == ["legs"] and dataset.verify(out) == []
    corpus()["thick_slab"].mesh.export(src / "flat.glb")
    with pytest.raises(DatasetError, match=r"scene flat: its file changed.*--force"):
        generate(out, scenes=src / "homes.json", **KW)
    generate(out, scenes=src / "homes.json", force=True, **KW)
    rec = load_manifest(out)["splits"]["train"]["scenes"][1]
    assert rec["name"] == "flat" and rec["sha256"] == dataset.sha256_file(src / "flat.glb")
    # another importer: its datasets are others, and no footprint of the old one is trusted
    monkeypatch.setattr(dataset_scenes, "IMPORTER_VERSION", dataset_scenes.IMPORTER_VERSION + 1)
    with pytest.raises(DatasetError, match=r"differs in: importer"):
        generate(out, scenes=src / "homes.json", **KW)
    calls.clear()
    generate(out, scenes=src / "homes.json", force=True, **KW)
    assert sorted(calls) == sorted(FILES)


def test_bad_sources_are_refused_naming_the_scene(source, tmp_path):
    with pytest.raises(SceneError, match=r"scene flat needs 62x82 cells.*grid 60x100.*"
                                         r"--grid 62x100"):
        generate(tmp_path / "a", scenes=source / "homes.json", **dict(KW, grid=(60, 100)))
    lst = tmp_path / "cells.json"
    lst.write_text(json.dumps([{"file": str(source / "flat.glb"), "cell": 0.05}]))
    with pytest.raises(SceneError, match=r"scene flat: cell 0.05 m differs from the "
                                         r"dataset's 0.1 m"):
        generate(tmp_path / "b", scenes=lst, **KW)
    lst.write_text(json.dumps([{"file": str(source / "box.npz")}]))
    with pytest.raises(SceneError, match=r"scene box: box.npz has 0.1 m cells, the dataset "
                                         r"0.05 m"):
        generate(tmp_path / "c", scenes=lst, **dict(KW, cell=0.05))
    lst.write_text(json.dumps([{"file": str(source / "gone.glb")}]))
    with pytest.raises(SceneError, match="file not found"):
        generate(tmp_path / "d", scenes=lst, **KW)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_cli_writes_a_dataset_from_a_folder(source, tmp_path, capsys):
    from crjax import cli

    out = tmp_path / "cli"
    rc = cli.main(["data", str(out), "--scenes", str(source), "--cell", str(CELL),
                   "--walks", "2", "--steps", "20", "--test-frac", "0.5", "--val-frac", "0",
                   "--no-progress"])
    stdout, err = capsys.readouterr()
    assert rc == 0, err
    m = load_manifest(out)
    splits = {r["name"]: k for k, v in m["splits"].items() for r in v["scenes"]}
    want = {s.name: s.split for s in read(source, val_frac=0.0, test_frac=0.5)}
    assert splits == want and len(want) == len(FILES)
    # without --grid: the largest footprint
    feet = [r["footprint"] for v in m["splits"].values() for r in v["scenes"]]
    assert m["grid"] == [max(f[0] for f in feet), max(f[1] for f in feet)] == [62, 82]
    assert f"{len(FILES)} scenes" in stdout and "imported" in stdout and "62x82 grid" in stdout
    assert "no scenes in val" in err


def test_unusable_meshes_are_refused_naming_the_scene_and_the_problem(tmp_path):
    import trimesh

    from home_meshes import box

    (tmp_path / "empty.glb").write_bytes(b"")
    (tmp_path / "junk.obj").write_text("this is not a mesh\n")
    trimesh.util.concatenate([box((0, 0, 0), (0.1, 5, 2.6)),
                              box((3, 0, 0), (3.1, 5, 2.6))]).export(tmp_path / "walls.ply")
    mm = corpus()["thin_slab"].mesh.copy()
    mm.apply_scale(1000.0)  # millimetres
    mm.export(tmp_path / "mm.stl")
    for f, why in (("empty.glb", "cannot read mesh file"), ("junk.obj", "no triangles"),
                   ("walls.ply", "no cell is navigable.*is there a floor"),
                   ("mm.stl", "8000.0 x 6000.0 m.*is it in metres")):
        lst = tmp_path / "one.json"
        lst.write_text(json.dumps([{"file": f}]))
        with pytest.raises(SceneError, match=f"scene {f.split('.')[0]}: .*{why}"):
            generate(tmp_path / "out", scenes=lst, **KW)
        assert not (tmp_path / "out").exists()


def test_training_refuses_a_dataset_without_the_splits_it_needs(source, made):
    from crjax.train.config import TrainConfig
    from crjax.train.data import load_walk_data

    only = made.parent / "only_test"
    lone = made.parent / "only_test.json"
    lone.write_text(json.dumps([{"file": str(source / "box.npz"), "split": "test"}]))
    generate(only, scenes=lone, **KW)
    with pytest.raises(DatasetError, match="split 'train' has no scenes to train on"):
        load_walk_data(only, "train", TrainConfig())


def test_train_and_eval_take_a_dataset_of_own_scenes_as_it_is(made, tmp_path,
                                                              tmp_path_factory):
    from crjax.evaluate.run import evaluate_run
    from crjax.train import train_and_evaluate
    from helpers import shared_remote_run, tiny

    # the shared run of the same config on data of the same shapes (trained once per
    # session) leaves its compiled steps in the persistent cache for this one
    shared_remote_run(tmp_path_factory)
    wd = tmp_path / "run"
    summary = train_and_evaluate(tiny(), made, wd, progress=False, tensorboard=False)
    assert summary["step"] == 6
    res = evaluate_run(wd, made, frames=4, grid=8, headings=2, progress=False)
    assert not res["foreign"] and res["metrics"]["count"] > 0
    assert np.isfinite(res["metrics"]["mae"]) and res["zero"]["mae"] >= 0
