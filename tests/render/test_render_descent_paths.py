"""Slanted approaches, heading, target pointing and re-planning of descents (no rendering)."""

import json
import math

import numpy as np
import pytest

from landsafe.render import Descent, DescentSpec
from landsafe.render.descent import look_at
from landsafe.terrain.config import ConfigError
from landsafe.terrain.frames import NADIR, rotation_matrix


def _smoothstep(s):
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


def _old_pose(d: Descent, t: float) -> np.ndarray:
    """The nadir descent's pose as written before slanted approaches existed."""
    s = d.spec
    t1 = d.powered_start_time
    if t <= t1:
        off = d._divert + d._wind * (t - t1)
    else:
        off = d._divert * (1.0 - _smoothstep((t - t1) / (d.touchdown_time - t1)))
    amp = math.radians(s.jitter_deg) / (2.0 * math.sqrt(2.0))
    tilt = amp * np.sin(d._jit_w * t + d._jit_p).sum(axis=1)
    yaw = math.radians(s.yaw_deg) + math.radians(s.yaw_jitter_deg) * math.sin(
        d._yaw_w * t + d._yaw_p)
    pose = np.eye(4)
    pose[:3, :3] = rotation_matrix(tilt[0], tilt[1], yaw) @ NADIR
    pose[:3, 3] = [d.target[0] + off[0], d.target[1] + off[1],
                   d.ground_z + float(d.altitude(t))]
    return pose


@pytest.mark.parametrize("overrides", [{}, {"yaw_deg": 40.0, "divert_m": 250.0},
                                       {"frame_altitudes": [9000.0, 600.0], "jitter_deg": 8.0}])
def test_defaults_are_the_nadir_formula_bit_for_bit(overrides):
    d = Descent(seed=3, target=(12.5, -40.0), ground_z=-3.0, **overrides)
    assert d.spec.effective_pointing == "nadir"
    for f in d.frames:
        assert f.pose.tobytes() == _old_pose(d, f.time).tobytes()
    # the record of a nadir descent has no new keys (datasets keep their bytes)
    rec = d.to_dict()
    assert not {"approach_deg", "heading_deg", "pointing", "divert_max_m"} & set(rec["spec"])
    assert "retargets" not in rec


def test_slanted_approach_line_of_sight_heading_and_touchdown():
    d = Descent(seed=1, approach_deg=45.0, heading_deg=30.0, jitter_deg=0.0, yaw_jitter_deg=0.0,
                target=(100.0, -50.0), ground_z=12.0, drift_speed=0.0, divert_m=0.0,
                frame_altitudes=[9000.0, 3000.0, 1500.0, 600.0, 100.0, 3.0])
    assert d.spec.effective_pointing == "target"
    head = np.array([math.sin(math.radians(30.0)), math.cos(math.radians(30.0))])
    for f in d.frames:
        p = f.pose[:3, 3]
        assert p[2] - 12.0 == pytest.approx(f.altitude)
        # line of sight to the target: 45 deg off nadir, and the boresight is on it
        los = np.array([100.0, -50.0, 12.0]) - p
        los /= np.linalg.norm(los)
        assert math.degrees(math.acos(-los[2])) == pytest.approx(45.0, abs=1e-9)
        assert np.allclose(f.pose[:3, 2], los, atol=1e-9)
        # coming in along the heading: behind the target, flying toward it
        assert (np.array([100.0, -50.0]) - p[:2]) @ head > 0
        v = f.velocity[:2] / np.linalg.norm(f.velocity[:2])
        assert v @ head == pytest.approx(1.0)
        # image up (sensor -y) is the heading, projected
        up = -f.pose[:3, 1]
        assert math.degrees(math.atan2(up[0], up[1])) == pytest.approx(30.0, abs=1e-6)
        assert np.allclose(f.pose[:3, :3] @ f.pose[:3, :3].T, np.eye(3), atol=1e-12)
        assert np.linalg.det(f.pose[:3, :3]) == pytest.approx(1.0)
    assert np.allclose(d.position(d.touchdown_time)[:2], (100.0, -50.0), atol=1e-9)
    assert np.linalg.norm(d.frames[3].pose[:2, 3] - (100.0, -50.0)) == pytest.approx(600.0)
    # drift and divert stay small perturbations of the glide path
    d = Descent(seed=1, approach_deg=45.0, heading_deg=30.0, jitter_deg=0.0,
                frame_altitudes=[9000.0, 3000.0, 1500.0, 600.0, 100.0, 3.0])
    for f in d.frames:
        los = np.r_[d.target, d.ground_z] - f.pose[:3, 3]
        assert math.degrees(math.acos(-los[2] / np.linalg.norm(los))) == pytest.approx(
            45.0, abs=6.0)
    assert np.allclose(d.position(d.touchdown_time)[:2], d.target, atol=1e-9)


