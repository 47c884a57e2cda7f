"""Random-walk datasets on disk (`crjax data`): generation, resumption and loading (the
readers are in `crjax.datasets.reading`, re-exported here).

    from crjax.datasets import dataset
    path = dataset.generate("data/crjax")                # the paper's 360/35/35 scenes
    train = dataset.load_split(path, "train")        # dict of NumPy arrays
    scenes = dataset.scenes_from_chunk(train)         # stacked `Scene`, rebuilt exactly

Generation is deterministic (the same arguments give byte-identical files), atomic
(every file is written under a temporary name in its own directory and `os.replace`d,
so no partial file is ever visible under its final name) and resumable (a re-run with
the same arguments keeps every chunk whose SHA-256 matches the manifest and redoes the
rest, e.g. after `kill -9`).

<!-- FORMAT -->
## Layout

    <dataset>/
      manifest.json          JSON; written first (status "incomplete"), final at the end
      FORMAT.md              this description
      train/chunk_00000.npz  scenes [0, C) of the split, C = scenes_per_chunk
      train/chunk_00001.npz  scenes [C, 2C) ...
      val/...  test/...

Everything is readable with NumPy alone: `json.load` the manifest and
`np.load(chunk, allow_pickle=False)` each chunk (a standard `.npz`, a zip archive of
`.npy` files, deflate-compressed, with fixed timestamps so identical data gives
identical bytes).

## manifest.json

- `format` = "crjax-dataset", `format_version` (int), `status` ("incomplete" while being
  written, "complete" when every chunk is present and verified).
- `fingerprint`: SHA-256 of the canonical JSON of everything that determines the
  content (`format_version`, `simulator`, `config`, `seed`, `homes`, `grid`, `cell`,
  `max_dist`, the scene seeds of every split, `images`, `depth_dtype`,
  `scenes_per_chunk`). A re-run with the same fingerprint resumes; a different one is
  refused unless forced.
- `simulator`: the version of what decides the content (`crjax.datasets.dataset.SIMULATOR_VERSION`:
  config, noise, dynamics, walk, scene core and procedural generator, the noise-model
  numbers, the renderer with images), so chunks made by a simulator that behaves
  differently are never mixed. Datasets written before it existed hold `code` instead,
  a SHA-256 of those modules' source; one whose hash is a known version's
  (`LEGACY_CODE`) is that version's and keeps its fingerprint.
- `config`: the full `crjax.config.WalkConfig` as a dict (`WalkConfig.from_dict`
  rebuilds it); `config.render` records whether images were stored.
- `homes`: the procedural home preset (`crjax.scene.procedural.PRESETS`; datasets
  written before presets existed hold the "compact" homes and have no such field).
- `seed`, `grid` [H, W], `cell` (m), `max_dist` (m, the clip of the distance fields),
  `walks_per_scene` N, `steps` T, `images`, `depth_dtype`, `scenes_per_chunk`.
- `splits`: per split `num_scenes`, `scene_seeds` (procedural seeds, in order) and
  `chunks`: a list of {`file`, `first`, `count`} (scene indices within the split).
  A dataset with scenes of its own (`crjax data --scenes SOURCE`) has all three splits,
  and in each `scenes`: a record per imported scene, after the procedural ones, sorted
  by name: `name`, `file` (the source file's path when written), `sha256` (of that
  file), `settings` (the import settings: up_axis, cell, level, scale, subcells; empty
  for a scene .npz), `id` (its walk id) and `footprint` [H, W] (cells before padding).
  The fingerprint then also covers the `scenes` (name, sha256, settings per split) and
  `importer`, the importer's version (`crjax.datasets.own_scenes.IMPORTER_VERSION`; datasets
  from before it hold a SHA-256 of its source, `LEGACY_IMPORTER`), which the manifest
  holds too, with `scene_source` (where they were read from).
- `walk_keys`: how the walks' keys are derived (see below).
- `versions`: crjax, jax, jaxlib, numpy, python used to write the dataset.
- `files`: {relative path: {`sha256`, `bytes`}} for every chunk and FORMAT.md.

## Chunk arrays (S = scenes in the chunk, N = walks, T = steps, H x W = grid)

| name | shape | dtype | meaning |
|---|---|---|---|
| scene_seed | (S,) | int64 | procedural seed (`crjax.scene.procedural`); imported: its walk id |
| height | (S, H, W) | float32 | occupied height per cell (m), 0 = open floor, border sealed |
| material | (S, H, W) | int8 | material id (`crjax.scene.materials`) |
| cell | (S,) | float32 | cell size (m) |
| origin | (S, 2) | float32 | world (x, y) of the grid's lower corner (m) |
| ceiling | (S,) | float32 | ceiling height (m) |
| floor_clearance | (S,) | float32 | obstacles are cells taller than this (m) |
| agent_radius | (S,) | float32 | radius the start cells were computed for (m) |
| max_dist | (S,) | float32 | clip of the distance field (m) |
| pose | (S, N, T, 3) | float32 | true (x, y, yaw) at the start of each step (m, rad) |
| est_pose | (S, N, T, 3) | float32 | dead-reckoned estimate of the same |
| action | (S, N, T) | int8 | 0 forward, 1 left, 2 right, 3 turn around |
| collided | (S, N, T) | bool | the step's motion was stopped by an obstacle |
| final_pose | (S, N, 3) | float32 | true pose after the last step |
| final_est_pose | (S, N, 3) | float32 | estimated pose after the last step |
| rgb | (S, N, T, h, w, 3) | uint8 | only with images: the frame seen at `pose` |
| depth | (S, N, T, h, w) | float16 | only with images: z-depth (m) |
| scene_name | (S,) | unicode | only with own scenes: its name ("procedural-SEED" if generated) |
| obstacle_dist | (S, 2H+1, 2W+1) | float32 | only with own scenes: the collision field (m) |

The scene's distance field and start cells are not stored: `make_scene(height,
material, cell=..., origin=..., ceiling=..., floor_clearance=..., agent_radius=...,
max_dist=...)` recomputes them exactly and deterministically
(`crjax.datasets.dataset.scenes_from_chunk`); an imported scene's collision field
(`crjax.scene.collision`) comes from finer cells than its heightfield, so it is stored
(`obstacle_dist`) and replaces the recomputed one, and its start cells are recomputed
from it. Images (h x w from `config.camera`) are rendered by
`crjax.render.make_renderer(config.camera)`, jitted and vmapped over the T poses of
one walk; `crjax.datasets.dataset.render_walks(scene, pose, camera)` re-renders them exactly
from scene + pose, so storing them is optional (they dominate the size: about
T x h x w x 5 bytes per walk).

## Walks

Walk w of the scene with seed s in split `split` uses the key
`fold_in(fold_in(split_key, s), w)` with `split_key = fold_in(jax.random.key(seed),
zlib.crc32(split.encode()))` (`crjax.sim.walk.walk_keys`), so a scene's walks do not depend
on chunking, on the other scenes or on the number of scenes in the split. An imported
scene's s is its walk id, 2**30 + (the first 8 bytes of the SHA-256 of its name, big
endian) mod 2**30: above every procedural seed, and a function of the name alone.
<!-- /FORMAT -->
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys
import zlib
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from crjax import cluster
from crjax.atomic import atomic_write as _atomic_write
from crjax.atomic import sha256_file, write_npz  # noqa: F401 (sha256_file re-exported)
from crjax.config import WalkConfig
from crjax.datasets.manifest import (  # noqa: F401 (the manifest's names, re-exported)
    DEPTH_DTYPE,
    FORMAT_FILE,
    FORMAT_NAME,
    FORMAT_VERSION,
    LEGACY_CODE,
    LEGACY_HOMES,
    MANIFEST,
    SPLIT_NAMES,
    DatasetError,
    fingerprint,
    load_manifest,
    own_records,
    read_manifest,
    split_counts,
)
from crjax.datasets.plan import DEFAULT_SPLITS, PAPER_SPLITS, Plan, check_grid, claim, make_plan  # noqa: F401
from crjax.datasets.reading import load_chunk, load_split, scenes_from_chunk, verify  # noqa: F401
from crjax.scene.core import DEFAULT_MAX_DIST, Scene, stack_scenes
from crjax.scene.files import (  # noqa: F401
    COLLISION_KEY,
    INFO_KEY,
    load_scene,
    load_scene_info,
    save_scene,
    scene_arrays,
    scene_from_arrays,
)

DEFAULT_CELL = 0.05
DEFAULT_HOMES = "gibson"  # == crjax.scene.procedural.DEFAULT_HOMES

SCENE_KEYS = ("scene_seed", "height", "material", "cell", "origin", "ceiling",
              "floor_clearance", "agent_radius", "max_dist")
TRAJ_KEYS = ("pose", "est_pose", "action", "collided", "final_pose", "final_est_pose")
IMAGE_KEYS = ("rgb", "depth")


# ------------------------------------------------------------------ file writing
# (atomic writes and `write_npz` live in crjax.atomic, shared with scene files, plots,
# scene export and the bench)
def _write_text(path: Path, text: str) -> None:
    _atomic_write(path, lambda f: f.write(text.encode("utf-8")))


def _json_text(obj: Any) -> str:
    return json.dumps(obj, indent=1, sort_keys=True) + "\n"


# ------------------------------------------------------------------ rendering
def render_walks(scene: Scene, pose: Any, camera) -> tuple[np.ndarray, np.ndarray]:
    """RGB (N, T, h, w, 3) uint8 and depth (N, T, h, w) float32 for poses (N, T, 3) (or
    (T, 3)) in one unbatched scene: exactly the images a dataset stores (depth there is
    `depth.astype(float16)`). One jitted call per walk of T poses."""
    import jax.numpy as jnp

    pose = np.asarray(pose, np.float32)
    single = pose.ndim == 2
    if single:
        pose = pose[None]
    from crjax.render import jitted_renderer

    fn = jitted_renderer(camera, batched=True, fields=("rgb", "depth"))
    rgbs, depths = [], []
    for p in pose:
        rgb, depth = fn(scene, jnp.asarray(p))
        rgbs.append(np.asarray(rgb))
        depths.append(np.asarray(depth))
    rgb, depth = np.stack(rgbs), np.stack(depths)
    return (rgb[0], depth[0]) if single else (rgb, depth)


# ------------------------------------------------------------------ walks and versions
def split_key(seed: int, split: str):
    """The base key of a split's walks: fold_in(key(seed), crc32(split name))."""
    import jax

    return jax.random.fold_in(jax.random.key(seed), zlib.crc32(split.encode()))


