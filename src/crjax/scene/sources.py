"""Where a dataset's own scenes come from (for `crjax data OUT --scenes SOURCE`): a folder
of meshes (OBJ, GLB, GLTF, PLY, STL) and crjax scene `.npz` files, or a list file (JSON or
CSV) naming each scene with its import settings and, optionally, its split.

    specs = sources.read("my_homes/")                       # or "homes.json", "homes.csv"
    [(s.name, s.split, s.settings, s.sha256) for s in specs]
    scene = fit_scene(scene, (300, 300), "kitchen")  # centred on a dataset's grid

(`crjax.datasets.own_scenes` makes the scenes of a dataset from them.)

A list file's entries (a JSON list of objects, or {"scenes": [...]}; a CSV with a header
row) name a `file` (relative to the list file) and may give `name` (default the file's
stem), `split` (train, val or test) and the import settings of `SETTINGS` (defaults
`DEFAULTS`; a scene `.npz` takes none). A scene without a split is assigned one from its
name alone (`assign_split`): the same name always lands in the same split, whatever
else the source holds. Every problem is a `SceneError` that names the scene or entry.
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
from pathlib import Path

from ..atomic import sha256_file
from .collision import valid_subcells
from .core import Scene, SceneError
from .mesh import MESH_SUFFIXES, UP_AXES

SCENE_SUFFIX = ".npz"
SPLITS = ("train", "val", "test")
DEFAULTS = {"up_axis": "z", "cell": 0.05, "level": 0, "scale": 1.0, "subcells": 2}
SETTINGS = tuple(DEFAULTS)
LIST_SUFFIXES = (".json", ".csv")


@dataclasses.dataclass(frozen=True)
class SceneSource:
    """One scene: name, path, split, settings (the import settings of a mesh, all of
    `SETTINGS`; empty for a scene `.npz`) and the SHA-256 of the file."""

    name: str
    path: Path
    split: str
    settings: dict
    sha256: str


def name_hash(name: str) -> int:
    """The first 8 bytes of the SHA-256 of `name`, big endian: what a scene's split
    (`assign_split`) and walk id (`dataset_scenes.scene_id`) come from."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "big")


def assign_split(name: str, val_frac: float, test_frac: float) -> str:
    """test, val or train from the SHA-256 of `name`, as a uniform number u in [0, 1):
    test below test_frac, val below test_frac + val_frac."""
    u = name_hash(name) / 2.0 ** 64
    return "test" if u < test_frac else "val" if u < test_frac + val_frac else "train"


def _settings(raw: dict, where: str, is_mesh: bool, defaults: dict) -> dict:
    """The import settings of one entry, checked, with the defaults filled in."""
    given = {k: v for k, v in raw.items() if v not in (None, "")}
    if not is_mesh:
        if given:
            raise SceneError(f"{where}: a scene .npz takes no import settings (got "
                             f"{', '.join(sorted(given))})")
        return {}
    out = dict(defaults)
    try:
        if "up_axis" in given:
            out["up_axis"] = str(given["up_axis"]).strip().lower().removeprefix("+")
        for k, cast in (("cell", float), ("scale", float), ("level", int), ("subcells", int)):
            if k in given:
                out[k] = cast(given[k])
    except (TypeError, ValueError) as e:
        raise SceneError(f"{where}: bad import setting: {e}") from None
    if out["up_axis"] not in UP_AXES:
        raise SceneError(f"{where}: up_axis {given['up_axis']!r} is not one of "
                         f"{', '.join(UP_AXES)}")
    for k in ("cell", "scale"):
        if not out[k] > 0:
            raise SceneError(f"{where}: {k} must be a positive number, got {given[k]!r}")
    if out["level"] < 0 or not valid_subcells(out["subcells"]):
        raise SceneError(f"{where}: level must be >= 0 and subcells 1 or even, got "
                         f"level {out['level']}, subcells {out['subcells']}")
    return out


def _entry(raw: dict, base: Path, where: str, val_frac: float, test_frac: float,
           defaults: dict):
    unknown = set(raw) - {"file", "name", "split", *SETTINGS}
    if unknown:
        raise SceneError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}; known: "
                         f"file, name, split, {', '.join(SETTINGS)}")
    if not raw.get("file"):
        raise SceneError(f"{where}: no 'file' given")
    path = (base / str(raw["file"])).resolve()
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES + (SCENE_SUFFIX,):
        raise SceneError(f"{where}: {path.name} is neither a mesh "
                         f"({', '.join(MESH_SUFFIXES)}) nor a crjax scene {SCENE_SUFFIX}")
    if not path.is_file():
        raise SceneError(f"{where}: file not found: {path}")
    name = str(raw.get("name") or path.stem)
    split = raw.get("split") or assign_split(name, val_frac, test_frac)
    if split not in SPLITS:
        raise SceneError(f"{where} ({name}): split {split!r} is not one of {', '.join(SPLITS)}")
    settings = _settings({k: raw.get(k) for k in SETTINGS}, f"{where} ({name})",
                         suffix != SCENE_SUFFIX, defaults)
    return SceneSource(name, path, split, settings, sha256_file(path))


