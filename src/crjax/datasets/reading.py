"""Reading a random-walk dataset of `crjax.datasets.dataset` (its layout is in that
module's docstring and each dataset's FORMAT.md): one chunk (`load_chunk`), a whole
split (`load_split`), the scenes of a chunk (`scenes_from_chunk`) and the files that
fail their checksum (`verify`). `crjax.datasets.dataset` re-exports these names."""
from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from crjax.atomic import sha256_file
from crjax.datasets.manifest import FORMAT_FILE, DatasetError, load_manifest
from crjax.scene.core import Scene, stack_scenes
from crjax.scene.files import scene_from_arrays


def scenes_from_chunk(chunk: Mapping[str, Any]) -> Scene:
    """A stacked `Scene` (S, ...) from a chunk (or a `load_split` dict)."""
    s = np.asarray(chunk["height"]).shape[0]
    if s == 0:
        raise DatasetError("the chunk holds no scenes")
    return stack_scenes([scene_from_arrays(chunk, i) for i in range(s)])


def load_chunk(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """All arrays of one chunk file as a dict of NumPy arrays."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise DatasetError(f"cannot read chunk {path}: {e}") from None


def _intact(p: Path, rec: Mapping | None) -> bool:
    """Whether the file `p` exists and has the SHA-256 of its manifest record `rec`."""
    return rec is not None and p.is_file() and sha256_file(p) == rec["sha256"]


def verify(path: str | os.PathLike) -> list[str]:
    """Relative paths of the dataset's files that are missing or fail their checksum."""
    out = Path(path)
    m = load_manifest(out)
    expected = {c["file"] for s in m["splits"].values() for c in s["chunks"]} | {FORMAT_FILE}
    return [rel for rel in sorted(expected) if not _intact(out / rel, m["files"].get(rel))]


def _empty_split(m: Mapping) -> dict[str, np.ndarray]:
    h, w = m["grid"]
    n, t = m["walks_per_scene"], m["steps"]
    a = {"scene_seed": np.zeros((0,), np.int64), "height": np.zeros((0, h, w), np.float32),
         "material": np.zeros((0, h, w), np.int8), "origin": np.zeros((0, 2), np.float32),
         "pose": np.zeros((0, n, t, 3), np.float32), "est_pose": np.zeros((0, n, t, 3), np.float32),
         "action": np.zeros((0, n, t), np.int8), "collided": np.zeros((0, n, t), bool),
         "final_pose": np.zeros((0, n, 3), np.float32),
         "final_est_pose": np.zeros((0, n, 3), np.float32)}
    for k in ("cell", "ceiling", "floor_clearance", "agent_radius", "max_dist"):
        a[k] = np.zeros((0,), np.float32)
    if m.get("images"):
        cam = m["config"]["camera"]
        a["rgb"] = np.zeros((0, n, t, cam["height"], cam["width"], 3), np.uint8)
        a["depth"] = np.zeros((0, n, t, cam["height"], cam["width"]), m["depth_dtype"])
    return a


def load_split(path: str | os.PathLike, split: str, *, verify_checksums: bool = False,
               keys: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """All chunks of `split`, concatenated along the scene axis (dict of NumPy arrays).

    keys: load only these arrays (e.g. skip "rgb"). verify_checksums: check each chunk's
    SHA-256 against the manifest first. Raises `DatasetError` for an unknown split or an
    incomplete dataset.
    """
    out = Path(path)
    m = load_manifest(out)
    if m.get("status") != "complete":
        raise DatasetError(f"{out}: dataset is incomplete (status {m.get('status')!r}); "
                           f"re-run the generation to finish it")
    if split not in m["splits"]:
        raise DatasetError(f"{out}: no split {split!r}; the dataset has "
                           f"{', '.join(m['splits']) or 'no splits'}")
    info = m["splits"][split]
    if not info["chunks"]:
        a = _empty_split(m)
        return {k: v for k, v in a.items() if keys is None or k in set(keys)}
    parts = []
    for c in info["chunks"]:
        p = out / c["file"]
        if verify_checksums and not _intact(p, m["files"].get(c["file"])):
            raise DatasetError(f"{p}: checksum mismatch or missing file; re-run the "
                               f"generation to repair the dataset")
        chunk = load_chunk(p)
        if keys is not None:
            chunk = {k: chunk[k] for k in keys if k in chunk}
        parts.append(chunk)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
