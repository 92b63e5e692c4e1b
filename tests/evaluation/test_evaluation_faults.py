"""Sensor-fault injection, noise estimate and registration error on analytic cases."""

import numpy as np
import pytest

from landsafe.datasets.evaluation import faults, truth_scores
from landsafe.render.observation import OnboardObservation
from landsafe.terrain.frames import nadir_pose, pixel_directions, rays_world


def _obs(rng, sigma=0.05):
    ramp = np.add.outer(np.arange(40.0), np.arange(40.0))  # a smooth (linear) signal
    camera = (0.3 + 0.001 * ramp + rng.normal(0, sigma, ramp.shape)).astype(np.float32)
    return OnboardObservation(camera=camera,
               camera_counts=np.ones((40, 40), np.uint16),
               lidar_range=(500 + ramp + rng.normal(0, sigma, ramp.shape)).astype(np.float32),
               lidar_intensity=np.full((40, 40), 0.2, np.float32),
               radar_range=np.full((10, 10), 9000.0, np.float32),
               meta={"tier": 3, "active": ["radar", "camera", "lidar"]})


def test_noise_sigma_recovers_white_noise_on_a_ramp(rng):
    a = np.add.outer(np.arange(200.0), 3 * np.arange(200.0)) + rng.normal(0, 0.7, (200, 200))
    assert faults.noise_sigma(a) == pytest.approx(0.7, rel=0.05)
    assert faults.noise_sigma(np.add.outer(np.arange(50.0), np.arange(50.0))) == pytest.approx(0)


def test_failed_sensor_is_all_nan_and_others_untouched(rng):
    obs = _obs(rng)
    bad, info = faults.perturb_observation(obs, "lidar", "failed", rng)
    assert np.isnan(bad.lidar_range).all() and np.isnan(bad.lidar_intensity).all()
    np.testing.assert_array_equal(bad.camera, obs.camera)
    assert bad.meta == obs.meta and "lidar" in bad.meta["active"]  # still listed as active
    assert np.isfinite(obs.lidar_range).all()  # the original is not modified
    bad, _ = faults.perturb_observation(obs, "camera", "failed", rng)
    assert np.isnan(bad.camera).all() and bad.camera_counts is None


def test_degraded_sensor_noise_times_five_and_dropouts(rng):
    obs = _obs(rng, sigma=0.05)
    bad, info = faults.perturb_observation(obs, "lidar", "degraded", rng)
    drop = np.isnan(bad.lidar_range)
    assert drop.mean() == pytest.approx(0.2, abs=0.04)
    np.testing.assert_array_equal(drop, np.isnan(bad.lidar_intensity))  # same pixels drop
    assert info["lidar_range"]["sigma"] == pytest.approx(0.05, rel=0.15)
    assert faults.noise_sigma(bad.lidar_range) == pytest.approx(5 * 0.05, rel=0.15)
    with pytest.raises(ValueError, match="expected failed or degraded"):
        faults.perturb_observation(obs, "lidar", "broken", rng)


def _flat_truth(pose, shape, fov):
    o, d = rays_world(pose, pixel_directions(shape, fov))
    t = -o[2] / d[..., 2]  # the plane z = 0
    return t, o + t[..., None] * d


def test_registration_error_zero_with_true_pose_and_equals_the_pose_offset():
    true_pose = nadir_pose([10.0, -20.0, 800.0])
    meta = {"sensors": {"lidar": {"fov_deg": 30.0}, "radar": {"fov_deg": 24.0},
                        "camera": {"fov_deg": 10.0}}}
    r_l, p_l = _flat_truth(true_pose, (20, 20), 30.0)
    r_r, p_r = _flat_truth(true_pose, (10, 10), 24.0)
    _, p_c = _flat_truth(true_pose, (32, 32), 10.0)
    obs = OnboardObservation(np.ones((32, 32), np.float32), None, r_l, np.ones((20, 20)), r_r, {})
    truth = {"lidar": {"points": p_l}, "radar": {"points": p_r}, "camera": {"points": p_c}}
    err = truth_scores.registration_error(obs, {**meta, "nav_pose": true_pose.tolist()}, truth)
    assert set(err) == {"lidar", "radar", "camera"}
    for v in err.values():
        assert v["median_m"] == pytest.approx(0, abs=1e-6)
    nav = true_pose.copy()
    nav[:3, 3] += [3.0, 4.0, 0.0]  # a 5 m horizontal navigation error
    err = truth_scores.registration_error(obs, {**meta, "nav_pose": nav.tolist()}, truth)
    for v in err.values():
        assert v["median_m"] == pytest.approx(5.0, abs=1e-6)
        assert v["p95_m"] == pytest.approx(5.0, abs=1e-6)
