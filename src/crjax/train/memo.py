"""`cached`, the one memoiser of crjax's compiled-function factories (the train and
eval steps of `crjax.train.step`, the batch functions of `crjax.train.data`, the
inference and scoring functions of `crjax.evaluate`), and `ConfigView`, the view of a
`TrainConfig` through the fields a factory is keyed on (`crjax.train.config`'s
`STEP_FIELDS`, `BATCH_FIELDS`, `EVAL_FIELDS`): runs that differ only in their
schedule, seed or bookkeeping share one build and its compilations per process."""
from __future__ import annotations

import functools
import json

from .config import TrainConfig


def cached(build=None, *, fields: tuple[str, ...] | None = None):
    """Memoise a factory of compiled functions on its arguments, so calls with equal
    arguments in one process (resumes, tests, sweeps, evaluations) share one build and
    its compilations. A `TrainConfig` argument counts by its canonical `key()` (equal
    configs, not only the same object); every other argument, positional or keyword,
    must be hashable (ints, bools, frozen configs such as `CameraConfig`, functions by
    identity). Positional and keyword spellings of one call are distinct entries. The
    one memoiser of crjax's compiled functions (`crjax.train`, `crjax.evaluate`).

    `@cached(fields=(...))`: the factory reads only these fields of its configs. It is
    keyed on them and given a `ConfigView` of them, so configs that differ elsewhere
    (schedule, seed, bookkeeping) share one build, and a read of any other field fails
    loudly instead of sharing a build it should not."""
    if build is None:
        return lambda b: cached(b, fields=fields)
    cache: dict = {}

    def arg(x):
        return ConfigView(x, fields) if fields is not None and _is_config(x) else x

    @functools.wraps(build)
    def get(*args, **kw):
        args, kw = tuple(arg(a) for a in args), {n: arg(v) for n, v in kw.items()}
        k = (tuple(_cache_key(a) for a in args),
             tuple(sorted((name, _cache_key(v)) for name, v in kw.items())))
        if k not in cache:
            cache[k] = build(*args, **kw)
        return cache[k]

    return get


class ConfigView:
    """A `TrainConfig` seen through the fields a memoised factory is keyed on
    (`cached(fields=...)`): those fields, and the typed views made of them
    (`model_config` needs task and model, `replay_config` replay). Any other attribute
    raises `AttributeError` naming it. A view of a view must ask for fields it has."""

    _DERIVED = {"model_config": ("task", "model"), "replay_config": ("replay",)}

    def __init__(self, config, fields: tuple[str, ...]):
        for f in fields:
            getattr(config, f)  # a view of a view: raises for a field it lacks
        base = config.base if isinstance(config, ConfigView) else config
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "fields", tuple(sorted(fields)))

    def __getattr__(self, name):
        if all(f in self.fields for f in self._DERIVED.get(name, (name,))):
            return getattr(self.base, name)
        raise AttributeError(f"train config field {name!r} is read by a function compiled "
                             f"once per {self.fields}: add it to those fields")

    def __setattr__(self, name, value):
        raise AttributeError("a ConfigView is read-only")

    def key(self) -> str:
        d = self.base.to_dict()
        return json.dumps({f: d.get(f) for f in self.fields}, sort_keys=True)


def _is_config(x) -> bool:
    return isinstance(x, (TrainConfig, ConfigView))


def _cache_key(x):
    return ("TrainConfig", x.key()) if _is_config(x) else x
