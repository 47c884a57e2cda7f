"""crjax.datasets.dataset: determinism, atomic/resumable writes, refusals, loaders."""
import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.config import WalkConfig
from crjax.datasets import dataset
from crjax.datasets.dataset import DatasetError
from crjax.scene import index_scene, stack_scenes
from crjax.sim.walk import rollout

# One tiny setting shared by every test (and by tests/test_cli.py) so the rollout is
# compiled once: 2 scenes per chunk (the last chunk is padded), 3 walks x 30 steps.
CFG = WalkConfig(steps=30, walks_per_scene=3)
GRID = (96, 96)
SPLITS = {"train": 3, "val": 1, "test": 1}
SPC = 2
KW = dict(splits=SPLITS, grid=GRID, config=CFG, progress=False, scenes_per_chunk=SPC)
CHUNKS = ["train/chunk_00000.npz", "train/chunk_00001.npz", "val/chunk_00000.npz",
          "test/chunk_00000.npz"]


def all_files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


def temp_files(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.startswith(".tmp-")]


@pytest.fixture(scope="module")
def ref(tmp_path_factory) -> Path:
    """A complete reference dataset."""
    return dataset.generate(tmp_path_factory.mktemp("ref") / "ds", **KW)


_CHUNK_ARRAYS = dataset._chunk_arrays


class Counter:
    """Wraps dataset._chunk_arrays: counts generated chunks, optionally fails at one."""

    def __init__(self, monkeypatch, fail_at=None):
        self.calls = []
        self.fail_at = fail_at
        orig = _CHUNK_ARRAYS

        def wrapped(seeds, *a, **k):
            if self.fail_at is not None and len(self.calls) == self.fail_at:
                raise RuntimeError("simulated crash")
            self.calls.append(list(seeds))
            return orig(seeds, *a, **k)

        monkeypatch.setattr(dataset, "_chunk_arrays", wrapped)


# ------------------------------------------------------------------ layout & loading
def test_layout_manifest_and_roundtrip(ref):
    files = all_files(ref)
    assert sorted(files) == sorted(["manifest.json", "FORMAT.md"] + CHUNKS)
    assert not temp_files(ref)
    m = json.loads(files["manifest.json"])
    assert m["format"] == "crjax-dataset" and m["status"] == "complete"
    assert m["config"] == json.loads(json.dumps(CFG.to_dict()))
    assert WalkConfig.from_dict(m["config"]) == CFG
    assert m["grid"] == list(GRID) and m["walks_per_scene"] == 3 and m["steps"] == 30
    assert m["splits"]["train"]["scene_seeds"] == [0, 1, 2]
    assert m["splits"]["val"]["scene_seeds"] == [10_000_000]
    assert set(m["versions"]) >= {"crjax", "jax", "numpy"}
    assert sorted(m["files"]) == sorted(["FORMAT.md"] + CHUNKS)
    for rel, rec in m["files"].items():
        assert rec["sha256"] == dataset.sha256_file(ref / rel)
        assert rec["bytes"] == (ref / rel).stat().st_size
    assert dataset.verify(ref) == []
    assert "chunk_00000.npz" in files["FORMAT.md"].decode() and b"est_pose" in files["FORMAT.md"]

    tr = dataset.load_split(ref, "train", verify_checksums=True)
    assert tr["scene_seed"].tolist() == [0, 1, 2]
    assert tr["pose"].shape == (3, 3, 30, 3) and tr["pose"].dtype == np.float32
    assert tr["est_pose"].shape == (3, 3, 30, 3)
    assert tr["action"].shape == (3, 3, 30) and tr["action"].dtype == np.int8
    assert tr["collided"].dtype == bool and tr["final_pose"].shape == (3, 3, 3)
    assert tr["height"].shape == (3, 96, 96) and tr["height"].dtype == np.float32
    assert tr["material"].dtype == np.int8 and tr["origin"].shape == (3, 2)
    assert "rgb" not in tr and "depth" not in tr
    # the chunk files are plain npz, the split is their concatenation
    with np.load(ref / CHUNKS[1]) as z:
        np.testing.assert_array_equal(z["pose"], tr["pose"][2:])
    c0 = dataset.load_chunk(ref / CHUNKS[0])
    np.testing.assert_array_equal(c0["est_pose"], tr["est_pose"][:2])
    only = dataset.load_split(ref, "train", keys=["pose", "scene_seed"])
    assert sorted(only) == ["pose", "scene_seed"]

    with pytest.raises(DatasetError, match="no split"):
        dataset.load_split(ref, "nope")


