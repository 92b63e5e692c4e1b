"""Self-describing sample files: EXR storage every reader handles, header attributes,
the 16-bit camera PNG, meta.json conventions and its JSON Schema, optional z-depth.

Oracles: OpenImageIO (the VFX stack's reader), Pillow and imageio (image-only tools), the
``jsonschema`` library on the shipped schema file, analytic ray-plane geometry.
"""

import hashlib
import io
import json
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest
from _datasets_helpers import FAKE, write_recipe

import landsafe.datasets as lds
from landsafe.datasets.build import build
from landsafe.datasets.check import _check_layer
from landsafe.datasets.conventions import CONVENTIONS, SCHEMA_VERSION, UNITS
from landsafe.datasets.layers import decode_layer, layer_schema
from landsafe.datasets.reader import open_sample
from landsafe.datasets.recipe import load_recipe, recipe_from_mapping
from landsafe.datasets.schema import main as schema_main
from landsafe.datasets.schema import schema_text, shipped_schema_path
from landsafe.datasets.writer import _sums_text, verify_sample_dir
from landsafe.terrain.config import ConfigError
from landsafe.terrain.exr import read_exr, write_exr
from landsafe.terrain.frames import intrinsics_matrix, nadir_pose, pixel_directions
from landsafe.terrain.png import png16_bytes, read_png16

BIN = Path(sys.executable).parent / "landsafe"
SENSOR_OF = {"camera": "camera", "lidar": "lidar", "radar": "radar", "radar_waveform": "radar",
             "truth_camera": "camera", "truth_lidar": "lidar", "truth_radar": "radar"}


# -- EXR storage --------------------------------------------------------------------------

def _oiio_formats(path) -> dict[str, str]:
    inp = oiio.ImageInput.open(str(path))
    try:
        spec = inp.spec()
        return {n: str(spec.channelformat(i)) for i, n in enumerate(spec.channelnames)}
    finally:
        inp.close()


def test_masks_are_half_integers_float_and_decode_bit_exact(tmp_path):
    rng = np.random.default_rng(1)
    arrays = {"m.mask": rng.random((5, 7)) < 0.5,
              "m.counts": rng.integers(0, 4096, (5, 7)).astype(np.uint16),
              "m.signed": rng.integers(-2**24, 2**24 + 1, (5, 7)).astype(np.int32),
              "m.big": np.full((5, 7), 2**24, np.uint32),
              "m.float": rng.normal(size=(5, 7)).astype(np.float32)}
    arrays["m.float"][0, 0] = np.nan
    path = tmp_path / "a.exr"
    write_exr(path, arrays)
    assert _oiio_formats(path) == {"m.big": "float", "m.counts": "float", "m.float": "float",
                                   "m.mask": "half", "m.signed": "float"}
    raw = read_exr(path)
    np.testing.assert_array_equal(raw["m.mask"], arrays["m.mask"].astype(np.float16))
    out = decode_layer(raw, layer_schema({"m": arrays})["m"])
    for k, a in arrays.items():
        assert out[k].dtype == a.dtype, k
        np.testing.assert_array_equal(out[k], a, err_msg=k)
    write_exr(tmp_path / "b.exr", arrays)  # same arrays, same bytes
    assert (tmp_path / "b.exr").read_bytes() == path.read_bytes()


@pytest.mark.parametrize("value", [2**24 + 1, -(2**24) - 1, 2**31])
def test_integers_a_float_cannot_hold_are_refused(tmp_path, value):
    with pytest.raises(ValueError, match=r"channel 'x.n': integer \d+ exceeds 2\^24"):
        write_exr(tmp_path / "n.exr", {"x.n": np.full((2, 2), value, np.int64)})


