"""Observation layout, lidar dropouts, motion blur, the CLI and a mitransient cross-check."""

import json
import math

import numpy as np
import pytest
from _render_helpers import Plane, PlaneWithBlock, make_frame

from landsafe.render import Descent, SensorRig, Sun, render_frame
from landsafe.render.geometry import mitsuba_to_world
from landsafe.render.lidar import render_lidar
from landsafe.render.scene import build_scene
from landsafe.terrain.frames import nadir_pose, pixel_directions

SMALL = SensorRig.from_mapping({"camera": {"shape": [64, 64]}})
BUDGET = 120_000


@pytest.fixture(scope="module")
def procedural_descent():
    terrain_mod = pytest.importorskip("landsafe.terrain")
    terrain = terrain_mod.Terrain(terrain_mod.TerrainSpec(), seed=3)
    gz = float(np.asarray(terrain.height(np.array([0.0]), np.array([0.0])))[0])
    d = Descent(frame_altitudes=[9000.0, 3000.0, 400.0], ground_z=gz, rig=SMALL, seed=3)
    obs = [render_frame(terrain, f, SMALL, Sun(35, 120), seed=f.index, vertex_budget=BUDGET)
           for f in d.frames]
    return terrain, d, obs


def test_observation_layout_per_tier(procedural_descent):
    _, d, obs = procedural_descent
    for f, o in zip(d.frames, obs, strict=True):
        assert o.camera.dtype == np.float32 and o.camera.shape == (64, 64)
        assert o.lidar_range.shape == o.lidar_intensity.shape == (100, 100)
        assert o.radar_range.shape == (10, 10) and o.radar_range.dtype == np.float32
        assert o.meta["tier"] == f.tier and o.meta["active"] == list(f.active)
        json.dumps(o.meta)
        assert np.isfinite(o.radar_range).mean() > 0.95  # radar always on (100 m - 10 km)
        assert np.allclose(o.truth["pose"], f.pose)
        for s in f.active:
            pts = o.truth[f"{s}_points"]
            assert pts.shape[-1] == 3 and o.truth["hazards"][s]["rock"].shape == pts.shape[:2]
    t1, t2, t3 = obs
    assert np.isnan(t1.camera).all() and t1.camera_counts is None
    assert np.isnan(t1.lidar_range).all() and np.isnan(t2.lidar_range).all()
    assert np.isfinite(t2.camera).all() and t2.camera_counts.dtype == np.uint16
    assert t2.camera_counts.max() < 2**SMALL.camera.bit_depth
    assert np.isfinite(t3.lidar_range).mean() > 0.9
    # radar ranges measure the terrain: true hit points lie on the terrain surface
    terrain = procedural_descent[0]
    p = t3.truth["lidar_points"].reshape(-1, 3).astype(float)
    p = p[np.isfinite(p[:, 0])]
    assert np.max(np.abs(terrain.height(p[:, 0], p[:, 1]) - p[:, 2])) < 0.5


def test_lidar_dropouts_grow_with_incidence_and_darkness():
    rig = SMALL.replace(lidar={"snr_at_1km": 4.0, "shape": (60, 60)})
    pose = nadir_pose([0.0, 0.0, 700.0])
    rates = {}
    for name, terrain in {"flat": Plane(0, 0, 0, albedo_value=0.25),
                          "steep": Plane(1.2, 0, 0, albedo_value=0.25),
                          "dark": Plane(0, 0, 0, albedo_value=0.05)}.items():
        fs = build_scene(terrain, pose, rig, ("lidar",), vertex_budget=BUDGET)
        li = render_lidar(fs, pose, rig.lidar, rng=np.random.default_rng(1))
        rates[name] = np.isnan(li["range"]).mean()
        if name == "dark":  # P(detect) = 1 - exp(-snr / threshold) per ray
            snr = 4.0 * (0.05 / 0.25) * np.cos(li["incidence"]) * (1000.0 / li["true_range"]) ** 2
            expected_dark = float(np.exp(-snr / 3.0).mean())
        assert np.all(li["intensity"][np.isfinite(li["intensity"])] >= 0)
    assert rates["flat"] < rates["steep"] and rates["flat"] < rates["dark"]
    assert rates["dark"] == pytest.approx(expected_dark, abs=0.03)


