"""The sensor-frame and image-orientation conventions of render/geometry.py."""

import numpy as np
import pytest

from landsafe.fusion.camera_features import sun_azimuth_in_image
from landsafe.render.geometry import Sun
from landsafe.terrain.frames import nadir_pose, pixel_directions, project_points, rays_world


def test_nadir_image_is_a_map_north_up_east_right():
    pose = nadir_pose([0.0, 0.0, 100.0])
    _, d = rays_world(pose, pixel_directions((5, 5), 20.0))
    top_left, bottom_right = d[0, 0], d[-1, -1]
    assert top_left[0] < 0 and top_left[1] > 0  # north-west
    assert bottom_right[0] > 0 and bottom_right[1] < 0  # south-east
    assert np.allclose(d[2, 2], [0, 0, -1])


def test_field_of_view_spans_the_columns():
    d = pixel_directions((1, 1000), 60.0)
    # edge pixel centres sit half a pixel inside the 30 degree half-angle
    half = np.degrees(np.arctan2(d[0, -1, 0], d[0, -1, 2]))
    assert half == pytest.approx(30.0, abs=0.05)


def test_projection_inverts_the_ray_model():
    pose = nadir_pose([10.0, -5.0, 300.0], yaw=0.3, tilt=(0.05, -0.02))
    shape = (8, 12)
    o, d = rays_world(pose, pixel_directions(shape, 30.0))
    pts = o + 250.0 * d
    r, c, depth = project_points(pose, pts, shape, 30.0)
    rr, cc = np.mgrid[0 : shape[0], 0 : shape[1]] + 0.5
    assert np.allclose(r, rr) and np.allclose(c, cc)
    assert np.all(depth > 0)


@pytest.mark.parametrize(
    ("azimuth_deg", "expected"), [(90.0, 0.0), (0.0, 90.0), (270.0, 180.0), (180.0, 270.0)]
)
def test_sun_azimuth_in_a_nadir_image(azimuth_deg, expected):
    pose = nadir_pose([0.0, 0.0, 1000.0])
    got = np.degrees(sun_azimuth_in_image(Sun(40.0, azimuth_deg).direction, pose))
    assert (got - expected + 180) % 360 - 180 == pytest.approx(0.0, abs=1e-9)


def test_sun_direction_round_trip():
    s = Sun(25.0, 300.0)
    assert np.isclose(np.linalg.norm(s.direction), 1.0)
    back = Sun.from_direction(s.direction)
    assert back.elevation_deg == pytest.approx(25.0)
    assert back.azimuth_deg == pytest.approx(300.0)


def test_sun_below_horizon_is_rejected():
    with pytest.raises(ValueError, match="elevation_deg"):
        Sun(0.0, 10.0)