def _list_entries(path: Path) -> list[dict]:
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(path.read_text())
            data = data.get("scenes") if isinstance(data, dict) else data
            if not isinstance(data, list) or not all(isinstance(e, dict) for e in data):
                raise SceneError(f"{path}: expected a JSON list of scene objects or "
                                 "{\"scenes\": [...]}")
            return data
        with open(path, newline="") as f:
            return [{k.strip(): (v.strip() if isinstance(v, str) else v)
                     for k, v in row.items() if k is not None} for row in csv.DictReader(f)]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, csv.Error) as e:
        raise SceneError(f"cannot read the scene list {path}: {e}") from None


def read(source, *, val_frac: float = 0.1, test_frac: float = 0.1,
         cell: float | None = None) -> list[SceneSource]:
    """The scenes of a folder or list file, sorted by name (module docstring). cell: the
    cell of meshes whose entry gives none (default `DEFAULTS["cell"]`)."""
    src = Path(source)
    defaults = dict(DEFAULTS, **({} if cell is None else {"cell": float(cell)}))
    if not (0 <= val_frac and 0 <= test_frac and val_frac + test_frac < 1):
        raise SceneError(f"val_frac and test_frac must be >= 0 with a sum below 1, got "
                         f"{val_frac} and {test_frac}")
    if src.is_dir():
        files = sorted(p for p in src.iterdir() if p.is_file()
                       and p.suffix.lower() in MESH_SUFFIXES + (SCENE_SUFFIX,))
        if not files:
            raise SceneError(f"{src} holds no scenes (meshes {', '.join(MESH_SUFFIXES)} or "
                             f"{SCENE_SUFFIX} files)")
        entries, base = [{"file": p.name} for p in files], src
    elif src.is_file() and src.suffix.lower() in LIST_SUFFIXES:
        entries, base = _list_entries(src), src.parent
    elif src.exists():
        raise SceneError(f"{src} is neither a folder of scenes nor a list file "
                         f"({', '.join(LIST_SUFFIXES)})")
    else:
        raise SceneError(f"scene source not found: {src}")
    specs = [_entry(e, base, f"{src} entry {i + 1}", val_frac, test_frac, defaults)
             for i, e in enumerate(entries)]
    if not specs:
        raise SceneError(f"{src} names no scenes")
    seen: dict[str, SceneSource] = {}
    for s in specs:
        if s.name in seen:
            raise SceneError(f"duplicate scene name {s.name!r}: {seen[s.name].path} and "
                             f"{s.path} (give one of them another name in a list file)")
        seen[s.name] = s
    return sorted(specs, key=lambda s: s.name)


def require_splits(specs, needed=("train",)) -> None:
    """Refuse a set of scenes that leaves a needed split empty, naming it."""
    have = {s.split for s in specs}
    for split in needed:
        if split not in have:
            raise SceneError(f"no scene is in the {split} split ({len(specs)} scenes: "
                             f"{', '.join(sorted(have)) or 'none'}); assign some in a list "
                             "file or change --val-frac / --test-frac")


def fit_scene(scene: Scene, grid: tuple[int, int], name: str) -> Scene:
    """`scene` centred in a `grid` (H, W) of cells, VOID at full height around it, world
    positions and its collision field kept. Refuses a scene larger than the grid, naming
    it and the grid it needs."""
    import numpy as np

    from .collision import with_obstacle_dist
    from .core import fit_to_grid, make_scene

    h, w = scene.grid_shape
    gh, gw = grid
    if h > gh or w > gw:
        raise SceneError(f"scene {name} needs a grid of at least {h}x{w} cells, larger than "
                         f"the dataset's {gh}x{gw}; use a larger --grid")
    ceiling = float(scene.ceiling)
    hp, mp = fit_to_grid(np.asarray(scene.height), np.asarray(scene.material), grid,
                         ceiling=ceiling)
    top, left = (gh - h) // 2, (gw - w) // 2
    cell = float(scene.cell)
    origin = np.asarray(scene.origin, np.float64) - cell * np.array([left, top])
    out = make_scene(hp, mp, cell=cell, origin=tuple(float(v) for v in origin),
                     ceiling=ceiling, floor_clearance=float(scene.floor_clearance),
                     agent_radius=float(scene.agent_radius), require_start=False)
    dist = np.zeros((2 * gh + 1, 2 * gw + 1), np.float32)
    dist[2 * top:2 * (top + h) + 1, 2 * left:2 * (left + w) + 1] = np.asarray(
        scene.obstacle_dist)
    return with_obstacle_dist(out, dist)
