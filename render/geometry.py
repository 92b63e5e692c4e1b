"""The sun and Mitsuba's camera frame: the renderer's side of the geometry.

The terrain and sensor frames and the pinhole model are on the ground floor,
in :mod:`landsafe.terrain.frames`, because the onboard code needs them too.
Mitsuba's camera looks along its local +z with local +x to the image *left*
and local +y *up*; :func:`mitsuba_to_world` converts a world-from-sensor pose
to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from landsafe.terrain.frames import sun_direction

__all__ = ["Sun", "mitsuba_to_world"]


@dataclass(frozen=True)
class Sun:
    """The sun as seen from the terrain.

    Parameters
    ----------
    elevation_deg : float
        Angle above the local horizon, degrees, in (0, 90].
    azimuth_deg : float
        Clockwise from terrain north (+y) toward east (+x), degrees.
    """

    elevation_deg: float
    azimuth_deg: float

    def __post_init__(self):
        if not (0.0 < self.elevation_deg <= 90.0):
            raise ValueError(
                f"sun elevation_deg = {self.elevation_deg!r}: expected a number in (0, 90]"
            )

    @property
    def direction(self) -> np.ndarray:
        """Unit vector from the ground toward the sun, terrain frame, shape (3,)."""
        return sun_direction(np.radians(self.elevation_deg), np.radians(self.azimuth_deg))

    @classmethod
    def from_direction(cls, d) -> Sun:
        d = np.asarray(d, dtype=float)
        d = d / np.linalg.norm(d)
        el = np.degrees(np.arcsin(np.clip(d[2], -1, 1)))
        az = np.degrees(np.arctan2(d[0], d[1])) % 360.0
        return cls(float(el), float(az))

    def to_dict(self) -> dict:
        return {
            "elevation_deg": self.elevation_deg,
            "azimuth_deg": self.azimuth_deg,
            "direction": self.direction.tolist(),
        }


#: Our sensor frame (x right, y down) expressed in Mitsuba's camera frame (x left, y up).
_TO_MITSUBA = np.diag([-1.0, -1.0, 1.0, 1.0])


def mitsuba_to_world(pose: np.ndarray) -> np.ndarray:
    """Mitsuba ``to_world`` matrix of a camera with world-from-sensor ``pose``."""
    return np.asarray(pose, dtype=float) @ _TO_MITSUBA
