"""Encode a rendered sample into its files and commit them atomically.

A sample folder holds one multi-channel EXR per layer group (``camera.exr``,
``lidar.exr``, ``radar.exr``, ``truth_<sensor>.exr``, ``labels.exr``), each
with its self-describing header (:func:`landsafe.datasets.layers.layer_attributes`),
the 16-bit ``camera.png`` where the camera is active (``meta["images"]``), a
``meta.json`` and a ``SHA256SUMS`` file in the format of ``sha256sum`` (so
``sha256sum -c SHA256SUMS`` verifies a sample by hand). The folder is written
under ``<root>/.partial/`` and renamed into place only when complete, so a
sample folder either exists whole or not at all.

The dataset's index, ``manifest.jsonl``, holds one :func:`manifest_line` per
committed sample. :func:`write_sample` writes one sample folder on its own (what
``landsafe render frame`` writes: the same files, previews beside them).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from landsafe.datasets.layers import encode_images, image_channels, layer_attributes
from landsafe.datasets.plan import SampleTask
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.exr import write_exr
from landsafe.terrain.fileio import atomic_write_bytes, json_safe
from landsafe.terrain.paths import (
    check_no_symlinks,
    check_plain_name,
    open_nofollow,
    safe_dir,
    safe_file,
)

__all__ = [
    "BuildError",
    "check_sample_target",
    "SampleData",
    "encode_sample",
    "commit_sample",
    "commit_terrain_files",
    "write_sample",
    "dumps_json",
    "sha256_bytes",
    "sha256_file",
    "parse_sha256sums",
    "verify_sample_dir",
    "manifest_line",
    "MANIFEST",
    "PARTIAL",
    "SUMS",
]

#: Folder (under the dataset root) where samples are assembled before the rename.
PARTIAL = ".partial"
#: Per-sample checksum file, ``sha256sum`` format.
SUMS = "SHA256SUMS"
#: The dataset index under the root: one :func:`manifest_line` (JSON) per sample.
MANIFEST = "manifest.jsonl"


class BuildError(LandsafeError):
    """The build cannot proceed (every sample failed, another build holds the folder...)."""


@dataclass
class SampleData:
    """What a renderer returns for one sample.

    Attributes
    ----------
    layers : dict
        File stem (``"camera"``, ``"truth_lidar"``, ``"labels"``) to a dict of
        EXR channel name to ``(H, W)`` array.
    meta : dict
        JSON-able metadata, written as ``meta.json`` (sorted keys).
    terrain_files : dict
        File name to bytes, written once per terrain under ``terrains/<id>/``.
    summary : dict
        Small numbers copied into the manifest line (e.g. ``safe_fraction``).
    files : dict
        Further files of the sample folder, name to bytes (PNG previews of a
        single rendered frame; none in a dataset), listed in ``SHA256SUMS``.
    """

    layers: dict[str, dict[str, np.ndarray]]
    meta: dict
    terrain_files: dict[str, bytes] = field(default_factory=dict)
    summary: dict = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict)


def dumps_json(obj, *, indent: int | None = 1) -> str:
    """Deterministic JSON: sorted keys, no NaN (written as null), trailing newline."""
    return json.dumps(json_safe(obj), sort_keys=True, indent=indent, allow_nan=False,
                      ensure_ascii=False) + "\n"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _sums_text(files: dict[str, bytes]) -> str:
    return "".join(f"{sha256_bytes(b)}  {name}\n" for name, b in sorted(files.items()))


def parse_sha256sums(text: str) -> dict[str, str]:
    """``SHA256SUMS`` text to ``{file name: hex digest}``; ValueError if malformed."""
    out = {}
    for line in text.splitlines():
        digest, sep, name = line.partition("  ")
        if not sep or len(digest) != 64 or not name:
            raise ValueError(f"malformed line {line!r}")
        out[name] = digest
    return out


def encode_sample(data: SampleData) -> dict[str, bytes]:
    """Every file of a sample folder as bytes, ``SHA256SUMS`` included.

    Deterministic: the same ``data`` gives the same bytes.
    """
    files: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory(prefix="landsafe-sample-") as tmp:
        for stem, channels in sorted(image_channels(data.layers).items()):
            p = Path(tmp) / f"{stem}.exr"
            write_exr(p, channels,
                      attributes=layer_attributes(stem, data.layers[stem], data.meta))
            files[p.name] = p.read_bytes()
    files.update(encode_images(data.layers, data.meta))
    files["meta.json"] = dumps_json(data.meta).encode("utf-8")
    clash = sorted(set(data.files) & (set(files) | {SUMS}))
    if clash:
        raise ValueError(f"SampleData.files: {clash[0]!r} is a file the sample writes itself")
    files.update(data.files)
    files[SUMS] = _sums_text(files).encode("utf-8")
    return files


def manifest_line(task: SampleTask, meta: dict, digest: str) -> dict:
    """The manifest record of a committed sample."""
    return {
        "sample": task.sample_id,
        "split": task.split,
        "terrain": task.terrain_id,
        "terrain_seed": task.stream("terrain").seed,
        "descent": task.descent,
        "frame": task.frame,
        "tier": int(meta.get("tier", task.tier)),
        "altitude_m": meta.get("altitude_m", task.altitude_m),
        "path": task.path,
        "sha256": digest,
        **({"renderer": meta["renderer"]} if "renderer" in meta else {}),
        **{k: v for k, v in sorted(meta.get("summary", {}).items())},
    }


def _write_fsync(path: Path, data: bytes) -> None:
    # a new file in a new folder: O_EXCL and O_NOFOLLOW, so nothing planted is written through
    with os.fdopen(open_nofollow(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL), "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def commit_sample(root: str | Path, relpath: str, files: dict[str, bytes], *,
                  partial: str | Path | None = None) -> str:
    """Write ``files`` as the folder ``root/relpath``, atomically; return the manifest digest.

    The folder is assembled under ``partial`` (default ``root/.partial``, on the
    same file system) and renamed into place. An existing folder at ``relpath``
    (a corrupt sample being redone) is moved aside first and deleted after the rename.
    No symbolic link below ``root`` is followed (:func:`landsafe.terrain.paths.safe_dir`):
    a link at ``.partial``, at a folder of ``relpath`` or at the sample folder is an
    :class:`~landsafe.terrain.paths.UnsafePathError`; ``relpath`` cannot climb out of
    ``root`` and every file name is a plain name.

    Returns
    -------
    str
        SHA-256 of the sample's ``SHA256SUMS`` (which lists every other file's
        digest): the sample checksum recorded in ``manifest.jsonl``.
    """
    root = Path(root)
    for name in files:
        check_plain_name(name, where=f"{root / relpath}: file")
    safe_dir(root, relpath.rpartition("/")[0])
    final = check_no_symlinks(root, relpath)  # inside root (no '..', not absolute), no link
    partial = safe_dir(root, PARTIAL) if partial is None else Path(partial)
    tag = f"{relpath.replace('/', '_')}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
    tmp = partial / tag
    tmp.mkdir()
    try:
        for name, blob in sorted(files.items()):
            _write_fsync(tmp / name, blob)
        trash = None
        if final.exists():
            trash = partial / f"old.{tag}"
            os.rename(final, trash)
        os.rename(tmp, final)
        if trash is not None:
            shutil.rmtree(trash, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return sha256_bytes(files[SUMS])


def check_sample_target(folder: str | Path) -> None:
    """Raise BuildError unless :func:`write_sample` may write ``folder``.

    Absent, empty or a sample folder (``meta.json`` and ``SHA256SUMS``) is fine;
    a file, or a folder holding anything else, is refused (call it before the work).
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise BuildError(f"{folder}: exists and is not a folder")
    if folder.is_dir() and any(folder.iterdir()) and not (
            (folder / "meta.json").is_file() and (folder / "SHA256SUMS").is_file()):
        raise BuildError(f"{folder}: exists and is not a sample folder (no meta.json and "
                         "SHA256SUMS); refusing to replace it: choose a new --out")