def test_files_with_uint_channels_from_before_schema_2_still_read(tmp_path):
    """The earlier writer stored bool and uint16 as UINT (uint32)."""
    mask = np.array([[True, False], [False, True]])
    counts = np.array([[0, 4095], [17, 3000]], np.uint16)
    rng_ = np.array([[1.5, np.nan], [np.nan, 3.0]], np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    chans = {"lidar.valid": mask.astype(np.uint32), "lidar.counts": counts.astype(np.uint32),
             "lidar.range": rng_}
    path = tmp_path / "lidar.exr"
    with OpenEXR.File(header, chans) as f:
        f.write(str(path))
    assert _oiio_formats(path)["lidar.valid"] == "uint"
    schema = layer_schema({"lidar": {"lidar.valid": mask, "lidar.counts": counts,
                                     "lidar.range": rng_}})["lidar"]
    out = decode_layer(read_exr(path), schema)
    assert out["lidar.valid"].dtype == bool and out["lidar.counts"].dtype == np.uint16
    np.testing.assert_array_equal(out["lidar.valid"], mask)
    np.testing.assert_array_equal(out["lidar.counts"], counts)
    assert _check_layer(tmp_path, "lidar", schema, schema_2=False) == []
    problems = _check_layer(tmp_path, "lidar", schema, schema_2=True)
    assert any("channel lidar.valid stored as uint32, recorded bool (expected storage "
               "float16)" in p for p in problems), problems


def test_check_rejects_a_mask_that_is_not_0_or_1(tmp_path):
    mask = np.array([[1.0, 0.5]], np.float16)  # HALF, as written, but not a mask
    write_exr(tmp_path / "labels.exr", {"labels.safe": mask})
    schema = {"file": "labels.exr", "valid": None,
              "channels": {"labels.safe": {"dtype": "bool", "shape": [1, 2]}}}
    assert _check_layer(tmp_path, "labels", schema) == [
        f"{tmp_path / 'labels.exr'}: mask channel labels.safe holds values other than 0 and 1"]


# -- the 16-bit PNG -----------------------------------------------------------------------

def _chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    out, pos = [], 8
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        out.append((data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]))
        pos += 12 + n
    return out


def test_png16_reads_in_pillow_and_imageio_with_exact_counts():
    import imageio.v3 as iio
    from PIL import Image

    rng = np.random.default_rng(3)
    counts = rng.integers(0, 4096, (37, 53)).astype(np.uint16)
    counts[0, 0], counts[-1, -1] = 0, 4095
    data = png16_bytes(counts, bits=12, text={"Title": "camera.counts"})
    assert data == png16_bytes(counts, bits=12, text={"Title": "camera.counts"})
    im = Image.open(io.BytesIO(data))
    assert im.mode == "I;16" and im.size == (53, 37) and im.info["Title"] == "camera.counts"
    a = np.asarray(im)
    np.testing.assert_array_equal(a >> 4, counts)
    np.testing.assert_array_equal(a & 0xF, 0)
    np.testing.assert_array_equal(iio.imread(data, extension=".png"), a)
    kinds = dict(_chunks(data))
    assert kinds[b"sBIT"] == bytes([12])
    assert struct.unpack(">IIBB", kinds[b"IHDR"][:10]) == (53, 37, 16, 0)  # 16-bit gray
    value, info = read_png16(data)
    np.testing.assert_array_equal(value, a)
    assert info == {"bits": 12, "text": {"Title": "camera.counts"}}
    with pytest.raises(ValueError, match="do not fit 12 bits"):
        png16_bytes(np.full((2, 2), 4096), bits=12)


def test_read_png16_reads_unfiltered_and_up_filtered_rows():
    """An independent encoding: every row with filter 0 or 2, built here by hand."""
    a = np.arange(12, dtype=np.uint16).reshape(3, 4) * 5000
    b = a.astype(">u2").view(np.uint8).reshape(3, 8)
    rows = [b"\x00" + b[0].tobytes(), b"\x02" + (b[1] - b[0]).tobytes(),
            b"\x00" + b[2].tobytes()]
    def chunk(k, d):
        return struct.pack(">I", len(d)) + k + d + struct.pack(">I", zlib.crc32(k + d))
    data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 4, 3, 16, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"".join(rows))) + chunk(b"IEND", b""))
    value, info = read_png16(data)
    np.testing.assert_array_equal(value, a)
    assert info["bits"] == 16


# -- geometry -----------------------------------------------------------------------------

