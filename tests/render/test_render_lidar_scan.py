"""The lidar as a 7.2 deg scan inside the 66 deg field of regard (real Mitsuba renders)."""

import math

import numpy as np
import pytest
from _render_helpers import Plane, make_frame

from landsafe.fusion.registration import register_range, sensor_geometry
from landsafe.render import SensorRig, Sun, render_frame
from landsafe.terrain.config import ConfigError
from landsafe.terrain.frames import nadir_pose
from landsafe.terrain.resolvability import sensor_spacing_m

RIG = SensorRig.from_mapping({"camera": {"shape": [32, 32]}, "lidar": {"shape": [100, 100]}})
SUN = Sun(35.0, 120.0)


def _lidar_frame(terrain, pose, rig=RIG):
    frame = make_frame(pose, active=("lidar",))
    return render_frame(terrain, frame, rig, SUN, noise=False, truth=False,
                        vertex_budget=60_000)


def _corner_direction(r, c, n, fov_deg):
    """Sensor-frame unit ray through pixel centre (r, c) of an n x n pinhole of fov_deg."""
    half = math.tan(math.radians(fov_deg) / 2.0)
    u = (c + 0.5 - n / 2) / (n / 2) * half
    v = (r + 0.5 - n / 2) / (n / 2) * half
    d = np.array([u, v, 1.0])
    return d / np.linalg.norm(d)


def test_scan_corners_hit_a_tilted_plane_at_the_analytic_range():
    plane = Plane(0.12, -0.07, 4.0)  # ~8 deg tilt
    pose = nadir_pose([20.0, -15.0, 400.0], yaw=0.3, tilt=(0.02, -0.03))
    obs = _lidar_frame(plane, pose)
    n = RIG.lidar.shape[1]
    normal = np.array([-plane.a, -plane.b, 1.0])
    for r, c in [(0, 0), (0, n - 1), (n - 1, 0), (n - 1, n - 1), (50, 50)]:
        d = pose[:3, :3] @ _corner_direction(r, c, n, 7.2)
        t = (plane.c - normal @ pose[:3, 3]) / (normal @ d)
        assert obs.lidar_range[r, c] == pytest.approx(t, abs=2e-3)
    # not the 66 deg snapshot's corner (its ray is 45 deg off the boresight)
    d = pose[:3, :3] @ _corner_direction(0, 0, n, 66.0)
    t66 = (plane.c - normal @ pose[:3, 3]) / (normal @ d)
    assert abs(obs.lidar_range[0, 0] - t66) > 50.0


def test_point_spacing_is_altitude_times_scan_pitch_and_meta_describes_the_scan():
    h = 300.0
    obs = _lidar_frame(Plane(0.0, 0.0, 0.0), nadir_pose([0.0, 0.0, h]))
    li = obs.meta["sensors"]["lidar"]
    assert (li["fov_deg"], li["field_of_regard_deg"], li["scan_fov_deg"]) == (7.2, 66.0, 7.2)
    assert li["shape"] == [100, 100] and li["pointing"] == "boresight"
    assert "rotation" not in li
    # the onboard registration reads only the meta and reproduces the rendered points
    pts = register_range(obs.lidar_range, sensor_geometry(obs.meta, "lidar")).points
    assert np.max(np.abs(pts[..., 2])) < 1e-3
    spacing = np.diff(pts[50, :, 0])
    assert np.median(spacing) == pytest.approx(h * math.radians(7.2) / 100, rel=2e-3)
    assert np.ptp(pts[..., 0]) == pytest.approx(2 * h * math.tan(math.radians(3.6)) * 0.99,
                                                rel=1e-3)
    assert sensor_spacing_m("lidar", h, li) == pytest.approx(np.median(spacing), rel=2e-3)


def test_snapshot_reading_spans_the_field_of_regard():
    rig = RIG.replace(lidar={"scan_fov_deg": 0.0})
    h = 300.0
    obs = _lidar_frame(Plane(0.0, 0.0, 0.0), nadir_pose([0.0, 0.0, h]), rig)
    li = obs.meta["sensors"]["lidar"]
    assert (li["fov_deg"], li["field_of_regard_deg"], li["scan_fov_deg"]) == (66.0, 66.0, 0.0)
    pts = register_range(obs.lidar_range, sensor_geometry(obs.meta, "lidar")).points
    assert np.ptp(pts[50, :, 0]) == pytest.approx(2 * h * math.tan(math.radians(33.0)) * 0.99,
                                                  rel=1e-3)


def test_scan_wider_than_the_field_of_regard_is_refused():
    with pytest.raises(ConfigError, match="scan_fov_deg"):
        SensorRig.from_mapping({"lidar": {"scan_fov_deg": 70.0}})
    with pytest.raises(ConfigError, match="pointing"):
        SensorRig.from_mapping({"lidar": {"pointing": "sideways"}})