def test_heading_turns_a_nadir_image_and_jitter_stays_bounded():
    d = Descent(seed=4, heading_deg=90.0, jitter_deg=0.0, yaw_jitter_deg=0.0,
                frame_altitudes=[3000.0])
    r = d.frames[0].pose[:3, :3]
    assert np.allclose(r[:, 2], [0, 0, -1]) and np.allclose(-r[:, 1], [1, 0, 0])  # east up
    assert np.allclose(look_at([0, 0, 100.0], [0, 0, 0], 0.0), NADIR)
    d = Descent(seed=5, approach_deg=30.0, heading_deg=-60.0, jitter_deg=3.0)
    for f in d.frames[:-1]:
        los = np.r_[d.target, d.ground_z] - f.pose[:3, 3]
        los /= np.linalg.norm(los)
        assert math.degrees(math.acos(np.clip(f.pose[:3, 2] @ los, -1, 1))) <= 3.0 + 1e-6
    f = d.frames[10]
    dt = 1e-3
    w = f.angular_rate
    wx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    assert np.allclose(d.rotation(f.time) @ (np.eye(3) + wx * dt), d.rotation(f.time + dt),
                       atol=1e-7)


def test_pointing_must_follow_a_slanted_approach():
    with pytest.raises(ConfigError, match=r"pointing.*approach_deg"):
        DescentSpec(approach_deg=20.0, pointing="nadir")
    with pytest.raises(ConfigError, match="approach_deg"):
        DescentSpec(approach_deg=50.0)
    with pytest.raises(ConfigError, match="pointing"):
        DescentSpec(pointing="sideways")
    spec = DescentSpec(approach_deg=20.0)
    assert spec.pointing is None and spec.effective_pointing == "target"
    assert DescentSpec.from_mapping(json.loads(json.dumps(spec.to_dict()))) == spec
    assert DescentSpec(pointing="target").effective_pointing == "target"


def test_divert_reach_law():
    s = DescentSpec()
    assert s.divert_reach_m(0.0) == 0.0
    assert s.divert_reach_m(750.0) == pytest.approx(150.0)
    assert s.divert_reach_m(1500.0) == pytest.approx(300.0)
    assert s.divert_reach_m(9000.0) == pytest.approx(300.0 + 6.0 * 7500.0 / 75.0)
    h = np.linspace(0, 10000, 101)
    assert np.all(np.diff([s.divert_reach_m(x) for x in h]) >= 0)
    with pytest.raises(ConfigError, match="altitude_m"):
        s.divert_reach_m(-1.0)


