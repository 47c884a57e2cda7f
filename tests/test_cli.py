"""crjax.cli: subcommands, error path (one `error:` line, exit 2), demo figures."""
import os
import subprocess
import sys
import types

import numpy as np
import pytest

from crjax import cli
from crjax.cli_commands import data_splits, walk_config
from crjax.config import WalkConfig
from crjax.datasets import dataset

# the same tiny setting as tests/test_dataset.py (one compiled rollout for both)
TINY = ["--grid", "96", "--walks", "3", "--steps", "30", "--scenes-per-chunk", "2",
        "--no-progress"]
TINY_KW = dict(grid=(96, 96), config=WalkConfig(steps=30, walks_per_scene=3), progress=False,
               scenes_per_chunk=2)


def run_main(argv, capsys):
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc, err, match):
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert match in lines[0], err
    assert "Traceback" not in err


# ------------------------------------------------------------------ crjax data
def test_data_writes_the_same_dataset_as_the_api(tmp_path, capsys):
    out = tmp_path / "ds"
    rc, stdout, _ = run_main(["data", out, "--train", 3, "--val", 1, "--test", 1] + TINY, capsys)
    assert rc == 0 and f"wrote {out}: 5 scenes" in stdout
    api = dataset.generate(tmp_path / "api", splits={"train": 3, "val": 1, "test": 1}, **TINY_KW)
    for p in sorted(api.rglob("*")):
        if p.is_file():
            assert (out / p.relative_to(api)).read_bytes() == p.read_bytes(), p
    # the same command again resumes/verifies and changes nothing
    rc, stdout, _ = run_main(["data", out, "--train", 3, "--val", 1, "--test", 1] + TINY, capsys)
    assert rc == 0
    # a different configuration is refused without --force
    rc, _, err = run_main(["data", out, "--train", 1, "--val", 0, "--test", 0, "--seed", 5]
                          + TINY, capsys)
    assert_one_line_error(rc, err, "different configuration")
    rc, _, _ = run_main(["data", out, "--train", 1, "--val", 0, "--test", 0, "--seed", 5,
                         "--force"] + TINY, capsys)
    assert rc == 0
    m = dataset.load_manifest(out)
    assert m["seed"] == 5 and m["splits"]["train"]["num_scenes"] == 1
    empty = dataset.load_split(out, "val")  # a split of 0 scenes loads as empty arrays
    assert empty["pose"].shape == (0, 3, 30, 3) and empty["height"].shape == (0, 96, 96)


@pytest.mark.parametrize("extra, match", [
    (["--walks", "-1"], "walk.walks_per_scene: must be a positive integer (got -1)"),
    (["--steps", "0"], "walk.steps"),
    (["--noise", "loud"], "agent.noise: unknown noise model"),
    (["--turn-deg", "200"], "agent.turn_deg"),
    (["--train", "-3"], "split 'train': scene count must be >= 0, got -3"),
    (["--grid", "8"], "grid 8x8 is too small"),
    (["--cell", "-1"], "cell must be a positive"),
])
def test_data_bad_values_print_one_error_line_and_exit_2(tmp_path, capsys, extra, match):
    rc, _, err = run_main(["data", tmp_path / "ds"] + extra + ["--no-progress"], capsys)
    assert_one_line_error(rc, err, match)
    assert not (tmp_path / "ds").exists()


def test_data_bad_value_as_a_process(tmp_path):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-m", "crjax", "data", str(tmp_path / "ds"),
                        "--walks", "-1"], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: walk.walks_per_scene: must be a positive integer (got -1)"]


def test_data_refuses_a_foreign_directory(tmp_path, capsys):
    (tmp_path / "x.txt").write_text("mine")
    rc, _, err = run_main(["data", tmp_path, "--train", 1] + TINY, capsys)
    assert_one_line_error(rc, err, "not empty and not a crjax dataset")


def test_turn_options_are_exclusive_and_egocentric_sets_45_degrees(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["data", str(tmp_path / "d"), "--egocentric", "--turn-deg", "30"])
    assert e.value.code == 2
    args = cli.build_parser().parse_args(["data", "d", "--egocentric", "--noise", "none"])
    cfg = walk_config(args)
    assert cfg.agent.turn_deg == 45.0 and cfg.agent.noise == "none"
    assert cfg.steps == 500 and cfg.walks_per_scene == 10
    args = cli.build_parser().parse_args(["data", "d", "--turn-deg", "15"])
    assert walk_config(args).agent.turn_deg == 15.0
    args = cli.build_parser().parse_args(["data", "d"])
    assert data_splits(args) == {"train": 360, "val": 35, "test": 35}
    args = cli.build_parser().parse_args(["data", "d", "--scenes", "mine/"])
    assert data_splits(args) == {}  # scenes of your own alone
    args = cli.build_parser().parse_args(["data", "d", "--scenes", "mine/", "--train", "4"])
    assert data_splits(args) == {"train": 4, "val": 0, "test": 0}
    args = cli.build_parser().parse_args(["data", "d", "--val", "3"])
    assert data_splits(args) == {"train": 360, "val": 3, "test": 35}