def test_intrinsics_map_pixel_rays_to_pixel_centres():
    shape, fov = (6, 10), 24.0
    k = intrinsics_matrix(shape, fov)
    d = pixel_directions(shape, fov)
    uv = d @ k.T
    uv = uv[..., :2] / uv[..., 2:]
    cols, rows = np.meshgrid(np.arange(10) + 0.5, np.arange(6) + 0.5)
    np.testing.assert_allclose(uv[..., 0], cols, atol=1e-9)
    np.testing.assert_allclose(uv[..., 1], rows, atol=1e-9)
    assert k[0, 0] == pytest.approx(5.0 / np.tan(np.radians(12.0)))


def test_z_depth_of_a_tilted_sensor_over_a_flat_plane():
    """depth = range * cos(angle off the boresight), and both agree with the ray-plane
    intersection computed here."""
    from _render_helpers import Plane, make_frame

    from landsafe.datasets.layers import truth_layers, with_z_depth
    from landsafe.render import SensorRig, Sun, render_frame

    plane = Plane(0.0, 0.0, 0.0)
    rig = SensorRig.from_mapping({"camera": {"shape": [16, 16], "spp": 1},
                                  "lidar": {"shape": [8, 8]}})
    pose = nadir_pose([3.0, -4.0, 200.0], yaw=0.4, tilt=(0.35, -0.2))
    obs = render_frame(plane, make_frame(pose, active=("radar", "camera", "lidar")), rig,
                       Sun(40, 90), noise=False, vertex_budget=20_000)
    truth = with_z_depth(obs.truth)
    for sensor, spec in (("camera", rig.camera), ("lidar", rig.lidar), ("radar", rig.radar)):
        fov = spec.ray_fov_deg if sensor == "lidar" else spec.fov_deg
        d = pixel_directions(spec.shape, fov)               # sensor frame, unit
        dw = d @ pose[:3, :3].T
        t = -pose[2, 3] / dw[..., 2]                         # ray meets z = 0
        depth = truth[f"{sensor}_depth"]
        assert depth.dtype == np.float32 and depth.shape == tuple(spec.shape)
        np.testing.assert_allclose(depth, t * d[..., 2], rtol=1e-5)
        np.testing.assert_allclose(depth, truth[f"{sensor}_true_range"] * d[..., 2], rtol=1e-5)
        assert (d[..., 2] < 1).any()  # off-boresight rays: depth differs from range
    layers, sources, _ = truth_layers(truth)
    assert sources["truth_lidar"]["depth"] == {"key": ["lidar_depth"]}
    assert "depth" in layers["truth_camera"] and "depth" not in obs.truth


def test_a_4x4_sensor_image_is_a_channel_and_the_4x4_pose_stays_in_meta():
    """Whether a truth array is an image is decided by its key, not by a 4 x 4 shape."""
    from landsafe.datasets.layers import join_truth, truth_layers

    rng = np.random.default_rng(3)
    truth = {"pose": np.eye(4), "radar_true_range": rng.random((4, 4)).astype(np.float32),
             "hazards": {"radar": {"rock": rng.random((4, 4)) > 0.5}}, "altitude": 9.0}
    layers, sources, rest = truth_layers(truth)
    np.testing.assert_array_equal(layers["truth_radar"]["true_range"], truth["radar_true_range"])
    np.testing.assert_array_equal(layers["truth_radar"]["hazard.rock"],
                                  truth["hazards"]["radar"]["rock"])
    assert "radar_true_range" not in rest and "hazards" not in rest
    np.testing.assert_array_equal(rest["pose"], np.eye(4))
    assert "truth_pose" not in layers
    back = join_truth(layers, {k: {"channels": v} for k, v in sources.items()}, rest)
    np.testing.assert_array_equal(back["radar_true_range"], truth["radar_true_range"])


# -- recipes ------------------------------------------------------------------------------

