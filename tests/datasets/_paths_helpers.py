"""Helpers of the path-safety tests: snapshots of a folder, tampering that re-signs."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from landsafe.datasets.writer import _sums_text


def snapshot(root: Path) -> dict:
    """Every entry below ``root`` (links not followed): file bytes, link targets, folders."""
    out = {".": ("dir", os.stat(root).st_mtime_ns)} if root.is_dir() else {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = p.relative_to(root).as_posix()
            if p.is_symlink():
                out[rel] = ("link", os.readlink(p))
            elif p.is_dir():
                out[rel] = ("dir", os.stat(p).st_mtime_ns)
            else:
                out[rel] = ("file", p.read_bytes())
    return out


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


def one_error_line(capsys) -> str:
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    assert err.count("\n") == 1 and err.startswith("landsafe: error: "), (out, err)
    return err


def resign(ds: Path, sample_rel: str) -> None:
    """Rewrite a sample's SHA256SUMS and its manifest checksum (a tamperer who knows the
    format), so only the path rules can catch what was changed."""
    folder = ds / sample_rel
    files = {p.name: p.read_bytes() for p in folder.iterdir() if p.name != "SHA256SUMS"}
    (folder / "SHA256SUMS").write_text(_sums_text(files))
    digest = hashlib.sha256((folder / "SHA256SUMS").read_bytes()).hexdigest()
    man = ds / "manifest.jsonl"
    lines = [json.loads(x) for x in man.read_text().splitlines()]
    for x in lines:
        if x["path"] == sample_rel:
            x["sha256"] = digest
    man.write_text("".join(json.dumps(x, sort_keys=True) + "\n" for x in lines))
