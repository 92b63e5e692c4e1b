"""Recipes, the seed plan and the sample plan (no rendering)."""

import tomllib

import numpy as np
import pytest

from landsafe.datasets.plan import plan_samples, shard_tasks
from landsafe.datasets.recipe import load_recipe, recipe_from_mapping, sensor_rig, shipped_recipes
from landsafe.datasets.sampling import draw_sun, draw_target, draw_terrain_spec
from landsafe.datasets.seeds import frame_stream, terrain_stream
from landsafe.terrain.config import ConfigError

BASE = {"name": "t", "seed": 3, "splits": {"train": 3, "val": 1, "test": 2},
        "descent": {"altitudes_m": [9000.0, 500.0]}}


def test_shipped_recipes_load_and_round_trip():
    assert {"small", "paper"} <= set(shipped_recipes())
    for name in ("small", "paper"):
        r = load_recipe(name)
        again = recipe_from_mapping(tomllib.loads(r.to_toml()))
        assert again == r and again.hash == r.hash
        tiers = {t.tier for t in plan_samples(r)}
        assert tiers == {1, 2, 3}, name


@pytest.mark.parametrize("patch, words", [
    ({"splits": {"train": -1}}, ["splits.train", "-1", "[0, 100000]"]),
    ({"colour": 3}, ["unknown key", "colour"]),
    ({"descent": {"altitudes_m": [12000.0, 500.0]}}, ["altitudes_m[0]", "12000", "top"]),
    ({"descent": {"altitudes_m": [9000.0], "top_altitude_m": 8000.0}}, ["above the trajectory"]),
    ({"descent": {"per_terrain": 0}}, ["descent.per_terrain", "0"]),
    ({"splits": {"train": 0, "val": 0, "test": 0}}, ["at least one terrain"]),
    ({"sun": {"elevation_deg": [50.0, 10.0]}}, ["sun.elevation_deg", "lo <= hi"]),
    ({"terrain": {"vary": {"rocks": {"abundance": [0.3, 0.1]}}}}, ["rocks.abundance", "lo <= hi"]),
    ({"grid": {"cells": 1.5}}, ["grid.cells", "integer"]),
    # pass-through tables are checked by the classes that consume them, before rendering
    ({"terrain": {"vary": {"rocks.abundnce": [0.1, 0.2]}}}, ["terrain", "abundnce"]),
    ({"terrain": {"spec": {"rocks": {"abundance": 5.0}}}}, ["rocks.abundance", "5.0"]),
    ({"lander": {"max_slope_deg": -3.0}}, ["lander", "max_slope_deg", "-3.0"]),
    ({"rig": {"camera": {"shap": [64, 64]}}}, ["[rig]", "shap"]),
])
def test_bad_recipes_fail_with_the_key_and_value(tmp_path, patch, words):
    data = {**BASE, **{k: {**BASE.get(k, {}), **v} if isinstance(v, dict) else v
                       for k, v in patch.items()}}
    with pytest.raises(ConfigError) as err:
        recipe_from_mapping(data)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_bad_recipe_file_names_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\n[splits]\ntrain = -2\n')
    with pytest.raises(ConfigError, match=r"bad\.toml.*splits\.train = -2"):
        load_recipe(p)
    with pytest.raises(ConfigError, match="not a shipped recipe"):
        load_recipe("no-such-recipe")


def test_streams_are_seed_sequence_children():
    # the documented spawn tree is numpy's own: spawn() of the root gives the same states
    root = np.random.SeedSequence(11)
    kids = root.spawn(3)
    assert (terrain_stream(11, 2).sequence.generate_state(4) == kids[2].generate_state(4)).all()
    d1 = kids[1].spawn(3)[2]          # terrain 1 -> descent 0 (child 2)
    f2 = d1.spawn(6)[5]               # frame 2 (child 3 + 2)
    assert (frame_stream(11, 1, 0, 2).sequence.generate_state(4) == f2.generate_state(4)).all()