def test_output_z_depth_recipe_key():
    small = load_recipe("small")
    assert small.hash.startswith("bad4abac") and "[output]" not in small.to_toml()
    base = {"name": "z", "splits": {"train": 1, "val": 0, "test": 0}}
    on = recipe_from_mapping({**base, "output": {"z_depth": True}})
    assert on.output.z_depth and "[output]\nz_depth = true" in on.to_toml()
    assert recipe_from_mapping({**base, "output": {"z_depth": False}}).hash == \
        recipe_from_mapping(base).hash
    with pytest.raises(ConfigError, match=r"output.z_depth = 'yes': expected true or false"):
        recipe_from_mapping({**base, "output": {"z_depth": "yes"}})
    with pytest.raises(ConfigError, match=r"unknown key 'depth' in \[output\]"):
        recipe_from_mapping({**base, "output": {"depth": True}})


# -- the JSON Schema ----------------------------------------------------------------------

def test_shipped_schema_is_the_generated_one():
    assert shipped_schema_path().read_text("utf-8") == schema_text()
    assert schema_main(["--check"]) == 0
    schema = json.loads(schema_text())
    assert schema["properties"]["schema_version"]["const"] == SCHEMA_VERSION
    assert set(CONVENTIONS) <= set(schema["$defs"]["Conventions"]["properties"])


# -- a tiny dataset rendered for real ------------------------------------------------------

TINY_Z = {
    "name": "tiny-z",
    "seed": 5,
    "splits": {"train": 1, "val": 0, "test": 0},
    "terrain": {"spec": {"extent_m": 3000.0, "rocks": {"field_size_m": 100.0}}},
    "descent": {"altitudes_m": [9000.0, 2500.0, 300.0]},
    "rig": {"camera": {"shape": [32, 32], "spp": 1}, "lidar": {"shape": [16, 16]}},
    "grid": {"cells": 8},
    "output": {"z_depth": True},
}


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmt") / "ds"
    report = build(recipe_from_mapping(TINY_Z), out, workers=0, show_progress=False)
    assert not report.failed, report.failed
    return out


def _oiio_read(path):
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    try:
        spec = inp.spec()
        pixels = inp.read_image(oiio.FLOAT)  # (H, W, C) float32, whatever the storage
        attrs = {a.name: a.value for a in spec.extra_attribs}
        return dict(zip(spec.channelnames, np.moveaxis(pixels, -1, 0), strict=True)), attrs
    finally:
        inp.close()


def test_openimageio_reads_every_channel_with_the_readers_values(real):
    ds = lds.open(real)
    assert {s.tier for s in ds} == {1, 2, 3}
    seen = set()
    for s in ds:
        for stem, schema in s.meta["layers"].items():
            chans, _ = _oiio_read(s.path / schema["file"])
            assert set(chans) == set(schema["channels"]), stem
            arrays = s.layer(stem)
            for c, info in schema["channels"].items():
                got = chans[c]
                want = arrays[c].reshape(info["shape"])
                if info["dtype"] == "bool":
                    assert set(np.unique(got)) <= {0.0, 1.0}, c
                    np.testing.assert_array_equal(got == 1.0, want, err_msg=c)
                elif info["dtype"] == "uint16":
                    np.testing.assert_array_equal(got, want.astype(np.float32), err_msg=c)
                    assert got.max() > 100, c  # counts, not normalised to [0, 1]
                else:
                    np.testing.assert_array_equal(got, want, err_msg=c)  # NaN where NaN
                seen.add((stem, c, info["dtype"]))
            valid = schema["valid"]
            if valid is not None:
                primary = {"camera": "camera.Y", "lidar": "lidar.range",
                           "radar": "radar.range"}[stem]
                np.testing.assert_array_equal(np.isnan(chans[primary]), chans[valid] == 0)
    assert ("camera", "camera.counts", "uint16") in seen
    assert ("labels", "labels.safe", "bool") in seen
    assert ("truth_lidar", "depth", "float32") in seen
    assert ("radar_waveform", "radar.waveform", "float32") in seen


