"""Interpolation of node-registered rasters: Catmull-Rom bicubic (C1) and bilinear.

Raster convention (the project's grid convention): ``z[j, i]`` is the value at
``x = x0 + i dx``, ``y = y0 + j dy``; row 0 is the south edge.

Catmull-Rom (Keys 1981 with ``a = -1/2``; Catmull & Rom 1974): along one axis,
with ``t`` in ``[0, 1)`` the position inside the cell ``[i, i + 1]``, the value
is ``sum_k w_k(t) z[i - 1 + k]`` with the weights

    w_0 = (-t + 2 t**2 - t**3) / 2       w_1 = (2 - 5 t**2 + 3 t**3) / 2
    w_2 = (t + 4 t**2 - 3 t**3) / 2      w_3 = (-t**2 + t**3) / 2,

so ``w = (0, 1, 0, 0)`` at ``t = 0`` (interpolating) and the slope at node
``i`` is the central difference ``(z[i+1] - z[i-1]) / 2``, shared by both
cells: the surface is C1 (no faceting). It reproduces polynomials up to
degree 2 exactly. The 2-D value is the tensor product (4 x 4 nodes).

Edges: the stencil needs one ghost node past each edge; it is extrapolated
linearly, ``z[-1] = 2 z[0] - z[1]`` (folded into the weights, so the raster is
never copied). That keeps linear functions (planes) exact up to the edge.
Beyond the raster, the coordinate is clamped to the edge (``outside="clamp"``:
the value on the nearest edge; at a corner, the corner sample) or the value is
NaN (``outside="nan"``).

Exactness at nodes: a fractional cell position within ``SNAP`` cells of a node
is snapped onto it, so a node coordinate that went through ``x0 + i dx``
rounding gets the node's value bit for bit.

No data (NaN nodes): a point whose bicubic stencil meets a NaN node with a
non-zero weight falls back to bilinear interpolation of its (up to) four cell
corners, taking only corners with non-zero weight; it is NaN only when one of
those is NaN. A hole therefore grows no more than under bilinear.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SNAP", "catmull_rom_weights", "RasterInterpolator"]

#: Fractional positions within this many cells of a node are snapped onto it.
SNAP = 1e-9


def catmull_rom_weights(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Catmull-Rom weights ``(w0, w1, w2, w3)`` at cell fractions ``t`` (module docstring)."""
    t2 = t * t
    t3 = t2 * t
    w0 = 0.5 * (-t + 2.0 * t2 - t3)
    w1 = 0.5 * (2.0 - 5.0 * t2 + 3.0 * t3)
    w2 = 0.5 * (t + 4.0 * t2 - 3.0 * t3)
    w3 = 0.5 * (t3 - t2)
    return w0, w1, w2, w3


