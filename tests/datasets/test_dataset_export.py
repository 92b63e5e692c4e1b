"""Streaming export (WebDataset shards) and the per-cell table, on a tiny dataset rendered
for real: read back with the webdataset library, Hugging Face ``datasets``, pyarrow,
pandas and OpenImageIO, and compared with the reader and the onboard extraction."""

import hashlib
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
import textwrap

import numpy as np
import pytest

import landsafe.datasets as lds
from landsafe.datasets.build import build
from landsafe.datasets.conventions import CONVENTIONS, SCHEMA_VERSION
from landsafe.datasets.export import export_webdataset
from landsafe.datasets.layers import SENSOR_LAYERS
from landsafe.datasets.recipe import recipe_from_mapping
from landsafe.datasets.table import LABEL_FLOATS, cell_table, write_cell_table
from landsafe.terrain.frames import project_points

# two terrains (train, val), one frame per tier: every tier, truth of 1-3 sensors, small
TINY = {
    "name": "tiny-export",
    "seed": 5,
    "splits": {"train": 1, "val": 1, "test": 0},
    "terrain": {"spec": {"extent_m": 3000.0, "rocks": {"field_size_m": 100.0}}},
    "descent": {"altitudes_m": [9000.0, 2500.0, 300.0]},
    "rig": {"camera": {"shape": [64, 64]}, "lidar": {"shape": [32, 32]}},
    "grid": {"cells": 8},
}
_ATTRS = {attr for _, attr, _, _ in SENSOR_LAYERS}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "ds"
    report = build(recipe_from_mapping(TINY), out, workers=0, show_progress=False)
    assert not report.failed, report.failed
    return out


@pytest.fixture(scope="module")
def with_png(built, tmp_path_factory):
    """A copy whose camera-active samples carry a 16-bit ``camera.png`` of the counts."""
    from PIL import Image

    out = tmp_path_factory.mktemp("png") / "ds"
    shutil.copytree(built, out)
    for s in lds.open(out):
        if "camera" in s.meta["active"]:
            Image.fromarray(s.observation.camera_counts.astype(np.uint16)).save(
                s.path / "camera.png")
    return out


@pytest.fixture(scope="module")
def shards(with_png, tmp_path_factory):
    out = tmp_path_factory.mktemp("shards") / "wds"
    index = export_webdataset(with_png, out, shard_size=2, truth=True, show_progress=False)
    return out, index


def expected(sample, name, spec):
    """``_expected``, unsigned integers widened to the signed type the index declares (the
    PyTorch view's rule: torch has no uint16 / uint32), values unchanged."""
    want = np.asarray(_expected(sample, name, spec))
    dt = np.dtype(spec["dtype"])
    if want.dtype.kind == "u" and dt.kind == "i" and dt.itemsize > want.dtype.itemsize:
        return want.astype(dt)
    return want


def _expected(sample, name, spec):
    """The array the reader gives for field ``name`` (a fill where the sample lacks it)."""
    o = sample.observation
    if name in _ATTRS:  # a channel the sensor file lacks (counts of an inactive camera): 0 / NaN
        value = getattr(o, name)
        if value is None:
            kind = np.dtype(spec["dtype"]).kind
            return np.full(spec["shape"], np.nan if kind == "f" else 0, spec["dtype"])
        return value
    if name.startswith("valid_"):
        return sample.layer(name[6:])[f"{name[6:]}.valid"]
    if name.startswith("labels_terrain_"):
        return getattr(sample.labels_terrain, name[len("labels_terrain_"):])
    if name.startswith("labels_"):
        return getattr(sample.labels, name[len("labels_"):])
    if name == "nav_pose":
        return np.asarray(o.meta["nav_pose"], np.float64)
    if name == "sun_direction":
        return np.asarray(o.meta["sun"]["direction"], np.float64)
    if name == "angular_rate":
        return np.asarray(o.meta["angular_rate"], np.float64)
    if name == "grid":
        g = sample.meta["grid"]
        return np.array([g["x0"], g["y0"], g["cell"]], np.float64)
    if name == "truth_pose":
        return np.asarray(sample.meta["truth"]["pose"], np.float64)
    assert name.startswith("truth_"), name
    t, rest = sample.truth, name[len("truth_"):]
    if rest.startswith("hazards_"):
        _, sensor, kind = rest.split("_", 2)
        value = t.get("hazards", {}).get(sensor, {}).get(kind)
    else:
        value = t.get(rest)
    if value is not None:
        return value
    sensor = rest.split("_")[1] if rest.startswith("hazards_") else rest.split("_")[0]
    if spec["dtype"] == "bool":  # a missing truth valid mask means all valid, if that truth is
        return np.full(spec["shape"], rest.endswith("_valid")
                       and f"truth_{sensor}" in sample.layer_names)
    assert spec["dtype"].startswith("float"), (name, spec)
    return np.full(spec["shape"], np.nan, spec["dtype"])