def test_openimageio_headers_describe_each_file_as_meta_json_does(real):
    units = {}
    for s in lds.open(real):
        m = s.meta
        for stem, schema in m["layers"].items():
            _, attrs = _oiio_read(s.path / schema["file"])
            assert attrs["landsafe:schema_version"] == SCHEMA_VERSION
            assert attrs["landsafe:sample"] == m["sample"] == s.id
            assert attrs["landsafe:layer"] == stem
            assert attrs["landsafe:convention:pose"] == CONVENTIONS["pose"]
            for c, info in schema["channels"].items():
                assert attrs[f"landsafe:dtype:{c}"] == info["dtype"]
            units.update({k: v for k, v in attrs.items() if k.startswith("landsafe:units:")})
            sensor = SENSOR_OF.get(stem)
            if sensor is None:  # labels: the grid
                g = m["grid"]
                assert attrs["landsafe:grid"] == (g["x0"], g["y0"], g["cell"])
                assert "landsafe:sensor" not in attrs
                continue
            assert attrs["landsafe:sensor"] == sensor
            k = np.reshape(attrs["landsafe:intrinsics"], (3, 3))
            np.testing.assert_array_equal(k, m["intrinsics"][sensor])
            sm = m["onboard"]["sensors"][sensor]
            np.testing.assert_allclose(k, intrinsics_matrix(sm["shape"], sm["fov_deg"]))
            pose = np.reshape(attrs["landsafe:world_from_sensor"], (4, 4))
            if stem.startswith("truth_"):
                np.testing.assert_array_equal(pose, m["truth"]["pose"])
                assert attrs["landsafe:pose_kind"].startswith("true pose")
            else:
                np.testing.assert_array_equal(pose, m["onboard"]["nav_pose"])
                assert attrs["landsafe:pose_kind"].startswith("navigation estimate")
    assert units["landsafe:units:camera.counts"] == UNITS["camera.counts"]
    assert units["landsafe:units:camera.Y"] == UNITS["camera.Y"]
    assert units["landsafe:units:radar.range"] == UNITS["radar.range"]
    assert units["landsafe:units:true_range"] == UNITS["true_range"]
    assert units["landsafe:units:points.X"] == UNITS["points"]
    assert units["landsafe:units:depth"] == UNITS["depth"]
    assert units["landsafe:units:labels.slope_deg"] == "deg"


def test_meta_json_states_its_conventions_intrinsics_and_poses(real):
    for s in lds.open(real):
        m = s.meta
        assert m["schema_version"] == SCHEMA_VERSION
        assert m["conventions"] == json.loads(json.dumps(CONVENTIONS))
        assert set(m["intrinsics"]) == {"radar", "camera", "lidar"}
        for sensor, k in m["intrinsics"].items():
            sm = m["onboard"]["sensors"][sensor]
            np.testing.assert_allclose(k, intrinsics_matrix(sm["shape"], sm["fov_deg"]))
        assert set(m["poses"]) == {"onboard.nav_pose", "truth.pose"}


def test_the_camera_png_holds_the_counts_where_the_camera_is_active(real):
    from PIL import Image

    for s in lds.open(real):
        png = s.path / "camera.png"
        active = "camera" in s.meta["active"]
        assert png.exists() == active == ("images" in s.meta)
        if not active:
            continue
        assert s.meta["images"]["camera.png"]["bit_depth"] == 12
        a = np.asarray(Image.open(png))
        assert a.dtype == np.uint16
        np.testing.assert_array_equal(a >> 4, s.observation.camera_counts)
        assert dict(_chunks(png.read_bytes()))[b"sBIT"] == bytes([12])
        sums = (s.path / "SHA256SUMS").read_text()
        assert f"{hashlib.sha256(png.read_bytes()).hexdigest()}  camera.png" in sums
        assert verify_sample_dir(s.path) == []


def test_z_depth_is_in_every_truth_file_and_agrees_with_range(real):
    for s in lds.open(real):
        for sensor in s.meta["active"]:
            t = s.layer(f"truth_{sensor}")
            sm = s.meta["onboard"]["sensors"][sensor]
            cos = pixel_directions(sm["shape"], sm["fov_deg"])[..., 2]
            np.testing.assert_allclose(t["depth"], t["true_range"] * cos, rtol=1e-4)
            assert s.truth[f"{sensor}_depth"].dtype == np.float32