class RasterInterpolator:
    """Interpolate a node-registered raster at points or on grids.

    Parameters
    ----------
    z : ndarray, shape (ny, nx), float64
        Samples (not copied); NaN = no data.
    x0, y0, dx, dy : float
        Georeference (m): node ``(j, i)`` is at ``(x0 + i dx, y0 + j dy)``.
    outside : {"clamp", "nan"}
        Beyond the raster: clamp the coordinate to the edge, or NaN.
    """

    def __init__(self, z: np.ndarray, x0: float, y0: float, dx: float, dy: float,
                 outside: str = "clamp"):
        self.z = z
        self.x0, self.y0, self.dx, self.dy = x0, y0, dx, dy
        self.outside = outside
        self.has_nan = bool(np.isnan(z).any())

    # -- one axis ------------------------------------------------------------
    def _axis(self, c: np.ndarray, c0: float, d: float, n: int):
        """Cell index ``i`` (int64), fraction ``t``, folded weights (4, ...) and the out mask."""
        u = (c - c0) / d
        out = (u < 0) | (u > n - 1) | ~np.isfinite(u)
        u = np.clip(np.nan_to_num(u, nan=0.0), 0.0, n - 1)
        r = np.rint(u)
        u = np.where(np.abs(u - r) < SNAP, r, u)
        i = np.minimum(np.floor(u), n - 2).astype(np.int64)
        t = u - i
        w0, w1, w2, w3 = catmull_rom_weights(t)
        # Ghost nodes z[-1] = 2 z[0] - z[1] and z[n] = 2 z[n-1] - z[n-2], folded in.
        lo = i == 0
        w1 = np.where(lo, w1 + 2.0 * w0, w1)
        w2 = np.where(lo, w2 - w0, w2)
        w0 = np.where(lo, 0.0, w0)
        hi = i == n - 2
        w2 = np.where(hi, w2 + 2.0 * w3, w2)
        w1 = np.where(hi, w1 - w3, w1)
        w3 = np.where(hi, 0.0, w3)
        idx = np.stack([np.maximum(i - 1, 0), i, i + 1, np.minimum(i + 2, n - 1)])
        return i, t, idx, np.stack([w0, w1, w2, w3]), out

    # -- points --------------------------------------------------------------
    def points(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bicubic values at points ``(x, y)`` (m; flat float64 arrays of one size)."""
        ny, nx = self.z.shape
        i, tx, ix, wx, outx = self._axis(x, self.x0, self.dx, nx)
        j, ty, jy, wy, outy = self._axis(y, self.y0, self.dy, ny)
        z = self.z
        acc = None
        for a in range(4):  # rows first (x-blend), then the y-blend: same order as grid()
            row = z[jy[a], ix[0]] * wx[0]
            for b in range(1, 4):
                row = row + z[jy[a], ix[b]] * wx[b]
            acc = row * wy[a] if acc is None else acc + row * wy[a]
        out = acc
        if self.has_nan:
            bad = np.isnan(out)
            if bad.any():
                out[bad] = self._bilinear_nonzero(i[bad], tx[bad], j[bad], ty[bad])
        if self.outside == "nan":
            out = np.where(outx | outy, np.nan, out)
        else:
            out = np.where(np.isfinite(x) & np.isfinite(y), out, np.nan)
        return out

    # -- grids ---------------------------------------------------------------
    def grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Bicubic values on the grid ``ys[:, None] x xs[None, :]``; shape (ny, nx).

        Separable: each raster row the grid needs is blended along x once, then
        the rows are blended along y. Same values as :meth:`points`, bit for bit.
        """
        ny, nx = self.z.shape
        i, tx, ix, wx, outx = self._axis(xs, self.x0, self.dx, nx)
        j, ty, jy, wy, outy = self._axis(ys, self.y0, self.dy, ny)
        rows, inv = np.unique(jy, return_inverse=True)
        inv = inv.reshape(jy.shape)
        z = self.z
        out = np.empty((ys.size, xs.size), dtype=np.float64)
        # Bound the temporary (rows needed x grid columns) by blocks of grid rows.
        step = max(1, int(4_000_000 // max(1, xs.size)) // 4)
        for a0 in range(0, ys.size, step):
            sl = slice(a0, a0 + step)
            need, loc = np.unique(inv[:, sl], return_inverse=True)
            loc = loc.reshape(4, -1)
            zr = z[rows[need]]
            blend = zr[:, ix[0]] * wx[0]
            for b in range(1, 4):
                blend = blend + zr[:, ix[b]] * wx[b]
            acc = blend[loc[0]] * wy[0, sl, None]
            for a in range(1, 4):
                acc = acc + blend[loc[a]] * wy[a, sl, None]
            out[sl] = acc
        if self.has_nan:
            bad = np.isnan(out)
            if bad.any():
                jj, ii = np.nonzero(bad)
                out[bad] = self._bilinear_nonzero(i[ii], tx[ii], j[jj], ty[jj])
        if self.outside == "nan":
            out[outy[:, None] | outx[None, :]] = np.nan
        return out

    # -- bilinear ------------------------------------------------------------
    def _bilinear_nonzero(self, i, tx, j, ty) -> np.ndarray:
        """Bilinear value of cells ``(j, i)`` at fractions ``(tx, ty)``, zero weights skipped."""
        z = self.z
        out = np.zeros(i.shape)
        for dj, wj in ((0, 1.0 - ty), (1, ty)):
            for di, wi in ((0, 1.0 - tx), (1, tx)):
                w = wj * wi
                zz = z[j + dj, i + di]
                out += np.where(w != 0.0, w * zz, 0.0)
        return out

    def bilinear(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear values at points ``(x, y)`` (m, flat arrays), same edge rule."""
        ny, nx = self.z.shape
        i, tx, _, _, outx = self._axis(x, self.x0, self.dx, nx)
        j, ty, _, _, outy = self._axis(y, self.y0, self.dy, ny)
        out = self._bilinear_nonzero(i, tx, j, ty)
        if self.outside == "nan":
            out = np.where(outx | outy, np.nan, out)
        return out
