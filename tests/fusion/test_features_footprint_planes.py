"""lidar_fp_slope / lidar_fp_roughness: footprint plane fits on synthetic point sets."""

import numpy as np
import pytest

from landsafe.fusion.range_features import footprint_planes
from landsafe.terrain import SafetyGrid

R_F = 2.0


def _points(spacing, a, b, c, extent=20.0, jitter=0.0, seed=0):
    t = np.arange(-extent, extent + 1e-9, spacing)
    x, y = np.meshgrid(t, t)
    rng = np.random.default_rng(seed)
    x = x + rng.uniform(-jitter, jitter, x.shape)
    y = y + rng.uniform(-jitter, jitter, y.shape)
    return np.stack([x, y, a * x + b * y + c], axis=-1)


@pytest.mark.parametrize("cell", [1.0, 4.0, 8.0])  # footprint disc; = footprint; whole cell
def test_tilted_plane_gives_its_slope_and_no_roughness(cell):
    a, b = np.tan(np.radians(7.0)), -np.tan(np.radians(4.0))
    pts = _points(0.45, a, b, 3.0, jitter=0.15)
    n = int(24 // cell)
    grid = SafetyGrid(x0=-12.0, y0=-12.0, cell=cell, nx=n, ny=n)
    fp = footprint_planes(pts, grid, R_F)
    assert np.isfinite(fp.slope).all()
    np.testing.assert_allclose(fp.slope, np.arctan(np.hypot(a, b)), atol=1e-9)
    np.testing.assert_allclose(fp.gx, a, atol=1e-9)
    np.testing.assert_allclose(fp.gy, b, atol=1e-9)
    assert np.nanmax(fp.roughness) < 1e-9
    # the points used: within R_f of the centre, or inside the larger cell
    expect = np.pi * R_F**2 / 0.45**2 if cell <= 2 * R_F else cell**2 / 0.45**2
    assert np.median(fp.count) == pytest.approx(expect, rel=0.1)


def test_bump_on_a_plane_reads_its_height():
    """A 0.4 m spike on a 5 deg plane: max - min residual = the bump (1/n leverage aside)."""
    a = np.tan(np.radians(5.0))
    pts = _points(0.1, a, 0.0, 0.0, extent=4.0)
    grid = SafetyGrid(x0=-2.0, y0=-2.0, cell=2.0, nx=2, ny=2)
    k = np.argmin(np.hypot(pts[..., 0] - 1.0, pts[..., 1] - 1.0))  # centre of cell (1, 1)
    pts.reshape(-1, 3)[k, 2] += 0.4
    fp = footprint_planes(pts, grid, R_F)
    assert fp.count[1, 1] > 1000
    assert fp.roughness[1, 1] == pytest.approx(0.4, rel=0.01)
    assert fp.roughness[0, 0] < 1e-9  # its footprint (2.8 m from the spike) is a plane
    assert fp.slope[1, 1] == pytest.approx(np.radians(5.0), abs=np.radians(0.1))


def test_too_few_or_collinear_points_are_missing():
    grid = SafetyGrid(x0=-2.0, y0=-2.0, cell=2.0, nx=2, ny=2)
    pts = np.array([[-1.0, -1.0, 0.0], [-1.2, -0.8, 0.1], [-0.8, -1.1, 0.0], [-1.0, -0.7, 0.0]])
    fp = footprint_planes(pts, grid, 0.9)
    assert np.isnan(fp.slope).all() and fp.count[0, 0] == 4
    line = np.stack([np.linspace(-1.9, -0.1, 9), np.full(9, -1.0), np.zeros(9)], -1)
    fp = footprint_planes(np.concatenate([line, [[np.nan] * 3]]), grid, 0.9)
    assert fp.count[0, 0] == 9 and np.isnan(fp.slope[0, 0])  # collinear: no plane
    with pytest.raises(ValueError, match="min_points"):
        footprint_planes(pts, grid, 0.9, min_points=2)


def test_dense_scan_is_thinned_within_the_pair_bound():
    a = np.tan(np.radians(6.0))
    pts = _points(0.05, a, 0.0, 0.0, extent=2.5)  # 101 x 101 points at 5 cm
    grid = SafetyGrid(x0=-2.0, y0=-2.0, cell=0.125, nx=32, ny=32)  # 1024 tiny cells
    fp = footprint_planes(pts, grid, R_F, max_pairs=100_000)
    assert fp.stride > 1 and fp.count.sum() <= 100_000
    np.testing.assert_allclose(fp.slope, np.arctan(a), atol=1e-9)
    full = footprint_planes(pts, grid, R_F, max_pairs=10**9)
    assert full.stride == 1 and full.count.sum() > 100_000
