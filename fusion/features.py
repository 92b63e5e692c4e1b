"""Onboard terrain features on a frame's safety grid: Table 3 (f1-f7) and the ``landsafe`` set.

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

The ``landsafe`` feature set (:data:`~landsafe.terrain.tables.FEATURE_SETS`)
adds footprint-scale and scale-free features:

``rock_height`` (camera, m)
    The tallest detected rock whose nominal disc a landing footprint centred
    anywhere in the cell touches: the ground truth's reach ``R_f + D / 2``
    (:mod:`landsafe.terrain.truth`) with the detected rocks' registered ground
    position, estimated diameter (shadow width) and height
    (:func:`~landsafe.fusion.rocks.footprint_rock_height`).  0 where the camera
    saw the cell and no rock reaches it; NaN where it did not see the cell or
    the sun is too low or too high for shadows.  ``rock_position="centre"``
    measures the reach from the cell centre only (the truth's one landing
    position of a cell no wider than ``R_f``).
``texture_gradient``, ``texture_spread``, ``shadow_fraction`` (camera, 1)
    Of the background ratio ``image / local background mean`` (a box of 3
    footprint diameters on the ground, at least 3 registration blocks): the
    largest gradient magnitude over the cell's pixels (central differences,
    per pixel), the standard deviation over them, the share of them below the
    shadow ratio 0.55 (:func:`~landsafe.fusion.camera_features.texture_blocks`).
    Independent of exposure and albedo; at pixel scale, not smoothed across cells.
``lidar_fp_slope`` (lidar, rad), ``lidar_fp_roughness`` (lidar, m)
    Least-squares plane through the lidar points within one footprint radius
    of the cell centre (cells no larger than a footprint) or inside the cell
    (larger cells): its slope, and ``max - min`` of the residuals, as ALHAT and
    S4 do (:func:`~landsafe.fusion.range_features.footprint_planes`).  NaN with
    fewer than 5 points.  Works from the lidar meta as given (``fov_deg``, or a
    scan's ``scan_fov_deg``, and an optional body-from-scan ``rotation``, see
    :func:`~landsafe.fusion.registration.sensor_geometry`).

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

from landsafe.fusion.camera_features import camera_layers
from landsafe.fusion.names import ALL_FEATURES, FEATURE_SENSOR, FEATURES_BY_TIER, SENSORS
from landsafe.fusion.range_features import footprint_planes, incidence, lidar_layers, radar_layers
from landsafe.fusion.registration import (
    CellBinner,
    CellSampler,
    cell_centres_3d,
    ground_reference,
    register_range,
    sensor_geometry,
)
from landsafe.terrain.config import ConfigError
from landsafe.terrain.lander import LanderSpec
from landsafe.terrain.tables import DEFAULT_FEATURE_SET, FEATURE_SETS, check_feature_set

__all__ = [
    "FEATURES_BY_TIER",
    "ALL_FEATURES",
    "FEATURE_SENSOR",
    "FEATURE_SETS",
    "KNOWN_FEATURES",
    "AUX_LAYERS",
    "FeatureSet",
    "extract_features",
]

#: Every feature :func:`extract_features` computes: Table 3's f1-f7, then the
#: ``landsafe`` set's additions.
KNOWN_FEATURES: tuple[str, ...] = ALL_FEATURES + tuple(
    f for f in FEATURE_SENSOR if f not in ALL_FEATURES)

#: Auxiliary onboard layers in ``FeatureSet.aux`` (all (ny, nx) float, NaN = none).
AUX_LAYERS = {
    "lidar_intensity": "mean lidar return intensity of the cell (relative)",
    "incidence_angle": "angle between the sensor ray and the fitted plane normal, rad "
                       "(lidar planes where the lidar sees the cell, else radar)",
    "radar_incidence": "radar beam vs radar-slope plane normal, rad",
    "lidar_incidence": "lidar ray vs plane normal, rad (the LMedS planes when f6 / f7 are "
                       "asked for, else the footprint planes)",
    "range_radar": "radar range at the cell, m",
    "range_lidar": "mean lidar range of the cell, m",
    "range_camera": "mean camera range (registration surface) of the cell, m",
    "camera_intensity": "mean camera intensity of the cell",
    "count_lidar": "lidar points binned into the cell (0 = interpolated or unseen)",
    "count_camera": "camera pixels binned into the cell",
    "count_lidar_footprint": "lidar points of the cell's footprint plane (lidar_fp_*)",
    "rock_height_cell": "tallest detected rock whose centre is in the cell, m (0 = none seen)",
    "spacing_camera": "camera ground sample distance at the cell, m: camera range x "
                      "angular pixel step (NaN where the camera does not see the cell)",
    "spacing_lidar": "lidar point spacing at the cell, m: lidar range x angular scan step "
                     "(NaN where the lidar does not see the cell)",
    "spacing_radar": "radar beam spacing at the cell, m: radar range x angular beam step "
                     "(NaN where the radar does not see the cell)",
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
        The requested features (the tier's features of the feature set by default).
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


def _spacing(aux_range, meta, sensor):
    """``range * angular pixel step`` (m) where the range is known, else NaN."""
    try:
        pitch = sensor_geometry(meta, sensor).pitch_rad
    except ConfigError:
        return None
    return aux_range * pitch


def extract_features(
    observation,
    frame_meta: dict,
    grid,
    *,
    lander=None,
    features: tuple[str, ...] | None = None,
    feature_set: str = DEFAULT_FEATURE_SET,
    rock_height_limit_m: float | None = None,
    hazard_margin_m: float | None = None,
    rock_reach_margin_m: float = 0.0,
    rock_position: str = "cell",
    texture_background_m: float | None = None,
    shadow_ratio: float = 0.55,
    min_footprint_points: int = 5,
    lidar_window: int = 9,
    n_subsets: int = 30,
    seed: int = 0,
    camera_stride: int | None = None,
) -> FeatureSet:
    """The features of one frame on ``grid`` (module docstring for each).

    Parameters
    ----------
    observation : Observation or mapping
        Sensor arrays ``camera``, ``lidar_range``, ``lidar_intensity``,
        ``radar_range`` (NaN = invalid).  Its ``truth`` is never read.
    frame_meta : dict
        Onboard-safe frame meta (``tier``, ``active``, ``nav_pose``,
        ``altitude``, ``sun``, ``sensors``); a ``"truth"`` key is ignored.
    grid : SafetyGrid
    lander : LanderSpec or its dict, optional
        The lander's own limits (onboard knowledge; default ``LanderSpec()``):
        the rock-height limit of f5, the footprint of the hazard margin, of
        ``rock_height``'s reach and of the lidar footprint planes.
    features : tuple of str, optional
        Features to return (any of :data:`KNOWN_FEATURES`); overrides
        ``feature_set``.
    feature_set : str
        A name of :data:`~landsafe.terrain.tables.FEATURE_SETS`: the frame
        tier's features of that set (``"paper"``: Table 3, ``"landsafe"``:
        the footprint-scale set, the default).
    rock_height_limit_m : float, optional
        Rocks taller than this set f5 (default: ``lander.max_rock_height_m``).
    hazard_margin_m : float, optional
        Widening of the f4 / f5 hazard maps, metres on the ground: each
        detected rock disk / crater ellipse grows by this much, so the maps mark
        every cell from which a lander would touch the hazard (the ground truth's
        rule: hazard centre within footprint radius + hazard radius).  Default:
        the lander's footprint radius, ``footprint_diameter_m / 2``; 0 gives
        Eqs. 4-5 literally (only the cells under the detections).
    rock_reach_margin_m : float
        Extra reach of ``rock_height`` beyond the truth's ``R_f + D / 2``
        (m; e.g. for the navigation error).  0: the truth's rule.
    rock_position : {"cell", "centre"}
        Where ``rock_height``'s footprint may be centred: anywhere in the cell
        (default) or at its centre only.
    texture_background_m : float, optional
        Side of the background box of the texture features, metres on the
        ground (default: 3 footprint diameters).
    shadow_ratio : float
        ``shadow_fraction`` counts pixels darker than this share of their
        background (the rock detector's shadow threshold).
    min_footprint_points : int
        Fewest lidar points of a footprint plane (``lidar_fp_*``; NaN below).
    lidar_window : int
        Odd LMedS window side, lidar points (f6, f7).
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
    if features is not None:
        wanted = tuple(features)
    else:
        wanted = FEATURE_SETS[check_feature_set(feature_set)][tier]
    bad = [f for f in wanted if f not in KNOWN_FEATURES]
    if bad:
        raise ConfigError(f"features: {bad[0]!r} unknown; allowed: {', '.join(KNOWN_FEATURES)}")
    spec = LanderSpec.coerce(lander)
    radius = 0.5 * float(spec.footprint_diameter_m)
    if rock_height_limit_m is None:
        rock_height_limit_m = float(spec.max_rock_height_m)
    if hazard_margin_m is None:
        hazard_margin_m = radius
    if texture_background_m is None:
        texture_background_m = 6.0 * radius
    for name, v in (("hazard_margin_m", hazard_margin_m),
                    ("rock_reach_margin_m", rock_reach_margin_m)):
        if not (np.isfinite(float(v)) and float(v) >= 0):
            raise ConfigError(f"{name} = {v!r}: expected metres >= 0")
    if not (np.isfinite(float(texture_background_m)) and float(texture_background_m) > 0):
        raise ConfigError(f"texture_background_m = {texture_background_m!r}: expected metres > 0")
    if rock_position not in ("cell", "centre"):
        raise ConfigError(f"rock_position = {rock_position!r}: expected 'cell' or 'centre'")
    if not 0.0 < float(shadow_ratio) < 1.0:
        raise ConfigError(f"shadow_ratio = {shadow_ratio!r}: expected a number in (0, 1)")
    hazard_margin_m = float(hazard_margin_m)
    need = {FEATURE_SENSOR[f] for f in wanted}

    out = {f: _nan(grid) for f in KNOWN_FEATURES}
    aux = {k: _nan(grid) for k in AUX_LAYERS}
    observed_by = {s: np.zeros(grid.shape, bool) for s in SENSORS}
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
        height, slope, inc = radar_layers(radar, plane)
        at_cells = CellSampler(radar.geometry, centres)
        out["height"] = at_cells(height)
        out["radar_slope"] = at_cells(slope)
        aux["range_radar"] = at_cells(radar.range)
        aux["radar_incidence"] = at_cells(inc)
        aux["incidence_angle"] = aux["radar_incidence"].copy()
        observed_by["radar"] = np.isfinite(out["height"])

    if lidar is not None:  # f6, f7 (Eqs. 6-7), the footprint planes, certainty layers
        binner = CellBinner(grid, lidar.points)
        at_cells = CellSampler(lidar.geometry, centres)
        count = binner.count()
        inten = _array(observation, "lidar_intensity")
        inten = (np.where(lidar.valid, inten, np.nan) if inten is not None
                 else np.full(lidar.geometry.shape, np.nan))

        def both(values, how):  # forward where the cell holds points, else inverse
            return np.where(count > 0, getattr(binner, how)(values), at_cells(values))

        inc_l = None
        if "lidar_slope" in wanted or "lidar_roughness" in wanted:
            slope, rough, inc = lidar_layers(lidar, plane, lidar_window, n_subsets, seed)
            out["lidar_slope"] = both(slope, "mean")
            out["lidar_roughness"] = both(rough, "max")
            inc_l = both(inc, "mean")
        if "lidar_fp_slope" in wanted or "lidar_fp_roughness" in wanted or inc_l is None:
            fp = footprint_planes(lidar.points, grid, radius, min_points=min_footprint_points)
            out["lidar_fp_slope"] = fp.slope
            out["lidar_fp_roughness"] = fp.roughness
            aux["count_lidar_footprint"] = fp.count
            if inc_l is None:  # ray to the cell centre vs the footprint plane's normal
                ray = centres - lidar.geometry.origin
                ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
                inc_l = incidence(fp.gx, fp.gy, ray)
        aux["lidar_intensity"] = both(inten, "mean")
        aux["range_lidar"] = both(lidar.range, "mean")
        aux["lidar_incidence"] = inc_l
        seen = np.isfinite(aux["range_lidar"])
        aux["incidence_angle"] = np.where(np.isfinite(inc_l), inc_l, aux["incidence_angle"])
        aux["count_lidar"] = count
        observed_by["lidar"] = seen

    camera = _array(observation, "camera") if "camera" in active else None
    craters_found, rocks_found = [], []
    if camera is not None and camera.ndim == 2 and np.isfinite(camera).any():
        cam = camera_layers(camera, meta, grid, lidar, radar, plane, wanted,
                            stride=camera_stride, rock_height_limit_m=rock_height_limit_m,
                            hazard_margin_m=hazard_margin_m, footprint_radius_m=radius,
                            texture_background_m=float(texture_background_m),
                            shadow_ratio=float(shadow_ratio),
                            rock_reach_margin_m=float(rock_reach_margin_m),
                            rock_position=rock_position)
        out.update(cam.features)
        aux.update(cam.aux)
        info.update(cam.info)
        observed_by["camera"] = cam.observed
        craters_found, rocks_found = cam.craters, cam.rocks

    for s_name, key in (("camera", "range_camera"), ("lidar", "range_lidar"),
                        ("radar", "range_radar")):
        if s_name in active:
            sp = _spacing(aux[key], meta, s_name)
            if sp is not None:
                aux[f"spacing_{s_name}"] = np.where(observed_by[s_name], sp, np.nan)
    for s_name, mask in observed_by.items():
        aux[f"observed_{s_name}"] = mask.astype(np.float64)
    # a feature is missing where its sensor did not see the cell
    for f in wanted:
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
