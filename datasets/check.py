"""Verify a dataset folder against its manifest: ``landsafe dataset check DIR``.

For every manifest line: the sample folder exists; its ``SHA256SUMS`` has the
manifest's checksum and every file matches it (none missing, none extra);
``meta.json`` parses, names the sample and validates against the shipped JSON
Schema (``landsafe/datasets/schemas/sample-meta.schema.json``, with the
``jsonschema`` library; each failure names the sample, the JSON path and the
message); every EXR file has exactly the channels and shapes recorded in
``meta.json["layers"]``, stored as that schema version stores them (schema 2.0:
HALF masks holding 0/1, FLOAT integers holding exact integers in the recorded
dtype's range; before 2.0: UINT), and ``camera.png`` holds ``camera.counts``
(``meta["images"]``); in each file
with a validity channel, float channels hold NaN only where it is 0 (and the
primary channel is NaN exactly there); float channels of files without one
hold no NaN; labels (both sets) are on the ``(ny, nx)`` grid of the sample. Across the
dataset: no sample twice, no terrain in two splits, every terrain's
catalogue present, no sample folder missing from the manifest.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from landsafe.datasets.writer import SUMS, sha256_file, verify_sample_dir
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.exr import read_exr, storage_dtype
from landsafe.terrain.paths import UnsafePathError, check_plain_name, confined
from landsafe.terrain.png import read_png16

__all__ = ["CheckReport", "check_dataset", "check_sample", "meta_schema_problems"]

_REQUIRED = ("sample", "split", "terrain", "descent", "frame", "tier", "path", "sha256")
_PRIMARY = {"camera": "camera.Y", "lidar": "lidar.range", "radar": "radar.range"}


@dataclass
class CheckReport:
    """Outcome of :func:`check_dataset`: one message per problem, each naming its file."""

    root: Path
    samples: int = 0
    problems: list[str] = field(default_factory=list)
    bad_samples: set = field(default_factory=set)

    @property
    def ok(self) -> bool:
        return not self.problems


@lru_cache(maxsize=1)
def _validator():
    import jsonschema

    from landsafe.datasets.schema import shipped_schema_path

    schema = json.loads(shipped_schema_path().read_text("utf-8"))
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def _json_path(parts) -> str:
    out = "$"
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else f".{p}"
    return out


def meta_schema_problems(meta: dict) -> list[str]:
    """``"<JSON path>: <message>"`` for each way ``meta`` breaks the shipped JSON Schema.

    The validator is the ``jsonschema`` library's, on the shipped file
    (:func:`landsafe.datasets.schema.shipped_schema_path`); [] when valid.
    """
    errors = sorted(_validator().iter_errors(meta), key=lambda e: (list(map(str, e.absolute_path)),
                                                                  e.message))
    return [f"{_json_path(e.absolute_path)}: {_short(e.message)}" for e in errors]


def _short(message: str, limit: int = 160) -> str:
    """A jsonschema message with a long instance cut in the middle (it starts with it)."""
    if len(message) <= limit:
        return message
    return f"{message[:limit // 2 - 3]} ... {message[-(limit // 2 - 2):]}"


def _stored_as(dtype: np.dtype, schema_2: bool | None) -> tuple[str, ...]:
    """Dtypes a channel recorded as ``dtype`` may be read back as: schema 2.0's storage
    (True), the earlier one (False: UINT for masks and integers) or either (None)."""
    new = (storage_dtype(dtype).name,)
    old = ("float32", "float16") if dtype.kind == "f" else ("uint32",)
    if schema_2 is None:
        return tuple(dict.fromkeys(new + old))
    return new if schema_2 else old


def _in_sample(folder: Path, name, key: str) -> Path:
    """A file named by ``meta.json`` inside the sample folder, or UnsafePathError."""
    return confined(folder, name, where=f"{folder / 'meta.json'}: {key}",
                    what="the sample folder")


def _check_layer(folder: Path, stem: str, schema: dict, *,
                 schema_2: bool | None = True) -> list[str]:
    try:
        path = _in_sample(folder, schema.get("file", f"{stem}.exr"), f"layers.{stem}.file")
    except UnsafePathError as exc:
        return [str(exc)]
    try:
        raw = read_exr(path)
    except Exception as exc:  # OpenEXR raises its own types for damaged files
        return [f"{path}: unreadable EXR ({exc})"]
    want = schema["channels"]
    problems = []
    if set(raw) != set(want):
        problems.append(f"{path}: channels {sorted(raw)}, expected {sorted(want)}")
    for c in sorted(set(raw) & set(want)):
        shape = list(raw[c].shape)
        if shape != list(want[c]["shape"]):
            problems.append(f"{path}: channel {c} has shape {shape}, expected {want[c]['shape']}")
        dt = np.dtype(want[c]["dtype"])
        a = raw[c]
        allowed = _stored_as(dt, schema_2)
        if a.dtype.name not in allowed:
            problems.append(f"{path}: channel {c} stored as {a.dtype}, recorded {dt} "
                            f"(expected storage {' or '.join(allowed)})")
        elif dt.kind == "b" and not np.isin(a, (0, 1)).all():
            problems.append(f"{path}: mask channel {c} holds values other than 0 and 1")
        elif dt.kind in "iu" and a.size and (
                not np.isfinite(a).all() or (a != np.round(a)).any()
                or a.min() < np.iinfo(dt).min or a.max() > np.iinfo(dt).max):
            problems.append(f"{path}: integer channel {c} holds values that are not {dt} "
                            "integers")
    if problems:
        return problems
    valid_name = schema.get("valid")
    valid = raw[valid_name].astype(bool) if valid_name else None
    if valid_name and not np.isin(raw[valid_name], (0, 1)).all():
        problems.append(f"{path}: channel {valid_name} holds values other than 0 and 1")
    for c, a in sorted(raw.items()):
        if a.dtype.kind != "f" or np.dtype(want[c]["dtype"]).kind != "f":
            continue  # masks and integers were checked above
        nan = np.isnan(a)
        if valid is None:
            if nan.any():
                problems.append(f"{path}: channel {c} has {int(nan.sum())} NaN and no validity "
                                "channel")
            continue
        if (nan & valid).any():
            problems.append(f"{path}: channel {c} has {int((nan & valid).sum())} NaN where "
                            f"{valid_name} = 1")
        if np.isinf(a).any():
            problems.append(f"{path}: channel {c} has infinite values")
    primary = _PRIMARY.get(stem)
    if valid is not None and primary in raw and (np.isnan(raw[primary]) != ~valid).any():
        problems.append(f"{path}: {valid_name} differs from the finite pixels of {primary}")
    return problems


def _check_images(folder: Path, meta: dict) -> list[str]:
    """``meta["images"]`` files hold their channel (``camera.png``: the counts, shifted)."""
    problems = []
    layers = meta.get("layers", {})
    for name, rec in sorted((meta.get("images") or {}).items()):
        stem = rec["channel"].split(".", 1)[0]
        try:
            path = _in_sample(folder, name, f"images.{name}")
            value, info = read_png16(path.read_bytes())
            counts = read_exr(_in_sample(folder, layers[stem]["file"],
                                         f"layers.{stem}.file"))[rec["channel"]]
        except UnsafePathError as exc:
            problems.append(str(exc))
            continue
        except (OSError, ValueError, KeyError) as exc:
            problems.append(f"{path}: unreadable ({exc})")
            continue
        if info["bits"] != rec["bit_depth"]:
            problems.append(f"{path}: sBIT {info['bits']}, meta.json says {rec['bit_depth']}")
        want = counts.astype(np.int64) << int(rec["shift"])
        if value.shape != counts.shape or (value.astype(np.int64) != want).any():
            problems.append(f"{path}: pixels differ from {rec['channel']} << {rec['shift']}")
    return problems


def check_sample(root: Path, line: dict, *, where: str | None = None) -> list[str]:
    """Problems of one sample (manifest ``line``); [] when sound.

    A ``path`` that resolves outside ``root`` is one problem (``where`` names the
    manifest line) and nothing outside is read.
    """
    where = where or f"{Path(root) / 'manifest.jsonl'}: sample {line.get('sample')!r}: path"
    try:
        folder = confined(root, line["path"], where=where, what="the dataset folder")
    except UnsafePathError as exc:
        return [str(exc)]
    if not folder.is_dir():
        return [f"{folder}: missing sample folder"]
    sums = folder / SUMS
    if sums.exists() and sha256_file(sums) != line["sha256"]:
        return [f"{sums}: checksum differs from manifest.jsonl"]
    problems = verify_sample_dir(folder)
    if problems:
        return problems
    try:
        meta = json.loads((folder / "meta.json").read_text("utf-8"))
    except ValueError as exc:
        return [f"{folder / 'meta.json'}: not JSON ({exc})"]
    if meta.get("sample") != line["sample"]:
        problems.append(f"{folder / 'meta.json'}: sample {meta.get('sample')!r}, manifest says "
                        f"{line['sample']!r}")
    # no schema_version: an older sample (either storage is accepted) or a broken one
    schema_2 = True if "schema_version" in meta else None
    if not schema_2:  # one line, not one per key the older layout lacks
        problems.append(f"{folder / 'meta.json'}: no schema_version (a sample from before "
                        "schema 2.0; rebuild the dataset for self-describing files)")
        invalid = False
    else:
        invalid = meta_schema_problems(meta)
        problems += [f"{folder / 'meta.json'}: {p}" for p in invalid]
    try:
        problems += _check_files(folder, meta, schema_2)
    except (KeyError, TypeError, AttributeError, ValueError) as exc:
        if not invalid:
            raise
        problems.append(f"{folder}: files not checked against the invalid meta.json ({exc!r})")
    return problems


def _check_files(folder: Path, meta: dict, schema_2: bool | None) -> list[str]:
    """The files of a sample against its ``meta.json``: layers, images, grid, sensor shapes."""
    problems = []
    layers = meta.get("layers", {})
    for stem in ("labels",):
        if stem not in layers:
            problems.append(f"{folder}: no {stem} layer")
    for stem, schema in sorted(layers.items()):
        problems += _check_layer(folder, stem, schema, schema_2=schema_2)
    problems += _check_images(folder, meta)
    grid = meta.get("grid", {})
    for stem in ("labels", "labels_terrain"):  # both label sets are on the sample's grid
        if stem not in layers:
            continue
        for c, info in layers[stem]["channels"].items():
            if info["shape"] != [grid.get("ny"), grid.get("nx")]:
                problems.append(f"{folder / (stem + '.exr')}: {c} shape {info['shape']} is not "
                                f"the grid's (ny, nx) = ({grid.get('ny')}, {grid.get('nx')})")
    sensors = meta.get("onboard", {}).get("sensors", {})
    for stem, primary in _PRIMARY.items():
        want = sensors.get(stem, {}).get("shape")
        if stem in layers and want is not None:
            got = layers[stem]["channels"][primary]["shape"]
            if list(got) != list(want):
                problems.append(f"{folder / (stem + '.exr')}: shape {got} but the sensor's "
                                f"is {want}")
    return problems


def check_dataset(root: str | Path, *, progress: bool = False) -> CheckReport:
    """Verify every sample of the dataset at ``root`` (see the module docstring).

    Raises
    ------
    LandsafeError
        If ``root`` is not a dataset folder at all (no such directory, or no
        ``manifest.jsonl`` in it): a usage error, not a damaged dataset.
    """
    root = Path(root)
    manifest = root / "manifest.jsonl"
    if not root.is_dir():
        raise LandsafeError(f"dataset check: {root}: no such directory")
    if not manifest.is_file():
        raise LandsafeError(
            f"dataset check: {root}: not a dataset (no manifest.jsonl; a build writes it "
            "when it finishes: rerun the build to complete an interrupted one)")
    report = CheckReport(root=root)
    lines, numbers = [], []
    for i, text in enumerate(manifest.read_text("utf-8").splitlines(), 1):
        if not text.strip():
            continue
        try:
            line = json.loads(text)
        except ValueError:
            report.problems.append(f"{manifest}:{i}: not JSON")
            continue
        missing = [k for k in _REQUIRED if k not in line]
        if missing:
            report.problems.append(f"{manifest}:{i}: missing keys {missing}")
            continue
        lines.append(line)
        numbers.append(i)
    report.samples = len(lines)
    for name in ("recipe.toml", "README.md"):
        if not (root / name).exists():
            report.problems.append(f"{root / name}: missing")

    seen: dict = defaultdict(list)
    splits_of: dict = defaultdict(set)
    seed_splits: dict = defaultdict(set)
    for line in lines:
        seen[line["sample"]].append(line["path"])
        splits_of[line["terrain"]].add(line["split"])
        if "terrain_seed" in line:
            seed_splits[line["terrain_seed"]].add(line["split"])
        if not line["path"].startswith(f"samples/{line['split']}/"):
            report.problems.append(f"{root / line['path']}: not under samples/{line['split']}/")
    for sid, paths in sorted(seen.items()):
        if len(paths) > 1:
            report.problems.append(f"{manifest}: sample {sid} listed {len(paths)} times")
            report.bad_samples.add(sid)
    for terrain, splits in sorted(splits_of.items(), key=lambda kv: str(kv[0])):
        if len(splits) > 1:
            report.problems.append(f"{manifest}: terrain {terrain} in splits {sorted(splits)}")
        cat = root / "terrains" / str(terrain) / "catalogue.json"
        try:
            check_plain_name(terrain, where=f"{manifest}: terrain")
            cat = confined(root, f"terrains/{terrain}/catalogue.json",
                           where=f"{manifest}: terrain {terrain}", what="the dataset folder")
            json.loads(cat.read_text("utf-8"))
        except UnsafePathError as exc:
            report.problems.append(str(exc))
        except FileNotFoundError:
            report.problems.append(f"{cat}: missing")
        except ValueError:
            report.problems.append(f"{cat}: not JSON")
    for seed, splits in sorted(seed_splits.items()):
        if len(splits) > 1:
            report.problems.append(f"{manifest}: terrain seed {seed} in splits {sorted(splits)}")

    from rich.progress import track

    numbered = list(zip(numbers, lines, strict=True))
    it = track(numbered, description="checking") if progress else numbered
    for i, line in it:
        problems = check_sample(root, line, where=f"{manifest} line {i}: path")
        if problems:
            report.bad_samples.add(line["sample"])
            report.problems += problems
    listed = {line["path"] for line in lines}
    samples_dir = root / "samples"
    links = [p for p in [samples_dir, root / "terrains"] if p.is_symlink()]
    if samples_dir.is_dir() and not links:
        split_dirs = sorted(samples_dir.iterdir())
        links += [p for p in split_dirs if p.is_symlink()]
        for split_dir in (p for p in split_dirs if p.is_dir() and not p.is_symlink()):
            folders = sorted(split_dir.iterdir())
            links += [p for p in folders if p.is_symlink()]
            for folder in (p for p in folders if p.is_dir() and not p.is_symlink()):
                rel = folder.relative_to(root).as_posix()
                if rel not in listed:
                    report.problems.append(f"{folder}: sample folder not in manifest.jsonl")
    report.problems += [f"{p}: a symbolic link (to {os.readlink(p)}); a dataset holds none"
                        for p in links]
    return report
