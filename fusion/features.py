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

from landsafe.fusion.camera_features import camera_layers
from landsafe.fusion.names import ALL_FEATURES, FEATURE_SENSOR, FEATURES_BY_TIER, SENSORS
from landsafe.fusion.range_features import lidar_layers, radar_layers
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

__all__ = [
    "FEATURES_BY_TIER",
    "ALL_FEATURES",
    "FEATURE_SENSOR",
    "AUX_LAYERS",
    "FeatureSet",
    "extract_features",
]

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
    spec = LanderSpec.coerce(lander)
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

    if lidar is not None:  # f6, f7 (Eqs. 6-7) and the lidar's certainty layers
        slope, rough, inc = lidar_layers(lidar, plane, lidar_window, n_subsets, seed)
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
        cam = camera_layers(camera, meta, grid, lidar, radar, plane, wanted,
                            stride=camera_stride, rock_height_limit_m=rock_height_limit_m,
                            hazard_margin_m=hazard_margin_m)
        out.update(cam.features)
        aux.update(cam.aux)
        info.update(cam.info)
        observed_by["camera"] = cam.observed
        craters_found, rocks_found = cam.craters, cam.rocks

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
