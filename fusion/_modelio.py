"""JSON files of the engines' fitted models (never pickle): the boundary reader and writer.

:func:`write_model` writes a file to a temporary name in its folder and renames
it over the target (so a reader never sees half a model), through the
project's one atomic writer, :mod:`landsafe.terrain.fileio`.

:func:`read_json_file` is where a model file (and ``metrics.json``) enters:
bytes, bounded in size, decoded as UTF-8 strictly, nesting depth bounded
before parsing, parsed as JSON with duplicate keys and non-finite numbers
(``NaN``, ``Infinity``) refused, and the top level an object. Every way a file
can be wrong is a :class:`~landsafe.terrain.config.ConfigError` of one line,
``<file>: <key path>: <value>: <what was expected>``; :func:`describe` turns a
pydantic ``ValidationError`` of the schemas (:mod:`landsafe.fusion.model_schema`)
into the same line.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from pathlib import Path

from landsafe.terrain.config import ConfigError
from landsafe.terrain.fileio import atomic_write_text

__all__ = ["MAX_DEPTH", "MAX_MODEL_BYTES", "FieldProblem", "describe", "key_path",
           "read_json_file", "short_value", "write_model"]

#: A model file larger than this is refused before it is parsed (a trained model of
#: the ``small`` recipe is about 2 MB; the ceiling engine's trees are most of it).
MAX_MODEL_BYTES = 64 * 1024 * 1024
#: Deepest nesting of arrays and objects a file may have (a model has 9 levels).
MAX_DEPTH = 64

_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)
_BRACKET = re.compile(r"[\[\]{}]")
_PLAIN_KEY = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


class FieldProblem(ValueError):
    """A value that breaks the schema, at ``loc`` below the object that raised it.

    Raised inside the schemas' validators; :func:`describe` joins ``loc`` to the
    location pydantic reports, so the message names the full key path.
    """

    def __init__(self, loc, value, expected: str):
        super().__init__(expected)
        self.loc = tuple(loc)
        self.value = value
        self.expected = expected


def write_model(path, data: Mapping) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically (temp file, fsync, rename)."""
    path = Path(path)
    atomic_write_text(path, json.dumps(data, indent=1, allow_nan=False))
    return path


def key_path(loc) -> str:
    """``("a", "b", 3, "c")`` -> ``a.b[3].c``; an odd key is quoted; "(top level)" for ``()``."""
    out = ""
    for part in loc:
        if isinstance(part, int) and not isinstance(part, bool):
            out += f"[{part}]"
        elif part == "[key]":
            out += " (key)"
        else:
            part = str(part)
            name = part if _PLAIN_KEY.match(part) else json.dumps(part[:64])
            out += f".{name}" if out else name
    return out or "(top level)"


def short_value(v, limit: int = 60) -> str:
    """A value as JSON, cut to about ``limit`` characters (a long array shows its length)."""
    if isinstance(v, float) and not math.isfinite(v):
        return "NaN" if math.isnan(v) else ("Infinity" if v > 0 else "-Infinity")
    if isinstance(v, list) and len(v) > 6:
        head = ", ".join(short_value(x, 16) for x in v[:4])
        return f"[{head}, ... ({len(v)} items)]"
    if isinstance(v, Mapping) and len(v) > 6:
        return "{" + ", ".join(json.dumps(str(k))[:24] for k in list(v)[:4]) + \
            f", ... ({len(v)} keys)}}"
    try:
        text = json.dumps(v, ensure_ascii=False, allow_nan=True, default=repr)
    except (TypeError, ValueError, RecursionError):
        text = repr(v)
    return text if len(text) <= limit else text[:limit - 3] + "..."


#: pydantic error types whose message names a Python type, in JSON's words.
_TYPES = {"model_type": "expected a JSON object", "dict_type": "expected a JSON object",
          "model_attributes_type": "expected a JSON object",
          "list_type": "expected a JSON array", "float_type": "expected a number",
          "int_type": "expected an integer", "string_type": "expected a string",
          "bool_type": "expected true or false", "finite_number": "expected a finite number"}
_EXPECT = re.compile(r"^(Input|List|Dictionary|String|Tuple|Object|Value) should (be|have) ")


