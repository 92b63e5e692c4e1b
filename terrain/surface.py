"""Height fields of the landforms and the evaluation machinery shared by terrains.

Surface model (metres)::

    ground(x, y) = background(x, y) + sum_craters crater_c(x, y)
    height(x, y) = max(ground(x, y), max_rocks rock_r(x, y))

``background`` is the smooth part (fBm + hills + ridge, or a plane for the
analytic terrains). Craters add to the ground (so they overlap freely); a rock
is a bump that replaces the ground where it stands above it.

Crater profile (radius ``R = D/2``, depth ``d`` rim crest to floor, rim height
``h_r``, ``r = rho / R``): inside the rim a spherical-cap bowl whose rim is at
``+h_r`` and floor at ``h_r - d`` (sphere radius ``(R**2 + d**2) / (2 d)``);
outside, the ejecta rim decays as ``h_r (r**-3 - 1/27) / (1 - 1/27)`` and
vanishes at ``r = 3``.

Rock profile (nominal radius ``R0 = D/2``, height ``h`` above the ground
``g0`` at its centre, outline factor ``f(theta)`` from the polygon of radius
factors): with ``s = rho / (R0 f(theta))`` and vertical semi-axis
``c = max(R0, h)``, the rock surface is ``g0 + h - c + c sqrt(1 - s**2)`` for
``s < 1``. For ``h <= R0`` that is a sphere buried by ``D - h``; its top is
exactly ``g0 + h``.
"""

from __future__ import annotations

import numpy as np

from landsafe.terrain.catalogue import Catalogue
from landsafe.terrain.index import pairs_grid, pairs_points

__all__ = ["crater_profile", "SurfaceBase", "CRATER_REACH"]

#: Craters influence the ground out to this many radii.
CRATER_REACH = 3.0
_TAIL0 = CRATER_REACH ** -3


def crater_profile(rho, radius, depth, rim_height) -> np.ndarray:
    """Height change (m) caused by a crater at distance ``rho`` (m) from its centre."""
    rho = np.asarray(rho, dtype=np.float64)
    r = rho / radius
    rs = (radius * radius + depth * depth) / (2.0 * depth)
    inner = rim_height - depth + rs - np.sqrt(np.maximum(rs * rs - rho * rho, 0.0))
    rr = np.maximum(r, 1.0)
    outer = rim_height * (rr ** -3 - _TAIL0) / (1.0 - _TAIL0)
    return np.where(r < 1.0, inner, np.where(r < CRATER_REACH, outer, 0.0))


class _RockTable:
    """Rock parameters as arrays for vectorised evaluation."""

    def __init__(self, rocks):
        n = len(rocks)
        self.n = n
        a = np.array([[r.x, r.y, r.radius, r.height, r.ground_z, r.rotation] for r in rocks],
                     dtype=np.float64).reshape(n, 6)
        self.x, self.y, self.r0, self.h, self.g0, self.rot = a.T
        self.c = np.maximum(self.r0, self.h)
        self.zc = self.g0 + self.h - self.c
        nf = np.array([len(r.outline) for r in rocks], dtype=np.int64)
        self.nf = nf
        width = int(nf.max()) + 1 if n and nf.max() > 0 else 2
        table = np.ones((n, width), dtype=np.float64)
        for k, r in enumerate(rocks):
            if r.outline:
                table[k, :len(r.outline)] = r.outline
                table[k, len(r.outline)] = r.outline[0]
        self.table = table.ravel()
        self.width = width
        self.reach = np.array([r.max_radius for r in rocks], dtype=np.float64)

    def evaluate(self, px, py, idx) -> np.ndarray:
        """Rock surface height at points ``(px, py)`` for rocks ``idx`` (-inf outside)."""
        dx = px - self.x[idx]
        dy = py - self.y[idx]
        rho2 = dx * dx + dy * dy
        nf = self.nf[idx]
        factor = np.ones_like(rho2)
        faceted = nf > 0
        if faceted.any():
            f = np.flatnonzero(faceted)
            theta = np.arctan2(dy[f], dx[f]) - self.rot[idx[f]]
            t = np.mod(theta / (2.0 * np.pi), 1.0) * nf[f]
            k = np.minimum(np.floor(t).astype(np.int64), nf[f] - 1)
            w = t - k
            base = idx[f] * self.width + k
            factor[f] = self.table[base] * (1.0 - w) + self.table[base + 1] * w
        rad = self.r0[idx] * factor
        s2 = rho2 / (rad * rad)
        c = self.c[idx]
        z = self.zc[idx] + c * np.sqrt(np.maximum(1.0 - s2, 0.0))
        return np.where(s2 < 1.0, z, -np.inf)


