"""Names and paths that come from data: plain names, confined paths, no symlink followed.

Three rules keep every file landsafe reads or writes inside the folder it was given:

* **Plain names.** A name that becomes one path component (a recipe ``name``, a
  sample id, a terrain id, a feature-set name) must match :data:`PLAIN_NAME`:
  1-64 ASCII letters, digits, ``.``, ``_`` or ``-``, starting with a letter or
  a digit, with no ``..`` in it. It cannot be absolute, hold a separator or
  climb out of its folder (:func:`check_plain_name`).
* **Confined reads.** A path read from a data file (a manifest ``path``, a
  ``meta.json`` layer file) is resolved with :func:`os.path.realpath` and must
  lie inside the folder it belongs to (:func:`confined`): ``..``, absolute paths
  and symlinks pointing out are refused, naming the file, the key and the value.
* **Writes that follow no symlink.** Below the root a command writes into (a
  dataset folder, a results folder), every folder is created or entered with
  :func:`safe_dir` and every file target checked with :func:`safe_file`: each
  component is ``lstat``-ed, and a symbolic link (or a file where a folder is
  expected) is an :class:`UnsafePathError` naming it, never written through and
  never silently replaced. Files that must be opened in place (the build lock)
  use :func:`open_nofollow` (``O_NOFOLLOW``).

The root itself is the user's choice (a symlinked scratch disk is fine); only
what lies below it is checked. The checks see what is on disk when the command
looks: they stop planted links, not a writer racing the command in the same
folder (that needs ``openat``-style descriptors throughout).
"""

from __future__ import annotations

import errno
import os
import re
import stat
from pathlib import Path

from landsafe.terrain.config import LandsafeError

__all__ = [
    "PLAIN_NAME",
    "PLAIN_NAME_RULE",
    "UnsafePathError",
    "is_plain_name",
    "check_plain_name",
    "confined",
    "is_inside",
    "safe_dir",
    "safe_file",
    "check_no_symlinks",
    "open_nofollow",
]

#: What a name that becomes a path component looks like.
PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
#: The rule in words, for error messages.
PLAIN_NAME_RULE = ("a plain name (1-64 letters, digits, '.', '_' or '-', starting with a letter "
                   "or digit, no '..')")


class UnsafePathError(LandsafeError):
    """A path would leave its folder, or a write would go through a symbolic link."""


def is_plain_name(value) -> bool:
    """True if ``value`` is a str matching :data:`PLAIN_NAME` with no ``..`` in it."""
    return (isinstance(value, str) and PLAIN_NAME.fullmatch(value) is not None
            and ".." not in value)


def check_plain_name(value, *, where: str) -> str:
    """``value`` if it is a plain name, else :class:`UnsafePathError` ``"<where>: <value>: ..."``.

    ``where`` names the file and the key (``"recipe.toml: name"``).
    """
    if not is_plain_name(value):
        raise UnsafePathError(f"{where}: {_short(value)}: expected {PLAIN_NAME_RULE}")
    return value


def _short(value, limit: int = 120) -> str:
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit // 2]}...{text[-limit // 2:]}"


def is_inside(path: str | Path, folder: str | Path) -> bool:
    """True if ``path`` resolves (symlinks followed) to ``folder`` or below it."""
    real, base = os.path.realpath(path), os.path.realpath(folder)
    return real == base or real.startswith(base.rstrip(os.sep) + os.sep)


def confined(folder: str | Path, rel, *, where: str, what: str = "the folder") -> Path:
    """``folder / rel`` if it resolves inside ``folder``; else :class:`UnsafePathError`.

    Parameters
    ----------
    folder : path
        The folder the path belongs to (a dataset root, a sample folder).
    rel : str
        The path as the data file gives it (relative; an absolute one is refused).
    where : str
        The file and key it came from, for the message (``"DIR/manifest.jsonl line 3:
        path"``).
    what : str
        How the message calls ``folder`` (``"the dataset folder"``).
    """
    if not isinstance(rel, str) or not rel or "\x00" in rel:
        raise UnsafePathError(f"{where}: {_short(rel)}: expected a relative path inside "
                              f"{what} {folder}")
    path = Path(folder) / rel
    if os.path.isabs(rel) or not is_inside(path, folder):
        raise UnsafePathError(f"{where}: {_short(rel)} resolves outside {what} {folder} "
                              f"(to {os.path.realpath(path)})")
    return path


def _parts(rel) -> list[str]:
    """The components of a relative path below a root; '..', '.' and absolute are refused."""
    rel = os.fspath(rel)
    if os.path.isabs(rel):
        raise UnsafePathError(f"{rel}: an absolute path where a path inside the folder is "
                              "expected")
    parts = [p for p in rel.split("/") if p]
    bad = [p for p in parts if p in (".", "..") or os.sep in p]
    if bad:
        raise UnsafePathError(f"{rel}: {bad[0]!r} in a path that must stay inside its folder")
    return parts


def _lstat(path: Path):
    try:
        return os.lstat(path)
    except FileNotFoundError:
        return None


def _refuse_link(path: Path, st) -> None:
    if stat.S_ISLNK(st.st_mode):
        raise UnsafePathError(f"{path}: is a symbolic link (to {os.readlink(path)}); landsafe "
                              "does not write through links inside its folders: remove it")


def check_no_symlinks(root: str | Path, rel) -> Path:
    """``root / rel`` after checking that no existing component below ``root`` is a link.

    Components that do not exist yet are fine (nothing to follow); every existing
    one but the last must be a folder.
    """
    cur = Path(root)
    parts = _parts(rel)
    for i, part in enumerate(parts):
        cur = cur / part
        st = _lstat(cur)
        if st is None:
            return Path(root).joinpath(*parts)
        _refuse_link(cur, st)
        if i < len(parts) - 1 and not stat.S_ISDIR(st.st_mode):
            raise UnsafePathError(f"{cur}: exists and is not a folder")
    return cur


def safe_dir(root: str | Path, rel="") -> Path:
    """Create ``root / rel`` and the folders between, entering no symbolic link below ``root``.

    ``root`` is created too if missing (as ``mkdir -p``). Returns the folder.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    cur = root
    for part in _parts(rel):
        cur = cur / part
        try:
            os.mkdir(cur)
        except FileExistsError:
            pass
        st = os.lstat(cur)
        _refuse_link(cur, st)
        if not stat.S_ISDIR(st.st_mode):
            raise UnsafePathError(f"{cur}: exists and is not a folder")
    return cur


def safe_file(root: str | Path, rel) -> Path:
    """The path of a file to (re)write at ``root / rel``: its folder made by :func:`safe_dir`,
    the file itself absent or a regular file (a link or a folder there is refused)."""
    parts = _parts(rel)
    if not parts:
        raise UnsafePathError(f"{root}: a file name is needed")
    folder = safe_dir(root, "/".join(parts[:-1]))
    path = folder / parts[-1]
    st = _lstat(path)
    if st is not None:
        _refuse_link(path, st)
        if not stat.S_ISREG(st.st_mode):
            raise UnsafePathError(f"{path}: exists and is not a regular file")
    return path


def open_nofollow(path: str | Path, flags: int, mode: int = 0o666) -> int:
    """``os.open`` with ``O_NOFOLLOW | O_CLOEXEC``; a link at ``path`` is an UnsafePathError."""
    try:
        return os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC, mode)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UnsafePathError(f"{path}: is a symbolic link; landsafe does not open links "
                                  "inside its folders: remove it") from None
        raise