def write_sample(folder: str | Path, data: SampleData) -> list[Path]:
    """Write one sample as the folder ``folder`` (atomically), outside any dataset.

    The files are :func:`encode_sample`'s (a dataset sample's, plus ``data.files``),
    assembled in a hidden sibling folder and renamed into place; an existing
    ``folder`` is replaced only if it is empty or a sample folder itself (it has
    ``meta.json`` and ``SHA256SUMS``): any other folder is refused, never deleted.
    ``data.terrain_files`` are not written (a dataset keeps them once per terrain).

    Returns
    -------
    list of Path
        The files written, sorted by name.
    """
    folder = Path(folder)
    check_sample_target(folder)
    files = encode_sample(data)
    folder.parent.mkdir(parents=True, exist_ok=True)
    partial = Path(tempfile.mkdtemp(prefix=f".{folder.name}.partial-", dir=folder.parent))
    try:
        commit_sample(folder.parent, folder.name, files, partial=partial)
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return [folder / name for name in sorted(files)]


def commit_terrain_files(root: str | Path, terrain_id: str, files: dict[str, bytes]) -> None:
    """Write the per-terrain files (``terrains/<id>/catalogue.json``) unless already identical."""
    check_plain_name(terrain_id, where=f"{Path(root) / 'terrains'}: terrain")
    for name, blob in sorted(files.items()):
        path = safe_file(root, f"terrains/{terrain_id}/{check_plain_name(name, where='file')}")
        if path.exists() and path.read_bytes() == blob:
            continue
        atomic_write_bytes(path, blob)


def verify_sample_dir(folder: str | Path) -> list[str]:
    """Problems of a committed sample folder against its own ``SHA256SUMS`` ([] if sound).

    Each problem names the file: missing, unexpected or checksum mismatch.
    """
    folder = Path(folder)
    problems = []
    sums_path = folder / SUMS
    if not folder.is_dir():
        return [f"{folder}: missing sample folder"]
    try:
        sums = parse_sha256sums(sums_path.read_text("utf-8"))
    except FileNotFoundError:
        return [f"{sums_path}: missing"]
    except (ValueError, UnicodeDecodeError) as exc:
        return [f"{sums_path}: unreadable ({exc})"]
    entries = list(folder.iterdir())
    problems += [f"{p}: a symbolic link (a sample holds plain files only)"
                 for p in sorted(entries) if p.is_symlink()]
    present = {p.name for p in entries} - {SUMS}
    for name in sorted(set(sums) - present):
        problems.append(f"{folder / name}: missing")
    for name in sorted(present - set(sums)):
        problems.append(f"{folder / name}: not listed in {SUMS}")
    for name in sorted(set(sums) & present):
        if sha256_file(folder / name) != sums[name]:
            problems.append(f"{folder / name}: checksum mismatch")
    return problems
