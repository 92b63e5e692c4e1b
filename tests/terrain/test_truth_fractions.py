"""Dense safe-area fractions, per-cause fractions and the random-position SE rule.

Oracles are independent of the moment filters in ``terrain/truth.py``: positions
from the documented lattice rule, disc reach from plain geometry, and plane fits
by ``numpy.linalg.lstsq`` over the documented footprint samples.
"""

import math

import numpy as np
import pytest

from landsafe.terrain import AnalyticTerrain, Crater, LanderSpec, Rock, SafetyGrid, Terrain
from landsafe.terrain.truth import SE_TARGET, ground_truth

LANDER = LanderSpec(footprint_diameter_m=4.0, max_slope_deg=15.0, max_rock_height_m=0.5,
                    max_roughness_m=0.15, min_crater_depth_m=0.5)
R_F = 2.0


def lattice(grid, m):
    """Documented lattice: m x m positions per cell at (k + 1/2) cell / m: (X, Y) (ny*m, nx*m)."""
    step = grid.cell / m
    x = grid.x0 + (np.arange(grid.nx * m) + 0.5) * step
    y = grid.y0 + (np.arange(grid.ny * m) + 0.5) * step
    return np.meshgrid(x, y)


def per_cell(a, grid, m):
    return a.reshape(grid.ny, m, grid.nx, m).mean(axis=(1, 3))


def lstsq_fit(height, x, y, s):
    """Plane fit per position over the disc samples of spacing s: (inclination deg, RMS m)."""
    a = int(math.floor(R_F / s + 1e-9))
    o = np.arange(-a, a + 1) * s
    ox, oy = np.meshgrid(o, o)
    keep = ox ** 2 + oy ** 2 <= R_F ** 2 + 1e-9
    ox, oy = ox[keep], oy[keep]
    z = height(x.ravel()[:, None] + ox, y.ravel()[:, None] + oy)
    design = np.column_stack([np.ones(ox.size), ox, oy])
    coef = np.linalg.lstsq(design, z.T, rcond=None)[0]
    rms = np.sqrt(np.mean((z.T - design @ coef) ** 2, axis=0))
    return (np.degrees(np.arctan(np.hypot(coef[1], coef[2]))).reshape(x.shape),
            rms.reshape(x.shape))


def test_one_rock_unsafe_share_is_the_disc_share_of_the_lattice():
    # 16 m cells: m = 8 positions per axis, spacing 2 m; reach R_f + D/2 = 2 + 3 = 5 m
    rock = Rock(x=8.3, y=7.9, diameter=6.0, height=1.2)
    terrain = AnalyticTerrain(z0=-3.0, rocks=[rock])
    grid = SafetyGrid(0.0, 0.0, 16.0, 2, 2)
    gt = ground_truth(terrain, grid, LANDER)
    X, Y = lattice(grid, 8)
    hit = np.hypot(X - rock.x, Y - rock.y) < R_F + rock.diameter / 2
    expected = per_cell(hit.astype(float), grid, 8)
    np.testing.assert_allclose(gt.unsafe_fraction, expected, atol=1e-6)
    np.testing.assert_allclose(gt.rock_fraction, expected, atol=1e-6)
    np.testing.assert_allclose(gt.safe_fraction, 1 - expected, atol=1e-6)
    # the lattice share approximates the area share of the disc (pi 5^2 / 256 = 0.307)
    assert gt.unsafe_fraction[0, 0] == pytest.approx(math.pi * 25 / 256, abs=0.04)
    assert (gt.slope_fraction == 0).all() and (gt.crater_fraction == 0).all()
    np.testing.assert_array_equal(gt.rock, [[True, False], [False, False]])
    np.testing.assert_array_equal(gt.safe, ~gt.rock)
    assert (gt.fraction_se == 0).all()


def test_slope_over_half_a_cell_matches_per_position_plane_fits():
    # flat west of x = 16, 25 deg east of it; 32 m cells: 16 x 16 positions (2 m spacing)
    class Kinked:
        def height(self, x, y):
            return np.tan(np.radians(25.0)) * np.maximum(np.asarray(x) - 16.0, 0.0) + 0 * y

    grid = SafetyGrid(0.0, 0.0, 32.0, 1, 1)
    gt = ground_truth(Kinked(), grid, LANDER)
    X, Y = lattice(grid, 16)
    s = gt.params["sample_spacing_m"]
    assert s <= 4.0 / 6 + 1e-12
    oracle = (lstsq_fit(Kinked().height, X, Y, s)[0] > 15.0).mean()
    assert gt.slope_fraction[0, 0] == pytest.approx(oracle, abs=1e-9)
    # the steep half plus less than one footprint radius of transition
    assert 0.5 - R_F / 32 <= gt.slope_fraction[0, 0] <= 0.5 + R_F / 32
    assert gt.slope[0, 0] and gt.unsafe_fraction[0, 0] == pytest.approx(oracle)
    assert gt.slope_deg[0, 0] == pytest.approx(25.0, abs=1e-6)


