"""``render_view`` and ``Frame.from_pose``: one pose rendered without a descent; body presets
in the descent and the camera photometry."""

import math

import numpy as np
import pytest

from landsafe.render import Descent, DescentSpec, Frame, SensorRig, Sun, render_frame, render_view
from landsafe.render.bsdf import lunar_lambert_brdf
from landsafe.render.descent import as_pose, look_at
from landsafe.terrain import tilted
from landsafe.terrain.bodies import BODIES, body
from landsafe.terrain.config import ConfigError
from landsafe.terrain.frames import nadir_pose
from landsafe.terrain.tables import TIER_SENSORS

SMALL = SensorRig.from_mapping({"camera": {"shape": [64, 64], "spp": 2},
                                "lidar": {"shape": [40, 40]}})
BUDGET = 60_000
PLANE = tilted(8.0, 30.0, z0=-20.0)  # rises toward azimuth 30 deg


def _ground(x, y):
    return float(PLANE.height(np.array([x]), np.array([y]))[0])


@pytest.mark.parametrize(("altitude", "tier"), [(9000.0, 1), (3000.0, 2), (400.0, 3)])
def test_from_pose_derives_altitude_tier_and_sensors(altitude, tier):
    x, y = 40.0, -25.0
    pose = nadir_pose([x, y, _ground(x, y) + altitude])
    f = Frame.from_pose(pose, terrain=PLANE)
    assert f.altitude == pytest.approx(altitude, abs=1e-9)
    assert f.ground_z == pytest.approx(_ground(x, y))
    assert f.tier == tier and f.active == TIER_SENSORS[tier]
    assert f.nav_altitude == f.altitude and np.array_equal(f.nav_pose, f.pose)
    assert f.nav_pose is not f.pose
    # a rig with other floors moves the tier, as a descent's frames do
    rig = SensorRig.from_mapping({"tiers": {"tier2_top": 9500.0, "tier3_top": 3500.0}})
    g = Frame.from_pose(pose, terrain=PLANE, rig=rig)
    assert g.tier == Descent(frame_altitudes=[altitude], rig=rig).frames[0].tier


def test_pose_forms_and_errors():
    p = np.array([3.0, 4.0, 500.0])
    assert np.array_equal(as_pose(p), nadir_pose(p))
    pl = as_pose((p, (0.0, 0.0, 0.0)))
    assert np.allclose(pl[:3, :3], look_at(p, (0.0, 0.0, 0.0))) and np.array_equal(pl[:3, 3], p)
    assert np.array_equal(as_pose(pl), pl)
    for bad in (np.ones((3, 3)), np.eye(4) * 2.0, "up"):
        with pytest.raises(ConfigError, match="pose"):
            as_pose(bad)
    with pytest.raises(ConfigError, match="above the ground"):
        Frame.from_pose(nadir_pose([0.0, 0.0, -30.0]), terrain=PLANE)
    with pytest.raises(ConfigError, match="terrain"):
        Frame.from_pose(nadir_pose([0.0, 0.0, 30.0]))


def test_render_view_is_render_frame_of_the_hand_filled_frame():
    pos = np.array([12.0, -8.0, _ground(12.0, -8.0) + 400.0])
    pose = nadir_pose(pos, yaw=0.3, tilt=(0.02, -0.01))
    nav = nadir_pose(pos + [1.0, -0.5, 0.2], yaw=0.3)
    sun = Sun(35.0, 120.0)
    rate = np.array([0.001, -0.002, 0.0005])
    obs = render_view(PLANE, pose, sun, rig=SMALL, seed=7, nav_pose=nav, angular_rate=rate,
                      time=3.0, vertex_budget=BUDGET)
    frame = Frame(index=0, time=3.0, altitude=400.0, tier=3, pose=pose, nav_pose=nav,
                  active=("radar", "camera", "lidar"), angular_rate=rate,
                  nav_angular_rate=rate, nav_altitude=400.0, velocity=np.zeros(3),
                  ground_z=_ground(12.0, -8.0))
    ref = render_frame(PLANE, frame, SMALL, sun, seed=7, vertex_budget=BUDGET)
    assert obs.meta["tier"] == 3 and obs.meta["active"] == ["radar", "camera", "lidar"]
    assert obs.meta["altitude"] == pytest.approx(400.0, abs=1e-9)
    for k in ("camera", "camera_counts", "lidar_range", "lidar_intensity", "radar_range"):
        np.testing.assert_array_equal(getattr(obs, k), getattr(ref, k), err_msg=k)
    assert obs.meta == ref.meta


