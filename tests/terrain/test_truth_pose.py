"""Pose-consistent labels (observed ground points) and assessable masks on hand-built views."""

import math

import numpy as np
import pytest

from landsafe.terrain import AnalyticTerrain, Crater, LanderSpec, Rock, SafetyGrid
from landsafe.terrain.frames import nadir_pose, observed_ground_points
from landsafe.terrain.truth import SensorView, ground_truth, pose_mapping, sensor_views

LANDER = LanderSpec()
H = 200.0


def test_a_shifted_nav_pose_shifts_the_observed_points_by_minus_the_shift():
    true = nadir_pose([10.0, -5.0, H])
    nav = nadir_pose([11.5, -5.75, H])  # nav position error (+1.5, -0.75) m
    x, y = np.meshgrid(np.linspace(-5, 25, 7), np.linspace(-20, 10, 5))
    ox, oy = observed_ground_points(nav, true, x, y, 0.0, lambda a, b: 0 * a)
    np.testing.assert_allclose(ox, x - 1.5, atol=1e-9)
    np.testing.assert_allclose(oy, y + 0.75, atol=1e-9)


def test_an_attitude_error_displaces_by_altitude_times_its_tangent():
    true = nadir_pose([0.0, 0.0, H])
    nav = nadir_pose([0.0, 0.0, H], tilt=(0.0, 0.01))  # nav thinks it looks 10 mrad off
    ox, oy = observed_ground_points(nav, true, np.array([0.0]), np.array([0.0]), 0.0,
                                    lambda a, b: 0 * a)
    # the nav ray to (0, 0) is 10 mrad off its boresight; cast from the true nadir pose
    assert abs(ox[0]) == pytest.approx(H * math.tan(0.01), rel=1e-9)
    assert oy[0] == pytest.approx(0.0, abs=1e-9)


def test_observed_points_lie_on_the_true_ray_and_the_surface():
    terrain = AnalyticTerrain(z0=3.0, slope_deg=8.0, azimuth_deg=40.0)
    true = nadir_pose([0.0, 0.0, H + 3.0], tilt=(0.02, -0.01))
    nav = nadir_pose([0.8, 0.4, H + 3.5], tilt=(0.021, -0.012))
    x, y = np.meshgrid(np.linspace(-10, 10, 5), np.linspace(-10, 10, 5))
    ox, oy = observed_ground_points(nav, true, x, y, 3.5, terrain.height)
    oz = terrain.height(ox, oy)
    p = np.stack([ox, oy, oz], axis=-1) - true[:3, 3]
    d = (np.stack([x, y, np.full(x.shape, 3.5)], axis=-1) - nav[:3, 3]) @ nav[:3, :3]
    d = d @ true[:3, :3].T
    cross = np.cross(p, d)
    assert np.abs(cross).max() / np.linalg.norm(d, axis=-1).max() < 1e-6 * H


def test_pose_consistent_labels_equal_the_terrain_labels_of_the_shifted_grid():
    # flat ground (rocks stand on it): the observed points are the grid shifted by -shift
    rocks = [Rock(x=1.3, y=-2.2, diameter=1.4, height=0.8),
             Rock(x=-6.0, y=5.0, diameter=2.0, height=0.7),
             Rock(x=7.7, y=9.1, diameter=0.8, height=0.6)]
    terrain = AnalyticTerrain(z0=-2.0, rocks=rocks)
    shift = np.array([1.25, -0.5])
    true = nadir_pose([0.0, 0.0, H - 2.0])
    nav = nadir_pose([shift[0], shift[1], H - 2.0])
    for cell, n in ((1.0, 32), (4.0, 8), (8.0, 4)):  # per position; per cell (m = 4)
        grid = SafetyGrid(-16.0, -16.0, cell, n, n)
        observe = pose_mapping(nav, true, H, terrain.ground_height)  # nav ground z = -2
        pose = ground_truth(terrain, grid, LANDER, observe=observe)
        moved = SafetyGrid(-16.0 - shift[0], -16.0 - shift[1], cell, n, n)
        fixed = ground_truth(terrain, moved, LANDER)
        unmoved = ground_truth(terrain, grid, LANDER)
        for k in ("safe", "rock", "rock_fraction", "unsafe_fraction", "rock_height_m"):
            np.testing.assert_allclose(getattr(pose, k), getattr(fixed, k), atol=1e-6,
                                       err_msg=k)
        assert (pose.unsafe_fraction != unmoved.unsafe_fraction).sum() >= 4  # it matters
        assert pose.params["pose_consistent"] and not unmoved.params["pose_consistent"]


