"""Ray-batch mechanics of :meth:`landsafe.render.scene.FrameScene.cast`.

Holds the 64-byte-aligned numpy buffers that drjit maps without copying or
recompiling (:func:`aligned_empty`, :func:`aligned_copy`,
:func:`aligned_columns`), the Morton trace order of ray directions
(:func:`morton_order`), the trace-order gather / scatter-back helpers
(:func:`trace_index`, :func:`scatter_back`), the small-batch thread settings
(:data:`SMALL_BATCH`, :data:`SMALL_BATCH_THREADS`) and the :class:`Hits`
result. Mitsuba and drjit are passed in by the caller, never imported here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SMALL_BATCH", "SMALL_BATCH_THREADS", "Hits", "aligned_columns", "aligned_copy",
           "aligned_empty", "morton_order", "scatter_back", "trace_index"]

#: Ray batches up to this size trace on ``SMALL_BATCH_THREADS`` drjit threads
#: (0, the default, leaves drjit's thread count alone). A lidar or radar batch is
#: ~1 ms of work: split over the pool its kernel waits for the slowest worker.
#: On a 2-core machine loaded by other work, one thread was faster (radar 10x10:
#: 7.7 ms on 2 threads vs 3.8 ms on 1, same run); on an idle one two threads
#: are (lidar 100x100: 6.5-9.9 ms vs 11.5-12.2 ms; ray-rate ratio at 10k rays
#: 0.87-0.96 vs 0.70), so set 1 only for builds sharing the cores.
#: Resizing the pool costs ~0.05 ms.
SMALL_BATCH = 16384
SMALL_BATCH_THREADS = 0


def aligned_empty(n, dtype=np.float32, align=64) -> np.ndarray:
    """Uninitialised 1-D array whose data pointer is ``align``-byte aligned."""
    dtype = np.dtype(dtype)
    buf = np.empty(n * dtype.itemsize + align, dtype=np.uint8)
    off = (-buf.ctypes.data) % align
    return buf[off : off + n * dtype.itemsize].view(dtype)


def _part1by1(v):
    v = v.astype(np.uint32) & 0xFFFF
    v = (v | (v << 8)) & 0x00FF00FF
    v = (v | (v << 4)) & 0x0F0F0F0F
    v = (v | (v << 2)) & 0x33333333
    v = (v | (v << 1)) & 0x55555555
    return v


#: Bit-spread table of 10-bit integers (Morton interleaving).
_MORTON10 = _part1by1(np.arange(1024))


def morton_order(d: np.ndarray) -> np.ndarray:
    """Permutation sorting ray directions ``d`` (n, 3) along a 2-D Morton curve.

    Directions are projected onto the plane normal to their mean (a gnomonic
    projection), quantised to 10 bits per axis and interleaved.
    """
    m = d.mean(axis=0)
    m /= np.linalg.norm(m)
    a = np.cross(m, [1.0, 0.0, 0.0] if abs(m[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(m, a)
    basis = np.stack([a, b, m], axis=1)
    q = d @ basis
    w = np.where(np.abs(q[:, 2]) < 1e-9, 1e-9, q[:, 2])
    uv = q[:, :2] / w[:, None]
    lo, hi = uv.min(0), uv.max(0)
    iq = ((uv - lo) / np.maximum(hi - lo, 1e-30) * 1023.0).astype(np.uint32)
    code = _MORTON10[iq[:, 0]] | (_MORTON10[iq[:, 1]] << np.uint32(1))
    return np.argsort(code, kind="stable")


class Hits:
    """Ray-cast results, float64, in input ray order.

    ``t``: range along the (unit) ray, m (NaN = miss); ``points`` (n, 3)
    hit points (computed on first access unless given); ``normals`` (n, 3)
    geometric (triangle) normals; ``albedo`` (n,) or None; ``prim`` (n,)
    triangle index (-1 = miss).
    """

    def __init__(self, *, t, normals, albedo, prim, points=None, origins=None,
                 directions=None):
        self.t, self.normals, self.albedo, self.prim = t, normals, albedo, prim
        self._points, self._o, self._d = points, origins, directions

    @property
    def points(self) -> np.ndarray:
        if self._points is None:
            self._points = self._o + self.t[:, None] * self._d
        return self._points

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.t)


def aligned_copy(a, dtype=np.float32):
    """``a`` copied into a new 64-byte-aligned 1-D array of ``dtype``."""
    out = aligned_empty(a.size, dtype)
    out[:] = a
    return out


def aligned_columns(*arrays) -> list:
    """float32 columns of (n_i, 3) ``arrays`` in one 64-byte-aligned block (one row per column).

    Rows are padded to a multiple of 16 floats, so every row starts 64-byte
    aligned (drjit maps aligned numpy memory without recompiling).
    """
    stride = -(-max(max(len(a) for a in arrays), 1) // 16) * 16
    block = aligned_empty(3 * len(arrays) * stride, np.float32).reshape(-1, stride)
    cols = []
    for i, a in enumerate(arrays):
        block[3 * i : 3 * i + 3, : len(a)] = a.T
        cols += [block[3 * i + k, : len(a)] for k in range(3)]
    return cols


#: drjit copies of recent trace orders, keyed by ``id`` (the numpy array is kept
#: alive beside its copy, so an id is never reused while cached).
_INDEX_CACHE: dict = {}


def trace_index(mi, order):
    """``order`` as a drjit ``UInt32`` (cached for the read-only cached scan orders)."""
    hit = _INDEX_CACHE.get(id(order))
    if hit is not None and hit[0] is order:
        return hit[1]
    idx = mi.UInt32(aligned_copy(np.asarray(order), np.uint32))
    if not np.asarray(order).flags.writeable:  # the sensors' cached orders
        if len(_INDEX_CACHE) >= 16:
            _INDEX_CACHE.pop(next(iter(_INDEX_CACHE)))
        _INDEX_CACHE[id(order)] = (order, idx)
    return idx


def scatter_back(dr, value, idx, n):
    out = dr.empty(type(value), n)  # every slot is written: ``idx`` is a permutation
    dr.scatter(out, value, idx)
    return out
