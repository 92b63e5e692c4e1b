"""Verify a dataset folder against its manifest: ``landsafe dataset check DIR``.

For every manifest line: the sample folder exists; its ``SHA256SUMS`` has the
manifest's checksum and every file matches it (none missing, none extra);
``meta.json`` parses and names the sample; every EXR file has exactly the
channels, shapes and dtypes recorded in ``meta.json["layers"]``; in each file
with a validity channel, float channels hold NaN only where it is 0 (and the
primary channel is NaN exactly there); float channels of files without one
hold no NaN; labels (both sets) are on the ``(ny, nx)`` grid of the sample. Across the
dataset: no sample twice, no terrain in two splits, every terrain's
catalogue present, no sample folder missing from the manifest.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from landsafe.datasets.writer import SUMS, sha256_file, verify_sample_dir
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.exr import read_exr

__all__ = ["CheckReport", "check_dataset", "check_sample"]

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


def _check_layer(folder: Path, stem: str, schema: dict) -> list[str]:
    path = folder / schema.get("file", f"{stem}.exr")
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
        if (np.issubdtype(dt, np.floating)) != (raw[c].dtype.kind == "f"):
            problems.append(f"{path}: channel {c} stored as {raw[c].dtype}, recorded {dt}")
    if problems:
        return problems
    valid_name = schema.get("valid")
    valid = raw[valid_name].astype(bool) if valid_name else None
    if valid_name and not np.isin(raw[valid_name], (0, 1)).all():
        problems.append(f"{path}: channel {valid_name} holds values other than 0 and 1")
    for c, a in sorted(raw.items()):
        if a.dtype.kind != "f":
            continue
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


def check_sample(root: Path, line: dict) -> list[str]:
    """Problems of one sample (manifest ``line``); [] when sound."""
    folder = Path(root) / line["path"]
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
    layers = meta.get("layers", {})
    for stem in ("labels",):
        if stem not in layers:
            problems.append(f"{folder}: no {stem} layer")
    for stem, schema in sorted(layers.items()):
        problems += _check_layer(folder, stem, schema)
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
    lines = []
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
    for terrain, splits in sorted(splits_of.items()):
        if len(splits) > 1:
            report.problems.append(f"{manifest}: terrain {terrain} in splits {sorted(splits)}")
        cat = root / "terrains" / terrain / "catalogue.json"
        try:
            json.loads(cat.read_text("utf-8"))
        except FileNotFoundError:
            report.problems.append(f"{cat}: missing")
        except ValueError:
            report.problems.append(f"{cat}: not JSON")
    for seed, splits in sorted(seed_splits.items()):
        if len(splits) > 1:
            report.problems.append(f"{manifest}: terrain seed {seed} in splits {sorted(splits)}")

    from rich.progress import track

    it = track(lines, description="checking") if progress else lines
    for line in it:
        problems = check_sample(root, line)
        if problems:
            report.bad_samples.add(line["sample"])
            report.problems += problems
    listed = {line["path"] for line in lines}
    samples_dir = root / "samples"
    if samples_dir.is_dir():
        for split_dir in sorted(p for p in samples_dir.iterdir() if p.is_dir()):
            for folder in sorted(p for p in split_dir.iterdir() if p.is_dir()):
                rel = folder.relative_to(root).as_posix()
                if rel not in listed:
                    report.problems.append(f"{folder}: sample folder not in manifest.jsonl")
    return report