def test_motion_blur_smears_by_rate_times_exposure():
    terrain = PlaneWithBlock(side=2.0, h=1.5)
    rig = SMALL.replace(camera={"bsdf": "lambert", "auto_exposure": False, "exposure_s": 0.05})
    pose = nadir_pose([0.0, 0.0, 60.0])
    f = rig.camera.shape[1] / 2 / math.tan(math.radians(rig.camera.fov_deg) / 2)
    w = 8.0 / (f * 0.05)  # rotation about sensor y: 8 px along the columns
    still = render_frame(terrain, make_frame(pose, active=("camera",)), rig, Sun(40, 90),
                         noise=False, vertex_budget=BUDGET)
    moving = render_frame(terrain, make_frame(pose, active=("camera",), angular_rate=(0, w, 0)),
                          rig, Sun(40, 90), noise=False, vertex_budget=BUDGET)
    assert moving.truth["camera_blur_px"] == pytest.approx([0.0, -8.0])
    a, b = still.truth["camera_radiance"], moving.truth["camera_radiance"]
    assert np.isclose(a.mean(), b.mean(), rtol=0.02)
    edge = lambda img: np.abs(np.diff(img, axis=1)).max()  # noqa: E731
    assert edge(b) < 0.3 * edge(a)  # column edges smeared
    assert np.abs(np.diff(b, axis=0)).max() > 0.5 * np.abs(np.diff(a, axis=0)).max()


def test_cli_render_frame_writes_exr_and_png(tmp_path):
    pytest.importorskip("landsafe.terrain")
    from landsafe.datasets.cli import main
    from landsafe.render.io import read_exr

    out = tmp_path / "f"
    rc = main(["render", "frame", "--seed", "2", "--altitude", "600", "--out", str(out),
               "--camera-size", "64", "--vertex-budget", str(BUDGET)])
    assert rc == 0
    for name in ("camera.exr", "camera.png", "lidar.exr", "radar.exr", "preview.png",
                 "meta.json"):
        assert (out / name).stat().st_size > 0, name
    meta = json.loads((out / "meta.json").read_text())
    assert meta["tier"] == 3 and "truth" in meta and "pose" in meta["truth"]
    # a dataset sample's layout: channels named <layer>.<channel>
    cam = read_exr(out / "camera.exr")["camera.Y"]
    assert cam.shape == (64, 64) and np.isfinite(cam).all() and cam.max() > 0
    assert read_exr(out / "lidar.exr")["lidar.range"].shape == (100, 100)
    assert main(["render", "frame", "--altitude", "500", "--out", str(out),
                 "--sun-elevation", "-5"]) == 2


def test_lidar_range_agrees_with_mitransient_transient_peak():
    """Time-resolved cross-check: the transient histogram peaks at optical path 2R."""
    plane = Plane(0.15, -0.05, 2.0)
    rig = SMALL.replace(lidar={"shape": (8, 8)})
    pose = nadir_pose([3.0, 4.0, 80.0], tilt=(0.05, 0.02))
    fs = build_scene(plane, pose, rig, ("lidar",), vertex_budget=20_000)
    li = render_lidar(fs, pose, rig.lidar, rng=None)
    mi = fs.mi
    import mitransient  # noqa: F401  (registers its plugins; after set_variant)

    dirs = pixel_directions(rig.lidar.shape, rig.lidar.ray_fov_deg)
    for r, c in [(0, 0), (4, 3), (7, 6)]:
        z = dirs[r, c]
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        local = pose.copy()
        local[:3, :3] = pose[:3, :3] @ np.stack([x, np.cross(z, x), z], 1)
        local[:3, 3] -= fs.offset
        to_world = mi.ScalarTransform4f(mitsuba_to_world(local))
        r_true = float(li["range"][r, c])
        start, width, bins = 2 * r_true - 1.0, 0.004, 500
        scene = fs.mitsuba_scene({
            "integrator": {"type": "transient_path", "max_depth": 2, "camera_unwarp": False},
            "spot": {"type": "spot", "to_world": to_world, "cutoff_angle": 0.5,
                     "beam_width": 0.4, "intensity": {"type": "rgb", "value": 1e4}},
            "sensor": {"type": "perspective", "fov": 0.05, "fov_axis": "x",
                       "to_world": to_world,
                       "film": {"type": "transient_hdr_film", "width": 1, "height": 1,
                                "temporal_bins": bins, "start_opl": start,
                                "bin_width_opl": width, "rfilter": {"type": "box"}},
                       "sampler": {"type": "independent", "sample_count": 64}},
        })
        _, transient = mi.render(scene)
        h = np.array(transient).reshape(bins, -1).mean(1)
        peak_opl = start + (h.argmax() + 0.5) * width
        assert peak_opl / 2 == pytest.approx(r_true, abs=0.01)
