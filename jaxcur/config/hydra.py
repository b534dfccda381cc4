"""The Hydra twins of the config dataclasses: the only OmegaConf user below the apps."""

from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Callable
from typing import Any, cast

from omegaconf import DictConfig, OmegaConf

from jaxcur.config.mapping import _optional


def schema(cls: type) -> DictConfig:
    """`cls`'s fields, types and defaults as a writable structured config for Hydra's
    ConfigStore: Hydra checks every override's key and type against it at compose time, and
    `from_mapping(cls, ...)` checks the values' ranges next. One dataclass, one default.

    The node is typed by a plain (not frozen) twin of `cls` made from its fields, so Hydra
    can write to it; a `bool` field is left untyped there, since OmegaConf's bool would turn
    'yes', 'on' or 1 into true: `from_mapping` then takes exactly true or false.
    """
    return OmegaConf.structured(_schema_class(cls))


@functools.cache
def _schema_class(cls: type) -> type:
    """The writable twin of the dataclass `cls` that `schema` types its node by."""
    hints = typing.get_type_hints(cls)
    specs = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if f.default_factory is not dataclasses.MISSING:

            def twin_of_made(factory: Callable[[], Any] = f.default_factory) -> Any:
                return _schema_value(factory())

            spec = dataclasses.field(default_factory=twin_of_made)
        elif dataclasses.is_dataclass(f.default):

            def twin_of_default(d: Any = f.default) -> Any:
                return _schema_value(d)

            spec = dataclasses.field(default_factory=twin_of_default)
        elif f.default is not dataclasses.MISSING:
            spec = dataclasses.field(default=f.default)
        else:
            spec = dataclasses.field()
        specs.append((f.name, _schema_hint(hints[f.name]), spec))
    twin = dataclasses.make_dataclass(cls.__name__, specs)
    twin.__doc__ = cls.__doc__
    twin.__module__ = cls.__module__
    twin.__qualname__ = f"{cls.__qualname__}"
    return twin


def _schema_hint(hint: Any) -> Any:
    """`hint` for OmegaConf: bool left untyped (Any), dataclasses made writable twins."""
    inner = _optional(hint)
    if inner is bool:
        return Any
    if dataclasses.is_dataclass(inner) and isinstance(inner, type):
        twin = _schema_class(inner)
        return twin if inner is hint else twin | None
    if typing.get_origin(inner) is dict:
        key, value = typing.get_args(inner)
        mapped = cast(Any, dict)[key, _schema_hint(value)]  # as the tuple case below
        return mapped if inner is hint else mapped | None
    if typing.get_origin(inner) is tuple:
        args = typing.get_args(inner)
        if len(args) == 2 and args[1] is Ellipsis:
            # a tuple type built at run time: `tuple` cast to Any, as mypy takes no computed
            # type arguments (the value is the very `tuple[X, ...]` alias)
            mapped = cast(Any, tuple)[_schema_hint(args[0]), ...]
            return mapped if inner is hint else mapped | None
    return hint


def _schema_value(value: Any) -> Any:
    """A default for the twin: a dataclass instance (or one held in a dict) made an instance
    of its twin."""
    if isinstance(value, dict):
        return {key: _schema_value(item) for key, item in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        twin = _schema_class(type(value))
        return twin(
            **{
                f.name: _schema_value(getattr(value, f.name))
                for f in dataclasses.fields(value)
                if f.init
            }
        )
    return value