@pytest.mark.parametrize("overrides", [{}, {"approach_deg": 40.0, "heading_deg": 200.0}])
def test_retarget_continuous_touches_down_on_new_target_same_nav_draws(overrides):
    d = Descent(seed=9, target=(10.0, 20.0), frame_interval_s=4.0, **overrides)
    twin = Descent(seed=9, target=(10.0, 20.0), frame_interval_s=4.0, **overrides)
    before = list(d.frames)
    t_r = d.time_at(900.0) + 0.3
    p0, v0 = d.position(t_r), d.velocity(t_r)
    new = (10.0 + 120.0, 20.0 - 60.0)
    rebuilt = d.retarget(t_r, new)
    assert rebuilt and all(f.time > t_r for f in rebuilt)
    # position and velocity continuous; touchdown over the new target
    assert np.allclose(d.position(t_r), p0, atol=1e-9)
    assert np.allclose(d.velocity(t_r), v0, atol=1e-3)  # central difference over ±1 ms
    # the path leaves the old one with zero relative velocity and a finite acceleration:
    # shift = delta * smoothstep(x), x = dt / T: 3 |delta| x^2, rate 6 |delta| x (1 - x) / T
    delta, big_t = np.hypot(120.0, 60.0), d.touchdown_time - t_r
    for dt in (1e-3, 1e-2, 1.0):
        x = dt / big_t
        dp = np.linalg.norm(d.position(t_r + dt) - twin.position(t_r + dt))
        dv = np.linalg.norm(d.velocity(t_r + dt) - twin.velocity(t_r + dt))
        assert dp == pytest.approx(delta * x * x * (3 - 2 * x), rel=1e-6)
        assert dv <= 6 * delta * (x + 1e-3 / big_t) / big_t
    assert np.linalg.norm(d.position(t_r + 30.0)[:2] - twin.position(t_r + 30.0)[:2]) > 10.0
    assert np.allclose(d.position(d.touchdown_time)[:2], new, atol=1e-9)
    assert np.array_equal(d.target, new)
    for a, b in zip(before, d.frames, strict=True):
        assert a.altitude == b.altitude and a.tier == b.tier and a.time == b.time
        if a.time <= t_r:
            assert a is b
            continue
        assert not np.allclose(a.pose[:2, 3], b.pose[:2, 3])
        # the same navigation-error draws, on the new path
        assert np.allclose(b.nav_pose[:3, 3] - b.pose[:3, 3], a.nav_pose[:3, 3] - a.pose[:3, 3],
                           atol=1e-9)
        assert np.allclose(b.nav_pose[:3, :3] @ b.pose[:3, :3].T,
                           a.nav_pose[:3, :3] @ a.pose[:3, :3].T, atol=1e-12)
        assert b.nav_altitude - b.altitude == a.nav_altitude - a.altitude
        assert np.allclose(b.nav_angular_rate - b.angular_rate,
                           a.nav_angular_rate - a.angular_rate, atol=1e-15)
    if d.spec.effective_pointing == "target":  # the sensors look at the new site
        f = d.frames[-2]
        los = np.r_[new, d.ground_z] - f.pose[:3, 3]
        assert math.degrees(math.acos(f.pose[:3, 2] @ los / np.linalg.norm(los))) < 3.1
    # the record replays the re-plan
    rec = json.loads(json.dumps(d.to_dict()))
    assert rec["retargets"] == [[t_r, new[0], new[1]]] and rec["target"] == [10.0, 20.0]
    again = Descent.from_dict(rec)
    assert all(np.array_equal(x.pose, y.pose) and np.array_equal(x.nav_pose, y.nav_pose)
               for x, y in zip(d.frames, again.frames, strict=True))


def test_retarget_checks_reach_and_time():
    d = Descent(seed=2, frame_altitudes=[3000.0, 1000.0, 200.0])
    t = d.time_at(500.0)
    reach = d.divert_reach_m(t)
    assert reach == pytest.approx(100.0)
    with pytest.raises(ConfigError, match="divert reach"):
        d.retarget(t, (reach + 1.0, 0.0))
    d.retarget(t, (0.0, reach - 1.0))
    d.retarget(t + 1.0, (0.0, 0.0), check_reach=False)
    assert np.allclose(d.position(d.touchdown_time)[:2], 0.0, atol=1e-9)
    with pytest.raises(ConfigError, match="previous"):
        d.retarget(t, (0.0, 0.0))
    with pytest.raises(ConfigError, match="time_s"):
        d.retarget(d.touchdown_time + 1.0, (0.0, 0.0))
