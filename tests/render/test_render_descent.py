"""Sensor rig (Tables 1-2), descent trajectories, frame meta and frame grids (no rendering)."""

import json
import math

import numpy as np
import pytest

from landsafe.render import Descent, DescentSpec, SensorRig, Sun, frame_grid, frame_meta, random_sun
from landsafe.terrain.config import ConfigError
from landsafe.terrain.frames import pixel_directions


def test_rig_defaults_are_table_1():
    rig = SensorRig()
    assert (rig.radar.range_min, rig.radar.range_max) == (100.0, 10000.0)
    assert (rig.camera.range_min, rig.camera.range_max) == (0.0, 8000.0)
    assert (rig.lidar.range_min, rig.lidar.range_max) == (0.5, 1500.0)
    assert (rig.radar.fov_deg, rig.camera.fov_deg, rig.lidar.fov_deg) == (24.0, 10.0, 66.0)
    assert rig.radar.shape == (10, 10) and rig.camera.shape == (1024, 1024)
    assert rig.lidar.shape == (100, 100)
    assert rig.radar.beamwidth_rad * 1000.0 == pytest.approx(4.4)  # 4.4 m at 1 km
    assert rig.lidar.beam_divergence_mrad == 1.25
    # the lidar is a 7.2 deg scan in the 66 deg field of regard: Table 1's 1.25 mrad pitch
    assert rig.lidar.scan_fov_deg == 7.2 and rig.lidar.pointing == "boresight"
    d = pixel_directions(rig.lidar.shape, rig.lidar.ray_fov_deg)
    pitch = math.acos(float(d[50, 50] @ d[50, 51]))
    assert pitch == pytest.approx(rig.lidar.ifov_rad, rel=1e-3)
    assert pitch * 1000.0 == pytest.approx(1.25, rel=0.01)
    assert rig.camera.ifov_rad * 10.0 == pytest.approx(0.0017, rel=0.03)  # 1.7 mm at 10 m
    assert SensorRig.from_toml() == rig  # packaged TOML = defaults


def test_rig_round_trip_and_errors():
    rig = SensorRig.from_mapping({"camera": {"shape": [64, 48], "bit_depth": 10}})
    assert rig.camera.shape == (64, 48) and rig.camera.bit_depth == 10
    assert SensorRig.from_mapping(json.loads(json.dumps(rig.to_dict()))) == rig
    with pytest.raises(ConfigError, match="bit_depth"):
        SensorRig.from_mapping({"camera": {"bit_depth": 20}})
    with pytest.raises(ConfigError, match="range_min"):
        SensorRig.from_mapping({"lidar": {"range_min": 2000.0}})
    with pytest.raises(ConfigError, match="bsdf"):
        SensorRig.from_mapping({"camera": {"bsdf": "hapke"}})
    with pytest.raises(ConfigError, match="unknown key"):
        SensorRig.from_mapping({"sonar": {}})


@pytest.mark.parametrize(("altitude", "tier", "active"), [
    (10000.0, 1, ("radar",)), (8500.0, 1, ("radar",)), (8000.0, 2, ("radar", "camera")),
    (3000.0, 2, ("radar", "camera")), (1000.0, 3, ("radar", "camera", "lidar")),
    (20.0, 3, ("radar", "camera", "lidar")),
])
def test_tiers_follow_table_2(altitude, tier, active):
    rig = SensorRig()
    assert rig.tier(altitude) == tier and rig.active(altitude) == active


def test_default_descent_goes_from_10_km_to_touchdown():
    d = Descent(seed=3)
    alts = np.array([f.altitude for f in d.frames])
    times = np.array([f.time for f in d.frames])
    assert alts[0] == pytest.approx(10000.0) and alts[-1] <= 5.0
    assert np.all(np.diff(alts) < 0) and np.all(np.diff(times) > 0)
    assert {f.tier for f in d.frames} == {1, 2, 3}
    # parachute speed, then powered deceleration to the touchdown speed
    s = d.spec
    v = -np.gradient(d.altitude(np.linspace(0, d.touchdown_time, 2001)),
                     d.touchdown_time / 2000)
    assert v[10] == pytest.approx(s.parachute_speed, rel=1e-3)
    v_end = float(d.altitude(d.touchdown_time - 1e-4) - d.altitude(d.touchdown_time)) / 1e-4
    assert v_end == pytest.approx(s.touchdown_speed, abs=1e-3)
    assert float(d.altitude(d.touchdown_time)) == pytest.approx(0.0, abs=1e-6)
    # touchdown over the target, drifting on the way
    last = d.position(d.touchdown_time)
    assert np.allclose(last[:2], d.target, atol=1e-6)
    assert np.linalg.norm(d.frames[0].pose[:2, 3] - d.target) > 100.0


def test_attitude_jitter_and_angular_rate():
    d = Descent(seed=5, jitter_deg=3.0)
    off = [math.degrees(math.acos(-f.pose[2, 2])) for f in d.frames]
    assert max(off) <= 3.0 + 1e-9 and max(off) > 0.5
    f = d.frames[7]
    # angular rate = body-frame rate of the rotation: R(t+dt) ~ R(t) (I + [w]x dt)
    dt = 1e-3
    r0, r1 = d.rotation(f.time), d.rotation(f.time + dt)
    w = f.angular_rate
    wx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    assert np.allclose(r0 @ (np.eye(3) + wx * dt), r1, atol=1e-7)
    assert 1e-4 < np.linalg.norm(w) < math.radians(10)


