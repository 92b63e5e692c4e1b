"""Range-sensor features: f1, f2 from the radar beams and f6, f7 from the lidar (Eqs. 1-2, 6-7).

Both work per sensor sample (beam or scan point) in the sensor's own index
space; :func:`landsafe.fusion.features.extract_features` carries them to the
cells.  Gradients in index space become terrain slopes through the Jacobian of
the rays' ground positions on the frame's ground plane, which is exact for a
locally affine scan-to-ground map.
"""

from __future__ import annotations

import numpy as np

from landsafe.fusion.lmeds import lmeds_planes
from landsafe.fusion.registration import RangePoints

__all__ = ["detrended", "ground_jacobian", "incidence", "lidar_layers", "radar_layers",
           "slope_from_index_gradient"]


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
