"""extract_features on analytic frames: Table 3 subsets, NaN semantics, plane features."""

import numpy as np
import pytest
from _features_helpers import analytic_frame

from landsafe.fusion import FEATURES_BY_TIER, extract_features
from landsafe.fusion.features import AUX_LAYERS, FEATURE_SETS, KNOWN_FEATURES, FeatureSet
from landsafe.terrain import SafetyGrid
from landsafe.terrain.config import ConfigError
from landsafe.terrain.frames import nadir_pose

SLOPE = 9.0
PLANE = (np.tan(np.radians(SLOPE)), 0.0, 1.0)  # rises toward +x (east)
POSE = nadir_pose([0.0, 0.0, 201.0], yaw=0.25, tilt=(0.02, 0.01))
# 64 x 0.75 m = 48 m: wider than the camera footprint (2 * 200 m * tan 5 deg = 35 m)
GRID = SafetyGrid(x0=-24.0, y0=-24.0, cell=0.75, nx=64, ny=64)


@pytest.fixture(scope="module")
def tier3():
    obs, meta, _ = analytic_frame(POSE, PLANE)
    return obs, meta, extract_features(obs, meta, GRID, feature_set="paper")


@pytest.fixture(scope="module")
def tier3_landsafe():
    obs, meta, _ = analytic_frame(POSE, PLANE)
    return obs, meta, extract_features(obs, meta, GRID)  # the default set


def test_table3_subsets_exactly():
    assert FEATURES_BY_TIER == {
        1: ("height", "radar_slope"),
        2: ("height", "radar_slope", "craters", "camera_roughness"),
        3: ("height", "radar_slope", "rocks", "camera_roughness", "lidar_roughness",
            "lidar_slope"),
    }
    for tier, active in ((1, ("radar",)), (2, ("radar", "camera")),
                         (3, ("radar", "camera", "lidar"))):
        obs, meta, _ = analytic_frame(POSE, PLANE, tier=tier, active=active)
        fs = extract_features(obs, meta, GRID, feature_set="paper")
        assert tuple(fs) == FEATURES_BY_TIER[tier]
        assert all(v.shape == GRID.shape and v.dtype == np.float64 for v in fs.values())
        fs = extract_features(obs, meta, GRID)
        assert tuple(fs) == FEATURE_SETS["landsafe"][tier]
        assert all(v.shape == GRID.shape and v.dtype == np.float64 for v in fs.values())


def test_result_is_a_mapping_with_aux_layers(tier3):
    _, _, fs = tier3
    assert isinstance(fs, FeatureSet)
    d = dict(fs)
    assert set(d) == set(FEATURES_BY_TIER[3]) and d["height"] is fs.features["height"]
    assert set(fs.aux) == set(AUX_LAYERS)
    assert fs.stack().shape == (64, 64, 6)
    assert fs.observed.dtype == bool and fs.observed.any()


def test_plane_features_recover_the_slope(tier3):
    _, _, fs = tier3
    for name in ("radar_slope", "lidar_slope"):
        v = fs[name][np.isfinite(fs[name])]
        assert v.size > 100
        assert np.degrees(np.abs(v - np.radians(SLOPE))).max() < 0.1, name
    assert np.nanmax(fs["lidar_roughness"]) < 0.01  # a plane is smooth
    # f1: height above the mean of the radar points, along +x on this plane
    xc, _ = GRID.centers()
    h = fs["height"]
    ok = np.isfinite(h)
    fit = np.polyfit(xc[ok], h[ok], 1)
    assert fit[0] == pytest.approx(PLANE[0], rel=0.02)
    assert fs["rocks"][fs.observed_by["camera"]].max() == 0  # no shadows, no rocks
    # incidence from the plane normal vs the rays: about the slope near nadir
    inc = fs.aux["incidence_angle"]
    assert np.nanmin(np.degrees(inc)) < SLOPE + 3 and np.nanmax(np.degrees(inc)) < 45


def test_unobserved_cells_are_nan_never_zero(tier3):
    _, _, fs = tier3
    cam = fs.observed_by["camera"]
    assert cam.any() and not cam.all()  # the grid is wider than the camera footprint
    for name in ("camera_roughness", "rocks"):
        assert np.all(np.isnan(fs[name][~cam]))
        assert np.all(np.isfinite(fs[name][cam]))
    assert np.all(fs.aux["observed_camera"][~cam] == 0)
    assert np.all(np.isnan(fs.aux["camera_intensity"][~cam]))


@pytest.mark.parametrize("sensor", ["radar", "camera", "lidar"])
def test_inactive_or_failed_sensor_gives_nan(sensor):
    obs, meta, _ = analytic_frame(POSE, PLANE)
    want = KNOWN_FEATURES
    from landsafe.fusion.features import FEATURE_SENSOR

    mine = [f for f in want if FEATURE_SENSOR[f] == sensor]
    others = [f for f in want if FEATURE_SENSOR[f] != sensor and f != "craters"]
    # inactive: the data are still there, but the meta says the sensor is off
    meta_off = {**meta, "active": [s for s in meta["active"] if s != sensor]}
    fs = extract_features(obs, meta_off, GRID, features=want)
    for f in mine:
        assert np.all(np.isnan(fs[f])), f
    for f in others:
        assert np.isfinite(fs[f]).any(), f
    assert not fs.observed_by[sensor].any()
    # failed: active but no valid return
    key = {"radar": "radar_range", "camera": "camera", "lidar": "lidar_range"}[sensor]
    broken = {**obs, key: np.full_like(obs[key], np.nan)}
    fs = extract_features(broken, meta, GRID, features=want)
    for f in mine:
        assert np.all(np.isnan(fs[f])), f


