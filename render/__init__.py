"""landsafe.render: physically based descent sensors rendered with Mitsuba 3.

>>> from landsafe.render import Descent, SensorRig, Sun, render_frame, frame_grid
>>> rig = SensorRig()                       # paper Table 1
>>> descent = Descent(seed=1)               # 10 km -> touchdown
>>> obs = render_frame(terrain, descent.frames[-5], rig, Sun(30, 135), seed=7)
>>> obs.camera, obs.lidar_range, obs.radar_range, obs.meta, obs.truth
>>> obs = render_view(terrain, ((0, -300, 600), (0, 0, 0)), Sun(30, 135))  # one pose

Mitsuba is imported only when something is rendered.
"""

from landsafe.render.descent import (
    Descent,
    DescentSpec,
    Frame,
    frame_meta,
    random_sun,
)
from landsafe.render.geometry import Sun
from landsafe.render.observation import Observation
from landsafe.render.sensors import CameraSpec, LidarSpec, RadarSpec, SensorRig, TierSpec
from landsafe.terrain.grid import frame_grid

__all__ = [
    "CameraSpec",
    "Descent",
    "DescentSpec",
    "Frame",
    "LidarSpec",
    "Observation",
    "RadarSpec",
    "SensorRig",
    "Sun",
    "TierSpec",
    "frame_grid",
    "frame_meta",
    "random_sun",
    "render_frame",
    "render_view",
]


def __getattr__(name):
    if name == "render_frame":
        from landsafe.render.render import render_frame

        return render_frame
    if name == "render_view":
        from landsafe.render.view import render_view

        return render_view
    raise AttributeError(f"module 'landsafe.render' has no attribute {name!r}")
