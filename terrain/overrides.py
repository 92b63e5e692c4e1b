"""``--set key=value``: command-line overrides of a TOML config, checked against its schema.

An override is a dotted key into the config's tables and a TOML value::

    rig.camera.shape=[256,256]     seed=7     splits.train=4     body=moon

:func:`parse_override` reads one: the key with TOML's own dotted-key grammar (so a
quoted part such as ``terrain.vary."rocks.abundance"`` works), the value as a TOML
value (``[256,256]``, ``true``, ``"text"``, ``{a = 1}``); a bare word that is no
TOML value (``moon``, ``/data/site.tif``) is taken as a string. :func:`check_key`
walks the key through the config's dataclasses before anything is built, so a
misspelt key names itself and the keys allowed there; :func:`apply_overrides`
writes the values into a copy of the parsed file, which the caller then
validates with the code that validates the file (:func:`validate_overridden`
says which override a failure comes from). Errors are one-line
:class:`~landsafe.terrain.config.ConfigError` s that start with ``--set KEY=VALUE``.
"""

from __future__ import annotations

import copy
import dataclasses
import re
import tomllib
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from landsafe.terrain.config import ConfigError

__all__ = ["Override", "parse_override", "check_key", "apply_overrides",
           "validate_overridden"]

T = TypeVar("T")

#: A value that is no TOML but reads as one word is a string (``moon``, ``a/b.tif``).
_BARE_WORD = re.compile(r"[A-Za-z0-9_.:/\\+~@%-]+")


@dataclass(frozen=True)
class Override:
    """One ``--set``: the text as given, the key's path and the parsed value."""

    text: str
    path: tuple[str, ...]
    value: Any

    @property
    def key(self) -> str:
        return ".".join(self.path)

    def error(self, message: str) -> ConfigError:
        return ConfigError(f"--set {self.text}: {message}")


def _leaf_path(doc: dict) -> tuple[str, ...] | None:
    """The path of the only leaf of a parsed ``key = 0`` document (None if it has several)."""
    path: list[str] = []
    node: Any = doc
    while isinstance(node, dict):
        if len(node) != 1:
            return None
        (k, node), = node.items()
        path.append(k)
    return tuple(path)


def parse_override(text: str) -> Override:
    """Parse ``KEY=VALUE`` (see the module docstring); a malformed one is a ConfigError."""
    key, sep, raw = str(text).partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text}: expected KEY=VALUE (a dotted key such as "
                          "rig.camera.shape, then = and a TOML value)")
    try:
        path = _leaf_path(tomllib.loads(f"{key} = 0"))
    except tomllib.TOMLDecodeError:
        path = None
    if not path:
        raise ConfigError(f"--set {text}: {key!r} is not a dotted key (expected names joined "
                          "by dots, such as rig.camera.shape)")
    if not raw:
        raise ConfigError(f"--set {text}: no value after '=' (expected a TOML value)")
    try:
        doc = tomllib.loads(f"v = {raw}")
        if set(doc) != {"v"}:
            raise tomllib.TOMLDecodeError("more than one value")
        value = doc["v"]
    except tomllib.TOMLDecodeError as exc:
        if not _BARE_WORD.fullmatch(raw):
            raise ConfigError(f"--set {text}: {raw!r} is not a TOML value ({exc}); write "
                              "numbers, true/false, [lists] or \"quoted strings\"") from None
        value = raw
    return Override(text=str(text), path=path, value=value)


