"""The PyTorch view without torch: one item layout for every tier, checked against the samples.

The dataset is rendered for real (Mitsuba, tiny sensors), one descent over
tiers 1, 2, 3, 3: the renderer writes truth files only for the active
sensors, which is what broke ``default_collate`` before. The collate oracle
stacks every key with numpy, as the default collate does with tensors.
"""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from _torch_view_helpers import SENSORS, build_mixed, expected_arrays, sensor_of

import landsafe.datasets as lds
from landsafe.datasets.reader import open_sample
from landsafe.terrain.config import LandsafeError


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    return build_mixed(tmp_path_factory.mktemp("mixed") / "ds")


def _layout(item):
    return {k: (np.asarray(v).shape, np.asarray(v).dtype) for k, v in item.items() if k != "id"}


def _filled(a) -> bool:
    a = np.asarray(a)
    return bool(np.isnan(a).all()) if a.dtype.kind == "f" else not a.any()


def test_every_item_has_the_same_keys_shapes_and_dtypes_across_tiers(mixed):
    ds = lds.open(mixed)
    assert sorted(s.tier for s in ds) == [1, 2, 3, 3]
    view = ds.torch_view(truth=True)
    items = [view[i] for i in range(len(view))]
    layouts = [_layout(it) for it in items]
    assert all(lay == layouts[0] for lay in layouts)
    assert all(list(it) == view.keys for it in items)
    # the bug of the trial: truth keys of every sensor, at tier 1 too
    for s in SENSORS:
        assert {f"truth_{s}_points", f"truth_{s}_valid", f"active_{s}", f"valid_{s}"} <= set(
            items[0]), s
    assert {"truth_hazards_camera_rock", "truth_lidar_dropout", "radar_waveform",
            "radar_window_start", "truth_pose"} <= set(items[0])
    rig = ds[0].meta["rig"]
    assert layouts[0]["truth_camera_points"] == ((48, 48, 3), np.float32)
    assert layouts[0]["radar_waveform"] == ((5, 5, rig["radar"]["n_bins"]), np.float32)
    assert layouts[0]["camera_counts"][1] == np.int32
    for it in items:
        assert all(v is not None for v in it.values())
        assert all(isinstance(v, (np.ndarray, bool, int, float, str)) for v in it.values())
        assert isinstance(it["id"], str)
    assert view.spec == {k: v for k, v in layouts[0].items()}


