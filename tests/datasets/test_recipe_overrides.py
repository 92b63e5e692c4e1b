"""``--set KEY=VALUE`` recipe overrides: parsed as TOML, equal to editing the file, validated
like the file (each error names the override), recorded in recipe.toml and the card."""

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from _datasets_helpers import FAKE, TESTS, TINY_FAKE, write_recipe

from landsafe.datasets.cli import main
from landsafe.datasets.evaluation.land import land
from landsafe.datasets.recipe import load_recipe, shipped_recipes
from landsafe.terrain.config import ConfigError
from landsafe.terrain.overrides import parse_override


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "landsafe.datasets.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": TESTS})


def _edited(tmp_path, text: str, old: str, new: str) -> Path:
    """The recipe file with ``old`` replaced by ``new`` by hand (the oracle of an override)."""
    assert old in text
    return write_recipe(tmp_path, text.replace(old, new), name="edited.toml")


@pytest.mark.parametrize("text, path, value", [
    ("rig.camera.shape=[256,256]", ("rig", "camera", "shape"), [256, 256]),
    ("seed=7", ("seed",), 7),
    ("terrain.spec.extent_m=2000", ("terrain", "spec", "extent_m"), 2000),
    ("terrain.spec.extent_m = 2.5e3", ("terrain", "spec", "extent_m"), 2500.0),
    ("terrain.vary.ridge.enabled=[true,false]", ("terrain", "vary", "ridge", "enabled"),
     [True, False]),
    ('name="a b"', ("name",), "a b"),
    ("body=moon", ("body",), "moon"),  # a bare word is a string
    ("terrain.dem=/data/site-1.tif", ("terrain", "dem"), "/data/site-1.tif"),
    ('terrain.vary."rocks.abundance"=[0.1, 0.2]', ("terrain", "vary", "rocks.abundance"),
     [0.1, 0.2]),
    ("descent.params={jitter_deg = 1.0}", ("descent", "params"), {"jitter_deg": 1.0}),
])
def test_values_and_keys_read_as_toml(text, path, value):
    o = parse_override(text)
    assert o.path == path and o.value == value and type(o.value) is type(value)
    assert o.text == text


def test_an_override_equals_editing_the_file(tmp_path):
    small = shipped_recipes()["small"].read_text()
    cases = [
        ("seed=7", "seed = 2026", "seed = 7"),
        ("rig.camera.shape=[256,256]", "shape = [512, 512]", "shape = [256, 256]"),
        ("splits.train=4", "train = 6", "train = 4"),
        ("terrain.spec.extent_m=5000.0", "extent_m = 6000.0", "extent_m = 5000.0"),
        # a flat dotted key of [terrain.vary], given nested: replaces the file's entry
        ("terrain.vary.rocks.abundance=[0.01,0.02]", '"rocks.abundance" = [0.05, 0.09]',
         '"rocks.abundance" = [0.01, 0.02]'),
        ("body=moon", 'seed = 2026', 'seed = 2026\nbody = "moon"'),
    ]
    base = load_recipe("small")
    for text, old, new in cases:
        over = load_recipe("small", overrides=[text])
        by_hand = load_recipe(_edited(tmp_path, small, old, new))
        assert over.to_toml() == by_hand.to_toml(), text
        assert over.hash == by_hand.hash != base.hash, text
        assert over.overrides == (text,) and by_hand.overrides == ()
    # in order: the last one wins; --seed first, then --set
    r = load_recipe("small", seed=3, overrides=["seed=5", "splits.val=1", "seed=9"])
    assert (r.seed, r.splits.val) == (9, 1)
    # an override to the value the file has is the same recipe
    assert load_recipe("small", overrides=["seed=2026"]).hash == base.hash


@pytest.mark.parametrize("override, words", [
    # unknown key (checked against the recipe's schema, the rig's and the terrain spec's)
    ("rig.camera.shap=[1,2]", "unknown key rig.camera.shap; expected one of"),
    ("splits.trian=3", "unknown key splits.trian; expected one of train, val, test"),
    ("terrain.vary.rocks.abundanc=[0.1,0.2]", "unknown key terrain.vary.rocks.abundanc"),
    ("colour=red", "unknown key colour"),
    ("seed.x=1", "seed is a value, not a table"),
    # wrong type
    ("seed=abc", "seed = 'abc': expected a number"),
    ("splits.train=1.5", "splits.train = 1.5: expected an integer"),
    ("grid.cells=true", "grid.cells = True: expected a number"),
    ("name=1", "name = 1: expected a string"),
    # out of range
    ("grid.cells=1", "grid.cells = 1: expected a number in [2, 1024]"),
    ("lander.max_slope_deg=95", "max_slope_deg = 95.0: expected a number in [0.0, 89.0]"),
    ("body=venus", "body = 'venus': expected one of mars, moon"),
    ("rig.camera.shape=[0,0]", "camera.shape = [0, 0]"),
    # malformed KEY=VALUE
    ("seed", "expected KEY=VALUE"),
    ("=3", "expected KEY=VALUE"),
    ("seed=", "no value after '='"),
    ("rig..camera=1", "'rig..camera' is not a dotted key"),
    # not a TOML value
    ("rig.camera.shape=[256,", "'[256,' is not a TOML value"),
    ('name="unclosed', "is not a TOML value"),
    ("seed=1 2", "'1 2' is not a TOML value"),
])
def test_every_bad_override_is_one_line_naming_it_exit_2(tmp_path, capsys, override, words):
    recipe = write_recipe(tmp_path)
    rc = main(["dataset", "build", str(recipe), "--set", "splits.val=1", "--set", override,
               "--renderer", FAKE, "--workers", "0", "--quiet", "--out", str(tmp_path / "d")])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"landsafe: error: --set {override}: "), lines[0]
    assert words in lines[0], lines[0]
    assert not (tmp_path / "d").exists()  # refused before any work


