"""Atomic writes (terrain/fileio.py): ordinary permissions, nothing half-written."""

import os
import stat

import pytest

from landsafe.terrain.fileio import atomic_path, atomic_write_text


def test_atomic_writes_leave_ordinary_permissions_and_no_partial_file(tmp_path):
    target = tmp_path / "out.txt"
    atomic_write_text(target, "one")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash while writing")
    assert target.read_text() == "one"  # the old file survives a failed write
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]
