"""Acceptance on small Mitsuba renders: detectors, registration, features (issue 5)."""

import numpy as np
import pytest
from _features_helpers import rendered

from landsafe.datasets.evaluation.truth_scores import score_craters, score_rocks
from landsafe.fusion import detect_craters, detect_rocks, extract_features
from landsafe.fusion.camera_features import sun_azimuth_in_image
from landsafe.fusion.registration import register_camera, register_range, sensor_geometry
from landsafe.render import frame_grid


def _camera_args(obs):
    meta = obs.meta
    pose = np.asarray(meta["nav_pose"])
    cam = meta["sensors"]["camera"]
    az = sun_azimuth_in_image(meta["sun"]["direction"], pose)
    pitch = 2 * np.tan(np.radians(cam["fov_deg"]) / 2) / cam["shape"][1]
    gsd = float(meta["altitude"]) * pitch
    return az, np.radians(meta["sun"]["elevation_deg"]), gsd


def test_crater_recall_on_a_rendered_frame():
    terrain, frame, obs = rendered("craters")
    az, el, gsd = _camera_args(obs)
    found = detect_craters(obs.camera, az, el, gsd)
    cam = obs.meta["sensors"]["camera"]
    score = score_craters(found, terrain.catalogue.craters, pose=obs.truth["pose"],
                          shape=tuple(cam["shape"]), fov_deg=cam["fov_deg"],
                          min_diameter_px=10.0)
    assert score["n_true"] >= 7
    assert score["recall"] >= 0.8
    assert score["precision"] >= 0.8
    assert score["radius_error_median"] < 0.15


def test_rock_heights_from_rendered_shadows_within_15_percent():
    terrain, frame, obs = rendered("rocks")
    az, el, gsd = _camera_args(obs)
    found = detect_rocks(obs.camera, az, el, gsd)
    cam = obs.meta["sensors"]["camera"]
    rocks = terrain.catalogue.rocks
    score = score_rocks(found, rocks, pose=obs.truth["pose"], shape=tuple(cam["shape"]),
                        fov_deg=cam["fov_deg"], min_diameter_px=4.0)
    assert score["recall"] == 1.0
    for i, j in score["matches"]:
        rel = (found[i].height - rocks[j].height) / rocks[j].height
        assert abs(rel) <= 0.15, (rocks[j], found[i])


def test_registration_of_a_rendered_plane_within_one_cell():
    terrain, frame, obs = rendered("plane")
    meta = obs.meta
    grid = frame_grid(meta, 64)
    lidar = register_range(obs.lidar_range, sensor_geometry(meta, "lidar"))
    radar = register_range(obs.radar_range, sensor_geometry(meta, "radar"))
    cam_pts, _, src = register_camera(meta, lidar, radar)
    # camera rays inside the 7.2 deg lidar scan take the lidar range, the rest the radar's
    cam, li = meta["sensors"]["camera"], meta["sensors"]["lidar"]
    inside = (np.tan(np.radians(li["fov_deg"]) / 2) / np.tan(np.radians(cam["fov_deg"]) / 2)) ** 2
    assert np.mean(src == 2) == pytest.approx(inside, abs=0.03)
    assert np.mean(src >= 1) > 0.99
    for name, pts in (("camera", cam_pts), ("lidar", lidar.points), ("radar", radar.points)):
        true = obs.truth[f"{name}_points"]
        ok = np.isfinite(pts).all(-1) & np.isfinite(true).all(-1)
        assert ok.mean() > 0.9, name
        j, i = grid.cell_of(pts[ok][:, 0], pts[ok][:, 1])
        jt, it = grid.cell_of(true[ok][:, 0], true[ok][:, 1])
        assert np.max(np.abs(j - jt)) <= 1 and np.max(np.abs(i - it)) <= 1, name
        assert np.mean((j == jt) & (i == it)) > 0.9, name


def test_rendered_plane_features_and_inactive_sensor():
    terrain, frame, obs = rendered("plane")
    meta = obs.meta
    grid = frame_grid(meta, 32)
    fs = extract_features(obs, meta, grid, feature_set="paper")
    for name in ("radar_slope", "lidar_slope"):
        v = fs[name][np.isfinite(fs[name])]
        assert v.size > 0.5 * grid.nx * grid.ny
        assert np.degrees(np.abs(np.median(v) - np.radians(6.0))) < 0.5, name
    assert np.nanmedian(fs["lidar_roughness"]) < 0.1
    assert np.all(fs["rocks"][fs.observed_by["camera"]] == 0)
    off = {**meta, "active": ["radar", "camera"]}
    fs2 = extract_features(obs, off, grid, feature_set="paper")
    assert np.all(np.isnan(fs2["lidar_slope"])) and np.all(np.isnan(fs2["lidar_roughness"]))
    assert np.isfinite(fs2["camera_roughness"]).any()  # the camera now rests on the radar
    assert fs2.info["camera_source_radar"] > 0.99