def test_the_json_schema_validates_every_sample_of_a_real_build(real):
    import jsonschema

    schema = json.loads(shipped_schema_path().read_text("utf-8"))
    for s in lds.open(real):
        jsonschema.validate(s.meta, schema, cls=jsonschema.Draft202012Validator)
    rep = lds.check_dataset(real)
    assert rep.ok, rep.problems


# -- check on broken meta.json (cheap synthetic samples) ------------------------------------

def _resign(root: Path, sample: Path) -> None:
    files = {p.name: p.read_bytes() for p in sample.iterdir() if p.name != "SHA256SUMS"}
    (sample / "SHA256SUMS").write_text(_sums_text(files))
    digest = hashlib.sha256((sample / "SHA256SUMS").read_bytes()).hexdigest()
    man = root / "manifest.jsonl"
    lines = [json.loads(x) for x in man.read_text().splitlines()]
    for x in lines:
        if x["path"] == sample.relative_to(root).as_posix():
            x["sha256"] = digest
    man.write_text("".join(json.dumps(x) + "\n" for x in lines))


def test_check_rejects_broken_meta_naming_the_sample_the_path_and_the_problem(tmp_path):
    out = tmp_path / "fake"
    build(load_recipe(write_recipe(tmp_path)), out, workers=0, renderer=FAKE,
          show_progress=False)
    assert lds.check_dataset(out).ok
    samples = sorted((out / "samples").glob("*/*"))
    edits = {
        samples[0]: lambda m: m.update(tier=7),
        samples[1]: lambda m: m["truth"].update(pose=m["truth"]["pose"][:3]),
        samples[2]: lambda m: m.pop("schema_version"),
        samples[3]: lambda m: m["intrinsics"]["camera"][0].append(1.0),
    }
    for sample, edit in edits.items():
        meta = json.loads((sample / "meta.json").read_text())
        edit(meta)
        (sample / "meta.json").write_text(json.dumps(meta))
        _resign(out, sample)
    res = subprocess.run([str(BIN), "dataset", "check", str(out), "--quiet"],
                         capture_output=True, text=True)
    assert res.returncode == 1
    lines = res.stdout.splitlines()
    assert f"{samples[0] / 'meta.json'}: $.tier: 7 is greater than the maximum of 3" in lines
    assert any(x.startswith(f"{samples[1] / 'meta.json'}: $.truth.pose: ")
               and x.endswith("is too short") for x in lines), lines
    assert f"{samples[2] / 'meta.json'}: no schema_version (a sample from before schema 2.0; " \
           "rebuild the dataset for self-describing files)" in lines
    assert any(x.startswith(f"{samples[3] / 'meta.json'}: $.intrinsics.camera[0]: ")
               and x.endswith("is too long") for x in lines), lines
    assert len(lines) == 4, lines
    # the jsonschema library alone rejects the same files
    import jsonschema

    schema = json.loads(shipped_schema_path().read_text("utf-8"))
    for sample in edits:
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(json.loads((sample / "meta.json").read_text()), schema)


def test_render_frame_z_depth_flag(tmp_path):
    from landsafe.datasets.cli import main

    frame = ["render", "frame", "--altitude", "400", "--camera-size", "32", "--cells", "8",
             "--vertex-budget", "30000"]
    assert main([*frame, "--z-depth", "--out", str(tmp_path / "z")]) == 0
    assert main([*frame, "--out", str(tmp_path / "plain")]) == 0
    z = open_sample(tmp_path / "z")
    plain = open_sample(tmp_path / "plain")
    for sensor in ("camera", "lidar", "radar"):
        assert "depth" in z.layer(f"truth_{sensor}")
        assert "depth" not in plain.layer(f"truth_{sensor}")
        np.testing.assert_array_equal(z.layer(f"truth_{sensor}")["true_range"],
                                      plain.layer(f"truth_{sensor}")["true_range"])
    assert (tmp_path / "z" / "camera.png").exists()  # the 16-bit image, no 8-bit preview
    for folder in ("z", "plain"):
        assert verify_sample_dir(tmp_path / folder) == []
        meta = json.loads((tmp_path / folder / "meta.json").read_text())
        from landsafe.datasets.check import meta_schema_problems
        assert meta_schema_problems(meta) == []
