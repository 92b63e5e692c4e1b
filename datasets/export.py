"""Streaming export: a dataset as WebDataset tar shards (``landsafe dataset export``).

>>> export_webdataset("build/datasets/small", "build/shards/small")
>>> import webdataset as wds
>>> ds = wds.WebDataset("build/shards/small/small-train-{000000..000000}.tar").decode()
>>> from datasets import load_dataset          # Hugging Face
>>> hf = load_dataset("webdataset", data_files={"train": "build/shards/small/small-train-*.tar"})

Layout: one series of shards per split, ``<recipe>-<split>-<NNNNNN>.tar``, each
holding ``shard_size`` samples in manifest order, and ``shards.json``, the
index (every shard's samples, count and SHA-256; the fields with dtype,
shape and units; recipe name and hash; schema version; the conventions).

A sample is the tar members ``<sample id>.<field>.<ext>`` (ids such as
``t0000-d00-f003`` have no dots, so the WebDataset key is the id), in sorted
order, every sample with the same members:

``<field>.npy``
    The array keys of the dataset's PyTorch view (``Dataset.torch_view``, one
    definition of the fixed item layout: ``camera.npy``, ``lidar_range.npy``,
    ``labels_safe.npy``, ``radar_waveform.npy``, ``nav_pose.npy``,
    ``truth_*.npy`` with ``truth=True``), NumPy ``.npy`` (no pickle); what a
    sample lacks is filled (NaN, 0, False) so that every sample has every field
    in the same dtype and shape. The view's scalars (tier, altitude, ...) are
    in the record.
``json``
    The sample record: ``sample``, ``split``, ``tier``, ``terrain``,
    ``descent``, ``frame``, ``altitude_m``, ``time_s``, ``active`` (the sensors
    that flew), ``grid`` (``x0``, ``y0`` lower-left corner, ``cell`` m;
    ``nx``, ``ny``), ``sun`` and ``recipe_hash``.
``meta.txt``
    The sample's whole ``meta.json``, byte for byte, as text (``json.loads``
    it). Not ``.json``: its nesting differs between tiers and Hugging Face
    would infer one Arrow struct from the first few samples.
``<name>.png``
    Every PNG of the sample folder (``camera.png``, 16-bit counts), bytes as
    they are; a sample without one (camera inactive) gets an all-zero PNG of
    the same size, bit depth and colour type.

Both readers decode these by the last extension: ``webdataset``'s ``.decode()``
(``npy`` -> ndarray, ``json`` -> dict, ``txt`` -> str; ``.decode("pil")`` for
PNGs) and Hugging Face's ``webdataset`` builder (``npy`` -> nested lists of
the same dtype, ``json`` -> struct, ``txt`` -> string, ``png`` -> Image), which
needs every sample to have the same members (it infers the columns from the
first five).

Tars are deterministic (sorted members, mtime 0, uid/gid 0, no user names,
mode 0644, ustar): the same dataset exports to the same bytes. Each shard is
written under a temporary name and renamed; ``shards.json`` last.
"""

from __future__ import annotations

import io
import json
import re
import struct
import tarfile
import zlib
from pathlib import Path

import numpy as np

from landsafe.datasets.conventions import CONVENTIONS, SCHEMA_VERSION
from landsafe.datasets.fields import landsafe_version, recipe_identity, units_of
from landsafe.datasets.progress import progress_bar
from landsafe.datasets.reader import Dataset, open_dataset
from landsafe.datasets.writer import sha256_file
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.fileio import atomic_path, atomic_write_text, json_safe

__all__ = ["FORMATS", "export_webdataset", "shard_name", "zero_png"]

#: Export formats ``landsafe dataset export --format`` knows.
FORMATS = ("webdataset",)
_SPLITS = ("train", "val", "test")
INDEX = "shards.json"
_PNG_SIG = b"\x89PNG\r\n\x1a\n"
_PNG_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}  # colour type -> samples per pixel


def shard_name(prefix: str, split: str, index: int) -> str:
    """``<prefix>-<split>-<index:06d>.tar``."""
    return f"{prefix}-{split}-{index:06d}.tar"


# -- PNG ----------------------------------------------------------------------------

def _png_header(data: bytes, where: str) -> tuple[int, int, int, int]:
    """(width, height, bit depth, colour type) of a PNG's IHDR."""
    if data[:8] != _PNG_SIG or data[12:16] != b"IHDR":
        raise LandsafeError(f"{where}: not a PNG file")
    w, h, depth, colour = struct.unpack(">IIBB", data[16:26])
    return w, h, depth, colour


