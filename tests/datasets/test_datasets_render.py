"""A tiny dataset rendered for real (Mitsuba, LLVM): build, check, reload, determinism."""

import json

import numpy as np
import pytest

import landsafe.datasets as lds
from landsafe.datasets.build import build
from landsafe.datasets.plan import plan_samples
from landsafe.datasets.recipe import recipe_from_mapping

TINY = {
    "name": "tiny",
    "seed": 3,
    "splits": {"train": 1, "val": 0, "test": 0},
    "terrain": {"spec": {"extent_m": 3000.0, "rocks": {"field_size_m": 100.0}},
                "vary": {"rocks.abundance": [0.05, 0.15]}},
    "descent": {"altitudes_m": [9000.0, 2500.0, 300.0]},
    "rig": {"camera": {"shape": [64, 64]}},
    "grid": {"cells": 8},
}


def tree_bytes(root):
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def recipe():
    return recipe_from_mapping(TINY)


@pytest.fixture(scope="module")
def built(recipe, tmp_path_factory):
    out = tmp_path_factory.mktemp("real") / "a"
    report = build(recipe, out, workers=0, show_progress=False)
    assert not report.failed, report.failed
    return out


def test_real_build_checks_clean_and_covers_every_tier(built):
    rep = lds.check_dataset(built)
    assert rep.ok, rep.problems
    card = (built / "README.md").read_text()
    assert "Rendered by\nMitsuba 3 (landsafe.render.render_frame)" in card
    assert "--out <DIR>\n" in card  # the default renderer needs no --renderer to rebuild
    ds = lds.open(built)
    assert len(ds) == 3
    assert {s.tier for s in ds} == {1, 2, 3}
    for s in ds:
        m = s.meta
        assert m["tier"] == m["onboard"]["tier"] == s.tier
        assert set(m["active"]) == {1: {"radar"}, 2: {"radar", "camera"},
                                    3: {"radar", "camera", "lidar"}}[s.tier]
        # inactive sensors are all-NaN with valid = 0; the active ones have returns
        o = s.observation
        assert np.isfinite(o.radar_range).mean() > 0.5
        assert np.isfinite(o.camera).any() == ("camera" in m["active"])
        assert np.isfinite(o.lidar_range).any() == ("lidar" in m["active"])
        # radar range along the beam ~ altitude / cos(off-nadir) at the grid centre
        assert np.nanmedian(o.radar_range) == pytest.approx(m["altitude_m"], rel=0.1)
        assert s.labels.safe.shape == (8, 8) and s.labels.safe.dtype == bool
        assert s.grid.nx == 8 and s.grid.cell > 0
        assert m["truth"]["pose"] != m["onboard"]["nav_pose"]  # nav error is real
        assert "pose" not in m["onboard"]


def test_reload_gives_the_rendered_arrays(built, recipe):
    from landsafe.datasets.renderer import MitsubaRenderer

    ds = lds.open(built)
    task = [t for t in plan_samples(recipe) if t.tier == 3][0]
    direct = MitsubaRenderer(recipe).render(task)
    s = ds.where(lambda r: r["sample"] == task.sample_id)[0]
    o = s.observation
    np.testing.assert_array_equal(o.camera, direct.layers["camera"]["camera.Y"])
    np.testing.assert_array_equal(o.camera_counts, direct.layers["camera"]["camera.counts"])
    np.testing.assert_array_equal(o.lidar_range, direct.layers["lidar"]["lidar.range"])
    np.testing.assert_array_equal(o.lidar_intensity, direct.layers["lidar"]["lidar.intensity"])
    np.testing.assert_array_equal(o.radar_waveform,
                                  direct.layers["radar_waveform"]["radar.waveform"])
    np.testing.assert_array_equal(s.labels.safe, direct.layers["labels"]["labels.safe"])
    assert o.meta == json.loads(json.dumps(direct.meta["onboard"]))
    pts = s.truth["camera_points"]
    assert pts.shape == (64, 64, 3)
    np.testing.assert_array_equal(pts[..., 0], direct.layers["truth_camera"]["points.X"])
    # true hit points lie at the true range from the true sensor position
    pose = np.asarray(s.meta["truth"]["pose"])
    rng = np.linalg.norm(pts - pose[:3, 3], axis=-1)
    np.testing.assert_allclose(rng, s.truth["camera_true_range"], rtol=1e-4)
    # the labels are the terrain package's ground truth on the stored grid: terrain-fixed,
    # and pose-consistent (judged where the sensors looked, from the nav and true poses)
    from landsafe.terrain import LanderSpec, Terrain, TerrainSpec, ground_truth
    from landsafe.terrain.truth import pose_mapping

    terrain = Terrain(TerrainSpec.from_mapping(s.meta["terrain_spec"]),
                      seed=s.meta["seeds"]["terrain"]["seed"])
    lander = LanderSpec.from_mapping(s.meta["lander"])
    gt = ground_truth(terrain, s.grid, lander)
    np.testing.assert_array_equal(gt.safe, s.labels_terrain.safe)
    np.testing.assert_array_equal(gt.unsafe_fraction, s.labels_terrain.unsafe_fraction)
    observe = pose_mapping(o.meta["nav_pose"], pose, o.meta["altitude"], terrain.ground_height)
    gp = ground_truth(terrain, s.grid, lander, observe=observe)
    np.testing.assert_array_equal(gp.safe, s.labels.safe)
    np.testing.assert_array_equal(gp.unsafe_fraction, s.labels.unsafe_fraction)
    # tier 3 at 300 m: the 64-pixel camera (0.82 m pixels) resolves craters, not 1 m rocks;
    # the lidar scan (0.38 m spacing) resolves rocks, but only in its narrower 7.2 deg view
    lidar_only = s.labels.assessable_rock & ~s.labels.assessable_crater
    assert s.labels.assessable_crater.sum() > s.labels.assessable_rock.sum() > 0
    assert not lidar_only.any()


def test_same_seed_same_bytes_in_a_worker_process(built, recipe, tmp_path):
    again = tmp_path / "b"
    build(recipe, again, workers=1, show_progress=False)
    assert tree_bytes(again) == tree_bytes(built)


def test_another_seed_renders_other_noise(recipe):
    from landsafe.datasets.renderer import MitsubaRenderer

    t3 = [t for t in plan_samples(recipe) if t.tier == 1][0]  # radar only: cheap
    o3 = [t for t in plan_samples(recipe.with_seed(4)) if t.tier == 1][0]
    a = MitsubaRenderer(recipe).render(t3)
    b = MitsubaRenderer(recipe.with_seed(4)).render(o3)
    assert a.meta["seeds"]["terrain"] != b.meta["seeds"]["terrain"]
    assert not np.array_equal(a.layers["radar"]["radar.range"], b.layers["radar"]["radar.range"])
