"""The safety grid: terrain-fixed square cells on which safety is judged and scored.

:func:`frame_grid` lays a frame's grid out from the onboard-safe frame meta
alone (navigation pose, altimeter, sensor fields of view), so the renderer,
the onboard chain and the labels all use one rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from landsafe.terrain.config import ConfigError
from landsafe.terrain.frames import SLANT_MIN_DEG

__all__ = ["SLANT_MIN_DEG", "SafetyGrid", "footprint_side", "frame_grid", "off_nadir"]


@dataclass(frozen=True)
class SafetyGrid:
    """A terrain-fixed grid of square cells.

    Cell ``(j, i)`` spans ``x in [x0 + i cell, x0 + (i+1) cell)`` and
    ``y in [y0 + j cell, y0 + (j+1) cell)``; row 0 is the south edge.
    """

    x0: float
    y0: float
    cell: float
    nx: int
    ny: int

    def __post_init__(self):
        if not (isinstance(self.cell, (int, float)) and self.cell > 0 and math.isfinite(
                self.cell)):
            raise ConfigError(f"grid.cell = {self.cell!r}: expected a number > 0 (m)")
        for k in ("nx", "ny"):
            v = getattr(self, k)
            if isinstance(v, bool) or not float(v).is_integer() or v < 1:
                raise ConfigError(f"grid.{k} = {v!r}: expected an integer >= 1")
            object.__setattr__(self, k, int(v))
        object.__setattr__(self, "x0", float(self.x0))
        object.__setattr__(self, "y0", float(self.y0))
        object.__setattr__(self, "cell", float(self.cell))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` in metres."""
        return (self.x0, self.x0 + self.nx * self.cell, self.y0, self.y0 + self.ny * self.cell)

    def centers(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell centre coordinates ``(x, y)``, each (ny, nx), metres."""
        xc = self.x0 + (np.arange(self.nx) + 0.5) * self.cell
        yc = self.y0 + (np.arange(self.ny) + 0.5) * self.cell
        return np.broadcast_to(xc[None, :], self.shape).copy(), np.broadcast_to(
            yc[:, None], self.shape).copy()

    def cell_of(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Indices ``(j, i)`` of the cells holding points ``(x, y)`` (may be outside)."""
        i = np.floor((np.asarray(x) - self.x0) / self.cell).astype(np.int64)
        j = np.floor((np.asarray(y) - self.y0) / self.cell).astype(np.int64)
        return j, i

    def to_dict(self) -> dict:
        return {"x0": self.x0, "y0": self.y0, "cell": self.cell, "nx": self.nx, "ny": self.ny}

    @classmethod
    def from_dict(cls, d) -> SafetyGrid:
        extra = set(d) - {"x0", "y0", "cell", "nx", "ny"}
        if extra:
            raise ConfigError(f"unknown key {sorted(extra)[0]!r} in grid; allowed keys: "
                              "cell, nx, ny, x0, y0")
        return cls(d["x0"], d["y0"], d["cell"], d["nx"], d["ny"])


def off_nadir(meta: dict) -> float:
    """Off-nadir angle (rad) of the navigation boresight of ``meta`` (0 without a pose)."""
    pose = meta.get("nav_pose")
    if pose is None:
        return 0.0
    axis = np.asarray(pose, dtype=float)[:3, 2]
    return math.acos(max(-1.0, min(1.0, -float(axis[2]) / float(np.linalg.norm(axis)))))


def footprint_side(meta: dict, sensor: str | None = None) -> float:
    """Ground footprint width (m) of a sensor at the meta's nav altitude.

    Nadir (boresight within :data:`~landsafe.terrain.frames.SLANT_MIN_DEG` of
    nadir, 10 deg: the jitter of a nadir descent keeps today's grids): ``2 h tan(fov/2)``
    with ``h`` the nav altitude. Slanted (off-nadir angle ``theta`` of the nav
    boresight above it): the width across the line of sight at the boresight's
    ground point on level ground, ``2 (h / cos theta) tan(fov/2)`` (from the
    slant range); along the line of sight the footprint is longer, ``h
    (tan(theta + fov/2) - tan(theta - fov/2))``, so a square of this side lies
    within it. ``sensor`` defaults to the camera in tiers 2-3 and the radar in
    tier 1.
    """
    if sensor is None:
        sensor = "radar" if int(meta["tier"]) == 1 else "camera"
    fov = math.radians(float(meta["sensors"][sensor]["fov_deg"]))
    reach = float(meta["altitude"])
    theta = off_nadir(meta)
    if theta > math.radians(SLANT_MIN_DEG):
        reach /= math.cos(theta)
    return 2.0 * reach * math.tan(fov / 2.0)


def frame_grid(meta: dict, cells: int = 64):
    """Terrain-fixed safety grid of a frame, from onboard-safe ``meta`` only.

    Centred on the ground point of the navigation boresight (ground height
    estimated as ``nav z - altitude``); side = the camera footprint (tiers 2-3)
    or the radar footprint (tier 1), across the line of sight for a slanted
    boresight (:func:`footprint_side`); cell size snapped to the nearest power of
    two metres; ``x0``, ``y0`` multiples of the cell size (a global lattice).

    Returns
    -------
    SafetyGrid with ``nx = ny = cells``.
    """
    if int(cells) != cells or cells < 1:
        raise ConfigError(f"cells = {cells!r}: expected a positive integer")
    pose = np.asarray(meta["nav_pose"], dtype=float)
    origin, axis = pose[:3, 3], pose[:3, 2]
    ground = origin[2] - float(meta["altitude"])
    if axis[2] >= -1e-6:
        raise ConfigError("nav_pose: boresight does not point below the horizon")
    t = (ground - origin[2]) / axis[2]
    cx, cy = origin[0] + t * axis[0], origin[1] + t * axis[1]
    side = footprint_side(meta)
    cell = 2.0 ** round(math.log2(max(side / cells, 1e-6)))
    x0 = math.floor((cx - 0.5 * cells * cell) / cell + 0.5) * cell
    y0 = math.floor((cy - 0.5 * cells * cell) / cell + 0.5) * cell
    return SafetyGrid(x0=x0, y0=y0, cell=cell, nx=int(cells), ny=int(cells))
