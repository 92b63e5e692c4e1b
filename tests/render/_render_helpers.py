"""Tiny duck-typed analytic terrains and frames for the render tests."""

from __future__ import annotations

import numpy as np

from landsafe.render.descent import Frame
from landsafe.terrain.frames import nadir_pose
from landsafe.terrain.tables import tier_of_altitude


class Plane:
    """``z = a x + b y + c``; optional constant ``albedo_value``."""

    def __init__(self, a=0.0, b=0.0, c=0.0, albedo_value=None):
        self.a, self.b, self.c = float(a), float(b), float(c)
        if albedo_value is not None:
            self.albedo = lambda x, y: np.full(np.broadcast(x, y).shape, float(albedo_value))

    def height(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return self.a * x + self.b * y + self.c

    @property
    def normal(self) -> np.ndarray:
        n = np.array([-self.a, -self.b, 1.0])
        return n / np.linalg.norm(n)

    def ray_distance(self, origin, dirs) -> np.ndarray:
        """Analytic distance along unit rays ``dirs`` (..., 3) from ``origin`` to the plane."""
        n = np.array([-self.a, -self.b, 1.0])
        return (self.c - n @ np.asarray(origin, float)) / (np.asarray(dirs) @ n)


class _Item:
    def __init__(self, **kw):
        self.__dict__.update(kw)


class _Catalogue:
    def __init__(self, rocks=(), craters=()):
        self.rocks, self.craters = tuple(rocks), tuple(craters)


class PlaneWithBlock(Plane):
    """Flat ground ``z = c`` with one square block rock (vertical sides, flat top).

    The block is centred at ``(x0, y0)``, ``side`` metres wide (axis-aligned) and
    ``h`` metres tall. ``catalogue.rocks`` lists it with ``diameter = side``.
    """

    def __init__(self, *, x0=0.0, y0=0.0, side=2.0, h=1.0, c=0.0):
        super().__init__(0.0, 0.0, c)
        self.x0, self.y0, self.side, self.h = x0, y0, side, h
        self.catalogue = _Catalogue(rocks=[_Item(x=x0, y=y0, diameter=side, height=h)])

    def height(self, x, y):
        z = super().height(x, y)
        inside = (np.abs(np.asarray(x) - self.x0) <= self.side / 2) & (
            np.abs(np.asarray(y) - self.y0) <= self.side / 2)
        return z + self.h * inside


class QuadrantAlbedo(Plane):
    """Flat ground whose north-east quadrant (x > 0, y > 0) is bright."""

    def albedo(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return np.where((x > 0) & (y > 0), 0.5, 0.1)


def make_frame(pose, *, active=("radar", "camera", "lidar"), nav_pose=None, altitude=None,
               angular_rate=(0.0, 0.0, 0.0), index=0, ground_z=0.0) -> Frame:
    """A Frame with a given true pose (nav pose defaults to the true pose)."""
    pose = np.asarray(pose, float)
    alt = float(pose[2, 3] - ground_z) if altitude is None else float(altitude)
    tier = tier_of_altitude(alt)
    return Frame(index=index, time=0.0, altitude=alt, tier=tier, pose=pose,
                 nav_pose=pose.copy() if nav_pose is None else np.asarray(nav_pose, float),
                 active=tuple(active), angular_rate=np.asarray(angular_rate, float),
                 nav_angular_rate=np.asarray(angular_rate, float), nav_altitude=alt,
                 velocity=np.zeros(3), ground_z=ground_z)


def tilted_pose(position, yaw=0.0, tilt=(0.0, 0.0)):
    return nadir_pose(position, yaw=yaw, tilt=tilt)
