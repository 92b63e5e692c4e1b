"""What a machine has, what a job needs, and the check before any work.

Every command that can allocate more than the machine has (``dataset build``,
``land RECIPE``, ``render frame``, ``terrain preview`` / ``export``) estimates
its peak memory and its disk first and refuses a request beyond them, with the
estimate in the message and ``--ignore-resources`` to try anyway
(:func:`check`). This module holds the machine side (available memory, the
address-space limit, free disk) and the terrain's own estimate (a sampled grid
or mesh window, :func:`window_estimate`); the render and dataset estimates are
in :mod:`landsafe.datasets.resources`.

What is available
-----------------
* memory: ``MemAvailable`` of ``/proc/meminfo`` (what the kernel can give
  without swapping), lowered to what a cgroup memory limit leaves
  (``memory.max - memory.current``, cgroup v2; ``memory.limit_in_bytes -
  memory.usage_in_bytes``, v1);
* per process: the ``RLIMIT_AS`` soft limit (``ulimit -v``), which bounds
  virtual memory: a process needs its peak resident memory plus
  :data:`VIRTUAL_OVERHEAD` of address space it maps but does not touch
  (thread stacks, malloc arenas, the LLVM JIT; measured 0.4 GiB for a render
  worker: ``VmPeak - VmHWM``);
* disk: ``statvfs`` free space for unprivileged users at the nearest existing
  folder of the output.

Off Linux the memory is unknown (None) and only the disk and the hard caps are
checked.
"""

from __future__ import annotations

import os
import resource
import shutil
from dataclasses import dataclass
from pathlib import Path

from landsafe.terrain.config import LandsafeError

__all__ = [
    "ResourceError",
    "IGNORE_OPTION",
    "VIRTUAL_OVERHEAD",
    "GRID_BYTES",
    "format_bytes",
    "available_memory",
    "address_space_limit",
    "free_disk",
    "Need",
    "check",
    "window_estimate",
]

#: The command-line option that skips the check.
IGNORE_OPTION = "--ignore-resources"
#: Address space a render process maps beyond its resident peak (measured 0.4 GiB).
VIRTUAL_OVERHEAD = 512 << 20

#: Peak bytes per grid node of a terrain window and the bytes per node of its file, by
#: output kind (measured: ``terrain export`` at 1001^2 - 3001^2 nodes, peak RSS minus the
#: interpreter; ``terrain preview`` at 2048^2). The DEM is float64 heights plus the
#: evaluation's temporaries; a mesh adds float64 vertices, int faces and the writer's
#: buffers; OBJ is formatted text.
GRID_BYTES: dict[str, tuple[int, int]] = {
    "npy": (70, 4),
    "tif": (70, 4),
    "ply": (200, 38),
    "obj": (560, 86),
    "png": (90, 4),
}
#: The interpreter, numpy and the terrain modules (peak RSS of a tiny export).
_TERRAIN_BASE = 100 << 20

_MEMINFO = Path("/proc/meminfo")
_CGROUP = Path("/sys/fs/cgroup")


class ResourceError(LandsafeError):
    """A request needs more memory or disk than the machine has (or than is sane)."""


def format_bytes(n: float) -> str:
    """``5.4 GiB``: bytes in binary units, 2-3 significant digits."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            break
        n /= 1024
    if unit == "B":
        return f"{n:.0f} B"
    return f"{n:.1f} {unit}" if abs(n) < 100 else f"{n:.0f} {unit}"


def _read_int(path: Path) -> int | None:
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None  # "max": no limit


def _cgroup_left() -> int | None:
    """Bytes this process's memory cgroup still allows, None without a limit."""
    try:
        lines = Path("/proc/self/cgroup").read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        _, controllers, rel = line.split(":", 2)
        rel = rel.lstrip("/")
        if controllers == "":  # cgroup v2
            d = _CGROUP / rel
            limit, used = _read_int(d / "memory.max"), _read_int(d / "memory.current")
        elif "memory" in controllers.split(","):  # cgroup v1
            d = _CGROUP / "memory" / rel
            limit = _read_int(d / "memory.limit_in_bytes")
            used = _read_int(d / "memory.usage_in_bytes")
            if limit is not None and limit >= 1 << 60:  # v1's "no limit"
                limit = None
        else:
            continue
        if limit is not None:
            return max(0, limit - (used or 0))
    return None