def arrays_of(index):
    return {n: f for n, f in index["fields"].items() if f["group"] not in ("image", "record")}


# -- WebDataset shards -----------------------------------------------------------------

def test_index_lists_every_sample_and_describes_the_files(shards, with_png):
    out, index = shards
    on_disk = json.loads((out / "shards.json").read_text())
    assert on_disk == json.loads(json.dumps(index))
    ds = lds.open(with_png)
    first = ds[0].meta
    assert index["schema_version"] == SCHEMA_VERSION
    assert index["conventions"] == json.loads(json.dumps(CONVENTIONS))
    assert (index["recipe"], index["recipe_hash"]) == (first["recipe"], first["recipe_hash"])
    assert set(index["splits"]) == {"train", "val"}
    for split, part in index["splits"].items():
        ids = [s.id for s in ds.split(split)]
        assert part["count"] == len(ids) == 3
        assert [sh["file"] for sh in part["shards"]] == [f"tiny-export-{split}-000000.tar",
                                                         f"tiny-export-{split}-000001.tar"]
        assert [i for sh in part["shards"] for i in sh["samples"]] == ids
        assert [sh["count"] for sh in part["shards"]] == [2, 1]
        for sh in part["shards"]:
            assert sh["sha256"] == hashlib.sha256((out / sh["file"]).read_bytes()).hexdigest()
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["shards.json", *(sh["file"] for p in index["splits"].values() for sh in p["shards"])])
    f = index["fields"]
    radar = first["onboard"]["sensors"]["radar"]
    assert f["radar_waveform"]["shape"] == [*radar["shape"], radar["n_bins"]]
    assert f["camera"] == {"dtype": "float32", "shape": [64, 64], "group": "onboard",
                           "sensor": "camera",
                           "units": CONVENTIONS["units"]["camera.Y"]}
    assert f["labels_slope_deg"]["units"].startswith("deg")
    assert f["camera.png"]["dtype"] == "png"


def test_tars_are_plain_sorted_and_contiguous(shards):
    out, index = shards
    for part in index["splits"].values():
        for sh in part["shards"]:
            with tarfile.open(out / sh["file"]) as tar:
                members = tar.getmembers()
            names = [m.name for m in members]
            assert names == sorted(names)
            assert all(m.isfile() and m.mtime == 0 and m.uid == m.gid == 0 and m.uname == ""
                       and m.mode == 0o644 for m in members)
            keys = [n.split(".", 1)[0] for n in names]
            assert list(dict.fromkeys(keys)) == sh["samples"]  # each sample's members together
            per = {k: sorted(n.split(".", 1)[1] for n in names if n.startswith(k + "."))
                   for k in sh["samples"]}
            fields = sorted([*(f"{n}.npy" for n in arrays_of(index)), "camera.png", "json",
                             "meta.txt"])
            assert all(v == fields for v in per.values())