class SurfaceBase:
    """A terrain built from a smooth background plus catalogued craters and rocks.

    Subclasses set ``self.catalogue`` (then call :meth:`_build_tables`) and
    implement :meth:`_background` (and optionally :meth:`_background_grid`).
    """

    catalogue: Catalogue

    # -- to be provided by subclasses ---------------------------------------
    def _background(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _background_grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        return self._background(xs[None, :], ys[:, None])

    # -- tables ---------------------------------------------------------------
    def _build_tables(self) -> None:
        ca = self.catalogue.crater_array
        self._cx, self._cy = ca[:, 0], ca[:, 1]
        self._cr = 0.5 * ca[:, 2]
        self._cd, self._ch = ca[:, 3], ca[:, 4]
        self._creach = CRATER_REACH * self._cr
        self._rocks = _RockTable(self.catalogue.rocks)

    def _add_craters(self, out: np.ndarray, px, py, pairs) -> None:
        for p, c in pairs:
            rho = np.hypot(px[p] - self._cx[c], py[p] - self._cy[c])
            z = crater_profile(rho, self._cr[c], self._cd[c], self._ch[c])
            out += np.bincount(p, weights=z, minlength=out.size)

    def _max_rocks(self, out: np.ndarray, px, py, pairs) -> None:
        for p, r in pairs:
            z = self._rocks.evaluate(px[p], py[p], r)
            np.maximum.at(out, p, z)

    # -- public evaluation ----------------------------------------------------
    def ground_height(self, x, y) -> np.ndarray:
        """Rock-free surface height (m) at ``(x, y)`` (m, broadcastable, any shape)."""
        return self._evaluate(x, y, rocks=False)

    def height(self, x, y) -> np.ndarray:
        """Surface height z (m) at terrain-frame points ``(x, y)`` (m).

        ``x`` and ``y`` broadcast to any shape; the result has that shape
        (float64). The value at a point does not depend on the other points.
        Regular axis-aligned grids (``x`` constant down columns and increasing
        along rows, ``y`` constant along rows and increasing down columns) take
        a faster separable path with the same values.
        """
        return self._evaluate(x, y, rocks=True)

    def height_grid(self, xs, ys, *, rocks: bool = True) -> np.ndarray:
        """Heights on the grid ``ys[:, None] x xs[None, :]``, shape (ny, nx).

        ``xs`` and ``ys`` must be strictly increasing (m).
        """
        xs = np.asarray(xs, dtype=np.float64).ravel()
        ys = np.asarray(ys, dtype=np.float64).ravel()
        if xs.size > 1 and not np.all(np.diff(xs) > 0) or ys.size > 1 and not np.all(
                np.diff(ys) > 0):
            raise ValueError("height_grid needs strictly increasing xs and ys")
        out = np.ascontiguousarray(self._background_grid(xs, ys), dtype=np.float64)
        flat = out.ravel()
        if self._cx.size or (rocks and self._rocks.n):
            gx = np.broadcast_to(xs[None, :], out.shape).ravel()
            gy = np.broadcast_to(ys[:, None], out.shape).ravel()
            if self._cx.size:
                self._add_craters(flat, gx, gy,
                                  pairs_grid(xs, ys, self._cx, self._cy, self._creach))
            if rocks and self._rocks.n:
                rt = self._rocks
                self._max_rocks(flat, gx, gy, pairs_grid(xs, ys, rt.x, rt.y, rt.reach))
        return out

    def _evaluate(self, x, y, *, rocks: bool) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        grid = _as_grid(x, y)
        if grid is not None:
            xs, ys, shape = grid
            return self.height_grid(xs, ys, rocks=rocks).reshape(shape)
        x, y = np.broadcast_arrays(x, y)
        shape = x.shape
        px = np.ascontiguousarray(x).ravel()
        py = np.ascontiguousarray(y).ravel()
        out = np.array(self._background(px, py), dtype=np.float64).reshape(-1)
        if self._cx.size:
            self._add_craters(out, px, py, pairs_points(px, py, self._cx, self._cy, self._creach))
        if rocks and self._rocks.n:
            rt = self._rocks
            self._max_rocks(out, px, py, pairs_points(px, py, rt.x, rt.y, rt.reach))
        return out.reshape(shape)


def _as_grid(x: np.ndarray, y: np.ndarray):
    """``(xs, ys, shape)`` if ``(x, y)`` is an increasing axis-aligned grid, else None."""
    if x.ndim != 2 or y.ndim != 2:
        return None
    shape = np.broadcast_shapes(x.shape, y.shape)
    if shape[0] < 2 or shape[1] < 2:
        return None
    xs = x[0, :] if x.shape[1] == shape[1] else None
    ys = y[:, 0] if y.shape[0] == shape[0] else None
    if xs is None or ys is None:
        return None
    if not (np.all(np.diff(xs) > 0) and np.all(np.diff(ys) > 0)):
        return None
    if x.shape[0] > 1 and not np.array_equal(x, np.broadcast_to(xs, x.shape)):
        return None
    if y.shape[1] > 1 and not np.array_equal(y, np.broadcast_to(ys[:, None], y.shape)):
        return None
    return xs, ys, shape
