"""A scene as arrays and as a file: what rebuilds a `Scene` exactly, and the `.npz` scene
files of `crjax scene import` (and the scenes of dataset chunks, `crjax.datasets.dataset`).

    save_scene(scene, "kitchen.npz", info=info)    # heightfield, collision field, info
    scene = load_scene("kitchen.npz")
    load_scene_info("kitchen.npz")                   # what the importer decided, or None

The heightfield arrays (`scene_arrays`) rebuild the scene with `core.make_scene`; a
collision field of its own (`COLLISION_KEY`, an imported mesh's, `scene.collision`)
replaces the one `make_scene` derives from the cells.
"""
from __future__ import annotations

import json
import os
from typing import Any, Mapping

import numpy as np

from ..atomic import write_npz
from .collision import with_obstacle_dist
from .core import DEFAULT_MAX_DIST, Scene, SceneError, make_scene

INFO_KEY = "import_info"  # the .npz entry holding what `import_mesh` decided (JSON)
COLLISION_KEY = "obstacle_dist"  # a scene file's collision field, kept as it was made


def scene_arrays(scene: Scene, *, max_dist: float = DEFAULT_MAX_DIST) -> dict[str, np.ndarray]:
    """The arrays that rebuild an unbatched `scene` exactly with `make_scene`."""
    return {
        "height": np.asarray(scene.height, np.float32),
        "material": np.asarray(scene.material).astype(np.int8),
        "cell": np.asarray(scene.cell, np.float32),
        "origin": np.asarray(scene.origin, np.float32).reshape(2),
        "ceiling": np.asarray(scene.ceiling, np.float32),
        "floor_clearance": np.asarray(scene.floor_clearance, np.float32),
        "agent_radius": np.asarray(scene.agent_radius, np.float32),
        "max_dist": np.asarray(max_dist, np.float32),
    }


def scene_from_arrays(a: Mapping[str, Any], i: int | None = None) -> Scene:
    """Rebuild one scene with `make_scene` from `scene_arrays`-style arrays (entry `i` of
    stacked arrays when `i` is given). The distance field and start cells are
    recomputed (deterministic, exact)."""
    def get(k, default=None):
        if k not in a:
            if default is None:
                raise SceneError(f"scene arrays lack {k!r}")
            return default
        v = np.asarray(a[k])
        return v[i] if i is not None else v

    scene = make_scene(get("height"), get("material").astype(np.int32),
                       cell=float(get("cell")), origin=tuple(float(v) for v in get("origin")),
                       ceiling=float(get("ceiling")),
                       floor_clearance=float(get("floor_clearance")),
                       agent_radius=float(get("agent_radius")),
                       max_dist=float(get("max_dist", np.float32(DEFAULT_MAX_DIST))),
                       require_start=False)
    if COLLISION_KEY in a:  # a collision field of its own (`scene.collision`)
        scene = with_obstacle_dist(scene, get(COLLISION_KEY))
    return scene


def save_scene(scene: Scene, path: str | os.PathLike, info: Mapping | None = None,
               **extra: Any) -> None:
    """Save one scene's heightfield (`scene_arrays`, plus `extra` arrays) and its collision
    field (an imported mesh's comes from finer cells than its heightfield,
    `scene.collision`) as a deterministic `.npz`, atomically; info: an optional JSON-ready
    dict stored beside it (`scene.mesh.import_mesh`'s decisions; `load_scene_info`)."""
    arrays = scene_arrays(scene)
    arrays[COLLISION_KEY] = np.asarray(scene.obstacle_dist, np.float32)
    arrays.update({k: np.asarray(v) for k, v in extra.items()})
    if info is not None:
        arrays[INFO_KEY] = np.frombuffer(json.dumps(info, sort_keys=True).encode(), np.uint8)
    write_npz(path, arrays)


def load_scene_info(path: str | os.PathLike) -> dict | None:
    """The info dict `save_scene` stored with a scene, or None."""
    with np.load(path, allow_pickle=False) as z:
        return json.loads(z[INFO_KEY].tobytes()) if INFO_KEY in z.files else None


def load_scene(path: str | os.PathLike) -> Scene:
    """Load a scene written by `save_scene` (or `crjax scene import`)."""
    with np.load(path, allow_pickle=False) as z:
        return scene_from_arrays({k: z[k] for k in z.files})
