"""What a `crjax.datasets.dataset.generate` call will do before it writes a chunk: its
arguments checked, the spec it fingerprints (`make_plan`, a `Plan`), and the dataset
directory claimed: an existing dataset with the same fingerprint resumed, another one
refused or (forced) replaced (`claim`)."""
from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from crjax.config import WalkConfig
from crjax.datasets.manifest import (
    SPLIT_NAMES,
    DatasetError,
    clean_temps,
    content_spec,
    legacy_same,
    new_manifest,
    old_spec,
    own_records,
    remove_dataset,
    spec_diff,
    versions,
)

PAPER_SPLITS = {"train": 360, "val": 35, "test": 35}
DEFAULT_SPLITS = dict(PAPER_SPLITS)  # ~45 s on 2 CPU cores (10 x 500 steps per scene)


# ------------------------------------------------------------------ validation
def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _check_splits(splits: Any, *, own_scenes: bool = False) -> dict[str, int]:
    if not isinstance(splits, Mapping):
        raise DatasetError(f"splits must be a mapping of split name to scene count, got "
                           f"{type(splits).__name__}")
    out = {}
    for name, n in splits.items():
        if name not in SPLIT_NAMES:
            raise DatasetError(f"unknown split {name!r}; expected one of {', '.join(SPLIT_NAMES)}")
        if not _is_int(n):
            raise DatasetError(f"split {name!r}: scene count must be an integer, got {n!r}")
        if n < 0:
            raise DatasetError(f"split {name!r}: scene count must be >= 0, got {n}")
        out[name] = int(n)
    if sum(out.values()) == 0 and not own_scenes:
        raise DatasetError("the dataset would hold no scenes: give at least one split a "
                           "positive scene count")
    return {k: out[k] for k in SPLIT_NAMES if k in out}


def check_grid(grid: Any, cell: float, procedural: bool = True) -> tuple[int, int]:
    """A dataset grid (H, W) from an integer or a pair; DatasetError if it is not one, too
    small for a procedural home at `cell` (with `procedural`) or over 4096 x 4096."""
    if _is_int(grid):
        grid = (grid, grid)
    try:
        g = tuple(grid)
    except TypeError:
        raise DatasetError(
            f"grid must be an integer or a pair (H, W) of integers, got {grid!r}") from None
    if len(g) != 2 or not all(_is_int(v) for v in g):
        raise DatasetError(f"grid must be an integer or a pair (H, W) of integers, got {grid!r}")
    g = (int(g[0]), int(g[1]))
    from crjax.scene import procedural as proc

    need = proc.min_grid_cells(cell) if procedural and hasattr(proc, "min_grid_cells") else 3
    if min(g) < need:
        raise DatasetError(f"grid {g[0]}x{g[1]} is too small for a procedural home at cell "
                           f"{cell} m: each side needs at least {need} cells")
    if g[0] * g[1] > 4096 * 4096:
        raise DatasetError(f"grid {g[0]}x{g[1]} is too large (at most 4096x4096 cells)")
    return g


def _check_args(cell, config, seed, scenes_per_chunk):
    if not isinstance(config, WalkConfig):
        raise DatasetError(f"config must be a crjax.config.WalkConfig, got {type(config).__name__}")
    if not (isinstance(cell, (int, float, np.floating)) and not isinstance(cell, bool)
            and math.isfinite(cell) and cell > 0):
        raise DatasetError(f"cell must be a positive number of metres, got {cell!r}")
    if not _is_int(seed) or not 0 <= seed < 2 ** 32:
        raise DatasetError(f"seed must be an integer in [0, 2**32), got {seed!r}")
    if not _is_int(scenes_per_chunk) or scenes_per_chunk < 1:
        raise DatasetError(f"scenes_per_chunk must be a positive integer, got {scenes_per_chunk!r}")
    return float(cell), int(seed), int(scenes_per_chunk)


# ------------------------------------------------------------------ the plan
@dataclasses.dataclass
class Plan:
    """What a `generate` call will write: its spec (fingerprinted), walk config, the
    scenes of its own (None for a procedural dataset), their manifest records per split
    and the source they come from."""

    spec: dict
    config: WalkConfig
    own: Any = None
    records: dict | None = None
    source: str | None = None


