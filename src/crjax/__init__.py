"""crjax: Collision Replay in JAX.

The pipeline, one package per stage: `config` -> `scene` -> `sim` (noise, dynamics,
walk) -> `render` -> `datasets` (labels, grid, the dataset on disk) -> `models` ->
`train` -> `evaluate` -> `report`; `bench` measures it and `cli` drives it.

`from crjax import walk` gives `crjax.sim.walk` (imported on first use, so that
`crjax.hostflags` can still set XLA flags before JAX starts).
"""
import importlib

__version__ = "0.1.0"

from . import config  # noqa: E402,F401

_SHORTCUTS = {"walk": "crjax.sim.walk"}


def __getattr__(name: str):
    if name in _SHORTCUTS:
        return importlib.import_module(_SHORTCUTS[name])
    raise AttributeError(f"module 'crjax' has no attribute {name!r}")