def test_reading_through_the_view_never_imports_torch(mixed):
    code = ("import sys, landsafe.datasets as lds; v = lds.open(sys.argv[1]).torch_view("
            "truth=True); [v[i] for i in range(len(v))]; print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(mixed)], capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == "False"


def test_numpy_collate_fills_exactly_the_inactive_sensors(mixed):
    ds = lds.open(mixed)
    view = ds.torch_view(truth=True)
    items = [view[i] for i in range(len(view))]
    batch = {k: np.stack([np.asarray(it[k]) for it in items]) for k in view.keys if k != "id"}
    for i, s in enumerate(ds):
        active = set(s.meta["onboard"]["active"])
        assert {x: bool(batch[f"active_{x}"][i]) for x in SENSORS} == {
            x: x in active for x in SENSORS}
        exp = expected_arrays(s)
        for k, col in batch.items():
            got, sensor = col[i], sensor_of(k)
            if sensor is not None and sensor not in active:
                if k.startswith("active_"):
                    continue
                assert _filled(got), (s.id, k)
                # the files agree: an inactive sensor's stored arrays are empty too
                if k in exp:
                    assert _filled(exp[k]), (s.id, k)
            elif k in exp:
                assert got.shape == exp[k].shape, (s.id, k)
                np.testing.assert_array_equal(got, exp[k], err_msg=f"{s.id} {k}")
        assert batch["tier"][i] == s.tier
        np.testing.assert_array_equal(batch["nav_pose"][i], s.meta["onboard"]["nav_pose"])
        np.testing.assert_array_equal(batch["truth_pose"][i], s.meta["truth"]["pose"])
        assert batch["altitude"][i] == s.meta["onboard"]["altitude"]
        g = s.meta["grid"]
        np.testing.assert_array_equal(batch["grid"][i], [g["x0"], g["y0"], g["cell"]])
    # every key of an active sensor came from the sample itself
    tier3 = [i for i, s in enumerate(ds) if s.tier == 3][0]
    own = expected_arrays(ds[tier3])
    missing = [k for k in view.keys if k not in own and sensor_of(k) is not None
               and not k.startswith("active_")]
    assert missing == []


def test_the_waveform_is_the_samples_radar_waveform(mixed):
    ds = lds.open(mixed)
    view = ds.torch_view()
    for i, s in enumerate(ds):
        o = s.observation
        assert o.radar_waveform.shape == (5, 5, 48)
        np.testing.assert_array_equal(view[i]["radar_waveform"], o.radar_waveform)
        np.testing.assert_array_equal(view[i]["radar_window_start"], o.radar_window_start)
        assert np.isfinite(view[i]["radar_waveform"]).all()  # radar is active in every tier


def test_sensor_selection_and_its_errors(mixed):
    ds = lds.open(mixed)
    full = ds.torch_view(truth=True)
    view = ds.torch_view(truth=True, sensors=("camera", "lidar"))
    item = view[0]
    assert set(item) == {k for k in full.keys if sensor_of(k) != "radar"}
    assert not any("radar" in k for k in item)
    assert {"labels_safe", "tier", "truth_pose", "truth_camera_points"} <= set(item)
    only = ds.torch_view(sensors="lidar")[2]
    assert {sensor_of(k) for k in only} == {None, "lidar"}
    with pytest.raises(LandsafeError, match="'sonar': unknown sensor.*camera, lidar, radar"):
        ds.torch_view(sensors=("camera", "sonar"))
    with pytest.raises(LandsafeError, match="'labels_fixed'"):
        ds.torch_view(labels=("labels_fixed",))
    pose_only = ds.torch_view(labels=("labels",))[0]
    assert "labels_safe" in pose_only and not any(k.startswith("labels_terrain") for k in pose_only)


def test_the_transform_runs_last_on_the_filled_item(mixed):
    ds = lds.open(mixed)
    seen = []

    def transform(item):
        seen.append(sorted(item))
        out = {k: v for k, v in item.items() if not k.startswith("labels_terrain")}
        out["camera"] = np.nan_to_num(item["camera"], nan=-1.0)
        return out

    view = ds.torch_view(truth=True, transform=transform)
    tier1 = [i for i, s in enumerate(ds) if s.tier == 1][0]
    item = view[tier1]
    assert seen == [sorted(ds.torch_view(truth=True).keys)]  # it saw every key, filled
    assert (item["camera"] == -1.0).all()  # the camera is inactive at tier 1: NaN before
    assert not any(k.startswith("labels_terrain") for k in item)
    with pytest.raises(LandsafeError, match="transform"):
        ds.torch_view(transform="normalise")


def test_every_view_of_a_dataset_has_the_same_keys(mixed):
    ds = lds.open(mixed)
    keys = ds.torch_view(truth=True).keys
    assert ds.tier(1).torch_view(truth=True).keys == keys
    assert ds.tier(1).torch_view(truth=True)[0]["truth_lidar_points"].shape == (12, 12, 3)
    assert ds[1:2].torch_view(truth=True).keys == keys
    # alone, a tier-1 sample knows only its own truth files; its other keys are the dataset's
    lone = open_sample(ds.tier(1)[0].path).as_dict(truth=True)
    assert "truth_camera_points" not in lone and "truth_radar_points" in lone
    assert set(lone) <= set(keys)
    assert {k for k in keys if not k.startswith("truth_")} <= set(lone)


def test_a_sample_with_an_unknown_channel_is_named(mixed, tmp_path):
    dst = tmp_path / "ds"
    shutil.copytree(mixed, dst)
    ds = lds.open(dst)
    s = ds[3]  # the second tier-3 frame: not one the template is derived from
    assert s.id not in ds.item_template.source
    meta = json.loads((s.path / "meta.json").read_text())
    meta["layers"]["lidar"]["channels"]["lidar.extra"] = meta["layers"]["lidar"]["channels"][
        "lidar.range"]
    (s.path / "meta.json").write_text(json.dumps(meta))
    view = lds.open(dst).torch_view()
    view[0]
    with pytest.raises(LandsafeError, match=r"lidar\.exr has channels lidar\.extra"):
        view[3]


def test_the_loader_bench_runs_without_torch(mixed, monkeypatch):
    from landsafe.datasets.loader_bench import loader_throughput

    monkeypatch.setitem(sys.modules, "torch", None)  # `import torch` raises ImportError
    res = loader_throughput(mixed, repeats=1)
    assert res["torch"] == "torch not installed"
    assert res["samples"] == 4 and res["tiers"] == {"1": 1, "2": 1, "3": 2}
    assert res["numpy_sps"] > 0 and res["numpy_truth_sps"] > 0
    assert not any(k.startswith("dataloader") for k in res)
    json.dumps(res)  # what `landsafe bench` writes
