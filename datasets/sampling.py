"""The per-sample random draws of a recipe: terrain, sun, touchdown target.

Each draw reads one named stream of the task (:meth:`SampleTask.rng`), so it
depends only on the recipe, the root seed and which terrain / descent the
task belongs to, never on the order or the process that renders it. Every
renderer (the Mitsuba one, the tests' synthetic one) draws through here.
"""

from __future__ import annotations

import math

import numpy as np

from landsafe.datasets.plan import SampleTask
from landsafe.datasets.recipe import (
    Recipe,
    flatten_vary,
    is_uniform_range,
    read_dem_window,
    recipe_dem,
    terrain_spec_with,
)
from landsafe.render.descent import random_sun
from landsafe.terrain import DEMDetailSpec, DEMTerrain, Terrain, TerrainSpec

__all__ = ["draw_terrain_spec", "draw_sun", "draw_target", "recipe_terrain",
           "terrain_from_record"]


def _draw(rng: np.random.Generator, choice: list):
    if is_uniform_range(choice):
        lo, hi = choice
        if isinstance(lo, int) and isinstance(hi, int):
            return int(rng.integers(lo, hi + 1))
        return float(rng.uniform(lo, hi))
    return choice[int(rng.integers(len(choice)))]


def draw_terrain_spec(recipe: Recipe, task: SampleTask) -> dict:
    """The TerrainSpec mapping of a task's terrain: ``terrain.spec`` plus the draws.

    Draws come from the terrain's ``terrain_draw`` stream in sorted key
    order, so they depend only on the root seed and the terrain number.
    """
    rng = task.rng("terrain_draw")
    draws = {key: _draw(rng, choice)
             for key, choice in sorted(flatten_vary(recipe.terrain.vary).items())}
    return terrain_spec_with(recipe, draws)


def draw_sun(recipe: Recipe, task: SampleTask) -> tuple[float, float]:
    """(elevation_deg, azimuth_deg) of a task's descent, uniform in the recipe ranges.

    :func:`landsafe.render.random_sun` on the descent's ``sun`` stream.
    """
    sun = random_sun(task.rng("sun"), elevation_deg=recipe.sun.elevation_deg,
                     azimuth_deg=recipe.sun.azimuth_deg)
    return sun.elevation_deg, sun.azimuth_deg


def draw_target(recipe: Recipe, task: SampleTask) -> tuple[float, float]:
    """Touchdown target (x, y), m: uniform in the disc of ``descent.target_radius_m``."""
    rng = task.rng("site")
    r = recipe.descent.target_radius_m * math.sqrt(float(rng.uniform()))
    a = float(rng.uniform(0.0, 2.0 * math.pi))
    return r * math.cos(a), r * math.sin(a)


def recipe_terrain(recipe: Recipe, task: SampleTask):
    """The task's terrain, as every renderer and evaluation builds it.

    Procedural: ``Terrain(TerrainSpec(draws), seed=terrain stream)``. Over a
    DEM (``[terrain] dem``): the terrain's window of the DEM with the drawn
    :class:`~landsafe.terrain.DEMDetailSpec` seeded from the same stream.
    """
    spec = draw_terrain_spec(recipe, task)
    seed = task.stream("terrain").seed
    if not recipe.terrain.dem:
        return Terrain(TerrainSpec.from_mapping(spec), seed=seed)
    base = recipe_dem(recipe, task.terrain)
    return base.with_detail(DEMDetailSpec.from_mapping(spec), seed=seed)


def terrain_from_record(record: dict):
    """Rebuild a terrain from the ``terrain_model`` a sample's meta records.

    ``{"kind": "procedural", "seed", "spec"}`` or ``{"kind": "dem", ...}``
    (:meth:`DEMTerrain.to_dict`: the source path and window are in its georef).
    Raises ConfigError (or OSError for a DEM no longer where it was read).
    """
    if record.get("kind") == "dem":
        src = (record.get("georef") or {}).get("source") or {}
        read = dict(src.get("read") or {})
        for k in ("centre", "size_m", "resolution_m"):
            if isinstance(read.get(k), list):
                read[k] = tuple(read[k])
        base = read_dem_window(src["path"], **read)
        return DEMTerrain.from_dict(record, dem=base)
    return Terrain.from_dict(record)