def describe(exc, source: str) -> str:
    """The first error of a pydantic ``ValidationError`` as ``source: key: value: expected``."""
    err = exc.errors(include_url=False)[0]
    loc, value = tuple(err["loc"]), err.get("input")
    problem = (err.get("ctx") or {}).get("error")
    if isinstance(problem, FieldProblem):
        return f"{source}: {key_path(loc + problem.loc)}: {short_value(problem.value)}: " \
               f"{problem.expected}"
    kind, msg = err["type"], err["msg"]
    if kind == "missing":
        return f"{source}: {key_path(loc)}: missing: expected this key"
    if kind == "extra_forbidden":
        return f"{source}: {key_path(loc)}: {short_value(value)}: unknown key (not in the " \
               "schema; a misspelt or edited file?)"
    if kind == "string_pattern_mismatch":
        msg = f"expected a string matching {(err.get('ctx') or {}).get('pattern')}"
    msg = _TYPES.get(kind) or _EXPECT.sub("expected ", msg.removeprefix("Value error, "))
    msg = msg.replace(" after validation", "")
    return f"{source}: {key_path(loc)}: {short_value(value)}: {msg}"


class _Dup(dict):
    """A JSON object that had duplicate keys (``dups``); only made when there are some."""

    dups: list


def _pairs(pairs):
    d = dict(pairs)
    if len(d) == len(pairs):
        return d
    seen: set = set()
    out = _Dup(d)
    out.dups = [k for k, _ in pairs if k in seen or seen.add(k)]
    return out


def _first_bad(node, loc=()):
    """(loc, value, expected) of the first duplicate key or non-finite number, or None."""
    if isinstance(node, dict):
        if isinstance(node, _Dup):
            key = node.dups[0]
            return loc + (key,), node[key], "duplicate key: expected each key once per object"
        for k, v in node.items():
            if isinstance(v, (dict, list, float)):
                bad = _first_bad(v, loc + (k,))
                if bad:
                    return bad
    elif isinstance(node, list):
        for i, v in enumerate(node):
            if isinstance(v, (dict, list, float)):
                bad = _first_bad(v, loc + (i,))
                if bad:
                    return bad
    elif isinstance(node, float) and not math.isfinite(node):
        return loc, node, "expected a finite number (NaN and Infinity are not JSON numbers)"
    return None


def _depth_exceeds(text: str, limit: int) -> int | None:
    """The offset where the nesting of arrays / objects passes ``limit``, or None."""
    depth = 0
    stripped = _STRING.sub(lambda m: " " * len(m.group()), text)  # offsets kept
    for m in _BRACKET.finditer(stripped):
        if m.group() in "[{":
            depth += 1
            if depth > limit:
                return m.start()
        else:
            depth -= 1
    return None


def read_json_file(path, *, what: str, max_bytes: int = MAX_MODEL_BYTES,
                   max_depth: int = MAX_DEPTH) -> dict:
    """The JSON object in ``path``, read at the boundary.

    Parameters
    ----------
    path : path
    what : str
        What the file is, for messages ("model", "metrics").
    max_bytes, max_depth : int
        Larger or deeper files are refused before they are parsed.

    Raises
    ------
    ConfigError
        One line naming the file: missing, unreadable, too large, not UTF-8, too
        deep, not JSON, a duplicate key or a non-finite number (with its key path),
        or not an object.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder; expected a {what} file (JSON)") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(raw) > max_bytes:
        raise ConfigError(f"{path}: larger than {max_bytes} bytes; expected a {what} file "
                          f"(at most {max_bytes // 2**20} MiB)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: byte {exc.start}: {raw[exc.start:exc.start + 1]!r}: "
                          f"expected UTF-8 text (a {what} file is JSON)") from None
    where = _depth_exceeds(text, max_depth)
    if where is not None:
        raise ConfigError(f"{path}: character {where}: nesting deeper than {max_depth} "
                          f"levels; expected a {what} file")
    try:
        data = json.loads(text, object_pairs_hook=_pairs)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not JSON (line {exc.lineno} column {exc.colno}: "
                          f"{exc.msg})") from None
    except RecursionError:  # only reachable with a max_depth above the parser's own limit
        raise ConfigError(f"{path}: nesting too deep; expected a {what} file") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: (top level): {short_value(data)}: expected a JSON object "
                          f"(a {what} file)")
    bad = _first_bad(data)
    if bad:
        loc, value, expected = bad
        raise ConfigError(f"{path}: {key_path(loc)}: {short_value(value)}: {expected}")
    return data