def _chunk(kind: bytes, body: bytes) -> bytes:
    return (struct.pack(">I", len(body)) + kind + body
            + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))


def zero_png(width: int, height: int, bit_depth: int = 16, colour_type: int = 0) -> bytes:
    """An all-zero PNG (grey, grey+alpha, RGB or RGBA at 8 or 16 bits), deterministic bytes."""
    if colour_type not in _PNG_CHANNELS or bit_depth not in (8, 16):
        raise LandsafeError(f"PNG colour type {colour_type} at {bit_depth} bits: "
                            "expected grey, RGB or with alpha at 8 or 16 bits")
    row = 1 + width * _PNG_CHANNELS[colour_type] * bit_depth // 8  # filter byte + pixels
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    return (_PNG_SIG + _chunk(b"IHDR", ihdr)
            + _chunk(b"IDAT", zlib.compress(bytes(row * height), 9)) + _chunk(b"IEND", b""))


# -- tar ------------------------------------------------------------------------------

def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def _add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size, info.mtime, info.mode = len(data), 0, 0o644
    info.uid = info.gid = 0
    info.uname = info.gname = ""
    tar.addfile(info, io.BytesIO(data))


def _record(sample, recipe_hash: str) -> dict:
    r, m = sample.record, sample.meta
    return json_safe({
        "sample": sample.id, "split": sample.split, "tier": sample.tier,
        "terrain": sample.terrain, "descent": int(r.get("descent", m.get("descent", -1))),
        "frame": int(r.get("frame", m.get("frame", -1))),
        "altitude_m": float(r.get("altitude_m", m.get("altitude_m", np.nan))),
        "time_s": float(m.get("time_s", np.nan)), "active": list(m.get("active", [])),
        "grid": m["grid"], "sun": m.get("onboard", {}).get("sun", m.get("sun", {})),
        "recipe_hash": recipe_hash,
    })


def _members(sample, item, pngs, recipe_hash) -> list[tuple[str, bytes]]:
    key = sample.id
    if "." in key or "/" in key:
        raise LandsafeError(f"sample id {key!r}: a WebDataset key cannot hold '.' or '/'")
    out = [(f"{key}.json", json.dumps(_record(sample, recipe_hash), sort_keys=True).encode()),
           (f"{key}.meta.txt", (sample.path / "meta.json").read_bytes())]
    for name, a in item.items():
        if isinstance(a, np.ndarray) and a.ndim:  # scalars are in the record
            out.append((f"{key}.{name}.npy", _npy(a)))
    for name, placeholder in pngs.items():
        p = sample.path / name
        out.append((f"{key}.{name}", p.read_bytes() if p.is_file() else placeholder))
    return sorted(out)


# -- the export -------------------------------------------------------------------------

def _png_fields(ds: Dataset) -> dict[str, bytes]:
    """PNG name -> the zero image standing in where a sample lacks it (first one's size)."""
    found: dict[str, bytes] = {}
    for s in ds:
        for p in sorted(s.path.glob("*.png")):
            if p.name not in found:
                if "." in p.stem:
                    raise LandsafeError(f"{p}: a field name cannot hold '.'")
                with open(p, "rb") as fh:
                    found[p.name] = zero_png(*_png_header(fh.read(32), str(p)))
    return dict(sorted(found.items()))


def _splits(ds: Dataset, split: str | None) -> list[str]:
    present = {r["split"] for r in ds.records}
    order = [s for s in _SPLITS if s in present] + sorted(present - set(_SPLITS))
    if split is None:
        return order
    if split not in present:
        raise LandsafeError(f"--split {split}: no such split in {ds.root} "
                            f"(has {', '.join(order) or 'no samples'})")
    return [split]


