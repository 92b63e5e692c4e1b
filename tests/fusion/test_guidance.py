"""Site selection for closed-loop landing (issue 12): hand-built score maps, brute-force oracle."""

from __future__ import annotations

import numpy as np
import pytest

from landsafe.fusion.guidance import select_site, site_safety
from landsafe.terrain.config import ConfigError
from landsafe.terrain.grid import SafetyGrid
from landsafe.terrain.lander import LanderSpec

LANDER = LanderSpec(footprint_diameter_m=4.0)     # footprint radius 2 m
GRID = SafetyGrid(x0=-32.0, y0=-32.0, cell=1.0, nx=64, ny=64)


def _brute_site_safety(s, grid, r):
    """Cell by cell over a NaN-bordered copy: beyond the grid is unobserved."""
    pad = int(np.ceil(r / grid.cell)) + 1
    big = SafetyGrid(grid.x0 - pad * grid.cell, grid.y0 - pad * grid.cell, grid.cell,
                     grid.nx + 2 * pad, grid.ny + 2 * pad)
    sb = np.full(big.shape, np.nan)
    sb[pad:-pad, pad:-pad] = s
    xb, yb = big.centers()
    xc, yc = grid.centers()
    out = np.full(grid.shape, np.nan)
    for j in range(grid.ny):
        for i in range(grid.nx):
            vals = sb[np.hypot(xb - xc[j, i], yb - yc[j, i]) <= r + 1e-9]
            if np.all(np.isfinite(vals)):
                out[j, i] = vals.min()
    return out


def _patch(centre, radius, *, safe=0.95, field=0.1, grid=GRID, scores=None):
    xc, yc = grid.centers()
    inside = np.hypot(xc - centre[0], yc - centre[1]) <= radius
    s = np.full(grid.shape, field) if scores is None else scores
    return np.where(inside, safe, s), inside


def _disc(grid, site, r):
    xc, yc = grid.centers()
    return np.hypot(xc - site.x, yc - site.y) <= r + 1e-9


@pytest.mark.parametrize("r", [0.0, 1.0, 1.5, 2.9, 4.0])
def test_site_safety_is_the_disc_minimum_of_a_brute_force_oracle(rng, r):
    grid = SafetyGrid(0.0, 0.0, 1.0, 17, 13)
    s = rng.random(grid.shape)
    s[rng.random(grid.shape) < 0.05] = np.nan
    np.testing.assert_array_equal(site_safety(s, grid, radius_m=r), _brute_site_safety(s, grid, r))


def test_site_safety_scales_the_disc_with_the_cell_size():
    grid = SafetyGrid(0.0, 0.0, 0.5, 9, 9)
    s = np.ones(grid.shape)
    s[4, 6] = 0.2                                   # 1 m east of the centre cell
    out = site_safety(s, grid, radius_m=1.0)
    assert out[4, 4] == 0.2 and out[4, 3] == 1.0    # 1.5 m away: outside the disc
    assert np.isnan(out[0, 0]) and np.isnan(out[4, 7])   # the disc leaves the grid


def test_the_chosen_site_and_its_disc_lie_inside_the_safe_patch():
    scores, patch = _patch((10.0, 6.0), 7.0)
    for margin in (0.0, 1.0, 2.5):
        site = select_site(scores, GRID, position_xy=(-5.0, -3.0), reach_m=30.0, lander=LANDER,
                           margin_m=margin)
        assert site.found and site.score == 0.95
        assert patch[site.index]
        assert patch[_disc(GRID, site, 2.0 + margin)].all()
        assert site.n_candidates > 0
        assert site.distance_m == pytest.approx(np.hypot(site.x + 5.0, site.y + 3.0))


def test_a_patch_beyond_the_reach_is_not_picked():
    scores, patch = _patch((20.0, 20.0), 7.0)
    site = select_site(scores, GRID, position_xy=(-15.0, -15.0), reach_m=15.0, lander=LANDER,
                       margin_m=1.0)
    assert site.found and not patch[site.index] and site.score == pytest.approx(0.1)
    assert site.distance_m <= 15.0
    none = select_site(scores, GRID, position_xy=(-15.0, -15.0), reach_m=15.0, lander=LANDER,
                       margin_m=1.0, min_score=0.5)
    assert not none.found and (none.x, none.y) == (-15.0, -15.0) and none.index is None
    assert none.n_candidates == 0 and np.isnan(none.score)


def test_a_larger_margin_moves_the_site_toward_the_patch_centre():
    centre = (8.0, 8.0)
    scores, _ = _patch(centre, 9.0)
    dists = []
    for margin in (0.0, 1.0, 2.0, 3.0, 4.0, 5.0):
        site = select_site(scores, GRID, position_xy=(-12.0, -12.0), reach_m=40.0,
                           lander=LANDER, margin_m=margin, distance_weight=0.2)
        dists.append(np.hypot(site.x - centre[0], site.y - centre[1]))
    assert np.all(np.diff(dists) <= 1e-12)
    assert dists[-1] < dists[0] - 3.0


def test_unobserved_cells_are_never_chosen_nor_counted_safe():
    # a bright-looking area next to the lander, but half of it unobserved
    scores = np.full(GRID.shape, 0.9)
    xc, yc = GRID.centers()
    scores[(xc > -2.0) & (xc < 4.0)] = np.nan       # a 6 m unobserved band
    site = select_site(scores, GRID, position_xy=(1.0, 0.0), reach_m=50.0, lander=LANDER,
                       margin_m=1.0, distance_weight=0.5)
    assert site.found
    assert np.isfinite(scores[_disc(GRID, site, 3.0)]).all()
    # an unobserved map gives no site; an unseen cell is not safe
    none = select_site(np.full(GRID.shape, np.nan), GRID, position_xy=(0.0, 0.0), reach_m=50.0,
                       lander=LANDER)
    assert not none.found and none.n_candidates == 0
    safety = site_safety(scores, GRID, radius_m=3.0)
    assert np.isnan(safety[np.isnan(scores)]).all()


def test_the_distance_weight_trades_safety_for_a_nearer_patch():
    far_centre, near_centre = (18.0, 0.0), (-10.0, 0.0)
    scores, far = _patch(far_centre, 6.0, safe=0.97)
    scores, near = _patch(near_centre, 6.0, safe=0.95, scores=scores)
    kw = dict(position_xy=(-2.0, 0.0), reach_m=30.0, lander=LANDER, margin_m=1.0)
    assert far[select_site(scores, GRID, distance_weight=0.0, **kw).index]
    assert near[select_site(scores, GRID, distance_weight=0.2, **kw).index]
    # equally safe patches: the nearer one, whatever the weight (ties go to the nearest)
    scores, far = _patch(far_centre, 6.0, safe=0.95)
    scores, near = _patch(near_centre, 6.0, safe=0.95, scores=scores)
    for w in (0.0, 0.1):
        a = select_site(scores, GRID, distance_weight=w, **kw)
        assert near[a.index]
        assert a == select_site(scores, GRID, distance_weight=w, **kw)   # deterministic


def test_select_site_rejects_bad_arguments():
    with pytest.raises(ConfigError, match="reach_m"):
        select_site(np.ones(GRID.shape), GRID, position_xy=(0, 0), reach_m=0.0)
    with pytest.raises(ConfigError, match="shape"):
        site_safety(np.ones((3, 3)), GRID, radius_m=1.0)
