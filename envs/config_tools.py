"""One config from a config and keywords: how the environment and its wrappers take their
frozen config dataclasses (``X(config=...)``, ``X(field=...)`` or both)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any, TypeVar

C = TypeVar("C")


def config_with(cls: type[C], config: C | None, fields: dict[str, Any]) -> C:
    """``config`` with the ``fields`` given as keywords replaced (``dataclasses.replace``,
    which checks the result again), or ``cls(**fields)`` without a config. An unknown field
    is a ``TypeError``, as an unknown keyword argument is."""
    if config is None:
        return cls(**fields)
    if not isinstance(config, cls):
        raise TypeError(f"config must be a {cls.__name__}, got {type(config).__name__}")
    return replace(config, **fields) if fields else config