def export_webdataset(dataset: Dataset | str | Path, out: str | Path, *, shard_size: int = 64,
                      split: str | None = None, truth: bool = False, prefix: str | None = None,
                      show_progress: bool = True) -> dict:
    """Write ``dataset`` as WebDataset shards into folder ``out`` (module docstring).

    Parameters
    ----------
    shard_size : int
        Samples per tar (the last shard of a split holds the rest).
    split : str, optional
        Export only this split (default: every split, each its own shards).
    truth : bool
        Add the ``truth_*`` arrays (true XYZ, true range, hazard masks per sensor).
    prefix : str, optional
        Shard name prefix (default: the recipe name).

    Returns
    -------
    dict
        The index written to ``out/shards.json``.
    """
    ds = open_dataset(dataset) if not isinstance(dataset, Dataset) else dataset
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise LandsafeError(f"--out {out}: is a file; expected a folder for the shards")
    if int(shard_size) < 1:
        raise LandsafeError(f"shard_size = {shard_size!r}: expected an integer >= 1")
    if not len(ds):
        raise LandsafeError(f"{ds.root}: the dataset has no samples")
    splits = _splits(ds, split)
    recipe_name, recipe_hash = recipe_identity(ds)
    prefix = prefix or recipe_name
    if not re.fullmatch(r"[A-Za-z0-9_-]+", prefix):
        raise LandsafeError(f"shard prefix {prefix!r}: expected letters, digits, '-' or '_'")
    chosen = ds.where(lambda r: r["split"] in splits)
    view = chosen.torch_view(truth=truth)  # one fixed layout: the PyTorch view's
    arrays = {f.key: f for f in view.fields if f.shape}
    pngs = _png_fields(chosen)
    previous = out / INDEX
    old = json.loads(previous.read_text("utf-8")) if previous.is_file() else None
    out.mkdir(parents=True, exist_ok=True)
    previous.unlink(missing_ok=True)  # an interrupted export leaves no index to trust

    index_splits: dict = {}
    with progress_bar(show_progress) as bar:
        task = bar.add_task("export webdataset", total=len(chosen))
        for sp in splits:
            part = chosen.split(sp)
            shards = []
            for k, start in enumerate(range(0, len(part), int(shard_size))):
                chunk = part[start:start + int(shard_size)]
                name = shard_name(prefix, sp, k)
                with atomic_path(out / name, suffix=".tmp") as tmp:
                    with tarfile.open(tmp, "w", format=tarfile.USTAR_FORMAT) as tar:
                        for s in chunk:
                            item = view.template.item(s, view.fields)
                            for member, data in _members(s, item, pngs, recipe_hash):
                                _add(tar, member, data)
                            bar.advance(task)
                    digest = sha256_file(tmp)
                shards.append({"file": name, "count": len(chunk), "sha256": digest,
                               "samples": [r["sample"] for r in chunk.records]})
            index_splits[sp] = {"count": len(part), "shards": shards}

    fields = {n: {"dtype": str(f.dtype), "shape": list(f.shape), "group": f.group,
                  "sensor": f.sensor, "units": units_of(n)} for n, f in arrays.items()}
    for n in pngs:
        fields[n] = {"dtype": "png", "group": "image", "units": "DN (the image's counts)"}
    fields["json"] = {"dtype": "json", "group": "record", "units": None}
    fields["meta.txt"] = {"dtype": "text", "group": "record", "units": None}
    first = splits[0]
    last = len(index_splits[first]["shards"]) - 1
    index = {
        "format": "webdataset",
        "schema_version": SCHEMA_VERSION,
        "landsafe_version": landsafe_version(),
        "recipe": recipe_name,
        "recipe_hash": recipe_hash,
        "truth": bool(truth),
        "shard_size": int(shard_size),
        "samples": len(chosen),
        "splits": index_splits,
        "fields": fields,
        "conventions": CONVENTIONS,
        "read": {
            "webdataset": f"webdataset.WebDataset('{prefix}-{first}-{{000000..{last:06d}}}.tar',"
                          " shardshuffle=False).decode()",
            "huggingface": f"datasets.load_dataset('webdataset', data_files={{'{first}': "
                           f"'{prefix}-{first}-*.tar'}}, split='{first}')",
        },
    }
    atomic_write_text(out / INDEX, json.dumps(json_safe(index), indent=2, sort_keys=True) + "\n")
    _remove_stale(out, old, index)
    return index


def _remove_stale(out: Path, old: dict | None, new: dict) -> None:
    """Delete the shards a previous export listed that this one did not write."""
    if not old:
        return
    keep = {sh["file"] for sp in new["splits"].values() for sh in sp["shards"]}
    for sp in old.get("splits", {}).values():
        for sh in sp.get("shards", []):
            name = str(sh.get("file", ""))
            if name not in keep and re.fullmatch(r"[A-Za-z0-9_-]+-[A-Za-z0-9_-]+-\d{6}\.tar", name):
                (out / name).unlink(missing_ok=True)
