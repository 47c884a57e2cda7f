"""crjax: Collision Replay in JAX.

The pipeline, one package per stage: `config` -> `scene` -> `sim` (noise, dynamics,
walk) -> `render` -> `datasets` (labels, grid, the dataset on disk) -> `models` ->
`train` -> `evaluate` -> `report`; `bench` measures it and `cli` drives it.

In a notebook, `import crjax` is enough: every stage is imported on first use
(`crjax.scene.make_scene`, `crjax.render.render`, ...), so `crjax.hostflags` can still
set XLA flags before JAX starts. `crjax.walk` is `crjax.sim.walk`, the noisy random
walks: `import crjax.walk`, `from crjax import walk` and `crjax.walk` give that module.
"""
import importlib

__version__ = "0.1.0"

from . import config  # noqa: E402,F401

STAGES = ("config", "scene", "sim", "render", "echo", "datasets", "models", "train",
          "evaluate", "report", "bench", "cli")
"""The subpackages (and modules) `crjax.<name>` imports on first use."""


def __getattr__(name: str):
    if name in STAGES or name == "walk":
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'crjax' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(STAGES) | {"walk"})
