"""Terrain benchmarks for ``landsafe bench`` (medians; never asserted in tests).

``sample_2049``: height of a 2049 x 2049 window (0.25 m spacing, 512 m, centred
on the rock field) of the default terrain with exactly 10,000 rocks and 200
craters; target <= 2 s on one core. ``sample_points_512``: the same terrain at
512 x 512 scattered (non-grid) points, the general path. ``truth_64_cell4`` /
``truth_64_cell64``: ``ground_truth`` on a 64 x 64 safety grid of 4 m / 64 m
cells (4 m lander; 2 x 2 / 4 x 4 candidate positions per cell).
"""

from __future__ import annotations

import numpy as np

from landsafe.terrain.timing import median_time

__all__ = ["BENCHMARKS", "bench_terrain"]


def bench_terrain():
    """The benchmark terrain: defaults with 10,000 rocks and 200 craters."""
    from landsafe.terrain.spec import CraterSpec, RockSpec, TerrainSpec
    from landsafe.terrain.terrain import Terrain

    spec = TerrainSpec(rocks=RockSpec(count=10_000), craters=CraterSpec(count=200))
    return Terrain(spec, seed=2049)


def _sample_2049() -> dict:
    terrain = bench_terrain()
    n = 2049
    xs = (np.arange(n) - n // 2) * 0.25
    ys = (np.arange(n) - n // 2) * 0.25
    res = median_time(lambda: terrain.height(xs[None, :], ys[:, None]), repeat=5)
    res.update(points=n * n, spacing_m=0.25, rocks=len(terrain.catalogue.rocks),
               craters=len(terrain.catalogue.craters), target_s=2.0)
    return res


def _sample_points_512() -> dict:
    terrain = bench_terrain()
    rng = np.random.default_rng(0)
    x = rng.uniform(-256, 256, 512 * 512)
    y = rng.uniform(-256, 256, 512 * 512)
    res = median_time(lambda: terrain.height(x, y), repeat=3)
    res.update(points=x.size)
    return res


def _truth(cell: float):
    def run() -> dict:
        from landsafe.terrain.grid import SafetyGrid
        from landsafe.terrain.lander import LanderSpec
        from landsafe.terrain.truth import ground_truth

        terrain = bench_terrain()
        grid = SafetyGrid(-32 * cell, -32 * cell, cell, 64, 64)
        res = median_time(lambda: ground_truth(terrain, grid, LanderSpec()), repeat=3)
        res.update(cells=64 * 64, cell_m=cell)
        return res
    return run


BENCHMARKS = {"sample_2049": _sample_2049, "sample_points_512": _sample_points_512,
              "truth_64_cell4": _truth(4.0), "truth_64_cell64": _truth(64.0)}
