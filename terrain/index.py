"""Spatial index of discs: candidate (point, disc) pairs without points x discs work.

Craters and rocks have a bounded horizontal influence (a disc). To evaluate
them at many points we only need the pairs whose point lies in a disc's
bounding box. Two generators yield those pairs in chunks of bounded size:

* :func:`pairs_points` - any points. Discs are grouped into levels by size;
  each level bins its discs into a uniform grid of square cells (side a
  power of two >= the disc radius, so a disc touches at most 3 x 3 cells),
  stored as a dense CSR table; each point looks up its cell. Work is
  ~ points in the discs' bounding region + pairs.
* :func:`pairs_grid` - points on an axis-aligned grid given by increasing 1-D
  coordinates; each disc's bounding box is a block of rows and columns, so
  work is ~ pairs only.

Both return supersets of the exact disc supports; evaluators must give a
neutral value (0 for additive craters, -inf for max-combined rocks) outside.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

__all__ = ["pairs_points", "pairs_grid"]

_MAX_PAIRS = 1 << 21
_MAX_TABLE = 1 << 22


def _expand(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For segments of lengths ``counts``: (segment id, position within segment)."""
    total = int(counts.sum())
    seg = np.repeat(np.arange(counts.size), counts)
    starts = np.cumsum(counts) - counts
    local = np.arange(total, dtype=np.int64) - starts[seg]
    return seg, local


def _groups(n_per: np.ndarray, limit: int) -> Iterator[np.ndarray]:
    """Consecutive index groups whose summed ``n_per`` stays near ``limit``."""
    if n_per.size == 0:
        return
    csum = np.cumsum(n_per)
    start = 0
    while start < n_per.size:
        base = csum[start - 1] if start else 0
        stop = int(np.searchsorted(csum, base + limit, side="right"))
        stop = max(stop, start + 1)
        yield np.arange(start, min(stop, n_per.size))
        start = stop


def pairs_grid(xs: np.ndarray, ys: np.ndarray, cx: np.ndarray, cy: np.ndarray,
               radius: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Yield ``(flat point index, disc index)`` pairs on the grid ``ys x xs``.

    Parameters
    ----------
    xs, ys : ndarray, shape (nx,), (ny,)
        Strictly increasing column / row coordinates (m). Flat index is
        ``row * nx + col``.
    cx, cy, radius : ndarray, shape (n,)
        Disc centres and radii (m).
    """
    nx = xs.size
    c0 = np.searchsorted(xs, cx - radius, side="left")
    c1 = np.searchsorted(xs, cx + radius, side="right")
    r0 = np.searchsorted(ys, cy - radius, side="left")
    r1 = np.searchsorted(ys, cy + radius, side="right")
    w = np.maximum(c1 - c0, 0)
    h = np.maximum(r1 - r0, 0)
    n = (w * h).astype(np.int64)
    idx = np.flatnonzero(n)
    for g in _groups(n[idx], _MAX_PAIRS):
        d = idx[g]
        seg, local = _expand(n[d])
        disc = d[seg]
        ww = w[disc]
        row = r0[disc] + local // ww
        col = c0[disc] + local % ww
        yield row * nx + col, disc


def pairs_points(px: np.ndarray, py: np.ndarray, cx: np.ndarray, cy: np.ndarray,
                 radius: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Yield ``(point index, disc index)`` pairs for arbitrary points.

    Parameters
    ----------
    px, py : ndarray, shape (m,)
        Point coordinates (m).
    cx, cy, radius : ndarray, shape (n,)
        Disc centres and radii (m).
    """
    if cx.size == 0 or px.size == 0:
        return
    level = np.ceil(np.log2(np.maximum(radius, 1e-6))).astype(np.int64)
    for lev in np.unique(level):
        dsel = np.flatnonzero(level == lev)
        dcx, dcy, dr = cx[dsel], cy[dsel], radius[dsel]
        xmin, xmax = float((dcx - dr).min()), float((dcx + dr).max())
        ymin, ymax = float((dcy - dr).min()), float((dcy + dr).max())
        inside = np.flatnonzero((px >= xmin) & (px <= xmax) & (py >= ymin) & (py <= ymax))
        if inside.size == 0:
            continue
        cell = 2.0 ** float(lev)
        while ((xmax - xmin) / cell + 2) * ((ymax - ymin) / cell + 2) > _MAX_TABLE:
            cell *= 2.0
        ncx = int((xmax - xmin) // cell) + 1
        ncy = int((ymax - ymin) // cell) + 1
        # Each disc enters every cell its bounding box touches (<= 3 x 3).
        i0 = np.clip(((dcx - dr - xmin) // cell).astype(np.int64), 0, ncx - 1)
        i1 = np.clip(((dcx + dr - xmin) // cell).astype(np.int64), 0, ncx - 1)
        j0 = np.clip(((dcy - dr - ymin) // cell).astype(np.int64), 0, ncy - 1)
        j1 = np.clip(((dcy + dr - ymin) // cell).astype(np.int64), 0, ncy - 1)
        cells, discs = [], []
        for di in range(3):
            for dj in range(3):
                cells.append(np.minimum(i0 + di, i1) * ncy + np.minimum(j0 + dj, j1))
                discs.append(np.arange(dsel.size))
        cells = np.concatenate(cells)
        discs = np.concatenate(discs)
        key = np.unique(cells * dsel.size + discs)  # drop duplicate (cell, disc)
        cells = key // dsel.size
        discs = key % dsel.size
        counts = np.bincount(cells, minlength=ncx * ncy)
        offsets = np.cumsum(counts) - counts
        qx = px[inside]
        qy = py[inside]
        pcell = (np.minimum(((qx - xmin) // cell).astype(np.int64), ncx - 1) * ncy
                 + np.minimum(((qy - ymin) // cell).astype(np.int64), ncy - 1))
        npair = counts[pcell]
        has = np.flatnonzero(npair)
        for g in _groups(npair[has], _MAX_PAIRS):
            pts = has[g]
            seg, local = _expand(npair[pts])
            slot = offsets[pcell[pts]][seg] + local
            yield inside[pts[seg]], dsel[discs[slot]]
