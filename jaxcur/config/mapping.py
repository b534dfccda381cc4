"""Typed configs from plain mappings (a resolved Hydra config, YAML), checked by name."""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, TypeVar

from jaxcur.core.checks import ConfigError, check_bool, fail

if TYPE_CHECKING:  # JAX is imported where arrays are made, so JAX-free modules can use this one
    from _typeshed import DataclassInstance


T = TypeVar("T", bound="DataclassInstance")


def from_mapping(cls: type[T], raw: Mapping[str, Any] | None, prefix: str = "") -> T:
    """Builds the dataclass `cls` from plain nested mappings (a resolved Hydra config, YAML).

    Fields that are dataclasses are built in turn, lists become tuples where the field is a
    tuple, a field typed `bool` takes exactly true or false (not 1 or 'yes'), and a key `cls`
    lacks is refused by name, so a typo never silently falls back to a default; the ranges
    are then checked by `cls`'s own `__post_init__`. `prefix` names the mapping in messages
    ("agent" makes a bad value read "agent.alpha=...").

    Raises:
      ConfigError: naming the bad key or value and what is allowed.
    """
    if raw is None:
        raw = {}
    if not isinstance(raw, Mapping):
        fail(prefix or "config", raw, "expected a mapping of keys to values")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    for key in raw:
        if key not in names:
            where = f"{prefix}.{key}" if prefix else key
            raise ConfigError(f"unknown config key {where!r}: allowed keys are {sorted(names)}")
    return cls(
        **{
            key: _convert(hints[key], value, f"{prefix}.{key}" if prefix else key)
            for key, value in raw.items()
        }
    )


def _optional(hint: Any) -> Any:
    """X from `X | None` (or Optional[X]); `hint` itself otherwise."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        options = [arg for arg in typing.get_args(hint) if arg is not type(None)]
        if len(options) == 1:
            return options[0]
    return hint


def _convert(hint: Any, value: Any, key: str) -> Any:
    """`value` shaped as the type `hint` asks: a dataclass built, a list made a tuple, a
    bool checked."""
    if value is None:
        return None
    hint = _optional(hint)
    origin = typing.get_origin(hint)
    if hint is bool:
        check_bool(key, value)
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return from_mapping(hint, value, key)
    if origin is tuple and isinstance(value, (list, tuple)):
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], item, f"{key}[{i}]") for i, item in enumerate(value))
        if len(args) == len(value):
            return tuple(
                _convert(arg, item, f"{key}[{i}]")
                for i, (arg, item) in enumerate(zip(args, value, strict=True))
            )
        return tuple(value)
    return value