def test_per_cause_fractions_and_their_union():
    rock = Rock(x=4.0, y=4.0, diameter=2.0, height=0.9)  # reach 3 m
    crater = Crater(x=6.0, y=5.0, diameter=4.0, depth=1.0, rim_height=0.2)  # reach 4 m
    terrain = AnalyticTerrain(rocks=[rock], craters=[crater])
    grid = SafetyGrid(0.0, 0.0, 8.0, 2, 2)  # m = 4, spacing 2 m
    gt = ground_truth(terrain, grid, LANDER)
    X, Y = lattice(grid, 4)
    r = np.hypot(X - rock.x, Y - rock.y) < 3.0
    c = np.hypot(X - crater.x, Y - crater.y) < 4.0
    s = gt.params["sample_spacing_m"]
    slope, rms = lstsq_fit(terrain.ground_height, X, Y, s)
    sl, ro = slope > 15.0, rms > 0.15
    np.testing.assert_allclose(gt.rock_fraction, per_cell(r.astype(float), grid, 4), atol=1e-6)
    np.testing.assert_allclose(gt.crater_fraction, per_cell(c.astype(float), grid, 4), atol=1e-6)
    np.testing.assert_allclose(gt.slope_fraction, per_cell(sl.astype(float), grid, 4), atol=1e-6)
    np.testing.assert_allclose(gt.roughness_fraction, per_cell(ro.astype(float), grid, 4),
                               atol=1e-6)
    union = per_cell((r | c | sl | ro).astype(float), grid, 4)
    np.testing.assert_allclose(gt.unsafe_fraction, union, atol=1e-6)
    np.testing.assert_allclose(gt.slope_deg, slope.reshape(2, 4, 2, 4).max(axis=(1, 3)),
                               atol=1e-4)
    assert gt.rock_fraction[0, 0] > 0 and gt.crater_fraction[0, 0] > 0
    assert (gt.unsafe_fraction >= np.maximum(gt.rock_fraction, gt.crater_fraction)).all()
    np.testing.assert_array_equal(gt.safe, ~(gt.slope | gt.rock | gt.crater | gt.roughness))


def _mixed_terrain():
    craters = [Crater(x=40.0, y=30.0, diameter=30.0, depth=6.0, rim_height=1.0),
               Crater(x=150.0, y=100.0, diameter=50.0, depth=8.0, rim_height=1.5),
               Crater(x=90.0, y=170.0, diameter=16.0, depth=3.0, rim_height=0.5)]
    rocks = [Rock(x=100.0, y=40.0, diameter=14.0, height=2.0),
             Rock(x=20.0, y=150.0, diameter=8.0, height=1.5)]
    return AnalyticTerrain(slope_deg=4.0, azimuth_deg=30.0, rocks=rocks, craters=craters)


def test_coarse_cells_meet_the_se_rule_and_agree_with_the_dense_lattice():
    terrain = _mixed_terrain()
    grid = SafetyGrid(0.0, 0.0, 64.0, 3, 3)  # m = 32 > 16: random positions
    gt = ground_truth(terrain, grid, LANDER)
    assert gt.params["positions"] == "stratified random"
    assert (gt.fraction_se <= SE_TARGET + 1e-7).all()
    dense = ground_truth(terrain, grid, LANDER, max_positions_per_axis=32)  # 32 x 32 lattice
    assert dense.params["positions"] == "lattice" and (dense.fraction_se == 0).all()
    mixed = (dense.unsafe_fraction > 0.01) & (dense.unsafe_fraction < 0.99)
    assert mixed.sum() >= 5
    # random cells agree with the dense lattice within 3 SE; cells whose random estimate
    # would have cost more than their lattice took the lattice: SE 0 and equal to it
    rand = gt.fraction_se > 0
    assert (rand & mixed).sum() >= 2 and (~rand & mixed).sum() >= 2
    assert gt.params["lattice_cells"] == (~rand).sum()
    diff = np.abs(gt.unsafe_fraction - dense.unsafe_fraction)
    assert (diff[rand] <= 3 * gt.fraction_se[rand]).all(), (diff, gt.fraction_se)
    np.testing.assert_allclose(gt.unsafe_fraction[~rand], dense.unsafe_fraction[~rand],
                               atol=1e-6)
    for k in ("rock", "crater", "slope"):
        d = np.abs(getattr(gt, f"{k}_fraction") - getattr(dense, f"{k}_fraction"))
        assert (d <= 3 * SE_TARGET + 1e-6).all(), k
    # deterministic by seed; another seed draws other positions
    again = ground_truth(terrain, grid, LANDER)
    np.testing.assert_array_equal(again.unsafe_fraction, gt.unsafe_fraction)
    other = ground_truth(terrain, grid, LANDER, seed=gt.params["seed"] + 1)
    assert not np.array_equal(other.unsafe_fraction[mixed], gt.unsafe_fraction[mixed])


def test_procedural_coarse_cells_report_se():
    t = Terrain(seed=11)
    gt = ground_truth(t, SafetyGrid(-128.0, -128.0, 128.0, 2, 2), LANDER)
    assert (gt.fraction_se <= SE_TARGET + 1e-7).all()
    assert gt.params["positions_min"] >= 68
    np.testing.assert_allclose(gt.safe_fraction, 1 - gt.unsafe_fraction, atol=1e-6)
