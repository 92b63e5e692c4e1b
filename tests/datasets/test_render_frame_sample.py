"""``landsafe render frame`` writes a sample folder that ``landsafe assess`` and the reader open;
body presets in recipes."""


import pytest
from _datasets_helpers import tiny_model

from landsafe.datasets.cli import main
from landsafe.datasets.reader import open_sample
from landsafe.datasets.recipe import recipe_from_mapping
from landsafe.datasets.writer import verify_sample_dir
from landsafe.terrain.config import ConfigError

FRAME = ["render", "frame", "--altitude", "400", "--camera-size", "64",
         "--vertex-budget", "60000", "--cells", "16"]


@pytest.fixture(scope="module")
def frame_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("frame") / "f400"
    assert main([*FRAME, "--out", str(out)]) == 0
    return out


def test_render_frame_then_assess(frame_dir, tmp_path, capsys):
    model = tiny_model(tmp_path / "model.json")
    capsys.readouterr()
    assert main(["assess", str(frame_dir), "--model", str(model)]) == 0
    out = capsys.readouterr().out
    assert "sample f400: tier 3, sensors radar, camera, lidar, grid 16x16" in out
    assert "safest cells by veto fusion" in out


def test_the_frame_folder_is_a_sample(frame_dir):
    assert verify_sample_dir(frame_dir) == []  # previews included in SHA256SUMS
    names = {p.name for p in frame_dir.iterdir()}
    assert {"camera.exr", "lidar.exr", "radar.exr", "labels.exr", "labels_terrain.exr",
            "truth_camera.exr", "meta.json", "camera.png", "lidar.png", "radar.png",
            "preview.png"} <= names
    assert not [p for p in frame_dir.parent.iterdir() if p.name.startswith(".")]
    s = open_sample(frame_dir)
    assert s.id == "f400" and s.tier == 3
    assert s.labels.safe.shape == (16, 16) and s.labels_terrain.safe.shape == (16, 16)
    assert s.observation.camera.shape == (64, 64)
    assert s.meta["body"] == "mars" and "phases" not in s.meta["descent_spec"]
    assert s.meta["sun"]["elevation_deg"] == 30.0  # Mars: the old default
    assert s.meta["onboard"]["sensors"]["camera"]["bsdf"] == "lunar_lambert"


def test_render_frame_moon_and_bad_body(tmp_path, capsys):
    out = tmp_path / "moon"
    assert main([*FRAME, "--body", "moon", "--no-noise", "--out", str(out)]) == 0
    m = open_sample(out).meta
    assert m["body"] == "moon" and m["sun"]["elevation_deg"] == 10.0
    cam = m["rig"]["camera"]
    assert (cam["bsdf"], cam["limb_darkening"], cam["sun_irradiance"]) == (
        "lunar_lambert", 0.9, 1361.0)
    d = m["descent_spec"]
    assert d["spec"]["body"] == "moon" and d["spec"]["drift_speed"] == 0.0
    assert d["phases"]["gravity_m_s2"] == 1.625
    assert m["terrain_spec"]["rocks"]["abundance"] == 0.01
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:  # argparse's usage error
        main([*FRAME, "--body", "venus", "--out", str(tmp_path / "v")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("landsafe: error:") and err.count("\n") == 1 and "venus" in err
    assert main([*FRAME, "--cells", "1", "--out", str(tmp_path / "c")]) == 2
    assert "grid.cells = 1" in capsys.readouterr().err


# -- recipes -----------------------------------------------------------------------

BASE = {"name": "b", "splits": {"train": 1, "val": 0, "test": 0}}


def test_recipe_body_sets_defaults_that_explicit_keys_override():
    plain = recipe_from_mapping(BASE)
    assert plain.body is None and "body" not in plain.to_mapping()
    moon = recipe_from_mapping({**BASE, "body": "moon"})
    assert moon.body == "moon" and moon.sun.elevation_deg == (5.0, 15.0)
    assert moon.rig["camera"]["bsdf"] == "lunar_lambert"
    assert moon.rig["camera"]["limb_darkening"] == 0.9
    assert moon.terrain.spec["rocks"]["abundance"] == 0.01
    assert moon.descent.params["body"] == "moon"
    assert moon.hash != plain.hash
    assert recipe_from_mapping(moon.to_mapping()).hash == moon.hash  # idempotent
    mine = recipe_from_mapping({**BASE, "body": "moon", "sun": {"elevation_deg": [2.0, 7.0]},
                                "rig": {"camera": {"limb_darkening": 0.5}},
                                "terrain": {"spec": {"rocks": {"abundance": 0.02}}}})
    assert mine.sun.elevation_deg == (2.0, 7.0) and mine.rig["camera"]["limb_darkening"] == 0.5
    assert mine.rig["camera"]["bsdf"] == "lunar_lambert"
    assert mine.terrain.spec["rocks"]["abundance"] == 0.02


def test_recipe_unknown_body_is_one_line():
    with pytest.raises(ConfigError) as exc:
        recipe_from_mapping({**BASE, "body": "venus"})
    assert str(exc.value) == "body = 'venus': expected one of mars, moon"


def test_recipe_body_reaches_the_sample_meta():
    from landsafe.datasets.recipe import recipe_meta

    assert recipe_meta(recipe_from_mapping(BASE)) == {}
    assert recipe_meta(recipe_from_mapping({**BASE, "body": "moon"})) == {"body": "moon"}


def test_a_moon_dataset_records_its_body(tmp_path):
    recipe = tmp_path / "moon.toml"
    recipe.write_text('name = "moon-1"\nseed = 3\nbody = "moon"\n'
                      "[splits]\ntrain = 1\nval = 0\ntest = 0\n"
                      "[descent]\naltitudes_m = [400.0]\n"
                      "[rig.camera]\nshape = [64, 64]\n[rig.lidar]\nshape = [16, 16]\n"
                      "[grid]\ncells = 8\n")
    out = tmp_path / "ds"
    assert main(["dataset", "build", str(recipe), "--out", str(out), "--workers", "1"]) == 0
    assert main(["dataset", "check", str(out)]) == 0
    from landsafe.datasets import open as open_dataset

    ds = open_dataset(out)
    m = ds[0].meta
    assert m["body"] == "moon" and m["rig"]["camera"]["limb_darkening"] == 0.9
    assert m["descent_spec"]["phases"]["gravity_m_s2"] == 1.625
    assert 5.0 <= m["sun"]["elevation_deg"] <= 15.0
    assert ds.recipe.body == "moon"
    card = (out / "README.md").read_text()
    assert "planetary body `moon`" in card and "Moon-like" in card


def test_render_frame_never_replaces_a_folder_that_is_not_a_sample(tmp_path, capsys):
    keep = tmp_path / "mine"
    keep.mkdir()
    (keep / "thesis.tex").write_text("years of work")
    capsys.readouterr()
    assert main([*FRAME, "--out", str(keep)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a sample folder" in err[0]
    assert (keep / "thesis.tex").read_text() == "years of work"