def test_plan_splits_by_terrain_and_seeds_are_unique():
    r = recipe_from_mapping({**BASE, "descent": {"per_terrain": 2, "altitudes_m": [9e3, 5e2]}})
    tasks = plan_samples(r)
    assert len(tasks) == 6 * 2 * 2
    split_of = {}
    for t in tasks:
        assert split_of.setdefault(t.terrain, t.split) == t.split
    assert [split_of[k] for k in range(6)] == ["train"] * 3 + ["val"] + ["test"] * 2
    terrain_seeds = {t.terrain: t.seeds()["terrain"]["seed"] for t in tasks}
    assert len(set(terrain_seeds.values())) == 6
    frame_seeds = [t.seeds()["frame"]["seed"] for t in tasks]
    assert len(set(frame_seeds)) == len(tasks)
    assert len({t.path for t in tasks}) == len(tasks)
    # the plan is a function of the recipe; another root seed changes every seed
    other = plan_samples(r.with_seed(4))
    assert [t.seeds() for t in plan_samples(r)] == [t.seeds() for t in tasks]
    assert not {t.seeds()["frame"]["seed"] for t in other} & set(frame_seeds)
    # shards never mix descents
    for shard in shard_tasks(tasks, shard_size=3):
        assert len({(t.terrain, t.descent) for t in shard}) == 1 and len(shard) <= 3


def test_draws_are_in_range_and_per_terrain():
    r = recipe_from_mapping({**BASE, "terrain": {"vary": {
        "rocks": {"abundance": [0.02, 0.2]}, "craters.count": [10, 12],
        "ridge.enabled": [True, False]}}, "sun": {"elevation_deg": [20.0, 30.0]}})
    tasks = plan_samples(r)
    specs = {t.terrain: draw_terrain_spec(r, t) for t in tasks}
    for t in tasks:  # same terrain -> same draw, whatever the frame
        assert draw_terrain_spec(r, t) == specs[t.terrain]
        el, az = draw_sun(r, t)
        assert 20.0 <= el <= 30.0 and 0.0 <= az < 360.0
        x, y = draw_target(r, t)
        assert np.hypot(x, y) <= r.descent.target_radius_m
    ab = [s["rocks"]["abundance"] for s in specs.values()]
    assert all(0.02 <= a <= 0.2 for a in ab) and len(set(ab)) == len(ab)
    assert all(s["craters"]["count"] in (10, 11, 12) for s in specs.values())
    assert all(isinstance(s["ridge"]["enabled"], bool) for s in specs.values())


def test_cli_rejects_a_bad_recipe_in_one_line_before_rendering(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[descent]\naltitudes_m = [15000.0, 100.0]\n')
    out = tmp_path / "never"
    res = subprocess.run([str(Path(sys.executable).parent / "landsafe"), "dataset", "build",
                          str(bad), "--out", str(out)], capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "descent.altitudes_m[0] = 15000.0" in res.stderr
    assert not out.exists()


def test_draws_that_fail_only_together_are_caught_on_load():
    # each range alone is fine; both at their high end make too many rocks
    vary = {"rocks.field_count": [1, 8], "rocks.field_abundance_max": [0.2, 0.3],
            "rocks.field_size_max_m": [300.0, 400.0]}
    with pytest.raises(ConfigError, match="rocks expected"):
        recipe_from_mapping({**BASE, "terrain": {"vary": vary}})


def test_shipped_recipes_scatter_rock_fields_away_from_the_target_and_split_test_widely():
    from landsafe.terrain import Terrain, TerrainSpec

    paper = load_recipe("paper")
    assert paper.splits.test >= 10
    assert sensor_rig(paper).camera.shape == (1024, 1024)
    r = load_recipe("small")
    tasks = {t.terrain: t for t in plan_samples(r)}
    offsets, fields = [], 0
    for k in (0, 1, 2):
        task = tasks[k]
        t = Terrain(TerrainSpec.from_mapping(draw_terrain_spec(r, task)),
                    seed=task.stream("terrain").seed)
        tx, ty = draw_target(r, task)
        fields += len(t.rock_fields)
        offsets += [np.hypot(f["x"] - tx, f["y"] - ty) for f in t.rock_fields]
    assert fields >= 6  # a main field and at least one drawn field per terrain
    assert max(offsets) > 300.0 and min(offsets) > 1.0  # none centred on the target