# The simulator's version: what the modules that decide a dataset's bytes do (config,
# noise, dynamics, walk, scene core and procedural generator, the noise-model numbers;
# the renderer for images). Bump it when they produce other bytes: tests/test_golden.py
# holds the checksums of a small rollout and frame for each version and fails when the
# behaviour changes without a bump. A docstring or a refactor leaves it (and every
# dataset) as it is. (Datasets from before it: `LEGACY_CODE`, crjax.datasets.manifest.)
SIMULATOR_VERSION = 1


def _format_text(manifest: Mapping) -> str:
    doc = __doc__ or ""
    body = doc.split("<!-- FORMAT -->", 1)[-1].split("<!-- /FORMAT -->", 1)[0].strip()
    counts = split_counts(manifest)
    g = manifest["grid"]
    homes = manifest.get("homes", LEGACY_HOMES)
    made = (f"procedural homes {homes!r}" if homes else "no procedural homes") + (
        f" and scenes imported from {manifest['scene_source']}" if "importer" in manifest
        else "")
    head = (f"# crjax random-walk dataset (format {FORMAT_NAME} v{FORMAT_VERSION})\n\n"
            f"Scenes per split: {counts}, {made}. Grid {g[0]} x {g[1]} cells of "
            f"{manifest['cell']} m; "
            f"{manifest['walks_per_scene']} walks of {manifest['steps']} steps per scene; "
            f"images: {'yes' if manifest['images'] else 'no'}; "
            f"{manifest['scenes_per_chunk']} scenes per chunk.\n"
            f"Written by `crjax.datasets.dataset.generate` (`crjax data`).\n\n")
    return head + body + "\n"