def _own_plan(scenes, cell, config, val_frac, test_frac, old, progress):
    """(OwnScenes, footprints, {split: [SceneSource]}) of a scene source."""
    from crjax.datasets import own_scenes as ds

    specs = ds.read_scenes(scenes, cell=cell, val_frac=val_frac, test_frac=test_frac)
    same_importer = bool(old) and ds.importer_of(old) == ds.IMPORTER_VERSION
    known = {r["name"]: r for recs in own_records(old).values() for r in recs
             if same_importer}  # footprints of an earlier run by the same importer
    own = ds.OwnScenes(specs, cell=cell, agent_radius=config.agent.radius, known=known,
                       progress=progress)
    by_split = {k: [s for s in specs if s.split == k] for k in SPLIT_NAMES}
    return own, own.footprints(), by_split


def make_plan(*, splits, grid, cell, config, seed, images, scenes_per_chunk, homes, scenes,
              val_frac, test_frac, old, progress, simulator) -> Plan:
    """Check the arguments of `generate` and decide its spec (imports the scenes of its
    own whose footprints the old manifest does not hold). simulator: the version the
    spec records (`crjax.datasets.dataset.SIMULATOR_VERSION`)."""
    from crjax.scene import procedural

    cell, seed, spc = _check_args(cell, config, seed, scenes_per_chunk)
    with_own = scenes is not None
    if splits is None:
        splits = {} if with_own else DEFAULT_SPLITS
    splits = _check_splits(splits, own_scenes=with_own)
    has_procedural = sum(splits.values()) > 0
    if has_procedural:
        try:
            grid = procedural.home_style(homes).grid if grid is None else grid
        except ValueError as e:
            raise DatasetError(str(e)) from None
    images = bool(images or config.render)
    config = dataclasses.replace(config, render=images)
    if grid is not None:
        grid = check_grid(grid, cell, procedural=has_procedural)
    try:
        seeds = {k: [int(s) for s in procedural.split_seeds(k, n)] for k, n in splits.items()}
    except ValueError as e:
        raise DatasetError(str(e)) from None
    if not with_own:
        return Plan(content_spec(config, seed, grid, cell, seeds, images, spc, homes,
                                 simulator), config)

    from crjax.datasets import own_scenes as ds

    own, footprints, by_split = _own_plan(scenes, cell, config, val_frac, test_frac, old,
                                          progress)
    grid = check_grid(ds.dataset_grid(footprints, grid), cell, procedural=has_procedural)
    seeds = {k: seeds.get(k, []) for k in SPLIT_NAMES}
    idents = {k: [ds.identity(s) for s in v] for k, v in by_split.items()}
    records = {k: [ds.record(s, footprints[s.name]) for s in v] for k, v in by_split.items()}
    spec = content_spec(config, seed, grid, cell, seeds, images, spc,
                        homes if has_procedural else None, simulator, own=idents)
    return Plan(spec, config, own, records, str(scenes))


# ------------------------------------------------------------------ the directory
def _refusal(out: Path, old: Mapping, plan: Plan) -> DatasetError:
    """The error for a dataset in `out` written with another configuration."""
    diff = spec_diff(old_spec(old), json.loads(json.dumps(plan.spec)))  # tuples as lists
    lines = []
    if plan.own is not None:
        from crjax.datasets.own_scenes import changes

        lines = changes(own_records(old), plan.own.specs.values())
    return DatasetError(
        f"{out} holds a crjax dataset with a different configuration (differs in: "
        f"{', '.join(diff) or 'fingerprint'}){''.join('; ' + x for x in lines)}; pass "
        f"force=True (--force) to replace it")


def claim(out: Path, old: Mapping | None, plan: Plan, fp: str, force: bool) -> dict:
    """The manifest to write into `out`: the old one to resume with, or a new one after
    removing a replaced dataset (`force`)."""
    if old is not None:
        if old.get("fingerprint") == fp or legacy_same(old, plan.spec):
            clean_temps(out)
            return _resumed(old)
        if not force:
            raise _refusal(out, old, plan)
        remove_dataset(out, old)
    elif out.is_dir() and any(out.iterdir()):
        if not force:
            raise DatasetError(f"{out} is not empty and not a crjax dataset; choose an empty "
                               f"or new directory, or pass force=True (--force)")
        remove_dataset(out, None)
    out.mkdir(parents=True, exist_ok=True)
    clean_temps(out)
    return new_manifest(plan.spec, fp, plan.config, plan.records, plan.source)


def _resumed(manifest: dict) -> dict:
    now = versions()
    if manifest.get("versions") != now:
        warnings.warn(f"resuming a dataset written with {manifest.get('versions')} using "
                      f"{now}; regenerated chunks may differ from kept ones", stacklevel=3)
    manifest["versions"] = now
    manifest["status"] = "incomplete"
    return manifest
