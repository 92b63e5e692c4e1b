"""Ground truth on hand-built terrains (flat, tilted, one rock, one crater); grid, lander."""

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
    flat,
    ground_truth,
    tilted,
)
from landsafe.terrain.config import ConfigError

LANDER = LanderSpec(footprint_diameter_m=4.0, max_slope_deg=15.0, max_rock_height_m=0.5,
                    max_roughness_m=0.15)


def _positions(grid, m):
    """Candidate positions by the documented rule: m x m per cell at (k + 1/2) cell / m."""
    k = (np.arange(m) + 0.5) * grid.cell / m
    xi = grid.x0 + np.arange(grid.nx)[:, None] * grid.cell + k[None, :]  # (nx, m)
    yj = grid.y0 + np.arange(grid.ny)[:, None] * grid.cell + k[None, :]  # (ny, m)
    return xi, yj


@pytest.mark.parametrize("cell", [0.5, 2.0, 16.0])
def test_flat_plane_all_safe(cell):
    grid = SafetyGrid(-8 * cell, -5 * cell, cell, 16, 10)
    gt = ground_truth(flat(z0=-1234.5), grid, LANDER)
    assert gt.safe.shape == (10, 16) and gt.safe.dtype == bool
    assert gt.safe.all()
    for k in ("slope", "rock", "crater", "roughness"):
        assert not getattr(gt, k).any()
    assert np.allclose(gt.slope_deg, 0, atol=1e-9)


@pytest.mark.parametrize("azimuth", [0.0, 33.0, 250.0])
def test_plane_tilted_20_deg_all_unsafe_by_slope_only(azimuth):
    grid = SafetyGrid(100.0, -40.0, 4.0, 12, 9)
    gt = ground_truth(tilted(20.0, azimuth), grid, LANDER)
    assert not gt.safe.any()
    assert gt.slope.all()
    assert not (gt.rock.any() or gt.crater.any() or gt.roughness.any())
    np.testing.assert_allclose(gt.slope_deg, 20.0, atol=1e-6)
    # Just under the limit is safe everywhere.
    assert ground_truth(tilted(14.9, azimuth), grid, LANDER).safe.all()


@pytest.mark.parametrize("cell", [1.0, 4.0, 8.0])
def test_one_rock_makes_exactly_the_rule_cells_unsafe(cell):
    rock = Rock(x=0.37, y=-0.21, diameter=1.1, height=0.6)
    terrain = AnalyticTerrain(z0=3.0, slope_deg=5.0, azimuth_deg=60.0, rocks=[rock])
    grid = SafetyGrid(-10 * cell, -10 * cell, cell, 20, 20)
    gt = ground_truth(terrain, grid, LANDER)
    # Independent expectation from the rule geometry.
    m = min(max(math.ceil(cell / 2.0), 1), 4)
    xi, yj = _positions(grid, m)
    reach = 2.0 + rock.diameter / 2
    dx2 = (xi - rock.x) ** 2  # (nx, m)
    dy2 = (yj - rock.y) ** 2  # (ny, m)
    hit = (dy2[:, None, :, None] + dx2[None, :, None, :]) < reach ** 2  # (ny, nx, m, m)
    expected = hit.any(axis=(2, 3))
    assert 1 <= expected.sum() < expected.size // 4
    np.testing.assert_array_equal(gt.rock, expected)
    np.testing.assert_array_equal(gt.safe, ~expected)
    assert not (gt.slope.any() or gt.crater.any() or gt.roughness.any())
    j, i = grid.cell_of(rock.x, rock.y)
    assert not gt.safe[j, i]
    assert gt.rock_height_m[j, i] == pytest.approx(0.6)
    # A 0.4 m rock is below the limit: everything safe.
    low = AnalyticTerrain(z0=3.0, rocks=[Rock(x=0.37, y=-0.21, diameter=1.1, height=0.4)])
    assert ground_truth(low, grid, LANDER).safe.all()


