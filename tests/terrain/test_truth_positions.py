"""Ground truth at arbitrary positions (``position_safety``, ``safety_raster``).

Oracles: the per-cell tallies of ``ground_truth`` over the positions that
``candidate_positions`` returns (the same rules, evaluated cell by cell), and
hand-built terrains whose answer is plain geometry (one rock, tilted planes).
"""

import math

import numpy as np
import pytest

from landsafe.terrain import (
    AnalyticTerrain,
    Crater,
    LanderSpec,
    Rock,
    SafetyGrid,
    Terrain,
    ground_truth,
    position_safety,
    safety_raster,
    tilted,
)
from landsafe.terrain.config import ConfigError
from landsafe.terrain.truth import candidate_positions

LANDER = LanderSpec(footprint_diameter_m=4.0, max_slope_deg=15.0, max_rock_height_m=0.5,
                    max_roughness_m=0.15, min_crater_depth_m=0.5)
CAUSES = ("slope", "roughness", "rock", "crater")


@pytest.fixture(scope="module")
def procedural():
    return Terrain(seed=11)  # default spec: a dense rock field and craters around the origin


def _mixed():
    craters = [Crater(x=12.0, y=9.0, diameter=14.0, depth=3.0, rim_height=0.6),
               Crater(x=30.0, y=28.0, diameter=3.0, depth=0.4, rim_height=0.1)]  # too shallow
    rocks = [Rock(x=25.0, y=6.0, diameter=2.0, height=0.8),
             Rock(x=5.0, y=30.0, diameter=1.0, height=0.3)]
    return AnalyticTerrain(slope_deg=6.0, azimuth_deg=40.0, craters=craters, rocks=rocks)


def _per_cell(a, grid, m):
    return a.reshape(grid.ny, m, grid.nx, m)


def _check_against_ground_truth(terrain, grid):
    gt = ground_truth(terrain, grid, LANDER)
    px, py, m = candidate_positions(grid, LANDER)
    assert m <= 16
    x, y = np.meshgrid(px, py)
    ps = position_safety(terrain, x, y, LANDER, sample_spacing_m=gt.params["sample_spacing_m"])
    assert ps["safe"].shape == x.shape and ps["safe"].dtype == bool
    np.testing.assert_array_equal(ps["safe"], ~(ps["slope"] | ps["roughness"] | ps["rock"]
                                                | ps["crater"]))
    for k in CAUSES:
        count = _per_cell(ps[k], grid, m).sum(axis=(1, 3))
        np.testing.assert_array_equal(count, np.rint(getattr(gt, f"{k}_fraction") * m * m), k)
        np.testing.assert_array_equal(count > 0, getattr(gt, k), k)
    unsafe = _per_cell(~ps["safe"], grid, m).sum(axis=(1, 3))
    np.testing.assert_array_equal(unsafe, np.rint(gt.unsafe_fraction * m * m))
    np.testing.assert_array_equal(unsafe == 0, gt.safe)
    for k in ("slope_deg", "roughness_m", "rock_height_m"):
        worst = _per_cell(ps[k], grid, m).max(axis=(1, 3))
        np.testing.assert_allclose(worst, getattr(gt, k), rtol=1e-5, atol=1e-6)
    # the raster at the candidates' own spacing: the same lattice as ground_truth
    ras = safety_raster(terrain, px[0], py[0], grid.cell / m, px.size, py.size, LANDER,
                        sample_spacing_m=gt.params["sample_spacing_m"])
    for k in ("safe", *CAUSES):
        np.testing.assert_array_equal(ras[k], ps[k], k)
    np.testing.assert_allclose(ras["slope_deg"], ps["slope_deg"], atol=1e-8)
    return gt, ps


def test_position_safety_agrees_with_ground_truth_cell_counts(procedural):
    # 4 m cells: m = 2 positions per axis, sample spacing D_f / 6 (the default)
    grid = SafetyGrid(-40.0, -30.0, 4.0, 14, 12)
    gt, ps = _check_against_ground_truth(procedural, grid)
    assert math.isclose(gt.params["sample_spacing_m"], 2.0 / 3.0)
    assert 0 < gt.unsafe_fraction.mean() < 1 and gt.rock.any() and ps["safe"].any()
    # the default spacing is the one ground_truth used here
    px, py, _ = candidate_positions(grid, LANDER)
    default = position_safety(procedural, *np.meshgrid(px, py), LANDER)
    np.testing.assert_array_equal(default["safe"], ps["safe"])


