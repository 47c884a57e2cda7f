"""A dataset's own scenes (`crjax data OUT --scenes SOURCE`): which scenes a source holds,
the walk id of each, what the manifest records of them, and each scene on the dataset's
grid.

    own = OwnScenes(read_scenes("my_homes/", cell=0.05), cell=0.05, agent_radius=0.18)
    grid = dataset_grid(own.footprints(), None)    # the largest footprint
    scene = own.fitted("kitchen", grid)             # centred on the grid, VOID around it

Every scene of a split has an int32 id that its walks' keys fold in (`walk.walk_keys`):
a procedural home's is its seed (below 3e7, `scene.procedural.split_seeds`); an imported
scene's is `IMPORTED_ID_BASE` plus 30 bits of the SHA-256 of its name, so its walks
depend on its name alone (not on the other scenes, the chunking or the file's bytes) and
never repeat a procedural home's.

The manifest records each scene's name, split, source file (path and SHA-256), import
settings, id and footprint (`record`); the dataset's fingerprint covers name, SHA-256 and
settings (`identity`) and the importer's version (`IMPORTER_VERSION`), so a changed
file or setting is found on a re-run (`changes` says which).
"""
from __future__ import annotations

import sys
from typing import Iterable, Mapping

from crjax.scene import sources
from crjax.scene.core import Scene, SceneError
from crjax.scene.files import load_scene

IMPORTED_ID_BASE = 1 << 30
# The importer's version: what `scene.mesh.import_mesh` makes of a mesh (with
# scene/levels.py, scene/collision.py, scene/materials.py). Bump it when an import comes
# out differently: tests/test_golden.py holds a checksum of an import per version.
IMPORTER_VERSION = 1
# datasets written before the version existed name a SHA-256 of those modules' source:
# the sources of version 1 (before and after an error message changed)
LEGACY_IMPORTER = {"f3b11a0c50af6d8e9ebebffc34cf45eda6560b0af84c6de6c8052a4e55c5b5eb": 1,
                   "43d5848be972f15b6d0ad09c8ce11e0e7e222c616c41bdec855866323493daaa": 1}


def scene_id(name: str) -> int:
    """The walk id of the imported scene `name`: in [2**30, 2**31), from its SHA-256."""
    return IMPORTED_ID_BASE + sources.name_hash(name) % IMPORTED_ID_BASE


def importer_of(manifest) -> object:
    """The importer version a manifest's datasets were imported with (a legacy one's from
    its source hash; an unknown hash stays itself, matching no version)."""
    v = manifest.get("importer")
    return LEGACY_IMPORTER.get(v, f"source {v}") if isinstance(v, str) else v


def read_scenes(source, *, cell: float, val_frac: float = 0.1,
                test_frac: float = 0.1) -> list[sources.SceneSource]:
    """The scenes of `source` (`scene.sources.read`; meshes without a cell of their own get
    `cell`), refusing a mesh at another cell (one cell per dataset) and two names that
    share a walk id."""
    specs = sources.read(source, val_frac=val_frac, test_frac=test_frac, cell=cell)
    ids: dict[int, str] = {}
    for s in specs:
        if s.settings and s.settings["cell"] != cell:
            raise SceneError(f"scene {s.name}: cell {s.settings['cell']} m differs from the "
                             f"dataset's {cell} m (one cell per dataset: change the list "
                             f"file or give --cell {s.settings['cell']})")
        i = scene_id(s.name)
        if i in ids:
            raise SceneError(f"scenes {ids[i]!r} and {s.name!r} get the same walk id; "
                             "rename one of them")
        ids[i] = s.name
    return specs


def identity(spec: sources.SceneSource) -> dict:
    """What the fingerprint holds of a scene: name, source SHA-256, import settings."""
    return {"name": spec.name, "sha256": spec.sha256, "settings": dict(spec.settings)}


def record(spec: sources.SceneSource, footprint: Iterable[int]) -> dict:
    """The manifest's record of a scene: `identity` plus file, walk id, footprint."""
    return {**identity(spec), "file": str(spec.path), "id": scene_id(spec.name),
            "footprint": [int(v) for v in footprint]}


def changes(old: Mapping[str, list], new: Iterable[sources.SceneSource]) -> list[str]:
    """How the scenes of a source differ from the records `old` ({split: [record]}) of an
    earlier run: one line per scene added, removed, moved to another split, changed
    on disk or imported with other settings."""
    before = {r["name"]: (split, r) for split, recs in old.items() for r in recs}
    now = {s.name: s for s in new}
    out = [f"scene {n}: new" for n in sorted(set(now) - set(before))]
    out += [f"scene {n}: no longer in the source" for n in sorted(set(before) - set(now))]
    for n in sorted(set(now) & set(before)):
        split, r = before[n]
        s = now[n]
        if s.sha256 != r.get("sha256"):
            out.append(f"scene {n}: its file changed ({s.path}, SHA-256 {s.sha256[:12]}..., "
                       f"was {str(r.get('sha256'))[:12]}...)")
        if dict(s.settings) != r.get("settings"):
            out.append(f"scene {n}: import settings {s.settings}, were {r.get('settings')}")
        if s.split != split:
            out.append(f"scene {n}: split {s.split}, was {split}")
    return out


