"""A dataset's manifest (`manifest.json`, laid out in `crjax.datasets.dataset`'s FORMAT):
what decides the content (`content_spec`) and its `fingerprint`, the manifest written
for a new dataset and read back, the identity of datasets written by older crjax (source
hashes instead of a simulator version, no home preset, an importer hash), and the files
a manifest names in its directory."""
from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from crjax.atomic import TMP_PREFIX
from crjax.config import WalkConfig
from crjax.scene.core import DEFAULT_MAX_DIST

FORMAT_NAME = "crjax-dataset"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
FORMAT_FILE = "FORMAT.md"
SPLIT_NAMES = ("train", "val", "test")  # == crjax.scene.procedural.SPLITS
DEPTH_DTYPE = "float16"
LEGACY_HOMES = "compact"  # the homes of datasets whose manifest names no preset
# datasets written before the simulator version existed name a SHA-256 of its modules'
# source instead (`code`): the hashes of version 1's sources, without and with the renderer
LEGACY_CODE = {"91a14988edfd557f44d90e14e9884e003bd7c5fac16de8f49188f7f645d84777": 1,
               "4f607a31a913d1a09d21251610f5152294a5f958cd58955185d4aaaac054f0bf": 1}


class DatasetError(ValueError):
    """An invalid dataset request or an unusable dataset directory; names the problem."""


def versions() -> dict[str, str]:
    """The versions of crjax, jax, jaxlib, numpy and python writing a dataset."""
    import jax
    import jaxlib

    from crjax import __version__

    return {"crjax": __version__, "jax": jax.__version__, "jaxlib": jaxlib.__version__,
            "numpy": np.__version__,
            "python": ".".join(str(v) for v in sys.version_info[:3])}


def chunk_name(split: str, i: int) -> str:
    return f"{split}/chunk_{i:05d}.npz"


# ------------------------------------------------------------------ content identity
def content_spec(config, seed, grid, cell, seeds, images, scenes_per_chunk, homes,
                 simulator, own: Mapping[str, list] | None = None) -> dict:
    """What decides the content (simulator: `crjax.datasets.dataset.SIMULATOR_VERSION`).
    own: {split: [`own_scenes.identity`]} of a dataset with scenes of its own (the keys
    `scenes` and `importer` exist only then, so procedural datasets keep the
    fingerprints they always had)."""
    spec = {"format_version": FORMAT_VERSION, "simulator": simulator,
            "config": config.to_dict(), "seed": seed, "homes": homes,
            "grid": list(grid), "cell": cell, "max_dist": DEFAULT_MAX_DIST,
            "scene_seeds": seeds, "images": images,
            "depth_dtype": DEPTH_DTYPE if images else None,
            "scenes_per_chunk": scenes_per_chunk}
    if own is not None:
        from crjax.datasets.own_scenes import IMPORTER_VERSION

        spec["scenes"] = {k: list(v) for k, v in own.items()}
        spec["importer"] = IMPORTER_VERSION
    return spec


def fingerprint(spec: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True, separators=(",", ":"))
                          .encode()).hexdigest()


