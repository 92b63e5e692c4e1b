"""Landings: guidance on a true map, Monte Carlo draws, intervals, the closed-loop re-plan.

Oracles: a hand-built rock field with one clearing (which positions are safe is
plain geometry: farther than R_f + d/2 from every rock), scipy's Wilson interval,
and the descent's own trajectory after a re-plan.
"""

import math

import numpy as np
import pytest
from scipy import stats

from landsafe.datasets.evaluation.landing import (
    LandingPolicy,
    decide,
    landing_outcomes,
    query_grid,
    random_sites,
    success_interval,
    touchdowns,
    truth_scores,
    wilson_interval,
)
from landsafe.render.descent import Descent
from landsafe.terrain import AnalyticTerrain, LanderSpec, Rock

LANDER = LanderSpec(footprint_diameter_m=4.0)
PATCH = np.array([30.0, -20.0])
CLEAR_M = 10.0  # no rock centre within this distance of the patch centre
REACH_ROCK = 2.0 + 0.5  # footprint radius + rock radius: a lattice 3 m apart covers the plane


@pytest.fixture(scope="module")
def field():
    """Rocks 1 m tall every 3 m over 140 m x 140 m, except a clearing of 10 m radius."""
    g = np.arange(-70.0, 70.0 + 1e-9, 3.0)
    xs, ys = np.meshgrid(g, g)
    keep = np.hypot(xs - PATCH[0], ys - PATCH[1]) >= CLEAR_M
    rocks = [Rock(x=float(x), y=float(y), diameter=1.0, height=1.0)
             for x, y in zip(xs[keep], ys[keep], strict=True)]
    terrain = AnalyticTerrain(z0=0.0, rocks=rocks)
    terrain.rock_xy = np.stack([xs[keep], ys[keep]], axis=1)
    return terrain


def rock_distance(terrain, points):
    d = np.hypot(points[:, None, 0] - terrain.rock_xy[None, :, 0],
                 points[:, None, 1] - terrain.rock_xy[None, :, 1])
    return d.min(axis=1)


def truly_safe(terrain, points):
    """Geometry: safe iff no rock centre is closer than R_f + d/2 (the lattice 3 m apart
    leaves no safe pocket outside the clearing)."""
    return rock_distance(terrain, np.atleast_2d(points)) >= REACH_ROCK


def test_outcomes_follow_the_geometry(field):
    rng = np.random.default_rng(1)
    pts = rng.uniform(-16, 16, size=(600, 2)) + PATCH
    got = landing_outcomes(field, pts, LANDER)
    want = truly_safe(field, pts)
    ok = np.abs(rock_distance(field, pts) - REACH_ROCK) > 1e-6
    assert want.sum() > 10 and (~want).sum() > 100
    np.testing.assert_array_equal(got[ok], want[ok])
    # the only safe ground is the clearing
    assert (np.hypot(*(pts[got] - PATCH).T) < CLEAR_M).all()


def test_true_map_with_zero_dispersion_succeeds_every_time(field):
    policy = LandingPolicy(nav_sigma_m=0.0, dispersion_sigma_m=0.0)
    planned = np.array([0.0, 0.0])
    reach = 60.0
    grid = query_grid(planned, reach, 0.0, 1.0)
    target, found = decide(truth_scores(field, grid, LANDER), grid, planned, reach_m=reach,
                           margin_m=0.0, lander=LANDER, policy=policy, tolerance=0.0)
    assert found
    assert truly_safe(field, target)[0]
    pts = touchdowns(target, 0.0, 200, np.random.default_rng(0))
    assert landing_outcomes(field, pts, LANDER).all()
    # no avoidance lands in the rocks, every time
    assert not landing_outcomes(field, touchdowns(planned, 0.0, 20, np.random.default_rng(0)),
                                LANDER).any()


def test_margin_keeps_dispersed_touchdowns_in_the_patch(field):
    sigma = 1.0
    policy = LandingPolicy(nav_sigma_m=0.0, dispersion_sigma_m=sigma)
    planned = np.array([10.0, 0.0])
    margin = 2.45 * sigma
    grid = query_grid(planned, 60.0, margin, 1.0)
    target, found = decide(truth_scores(field, grid, LANDER), grid, planned, reach_m=60.0,
                           margin_m=margin, lander=LANDER, policy=policy, tolerance=0.0)
    assert found
    # every point of the site's margin disc is truly safe (one cell of slack: the
    # margin is counted in whole cells of 1 m)
    ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    ring = target + (margin - 1.0) * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    assert truly_safe(field, ring).all()
    pts = touchdowns(target, sigma, 2000, np.random.default_rng(2))
    # a 2.45-sigma margin holds about 95 % of a 2-D Gaussian; the rest may still be safe
    assert landing_outcomes(field, pts, LANDER).mean() >= 0.95


