"""Validation helpers shared by the config modules (`crjax.config`, `crjax.train.config`,
`crjax.models.config`): every failure is a `ConfigError` naming the field (also
importable as `crjax.config.ConfigError`)."""
from __future__ import annotations

import dataclasses
from typing import Any


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field."""


def checker(prefix: str = ""):
    """A `check(cond, field, msg, value)` that raises `ConfigError("<prefix><field>: msg
    (got value)")` when cond is false."""
    def check(cond: bool, field: str, msg: str, value: Any) -> None:
        if not cond:
            raise ConfigError(f"{prefix}{field}: {msg} (got {value!r})")
    return check


def fields_of(cls, d: Any, name: str) -> dict:
    """A copy of the dict `d` of a `cls` config, with a `ConfigError` naming `name` when
    it is not a dict or has fields `cls` does not know."""
    if not isinstance(d, dict):
        raise ConfigError(f"{name}: must be an object (got {d!r})")
    d = dict(d)
    unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ConfigError(f"{name}: unknown fields {sorted(unknown)}")
    return d


def build(cls, d: Any, name: str):
    """`cls(**d)` for a config dict, with unknown fields a `ConfigError`."""
    d = fields_of(cls, d, name)
    try:
        return cls(**d)
    except TypeError as e:
        raise ConfigError(f"{name}: {e}") from None