def test_pose_consistent_labels_see_the_parallax_of_relief():
    # a deep crater: rays off nadir hit its floor further out than the flat-ground shift
    crater = Crater(x=8.0, y=8.0, diameter=8.0, depth=2.0, rim_height=0.3)
    terrain = AnalyticTerrain(craters=[crater])
    true = nadir_pose([0.0, 0.0, H])
    nav = nadir_pose([1.0, 0.0, H])
    x = np.array([8.0, -8.0])
    y = np.array([8.0, -8.0])
    ox, oy = pose_mapping(nav, true, H, terrain.ground_height)(x, y)
    assert ox[1] == pytest.approx(-9.0, abs=1e-9)  # flat ground there: the plain shift
    z = terrain.ground_height(ox[:1], oy[:1])[0]
    assert z < -1.0  # on the crater floor, the ray runs on by (x / H) |z|
    assert ox[0] == pytest.approx(7.0 * (H - z) / H, rel=1e-6)


def _camera(pose, shape=(512, 512), fov=10.0):
    spacing = 2 * H * math.tan(math.radians(fov) / 2) / shape[1]
    return SensorView("camera", pose, shape, fov, spacing)


def test_assessable_where_the_camera_saw_the_whole_reach():
    terrain = AnalyticTerrain(rocks=[Rock(x=30.0, y=30.0, diameter=3.0, height=0.7)])
    pose = nadir_pose([0.0, 0.0, H])
    cam = _camera(pose)
    half = H * math.tan(math.radians(5.0))  # 17.5 m: half the camera footprint
    grid = SafetyGrid(-24.0, -24.0, 2.0, 24, 24)
    gt = ground_truth(terrain, grid, LANDER, views=[cam])
    xc, yc = grid.centers()
    base = math.sqrt(2) + 2.0  # half diagonal of a 2 m cell + R_f
    rock_reach = base + 1.5  # + the largest catalogue rock radius
    inside = lambda r: (np.abs(xc) + r <= half + 1e-6) & (np.abs(yc) + r <= half + 1e-6)  # noqa: E731
    np.testing.assert_array_equal(gt.assessable_crater, inside(base))
    np.testing.assert_array_equal(gt.assessable_rock, inside(rock_reach))
    assert inside(base).sum() > inside(rock_reach).sum() > 0
    # the camera senses neither slope nor roughness, so no cell is assessable overall
    # (its slope is judged by nothing): the tier-2 situation
    assert not gt.assessable_slope.any() and not gt.assessable_roughness.any()
    assert not gt.assessable.any()
    # a coarse camera (spacing > hazard size / 2) resolves no rock, craters still
    coarse = _camera(pose, shape=(64, 64))
    gc = ground_truth(terrain, grid, LANDER, views=[coarse])
    assert coarse.spacing_m > 0.5 and not gc.assessable_rock.any()
    assert gc.assessable_crater.any() and not gc.assessable.any()
    # with the lidar scan as well, overall = where both saw every cause's reach
    meta = {"lidar": {"fov_deg": 66.0, "scan_fov_deg": 7.2, "shape": [100, 100]}}
    both = ground_truth(terrain, grid, LANDER, views=[cam, *sensor_views(pose, H, ["lidar"],
                                                                         meta)])
    assert both.assessable.any()
    np.testing.assert_array_equal(both.assessable, both.assessable_slope
                                  & both.assessable_roughness & both.assessable_rock
                                  & both.assessable_crater)


def test_lidar_view_and_tier1_radar():
    pose = nadir_pose([0.0, 0.0, H])
    meta = {"lidar": {"fov_deg": 66.0, "scan_fov_deg": 7.2, "shape": [100, 100]},
            "radar": {"fov_deg": 24.0, "shape": [10, 10]}}
    (lidar,) = sensor_views(pose, H, ["lidar"], meta)
    assert lidar.fov_deg == 7.2 and lidar.spacing_m == pytest.approx(
        2 * H * math.tan(math.radians(3.6)) / 100)
    grid = SafetyGrid(-16.0, -16.0, 1.0, 32, 32)
    gt = ground_truth(AnalyticTerrain(), grid, LANDER, views=[lidar])
    half = H * math.tan(math.radians(3.6))
    xc, yc = grid.centers()
    r = math.sqrt(0.5) + 2.0
    inside = (np.abs(xc) + r <= half) & (np.abs(yc) + r <= half)
    for c in ("slope", "roughness", "crater", "rock"):  # no rocks: rock reach = base
        np.testing.assert_array_equal(getattr(gt, f"assessable_{c}"), inside, err_msg=c)
    np.testing.assert_array_equal(gt.assessable, inside)
    # tier 1: the radar at 8 km resolves no footprint-scale cause -> nothing assessable
    radar = sensor_views(nadir_pose([0.0, 0.0, 8000.0]), 8000.0, ["radar"], meta)
    g1 = ground_truth(AnalyticTerrain(), SafetyGrid(-256.0, -256.0, 64.0, 8, 8), LANDER,
                      views=radar)
    assert not g1.assessable.any() and not g1.assessable_slope.any()