def test_patch_out_of_reach_is_not_chosen(field):
    planned = np.array([-30.0, 30.0])  # 78 m from the patch, the envelope inside the field
    grid = query_grid(planned, 30.0, 0.0, 1.0)
    target, found = decide(truth_scores(field, grid, LANDER), grid, planned, reach_m=30.0,
                           margin_m=0.0, lander=LANDER, policy=LandingPolicy())
    if found:  # whatever it picks inside 30 m is in the rocks: the score says so
        assert np.hypot(*(target - planned)) <= 30.0 + 1.0
        assert not truly_safe(field, target)[0]


def test_replanned_trajectory_ends_in_the_chosen_patch(field):
    descent = Descent(target=(0.0, 0.0), ground_z=0.0, seed=3,
                      frame_altitudes=[9000.0, 2500.0, 800.0, 150.0])
    grid = query_grid((0.0, 0.0), 60.0, 0.0, 1.0)
    target, found = decide(truth_scores(field, grid, LANDER), grid, (0.0, 0.0), reach_m=60.0,
                           margin_m=0.0, lander=LANDER, policy=LandingPolicy())
    assert found
    t = descent.frames[1].time
    before = descent.position(t)
    descent.retarget(t, tuple(target))
    np.testing.assert_allclose(descent.position(t), before, atol=1e-6)  # no jump
    end = descent.position(descent.touchdown_time)[:2]
    assert np.hypot(*(end - target)) < 0.5
    assert landing_outcomes(field, end[None, :], LANDER)[0]


def test_wilson_interval_matches_scipy():
    for k, n in ((0, 10), (7, 10), (990, 1000), (1000, 1000)):
        lo, hi = wilson_interval(k, n)
        ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert lo == pytest.approx(ci.low, abs=1e-9)
        assert hi == pytest.approx(ci.high, abs=1e-9)


def test_descent_bootstrap_is_wider_than_wilson_when_descents_differ():
    # 10 descents, 5 always fail, 5 always succeed: the landings are not independent
    groups = [np.zeros(100, bool)] * 5 + [np.ones(100, bool)] * 5
    e = success_interval(groups, n_boot=4000, seed=0)
    assert e["success"] == pytest.approx(0.5)
    assert e["n"] == 1000 and e["descents"] == 10
    assert e["ci"][0] < e["wilson"][0] and e["ci"][1] > e["wilson"][1]
    assert e["ci"][0] < 0.5 < e["ci"][1]


def test_random_sites_fill_the_disc_uniformly():
    pts = random_sites((5.0, -3.0), 20.0, 20000, np.random.default_rng(0))
    r = np.hypot(pts[:, 0] - 5.0, pts[:, 1] + 3.0)
    assert r.max() <= 20.0
    # uniform over the area: P(r < 10) = 1/4
    assert np.mean(r < 10.0) == pytest.approx(0.25, abs=0.015)


def test_policy_rejects_bad_values():
    from landsafe.terrain.config import ConfigError

    with pytest.raises(ConfigError, match="dispersion_sigma_m"):
        LandingPolicy(dispersion_sigma_m=-1.0)
    with pytest.raises(ConfigError, match="nav_sigma_m"):
        LandingPolicy(nav_sigma_m=math.nan)


@pytest.mark.parametrize("cell", [1.0, 4.0, 16.0])
def test_true_map_is_the_labels_safe_fraction(field, cell):
    from landsafe.terrain import SafetyGrid
    from landsafe.terrain.truth import ground_truth

    grid = SafetyGrid(x0=PATCH[0] + 7.5 - 4 * cell, y0=PATCH[1] - 4 * cell, cell=cell, nx=8, ny=8)
    want = ground_truth(field, grid, LANDER).safe_fraction
    np.testing.assert_allclose(truth_scores(field, grid, LANDER), want, atol=1e-12)
    assert 0.0 < want.mean() < 1.0
