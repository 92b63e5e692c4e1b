"""Hand-built terrains with known geometry, for tests and controlled experiments.

:class:`AnalyticTerrain` is a plane plus explicit lists of craters, rocks and
hills, evaluated by exactly the same landform code as the procedural
:class:`~landsafe.terrain.Terrain` (so what a test checks here holds there)::

    AnalyticTerrain()                                   # flat, z = 0
    AnalyticTerrain(slope_deg=20, azimuth_deg=90)       # rises toward the east
    AnalyticTerrain(rocks=[Rock(x=3, y=4, diameter=1.2, height=0.6)],
                    craters=[Crater(x=0, y=0, diameter=20, depth=4, rim_height=0.8)])

Plane: ``z = z0 + tan(slope) * (x sin(azimuth) + y cos(azimuth))``, i.e. the
surface rises toward ``azimuth_deg`` (clockwise from north). Rocks' ``ground_z``
is recomputed from the rock-free surface. Shorthands: :func:`flat`, :func:`tilted`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from landsafe.terrain.catalogue import Catalogue, Crater, Hill, Rock
from landsafe.terrain.surface import SurfaceBase
from landsafe.terrain.terrain import hills_height

__all__ = ["AnalyticTerrain", "flat", "tilted"]


class AnalyticTerrain(SurfaceBase):
    """Plane + explicit craters, rocks and hills.

    Parameters
    ----------
    z0 : float
        Plane height at the origin (m).
    slope_deg : float
        Plane inclination (degrees, 0 <= slope < 90).
    azimuth_deg : float
        Direction of steepest ascent, clockwise from north (+y) (degrees).
    craters, rocks, hills : sequences of Crater, Rock, Hill
        Landforms (see :mod:`landsafe.terrain.catalogue`).
    albedo_value : float
        Constant albedo returned by :meth:`albedo`.
    """

    def __init__(self, *, z0: float = 0.0, slope_deg: float = 0.0, azimuth_deg: float = 0.0,
                 craters: Sequence[Crater] = (), rocks: Sequence[Rock] = (),
                 hills: Sequence[Hill] = (), albedo_value: float = 0.2):
        if not 0.0 <= slope_deg < 90.0:
            from landsafe.terrain.config import ConfigError

            raise ConfigError(f"slope_deg = {slope_deg!r}: expected a number in [0, 90)")
        self.z0 = float(z0)
        self.slope_deg = float(slope_deg)
        self.azimuth_deg = float(azimuth_deg)
        self.albedo_value = float(albedo_value)
        t = np.tan(np.radians(slope_deg))
        az = np.radians(azimuth_deg)
        self._gx, self._gy = t * np.sin(az), t * np.cos(az)
        self.catalogue = Catalogue(craters=tuple(craters), hills=tuple(hills))
        self._build_tables()
        if rocks:
            rocks = list(rocks)
            g0 = self.ground_height(np.array([r.x for r in rocks]), np.array([r.y for r in rocks]))
            rocks = [dataclasses.replace(r, ground_z=float(g)) for r, g in zip(rocks, g0,
                                                                               strict=True)]
            self.catalogue = Catalogue(craters=tuple(craters), rocks=tuple(rocks),
                                       hills=tuple(hills))
            self._build_tables()

    def __repr__(self) -> str:
        c = self.catalogue
        return (f"AnalyticTerrain(z0={self.z0}, slope_deg={self.slope_deg}, "
                f"azimuth_deg={self.azimuth_deg}, craters={len(c.craters)}, "
                f"rocks={len(c.rocks)}, hills={len(c.hills)})")

    def _background(self, x, y):
        z = self.z0 + self._gx * x + self._gy * y
        if self.catalogue.hills:
            z = z + hills_height(x, y, self.catalogue.hills)
        return np.broadcast_to(z, np.broadcast_shapes(np.shape(x), np.shape(y))).astype(
            np.float64)

    def albedo(self, x, y) -> np.ndarray:
        """Constant albedo ``albedo_value`` with the broadcast shape of ``x`` and ``y``."""
        return np.full(np.broadcast_shapes(np.shape(x), np.shape(y)), self.albedo_value)


def flat(z0: float = 0.0, **kw) -> AnalyticTerrain:
    """A horizontal plane at height ``z0`` (m)."""
    return AnalyticTerrain(z0=z0, **kw)


def tilted(slope_deg: float, azimuth_deg: float = 0.0, **kw) -> AnalyticTerrain:
    """A plane inclined by ``slope_deg``, rising toward ``azimuth_deg``."""
    return AnalyticTerrain(slope_deg=slope_deg, azimuth_deg=azimuth_deg, **kw)
