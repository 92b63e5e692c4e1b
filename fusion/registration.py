"""Registration: sensor pixels to terrain points and to the cells of a safety grid.

Onboard code: it uses the frame's onboard-safe meta (``nav_pose``, the sensor
fields of view and shapes, ``altitude``) and the measured ranges, never truth.

Range sensors (radar, lidar)
    Every pixel's ray comes from ``pixel_directions(shape, fov_deg)`` rotated by
    the navigation pose; its terrain point is ``origin + range * direction``
    (range is measured along the ray).  NaN range = no point.

Camera
    All three sensors share the navigation pose and its origin, so a camera
    ray *is* a ray of the lidar (and of the radar) at a fixed, fractional
    position in their images.  The range along a camera ray is therefore the
    lidar range image interpolated bilinearly (NaN-aware) at that position:
    the surface the lidar measured, parameterised by ray angle.  Where the
    lidar has no valid neighbour the radar range image is used the same way;
    where neither has one, the ray is intersected with the least-squares plane
    of whatever range points the frame has; with no valid range at all, with
    the horizontal plane at ``nav z - altitude``.  The registration error this
    leaves (navigation pose error, interpolation across range edges) is for
    the evaluation to measure against the truth layers.

Binning (:func:`bin_points`)
    Dense sensors (camera; lidar at low altitude) are binned forward: the
    mean, max or count of the samples whose terrain point falls in a cell.
    Sparse sensors (radar; lidar when its spacing exceeds the cell) leave
    most cells without a sample, so every cell is also mapped back: its centre
    (at the estimated surface height) is projected into the sensor image and
    the sensor's feature map is interpolated there (:func:`sample_at_cells`).
    Cells whose centre projects outside the sensor image, or onto invalid
    pixels only, are unobserved (NaN); they are never filled with zeros.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from landsafe.terrain.config import ConfigError
from landsafe.terrain.frames import focal_length_px, pixel_directions, project_points, rays_world

__all__ = [
    "SensorGeometry",
    "RangePoints",
    "sensor_geometry",
    "register_range",
    "plane_fit",
    "interp_image",
    "ray_coordinates",
    "camera_ranges",
    "register_camera",
    "bin_points",
    "CellBinner",
    "CellSampler",
    "sample_at_cells",
    "cell_centres_3d",
]


@dataclass(frozen=True)
class SensorGeometry:
    """Ray model of one sensor in a frame (navigation pose).

    Attributes
    ----------
    name : str
    shape : (rows, cols)
    fov_deg : float
    pose : ndarray (4, 4)
        World-from-sensor navigation pose.
    """

    name: str
    shape: tuple[int, int]
    fov_deg: float
    pose: np.ndarray

    @property
    def origin(self) -> np.ndarray:
        return self.pose[:3, 3]

    @property
    def pitch_rad(self) -> float:
        """Angular pixel pitch at the image centre, radians."""
        return 1.0 / focal_length_px(self.shape[1], self.fov_deg)

    def directions(self, stride: int = 1) -> np.ndarray:
        """World ray directions of every ``stride``-th pixel block centre, (rows', cols', 3)."""
        if stride == 1:
            d = pixel_directions(self.shape, self.fov_deg)
        else:
            d = _block_directions(self.shape, self.fov_deg, stride)
        return rays_world(self.pose, d)[1]


def _block_directions(shape, fov_deg, stride):
    """Sensor-frame directions through the centres of ``stride × stride`` pixel blocks."""
    rows, cols = shape
    f = focal_length_px(cols, fov_deg)
    u = (np.arange(cols // stride) * stride + 0.5 * stride - 0.5 * cols) / f
    v = (np.arange(rows // stride) * stride + 0.5 * stride - 0.5 * rows) / f
    uu, vv = np.meshgrid(u, v)
    d = np.stack([uu, vv, np.ones_like(uu)], axis=-1)
    # |d| as np.linalg.norm sums it ((u² + v²) + 1²), without its slow length-3 reduction
    return d / np.sqrt(uu * uu + vv * vv + 1.0)[..., None]


def sensor_geometry(meta: dict, sensor: str) -> SensorGeometry:
    """Ray model of ``sensor`` from onboard-safe frame ``meta``.

    ``sensors.<sensor>`` gives ``shape`` and ``fov_deg`` (the angle its pixels
    or scan points span across the columns; a scanning lidar's
    ``scan_fov_deg`` wins when present) and optionally ``rotation``, the 3×3
    body-from-sensor rotation of a sensor pointed away from the boresight: the
    sensor's pose is then ``nav_pose`` rotated by it.
    """
    try:
        s = meta["sensors"][sensor]
        pose = np.asarray(meta["nav_pose"], dtype=float)
        shape = tuple(int(v) for v in s["shape"])
        fov = float(s.get("scan_fov_deg") or s["fov_deg"])
        rot = s.get("rotation")
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(
            f"frame meta: sensors.{sensor} needs 'shape' and 'fov_deg' and meta needs "
            f"'nav_pose' ({exc!r})"
        ) from None
    if pose.shape != (4, 4):
        raise ConfigError(f"frame meta nav_pose: shape {pose.shape}, expected 4x4")
    if not (np.isfinite(fov) and 0.0 < fov < 180.0):
        raise ConfigError(f"frame meta sensors.{sensor}.fov_deg = {fov!r}: expected (0, 180)")
    if rot is not None:
        r = np.asarray(rot, dtype=float)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6):
            raise ConfigError(f"frame meta sensors.{sensor}.rotation: expected a 3x3 "
                              f"rotation matrix, got {np.asarray(rot).tolist()!r}")
        pose = pose.copy()
        pose[:3, :3] = pose[:3, :3] @ r  # world-from-body @ body-from-sensor
    return SensorGeometry(sensor, shape, fov, pose)


@dataclass
class RangePoints:
    """Terrain points of a range sensor.

    Attributes
    ----------
    geometry : SensorGeometry
    range : ndarray (rows, cols), metres (NaN = none)
    directions : ndarray (rows, cols, 3), world unit rays
    points : ndarray (rows, cols, 3), world XYZ (NaN where no range)
    """

    geometry: SensorGeometry
    range: np.ndarray
    directions: np.ndarray
    points: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.range)

    @property
    def any_valid(self) -> bool:
        return bool(self.valid.any())


def register_range(range_image, geometry: SensorGeometry) -> RangePoints:
    """Terrain points ``origin + range * direction`` of a range image."""
    rng = np.asarray(range_image, dtype=np.float64)
    if rng.shape != geometry.shape:
        raise ConfigError(
            f"{geometry.name} range: shape {rng.shape}, meta says {list(geometry.shape)}"
        )
    d = geometry.directions()
    pts = geometry.origin + rng[..., None] * d
    return RangePoints(geometry, rng, d, pts)


def plane_fit(points: np.ndarray) -> np.ndarray | None:
    """Least-squares plane ``z = a x + b y + c`` of finite points (..., 3); None if < 3."""
    p = points.reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) < 3:
        return None
    a = np.c_[p[:, 0], p[:, 1], np.ones(len(p))]
    sol, _, rank, _ = np.linalg.lstsq(a, p[:, 2], rcond=None)
    if rank < 3:  # collinear points: a horizontal plane at their mean
        return np.array([0.0, 0.0, float(p[:, 2].mean())])
    return sol


def interp_image(img: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """NaN-aware bilinear interpolation of ``img`` at pixel coordinates.

    Coordinates follow :func:`~landsafe.render.geometry.project_points`: pixel
    ``(r, c)`` spans ``[r, r+1) × [c, c+1)``, its centre at ``(r+0.5, c+0.5)``.
    Outside the image (beyond its outer edge) the result is NaN; between the
    outermost pixel centres and the edge the edge values extend.  Invalid
    neighbours are left out and the weights of the valid ones renormalised.
    """
    return _Bilinear(img.shape, rows, cols)(img)


class _Bilinear:
    """Precomputed bilinear taps at fixed coordinates (reused for several images)."""

    def __init__(self, shape, rows, cols):
        h, w = shape
        rows = np.asarray(rows, dtype=np.float64)
        cols = np.asarray(cols, dtype=np.float64)
        self.inside = (rows >= 0) & (rows <= h) & (cols >= 0) & (cols <= w)
        fr = np.clip(np.nan_to_num(rows, nan=-1.0) - 0.5, 0.0, h - 1.0)
        fc = np.clip(np.nan_to_num(cols, nan=-1.0) - 0.5, 0.0, w - 1.0)
        r0 = np.minimum(fr.astype(np.int64), max(h - 2, 0))
        c0 = np.minimum(fc.astype(np.int64), max(w - 2, 0))
        r1 = np.minimum(r0 + 1, h - 1)
        c1 = np.minimum(c0 + 1, w - 1)
        tr, tc = fr - r0, fc - c0
        self.taps = [(r0 * w + c0, (1 - tr) * (1 - tc)), (r0 * w + c1, (1 - tr) * tc),
                     (r1 * w + c0, tr * (1 - tc)), (r1 * w + c1, tr * tc)]
        self.shape = rows.shape

    def __call__(self, img: np.ndarray) -> np.ndarray:
        flat = np.asarray(img, dtype=np.float64).ravel()
        acc = np.zeros(self.shape)
        wsum = np.zeros(self.shape)
        for idx, wt in self.taps:
            v = flat[idx]
            ok = np.isfinite(v) & (wt > 0)
            acc += np.where(ok, v, 0.0) * wt
            wsum += np.where(ok, wt, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = acc / wsum
        out[~self.inside | (wsum < 1e-9)] = np.nan
        return out


def ray_coordinates(directions_world: np.ndarray, geometry: SensorGeometry):
    """Fractional pixel coordinates ``(rows, cols)`` of world rays in a co-located sensor."""
    d = directions_world @ geometry.pose[:3, :3]  # sensor frame
    f = focal_length_px(geometry.shape[1], geometry.fov_deg)
    with np.errstate(divide="ignore", invalid="ignore"):
        cols = np.where(d[..., 2] > 0, d[..., 0] / d[..., 2] * f + 0.5 * geometry.shape[1], np.nan)
        rows = np.where(d[..., 2] > 0, d[..., 1] / d[..., 2] * f + 0.5 * geometry.shape[0], np.nan)
    return rows, cols


def _ray_plane(origin, dirs, plane):
    a, b, c = plane
    # origin_z + t dz = a (ox + t dx) + b (oy + t dy) + c
    num = a * origin[0] + b * origin[1] + c - origin[2]
    den = dirs[..., 2] - a * dirs[..., 0] - b * dirs[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    return np.where(t > 0, t, np.nan)


def ground_reference(meta: dict, *range_points: RangePoints) -> np.ndarray:
    """Plane ``(a, b, c)`` of the frame's ground: LS plane of the range points (the first
    sensor with at least 3 points), else the horizontal plane at ``nav z - altitude``."""
    for rp in range_points:
        if rp is not None and rp.valid.sum() >= 3:
            plane = plane_fit(rp.points)
            if plane is not None:
                return plane
    pose = np.asarray(meta["nav_pose"], dtype=float)
    return np.array([0.0, 0.0, pose[2, 3] - float(meta["altitude"])])


def camera_ranges(dirs_world, lidar: RangePoints | None, radar: RangePoints | None,
                  plane: np.ndarray, origin) -> tuple[np.ndarray, np.ndarray]:
    """Range along camera rays: lidar, else radar range images interpolated, else the plane.

    Returns ``(range, source)`` with ``source`` 2 = lidar, 1 = radar, 0 = plane.
    """
    out = np.full(dirs_world.shape[:-1], np.nan)
    src = np.zeros(out.shape, dtype=np.int8)
    for code, rp in ((2, lidar), (1, radar)):
        if rp is None or not rp.any_valid:
            continue
        todo = np.isnan(out)
        if not todo.any():
            break
        if todo.all():  # first sensor: every ray, no gather
            r, c = ray_coordinates(dirs_world.reshape(-1, 3), rp.geometry)
        else:
            r, c = ray_coordinates(dirs_world[todo], rp.geometry)
        vals = interp_image(rp.range, r, c)
        sub = out[todo]
        got = np.isfinite(vals)
        sub[got] = vals[got]
        out[todo] = sub
        s = src[todo]
        s[got] = code
        src[todo] = s
    todo = np.isnan(out)
    if todo.any():
        out[todo] = _ray_plane(origin, dirs_world[todo], plane)
    return out, src


def register_camera(meta: dict, lidar: RangePoints | None, radar: RangePoints | None, *,
                    stride: int = 1, plane: np.ndarray | None = None):
    """Terrain points of camera pixels (or of ``stride × stride`` pixel blocks).

    Returns
    -------
    points : ndarray (rows // stride, cols // stride, 3), world XYZ
    ranges : ndarray (rows // stride, cols // stride), metres
    source : ndarray int8, 2 lidar / 1 radar / 0 plane
    """
    geo = sensor_geometry(meta, "camera")
    if plane is None:
        plane = ground_reference(meta, lidar, radar)
    dirs = geo.directions(stride)
    rng, src = camera_ranges(dirs, lidar, radar, plane, geo.origin)
    return geo.origin + rng[..., None] * dirs, rng, src


class CellBinner:
    """Cell membership of a fixed set of terrain points, for binning many layers.

    Parameters
    ----------
    grid : SafetyGrid
    points : ndarray (..., 3), world XYZ (non-finite points belong to no cell)
    """

    def __init__(self, grid, points):
        pts = np.asarray(points)
        x, y = pts[..., 0].ravel(), pts[..., 1].ravel()
        with np.errstate(invalid="ignore"):
            fi = np.floor((x - grid.x0) / grid.cell)
            fj = np.floor((y - grid.y0) / grid.cell)
        ok = (fi >= 0) & (fi < grid.nx) & (fj >= 0) & (fj < grid.ny)  # False for NaN
        self.grid = grid
        self.ok = ok
        self.idx = (fj[ok] * grid.nx + fi[ok]).astype(np.int64)
        self.n = grid.nx * grid.ny
        self._count = np.bincount(self.idx, minlength=self.n)

    def count(self) -> np.ndarray:
        """Points per cell, (ny, nx) float."""
        return self._count.reshape(self.grid.shape).astype(np.float64)

    def _values(self, values):
        v = np.asarray(values, dtype=np.float64).ravel()[self.ok]
        fin = np.isfinite(v)
        return (v, self.idx) if fin.all() else (v[fin], self.idx[fin])

    def sum(self, values) -> np.ndarray:
        """Sum of the finite values per cell (0 where none)."""
        v, idx = self._values(values)
        return np.bincount(idx, weights=v, minlength=self.n).reshape(self.grid.shape)

    def mean(self, values) -> np.ndarray:
        """Mean of the finite values per cell (NaN where none)."""
        v, idx = self._values(values)
        s = np.bincount(idx, weights=v, minlength=self.n)
        c = np.bincount(idx, minlength=self.n)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = s / c
        out[c == 0] = np.nan
        return out.reshape(self.grid.shape)

    def max(self, values) -> np.ndarray:
        """Max of the finite values per cell (NaN where none)."""
        v, idx = self._values(values)
        out = np.full(self.n, -np.inf)
        np.maximum.at(out, idx, v)
        out[~np.isfinite(out)] = np.nan
        return out.reshape(self.grid.shape)

    def any(self, mask) -> np.ndarray:
        """1 where any point of the cell has ``mask`` set, 0 where none does, NaN: no point."""
        m = np.asarray(mask, dtype=bool).ravel()[self.ok]
        hits = np.bincount(self.idx[m], minlength=self.n)
        out = (hits > 0).astype(np.float64)
        out[self._count == 0] = np.nan
        return out.reshape(self.grid.shape)


def bin_points(grid, points: np.ndarray, values=None, how: str = "mean") -> np.ndarray:
    """Bin samples at terrain ``points`` (..., 3) into the cells of ``grid``.

    Parameters
    ----------
    how : {"mean", "max", "count"}
        Per-cell mean or max of the finite ``values``, or the number of points.

    Returns
    -------
    ndarray (ny, nx): NaN where a cell got no sample (``count`` gives 0).
    """
    if how not in ("mean", "max", "count"):
        raise ConfigError(f"bin how = {how!r}: expected one of 'mean', 'max', 'count'")
    b = CellBinner(grid, points)
    return b.count() if how == "count" else getattr(b, how)(values)


def cell_centres_3d(grid, plane: np.ndarray, lidar: RangePoints | None = None) -> np.ndarray:
    """Cell centres at the estimated surface height, (ny, nx, 3).

    Height from the ground plane, refined once by the lidar heights where the
    lidar sees the cell.
    """
    xc, yc = grid.centers()
    z = plane[0] * xc + plane[1] * yc + plane[2]
    pts = np.stack([xc, yc, z], axis=-1)
    if lidar is not None and lidar.any_valid:
        g = lidar.geometry
        r, c, _ = project_points(g.pose, pts, g.shape, g.fov_deg)
        zl = interp_image(lidar.points[..., 2], r, c)
        pts[..., 2] = np.where(np.isfinite(zl), zl, z)
    return pts


class CellSampler:
    """Inverse mapping of cells into a sensor image (projection computed once).

    Each cell centre (``centres`` (ny, nx, 3), at the surface height) is
    projected into the sensor image with the navigation pose; a sensor-image
    feature map is then read there, NaN-aware bilinear (``mode="linear"``) or
    from the pixel whose ray passes through the centre (``"nearest"``).  NaN
    outside the sensor image.
    """

    def __init__(self, geometry: SensorGeometry, centres: np.ndarray, *, mode: str = "linear"):
        if mode not in ("linear", "nearest"):
            raise ConfigError(f"sample mode = {mode!r}: expected 'linear' or 'nearest'")
        r, c, depth = project_points(geometry.pose, centres, geometry.shape, geometry.fov_deg)
        r = np.where(depth > 0, r, np.nan)
        self.mode = mode
        if mode == "linear":
            self._bilinear = _Bilinear(geometry.shape, r, c)
        else:
            h, w = geometry.shape
            self._ok = np.isfinite(r) & (r >= 0) & (r < h) & (c >= 0) & (c < w)
            self._flat = (r[self._ok].astype(int) * w + c[self._ok].astype(int))
            self._shape = r.shape

    def __call__(self, values: np.ndarray) -> np.ndarray:
        if self.mode == "linear":
            return self._bilinear(values)
        out = np.full(self._shape, np.nan)
        out[self._ok] = np.asarray(values, dtype=np.float64).ravel()[self._flat]
        return out


def sample_at_cells(values: np.ndarray, geometry: SensorGeometry, centres: np.ndarray,
                    *, mode: str = "linear") -> np.ndarray:
    """A sensor-image feature map sampled at the cells' centres (see :class:`CellSampler`)."""
    return CellSampler(geometry, centres, mode=mode)(values)