class _NoTruth(dict):
    @property
    def truth(self):
        raise AssertionError("onboard code read observation.truth")


def test_never_reads_truth():
    obs, meta, _ = analytic_frame(POSE, PLANE)
    meta = {**meta, "truth": {"pose": "must not be used"}}
    fs = extract_features(_NoTruth(obs), meta, GRID, features=KNOWN_FEATURES)
    assert np.isfinite(fs["lidar_slope"]).any() and np.isfinite(fs["lidar_fp_slope"]).any()


def test_bad_meta_and_feature_names_raise():
    obs, meta, _ = analytic_frame(POSE, PLANE)
    with pytest.raises(ConfigError, match="tier"):
        extract_features(obs, {**meta, "tier": 4}, GRID)
    with pytest.raises(ConfigError, match="features"):
        extract_features(obs, meta, GRID, features=("slope",))
    with pytest.raises(ConfigError, match="feature set"):
        extract_features(obs, meta, GRID, feature_set="table3")
    with pytest.raises(ConfigError, match="active"):
        extract_features(obs, {k: v for k, v in meta.items() if k != "active"}, GRID)


def test_landsafe_features_on_a_textured_plane(tier3_landsafe):
    """A smooth textured 9 deg plane: footprint planes find the slope, no rocks, no shadow."""
    _, meta, fs = tier3_landsafe
    slope = fs["lidar_fp_slope"][np.isfinite(fs["lidar_fp_slope"])]
    assert slope.size > 500  # the 7.2 deg scan covers ~25 m of the 48 m grid
    assert np.degrees(np.abs(slope - np.radians(SLOPE))).max() < 0.01
    assert np.nanmax(fs["lidar_fp_roughness"]) < 0.01
    cam = fs.observed_by["camera"]
    for name in ("rock_height", "texture_gradient", "texture_spread", "shadow_fraction"):
        assert np.all(np.isnan(fs[name][~cam])) and np.all(np.isfinite(fs[name][cam])), name
    assert np.all(fs["shadow_fraction"][cam] == 0) and np.all(fs["rock_height"][cam] == 0)
    assert np.nanmax(fs["texture_spread"]) < 0.2  # 10 % sinusoidal texture + 1 % noise


def test_spacing_layers_are_range_times_angular_step(tier3_landsafe):
    """Onboard spacing estimates: range x pixel step; at nadir ~ altitude x step."""
    from landsafe.terrain.resolvability import sensor_spacing_m

    _, meta, fs = tier3_landsafe
    for sensor in ("camera", "lidar", "radar"):
        sp = fs.aux[f"spacing_{sensor}"]
        seen = fs.observed_by[sensor]
        assert np.all(np.isnan(sp[~seen])) and np.all(np.isfinite(sp[seen])), sensor
        nadir = sensor_spacing_m(sensor, meta["altitude"], meta["sensors"][sensor])
        assert np.nanmin(sp) == pytest.approx(nadir, rel=0.03), sensor
    assert np.nanmedian(fs.aux["spacing_lidar"]) == pytest.approx(0.25, rel=0.05)


def test_lidar_rotation_in_meta_is_applied():
    """A scan pointed 3 deg off the boresight (meta rotation) registers where it looked."""
    from landsafe.terrain.frames import rotation_matrix

    rot = rotation_matrix(pitch=np.radians(3.0))
    sensors = {**__import__("_features_helpers").SENSORS_META}
    sensors["lidar"] = {**sensors["lidar"], "rotation": rot.tolist()}
    pose = nadir_pose([0.0, 0.0, 201.0])
    scan_pose = pose.copy()
    scan_pose[:3, :3] = pose[:3, :3] @ rot
    obs, meta, _ = analytic_frame(pose, PLANE, sensors=sensors)
    from _features_helpers import plane_hits

    # the rendered scan: rays of the rotated scan frame
    rng, pts = plane_hits(scan_pose, (100, 100), 7.2, PLANE)
    obs["lidar_range"] = rng.astype(np.float32)
    fs = extract_features(obs, meta, GRID, features=("lidar_fp_slope",))
    seen = np.isfinite(fs["lidar_fp_slope"])
    assert seen.sum() > 500
    np.testing.assert_allclose(fs["lidar_fp_slope"][seen], np.radians(SLOPE), atol=1e-4)
    xc, _ = GRID.centers()
    assert np.mean(xc[seen]) == pytest.approx(np.mean(pts[..., 0]), abs=1.0)
    assert abs(np.mean(pts[..., 0])) > 5.0  # 3 deg at 200 m: ~10 m off the boresight
