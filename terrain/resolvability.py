"""Which sensor resolves which hazard, from its ground sample spacing: one rule for all.

A sensor can only veto a hazard it can see. Whether it can is a matter of
sampling: a hazard of size ``L`` seen with a ground sample spacing ``s``
(camera ground sample distance, lidar point spacing, radar beam spacing) is
``n = L / s`` samples across. One sample across (or fewer) tells nothing; the
certainty rises linearly to 1 at :data:`FULL_SAMPLES` samples across and a
hazard counts as **resolved** from :data:`RESOLVE_SAMPLES` samples across.

Hazard sizes (:func:`hazard_size_m`) come from the lander (:class:`LanderSpec`):

* ``rock``: the smallest hazardous rock, ``max_rock_height_m / ROCK_HEIGHT_RATIO``
  across (catalogue rocks stand at most half their diameter tall, DESIGN.md);
* ``crater``, ``slope``, ``roughness``: the footprint diameter (a plane fit or a
  relief needs points across one footprint; a crater smaller than a footprint
  that is deep enough is also rough).

Which sensors sense a cause at all (:data:`CAUSE_SENSORS`): the camera sees
rocks (shadows) and craters (shading), not slope or sub-pixel roughness; the
lidar measures all four; the radar measures slope only.

Ground truth uses this rule for the *assessable* masks (with the true spacing)
and the onboard engines for their certainty (with the spacing estimated from
the altimeter), so evaluation and engines agree on what a sensor can see.
"""

from __future__ import annotations

import math

import numpy as np

from landsafe.terrain.lander import LanderSpec
from landsafe.terrain.tables import CAUSES

__all__ = [
    "CAUSE_SENSORS",
    "FULL_SAMPLES",
    "RESOLVE_SAMPLES",
    "ROCK_HEIGHT_RATIO",
    "hazard_size_m",
    "resolution_certainty",
    "resolves",
    "sensor_spacing_m",
]

#: Samples across a hazard at which a sensor is fully certain of it.
FULL_SAMPLES = 4.0
#: Samples across a hazard from which it counts as resolved (certainty 1/3).
RESOLVE_SAMPLES = 2.0
#: Largest rock height / diameter in the catalogue (terrain/rocks.py draws 0.3-0.5).
ROCK_HEIGHT_RATIO = 0.5

#: The sensors that sense each cause at all.
CAUSE_SENSORS: dict[str, tuple[str, ...]] = {
    "slope": ("lidar", "radar"),
    "roughness": ("lidar",),
    "rock": ("camera", "lidar"),
    "crater": ("camera", "lidar"),
}
assert set(CAUSE_SENSORS) == set(CAUSES)


def hazard_size_m(cause: str, lander=None) -> float:
    """The size (m) a sensor must resolve to see ``cause`` for this lander."""
    lander = LanderSpec.coerce(lander)
    if cause == "rock":
        return lander.max_rock_height_m / ROCK_HEIGHT_RATIO
    if cause in CAUSE_SENSORS:
        return lander.footprint_diameter_m
    raise ValueError(f"cause = {cause!r}: expected one of {', '.join(CAUSES)}")


def resolution_certainty(sensor: str, cause: str, spacing_m, lander=None):
    """Certainty in [0, 1] that ``sensor`` at ground spacing ``spacing_m`` sees ``cause``.

    ``clip((n - 1) / (FULL_SAMPLES - 1), 0, 1)`` with ``n = size / spacing``
    samples across the hazard; 0 for a sensor that does not sense the cause, and
    for a non-finite or non-positive spacing (nothing seen). Arrays broadcast.
    """
    s = np.asarray(spacing_m, dtype=np.float64)
    if sensor not in CAUSE_SENSORS.get(cause, ()):
        if cause not in CAUSE_SENSORS:
            raise ValueError(f"cause = {cause!r}: expected one of {', '.join(CAUSES)}")
        return np.zeros_like(s) if s.ndim else 0.0
    size = hazard_size_m(cause, lander)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.where((s > 0) & np.isfinite(s), size / s, 0.0)
    c = np.clip((n - 1.0) / (FULL_SAMPLES - 1.0), 0.0, 1.0)
    return c if c.ndim else float(c)


def resolves(sensor: str, cause: str, spacing_m, lander=None):
    """Whether ``sensor`` at ``spacing_m`` resolves ``cause`` (>= RESOLVE_SAMPLES across)."""
    c = resolution_certainty(sensor, cause, spacing_m, lander)
    thr = (RESOLVE_SAMPLES - 1.0) / (FULL_SAMPLES - 1.0) - 1e-12
    return np.asarray(c) >= thr if np.ndim(c) else bool(c >= thr)


def sensor_spacing_m(sensor: str, altitude_m: float, sensor_meta: dict) -> float:
    """Nadir ground sample spacing (m) of a sensor from its meta (``fov_deg``, ``shape``).

    A scanning lidar's ``scan_fov_deg`` (when present) is the field its points
    span; otherwise ``fov_deg``. The spacing is the angular step times the
    altitude (small-angle, nadir), the same for camera pixels, lidar points and
    radar beams.
    """
    fov = float(sensor_meta.get("scan_fov_deg") or sensor_meta["fov_deg"])
    n = max(int(sensor_meta["shape"][-1]), 1)
    return 2.0 * float(altitude_m) * math.tan(math.radians(fov) / 2.0) / n