def _field_type(tp: Any) -> Any:
    """``X`` of ``X | None``; any other type as it is."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


def _is_table(tp: Any) -> bool:
    return tp is dict or typing.get_origin(tp) in (dict, Mapping) or (
        dataclasses.is_dataclass(tp) and isinstance(tp, type))


def check_key(override: Override, root: type, *, tables: Mapping[str, type | None] = (),
              flat: Sequence[str] = ()) -> None:
    """Walk ``override``'s key through dataclass ``root``; an unknown key is a ConfigError.

    ``tables`` maps the dotted key of a plain-table field (``rig``) to the dataclass
    that consumes it (``SensorRig``), or to ``None`` for a free-form table.
    ``flat`` lists tables whose keys are themselves dotted keys of the class of
    ``tables`` (``terrain.vary``: ``"rocks.abundance" = [lo, hi]``).
    """
    tables = dict(tables)
    cls: type | None = root
    walked: list[str] = []
    parts = list(override.path)
    i = 0
    while i < len(parts):
        if ".".join(walked) in flat:  # the rest are dotted keys of that table's class
            parts = parts[:i] + [p for part in parts[i:] for p in part.split(".")]
        seg = parts[i]
        if cls is None:  # free-form table: anything goes below it
            return
        names = [f.name for f in dataclasses.fields(cls) if f.init]
        here = ".".join([*walked, seg])
        if seg not in names:
            raise override.error(f"unknown key {here}; expected one of {', '.join(names)}")
        walked.append(seg)
        tp = _field_type(typing.get_type_hints(cls)[seg])
        if here in tables:
            cls = tables[here]
        elif dataclasses.is_dataclass(tp) and isinstance(tp, type):
            cls = tp
        elif _is_table(tp):
            cls = None
        elif i < len(parts) - 1:
            raise override.error(f"{here} is a value, not a table: expected "
                                 f"--set {here}=VALUE")
        i += 1


def apply_overrides(data: Mapping, overrides: Sequence[Override], *,
                    flat: Sequence[str] = ()) -> dict:
    """A deep copy of ``data`` with every override's value set at its key, in order.

    Missing tables on the way are created; a value on the way that is not a table
    is a ConfigError. Below a ``flat`` table (``terrain.vary``) the rest of the key
    is one dotted key (``"rocks.abundance"``), as the files write it.
    """
    out = copy.deepcopy(dict(data))
    for o in overrides:
        path = list(o.path)
        for prefix in flat:
            n = len(prefix.split("."))
            if ".".join(path[:n]) == prefix and len(path) > n:
                rest = ".".join(path[n:])
                _drop_nested(_table(out, path[:n], o), rest.split("."))
                path = [*path[:n], rest]
                break
        _table(out, path[:-1], o)[path[-1]] = copy.deepcopy(o.value)
    return out


def _table(root: dict, path: Sequence[str], o: Override) -> dict:
    node = root
    for i, seg in enumerate(path):
        nxt = node.setdefault(seg, {})
        if not isinstance(nxt, dict):
            raise o.error(f"{'.'.join(path[:i + 1])} = {nxt!r} is a value, not a table")
        node = nxt
    return node


def _drop_nested(table: dict, parts: Sequence[str]) -> None:
    """Remove ``a.b.c`` written as nested tables (``a = {b = {c = ...}}``) from ``table``."""
    node = table
    for seg in parts[:-1]:
        node = node.get(seg)
        if not isinstance(node, dict):
            return
    node.pop(parts[-1], None)


def validate_overridden(base: Mapping, overrides: Sequence[Override],
                        build: Callable[[dict], T], *, where: str,
                        flat: Sequence[str] = ()) -> T:
    """``build(base with overrides)``, a failure named by the override it comes from.

    ``build`` is the validation of the file (it raises ConfigError). When the
    overridden mapping fails and the file alone does not, the first override that
    fails on its own with the same error is named (``--set splits.train=-1: ...``),
    otherwise all of them (their combination fails). When the file fails too, the message names the
    file (``where``) and the overrides.
    """
    try:
        return build(apply_overrides(base, overrides, flat=flat))
    except ConfigError as exc:
        final = exc
    if not overrides:
        raise final
    texts = " ".join(f"--set {o.text}" for o in overrides)
    try:
        build(apply_overrides(base, [], flat=flat))
    except ConfigError:
        raise ConfigError(f"{where} with {texts}: {final}") from None
    for o in overrides:
        try:
            build(apply_overrides(base, [o], flat=flat))
        except ConfigError as exc:
            if str(exc) == str(final):  # this one alone fails as the whole does
                raise o.error(str(exc)) from None
    raise ConfigError(f"{texts}: {final}") from None
