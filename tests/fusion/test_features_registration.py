"""Registration and binning on analytic planes (ideal sensors, no rendering)."""

import numpy as np
import pytest
from _features_helpers import SENSORS_META, analytic_frame

from landsafe.fusion.registration import (
    bin_points,
    interp_image,
    register_camera,
    register_range,
    sample_at_cells,
    sensor_geometry,
)
from landsafe.terrain import SafetyGrid
from landsafe.terrain.frames import nadir_pose

PLANE = (np.tan(np.radians(7.0)) * 0.6, np.tan(np.radians(7.0)) * 0.8, 2.0)
POSE = nadir_pose([5.0, -3.0, 302.0], yaw=0.4, tilt=(0.03, -0.02))


# a 66 deg snapshot lidar: wider than the camera, so every camera ray meets it
WIDE_LIDAR = {**SENSORS_META, "lidar": {"fov_deg": 66.0, "shape": [100, 100]}}


@pytest.fixture(scope="module")
def frame():
    return analytic_frame(POSE, PLANE, sensors=WIDE_LIDAR)


def test_narrow_scan_registers_the_centre_and_the_radar_the_rest():
    """The 7.2 deg scan inside the 10 deg camera: lidar ranges inside it, radar outside."""
    obs, meta, truth_points = analytic_frame(POSE, PLANE)
    lidar, radar = _ranges(obs, meta)
    pts, _, src = register_camera(meta, lidar, radar)
    centre = src[96:160, 96:160]
    assert np.all(centre == 2) and np.all(src[:8] == 1) and np.all(src[:, -8:] == 1)
    err = np.linalg.norm(pts - truth_points, axis=-1)
    assert np.max(err[src == 2]) < 0.03 and np.max(err) < 0.5


def _ranges(obs, meta):
    lidar = register_range(obs["lidar_range"], sensor_geometry(meta, "lidar"))
    radar = register_range(obs["radar_range"], sensor_geometry(meta, "radar"))
    return lidar, radar


def test_range_points_lie_on_the_plane(frame):
    obs, meta, _ = frame
    lidar, radar = _ranges(obs, meta)
    for rp in (lidar, radar):
        p = rp.points
        z_plane = PLANE[0] * p[..., 0] + PLANE[1] * p[..., 1] + PLANE[2]
        assert np.nanmax(np.abs(p[..., 2] - z_plane)) < 1e-3  # float32 ranges


def test_camera_rays_meet_the_lidar_surface(frame):
    obs, meta, truth_points = frame
    lidar, radar = _ranges(obs, meta)
    pts, rng, src = register_camera(meta, lidar, radar)
    assert np.all(src == 2)  # the lidar covers the camera's field of view
    err = np.linalg.norm(pts - truth_points, axis=-1)
    assert np.max(err) < 0.02  # interpolating ranges of a plane between 11 mrad rays
    # fallbacks: without lidar the radar surface, without both the ground plane
    pts_r, _, src_r = register_camera(meta, None, radar)
    assert np.all(src_r == 1) and np.max(np.linalg.norm(pts_r - truth_points, axis=-1)) < 0.5
    pts_p, _, src_p = register_camera(meta, None, None)
    assert np.all(src_p == 0)
    z_nav = POSE[2, 3] - meta["altitude"]
    assert np.allclose(pts_p[..., 2], z_nav)


def test_camera_blocks_register_their_centre_ray(frame):
    obs, meta, truth_points = frame
    lidar, radar = _ranges(obs, meta)
    pts4, _, _ = register_camera(meta, lidar, radar, stride=4)
    assert pts4.shape == (64, 64, 3)
    # block centre ray = mean of the 4 central pixel rays, on a plane: mean of their points
    centre = truth_points.reshape(64, 4, 64, 4, 3)[:, 1:3, :, 1:3].mean(axis=(1, 3))
    assert np.max(np.linalg.norm(pts4 - centre, axis=-1)) < 0.03


def test_bin_points_against_brute_force(rng):
    grid = SafetyGrid(x0=-4.0, y0=2.0, cell=0.5, nx=8, ny=6)
    pts = np.c_[rng.uniform(-5, 1, 500), rng.uniform(1, 6, 500), np.zeros(500)]
    vals = rng.normal(size=500)
    vals[::17] = np.nan
    mean = bin_points(grid, pts, vals, "mean")
    mx = bin_points(grid, pts, vals, "max")
    cnt = bin_points(grid, pts, how="count")
    for j in range(grid.ny):
        for i in range(grid.nx):
            x0, y0 = grid.x0 + i * grid.cell, grid.y0 + j * grid.cell
            sel = (pts[:, 0] >= x0) & (pts[:, 0] < x0 + 0.5) & (pts[:, 1] >= y0) & (
                pts[:, 1] < y0 + 0.5)
            assert cnt[j, i] == sel.sum()
            v = vals[sel & np.isfinite(vals)]
            if len(v):
                assert mean[j, i] == pytest.approx(v.mean())
                assert mx[j, i] == pytest.approx(v.max())
            else:
                assert np.isnan(mean[j, i]) and np.isnan(mx[j, i])


def test_interp_image_is_bilinear_and_nan_aware():
    img = np.arange(12.0).reshape(3, 4)  # value = 4 r + c at pixel centre (r+.5, c+.5)
    r = np.array([0.5, 1.0, 2.25, 3.0, 3.5, -0.1])
    c = np.array([0.5, 1.5, 3.0, 4.0, 1.0, 1.0])
    out = interp_image(img, r, c)
    assert out[0] == pytest.approx(0.0)
    assert out[1] == pytest.approx(4 * 0.5 + 1.0)
    assert out[2] == pytest.approx(4 * 1.75 + 2.5)
    assert out[3] == pytest.approx(11.0)  # the far corner: edge value
    assert np.isnan(out[4]) and np.isnan(out[5])  # outside
    img[1, 1] = np.nan
    v = interp_image(img, np.array([1.5]), np.array([1.5]))  # exactly on the NaN pixel
    assert np.isnan(v[0])
    v = interp_image(img, np.array([1.5]), np.array([1.75]))  # neighbours carry it
    assert v[0] == pytest.approx(6.0)


def test_sample_at_cells_inverse_maps_the_sensor(frame):
    obs, meta, _ = frame
    geo = sensor_geometry(meta, "radar")
    rows, cols = np.mgrid[0:10, 0:10]
    beam_id = (rows * 10 + cols).astype(float)
    _, radar = _ranges(obs, meta)
    # a cell centre placed on a beam's ground point reads that beam
    centres = radar.points[2:5, 3:7]
    got = sample_at_cells(beam_id, geo, centres, mode="nearest")
    assert np.array_equal(got, beam_id[2:5, 3:7])
    got = sample_at_cells(beam_id, geo, centres, mode="linear")
    assert np.allclose(got, beam_id[2:5, 3:7], atol=1e-6)
