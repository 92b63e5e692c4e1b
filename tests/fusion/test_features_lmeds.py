"""LMedS plane fits (paper Eqs. 6-7): accuracy, robustness, breakdown point, NaN handling."""

import numpy as np
import pytest

from landsafe.fusion import lmeds_plane_fit
from landsafe.fusion.lmeds import breakdown_point, lmeds_planes
from landsafe.terrain.config import ConfigError


def _plane(n, spacing, slope_deg, azimuth_rad):
    yy, xx = np.mgrid[0:n, 0:n] * spacing
    g = np.tan(np.radians(slope_deg))
    return g * (np.cos(azimuth_rad) * xx + np.sin(azimuth_rad) * yy) + 3.0


def _least_squares_slope(z, spacing, window, centres):
    """Plain per-window least squares (numpy lstsq), the non-robust reference."""
    h = window // 2
    yy, xx = np.mgrid[-h : h + 1, -h : h + 1] * spacing
    a = np.c_[xx.ravel(), yy.ravel(), np.ones(window * window)]
    out = []
    for r, c in centres:
        sol, *_ = np.linalg.lstsq(a, z[r - h : r + h + 1, c - h : c + h + 1].ravel(), rcond=None)
        out.append(np.arctan(np.hypot(sol[0], sol[1])))
    return np.array(out)


def test_exact_plane_slope_and_zero_roughness():
    z = _plane(40, 0.5, 12.0, 0.7)
    slope, rough = lmeds_plane_fit(z, 0.5, 9, seed=1)
    assert slope.shape == z.shape and rough.shape == z.shape
    assert np.allclose(slope, np.radians(12.0), atol=1e-5)  # borders included (shifted windows)
    assert np.nanmax(rough) < 1e-4


def test_anisotropic_spacing():
    yy, xx = np.mgrid[0:30, 0:30]
    z = 0.2 * xx * 2.0 + 0.1 * yy * 0.5  # dz/dx = 0.2 over 2 m columns, 0.1 over 0.5 m rows
    slope, _ = lmeds_plane_fit(z, (0.5, 2.0), 7)
    assert np.allclose(slope, np.arctan(np.hypot(0.2, 0.1)), atol=1e-5)


def test_thirty_percent_outliers_recovered_where_least_squares_fails(rng):
    n, spacing, window = 60, 0.5, 9
    z = _plane(n, spacing, 10.0, 0.3) + rng.normal(0, 0.005, (n, n))
    out = rng.random((n, n)) < 0.30
    z[out] += rng.uniform(0.3, 2.0, out.sum())  # rocks: one-sided outliers
    slope, rough = lmeds_plane_fit(z, spacing, window, seed=3)
    err_deg = np.degrees(np.abs(slope - np.radians(10.0)))
    assert np.percentile(err_deg, 99) < 0.5
    centres = [(r, c) for r in range(5, n - 5, 6) for c in range(5, n - 5, 6)]
    ls = _least_squares_slope(z, spacing, window, centres)
    ls_err = np.degrees(np.abs(ls - np.radians(10.0)))
    assert np.median(ls_err) > 0.5  # the plain fit is pulled off by the outliers
    ours = np.array([err_deg[r, c] for r, c in centres])
    assert np.all(ours < 0.5)
    # roughness: the outliers stand out, the inliers sit on the plane
    assert np.median(rough[out]) > 0.25
    assert np.median(rough[~out]) < 0.01


def test_roughness_picks_out_a_half_metre_step():
    n, spacing, window = 40, 0.5, 9
    z = np.zeros((n, n))
    z[:, 20:] = 0.5  # a 0.5 m step between columns 19 and 20
    _, rough = lmeds_plane_fit(z, spacing, window, seed=0)
    # windows straddling the step fit the majority side: the minority points are off by 0.5
    assert rough.max() == pytest.approx(0.5, abs=1e-3)
    # points more than half a window from the step never share a window with it
    assert np.all(rough[:, :16] < 1e-3) and np.all(rough[:, 24:] < 1e-3)
    assert np.allclose(rough[:, 16:24], 0.5, atol=1e-3)
    # Eq. 7 read literally (residual about the point's own centred window) is blind to it
    _, centre = lmeds_plane_fit(z, spacing, window, seed=0, roughness="centre")
    assert centre.max() < 1e-3
    # a rock of 0.5 m on a tilted plane: roughness 0.5 m on it, ~0 around it
    z = _plane(n, spacing, 8.0, 1.0)
    z[18:21, 18:21] += 0.5
    _, rough = lmeds_plane_fit(z, spacing, window, seed=0)
    assert np.allclose(rough[18:21, 18:21], 0.5, atol=1e-3)
    rough[18:21, 18:21] = 0
    assert rough.max() < 1e-3


@pytest.mark.parametrize(("fraction", "follows"), [(0.40, "a"), (0.45, "a"), (0.60, "b")])
def test_breakdown_point(rng, fraction, follows):
    """Up to the breakdown point the majority plane wins; past it the outliers' plane does."""
    window = 9
    assert breakdown_point(window) == pytest.approx(39 / 81)
    zb = _plane(window, 1.0, 25.0, 2.0) + 5.0  # a coherent second surface
    za = _plane(window, 1.0, 5.0, 0.0)
    n_out = int(round(fraction * window * window))
    mask = np.zeros(window * window, bool)
    mask[rng.choice(window * window, n_out, replace=False)] = True
    z = np.where(mask.reshape(window, window), zb, za)
    slope, _ = lmeds_plane_fit(z, 1.0, window, n_subsets=300, seed=2)
    expected = 5.0 if follows == "a" else 25.0
    assert np.degrees(slope[4, 4]) == pytest.approx(expected, abs=1e-3)


def test_nan_aware():
    z = _plane(30, 1.0, 6.0, 0.0)
    z[10, 10] = np.nan
    z[:, 25:] = np.nan
    slope, rough = lmeds_plane_fit(z, 1.0, 5, min_valid=13)
    assert np.isnan(rough[10, 10])  # no height, no residual
    assert slope[10, 10] == pytest.approx(np.radians(6.0), abs=1e-5)  # its neighbours give a plane
    assert np.allclose(slope[:, :22], np.radians(6.0), atol=1e-5)
    # windows at column 25+ hold nothing: NaN, never zero
    assert np.all(np.isnan(slope[:, 27:]))
    allnan = lmeds_plane_fit(np.full((12, 12), np.nan), 1.0, 5)
    assert np.all(np.isnan(allnan[0])) and np.all(np.isnan(allnan[1]))


def test_deterministic_for_a_seed_and_planes_object(rng):
    z = rng.normal(0, 0.1, (25, 25))
    a = lmeds_plane_fit(z, 1.0, 5, seed=7)
    b = lmeds_plane_fit(z, 1.0, 5, seed=7)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    planes = lmeds_planes(z, 5, seed=7)
    assert np.all(planes.max_residual >= np.abs(planes.residual) - 1e-6)
    assert np.allclose(planes.max_residual, a[1])
    assert np.all((planes.inlier_fraction > 0) & (planes.inlier_fraction <= 1))


@pytest.mark.parametrize("kwargs", [{"window": 4}, {"window": 1}, {"n_subsets": 0}])
def test_bad_options_raise(kwargs):
    args = {"window": 5, **kwargs}
    with pytest.raises(ConfigError, match="window|n_subsets"):
        lmeds_plane_fit(np.zeros((10, 10)), 1.0, **args)
    with pytest.raises(ConfigError, match="spacing"):
        lmeds_plane_fit(np.zeros((10, 10)), -1.0, 5)
