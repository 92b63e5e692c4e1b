"""Onboard terrain features f1-f7 on a frame's safety grid (paper section 3, Table 3).

:func:`extract_features` turns one frame's sensor outputs into named
``(ny, nx)`` arrays on a :class:`~landsafe.terrain.SafetyGrid` (units; how
each reaches the cells):

``height`` (f1, radar, m)
    Eq. 1, ``mean(r) - r`` read along the vertical: ``z_i - mean(z)`` of the
    beams' terrain points (range along each ray, projected on the vertical,
    so that a flat plane seen off nadir reads 0).  Interpolated between beams
    at every cell centre.
``radar_slope`` (f2, radar, rad)
    Eq. 2, gradient magnitude of the beam heights per beam step, converted to
    a slope angle with the beams' ground spacing (the Jacobian of the beam
    ground positions); ``arctan``.  Interpolated between beams.
``camera_roughness`` (f3, camera, intensity²)
    Eq. 3, intensity variance over a window ``W`` of one cell
    (``round(cell / gsd)`` px, block aligned), smoothed over 3×3 blocks; the
    mean over the cell's camera pixels.
``craters`` (f4, camera, 0/1; tier 2)
    Eq. 4, 1 where a detected crater ellipse covers any camera pixel of the
    cell, else 0.
``rocks`` (f5, camera, 0/1; tier 3)
    Eq. 5, 1 where a detected rock taller than the lander limit covers any
    camera pixel of the cell, else 0.
``lidar_slope`` (f6, lidar, rad)
    Eq. 6, ``arctan`` of the gradient of the LMedS plane around every lidar
    point; the mean over the cell's lidar points, interpolated between points
    where the lidar is sparser than the cells.
``lidar_roughness`` (f7, lidar, m)
    Eq. 7, ``|z - plane|`` of every lidar point (largest over the windows that
    hold it, see :func:`~landsafe.fusion.lmeds.lmeds_plane_fit`); the max over
    the cell's points, interpolated where the lidar is sparse.

NaN means missing: the sensor is inactive in the frame, failed (no valid
return), or did not see the cell.  Unobserved cells are never zero (a zero
would read as "safe").

The lidar plane fits run in scan space: the lidar's 100×100 points form a
near-regular grid in the scan, so :func:`~landsafe.fusion.lmeds.lmeds_planes`
fits ``z`` against the scan indices (one shared design matrix), and the
gradient is converted to terrain ``x, y`` with the Jacobian of the scan's
ground positions (the rays intersected with the frame's ground plane), which
is exact for a locally affine scan-to-ground map.

Result object: :class:`FeatureSet` *is* a read-only mapping of the feature
arrays (``fs["height"]``, ``dict(fs)``), and also carries ``.aux`` (auxiliary
onboard layers for the engines' certainty), ``.observed`` and the detections.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from landsafe.fusion.craters import crater_map, detect_craters
from landsafe.fusion.lmeds import lmeds_planes
from landsafe.fusion.registration import (
    CellBinner,
    CellSampler,
    RangePoints,
    cell_centres_3d,
    ground_reference,
    register_camera,
    register_range,
    sensor_geometry,
)
from landsafe.fusion.rocks import detect_rocks, rock_map
from landsafe.render.geometry import sun_azimuth_in_image
from landsafe.terrain.config import ConfigError

__all__ = [
    "FEATURES_BY_TIER",
    "ALL_FEATURES",
    "FEATURE_SENSOR",
    "AUX_LAYERS",
    "FeatureSet",
    "extract_features",
]

#: Table 3 of the paper, exactly.
FEATURES_BY_TIER: dict[int, tuple[str, ...]] = {
    1: ("height", "radar_slope"),
    2: ("height", "radar_slope", "craters", "camera_roughness"),
    3: ("height", "radar_slope", "rocks", "camera_roughness", "lidar_roughness", "lidar_slope"),
}

ALL_FEATURES = ("height", "radar_slope", "camera_roughness", "craters", "rocks",
                "lidar_slope", "lidar_roughness")

#: The sensor each feature comes from.
FEATURE_SENSOR = {"height": "radar", "radar_slope": "radar", "camera_roughness": "camera",
                  "craters": "camera", "rocks": "camera", "lidar_slope": "lidar",
                  "lidar_roughness": "lidar"}

#: Auxiliary onboard layers in ``FeatureSet.aux`` (all (ny, nx) float, NaN = none).
AUX_LAYERS = {
    "lidar_intensity": "mean lidar return intensity of the cell (relative)",
    "incidence_angle": "angle between the sensor ray and the fitted plane normal, rad "
                       "(lidar planes where the lidar sees the cell, else radar)",
    "radar_incidence": "radar beam vs radar-slope plane normal, rad",
    "lidar_incidence": "lidar ray vs LMedS plane normal, rad",
    "range_radar": "radar range at the cell, m",
    "range_lidar": "mean lidar range of the cell, m",
    "range_camera": "mean camera range (registration surface) of the cell, m",
    "camera_intensity": "mean camera intensity of the cell",
    "count_lidar": "lidar points binned into the cell (0 = interpolated or unseen)",
    "count_camera": "camera pixels binned into the cell",
    "rock_height": "tallest detected rock in the cell, m (0 = none seen)",
    "observed_radar": "1 where the radar sees the cell, else 0",
    "observed_camera": "1 where the camera sees the cell, else 0",
    "observed_lidar": "1 where the lidar sees the cell, else 0",
}


@dataclass(eq=False)
class FeatureSet(Mapping):
    """Features of one frame on its safety grid; a mapping of the feature arrays.

    Attributes
    ----------
    features : dict of str -> ndarray (ny, nx)
        The requested features (the tier's Table 3 subset by default).
    aux : dict of str -> ndarray (ny, nx)
        Auxiliary onboard layers (:data:`AUX_LAYERS`).
    observed : ndarray bool (ny, nx)
        Cells seen by at least one active sensor that the features use.
    observed_by : dict of sensor -> bool (ny, nx)
    tier : int
    grid : SafetyGrid
    craters, rocks : lists of detections (image coordinates)
    info : dict
        Scalars: camera gsd, stride, window sizes, sun angles in the image,
        camera registration source fractions.
    """

    features: dict
    aux: dict
    observed: np.ndarray
    observed_by: dict
    tier: int
    grid: object
    craters: list = field(default_factory=list)
    rocks: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.features[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.features)

    def __len__(self) -> int:
        return len(self.features)

    def stack(self, names=None) -> np.ndarray:
        """Features as one (ny, nx, n) float array, in ``names`` order (default: all)."""
        names = tuple(names or self.features)
        return np.stack([self.features[n] for n in names], axis=-1)


def _array(observation, name):
    if isinstance(observation, Mapping):
        v = observation.get(name)
    else:
        v = getattr(observation, name, None)
    return None if v is None else np.asarray(v)


def _nan(grid) -> np.ndarray:
    return np.full(grid.shape, np.nan)


def _ground_jacobian(geo, plane):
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


def _slope_from_index_gradient(g_row, g_col, jac):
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


def _incidence(gx, gy, dirs):
    """Angle between rays and the normals of planes with gradient (gx, gy), rad."""
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    cosang = np.clip(-(n * dirs).sum(axis=-1), -1.0, 1.0)
    return np.arccos(cosang)


def _detrended(points, plane):
    """Heights minus the frame's ground plane trend ``a x + b y`` (exact for that plane)."""
    return points[..., 2] - plane[0] * points[..., 0] - plane[1] * points[..., 1]


def _radar_layers(radar: RangePoints, plane):
    """Per-beam f1, f2 and incidence (Eqs. 1-2)."""
    z = radar.points[..., 2]
    height = z - np.nanmean(z)  # Eq. 1: mean range minus range, read along the vertical
    if min(z.shape) >= 2:
        # Eq. 2 on the heights, detrended by the ground plane so that the beams'
        # non-uniform ground spacing does not bend a plane: d/drow, d/dcol per beam
        g_row, g_col = np.gradient(_detrended(radar.points, plane))
    else:
        g_row = g_col = np.full(z.shape, np.nan)
    gx, gy = _slope_from_index_gradient(g_row, g_col, _ground_jacobian(radar.geometry, plane))
    gx, gy = gx + plane[0], gy + plane[1]
    slope = np.arctan(np.hypot(gx, gy))  # beam spacing on the ground -> slope angle
    return height, slope, _incidence(gx, gy, radar.directions)


def _lidar_layers(lidar: RangePoints, plane, window, n_subsets, seed):
    """Per-point f6, f7 and incidence from LMedS planes in scan space (Eqs. 6-7).

    The heights are detrended by the frame's ground plane first: the scan-to-
    ground map is not affine over a window (ground spacing grows off nadir), and
    without the trend a tilted plane would read as curved (rough).
    """
    planes = lmeds_planes(_detrended(lidar.points, plane), window, n_subsets=n_subsets,
                          seed=seed)
    gx, gy = _slope_from_index_gradient(planes.gradient_row, planes.gradient_col,
                                        _ground_jacobian(lidar.geometry, plane))
    gx, gy = gx + plane[0], gy + plane[1]
    slope = np.arctan(np.hypot(gx, gy))  # Eq. 6 as an angle
    rough = planes.max_residual  # Eq. 7
    return slope, rough, _incidence(gx, gy, lidar.directions)


def _choose_stride(shape, px_per_cell: float, target: float = 3.0) -> int:
    """Largest power-of-two block side dividing the image with >= ``target`` blocks per cell."""
    s = 1
    while (shape[0] % (2 * s) == 0 and shape[1] % (2 * s) == 0
           and px_per_cell / (2 * s) >= target):
        s *= 2
    return s


def _blocks(a, s, how):
    """Reduce ``s × s`` pixel blocks (sum in float64 for float input, any, max).

    Strided slice-adds: several times faster than ``reshape(...).sum(axis=(1, 3))``.
    """
    if s == 1:
        return a.astype(np.float64) if how == "sum" else a.copy()
    op = np.add if how == "sum" else np.maximum
    if how == "any":
        a = a.view(np.uint8) if a.dtype == bool else (a != 0).view(np.uint8)
    elif how == "sum" and a.dtype == bool:
        a = a.view(np.uint8).astype(np.float32)
    cols = a[:, 0::s].copy()
    for k in range(1, s):
        op(cols, a[:, k::s], out=cols)
    out = cols[0::s].copy()
    for k in range(1, s):
        op(out, cols[k::s], out=out)
    if how == "any":
        return out.astype(bool)
    return out.astype(np.float64) if how == "sum" else out


def _camera_roughness_blocks(img, s, window_px, finite=None, *, s1=None):
    """Eq. 3 at block resolution: variance over ~window_px, smoothed over 3×3 blocks.

    ``s1``: the block sums of the image (NaN as 0) when the caller has them already.
    """
    if finite is None or finite.all():
        v = img
        n = np.full((img.shape[0] // s, img.shape[1] // s), float(s * s))
    else:
        v = np.where(finite, img, np.float32(0.0))
        n = _blocks(finite, s, "sum")
    if s1 is None:
        s1 = _blocks(v, s, "sum")
    s2 = _blocks(v * v, s, "sum")
    wb = max(1, int(round(window_px / s)))
    if wb > 1:
        n, s1, s2 = (ndimage.uniform_filter(a, wb, mode="nearest") for a in (n, s1, s2))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / n
        var = np.maximum(s2 / n - mean * mean, 0.0)  # Eq. 3
    var[~(n >= 0.5 * s * s)] = np.nan  # fewer than half the pixels valid
    ok = np.isfinite(var)
    sm = ndimage.uniform_filter(np.where(ok, var, 0.0), 3, mode="nearest")
    wt = ndimage.uniform_filter(ok.astype(np.float64), 3, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = sm / wt  # "then smoothed to limit noise effects"
    out[~ok] = np.nan
    return out


def _sun_in_image(meta, plane):
    """Sun azimuth in the image (deg) and elevation above the local ground plane (deg)."""
    try:
        sun = meta["sun"]
        direction = np.asarray(sun["direction"], dtype=float)
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"frame meta: 'sun' with 'direction' is required ({exc!r})") from None
    direction = direction / np.linalg.norm(direction)
    az = sun_azimuth_in_image(direction, np.asarray(meta["nav_pose"], dtype=float))
    n = np.array([-plane[0], -plane[1], 1.0])
    n /= np.linalg.norm(n)
    el = float(np.degrees(np.arcsin(np.clip(direction @ n, -1.0, 1.0))))
    return az, el


def _rocks_at_their_range(rocks, s, brange, geo, gsd):
    """Rescale rock heights with the gsd at each rock (registered camera range there).

    :func:`detect_rocks` uses one gsd for the whole image; the shadow of a rock
    farther away covers fewer pixels.  (Rescaling with the sun elevation above
    the lidar's 9×9-window plane at each rock was tried on a procedural
    terrain and made the heights worse: that plane is far coarser than the
    ground a shadow falls on.)
    """
    if not rocks:
        return rocks
    import dataclasses

    nb_r, nb_c = brange.shape
    br = np.clip((np.array([r.row for r in rocks]) // s).astype(int), 0, nb_r - 1)
    bc = np.clip((np.array([r.col for r in rocks]) // s).astype(int), 0, nb_c - 1)
    rng = brange[br, bc]
    scale = np.where(np.isfinite(rng), rng * geo.pitch_rad / gsd, 1.0)
    return [dataclasses.replace(r, height=float(r.height * k)) for r, k in zip(rocks, scale,
                                                                                strict=True)]


def _margin_px(detections, s, brange, geo, margin_m):
    """``margin_m`` in pixels at each detection (the gsd of its registered range)."""
    if not detections or margin_m <= 0:
        return 0.0
    nb_r, nb_c = brange.shape
    br = np.clip((np.array([d.row for d in detections]) // s).astype(int), 0, nb_r - 1)
    bc = np.clip((np.array([d.col for d in detections]) // s).astype(int), 0, nb_c - 1)
    gsd = brange[br, bc] * geo.pitch_rad
    fallback = float(np.nanmedian(brange)) * geo.pitch_rad
    return margin_m / np.where(np.isfinite(gsd) & (gsd > 0), gsd, fallback)


def _camera_layers(camera, meta, grid, lidar, radar, plane, wanted, out, aux, observed_by, info,
                   *, stride, rock_height_limit_m, hazard_margin_m):
    """f3, f4, f5 and the camera's aux layers, written into ``out`` / ``aux``.

    Camera pixels are registered in ``s × s`` blocks (the block centre's ray),
    about 3 blocks per cell side; image-space maps are reduced per block (sum,
    any) and binned into the cells.  Returns ``(craters, rocks)`` detections.
    """
    geo = sensor_geometry(meta, "camera")
    if camera.shape != geo.shape:
        raise ConfigError(f"camera: shape {camera.shape}, meta says {list(geo.shape)}")
    if lidar is not None:
        ref_range = float(np.nanmedian(lidar.range))
    elif radar is not None:
        ref_range = float(np.nanmedian(radar.range))
    else:
        ref_range = float(meta["altitude"])
    px_per_cell = grid.cell / (ref_range * geo.pitch_rad)
    s = int(stride) if stride else _choose_stride(geo.shape, px_per_cell)
    if s < 1 or geo.shape[0] % s or geo.shape[1] % s:
        raise ConfigError(f"camera_stride = {s}: must divide the camera shape {geo.shape}")
    bpts, brange, bsrc = register_camera(meta, lidar, radar, stride=s, plane=plane)
    gsd = float(np.nanmedian(brange)) * geo.pitch_rad
    img = camera.astype(np.float32)
    finite_px = np.isfinite(img)
    all_finite = bool(finite_px.all())
    if not all_finite:  # blocks without a valid pixel register nowhere
        bpts = np.where(_blocks(finite_px, s, "any")[..., None], bpts, np.nan)
    cells = CellBinner(grid, bpts)
    count_b = cells.count()
    observed_by["camera"] = count_b > 0
    aux["count_camera"] = count_b * s * s
    aux["range_camera"] = cells.mean(brange)
    # block sums of the image (NaN as 0), shared by the mean intensity and Eq. 3
    block_sum = _blocks(img if all_finite else np.where(finite_px, img, np.float32(0.0)), s,
                        "sum")
    with np.errstate(invalid="ignore", divide="ignore"):
        block_mean = (block_sum / (s * s) if all_finite else
                      block_sum / _blocks(finite_px, s, "sum"))
    aux["camera_intensity"] = cells.mean(block_mean)
    window_px = grid.cell / gsd  # Eq. 3 window: one cell
    info.update(camera_gsd_m=gsd, camera_stride=s, camera_window_px=float(window_px),
                camera_source_lidar=float(np.mean(bsrc == 2)),
                camera_source_radar=float(np.mean(bsrc == 1)),
                camera_source_plane=float(np.mean(bsrc == 0)))
    if "camera_roughness" in wanted:
        out["camera_roughness"] = cells.mean(
            _camera_roughness_blocks(img, s, window_px, finite_px, s1=block_sum))
    az, el = _sun_in_image(meta, plane)
    info.update(sun_azimuth_image_deg=az, sun_elevation_local_deg=el)
    if not 0.5 < el < 89.5:  # no usable shadows: f4 / f5 stay missing (NaN)
        return [], []
    craters, rocks = [], []
    if "craters" in wanted:
        craters = detect_craters(img, az, el, gsd)
        cmap = crater_map(craters, img.shape,
                          margin_px=_margin_px(craters, s, brange, geo, hazard_margin_m))
        out["craters"] = cells.any(_blocks(cmap, s, "any"))  # Eq. 4 (+ footprint margin)
        info["n_craters"] = len(craters)
    if "rocks" in wanted:
        rocks = detect_rocks(img, az, el, gsd)
        rocks = _rocks_at_their_range(rocks, s, brange, geo, gsd)
        m = _blocks(rock_map(rocks, img.shape, min_height=rock_height_limit_m,
                             margin_px=_margin_px(rocks, s, brange, geo, hazard_margin_m)),
                    s, "any")
        out["rocks"] = cells.any(m)  # Eq. 5 (+ footprint margin)
        rh = np.zeros(m.shape)
        for r in rocks:
            br = int(np.clip(r.row // s, 0, m.shape[0] - 1))
            bc = int(np.clip(r.col // s, 0, m.shape[1] - 1))
            rh[br, bc] = max(rh[br, bc], r.height)
        aux["rock_height"] = cells.max(rh)
        info["n_rocks"] = len(rocks)
    return craters, rocks


def _lander_spec(lander):
    """A LanderSpec from None (defaults), a LanderSpec or its (possibly partial) dict."""
    from landsafe.terrain import LanderSpec

    if lander is None:
        return LanderSpec()
    if isinstance(lander, LanderSpec):
        return lander
    if isinstance(lander, Mapping):
        return LanderSpec.from_mapping(dict(lander))
    raise ConfigError(f"lander = {lander!r}: expected a LanderSpec, its dict or None")


def extract_features(
    observation,
    frame_meta: dict,
    grid,
    *,
    features: tuple[str, ...] | None = None,
    rock_height_limit_m: float | None = None,
    lander=None,
    hazard_margin_m: float | None = None,
    lidar_window: int = 9,
    n_subsets: int = 30,
    seed: int = 0,
    camera_stride: int | None = None,
) -> FeatureSet:
    """Features f1-f7 of one frame on ``grid`` (paper section 3).

    Parameters
    ----------
    observation : Observation or mapping
        Sensor arrays ``camera``, ``lidar_range``, ``lidar_intensity``,
        ``radar_range`` (NaN = invalid).  Its ``truth`` is never read.
    frame_meta : dict
        Onboard-safe frame meta (``tier``, ``active``, ``nav_pose``,
        ``altitude``, ``sun``, ``sensors``); a ``"truth"`` key is ignored.
    grid : SafetyGrid
    features : tuple of str, optional
        Features to return; default the frame tier's Table 3 subset
        (:data:`FEATURES_BY_TIER`).  Any of :data:`ALL_FEATURES` may be asked for.
    rock_height_limit_m : float, optional
        Rocks taller than this set f5 (default: ``lander.max_rock_height_m``).
    lander : LanderSpec or its dict, optional
        The lander's own limits (onboard knowledge; default ``LanderSpec()``):
        the rock-height limit and the footprint that the hazard margin uses.
    hazard_margin_m : float, optional
        Widening of the f4 / f5 hazard maps, metres on the ground: each
        detected rock disk / crater ellipse grows by this much, so the maps mark
        every cell from which a lander would touch the hazard (the ground truth's
        rule: hazard centre within footprint radius + hazard radius).  Default:
        the lander's footprint radius, ``footprint_diameter_m / 2``; 0 gives
        Eqs. 4-5 literally (only the cells under the detections).
    lidar_window : int
        Odd LMedS window side, lidar points.
    n_subsets, seed :
        LMedS random subsets (see :func:`~landsafe.fusion.lmeds.lmeds_plane_fit`).
    camera_stride : int, optional
        Camera block side for registration (default: about 3 blocks per cell side).

    Returns
    -------
    FeatureSet
        A mapping ``name -> (ny, nx)`` float array plus ``.aux``, ``.observed``.
    """
    meta = {k: v for k, v in frame_meta.items() if k != "truth"}
    try:
        tier = int(meta["tier"])
        active = set(meta["active"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"frame meta: 'tier' and 'active' are required ({exc!r})") from None
    if tier not in FEATURES_BY_TIER:
        raise ConfigError(f"frame meta tier = {tier!r}: expected 1, 2 or 3")
    wanted = tuple(features) if features is not None else FEATURES_BY_TIER[tier]
    bad = [f for f in wanted if f not in ALL_FEATURES]
    if bad:
        raise ConfigError(f"features: {bad[0]!r} unknown; allowed: {', '.join(ALL_FEATURES)}")
    spec = _lander_spec(lander)
    if rock_height_limit_m is None:
        rock_height_limit_m = float(spec.max_rock_height_m)
    if hazard_margin_m is None:
        hazard_margin_m = 0.5 * float(spec.footprint_diameter_m)
    hazard_margin_m = float(hazard_margin_m)
    if not (np.isfinite(hazard_margin_m) and hazard_margin_m >= 0):
        raise ConfigError(f"hazard_margin_m = {hazard_margin_m!r}: expected metres >= 0")
    need = {FEATURE_SENSOR[f] for f in wanted}

    out = {f: _nan(grid) for f in ALL_FEATURES}
    aux = {k: _nan(grid) for k in AUX_LAYERS}
    observed_by = {s: np.zeros(grid.shape, bool) for s in ("radar", "camera", "lidar")}
    info: dict = {}

    def _range_sensor(name, key):
        if name not in active:
            return None
        arr = _array(observation, key)
        if arr is None or not np.isfinite(arr).any():
            return None
        return register_range(arr, sensor_geometry(meta, name))

    radar = _range_sensor("radar", "radar_range")
    lidar = _range_sensor("lidar", "lidar_range")
    plane = ground_reference(meta, lidar, radar)
    centres = cell_centres_3d(grid, plane, lidar)

    if radar is not None:  # f1, f2 (Eqs. 1-2), sampled at the cells between beams
        height, slope, inc = _radar_layers(radar, plane)
        at_cells = CellSampler(radar.geometry, centres)
        out["height"] = at_cells(height)
        out["radar_slope"] = at_cells(slope)
        aux["range_radar"] = at_cells(radar.range)
        aux["radar_incidence"] = at_cells(inc)
        aux["incidence_angle"] = aux["radar_incidence"].copy()
        observed_by["radar"] = np.isfinite(out["height"])

    if lidar is not None:  # f6, f7 (Eqs. 6-7) and the lidar's certainty layers
        slope, rough, inc = _lidar_layers(lidar, plane, lidar_window, n_subsets, seed)
        binner = CellBinner(grid, lidar.points)
        at_cells = CellSampler(lidar.geometry, centres)
        count = binner.count()
        inten = _array(observation, "lidar_intensity")
        inten = (np.where(lidar.valid, inten, np.nan) if inten is not None
                 else np.full(lidar.geometry.shape, np.nan))

        def both(values, how):  # forward where the cell holds points, else inverse
            return np.where(count > 0, getattr(binner, how)(values), at_cells(values))

        out["lidar_slope"] = both(slope, "mean")
        out["lidar_roughness"] = both(rough, "max")
        aux["lidar_intensity"] = both(inten, "mean")
        aux["range_lidar"] = both(lidar.range, "mean")
        inc_l = aux["lidar_incidence"] = both(inc, "mean")
        seen = np.isfinite(aux["range_lidar"])
        aux["incidence_angle"] = np.where(np.isfinite(inc_l), inc_l, aux["incidence_angle"])
        aux["count_lidar"] = count
        observed_by["lidar"] = seen

    camera = _array(observation, "camera") if "camera" in active else None
    craters_found, rocks_found = [], []
    if camera is not None and camera.ndim == 2 and np.isfinite(camera).any():
        craters_found, rocks_found = _camera_layers(
            camera, meta, grid, lidar, radar, plane, wanted, out, aux, observed_by, info,
            stride=camera_stride, rock_height_limit_m=rock_height_limit_m,
            hazard_margin_m=hazard_margin_m)

    for s_name, mask in observed_by.items():
        aux[f"observed_{s_name}"] = mask.astype(np.float64)
    # a feature is missing where its sensor did not see the cell
    for f in ALL_FEATURES:
        out[f] = np.where(observed_by[FEATURE_SENSOR[f]], out[f], np.nan)
    observed = np.zeros(grid.shape, bool)
    for s_name in need:
        observed |= observed_by[s_name]
    return FeatureSet(
        features={f: out[f] for f in wanted},
        aux=aux,
        observed=observed,
        observed_by=observed_by,
        tier=tier,
        grid=grid,
        craters=craters_found,
        rocks=rocks_found,
        info=info,
    )
