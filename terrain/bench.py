"""Terrain benchmarks for ``landsafe bench`` (medians; never asserted in tests).

``sample_2049``: height of a 2049 x 2049 window (0.25 m spacing, 512 m, centred
on the rock field) of the default terrain with exactly 10,000 rocks and 200
craters; target <= 2 s on one core. ``sample_points_512``: the same terrain at
512 x 512 scattered (non-grid) points, the general path. ``truth_64_cell4`` /
``truth_64_cell64``: terrain-fixed ``ground_truth`` on a 64 x 64 safety grid of
4 m / 64 m cells (4 m lander; a 2 x 2 lattice of positions per cell / 68-640
stratified random positions per cell, SE <= 0.02); before issue 11 (2 x 2 /
4 x 4 positions) they took 0.080 s / 1.75-2.1 s, goal <= 5x (issue 11, on the
shared 2-core dev machine: 0.079 s / 8.7 s).
``truth_32_cell16``: a tier-2 grid (32 x 32 cells of 16 m, 8 x 8 lattice).
``truth_pose_64_cell4``: the pose-consistent labels of the 4 m grid (nav pose
1.5 m off the true one: every position mapped and evaluated on its own).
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


def _truth(cell: float, cells: int = 64, pose: bool = False):
    def run() -> dict:
        from landsafe.terrain.frames import nadir_pose
        from landsafe.terrain.grid import SafetyGrid
        from landsafe.terrain.lander import LanderSpec
        from landsafe.terrain.truth import ground_truth, pose_mapping

        terrain = bench_terrain()
        h = cells * cell / (2 * np.tan(np.radians(5.0)))  # camera-footprint altitude
        observe = pose_mapping(nadir_pose([1.2, -0.9, h]), nadir_pose([0.0, 0.0, h]), h,
                               terrain.ground_height) if pose else None
        grid = SafetyGrid(-cells / 2 * cell, -cells / 2 * cell, cell, cells, cells)
        res = median_time(lambda: ground_truth(terrain, grid, LanderSpec(), observe=observe),
                          repeat=3)
        res.update(cells=cells * cells, cell_m=cell, pose_consistent=pose)
        return res
    return run


BENCHMARKS = {"sample_2049": _sample_2049, "sample_points_512": _sample_points_512,
              "truth_64_cell4": _truth(4.0), "truth_64_cell64": _truth(64.0),
              "truth_32_cell16": _truth(16.0, 32), "truth_pose_64_cell4": _truth(4.0, pose=True)}