def test_webdataset_library_reads_every_field_bit_exact(shards, with_png):
    import webdataset as wds
    from PIL import Image

    out, index = shards
    ds = lds.open(with_png)
    by_id = {s.id: s for s in ds}
    urls = [str(out / sh["file"]) for p in index["splits"].values() for sh in p["shards"]]
    seen = []
    # .decode() with no image handler: webdataset's own would convert to 8 bits; PNG bytes stay
    for item in wds.WebDataset(urls, shardshuffle=False).decode():
        s = by_id[item["__key__"]]
        seen.append(s.id)
        for name, spec in arrays_of(index).items():
            got = item[f"{name}.npy"]
            want = np.asarray(expected(s, name, spec))
            assert got.dtype == np.dtype(spec["dtype"]) == want.dtype, name
            assert list(got.shape) == spec["shape"], name
            np.testing.assert_array_equal(got, want, err_msg=f"{s.id} {name}")
        assert item["meta.txt"] == (s.path / "meta.json").read_text("utf-8")
        rec = item["json"]
        assert (rec["sample"], rec["split"], rec["tier"], rec["active"], rec["grid"]) == (
            s.id, s.split, s.tier, s.meta["active"], s.meta["grid"])
        png = np.asarray(Image.open(io.BytesIO(item["camera.png"])))
        assert png.shape == (64, 64) and png.dtype == np.uint16
        if "camera" in s.meta["active"]:
            np.testing.assert_array_equal(png, np.asarray(Image.open(s.path / "camera.png")))
            np.testing.assert_array_equal(png, s.observation.camera_counts)
        else:  # no camera.png in the folder: the stand-in is all zero, same size
            assert not (s.path / "camera.png").exists() and not png.any()
    assert sorted(seen) == sorted(by_id)
    # the truth of inactive sensors is NaN-filled: the tier-1 frame has no camera truth
    t1 = next(s for s in ds if s.tier == 1)
    assert "truth_camera" not in t1.layer_names and "truth_camera_points" in index["fields"]


HF_READ = textwrap.dedent("""
    import json, socket, sys
    import numpy as np

    def no_network(*args, **kwargs):
        raise OSError("network access in an offline test")
    socket.socket.connect = no_network
    socket.create_connection = no_network

    import datasets
    files, cache, out, fields = sys.argv[1:5]
    spec = json.loads(open(fields).read())
    d = datasets.load_dataset("webdataset", data_files={"train": json.loads(files)},
                              split="train", cache_dir=cache)
    arrays, records = {}, {}
    for row in d:
        k = row["__key__"]
        for name, value in row.items():
            if name.endswith(".npy"):
                arrays[k + "/" + name] = np.asarray(value, dtype=spec[name[:-4]]["dtype"])
            elif name.endswith(".png"):
                arrays[k + "/" + name] = np.asarray(value)
        records[k] = {"json": row["json"], "meta": row["meta.txt"], "columns": sorted(row)}
    np.savez(out, **arrays)
    open(out + ".json", "w").write(json.dumps(records))
""")