@pytest.mark.parametrize("cell", [1.0, 5.0, 16.0])
def test_position_safety_agrees_on_hand_built_hazards(cell):
    # cell 5: m = 3, sample spacing 5/9 m (not D_f / 6): passed through
    grid = SafetyGrid(0.0, 0.0, cell, int(36 // cell), int(36 // cell))
    gt, _ = _check_against_ground_truth(_mixed(), grid)
    assert gt.rock.any() and gt.crater.any() and gt.safe.any()


def test_one_rock_unsafe_exactly_within_reach():
    rock = Rock(x=1.3, y=-0.7, diameter=1.2, height=0.7)
    terrain = AnalyticTerrain(z0=12.0, rocks=[rock])
    spacing = 0.25  # not a multiple of D_f / 6: positions sampled one by one
    ras = safety_raster(terrain, -8.0, -9.0, spacing, 72, 64, LANDER)
    x = -8.0 + np.arange(72) * spacing
    y = -9.0 + np.arange(64) * spacing
    d = np.hypot(x[None, :] - rock.x, y[:, None] - rock.y)
    near = d < 2.0 + rock.diameter / 2
    assert ras["rock"].shape == (64, 72)
    np.testing.assert_array_equal(ras["rock"], near)
    np.testing.assert_array_equal(ras["safe"], ~near)
    assert not (ras["slope"].any() or ras["roughness"].any() or ras["crater"].any())
    np.testing.assert_allclose(ras["rock_height_m"], np.where(near, 0.7, 0.0))
    np.testing.assert_allclose(ras["slope_deg"], 0.0, atol=1e-9)
    # scattered positions, any shape
    pts = position_safety(terrain, np.array([[1.3, 1.3 + 2.59]]), np.array([[-0.7, -0.7]]),
                          LANDER)
    assert pts["safe"].shape == (1, 2)
    assert pts["rock"].tolist() == [[True, True]]
    far = position_safety(terrain, 1.3 + 2.61, -0.7, LANDER)
    assert far["safe"].shape == () and bool(far["safe"])
    # a rock below the limit is no hazard
    low = AnalyticTerrain(rocks=[Rock(x=1.3, y=-0.7, diameter=1.2, height=0.45)])
    assert safety_raster(low, -8.0, -9.0, spacing, 72, 64, LANDER)["safe"].all()


@pytest.mark.parametrize("azimuth", [0.0, 125.0])
def test_tilted_planes(azimuth):
    lattice = 2.0 / 3.0  # whole multiple of the sample spacing: the shared lattice
    steep = safety_raster(tilted(20.0, azimuth), -30.0, 50.0, 2 * lattice, 20, 15, LANDER)
    assert steep["slope"].all() and not steep["safe"].any()
    assert not (steep["roughness"].any() or steep["rock"].any() or steep["crater"].any())
    np.testing.assert_allclose(steep["slope_deg"], 20.0, atol=1e-6)
    np.testing.assert_allclose(steep["roughness_m"], 0.0, atol=1e-6)
    gentle = safety_raster(tilted(10.0, azimuth), -30.0, 50.0, 1.7, 20, 15, LANDER)
    assert gentle["safe"].all()
    np.testing.assert_allclose(gentle["slope_deg"], 10.0, atol=1e-6)


def test_raster_matches_positions_both_paths(procedural):
    for spacing in (4.0 / 3.0, 0.9):  # lattice path, point path
        nx, ny = round(40 / spacing), round(34 / spacing)
        ras = safety_raster(procedural, -20.0, -15.0, spacing, nx, ny, LANDER)
        x = -20.0 + np.arange(nx) * spacing
        y = -15.0 + np.arange(ny) * spacing
        ps = position_safety(procedural, *np.meshgrid(x, y), LANDER)
        for k in ("safe", *CAUSES):
            np.testing.assert_array_equal(ras[k], ps[k], k)
        for k in ("slope_deg", "roughness_m", "rock_height_m"):
            np.testing.assert_allclose(ras[k], ps[k], atol=1e-7, err_msg=k)
        assert ras["rock"].any() and ras["safe"].any()


def test_bad_arguments():
    t = AnalyticTerrain()
    with pytest.raises(ConfigError, match="sample_spacing_m"):
        position_safety(t, 0.0, 0.0, LANDER, sample_spacing_m=1.0)
    with pytest.raises(ConfigError, match="spacing"):
        safety_raster(t, 0.0, 0.0, 0.0, 3, 3, LANDER)
    with pytest.raises(ConfigError, match="nx"):
        safety_raster(t, 0.0, 0.0, 1.0, 0, 3, LANDER)
    # a lander dict works
    assert position_safety(t, 0.0, 0.0, {"footprint_diameter_m": 2.0})["safe"]