def test_scenes_rebuild_exactly_and_walks_do_not_depend_on_batching(ref):
    from crjax.scene import procedural

    tr = dataset.load_split(ref, "train")
    scenes = dataset.scenes_from_chunk(tr)
    for i, seed in enumerate([0, 1, 2]):
        fresh = procedural.procedural_scene(seed, grid=GRID, agent_radius=CFG.agent.radius)
        got = index_scene(scenes, i)
        for f in ("height", "material", "obstacle_dist", "reachable", "cell", "origin",
                  "ceiling", "floor_clearance", "agent_radius"):
            np.testing.assert_array_equal(np.asarray(getattr(got, f)),
                                          np.asarray(getattr(fresh, f)), err_msg=f)
    # scene 2 was generated with padding, scenes 0 and 1 together; rerun them in another
    # grouping with the split's key: identical walks
    key = dataset.split_key(0, "train")
    mixed = stack_scenes([index_scene(scenes, 2), index_scene(scenes, 0)])
    traj = rollout(key, mixed, CFG, scene_ids=jnp.asarray([2, 0], jnp.int32))
    np.testing.assert_array_equal(np.asarray(traj.pose[0]), tr["pose"][2])
    np.testing.assert_array_equal(np.asarray(traj.pose[1]), tr["pose"][0])
    np.testing.assert_array_equal(np.asarray(traj.collided[1]), tr["collided"][0])
    # the split keys differ
    va = dataset.load_split(ref, "val")
    assert va["scene_seed"].tolist() == [10_000_000]
    assert not np.array_equal(jax.random.key_data(key),
                              jax.random.key_data(dataset.split_key(0, "val")))


# ------------------------------------------------------------------ determinism
def test_two_runs_give_identical_bytes(ref, tmp_path):
    other = dataset.generate(tmp_path / "again", **KW)
    assert all_files(other) == all_files(ref)


def test_npz_writer_is_byte_stable(tmp_path):
    arrays = {"a": np.arange(12, dtype=np.float32).reshape(3, 4), "s": np.float32(2.5),
              "b": np.array([True, False])}
    dataset.write_npz(tmp_path / "x.npz", arrays)
    first = (tmp_path / "x.npz").read_bytes()
    os.utime(tmp_path / "x.npz", (0, 0))
    dataset.write_npz(tmp_path / "x.npz", arrays)
    assert (tmp_path / "x.npz").read_bytes() == first
    with zipfile.ZipFile(tmp_path / "x.npz") as zf:
        assert [i.filename for i in zf.infolist()] == ["a.npy", "s.npy", "b.npy"]
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in zf.infolist())
    with np.load(tmp_path / "x.npz", allow_pickle=False) as z:
        assert z["s"].shape == () and z["s"] == 2.5
        np.testing.assert_array_equal(z["a"], arrays["a"])
    assert not temp_files(tmp_path)