# ------------------------------------------------------------------ generation
def _make_scene(seed: int, grid: tuple[int, int], cell: float, radius: float,
                homes: str) -> Scene:
    """The procedural scene of `seed` (module-level so tests can substitute it)."""
    from crjax.scene import procedural

    return procedural.procedural_scene(int(seed), grid=grid, cell=cell, agent_radius=radius,
                                       max_dist=DEFAULT_MAX_DIST, homes=homes)


def _members(info: Mapping) -> list:
    """The scenes of a manifest split in order: procedural seeds, then imported names."""
    return list(info["scene_seeds"]) + [r["name"] for r in info.get("scenes", [])]


def _chunk_scenes(members: list, grid, cell, radius, homes, own):
    """(scenes, walk ids, names) of a chunk's members (seeds or imported names)."""
    from crjax.datasets.own_scenes import scene_id

    scenes, ids, names = [], [], []
    for m in members:
        if isinstance(m, str):
            scenes.append(own.fitted(m, grid))
            ids.append(scene_id(m))
            names.append(m)
        else:
            scenes.append(_make_scene(m, grid, cell, radius, homes))
            ids.append(int(m))
            names.append(f"procedural-{int(m)}")
    return scenes, ids, names


def _chunk_arrays(members: list, key, config: WalkConfig, grid, cell, scenes_per_chunk,
                  images: bool, homes: str, own=None) -> dict[str, np.ndarray]:
    """The arrays of one chunk. own: the `dataset_scenes.OwnScenes` of a dataset with
    scenes of its own, whose chunks also hold `scene_name` and the collision field."""
    import jax
    import jax.numpy as jnp

    from crjax.sim.walk import rollout

    scenes, ids, names = _chunk_scenes(members, grid, cell, config.agent.radius, homes, own)
    per = [scene_arrays(sc) for sc in scenes]
    arrays: dict[str, np.ndarray] = {"scene_seed": np.asarray(ids, np.int64)}
    for k in SCENE_KEYS[1:]:
        arrays[k] = np.stack([p[k] for p in per])
    if own is not None:
        arrays["scene_name"] = np.asarray(names, str)
        arrays[COLLISION_KEY] = np.stack([np.asarray(sc.obstacle_dist, np.float32)
                                          for sc in scenes])
    # pad to a fixed number of scenes so every chunk reuses one compiled rollout; walks
    # depend only on (key, scene id, walk id), so the padding does not change them
    n = len(members)
    pad = scenes_per_chunk - n
    stacked = stack_scenes(scenes + [scenes[-1]] * pad)
    traj = rollout(key, stacked, dataclasses.replace(config, render=False),
                   scene_ids=jnp.asarray(ids + [ids[-1]] * pad, jnp.int32))
    traj = jax.device_get(traj)
    arrays["pose"] = np.asarray(traj.pose[:n], np.float32)
    arrays["est_pose"] = np.asarray(traj.est_pose[:n], np.float32)
    arrays["action"] = np.asarray(traj.action[:n]).astype(np.int8)
    arrays["collided"] = np.asarray(traj.collided[:n]).astype(bool)
    arrays["final_pose"] = np.asarray(traj.final_pose[:n], np.float32)
    arrays["final_est_pose"] = np.asarray(traj.final_est_pose[:n], np.float32)
    if images:
        rgbs, depths = [], []
        for i, sc in enumerate(scenes):
            rgb, depth = render_walks(sc, arrays["pose"][i], config.camera)
            rgbs.append(rgb)
            depths.append(depth.astype(DEPTH_DTYPE))
        arrays["rgb"] = np.stack(rgbs)
        arrays["depth"] = np.stack(depths)
    return arrays


