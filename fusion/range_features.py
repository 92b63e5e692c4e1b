"""Range-sensor features: f1, f2 from the radar beams and f6, f7 from the lidar (Eqs. 1-2, 6-7).

Both work per sensor sample (beam or scan point) in the sensor's own index
space; :func:`landsafe.fusion.features.extract_features` carries them to the
cells.  Gradients in index space become terrain slopes through the Jacobian of
the rays' ground positions on the frame's ground plane, which is exact for a
locally affine scan-to-ground map.

:func:`footprint_planes` is the footprint-scale alternative (the ``landsafe``
feature set's ``lidar_fp_slope`` / ``lidar_fp_roughness``): one least-squares
plane per cell through the points of one landing footprint, in terrain
coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from landsafe.fusion.lmeds import lmeds_planes
from landsafe.fusion.registration import RangePoints

__all__ = ["FootprintPlanes", "detrended", "footprint_planes", "ground_jacobian", "incidence",
           "lidar_layers", "radar_layers", "slope_from_index_gradient"]


def ground_jacobian(geo, plane):
    """d(x, y)/d(row, col) of a sensor's rays on the ground plane, (rows, cols, 2, 2)."""
    d = geo.directions()
    a, b, c = plane
    o = geo.origin
    den = d[..., 2] - a * d[..., 0] - b * d[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (a * o[0] + b * o[1] + c - o[2]) / den
    p = o + t[..., None] * d
    jac = np.empty(d.shape[:2] + (2, 2))
    for k in range(2):  # x, y
        if d.shape[0] > 1 and d.shape[1] > 1:
            dr, dc = np.gradient(p[..., k])
        else:
            dr = dc = np.zeros(d.shape[:2])
        jac[..., k, 0], jac[..., k, 1] = dr, dc
    return jac


def slope_from_index_gradient(g_row, g_col, jac):
    """Terrain gradient ``(dz/dx, dz/dy)`` from ``dz/drow, dz/dcol`` and the Jacobian."""
    # [g_row, g_col] = J^T [gx, gy]  ->  [gx, gy] = J^-T [g_row, g_col]
    jt = np.swapaxes(jac, -1, -2)
    g = np.stack([g_row, g_col], axis=-1)[..., None]
    ok = np.isfinite(g).all(axis=(-2, -1)) & np.isfinite(jt).all(axis=(-2, -1))
    det = jt[..., 0, 0] * jt[..., 1, 1] - jt[..., 0, 1] * jt[..., 1, 0]
    ok &= np.abs(det) > 1e-12
    out = np.full(g_row.shape + (2,), np.nan)
    jt_ok = jt[ok]
    out[ok] = np.linalg.solve(jt_ok, g[ok])[..., 0]
    return out[..., 0], out[..., 1]


def incidence(gx, gy, dirs):
    """Angle between rays and the normals of planes with gradient (gx, gy), rad."""
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    cosang = np.clip(-(n * dirs).sum(axis=-1), -1.0, 1.0)
    return np.arccos(cosang)


def detrended(points, plane):
    """Heights minus the frame's ground plane trend ``a x + b y`` (exact for that plane)."""
    return points[..., 2] - plane[0] * points[..., 0] - plane[1] * points[..., 1]


def radar_layers(radar: RangePoints, plane):
    """Per-beam f1, f2 and incidence (Eqs. 1-2)."""
    z = radar.points[..., 2]
    height = z - np.nanmean(z)  # Eq. 1: mean range minus range, read along the vertical
    if min(z.shape) >= 2:
        # Eq. 2 on the heights, detrended by the ground plane so that the beams'
        # non-uniform ground spacing does not bend a plane: d/drow, d/dcol per beam
        g_row, g_col = np.gradient(detrended(radar.points, plane))
    else:
        g_row = g_col = np.full(z.shape, np.nan)
    gx, gy = slope_from_index_gradient(g_row, g_col, ground_jacobian(radar.geometry, plane))
    gx, gy = gx + plane[0], gy + plane[1]
    slope = np.arctan(np.hypot(gx, gy))  # beam spacing on the ground -> slope angle
    return height, slope, incidence(gx, gy, radar.directions)


def lidar_layers(lidar: RangePoints, plane, window, n_subsets, seed):
    """Per-point f6, f7 and incidence from LMedS planes in scan space (Eqs. 6-7).

    The heights are detrended by the frame's ground plane first: the scan-to-
    ground map is not affine over a window (ground spacing grows off nadir), and
    without the trend a tilted plane would read as curved (rough).
    """
    planes = lmeds_planes(detrended(lidar.points, plane), window, n_subsets=n_subsets,
                          seed=seed)
    gx, gy = slope_from_index_gradient(planes.gradient_row, planes.gradient_col,
                                        ground_jacobian(lidar.geometry, plane))
    gx, gy = gx + plane[0], gy + plane[1]
    slope = np.arctan(np.hypot(gx, gy))  # Eq. 6 as an angle
    rough = planes.max_residual  # Eq. 7
    return slope, rough, incidence(gx, gy, lidar.directions)


@dataclass
class FootprintPlanes:
    """Least-squares planes of the range points of each cell's footprint, all (ny, nx).

    ``slope`` (rad), ``roughness`` (m, max - min of the vertical residuals),
    ``gx, gy`` (the plane's dz/dx, dz/dy), ``count`` (points used; NaN layers
    where it is below the minimum or the points are collinear); ``stride`` the
    scan thinning (1: every point).
    """

    slope: np.ndarray
    roughness: np.ndarray
    gx: np.ndarray
    gy: np.ndarray
    count: np.ndarray
    stride: int = 1


def _footprint_pairs(grid, px, py, radius):
    """(flat cell, point) pairs sorted by cell: the points within ``radius`` of the cell
    centre (cells no larger than ``2 radius``), else the points inside the cell.

    Points are sorted by the cell they lie in (on the grid widened by the reach);
    each cell takes the points of the ``(2k + 1)²`` cells around it and keeps
    those within reach, so the pairs come out grouped by cell.
    """
    k = 0 if grid.cell > 2.0 * radius else int(np.floor(radius / grid.cell + 0.5))
    nxe, nye = grid.nx + 2 * k, grid.ny + 2 * k
    with np.errstate(invalid="ignore"):
        fi = np.floor((px - grid.x0) / grid.cell) + k
        fj = np.floor((py - grid.y0) / grid.cell) + k
    inside = np.flatnonzero((fi >= 0) & (fi < nxe) & (fj >= 0) & (fj < nye))
    res = (fj[inside] * nxe + fi[inside]).astype(np.int64)
    order = np.argsort(res, kind="stable")
    pts = inside[order]
    per = np.bincount(res, minlength=nxe * nye)
    first = np.cumsum(per) - per
    jj, ii = np.divmod(np.arange(grid.ny * grid.nx), grid.nx)
    off = np.arange(-k, k + 1)
    dj, di = (o.ravel() for o in np.meshgrid(off, off, indexing="ij"))
    src = ((jj[:, None] + k + dj[None, :]) * nxe + (ii[:, None] + k + di[None, :])).ravel()
    n = per[src]
    seg = np.repeat(np.arange(src.size), n)
    local = np.arange(seg.size) - np.repeat(np.cumsum(n) - n, n)
    pt = pts[first[src][seg] + local]
    cell = seg // off.size**2
    if k:
        xs = grid.x0 + (ii + 0.5) * grid.cell
        ys = grid.y0 + (jj + 0.5) * grid.cell
        keep = (xs[cell] - px[pt]) ** 2 + (ys[cell] - py[pt]) ** 2 <= radius * radius
        cell, pt = cell[keep], pt[keep]
    return cell, pt


def footprint_planes(points, grid, footprint_radius_m: float, *, min_points: int = 5,
                     max_pairs: int = 150_000) -> FootprintPlanes:
    """Plane fit over the points of one landing footprint per cell (as ALHAT / S4 do).

    Cells no larger than a footprint (side <= ``2 R_f``) take the points within
    ``R_f`` (horizontal distance, m) of the cell centre, larger cells the points
    inside the cell.  ``z = a x + b y + c`` by least squares; slope
    ``arctan(hypot(a, b))`` (rad) and roughness ``max - min`` of the residuals
    ``z - plane`` (m).  NaN where fewer than ``min_points`` points or they are
    collinear.

    Cost bound: with cells much smaller than a footprint and a dense scan every
    point falls in many cells' footprints; when the (cell, point) pairs would
    exceed ``max_pairs`` the scan is thinned to every ``t``-th row and column
    (``t`` as small as keeps the bound; ``FootprintPlanes.stride``), which keeps
    its spacing regular.

    Parameters
    ----------
    points : ndarray (rows, cols, 3) or (n, 3)
        World XYZ (m) of a scan; non-finite points are skipped.
    grid : SafetyGrid
    footprint_radius_m : float
    min_points : int
    max_pairs : int
    """
    if not (np.isfinite(footprint_radius_m) and footprint_radius_m > 0):
        raise ValueError(f"footprint_radius_m = {footprint_radius_m!r}: expected metres > 0")
    if int(min_points) < 3:
        raise ValueError(f"min_points = {min_points!r}: a plane needs at least 3")
    p = np.asarray(points, dtype=np.float64)
    n_cells = grid.nx * grid.ny
    radius = float(footprint_radius_m)
    per_point = 1.0 if grid.cell > 2.0 * radius else min(n_cells, np.pi * (radius / grid.cell)**2)
    n_valid = int(np.isfinite(p).all(axis=-1).sum())
    stride = max(1, int(np.ceil(np.sqrt(n_valid * per_point / max(int(max_pairs), 1)))))
    if stride > 1:
        p = p[::stride, ::stride] if p.ndim == 3 else p[:: stride * stride]
    p = p.reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    out = FootprintPlanes(*(np.full(n_cells, np.nan) for _ in range(4)),
                          count=np.zeros(n_cells), stride=stride)
    cell, pt = _footprint_pairs(grid, p[:, 0], p[:, 1], radius)
    if cell.size:
        # pairs grouped by cell: per-cell sums with reduceat over the groups
        start = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
        cells = cell[start]
        count = np.diff(np.r_[start, cell.size]).astype(np.float64)

        def total(w):
            return np.add.reduceat(w, start)

        # coordinates about the cell centre and the cell's mean height (conditioning)
        dx = p[pt, 0] - (grid.x0 + (cells % grid.nx + 0.5) * grid.cell).repeat(
            count.astype(np.int64))
        dy = p[pt, 1] - (grid.y0 + (cells // grid.nx + 0.5) * grid.cell).repeat(
            count.astype(np.int64))
        z = p[pt, 2]
        z = z - (total(z) / count).repeat(count.astype(np.int64))
        sx, sy, sxx, sxy, syy, sxz, syz, sz = (total(w) for w in (dx, dy, dx * dx, dx * dy,
                                                                 dy * dy, dx * z, dy * z, z))
        vxx, vyy, vxy = sxx - sx * sx / count, syy - sy * sy / count, sxy - sx * sy / count
        det = vxx * vyy - vxy * vxy
        ok = (count >= min_points) & (det > 1e-9 * (vxx + vyy) ** 2)
        a_mat = np.stack([np.stack([sxx, sxy, sx], -1), np.stack([sxy, syy, sy], -1),
                          np.stack([sx, sy, count], -1)], -2)
        coef = np.full((cells.size, 3), np.nan)
        coef[ok] = np.linalg.solve(a_mat[ok], np.stack([sxz, syz, sz], -1)[ok][..., None])[..., 0]
        rep = count.astype(np.int64)
        r = z - (coef[:, 0].repeat(rep) * dx + coef[:, 1].repeat(rep) * dy
                 + coef[:, 2].repeat(rep))
        rough = np.maximum.reduceat(r, start) - np.minimum.reduceat(r, start)
        out.count[cells] = count
        out.gx[cells], out.gy[cells] = coef[:, 0], coef[:, 1]
        out.slope[cells] = np.arctan(np.hypot(coef[:, 0], coef[:, 1]))
        out.roughness[cells] = np.where(ok, rough, np.nan)
    for k in ("slope", "roughness", "gx", "gy", "count"):
        setattr(out, k, getattr(out, k).reshape(grid.shape))
    return out