def test_unsafe_fraction_threshold():
    rock = Rock(x=0.5, y=0.5, diameter=0.4, height=0.8)
    terrain = AnalyticTerrain(rocks=[rock])
    grid = SafetyGrid(-16.0, -16.0, 8.0, 4, 4)  # m = 4 positions per axis, spacing 2 m
    strict = ground_truth(terrain, grid, LANDER)
    lax = ground_truth(terrain, grid, LANDER, unsafe_fraction=0.5)
    frac = strict.unsafe_fraction
    assert frac.max() < 0.5 and frac.max() > 0
    np.testing.assert_array_equal(strict.safe, frac == 0)
    assert lax.safe.all()
    with pytest.raises(ConfigError, match="unsafe_fraction"):
        ground_truth(terrain, grid, LANDER, unsafe_fraction=1.5)


def test_crater_hazard_and_depth_limit():
    deep = Crater(x=0.0, y=0.0, diameter=20.0, depth=4.0, rim_height=0.8)
    shallow = Crater(x=30.0, y=0.0, diameter=4.0, depth=0.3, rim_height=0.05)
    terrain = AnalyticTerrain(craters=[deep, shallow])
    grid = SafetyGrid(-20.0, -20.0, 1.0, 60, 40)
    gt = ground_truth(terrain, grid, LANDER)
    xc, yc = grid.centers()
    np.testing.assert_array_equal(gt.crater, np.hypot(xc, yc) < 10.0 + 2.0)
    assert not gt.safe[20, 20]  # the crater centre (flat floor) is still a crater hazard
    assert gt.slope.any()  # its walls are steep
    # The shallow crater is not a crater hazard (depth 0.3 m <= 0.5 m).
    near = np.hypot(xc - 30.0, yc) < 3.0
    assert not gt.crater[near].any()


def test_roughness_from_a_corrugated_surface():
    class Corrugated:  # duck-typed terrain: only height(x, y)
        def height(self, x, y):
            return 0.3 * np.sin(2 * np.pi * np.asarray(x) / 2.9) + 0 * np.asarray(y)

    grid = SafetyGrid(0.0, 0.0, 2.0, 5, 5)
    gt = ground_truth(Corrugated(), grid, LANDER)
    assert gt.roughness.all() and not gt.safe.any()
    assert not gt.rock.any() and not gt.crater.any()
    assert (gt.roughness_m > 0.15).all()


def test_procedural_truth_is_consistent():
    t = Terrain(seed=5)
    grid = SafetyGrid(-64.0, -64.0, 4.0, 32, 32)
    a = ground_truth(t, grid, LANDER)
    b = ground_truth(t, grid, LANDER)
    for k in ("safe", "slope", "rock", "crater", "roughness"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    np.testing.assert_array_equal(a.safe, ~(a.slope | a.rock | a.crater | a.roughness))
    assert 0.3 < a.safe.mean() < 1.0  # a realistic mix
    # A sub-grid (same cell lattice) gives the same labels for the shared cells.
    sub = ground_truth(t, SafetyGrid(-32.0, -16.0, 4.0, 8, 6), LANDER)
    np.testing.assert_array_equal(sub.safe, a.safe[12:18, 8:16])


def test_specs_and_grid_round_trip():
    g = SafetyGrid(1.5, -2.0, 0.25, 30, 20)
    assert SafetyGrid.from_dict(g.to_dict()) == g
    x, y = g.centers()
    assert x.shape == (20, 30) and x[0, 0] == 1.625 and y[1, 0] == -2.0 + 0.375
    assert g.cell_of(x[3, 7], y[3, 7]) == (3, 7)
    with pytest.raises(ConfigError, match=r"grid\.cell = -1"):
        SafetyGrid(0, 0, -1, 3, 3)
    with pytest.raises(ConfigError, match=r"grid\.nx = 2\.5"):
        SafetyGrid(0, 0, 1, 2.5, 3)
    assert LanderSpec.from_mapping(LANDER.to_dict()) == LANDER
    with pytest.raises(ConfigError, match=r"lander\.max_slope_deg = 95\.0.*\[0\.0, 89\.0\]"):
        LanderSpec.from_mapping({"max_slope_deg": 95.0})
    with pytest.raises(ConfigError, match="unknown key 'foot'"):
        LanderSpec.from_mapping({"foot": 3})