def test_frame_schedule_by_altitude_list_and_by_time():
    d = Descent(frame_altitudes=[9500, 5000, 800, 50], seed=1)
    assert [round(f.altitude, 6) for f in d.frames] == [9500, 5000, 800, 50]
    assert [f.tier for f in d.frames] == [1, 2, 3, 3]
    assert [f.active for f in d.frames][1] == ("radar", "camera")
    d2 = Descent(frame_interval_s=20.0, seed=1)
    assert np.allclose(np.diff([f.time for f in d2.frames])[:-1], 20.0)


def test_seeded_descents_and_nav_error():
    a, b, c = Descent(seed=1), Descent(seed=1), Descent(seed=2)
    assert all(np.array_equal(x.pose, y.pose) and np.array_equal(x.nav_pose, y.nav_pose)
               for x, y in zip(a.frames, b.frames, strict=True))
    assert not np.array_equal(a.frames[3].pose, c.frames[3].pose)
    d = Descent(seed=4, nav_position_sigma_m=5.0, nav_position_sigma_frac=0.0,
                nav_attitude_sigma_deg=0.0, frame_interval_s=1.0)
    err = np.array([f.nav_pose[:3, 3] - f.pose[:3, 3] for f in d.frames])
    assert np.std(err) == pytest.approx(5.0, rel=0.15)
    assert all(np.allclose(f.nav_pose[:3, :3], f.pose[:3, :3]) for f in d.frames)
    with pytest.raises(ConfigError, match="powered_altitude"):
        Descent(powered_altitude=20000.0)


def test_frame_meta_is_onboard_safe_json():
    d = Descent(seed=2, nav_position_sigma_m=20.0)
    f = d.frames[-3]
    meta = frame_meta(f, SensorRig(), Sun(25.0, 200.0))
    back = json.loads(json.dumps(meta))
    assert set(back) == {"index", "time", "altitude", "tier", "active", "nav_pose",
                         "angular_rate", "sun", "sensors"}
    assert np.allclose(back["nav_pose"], f.nav_pose)
    assert back["altitude"] == pytest.approx(f.nav_altitude)
    assert back["angular_rate"] == pytest.approx(list(f.nav_angular_rate))
    assert back["sun"]["elevation_deg"] == 25.0 and len(back["sun"]["direction"]) == 3
    for s in ("radar", "camera", "lidar"):
        assert {"fov_deg", "shape", "range_min", "range_max"} <= set(back["sensors"][s])


def test_frame_grid_from_nav_pose():
    d = Descent(frame_altitudes=[9000.0, 3000.0, 600.0], seed=7)
    rig = SensorRig()
    for f in d.frames:
        meta = frame_meta(f, rig, Sun(30.0, 135.0))
        g = frame_grid(meta, cells=64)
        assert (g.nx, g.ny) == (64, 64)
        assert math.log2(g.cell) == round(math.log2(g.cell))
        assert g.x0 / g.cell == round(g.x0 / g.cell) and g.y0 / g.cell == round(g.y0 / g.cell)
        side = 64 * g.cell
        fov = rig.radar.fov_deg if f.tier == 1 else rig.camera.fov_deg
        foot = 2 * meta["altitude"] * math.tan(math.radians(fov) / 2)
        assert foot / math.sqrt(2) <= side <= foot * math.sqrt(2)
        # centred on the nav boresight's ground point
        nav = np.asarray(meta["nav_pose"])
        ground = nav[2, 3] - meta["altitude"]
        t = (ground - nav[2, 3]) / nav[2, 2]
        c = nav[:2, 3] + t * nav[:2, 2]
        assert abs(g.x0 + side / 2 - c[0]) <= g.cell and abs(g.y0 + side / 2 - c[1]) <= g.cell


def test_descent_spec_toml_and_random_sun():
    assert DescentSpec.from_toml() == DescentSpec()
    spec = DescentSpec(frame_altitudes=(900.0, 100.0))
    assert DescentSpec.from_mapping(json.loads(json.dumps(spec.to_dict()))) == spec
    suns = [random_sun(i, elevation_deg=(20, 40), azimuth_deg=(90, 180)) for i in range(50)]
    el = np.array([s.elevation_deg for s in suns])
    az = np.array([s.azimuth_deg for s in suns])
    assert el.min() >= 20 and el.max() <= 40 and az.min() >= 90 and az.max() <= 180
    assert el.std() > 3 and random_sun(3) == random_sun(3)
    with pytest.raises(ConfigError, match="elevation_deg"):
        random_sun(0, elevation_deg=(-5, 30))
    with pytest.raises(ConfigError, match="elevation_deg"):
        random_sun(0, elevation_deg=(10, 95))


@pytest.mark.parametrize("overrides", [{}, {"frame_altitudes": [9000.0, 2500.0, 400.0]},
                                       {"powered_altitude": 900.0, "frame_interval_s": 7.0}])
def test_planned_altitudes_are_the_frames_altitudes(overrides):
    """Planning reads the spec's altitude law; the frames of any seed have those altitudes."""
    spec = DescentSpec.from_mapping(overrides)
    planned = spec.planned_altitudes()
    for seed in (0, 5):
        assert [f.altitude for f in Descent(spec, seed=seed).frames] == planned
    assert planned == sorted(planned, reverse=True) and planned[-1] >= 0.0