def test_hugging_face_datasets_loads_the_shards_offline(shards, with_png, tmp_path):
    out, index = shards
    ds = lds.open(with_png)
    train = [str(out / sh["file"]) for sh in index["splits"]["train"]["shards"]]
    script = tmp_path / "hf_read.py"
    script.write_text(HF_READ)
    fields = tmp_path / "fields.json"
    fields.write_text(json.dumps(index["fields"]))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("HF_", "PYTHONPATH"))}
    env.update(HF_DATASETS_OFFLINE="1", HF_HUB_OFFLINE="1", HF_HOME=str(tmp_path / "hf"),
               HF_DATASETS_CACHE=str(tmp_path / "hf" / "datasets"))
    res = subprocess.run([sys.executable, str(script), json.dumps(train), str(tmp_path / "cache"),
                          str(tmp_path / "hf.npz"), str(fields)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    got = np.load(tmp_path / "hf.npz")
    records = json.loads((tmp_path / "hf.npz.json").read_text())
    train_ids = [s.id for s in ds.split("train")]
    assert sorted(records) == sorted(train_ids)
    columns = sorted(["__key__", "__url__", "json", "meta.txt", "camera.png",
                      *(f"{n}.npy" for n in arrays_of(index))])
    for s in ds.split("train"):
        assert records[s.id]["columns"] == columns
        assert records[s.id]["meta"] == (s.path / "meta.json").read_text("utf-8")
        assert records[s.id]["json"]["tier"] == s.tier
        for name, spec in arrays_of(index).items():
            a = got[f"{s.id}/{name}.npy"]
            want = np.asarray(expected(s, name, spec))
            assert a.dtype == want.dtype and a.shape == want.shape, name
            np.testing.assert_array_equal(a, want, err_msg=f"{s.id} {name}")
        png = got[f"{s.id}/camera.png"]
        cam = s.observation.camera_counts if "camera" in s.meta["active"] else 0
        np.testing.assert_array_equal(png.astype(np.int64), np.broadcast_to(cam, (64, 64)))


def test_same_dataset_exports_the_same_bytes_and_reexport_drops_stale_shards(built, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    export_webdataset(built, a, shard_size=2, show_progress=False)
    export_webdataset(built, b, shard_size=2, show_progress=False)
    files = sorted(p.name for p in a.iterdir())
    assert files == sorted(p.name for p in b.iterdir()) and len(files) == 5
    for name in files:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # one split, bigger shards, into the same folder: the old shards go, the index says so
    (a / "notes.txt").write_text("mine")
    index = export_webdataset(built, a, shard_size=8, split="val", show_progress=False)
    assert sorted(p.name for p in a.iterdir()) == ["notes.txt", "shards.json",
                                                   "tiny-export-val-000000.tar"]
    assert list(index["splits"]) == ["val"] and not index["truth"]
    assert not any(n.startswith("truth_") for n in index["fields"])


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "landsafe.datasets.cli", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("case", ["not-a-dataset", "out-is-a-file", "unknown-format",
                                  "unknown-split", "table-suffix"])
def test_bad_export_and_table_input_is_one_line_exit_2(case, built, tmp_path):
    (tmp_path / "file").write_text("x")
    argv = {
        "not-a-dataset": ["dataset", "export", str(tmp_path), "--out", str(tmp_path / "o")],
        "out-is-a-file": ["dataset", "export", str(built), "--out", str(tmp_path / "file")],
        "unknown-format": ["dataset", "export", str(built), "--format", "hdf5",
                           "--out", str(tmp_path / "o")],
        "unknown-split": ["dataset", "export", str(built), "--split", "test",
                          "--out", str(tmp_path / "o")],
        "table-suffix": ["dataset", "table", str(built), "--out", str(tmp_path / "c.xlsx")],
    }[case]
    res = _cli(*argv)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert lines[0].startswith("landsafe: error:")
    assert {"not-a-dataset": "not a dataset", "out-is-a-file": "is a file",
            "unknown-format": "invalid choice: 'hdf5'", "unknown-split": "--split test",
            "table-suffix": ".parquet, .csv or .npz"}[case] in lines[0]
    assert not (tmp_path / "o").exists()


# -- the per-cell table ------------------------------------------------------------------

@pytest.fixture(scope="module")
def table(built, tmp_path_factory):
    import pyarrow.parquet as pq

    path = tmp_path_factory.mktemp("table") / "cells.parquet"
    n = write_cell_table(built, path)
    return path, n, pq.read_table(path)


def _oiio_channels(path):
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    try:
        names = inp.spec().channelnames
        pixels = inp.read_image(format="float")
    finally:
        inp.close()
    return {c: pixels[..., k] for k, c in enumerate(names)}


def test_table_columns_dtypes_and_continuous_truths_equal_labels_exr(table, built):
    path, n, t = table
    ds = lds.open(built)
    assert n == t.num_rows == 6 * 64
    types = {f.name: str(f.type) for f in t.schema}
    for k in ("safe", "slope", "rock", "crater", "roughness", "assessable", "assessable_rock",
              "observed", "observed_lidar", "labels_terrain_safe", "feat_paper_observed"):
        assert types[k] == "bool", k
    for k in LABEL_FLOATS:
        assert types[k] == types[f"labels_terrain_{k}"] == "float", k
    assert types["tier"] == "int8" and types["feat_landsafe_lidar_fp_slope"] == "double"
    cols = t.to_pydict()
    for s in ds:
        rows = [k for k, sid in enumerate(cols["sample"]) if sid == s.id]
        assert len(rows) == 64
        for stem, prefix in (("labels", ""), ("labels_terrain", "labels_terrain_")):
            exr = _oiio_channels(s.path / f"{stem}.exr")  # OpenImageIO: its own EXR reader
            for k in LABEL_FLOATS:
                got = np.array([cols[prefix + k][r] for r in rows], np.float32).reshape(8, 8)
                np.testing.assert_array_equal(got, exr[f"{stem}.{k}"], err_msg=f"{s.id} {k}")
            got = np.array([cols[prefix + "safe"][r] for r in rows]).reshape(8, 8)
            # > 0: OpenImageIO scales an integer channel to [0, 1] on a float read
            np.testing.assert_array_equal(got, exr[f"{stem}.safe"] > 0)
        # row-major over the grid: row j, col i, centres from the grid's corner
        assert [cols["row"][r] for r in rows[:9]] == [0] * 8 + [1]
        g = s.grid
        assert cols["x"][rows[9]] == pytest.approx(g.x0 + 1.5 * g.cell)
        assert cols["y"][rows[9]] == pytest.approx(g.y0 + 1.5 * g.cell)


def test_table_features_equal_the_onboard_extraction(table, built):
    from landsafe.fusion.features import extract_features
    from landsafe.terrain.tables import FEATURE_SETS

    _, _, t = table
    cols = {c: np.asarray(t.column(c).to_numpy(zero_copy_only=False)) for c in t.column_names}
    for s in lds.open(built):
        m = cols["sample"] == s.id
        o, meta, grid, lander = s.onboard_inputs()
        for name in FEATURE_SETS:
            fs = extract_features(o, meta, grid, lander=lander, feature_set=name)  # the oracle
            for c in (c for c in cols if c.startswith(f"feat_{name}_") and c != f"feat_{name}_"
                      "observed"):
                f = c[len(f"feat_{name}_"):]
                want = fs[f] if f in fs else np.full(grid.shape, np.nan)
                np.testing.assert_array_equal(cols[c][m].reshape(grid.shape), want,
                                              err_msg=f"{s.id} {c}")
            np.testing.assert_array_equal(cols[f"feat_{name}_observed"][m].reshape(grid.shape),
                                          fs.observed)
            for sensor, seen in fs.observed_by.items():
                np.testing.assert_array_equal(cols[f"observed_{sensor}"][m].reshape(grid.shape),
                                              seen)
        for f in FEATURE_SETS["landsafe"][s.tier]:  # present features are finite somewhere
            assert np.isfinite(cols[f"feat_landsafe_{f}"][m]).any(), (s.id, f)


def _in_image(view, x, y, margin):
    """Ground points (x, y, flat z0) that project inside the image, ``margin`` px in."""
    pose, z0, shape, fov = view
    r, c, d = project_points(pose, np.stack([x, y, np.full_like(x, z0)], -1), shape, fov)
    return ((d > 0) & (r >= margin) & (r <= shape[0] - margin)
            & (c >= margin) & (c <= shape[1] - margin))


def test_observed_flag_false_where_no_sensor_looked(table, built):
    """Hand check by projection: a cell whose whole square falls outside a sensor's image (nav
    pose, flat ground at the nav altitude) is not observed by it; one whose centre falls well
    inside is; an inactive sensor observes nothing."""
    _, _, t = table
    cols = t.to_pydict()
    checked = {"in": 0, "out": 0}
    for s in lds.open(built):
        rows = [k for k, sid in enumerate(cols["sample"]) if sid == s.id]
        meta = s.observation.meta
        pose = np.asarray(meta["nav_pose"])
        z0 = pose[2, 3] - meta["altitude"]
        g = s.grid
        cx, cy = g.centers()
        for sensor in ("radar", "camera", "lidar"):
            obs = np.array([cols[f"observed_{sensor}"][r] for r in rows]).reshape(g.shape)
            if sensor not in meta["active"]:
                assert not obs.any(), (s.id, sensor)
                continue
            sm = meta["sensors"][sensor]
            shape, fov = sm["shape"], sm.get("scan_fov_deg", sm["fov_deg"])
            view = (pose, z0, shape, fov)
            surely_in = _in_image(view, cx, cy, 1.5)
            surely_out = np.ones(g.shape, bool)
            for dx in (-0.5, 0.0, 0.5):
                for dy in (-0.5, 0.0, 0.5):
                    surely_out &= ~_in_image(view, cx + dx * g.cell, cy + dy * g.cell, -0.5)
            assert obs[surely_in].all() and not obs[surely_out].any(), (s.id, sensor)
            checked["in"] += int(surely_in.sum())
            checked["out"] += int(surely_out.sum())
        assert np.array_equal(np.array([cols["observed"][r] for r in rows]), np.logical_or.reduce(
            [np.array([cols[f"observed_{x}"][r] for r in rows]) for x in ("radar", "camera",
                                                                        "lidar")]))
    assert checked["in"] > 100 and checked["out"] >= 40  # the lidar's 7 deg scan at tier 3


def test_table_metadata_csv_and_npz(table, built, tmp_path):
    import pandas as pd

    path, n, t = table
    meta = {k.decode(): v.decode() for k, v in t.schema.metadata.items()}
    first = lds.open(built)[0].meta
    units = json.loads(meta["landsafe.units"])
    assert list(units) == t.column_names and all(units.values())
    assert units["slope_deg"].startswith("deg") and units["feat_paper_height"] == "m"
    assert t.schema.field("roughness_m").metadata[b"units"].decode() == units["roughness_m"]
    assert meta["landsafe.recipe"] == first["recipe"]
    assert meta["landsafe.recipe_hash"] == first["recipe_hash"]
    assert meta["landsafe.schema_version"] == SCHEMA_VERSION
    assert json.loads(meta["landsafe.conventions"]) == json.loads(json.dumps(CONVENTIONS))
    assert json.loads(meta["landsafe.features"])["computed"] is True
    # CSV without features: pandas reads it typed, the same values; metadata beside it
    csv = tmp_path / "cells.csv"
    res = _cli("dataset", "table", str(built), "--out", str(csv), "--no-features", "--quiet")
    assert res.returncode == 0, res.stderr
    d = pd.read_csv(csv)
    assert len(d) == n and not any(c.startswith("feat_") for c in d.columns)
    ref = t.to_pandas()
    for c in d.columns:
        if d[c].dtype == bool or ref[c].dtype == bool:
            assert d[c].dtype == bool and (d[c].to_numpy() == ref[c].to_numpy()).all(), c
        elif ref[c].dtype.kind == "f":
            np.testing.assert_array_equal(d[c].to_numpy().astype(ref[c].dtype),
                                          ref[c].to_numpy(), err_msg=c)
        else:
            assert (d[c].astype(str).to_numpy() == ref[c].astype(str).to_numpy()).all(), c
    side = json.loads((tmp_path / "cells.csv.json").read_text())
    assert set(side["landsafe.units"]) == set(d.columns)
    assert side["landsafe.recipe_hash"] == first["recipe_hash"]
    assert side["landsafe.features"]["computed"] is False
    # npz: the same columns, the metadata as one JSON string
    write_cell_table(built, tmp_path / "cells.npz", features=False)
    z = np.load(tmp_path / "cells.npz")
    assert json.loads(str(z["__landsafe__"]))["landsafe.schema_version"] == SCHEMA_VERSION
    np.testing.assert_array_equal(z["slope_deg"], ref["slope_deg"].to_numpy())
    assert z["observed"].dtype == bool


def test_no_features_keeps_everything_else(built):
    full, lean = cell_table(built), cell_table(built, features=False)
    assert set(full) - set(lean) == {c for c in full if c.startswith("feat_")}
    for c in lean:
        np.testing.assert_array_equal(lean[c], full[c], err_msg=c)