def own_scene(spec: sources.SceneSource, *, cell: float, agent_radius: float) -> Scene:
    """The scene of `spec` at its own footprint: a mesh imported with its settings
    (`scene.mesh.import_mesh`), a scene .npz loaded with its start cells recomputed for
    `agent_radius`. Errors name the scene."""
    import jax.numpy as jnp

    from crjax.scene.collision import with_obstacle_dist
    from crjax.scene.mesh import import_mesh

    if spec.path.suffix.lower() != sources.SCENE_SUFFIX:
        st = spec.settings
        try:
            return import_mesh(spec.path, cell=st["cell"], up_axis=st["up_axis"],
                               level=st["level"], subcells=st["subcells"], scale=st["scale"],
                               agent_radius=agent_radius)[0]
        except SceneError as e:
            raise SceneError(f"scene {spec.name}: {e}") from None
    try:
        scene = load_scene(spec.path)
    except Exception as e:  # a damaged or foreign .npz
        raise SceneError(f"scene {spec.name}: cannot load {spec.path}: {e}") from None
    if abs(float(scene.cell) - cell) > 1e-6:
        raise SceneError(f"scene {spec.name}: {spec.path.name} has {float(scene.cell):.6g} m "
                         f"cells, the dataset {cell} m (one cell per dataset)")
    if float(scene.agent_radius) != float(jnp.float32(agent_radius)):
        scene = with_obstacle_dist(scene.replace(agent_radius=jnp.float32(agent_radius)),
                                   scene.obstacle_dist)
    if not bool(scene.reachable.any()):
        raise SceneError(f"scene {spec.name}: no cell is navigable for the agent radius "
                         f"{agent_radius} m")
    return scene


class OwnScenes:
    """The imported scenes of a dataset being written. Footprints come from the records
    of an earlier run where name, file and settings still match (`known`), else from
    importing the scene, which is then kept until `fitted` takes it: every scene is
    imported at most once per run."""

    def __init__(self, specs: Iterable[sources.SceneSource], *, cell: float,
                 agent_radius: float, known: Mapping[str, dict] | None = None,
                 progress: bool = False):
        self.specs = {s.name: s for s in specs}
        self.cell, self.agent_radius, self.progress = cell, agent_radius, progress
        self._known = {n: r["footprint"] for n, r in (known or {}).items()
                       if n in self.specs and identity(self.specs[n]) == identity_of(r)}
        self._held: dict[str, Scene] = {}

    def _load(self, name: str) -> Scene:
        return own_scene(self.specs[name], cell=self.cell, agent_radius=self.agent_radius)

    def footprints(self) -> dict[str, tuple[int, int]]:
        """{name: (H, W)} of every scene, importing those without a known footprint."""
        from tqdm.auto import tqdm

        todo = [n for n in self.specs if n not in self._known]
        for n in tqdm(todo, unit="scene", desc="importing", disable=not self.progress or not todo,
                      file=sys.stderr, dynamic_ncols=True):
            self._held[n] = self._load(n)
            self._known[n] = list(self._held[n].grid_shape)
        return {n: tuple(self._known[n]) for n in self.specs}

    def fitted(self, name: str, grid: tuple[int, int]) -> Scene:
        """Scene `name` centred on `grid` (`scene.sources.fit_scene`)."""
        scene = self._held.pop(name, None)
        return sources.fit_scene(self._load(name) if scene is None else scene, grid, name)


def identity_of(rec: Mapping) -> dict:
    """`identity` of a manifest record."""
    return {"name": rec.get("name"), "sha256": rec.get("sha256"),
            "settings": rec.get("settings")}


def dataset_grid(footprints: Mapping[str, tuple[int, int]],
                 grid: tuple[int, int] | None) -> tuple[int, int]:
    """`grid`, or the largest footprint when None; refuses the scenes that do not fit,
    naming each and the grid it needs."""
    if grid is None:
        grid = (max(f[0] for f in footprints.values()), max(f[1] for f in footprints.values()))
    big = {n: f for n, f in footprints.items() if f[0] > grid[0] or f[1] > grid[1]}
    if big:
        need = (max(grid[0], *(f[0] for f in big.values())),
                max(grid[1], *(f[1] for f in big.values())))
        names = "; ".join(f"scene {n} needs {f[0]}x{f[1]} cells" for n, f in sorted(big.items()))
        raise SceneError(f"{names}: larger than the dataset's grid {grid[0]}x{grid[1]}; use "
                         f"--grid {need[0]}x{need[1]} or larger")
    return tuple(int(v) for v in grid)