def test_oblique_lidar_range_is_the_analytic_plane_range():
    """A 30 deg off-nadir view: every lidar range against a ray-plane solution written here."""
    target = np.array([0.0, 0.0, _ground(0.0, 0.0)])
    h = 600.0
    pos = target + [0.0, -h * math.tan(math.radians(30.0)), h]  # from the south, 30 deg
    obs = render_view(PLANE, (pos, target), Sun(40.0, 200.0), rig=SMALL, noise=False,
                      vertex_budget=BUDGET)
    pose = as_pose((pos, target))
    bore = pose[:3, 2]
    assert math.degrees(math.acos(-bore[2])) == pytest.approx(30.0, abs=1e-9)
    # pinhole rays: pixel centre (col + 0.5 - W/2, row + 0.5 - H/2) / f, f = (W/2) / tan(fov/2)
    rows, cols = SMALL.lidar.shape
    f = 0.5 * cols / math.tan(math.radians(SMALL.lidar.ray_fov_deg) / 2)
    u, v = np.meshgrid((np.arange(cols) + 0.5 - cols / 2) / f,
                       (np.arange(rows) + 0.5 - rows / 2) / f)
    d = np.stack([u, v, np.ones_like(u)], -1) @ pose[:3, :3].T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    # plane z = z0 + gx x + gy y: (pos + t d)_z = z0 + g . (pos + t d)_xy
    t_ax = math.tan(math.radians(8.0))
    g = t_ax * np.array([math.sin(math.radians(30.0)), math.cos(math.radians(30.0))])
    t = (-20.0 + g @ pos[:2] - pos[2]) / (d[..., 2] - d[..., :2] @ g)
    assert np.isfinite(obs.lidar_range).all()
    assert np.max(np.abs(obs.lidar_range - t)) < 5e-3
    assert t.mean() > h / math.cos(math.radians(30.0)) * 0.9  # a slant range, not the altitude


# -- bodies ------------------------------------------------------------------------

def test_body_presets_and_unknown_body():
    assert set(BODIES) == {"mars", "moon"} and body() is BODIES["mars"]
    assert body("moon").gravity_m_s2 == 1.625 and body("mars").gravity_m_s2 == 3.721
    with pytest.raises(ConfigError, match=r"body = 'venus': expected one of mars, moon"):
        body("venus")
    with pytest.raises(ConfigError, match="descent.body = 'venus'"):
        DescentSpec(body="venus")


def test_moon_descent_has_no_drift_and_records_gravity():
    mars, moon = Descent(seed=4), Descent(seed=4, body="moon")
    assert "phases" not in mars.to_dict() and "body" not in mars.to_dict()["spec"]
    rec = moon.to_dict()
    assert rec["spec"]["body"] == "moon" and rec["spec"]["drift_speed"] == 0.0
    ph = rec["phases"]
    assert ph["gravity_m_s2"] == 1.625 and "parachute" not in ph
    assert ph["powered"]["thrust_acceleration_m_s2"] == pytest.approx(
        moon.spec.deceleration + 1.625)
    assert ph["constant_rate"]["thrust_acceleration_m_s2"] == 1.625
    assert Descent.from_dict(rec).spec == moon.spec
    # no wind: the lateral offset of the constant-rate phase is constant
    t = [moon.time_at(a) for a in (9000.0, 6000.0, 2000.0)]
    off = [moon.position(ti)[:2] for ti in t]
    assert np.allclose(off[0], off[1]) and np.allclose(off[1], off[2])
    moff = [mars.position(ti)[:2] for ti in t]
    assert not np.allclose(moff[0], moff[1])
    # explicit values still win over the body's defaults
    assert DescentSpec(body="moon", drift_speed=2.0, gravity_m_s2=1.6).to_dict()[
        "gravity_m_s2"] == 1.6


def test_moon_photometry_follows_lunar_lambert_not_lambert():
    """Flat plane, nadir 64^2 camera, two sun elevations: the radiance ratio is lunar-Lambert's."""
    flat = tilted(0.0, albedo_value=0.2)
    pose = nadir_pose([0.0, 0.0, 300.0])
    rig = SMALL.replace(camera={"motion_blur": False})
    moon = body("moon")
    rad = {}
    for el in (15.0, 60.0):
        obs = render_view(flat, pose, Sun(el, 90.0), rig=rig, body="moon", noise=False,
                          vertex_budget=BUDGET)
        rad[el] = obs.truth["camera_radiance"]
    assert obs.meta["sensors"]["camera"]["bsdf"] == "lunar_lambert"
    c = slice(28, 36)
    measured = float(np.median(rad[15.0][c, c] / rad[60.0][c, c]))
    mu0 = np.sin(np.radians([15.0, 60.0]))
    ll = lunar_lambert_brdf(mu0, 1.0, limb_darkening=moon.limb_darkening) * mu0
    assert measured == pytest.approx(ll[0] / ll[1], rel=5e-3)
    assert abs(measured - mu0[0] / mu0[1]) > 0.05  # Lambert's cosine ratio is far off
