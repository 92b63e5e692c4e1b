"""The hazardous ``landing`` recipe: it loads, and planned targets are often unsafe.

Truth comes from ``position_safety`` on the recipe's own terrains, rebuilt as the
dataset builder builds them (no rendering); ``planned_target_safety`` is checked
against that direct evaluation.
"""

import numpy as np
import pytest

from landsafe.datasets.evaluation.landing_targets import (
    descent_tasks,
    planned_target_safety,
    summarize_target_safety,
)
from landsafe.datasets.plan import plan_samples
from landsafe.datasets.recipe import lander_spec, load_recipe, shipped_recipes
from landsafe.datasets.sampling import draw_target, recipe_terrain
from landsafe.terrain import position_safety
from landsafe.terrain.config import ConfigError


@pytest.fixture(scope="module")
def recipe():
    return load_recipe("landing")


def test_landing_recipe_loads_with_a_monte_carlo_sized_plan(recipe):
    assert "landing" in shipped_recipes()
    tasks = plan_samples(recipe)
    assert {t.tier for t in tasks} == {1, 2, 3}
    per_descent = [t.tier for t in tasks if (t.terrain, t.descent) == (0, 0)]
    assert 6 <= len(per_descent) <= 8
    assert per_descent.count(3) > per_descent.count(2) > per_descent.count(1) >= 1
    assert len(descent_tasks(recipe, "test")) >= 18
    assert recipe.grid.cells == 32


def test_planned_targets_are_unsafe_often(recipe):
    # two terrains of each split: the truth at each planned target, directly
    lander = lander_spec(recipe)
    tasks = []
    for split in ("train", "val", "test"):
        first = sorted({t.terrain for t in descent_tasks(recipe, split)})[:2]
        tasks += [t for t in descent_tasks(recipe, split) if t.terrain in first]
    unsafe, causes = [], set()
    for terrain_no in sorted({t.terrain for t in tasks}):
        mine = [t for t in tasks if t.terrain == terrain_no]
        terrain = recipe_terrain(recipe, mine[0])
        xy = np.array([draw_target(recipe, t) for t in mine])
        truth = position_safety(terrain, xy[:, 0], xy[:, 1], lander)
        unsafe += (~truth["safe"]).tolist()
        causes |= {c for c in ("slope", "roughness", "rock", "crater") if truth[c].any()}
    assert len(unsafe) >= 12
    assert np.mean(unsafe) >= 0.3, np.mean(unsafe)
    assert len(causes) >= 2, causes  # a mix of hazards, not one kind


def test_planned_target_safety_agrees_with_position_safety(recipe):
    rows = planned_target_safety(recipe, "test", max_terrains=1, search_m=20.0)
    tasks = [t for t in descent_tasks(recipe, "test") if t.terrain == rows[0]["terrain"]]
    assert len(rows) == len(tasks) == recipe.descent.per_terrain
    terrain = recipe_terrain(recipe, tasks[0])
    lander = lander_spec(recipe)
    spacing = lander.footprint_diameter_m / 6.0
    sites = 0
    for row, task in zip(rows, tasks, strict=True):
        x, y = draw_target(recipe, task)
        assert (row["target_x_m"], row["target_y_m"]) == (x, y)
        truth = position_safety(terrain, x, y, lander)
        for k in ("safe", "slope", "roughness", "rock", "crater"):
            assert row[k] == bool(truth[k]), k
        # the disc success: the share of safe footprints on the D_f / 6 lattice within 3 m
        o = np.arange(-5, 6) * spacing
        ox, oy = np.meshgrid(o, o)
        inside = np.hypot(ox, oy) <= 3.0 + 1e-9
        disc = position_safety(terrain, x + ox[inside], y + oy[inside], lander)["safe"]
        assert row["disc_safe_fraction"] == pytest.approx(disc.mean())
        if row["safe_site"]:
            sx, sy = row["safe_site_x_m"], row["safe_site_y_m"]
            assert row["nearest_safe_site_m"] == pytest.approx(np.hypot(sx - x, sy - y))
            assert row["nearest_safe_site_m"] <= 20.0 + 1e-9
            assert row["nearest_safe_site_m"] > 0 or row["safe"]
            # every lattice footprint within the 2 m margin of the site is safe
            near = np.hypot(ox, oy) <= 2.0 + 1e-9
            around = position_safety(terrain, sx + ox[near], sy + oy[near], lander)
            assert around["safe"].all()
            sites += 1
    assert sites >= 1
    summary = summarize_target_safety(rows)
    assert summary["test"]["descents"] == len(rows)
    with pytest.raises(ConfigError, match="split"):
        descent_tasks(recipe, "bogus")
