"""TOML configs validated into dataclasses.

Every config object in landsafe (terrain specs, sensor specs, lander specs,
dataset recipes) is a frozen-ish dataclass. :func:`from_mapping` builds one
from a plain mapping (a parsed TOML table), recursing into nested dataclass
fields, and raises :class:`ConfigError` naming the key, the value and what is
allowed. Numeric limits are declared next to the field::

    amplitude_m: float = field(default=20.0, metadata=bounds(0, 1e4))

so the check and the documentation of the allowed range live in one place.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

__all__ = [
    "LandsafeError",
    "ConfigError",
    "bounds",
    "choices",
    "from_mapping",
    "load_toml",
    "to_mapping",
    "validate",
]

T = TypeVar("T")


class LandsafeError(Exception):
    """Base class of the errors that the CLI reports as one line (exit code 2)."""


class ConfigError(LandsafeError, ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


def bounds(lo: float | None = None, hi: float | None = None, *, doc: str = "") -> dict:
    """Field metadata: inclusive numeric range ``[lo, hi]`` (``None`` = open)."""
    return {"bounds": (lo, hi), "doc": doc}


def choices(*allowed: str, doc: str = "") -> dict:
    """Field metadata: the value must be one of ``allowed``."""
    return {"choices": tuple(allowed), "doc": doc}


def _describe_bounds(lo, hi) -> str:
    if lo is not None and hi is not None:
        return f"a number in [{lo}, {hi}]"
    if lo is not None:
        return f"a number >= {lo}"
    return f"a number <= {hi}"


def _check_value(key: str, value: Any, tp: Any, meta: Mapping) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    # Optional[X] / X | None
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        if len(non_none) == 1:
            return _check_value(key, value, non_none[0], meta)
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        return from_mapping(tp, value, _path=key)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} = {value!r}: expected true or false")
        return value
    if tp in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} = {value!r}: expected {_describe(tp, meta)}")
        if tp is int and not float(value).is_integer():
            raise ConfigError(f"{key} = {value!r}: expected an integer")
        value = tp(value)
        lo, hi = meta.get("bounds", (None, None))
        if (lo is not None and value < lo) or (hi is not None and value > hi) or value != value:
            raise ConfigError(f"{key} = {value!r}: expected {_describe_bounds(lo, hi)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} = {value!r}: expected a string")
        allowed = meta.get("choices")
        if allowed and value not in allowed:
            raise ConfigError(f"{key} = {value!r}: expected one of {', '.join(allowed)}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} = {value!r}: expected a list")
        if origin is tuple and args and args[-1] is not Ellipsis and len(args) != len(value):
            raise ConfigError(f"{key} = {value!r}: expected a list of {len(args)} values")
        item_types = (
            [args[0]] * len(value)
            if (origin is list or (args and args[-1] is Ellipsis))
            else list(args)
        )
        out = [
            _check_value(f"{key}[{i}]", v, it if it is not Any else type(v), meta)
            for i, (v, it) in enumerate(zip(value, item_types or [Any] * len(value), strict=False))
        ]
        return tuple(out) if origin is tuple else out
    return value


def _describe(tp, meta) -> str:
    lo, hi = meta.get("bounds", (None, None))
    if lo is None and hi is None:
        return "an integer" if tp is int else "a number"
    return _describe_bounds(lo, hi)


def from_mapping(cls: type[T], data: Mapping[str, Any], *, _path: str = "") -> T:
    """Build dataclass ``cls`` from ``data``, validating every key.

    Unknown keys, wrong types and out-of-range numbers raise
    :class:`ConfigError` with the dotted key path, the value and the allowed
    range. Missing keys take the dataclass default. ``__post_init__`` checks
    that raise ``ValueError`` are re-raised as :class:`ConfigError`.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{_path or cls.__name__}: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f" in [{_path}]" if _path else ""
        raise ConfigError(
            f"unknown key {unknown[0]!r}{where}; allowed keys: {', '.join(sorted(fields))}"
        )
    kwargs = {}
    for name, value in data.items():
        key = f"{_path}.{name}" if _path else name
        kwargs[name] = _check_value(key, value, hints[name], fields[name].metadata)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        where = f"[{_path}] " if _path else ""
        raise ConfigError(f"{where}{exc}") from None


def validate(obj: Any, *, _path: str = "") -> None:
    """Check the bounds/choices metadata of an already-built dataclass instance.

    Call it from ``__post_init__`` so objects built in Python get the same
    checks as objects read from TOML.
    """
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{_path}.{f.name}" if _path else f.name
        if f.metadata and value is not None and not dataclasses.is_dataclass(value):
            _check_value(key, value, hints[f.name], f.metadata)


def to_mapping(obj: Any) -> dict:
    """Plain-dict (JSON/TOML-able) form of a config dataclass."""
    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        return v
    return conv(obj)


def load_toml(path: str | Path) -> dict:
    """Read a TOML file, turning parse errors into :class:`ConfigError`."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None
