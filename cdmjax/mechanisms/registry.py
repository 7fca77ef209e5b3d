"""The mechanisms by name: `register`, `get`, `names`."""

from __future__ import annotations

from typing import Callable

from cdmjax.mechanisms.base import Mechanism

_REGISTRY: dict[str, Mechanism] = {}
# Functions that register a mechanism known by its name alone (ann_hidden<H>) and say
# whether they did: `get` asks them for a name not registered yet.
_BY_NAME: list[Callable[[str], bool]] = []


def register(mechanism: Mechanism, overwrite: bool = False) -> Mechanism:
    """Add a mechanism to the registry under its name; return it."""
    if mechanism.name in _REGISTRY and not overwrite:
        raise ValueError(f"mechanism {mechanism.name!r} is already registered")
    _REGISTRY[mechanism.name] = mechanism
    return mechanism


def known_by_name(resolve: Callable[[str], bool]) -> Callable[[str], bool]:
    """Let `get` call `resolve(name)` for a name not registered yet (it registers the
    mechanism `name` where it knows it); returns `resolve`."""
    _BY_NAME.append(resolve)
    return resolve


def get(name: str) -> Mechanism:
    """Look up a mechanism by name (a network known by its name alone, ann_hidden<H>,
    registered on first use); ValueError naming the known ones otherwise."""
    if name not in _REGISTRY:
        any(resolve(name) for resolve in _BY_NAME)
    if name not in _REGISTRY:
        raise ValueError(f"unknown mechanism {name!r}; known: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name]


def names() -> list[str]:
    """Registered mechanism names."""
    return list(_REGISTRY)
