"""Both label sets (pose-consistent ``labels``, terrain-fixed ``labels_terrain``) go to disk
and come back through the reader, with the fractions and assessable masks of the truth."""

from types import SimpleNamespace

import numpy as np

from landsafe.datasets.plan import plan_samples
from landsafe.datasets.reader import open_sample
from landsafe.datasets.recipe import recipe_from_mapping
from landsafe.datasets.renderer import assemble_sample, frame_labels, sample_identity
from landsafe.datasets.writer import commit_sample, encode_sample
from landsafe.terrain import AnalyticTerrain, LanderSpec, Rock, SafetyGrid, ground_truth
from landsafe.terrain.frames import nadir_pose

H = 150.0
META_SENSORS = {"camera": {"shape": [256, 256], "fov_deg": 10.0},
                "lidar": {"shape": [100, 100], "fov_deg": 66.0, "scan_fov_deg": 7.2},
                "radar": {"shape": [10, 10], "fov_deg": 24.0}}


def _frame():
    rocks = [Rock(x=0.6, y=-1.1, diameter=1.2, height=0.7), Rock(x=-4.0, y=3.0, diameter=1.6,
                                                                 height=0.9)]
    terrain = AnalyticTerrain(z0=-1.0, rocks=rocks)
    true = nadir_pose([0.0, 0.0, H - 1.0])
    nav = nadir_pose([1.5, 0.75, H - 1.0])
    meta = {"altitude": H, "tier": 3, "active": ["camera", "lidar"], "nav_pose": nav.tolist(),
            "sensors": META_SENSORS}
    return terrain, true, meta


def test_frame_labels_are_pose_consistent_and_terrain_fixed():
    terrain, true, meta = _frame()
    grid = SafetyGrid(-8.0, -8.0, 1.0, 16, 16)
    lander = LanderSpec()
    labels, fixed = frame_labels(terrain, grid, lander, meta, true, H)
    shifted = ground_truth(terrain, SafetyGrid(-9.5, -8.75, 1.0, 16, 16), lander)
    np.testing.assert_array_equal(labels.safe, shifted.safe)
    np.testing.assert_array_equal(fixed.safe, ground_truth(terrain, grid, lander).safe)
    assert (labels.safe != fixed.safe).any()
    # camera 0.1 m and lidar scan 0.07 m spacing at 150 m: every cause resolvable; the lidar
    # scan (7.2 deg: 18.9 m across) sees the middle of the 16 m grid's reach, not its edge
    assert labels.assessable.any() and not labels.assessable.all()
    np.testing.assert_array_equal(labels.assessable, labels.assessable_slope
                                  & labels.assessable_rock & labels.assessable_crater
                                  & labels.assessable_roughness)


def _sample_data():
    """One tier-3 sample with both label sets: (task, data, labels, labels_terrain)."""
    terrain, true, meta = _frame()
    grid = SafetyGrid(-8.0, -8.0, 1.0, 16, 16)
    labels, fixed = frame_labels(terrain, grid, LanderSpec(), meta, true, H)
    recipe = recipe_from_mapping({"name": "labels", "seed": 1,
                                  "splits": {"train": 1, "val": 0, "test": 0},
                                  "descent": {"altitudes_m": [H]}, "grid": {"cells": 16}})
    task = plan_samples(recipe)[0]
    obs = SimpleNamespace(camera=np.zeros((4, 4), np.float32), meta=meta, truth={})
    data = assemble_sample(sample_identity(task, recipe), observation=obs, labels=labels,
                           labels_terrain=fixed, grid=grid.to_dict(), extra_meta={})
    return task, data, labels, fixed


def test_the_sample_stores_both_label_sets_and_the_reader_reads_them(tmp_path):
    _, data, labels, fixed = _sample_data()
    commit_sample(tmp_path, "s0", encode_sample(data))
    s = open_sample(tmp_path / "s0")
    for stored, made in ((s.labels, labels), (s.labels_terrain, fixed)):
        got = stored.as_dict()
        assert set(got) == set(made.arrays())
        for k, a in made.arrays().items():
            assert got[k].dtype == a.dtype and got[k].shape == (16, 16), k
            np.testing.assert_array_equal(got[k], a, err_msg=k)
    assert s.labels.fraction_se.max() == 0 and s.labels.unsafe_fraction.max() > 0
    assert s.meta["summary"]["safe_fraction"] == round(float(labels.safe.mean()), 6)
    assert s.meta["summary"]["unsafe_area"] == round(float(labels.unsafe_fraction.mean()), 6)


def test_check_reads_both_label_sets_against_the_grid(tmp_path):
    import hashlib
    import json

    from landsafe.datasets.check import check_sample
    from landsafe.datasets.writer import _sums_text

    task, data, _, _ = _sample_data()
    folder = tmp_path / "samples" / "train" / task.sample_id
    commit_sample(folder.parent, task.sample_id, encode_sample(data))
    def line():  # the manifest line, signed like the writer signs it
        files = {p.name: p.read_bytes() for p in folder.iterdir() if p.name != "SHA256SUMS"}
        (folder / "SHA256SUMS").write_text(_sums_text(files))
        return {"sample": task.sample_id, "path": f"samples/train/{task.sample_id}",
                "sha256": hashlib.sha256((folder / "SHA256SUMS").read_bytes()).hexdigest()}

    assert [p for p in check_sample(tmp_path, line()) if "is not the grid's" in p] == []
    m = json.loads((folder / "meta.json").read_text())
    m["grid"]["ny"] = 8  # the stored label sets no longer match the grid
    (folder / "meta.json").write_text(json.dumps(m))
    problems = check_sample(tmp_path, line())
    assert any("labels_terrain.exr" in p and "is not the grid's" in p for p in problems)
    assert any("labels.exr" in p and "is not the grid's" in p for p in problems)
