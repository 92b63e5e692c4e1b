"""rock_height: the truth's footprint reach rule on hand-placed rocks (analytic geometry)."""

import numpy as np
import pytest

from landsafe.fusion.rocks import footprint_rock_height
from landsafe.terrain import SafetyGrid

R_F = 2.0


def test_small_cells_take_the_height_where_the_centre_is_within_reach():
    grid = SafetyGrid(x0=-10.0, y0=-10.0, cell=1.0, nx=20, ny=20)
    x, y, d, h = 3.3, -2.7, 1.2, 0.7
    got = footprint_rock_height([x], [y], [d], [h], grid, R_F, position="centre")
    xc, yc = grid.centers()
    inside = np.hypot(xc - x, yc - y) < R_F + d / 2
    assert 15 < inside.sum() < 30
    np.testing.assert_array_equal(got, np.where(inside, h, 0.0))


def test_large_cells_reach_from_anywhere_in_the_cell():
    """8 m cells: a rock on a row's centre line reaches R_f + D/2 + half a cell along it."""
    grid = SafetyGrid(x0=0.0, y0=0.0, cell=8.0, nx=12, ny=12)
    x, y, d, h = 45.0, 44.0, 2.0, 0.9  # on the centre line of row 5
    got = footprint_rock_height([x], [y], [d], [h], grid, R_F)
    xc, _ = grid.centers()
    row = np.abs(xc[5] - x) < R_F + d / 2 + grid.cell / 2
    np.testing.assert_array_equal(got[5], np.where(row, h, 0.0))
    # all cells: brute force over 161 x 161 landing positions per cell (edges included)
    t = np.linspace(0.0, grid.cell, 161)
    for j in range(grid.ny):
        for i in range(grid.nx):
            px = grid.x0 + i * grid.cell + t
            py = grid.y0 + j * grid.cell + t
            dist = np.hypot(px[None, :] - x, py[:, None] - y)
            if np.abs(dist.min() - (R_F + d / 2)) < 0.1:
                continue  # the reach circle grazes the cell: sampling decides
            assert got[j, i] == (h if dist.min() < R_F + d / 2 else 0.0), (j, i)


def test_tallest_of_overlapping_rocks_and_margin():
    grid = SafetyGrid(x0=-8.0, y0=-8.0, cell=2.0, nx=8, ny=8)
    got = footprint_rock_height([0.0, 1.0, np.nan], [0.0, 0.0, 0.0], [1.0, 0.6, 1.0],
                                [0.4, 0.8, 5.0], grid, R_F, position="centre")
    xc, yc = grid.centers()
    a = np.hypot(xc, yc) < R_F + 0.5
    b = np.hypot(xc - 1.0, yc) < R_F + 0.3
    np.testing.assert_array_equal(got, np.where(b, 0.8, np.where(a, 0.4, 0.0)))
    wider = footprint_rock_height([0.0], [0.0], [1.0], [0.4], grid, R_F, position="centre",
                                  margin_m=1.5)
    assert (wider > 0).sum() > (a.sum()) and np.all(wider[a] == 0.4)
    assert not footprint_rock_height([], [], [], [], grid, R_F).any()
    with pytest.raises(ValueError, match="position"):
        footprint_rock_height([0.0], [0.0], [1.0], [0.4], grid, R_F, position="corner")
