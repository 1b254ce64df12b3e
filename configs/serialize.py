"""Typed configs to JSON and back (``config.json`` of a run, checkpoint metadata)."""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, TypeVar, Union

from qw_warp.errors import ConfigError

T = TypeVar("T")


def to_dict(config: Any) -> dict[str, Any]:
    """A frozen dataclass as nested JSON-ready dicts and lists."""
    return dataclasses.asdict(config)


_JSON_TYPES: dict[Any, tuple[type, ...]] = {bool: (bool,), int: (int,), float: (int, float), str: (str,)}
"""The JSON values a field of each scalar type takes (``bool`` is no ``int`` here, nor a ``float``)."""


def _convert(hint: Any, value: Any, where: str, complete: bool) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, where, complete)
    if origin in (Union, types.UnionType):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return None
        return _convert(next(o for o in options if o is not type(None)), value, where, complete)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]", complete) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} entries, got {len(value)}")
        return tuple(
            _convert(a, v, f"{where}[{i}]", complete)
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if (
        complete
        and hint in _JSON_TYPES
        and (not isinstance(value, _JSON_TYPES[hint]) or (hint is not bool and isinstance(value, bool)))
    ):
        raise ConfigError(
            f"{where}: expected {'a number' if hint is float else hint.__name__}, got {value!r}"
        )
    if hint is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    return value


def from_dict(cls: type[T], data: dict[str, Any], where: str = "config", complete: bool = False) -> T:
    """Rebuild ``cls`` from :func:`to_dict` output.

    A field missing from ``data`` takes its default, unless ``cls.LEGACY_DEFAULTS`` names it: then it
    takes the value that reproduces what files written before the field existed meant (a run saved
    before the gait clock existed had none, so its policy observes 47 values, not the 49 of today's
    default). A key that ``cls.RETIRED_FIELDS`` names is dropped. With ``complete``, ``data`` must be
    what :func:`to_dict` writes today: every field there, each scalar of its field's JSON type.

    Raises:
        ConfigError: on a key that ``cls`` does not have (a config from another version), a value of
            the wrong shape, or (``complete``) a missing field or a scalar of another type.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected an object, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    data = {k: v for k, v in data.items() if k not in getattr(cls, "RETIRED_FIELDS", frozenset())}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)}")
    if complete and (missing := [f.name for f in dataclasses.fields(cls) if f.name not in data]):
        raise ConfigError(f"{where}: it has no {', '.join(missing)} (a config of an earlier version)")
    legacy = {k: v for k, v in getattr(cls, "LEGACY_DEFAULTS", {}).items() if k not in data}
    return cls(**legacy, **{k: _convert(hints[k], v, f"{where}.{k}", complete) for k, v in data.items()})