def generate(out_dir: str | os.PathLike, *, splits: Mapping[str, int] | None = None,
             grid: int | tuple[int, int] | None = None, cell: float = DEFAULT_CELL,
             config: WalkConfig = WalkConfig(), seed: int = 0, images: bool = False,
             force: bool = False, progress: bool = True, scenes_per_chunk: int = 8,
             homes: str = DEFAULT_HOMES, scenes: str | os.PathLike | None = None,
             val_frac: float = 0.1, test_frac: float = 0.1) -> Path:
    """Generate (or resume, or verify) a random-walk dataset in `out_dir`; returns its path.

    splits: {"train": n, "val": n, "test": n} procedural scene counts (default
    `DEFAULT_SPLITS`, the paper's 360/35/35, or none with `scenes`; omitted splits are
    absent). Scene i of a split is the procedural home `split_seeds(split, n)[i]` of
    preset `homes` (`crjax.scene.procedural.PRESETS`: 'gibson', the default, or
    'compact') on a `grid` of `cell` m cells (default: the preset's grid,
    `HomeStyle.grid`: 288 x 288 for gibson, 256 x 256 for compact), built for
    `config.agent.radius`. config: the walks (default 10 walks of 500 steps per scene).
    seed: base of the walk keys. images: also store RGB-D frames for every step
    (rendered from scene + pose; large). scenes_per_chunk: scenes per `.npz` file.

    scenes: a folder of meshes and scene files or a list file (`crjax.scene.sources`):
    scenes of the user's own, after the procedural ones of each split, each in its
    split or one from its name (`val_frac`, `test_frac`); all three splits exist. The
    grid is then `grid`, or the preset's with procedural scenes, or the largest
    footprint; a scene that does not fit is refused, named with the grid it needs
    (`crjax.datasets.own_scenes`).

    If `out_dir` already holds a dataset with the same fingerprint, verified chunks are
    kept and missing or corrupt ones regenerated. A dataset with a different fingerprint
    (another configuration, or a scene file changed since), or a non-empty directory
    that is not a crjax dataset, raises `DatasetError` unless `force` (then the old
    dataset's files are removed; in a foreign directory nothing but files named like a
    dataset's is touched). Raises `DatasetError`/`ConfigError`/`SceneError` naming the
    problem for invalid arguments.

    In a multi-process run (`crjax.cluster.join`) every process calls this with the same
    arguments: process 0 claims `out_dir`, each process writes every P-th chunk, and
    process 0 checks the others' files against their SHA-256 and writes the final
    manifest; the files are byte-identical to a one-process run's.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out} exists and is not a directory")
    args = dict(splits=splits, grid=grid, cell=cell, config=config, seed=seed, images=images,
                scenes_per_chunk=scenes_per_chunk, homes=homes, scenes=scenes,
                val_frac=val_frac, test_frac=test_frac)
    try:
        return _generate(out, args, force, progress)
    except Exception as e:
        if not cluster.lost_peer(e):
            raise
        raise DatasetError(cluster.lost_message(e, "the chunks written so far are kept")
                           ) from None


def _generate(out: Path, args: dict, force: bool, progress: bool) -> Path:
    """`generate` on every process of the run: process 0 claims the directory and writes
    the manifest, each process writes its share of the chunks (`_write_chunks`), and
    process 0 verifies the others' and marks the dataset complete."""
    old = read_manifest(out) if out.is_dir() else None
    plan = make_plan(**args, old=old, progress=progress and cluster.is_main(),
                     simulator=SIMULATOR_VERSION)
    cluster.barrier("crjax-data-plan")  # every process has read the old manifest
    manifest = cluster.on_main(lambda: _start(out, claim(out, old, plan, fingerprint(plan.spec),
                                                         force)), DatasetError)
    if manifest is None:  # another process: the manifest process 0 has just written
        manifest = load_manifest(out)
    mine = _write_chunks(out, manifest, plan, progress)
    every = _gathered(mine, manifest)
    cluster.on_main(lambda: _complete(out, manifest, every, mine), DatasetError)
    return out


