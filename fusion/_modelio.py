"""JSON files of the engines' fitted models (never pickle).

One small helper behind :meth:`FuzzyEngine.save` / ``load``,
:class:`~landsafe.fusion.decision.LearnedFusion` and the Bayes engines: a file
is written to a temporary name in its folder and renamed over the target (so a
reader never sees half a model), and reading one turns every way it can be
wrong (missing, unreadable, not JSON, not an object, another schema or schema
version) into a :class:`~landsafe.terrain.config.ConfigError` naming the file.
Writes go through the project's one atomic writer, :mod:`landsafe.terrain.fileio`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

from landsafe.terrain.config import ConfigError
from landsafe.terrain.fileio import atomic_write_text

__all__ = ["check_schema", "read_model", "write_model"]


def write_model(path, data: Mapping) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically (temp file, fsync, rename)."""
    path = Path(path)
    atomic_write_text(path, json.dumps(data, indent=1))
    return path


def check_schema(data, schema: str, version: int, what: str) -> None:
    """Raise ConfigError unless ``data`` is a mapping with this ``schema`` and ``schema_version``.

    ``what`` names the model in the message (e.g. ``"fuzzy model /tmp/f.json"``).
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{what}: expected a JSON object with schema {schema!r}, got "
                          f"{type(data).__name__}")
    if data.get("schema") != schema:
        raise ConfigError(f"{what}: schema {data.get('schema')!r} is not allowed; expected "
                          f"{schema!r}")
    if data.get("schema_version") != version:
        raise ConfigError(f"{what}: schema_version {data.get('schema_version')!r} is not "
                          f"allowed; expected {version}")


def read_model(path, *, what: str, schema: str | None = None, version: int | None = None):
    """The JSON content of ``path``; with ``schema`` also checked by :func:`check_schema`.

    Raises
    ------
    ConfigError
        The file is missing or unreadable, is not JSON, or (with ``schema``) holds
        another schema or version; the message names ``what`` and the path.
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{what} {path}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{what} {path}: cannot read ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{what} {path}: not JSON ({exc})") from None
    if schema is not None:
        check_schema(data, schema, version, f"{what} {path}")
    return data