def spec_diff(old: Mapping, new: Mapping, prefix: str = "") -> list[str]:
    """The dotted keys where two specs differ."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, "<missing>"), new.get(k, "<missing>")
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += spec_diff(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k}")
    return out


def simulator_of(m: Mapping):
    """The simulator version a manifest was written with (a legacy one's from its source
    hash; an unknown hash stays itself, matching no version)."""
    if "simulator" in m:
        return m["simulator"]
    return LEGACY_CODE.get(m.get("code"), f"source {m.get('code')}")


def old_spec(m: Mapping) -> dict:
    """The spec of the dataset a manifest describes, however old (`content_spec`'s keys)."""
    return {"format_version": m.get("format_version"), "simulator": simulator_of(m),
            "config": m.get("config"),
            "seed": m.get("seed"), "homes": m.get("homes", LEGACY_HOMES), "grid": m.get("grid"),
            "cell": m.get("cell"),
            "max_dist": m.get("max_dist"),
            "scene_seeds": {k: v.get("scene_seeds") for k, v in m.get("splits", {}).items()},
            "images": m.get("images"), "depth_dtype": m.get("depth_dtype"),
            "scenes_per_chunk": m.get("scenes_per_chunk"),
            **({} if "importer" not in m else _old_own_spec(m))}


def _old_own_spec(m: Mapping) -> dict:
    from crjax.datasets.own_scenes import identity_of, importer_of

    return {"importer": importer_of(m),
            "scenes": {k: [identity_of(r) for r in v.get("scenes", [])]
                       for k, v in m.get("splits", {}).items()}}


def legacy_same(old: Mapping, spec: dict) -> bool:
    """Whether a dataset written before simulator or importer versions (its manifest
    names a source hash) is the one `spec` describes: it keeps its fingerprint, so runs
    trained on it still know it."""
    return old_spec(old) == json.loads(json.dumps(spec))


# ------------------------------------------------------------------ the document
def new_manifest(spec: dict, fp: str, config: WalkConfig,
                 records: Mapping[str, list] | None = None, source: str | None = None) -> dict:
    """The manifest of a new dataset (status "incomplete", no files yet). records:
    {split: [`own_scenes.record`]} of the scenes of its own, source: where they were read
    from."""
    spc = spec["scenes_per_chunk"]
    splits = {}
    for name, seeds in spec["scene_seeds"].items():
        own = list(records.get(name, [])) if records is not None else []
        n = len(seeds) + len(own)
        chunks = [{"file": chunk_name(name, i), "first": first,
                   "count": min(spc, n - first)}
                  for i, first in enumerate(range(0, n, spc))]
        splits[name] = {"num_scenes": n, "scene_seeds": seeds, "chunks": chunks}
        if records is not None:
            splits[name]["scenes"] = own
    extra = {} if records is None else {"importer": spec["importer"], "scene_source": source}
    return {**extra,
        "format": FORMAT_NAME, "format_version": FORMAT_VERSION, "status": "incomplete",
        "fingerprint": fp, "simulator": spec["simulator"], "config": spec["config"],
        "seed": spec["seed"],
        "homes": spec["homes"],
        "grid": spec["grid"], "cell": spec["cell"], "max_dist": spec["max_dist"],
        "walks_per_scene": config.walks_per_scene, "steps": config.steps,
        "images": spec["images"], "depth_dtype": spec["depth_dtype"],
        "scenes_per_chunk": spc, "splits": splits,
        "walk_keys": "walk w of scene seed s: fold_in(fold_in(fold_in(jax.random.key(seed), "
                     "zlib.crc32(split.encode())), s), w)" + (
                         "" if records is None else "; an imported scene's s is its id "
                         "(2**30 + SHA-256 of its name mod 2**30)"),
        "versions": versions(), "files": {},
    }


def read_manifest(out: Path) -> dict | None:
    """The manifest of a crjax dataset in `out`, or None if there is none/unreadable."""
    p = out / MANIFEST
    if not p.is_file():
        return None
    try:
        m = json.loads(p.read_text("utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(m, dict) or m.get("format") != FORMAT_NAME:
        return None
    return m


def load_manifest(path: str | os.PathLike) -> dict:
    """The manifest of the dataset in directory `path` (DatasetError if there is none)."""
    m = read_manifest(Path(path))
    if m is None:
        raise DatasetError(f"{path}: not a crjax dataset (no readable {MANIFEST})")
    return m


def own_records(m: Mapping | None) -> dict[str, list]:
    """{split: [record]} of the imported scenes of a manifest (empty for none)."""
    if not m:
        return {}
    return {k: list(v.get("scenes", [])) for k, v in m.get("splits", {}).items()
            if v.get("scenes")}


def split_counts(manifest: Mapping) -> str:
    """"train 30 (30 imported), val 4, ...": the scenes per split of a manifest."""
    return ", ".join(
        f"{k} {v['num_scenes']}" + (f" ({len(v['scenes'])} imported)" if v.get("scenes") else "")
        for k, v in ((k, manifest["splits"][k]) for k in SPLIT_NAMES if k in manifest["splits"]))


# ------------------------------------------------------------------ its directory
def dataset_files(out: Path, manifest: Mapping | None) -> list[Path]:
    """Files of a (possibly partial) crjax dataset in `out`, temp files included."""
    files = {out / MANIFEST, out / FORMAT_FILE}
    if manifest:
        files |= {out / f for f in manifest.get("files", {})}
        for s in manifest.get("splits", {}).values():
            files |= {out / c["file"] for c in s.get("chunks", []) if "file" in c}
    for d in [out] + [out / s for s in SPLIT_NAMES]:
        if d.is_dir():
            files |= set(d.glob(TMP_PREFIX + "*"))
            if d != out:
                files |= set(d.glob("chunk_*.npz"))
    return sorted(f for f in files if f.is_file() and out in f.parents)


def remove_dataset(out: Path, manifest: Mapping | None) -> None:
    """Delete a dataset's files (`dataset_files`) and its emptied split folders."""
    for f in dataset_files(out, manifest):
        f.unlink()
    for s in SPLIT_NAMES:
        d = out / s
        if d.is_dir() and not any(d.iterdir()):
            d.rmdir()


def clean_temps(out: Path) -> None:
    """Delete the temporary files an interrupted write left in the dataset's folders."""
    for d in [out] + [out / s for s in SPLIT_NAMES]:
        if d.is_dir():
            for f in d.glob(TMP_PREFIX + "*"):
                try:
                    f.unlink()
                except OSError:
                    pass
