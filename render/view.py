"""``render_view``: render the sensors at one pose, with no descent to build.

>>> from landsafe.render import Sun, render_view
>>> from landsafe.terrain import tilted
>>> obs = render_view(tilted(5.0), ((0.0, -300.0, 600.0), (0.0, 0.0, 0.0)), Sun(30, 135))
>>> obs.meta["tier"], obs.meta["active"], obs.lidar_range

The pose's frame comes from :meth:`~landsafe.render.descent.Frame.from_pose`:
altitude above the ground straight below the sensor, tier and active sensors
from the rig's Table 2 floors, navigation pose = true pose unless given. The
render is :func:`~landsafe.render.render.render_frame` of that frame, so a
hand-filled :class:`~landsafe.render.descent.Frame` with the same values renders
the same observation bit for bit.
"""

from __future__ import annotations

from landsafe.render.descent import Frame
from landsafe.render.footprint import DEFAULT_VERTEX_BUDGET
from landsafe.render.observation import Observation
from landsafe.render.render import render_frame
from landsafe.render.sensors import SensorRig

__all__ = ["render_view"]


def render_view(terrain, pose, sun, *, rig: SensorRig | None = None, seed=0,
                noise: bool = True, nav_pose=None, velocity=(0.0, 0.0, 0.0),
                angular_rate=(0.0, 0.0, 0.0), time: float = 0.0, body=None,
                truth: bool = True, vertex_budget: int = DEFAULT_VERTEX_BUDGET,
                gsd_factor: float = 1.0) -> Observation:
    """Render the sensors active at ``pose`` over ``terrain``.

    Parameters
    ----------
    terrain : object with ``height(x, y)`` (optionally ``albedo``, ``catalogue``)
    pose : ndarray (4, 4), ``(position, look_at_point)`` or position (3,)
        World-from-sensor pose, terrain frame, m (:func:`~landsafe.render.descent.as_pose`).
    sun : Sun
    rig : SensorRig, default ``SensorRig()`` (Table 1)
    seed : int or SeedSequence
        Root of the per-sensor noise streams.
    noise : bool
        False = noise-free sensors.
    nav_pose : pose, optional
        Navigation estimate onboard code sees; default the true pose.
    velocity : (3,) m/s, terrain frame
    angular_rate : (3,) rad/s, body frame (motion blur)
    time : float
        Seconds; recorded in the meta.
    body : str or Body, optional
        A planetary body preset (:mod:`landsafe.terrain.bodies`) whose photometry
        replaces the rig camera's (BSDF, limb darkening, sun irradiance).
    truth, vertex_budget, gsd_factor :
        As :func:`~landsafe.render.render.render_frame`.

    Returns
    -------
    Observation
    """
    rig = rig if rig is not None else SensorRig()
    if body is not None:
        rig = rig.for_body(body)
    frame = Frame.from_pose(pose, terrain=terrain, rig=rig, nav_pose=nav_pose,
                            velocity=velocity, angular_rate=angular_rate, time=time)
    return render_frame(terrain, frame, rig, sun, seed=seed, noise=noise, truth=truth,
                        vertex_budget=vertex_budget, gsd_factor=gsd_factor)