def test_tier2_crater_feature_marks_crater_cells():
    terrain, frame, obs = rendered("craters")
    meta = {**obs.meta, "tier": 2, "active": ["radar", "camera"]}
    grid = frame_grid(meta, 64)
    fs = extract_features(obs, meta, grid, feature_set="paper",
                          hazard_margin_m=0.0)  # Eq. 4 literally
    f4 = fs["craters"]
    assert set(np.unique(f4[np.isfinite(f4)])) <= {0.0, 1.0}
    big = [c for c in terrain.catalogue.craters if c.diameter >= 2.5]
    j, i = grid.cell_of(np.array([c.x for c in big]), np.array([c.y for c in big]))
    inside = (j >= 0) & (j < grid.ny) & (i >= 0) & (i < grid.nx)
    assert np.mean(f4[j[inside], i[inside]] == 1) >= 0.8
    # cells more than a crater diameter from every crater are 0
    xc, yc = grid.centers()
    far = np.ones(grid.shape, bool)
    for c in terrain.catalogue.craters:
        far &= np.hypot(xc - c.x, yc - c.y) > c.diameter
    assert np.nanmean(f4[far]) < 0.02


def test_tier3_rock_feature_marks_tall_rocks_only():
    terrain, frame, obs = rendered("rocks")
    grid = frame_grid(obs.meta, 32)
    fs = extract_features(obs, obs.meta, grid, feature_set="paper", rock_height_limit_m=0.5,
                          hazard_margin_m=0.0)
    f5 = fs["rocks"]
    rocks = terrain.catalogue.rocks
    j, i = grid.cell_of(np.array([r.x for r in rocks]), np.array([r.y for r in rocks]))
    for r, jj, ii in zip(rocks, j, i, strict=True):
        if r.height > 0.55:
            assert f5[jj, ii] == 1, r
        elif r.height < 0.4:
            assert f5[jj, ii] == 0, r
    assert np.nanmax(fs.aux["rock_height_cell"]) == pytest.approx(max(r.height for r in rocks),
                                                             rel=0.15)


@pytest.mark.parametrize("name", ["rocks", "craters"])
def test_footprint_margin_marks_the_cells_ground_truth_calls_unsafe(name):
    """With the lander's footprint radius as margin (the default), f5 / f4 cover the
    cells that ``ground_truth`` marks unsafe for that hazard (rock / crater centre
    within R_f + D/2); the literal Eq. 4-5 maps (margin 0) miss most of them."""
    from landsafe.terrain import LanderSpec, ground_truth

    terrain, frame, obs = rendered(name)
    lander = LanderSpec(footprint_diameter_m=2.0 if name == "rocks" else 4.0,
                        max_rock_height_m=0.5,
                        min_crater_depth_m=0.5)
    tier, feat, hazard = (3, "rocks", "rock") if name == "rocks" else (2, "craters", "crater")
    meta = {**obs.meta, "tier": tier,
            "active": ["radar", "camera", "lidar"] if tier == 3 else ["radar", "camera"]}
    grid = frame_grid(meta, 32 if name == "rocks" else 64)
    truth = getattr(ground_truth(terrain, grid, lander), hazard)
    wide = extract_features(obs, meta, grid, lander=lander, feature_set="paper")[feat]
    bare = extract_features(obs, meta, grid, lander=lander, feature_set="paper",
                            hazard_margin_m=0.0)[feat]
    seen = np.isfinite(wide) & truth
    assert seen.sum() >= 10
    recall_wide = np.mean(wide[seen] == 1)
    recall_bare = np.mean(bare[seen] == 1)
    assert recall_wide >= 0.8 > recall_bare + 0.2
    precision = np.mean(truth[np.isfinite(wide) & (wide == 1)])
    assert precision >= 0.6
    assert np.all(wide[bare == 1] == 1)  # the margin only adds cells


def test_rendered_rock_height_follows_the_truths_reach_rule():
    """rock_height (detected rocks, footprint rule) against ground_truth's rock heights."""
    from landsafe.terrain import LanderSpec, ground_truth

    terrain, frame, obs = rendered("rocks")
    lander = LanderSpec(footprint_diameter_m=2.0, max_rock_height_m=0.5)
    grid = frame_grid(obs.meta, 32)
    fs = extract_features(obs, obs.meta, grid, lander=lander)
    rh = fs["rock_height"]
    seen = fs.observed_by["camera"]
    assert np.isfinite(rh[seen]).all() and np.isnan(rh[~seen]).all()
    truth = ground_truth(terrain, grid, lander).rock_height_m
    tall = seen & (truth > 0.3)
    assert tall.sum() >= 20
    assert np.all(rh[tall] >= 0.75 * truth[tall])  # every reached cell sees its rock
    # cells out of reach of every rock (with a cell and 0.5 m to spare) read 0
    xc, yc = grid.centers()
    far = seen.copy()
    for r in terrain.catalogue.rocks:
        far &= np.hypot(xc - r.x, yc - r.y) > 1.0 + r.diameter / 2 + grid.cell + 0.5
    assert far.sum() >= 100 and np.all(rh[far] == 0)
    # from the centre only the reach is shorter: a subset of the cells, same heights
    centre = extract_features(obs, obs.meta, grid, lander=lander, rock_position="centre")
    c = centre["rock_height"]
    assert np.all(c[seen] <= rh[seen]) and (c[seen] > 0).sum() < (rh[seen] > 0).sum()