# ------------------------------------------------------------------ crjax scene
def test_scene_export_and_import(tmp_path, capsys):
    glb = tmp_path / "s.glb"
    rc, stdout, _ = run_main(["scene", "export", "--seed", 0, "--grid", 96, glb], capsys)
    assert rc == 0 and glb.stat().st_size > 1000 and "procedural seed 0" in stdout
    rc, _, err = run_main(["scene", "export", "--seed", 0, "--grid", 96, glb], capsys)
    assert_one_line_error(rc, err, "exists; pass --force")
    rc, _, _ = run_main(["scene", "export", "--seed", 0, "--grid", 96, "--force", glb], capsys)
    assert rc == 0
    rc, stdout, _ = run_main(["scene", "export", "--seed", 1, "--split", "val", "--grid", 96,
                              tmp_path / "v.glb"], capsys)
    assert rc == 0 and "procedural seed 10000001" in stdout
    rc, _, err = run_main(["scene", "export", "--seed", 0, "--split", "dev", tmp_path / "d.glb"],
                          capsys)
    assert_one_line_error(rc, err, "unknown split 'dev'")

    npz = tmp_path / "s.npz"
    rc, stdout, _ = run_main(["scene", "import", glb, npz, "--cell", "0.05", "--up-axis", "z"],
                             capsys)
    assert rc == 0 and npz.exists()
    scene = dataset.load_scene(npz)
    from crjax.scene import procedural

    ref = procedural.procedural_scene(0, grid=(96, 96))
    h = np.asarray(scene.height)
    # the mesh of the sealed 96x96 grid comes back with a one-cell ring of VOID around it
    assert h.shape == (98, 98)
    np.testing.assert_allclose(h[1:-1, 1:-1], np.asarray(ref.height), atol=1e-4)
    rc, _, err = run_main(["scene", "import", glb, npz], capsys)
    assert_one_line_error(rc, err, "exists; pass --force")
    rc, _, err = run_main(["scene", "import", tmp_path / "missing.obj", tmp_path / "m.npz"],
                          capsys)
    assert_one_line_error(rc, err, "mesh file not found")
    rc, _, err = run_main(["scene", "import", glb, tmp_path / "o.npz", "--up-axis", "w"], capsys)
    assert_one_line_error(rc, err, "up_axis")


# ------------------------------------------------------------------ crjax demo
def test_demo_writes_figures(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", out, "--scenes", "3,1,1", "--frames", "8", "--train-steps", "0"] + TINY
    rc, stdout, _ = run_main(argv, capsys)
    assert rc == 0
    names = ["topdown_train.png", "topdown_val.png", "topdown_test.png", "frames_rgb.png",
             "frames_depth.png"]
    import matplotlib.image as mpimg

    for n in names:
        p = out / n
        assert f"wrote {p}" in stdout
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(p)
        assert img.shape[0] > 100 and img.shape[1] > 300 and img.std() > 0.05
    assert dataset.load_manifest(out / "data")["status"] == "complete"
    assert not list(out.rglob(".tmp-*"))
    # a second run on the same directory is fine (resumes the dataset, redraws)
    rc, _, _ = run_main(argv, capsys)
    assert rc == 0
    # a non-empty directory that holds no demo is refused
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    rc, _, err = run_main(["demo", other] + TINY, capsys)
    assert_one_line_error(rc, err, "holds no crjax demo")


# ------------------------------------------------------------------ crjax bench
def test_bench_hook_passes_all_arguments(monkeypatch, capsys):
    seen = []
    fake = types.ModuleType("crjax.bench.suite")
    fake.main = lambda argv: seen.append(argv) or 0
    monkeypatch.setitem(sys.modules, "crjax.bench.suite", fake)
    assert cli.main(["bench", "--out", "x.json", "-n", "3"]) == 0
    assert seen == [["--out", "x.json", "-n", "3"]]


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for c in ("data", "scene", "demo", "bench"):
        assert c in out