def _save_manifest(out: Path, manifest: dict) -> None:
    manifest["files"] = dict(sorted(manifest["files"].items()))
    _write_text(out / MANIFEST, _json_text(manifest))


def _file_record(path: Path) -> dict:
    return {"sha256": sha256_file(path), "bytes": path.stat().st_size}


def _kept(out: Path, manifest: Mapping, rel: str) -> bool:
    """Whether `rel` is recorded in the manifest and the file matches its record."""
    rec = manifest["files"].get(rel)
    p = out / rel
    return bool(rec) and p.is_file() and p.stat().st_size == rec.get("bytes") \
        and sha256_file(p) == rec.get("sha256")


def _chunk_files(manifest: Mapping) -> list[str]:
    return [c["file"] for k in SPLIT_NAMES if k in manifest["splits"]
            for c in manifest["splits"][k]["chunks"]]


def _start(out: Path, manifest: dict) -> dict:
    """Save the claimed manifest ("incomplete", holding only the records of this
    dataset's files) and FORMAT.md; returns the manifest."""
    # records of files written earlier stay in the manifest until they fail verification,
    # so a crash during verification or generation never forgets a finished chunk
    expected = {FORMAT_FILE} | set(_chunk_files(manifest))
    manifest["files"] = {k: v for k, v in manifest.get("files", {}).items() if k in expected}
    _save_manifest(out, manifest)  # first: claims the directory, status "incomplete"
    if not _kept(out, manifest, FORMAT_FILE):
        manifest["files"].pop(FORMAT_FILE, None)
        _write_text(out / FORMAT_FILE, _format_text(manifest))
        manifest["files"][FORMAT_FILE] = _file_record(out / FORMAT_FILE)
        _save_manifest(out, manifest)
    return manifest