def test_a_combination_that_fails_names_every_override():
    with pytest.raises(ConfigError) as e:
        load_recipe("small", overrides=["descent.top_altitude_m=500",
                                        "descent.altitudes_m=[400.0]"])
    msg = str(e.value)
    assert msg.startswith("--set descent.top_altitude_m=500 --set descent.altitudes_m=[400.0]: ")
    assert "powered_altitude" in msg  # the error of the whole, not of one alone


def test_overrides_build_record_resume_and_refuse_another(tmp_path):
    recipe = write_recipe(tmp_path, TINY_FAKE)
    out = tmp_path / "d"
    sets = ["--set", "splits.train=1", "--set", "grid.cells=4", "--set",
            "rig.camera.shape=[32,32]"]
    args = ["dataset", "build", recipe, *sets, "--renderer", FAKE, "--workers", "0", "--quiet",
            "--out", out]
    res = _cli(*args)
    assert res.returncode == 0, res.stderr
    written = tomllib.loads((out / "recipe.toml").read_text())
    assert written["splits"]["train"] == 1 and written["grid"]["cells"] == 4
    assert written["rig"]["camera"]["shape"] == [32, 32]
    effective = load_recipe(out / "recipe.toml")
    base = load_recipe(recipe)
    assert effective.hash != base.hash
    lines = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()]
    assert len(lines) == (1 + 1 + 1) * 3  # 3 terrains x 3 frames (TINY_FAKE: 2 train before)
    meta = json.loads((out / lines[0]["path"] / "meta.json").read_text())
    assert meta["recipe_hash"] == effective.hash
    assert meta["grid"]["nx"] == meta["grid"]["ny"] == 4
    card = (out / "README.md").read_text()
    assert ("built with the overrides `splits.train=1`, `grid.cells=4`, "
            "`rig.camera.shape=[32,32]` (`--set`)") in card
    assert f"SHA-256 `{effective.hash}`" in card
    # the same overrides resume (nothing to render); the written recipe.toml rebuilds it
    again = _cli(*args, "--report", tmp_path / "r.json")
    assert again.returncode == 0, again.stderr
    assert json.loads((tmp_path / "r.json").read_text())["skipped"] == 9
    rebuilt = tmp_path / "rebuilt"
    res = _cli("dataset", "build", out / "recipe.toml", "--renderer", FAKE, "--workers", "0",
               "--quiet", "--out", rebuilt)
    assert res.returncode == 0, res.stderr
    for rel in [x["path"] for x in lines]:
        for f in (out / rel).iterdir():
            assert (rebuilt / rel / f.name).read_bytes() == f.read_bytes(), f
    # other overrides are another recipe: refused like a different recipe file
    other = _cli(*[a if a != "grid.cells=4" else "grid.cells=5" for a in args])
    assert other.returncode == 2
    err = [ln for ln in other.stderr.splitlines() if ln.strip()]
    assert len(err) == 1 and "holds a dataset of another recipe" in err[0], other.stderr
    assert "with the --set overrides" in err[0]


def test_land_takes_overrides_for_a_recipe_only(tmp_path):
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "manifest.jsonl").write_text("")
    with pytest.raises(ConfigError, match=r"^--set seed=1: .* is a dataset folder"):
        land(ds, tmp_path / "out", overrides=["seed=1"])
    assert not (tmp_path / "out").exists()
    res = _cli("land", "small", "--set", "grid.cells=0", "--out", tmp_path / "o")
    assert res.returncode == 2 and res.stderr.startswith(
        "landsafe: error: --set grid.cells=0: grid.cells = 0: expected a number"), res.stderr
    assert not (tmp_path / "o").exists()


REAL = """
name = "tiny-real"
seed = 3
[splits]
train = 1
val = 0
test = 0
[terrain.spec]
extent_m = 3000.0
[descent]
altitudes_m = [300.0]
[rig.camera]
shape = [64, 64]
[grid]
cells = 4
"""


def test_a_rig_override_reaches_the_mitsuba_render(tmp_path, capsys):
    """One tier-3 frame rendered for real: the overridden camera and lidar shapes (rows != cols)
    are the shapes of the written images and of the meta's sensor record."""
    import OpenEXR

    recipe = write_recipe(tmp_path, REAL)
    out = tmp_path / "real"
    rc = main(["dataset", "build", str(recipe), "--set", "rig.camera.shape=[40,48]",
               "--set", "rig.lidar.shape=[12,10]", "--workers", "0", "--quiet",
               "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    (line,) = (out / "manifest.jsonl").read_text().splitlines()
    sample = out / json.loads(line)["path"]
    for stem, channel, shape in (("camera", "camera.Y", (40, 48)),
                                 ("lidar", "lidar.range", (12, 10))):
        with OpenEXR.File(str(sample / f"{stem}.exr"), separate_channels=True) as f:
            assert f.parts[0].channels[channel].pixels.shape == shape
    meta = json.loads((sample / "meta.json").read_text())
    assert meta["onboard"]["sensors"]["camera"]["shape"] == [40, 48]
    assert meta["onboard"]["sensors"]["lidar"]["shape"] == [12, 10]
    assert meta["recipe_hash"] == load_recipe(out / "recipe.toml").hash \
        != load_recipe(recipe).hash
