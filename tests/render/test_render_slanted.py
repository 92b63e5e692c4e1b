"""Slanted frames (45 deg off nadir) rendered with Mitsuba for real: ranges, coverage, grids."""

import math

import numpy as np
import pytest
from _render_helpers import Plane

from landsafe.render import Descent, SensorRig, Sun, frame_grid, frame_meta, render_frame
from landsafe.render.lidar import render_lidar
from landsafe.render.radar import render_radar
from landsafe.render.scene import build_scene
from landsafe.terrain.frames import pixel_directions, rays_world
from landsafe.terrain.grid import SLANT_MIN_DEG, footprint_side

SMALL = SensorRig.from_mapping({"camera": {"shape": [64, 64], "spp": 2},
                                "lidar": {"shape": [40, 40]}})
BUDGET = 150_000
PLANE = Plane(0.12, -0.06, 5.0)  # ~7.7 deg tilt


def _slanted_frame(altitude=600.0, **kw):
    d = Descent(approach_deg=45.0, heading_deg=30.0, ground_z=5.0, rig=SMALL, seed=2,
                drift_speed=0.0, divert_m=0.0, frame_altitudes=[altitude], **kw)
    return d.frames[0]


@pytest.fixture(scope="module")
def slanted_scene():
    f = _slanted_frame()
    fs = build_scene(PLANE, f.pose, SMALL, f.active, vertex_budget=BUDGET)
    return f, fs


def test_slanted_lidar_and_radar_ranges_match_the_plane(slanted_scene):
    f, fs = slanted_scene
    los = np.array([0.0, 0.0, 5.0]) - f.pose[:3, 3]
    assert math.degrees(math.acos(-los[2] / np.linalg.norm(los))) == pytest.approx(45.0)
    for spec, render in ((SMALL.lidar, render_lidar), (SMALL.radar, render_radar)):
        out = render(fs, f.pose, spec, rng=None)
        o, d = rays_world(f.pose, pixel_directions(spec.shape, spec.ray_fov_deg))
        truth = PLANE.ray_distance(o, d)
        assert np.isfinite(out["range"]).all()
        # lidar: the ray's range; radar: its beam's (the footprint mean, 4.4 mrad wide,
        # a few mm longer than the axis on a slope seen at 45 deg)
        tol = 2e-3 if spec is SMALL.lidar else 1e-5 * truth.max()
        assert np.max(np.abs(out["range"] - truth)) < tol
        # slant: the boresight range is the altitude / cos(45 deg) on level ground, within
        # the plane's tilt of it
        mid = truth[spec.shape[0] // 2, spec.shape[1] // 2]
        assert 0.85 * 600.0 * math.sqrt(2) < mid < 1.15 * 600.0 * math.sqrt(2)


def test_slanted_frame_has_no_holes_in_any_sensor():
    f = _slanted_frame(altitude=600.0)
    obs = render_frame(PLANE, f, SMALL, Sun(40.0, 100.0), seed=1, noise=False, truth=False,
                       vertex_budget=BUDGET)
    for name in ("camera", "lidar_range", "radar_range"):
        assert np.isfinite(getattr(obs, name)).all(), name
    for name in ("camera_points", "lidar_points", "radar_points"):
        assert np.isfinite(obs.truth[name]).all(), name
    # the camera's true ranges follow the plane along every pixel ray
    o, d = rays_world(f.pose, pixel_directions(SMALL.camera.shape, SMALL.camera.fov_deg))
    assert np.allclose(obs.truth["camera_true_range"], PLANE.ray_distance(o, d), rtol=1e-5)


def test_grid_side_follows_the_slant_range_and_nadir_keeps_its_formula():
    rig = SensorRig()
    sun = Sun(30.0, 90.0)
    f = _slanted_frame(altitude=2000.0, nav_position_sigma_m=0.0, nav_position_sigma_frac=0.0,
                       nav_attitude_sigma_deg=0.0)
    meta = frame_meta(f, rig, sun)
    off = math.acos(-f.nav_pose[2, 2])
    assert math.degrees(off) > 40.0
    nadir = 2 * meta["altitude"] * math.tan(math.radians(rig.camera.fov_deg) / 2)
    assert footprint_side(meta) == pytest.approx(nadir / math.cos(off))
    g = frame_grid(meta, 64)
    assert footprint_side(meta) / math.sqrt(2) <= 64 * g.cell <= footprint_side(meta) * math.sqrt(2)
    # jittered nadir frames (below SLANT_MIN_DEG) keep the nadir side
    d = Descent(seed=3, jitter_deg=SLANT_MIN_DEG - 1.0, frame_altitudes=[3000.0, 600.0])
    for fr in d.frames:
        m = frame_meta(fr, rig, sun)
        assert footprint_side(m) == 2 * m["altitude"] * math.tan(math.radians(10.0) / 2)