def _write_chunks(out: Path, manifest: dict, plan: Plan, progress: bool) -> dict[str, dict]:
    """Write this process's chunks (chunk j of all splits in order is process j mod the
    process count's) that are not already there and verified; returns {file: record} of
    all of them. Process 0 saves the manifest after each chunk it writes."""
    from tqdm.auto import tqdm

    spec, main, me, count = plan.spec, cluster.is_main(), cluster.process_index(), \
        cluster.process_count()
    grid = tuple(spec["grid"])
    jobs = [(name, c) for name in SPLIT_NAMES if name in manifest["splits"]
            for c in manifest["splits"][name]["chunks"]]
    jobs = jobs[me::count]
    mine: dict[str, dict] = {}
    desc = "crjax data" + (f" (process {me} of {count})" if count > 1 else "")
    with tqdm(total=sum(c["count"] for _, c in jobs), unit="scene", desc=desc,
              disable=not (progress and main), file=sys.stderr, dynamic_ncols=True) as bar:
        keys: dict[str, Any] = {}
        for name, c in jobs:
            rel = c["file"]
            bar.set_postfix_str(f"{name} {rel.rsplit('/', 1)[-1]}")
            if _kept(out, manifest, rel):
                mine[rel] = manifest["files"][rel]
                bar.update(c["count"])
                continue
            if main:
                manifest["files"].pop(rel, None)
            if name not in keys:
                keys[name] = split_key(spec["seed"], name)
            members = _members(manifest["splits"][name])
            arrays = _chunk_arrays(members[c["first"]:c["first"] + c["count"]], keys[name],
                                   plan.config, grid, spec["cell"], spec["scenes_per_chunk"],
                                   spec["images"], spec["homes"], plan.own)
            write_npz(out / rel, arrays)
            mine[rel] = _file_record(out / rel)
            if main:
                manifest["files"][rel] = mine[rel]
                _save_manifest(out, manifest)
            bar.update(c["count"])
    return mine


def _gathered(mine: dict[str, dict], manifest: Mapping) -> dict[str, dict]:
    """{file: record} of every chunk, from the processes that wrote them (one process:
    `mine`). Each process's SHA-256 and size of its own files reach process 0 as
    (chunks, 40) bytes: 32 of digest, 8 of size."""
    files = _chunk_files(manifest)
    if cluster.process_count() == 1:
        return mine
    import numpy as np

    rows = np.zeros((len(files), 40), np.uint8)
    for j, rel in enumerate(files):
        if rel in mine:
            rows[j, :32] = np.frombuffer(bytes.fromhex(mine[rel]["sha256"]), np.uint8)
            rows[j, 32:] = np.frombuffer(int(mine[rel]["bytes"]).to_bytes(8, "little"),
                                         np.uint8)
    every = cluster.gather(rows).max(axis=0)  # each row is nonzero on one process only
    return {rel: {"sha256": bytes(every[j, :32].tolist()).hex(),
                  "bytes": int.from_bytes(bytes(every[j, 32:].tolist()), "little")}
            for j, rel in enumerate(files)}


def _complete(out: Path, manifest: dict, records: Mapping[str, dict],
              own: Mapping[str, dict]) -> None:
    """Verify every chunk another process wrote against its record (on the file system
    process 0 sees; process 0's `own` chunks were verified as it wrote or kept them) and
    mark the dataset complete."""
    for rel in _chunk_files(manifest):
        rec = records.get(rel)
        p = out / rel
        if rec is None or (rel not in own and (not p.is_file() or _file_record(p) != rec)):
            raise DatasetError(f"{p} is missing or differs from what its process wrote "
                               f"(is {out} on a file system every process shares?); run the "
                               f"same command again to redo it")
        manifest["files"][rel] = dict(rec)
    manifest["status"] = "complete"
    _save_manifest(out, manifest)