def available_memory() -> int | None:
    """Bytes of memory the machine can give now (``MemAvailable``, cgroup), None if unknown."""
    avail = None
    try:
        for line in _MEMINFO.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        avail = None
    left = _cgroup_left()
    if left is not None:
        avail = left if avail is None else min(avail, left)
    return avail


def address_space_limit() -> int | None:
    """The soft ``RLIMIT_AS`` of this process (``ulimit -v``) in bytes, None if unlimited."""
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    return None if soft == resource.RLIM_INFINITY or soft < 0 else int(soft)


def free_disk(path: str | Path) -> int:
    """Free bytes (for unprivileged users) on the file system ``path`` is, or would be, on."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    return int(shutil.disk_usage(p).free)


@dataclass(frozen=True)
class Need:
    """What a job needs.

    Attributes
    ----------
    what : str
        What asks for it, for the message (``--resolution 100000``, ``recipe small:
        rig.radar.shape = [8192, 8192]``).
    memory : int
        Peak resident bytes of one process.
    processes : int
        Processes that peak at once (render workers).
    extra_memory : int
        Further resident bytes besides them (the build driver's plan and manifest).
    disk : int
        Bytes written in all.
    out : str or Path, optional
        Where they are written (the disk checked).
    unit : str
        What one process renders, for the message (``per sample``, ``for the grid``).
    workers : str
        What the processes are, for the message (``worker(s)``).
    """

    what: str
    memory: int
    processes: int = 1
    extra_memory: int = 0
    disk: int = 0
    out: str | Path | None = None
    unit: str = "per sample"
    workers: str = "worker(s)"

    @property
    def total_memory(self) -> int:
        return self.memory * self.processes + self.extra_memory


def _memory_problem(need: Need, check_memory: bool) -> str | None:
    if not check_memory:
        return None
    limit = address_space_limit()
    if limit is not None and need.memory + VIRTUAL_OVERHEAD > limit:
        return (f"needs ~{format_bytes(need.memory)} of memory {need.unit} (+ "
                f"~{format_bytes(VIRTUAL_OVERHEAD)} of address space) in one process, beyond "
                f"the address-space limit (ulimit -v) of {format_bytes(limit)}")
    avail = available_memory()
    if avail is not None and need.total_memory > avail:
        many = f" x {need.processes} {need.workers}" if need.processes > 1 else ""
        extra = (f" (+ ~{format_bytes(need.extra_memory)} for the build driver)"
                 if need.extra_memory >= 64 << 20 else "")
        return (f"needs ~{format_bytes(need.memory)} of memory {need.unit}{many}{extra}, "
                f"{format_bytes(avail)} available")
    return None


def _disk_problem(need: Need) -> str | None:
    if need.out is None or need.disk <= 0:
        return None
    free = free_disk(need.out)
    if need.disk > free:
        return (f"needs ~{format_bytes(need.disk)} of disk, {format_bytes(free)} free at "
                f"{need.out}")
    return None


def check(need: Need, *, ignore: bool = False, memory: bool = True) -> None:
    """Refuse ``need`` if it exceeds the machine (ResourceError naming the estimate).

    ``ignore`` (``--ignore-resources``) skips the check; ``memory=False`` checks the
    disk only (the processes run elsewhere: Dask).
    """
    if ignore:
        return
    problem = _memory_problem(need, memory) or _disk_problem(need)
    if problem:
        raise ResourceError(f"{need.what}: {problem}; pass {IGNORE_OPTION} to try anyway")


def window_estimate(nx: int, ny: int, kind: str) -> tuple[int, int]:
    """(peak bytes, file bytes) of sampling a terrain window of ``nx`` x ``ny`` nodes.

    ``kind`` is the output (``npy``, ``tif``, ``ply``, ``obj``; ``png`` for a preview):
    :data:`GRID_BYTES` per node, plus the interpreter's own memory.
    """
    per_node, per_file = GRID_BYTES[kind]
    nodes = int(nx) * int(ny)
    return _TERRAIN_BASE + per_node * nodes, per_file * nodes + 4096