# ------------------------------------------------------------------ resume
def test_resume_after_crash_redoes_only_missing_chunks(ref, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    crash = Counter(monkeypatch, fail_at=2)
    with pytest.raises(RuntimeError, match="simulated crash"):
        dataset.generate(out, **KW)
    assert len(crash.calls) == 2
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "incomplete" and len(m["files"]) == 3  # FORMAT.md + 2 chunks
    assert not temp_files(out)
    with pytest.raises(DatasetError, match="incomplete"):
        dataset.load_split(out, "train")
    done = {rel: (out / rel).stat().st_mtime_ns for rel in m["files"]}

    again = Counter(monkeypatch)
    dataset.generate(out, **KW)
    assert len(again.calls) == len(CHUNKS) - 2
    assert all((out / rel).stat().st_mtime_ns == t for rel, t in done.items())
    assert all_files(out) == all_files(ref)


def test_resume_regenerates_deleted_and_corrupt_chunks(ref, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    shutil.copytree(ref, out)
    (out / CHUNKS[1]).unlink()
    data = bytearray((out / CHUNKS[2]).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (out / CHUNKS[2]).write_bytes(bytes(data))
    (out / "train" / ".tmp-leftover.npz").write_bytes(b"partial")
    assert sorted(dataset.verify(out)) == sorted([CHUNKS[1], CHUNKS[2]])
    before = {rel: (out / rel).stat().st_mtime_ns for rel in (CHUNKS[0], CHUNKS[3])}

    count = Counter(monkeypatch)
    dataset.generate(out, **KW)
    assert sorted(count.calls) == [[2], [10_000_000]]
    assert all((out / rel).stat().st_mtime_ns == t for rel, t in before.items())
    assert not temp_files(out)
    assert all_files(out) == all_files(ref)

    # a complete dataset with the same arguments: nothing is redone
    count = Counter(monkeypatch)
    dataset.generate(out, **KW)
    assert count.calls == []


def test_kill9_mid_write_leaves_no_partial_file_and_resumes(ref, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    cache = Path(__file__).resolve().parents[1] / ".cache" / "jax"
    script = textwrap.dedent(f"""
        import os, signal
        import jax
        jax.config.update("jax_compilation_cache_dir", {str(cache)!r})
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        from crjax import atomic
        from crjax.datasets import dataset
        from crjax.config import WalkConfig
        orig = atomic.atomic_write
        n = [0]
        def atomic_npz(path, write):  # write_npz's atomic write (crjax.atomic)
            if path.suffix != ".npz":
                return orig(path, write)
            n[0] += 1
            if n[0] < 3:
                return orig(path, write)
            def half(f):  # the third chunk: die after writing its temp file
                write(f)
                f.flush()
                os.kill(os.getpid(), signal.SIGKILL)
            return orig(path, half)
        atomic.atomic_write = atomic_npz
        dataset.generate({str(out)!r}, splits={SPLITS!r}, grid={GRID!r},
                         config=WalkConfig(steps=30, walks_per_scene=3), progress=False,
                         scenes_per_chunk={SPC})
    """)
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                       timeout=300)
    assert r.returncode == -9, r.stderr.decode()[-2000:]
    temps = temp_files(out)
    assert len(temps) == 1  # the killed write, never under its final name
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "incomplete"
    present = [rel for rel in CHUNKS if (out / rel).exists()]
    assert present == CHUNKS[:2]
    for rel in present:  # whatever is under a final name is complete and recorded
        assert m["files"][rel]["sha256"] == dataset.sha256_file(out / rel)

    count = Counter(monkeypatch)
    dataset.generate(out, **KW)
    assert len(count.calls) == 2
    assert not temp_files(out)
    assert all_files(out) == all_files(ref)


# ------------------------------------------------------------------ refusals
def test_refuses_a_different_dataset_unless_forced(ref, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(ref, out)
    with pytest.raises(DatasetError, match=r"different configuration.*(seed|scene_seeds)"):
        dataset.generate(out, **dict(KW, splits={"train": 1}, seed=1))
    assert all_files(out) == all_files(ref)  # untouched
    dataset.generate(out, **dict(KW, splits={"train": 1}, seed=1), force=True)
    assert sorted(all_files(out)) == ["FORMAT.md", "manifest.json", "train/chunk_00000.npz"]
    assert not (out / "val").exists()
    m = dataset.load_manifest(out)
    assert m["status"] == "complete" and m["seed"] == 1 and list(m["splits"]) == ["train"]
    tr = dataset.load_split(out, "train")
    assert tr["scene_seed"].tolist() == [0]
    assert not np.array_equal(tr["pose"][0], dataset.load_split(ref, "train")["pose"][0])


def test_refusal_names_exactly_the_fields_that_differ(ref, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(ref, out)
    with pytest.raises(DatasetError, match=r"differs in: config\.steps\)") as e:
        dataset.generate(out, **dict(KW, config=WalkConfig(steps=31, walks_per_scene=3)))
    assert "probs" not in str(e.value)


def test_another_simulator_version_is_a_different_dataset(ref, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    shutil.copytree(ref, out)
    monkeypatch.setattr(dataset, "SIMULATOR_VERSION", dataset.SIMULATOR_VERSION + 1)
    with pytest.raises(DatasetError, match=r"different configuration.*simulator"):
        dataset.generate(out, **KW)
    assert all_files(out) == all_files(ref)


def test_a_dataset_from_before_simulator_versions_is_still_the_same(ref, tmp_path):
    """A manifest naming version 1's source hash (`code`, no `simulator`) resumes as it
    is, fingerprint kept; an unknown hash is another simulator."""
    out = tmp_path / "ds"
    shutil.copytree(ref, out)
    m = json.loads((out / "manifest.json").read_text())
    old_fp = "f" * 64  # what the legacy formula gave: runs trained on it name it
    m.pop("simulator")
    m.update(code=next(iter(dataset.LEGACY_CODE)), fingerprint=old_fp)
    (out / "manifest.json").write_text(json.dumps(m))
    dataset.generate(out, **KW)
    assert dataset.load_manifest(out)["fingerprint"] == old_fp
    assert dataset.verify(out) == []
    m["code"] = "0" * 64
    (out / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match=r"different configuration.*simulator"):
        dataset.generate(out, **KW)


def test_refuses_a_foreign_nonempty_directory(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(DatasetError, match="not empty and not a crjax dataset"):
        dataset.generate(out, **dict(KW, splits={"train": 1}))
    assert sorted(all_files(out)) == ["notes.txt"]
    dataset.generate(out, **dict(KW, splits={"train": 1}), force=True)
    assert (out / "notes.txt").read_text() == "keep me"
    assert dataset.load_manifest(out)["status"] == "complete"
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(DatasetError, match="not a directory"):
        dataset.generate(f, **KW)


@pytest.mark.parametrize("kw, match", [
    (dict(splits={"train": -1}), r"split 'train': scene count must be >= 0, got -1"),
    (dict(splits={"training": 2}), r"unknown split 'training'"),
    (dict(splits={"train": 1.5}), r"scene count must be an integer"),
    (dict(splits={"train": 0, "val": 0}), r"no scenes"),
    (dict(grid=(10, 10)), r"grid 10x10 is too small"),
    (dict(grid=(96,)), r"grid must be an integer or a pair"),
    (dict(grid="big"), r"grid must be an integer or a pair"),
    (dict(cell=0.0), r"cell must be a positive"),
    (dict(seed=-1), r"seed must be an integer"),
    (dict(scenes_per_chunk=0), r"scenes_per_chunk must be a positive integer"),
    (dict(config={"steps": 3}), r"config must be a crjax.config.WalkConfig"),
])
def test_invalid_arguments_name_the_problem(tmp_path, kw, match):
    with pytest.raises(DatasetError, match=match):
        dataset.generate(tmp_path / "ds", **dict(KW, **kw))
    assert not (tmp_path / "ds").exists()


# ------------------------------------------------------------------ images
def test_images_are_stored_and_rerender_exactly(tmp_path):
    out = dataset.generate(tmp_path / "img", **dict(KW, splits={"val": 1}), images=True)
    m = dataset.load_manifest(out)
    assert m["images"] is True and m["config"]["render"] is True
    c = dataset.load_split(out, "val")
    cam = CFG.camera
    assert c["rgb"].shape == (1, 3, 30, cam.height, cam.width, 3) and c["rgb"].dtype == np.uint8
    assert c["depth"].shape == (1, 3, 30, cam.height, cam.width)
    assert c["depth"].dtype == np.float16
    assert c["rgb"].std() > 5  # not blank
    scene = dataset.scene_from_arrays(c, 0)
    rgb, depth = dataset.render_walks(scene, c["pose"][0], cam)
    np.testing.assert_array_equal(rgb, c["rgb"][0])
    np.testing.assert_array_equal(depth.astype(np.float16), c["depth"][0])
    # the walks are the same as without images
    plain = dataset.generate(tmp_path / "plain", **dict(KW, splits={"val": 1}))
    np.testing.assert_array_equal(dataset.load_split(plain, "val")["pose"], c["pose"])


def test_save_and_load_scene(tmp_path):
    from crjax.scene import procedural

    tr_scene = procedural.procedural_scene(3, grid=GRID)
    dataset.save_scene(tr_scene, tmp_path / "s.npz")
    back = dataset.load_scene(tmp_path / "s.npz")
    for f in ("height", "material", "obstacle_dist", "reachable", "cell", "origin"):
        np.testing.assert_array_equal(np.asarray(getattr(back, f)),
                                      np.asarray(getattr(tr_scene, f)))
