"""Landing-site selection for closed-loop landing (onboard).

:func:`site_safety` turns a safety map into the safety of landing *at* each cell:
the worst score over the disc the lander may touch (its footprint radius plus the
navigation / dispersion margin), unknown if any of that disc is unobserved.
:func:`select_site` picks the cell to divert to within the divert envelope,
trading safety against divert distance.

Reads only a score grid (e.g. :meth:`SafetyMap.scores
<landsafe.fusion.temporal.SafetyMap.scores>`), its grid, the navigation estimate
and the lander spec; never ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter

from landsafe.terrain.config import ConfigError
from landsafe.terrain.grid import SafetyGrid
from landsafe.terrain.lander import LanderSpec

__all__ = ["DEFAULT_DISTANCE_WEIGHT", "Site", "disc_footprint", "select_site", "site_safety"]

#: Safety given up for a divert to the edge of the reach (score units per reach).
DEFAULT_DISTANCE_WEIGHT = 0.1


def disc_footprint(radius_m: float, cell: float) -> np.ndarray:
    """Bool ``(2k+1, 2k+1)`` mask of the cells whose centre lies within ``radius_m`` of the
    centre cell's centre (cell size ``cell``)."""
    if not (math.isfinite(radius_m) and radius_m >= 0.0):
        raise ConfigError(f"radius_m = {radius_m!r}: expected a number >= 0 (m)")
    k = int(math.floor(radius_m / cell + 1e-9))
    d = np.arange(-k, k + 1) * cell
    return (d[:, None] ** 2 + d[None, :] ** 2) <= radius_m ** 2 * (1.0 + 1e-12)


def site_safety(scores, grid: SafetyGrid, *, radius_m: float) -> np.ndarray:
    """Safety of landing at each cell: the minimum score over the disc of ``radius_m``.

    Parameters
    ----------
    scores : array (ny, nx)
        Safety per cell of ``grid`` (higher is safer), NaN where unobserved.
    grid : SafetyGrid
    radius_m : float
        Footprint radius plus the navigation / dispersion margin (m). The disc holds
        every cell whose centre lies within ``radius_m`` of the cell's centre.

    Returns
    -------
    array (ny, nx)
        ``min`` of ``scores`` over the disc; NaN where any cell of the disc is
        unobserved (NaN) or the disc leaves the grid: an unseen neighbour is not
        known to be safe.
    """
    s = np.asarray(scores, dtype=float)
    if s.shape != grid.shape:
        raise ConfigError(f"scores has shape {s.shape}; the grid is {grid.shape}")
    fp = disc_footprint(float(radius_m), grid.cell)
    # NaN and beyond-the-edge become -inf, which wins every minimum: unknown stays unknown
    low = minimum_filter(np.where(np.isnan(s), -np.inf, s), footprint=fp, mode="constant",
                         cval=-np.inf)
    return np.where(np.isneginf(low), np.nan, low)


@dataclass(frozen=True)
class Site:
    """A chosen landing site.

    ``x``, ``y``: the cell centre (terrain frame, m), or the current target when
    nothing was found; ``score``: its site safety (NaN if not found);
    ``distance_m``: from ``position_xy``; ``index``: the cell ``(j, i)`` (None if
    not found); ``n_candidates``: cells that qualified; ``found``.
    """

    x: float
    y: float
    score: float
    distance_m: float
    index: tuple[int, int] | None
    n_candidates: int
    found: bool


def select_site(scores, grid: SafetyGrid, *, position_xy, reach_m: float, lander=None,
                margin_m: float = 0.0, distance_weight: float = DEFAULT_DISTANCE_WEIGHT,
                min_score: float | None = None) -> Site:
    """The cell to land on: maximises ``site_safety - distance_weight * distance / reach_m``.

    Parameters
    ----------
    scores : array (ny, nx)
        Safety per cell of ``grid``, NaN where unobserved.
    grid : SafetyGrid
    position_xy : (float, float)
        The navigation-estimated ground point under the lander (or the current
        target), terrain frame (m): the centre of the divert envelope.
    reach_m : float > 0
        Divert envelope radius (m): candidates have their centre within it.
    lander : LanderSpec or its dict, optional
        Its footprint radius plus ``margin_m`` is the disc of :func:`site_safety`.
    margin_m : float >= 0
        Navigation / dispersion margin (m).
    distance_weight : float >= 0
        Safety traded for a divert to the edge of the reach (default 0.1).
    min_score : float, optional
        Candidates must also have ``site_safety >= min_score``.

    Returns
    -------
    Site
        Ties are broken toward the cell nearest ``position_xy``, then the lowest
        ``(j, i)``. Without a candidate: ``found=False`` at ``position_xy``.
    """
    lander = LanderSpec.coerce(lander)
    px, py = (float(v) for v in position_xy)
    if not (math.isfinite(reach_m) and reach_m > 0.0):
        raise ConfigError(f"reach_m = {reach_m!r}: expected a number > 0 (m)")
    if not (math.isfinite(margin_m) and margin_m >= 0.0):
        raise ConfigError(f"margin_m = {margin_m!r}: expected a number >= 0 (m)")
    if not (math.isfinite(distance_weight) and distance_weight >= 0.0):
        raise ConfigError(f"distance_weight = {distance_weight!r}: expected a number >= 0")
    safety = site_safety(scores, grid, radius_m=0.5 * lander.footprint_diameter_m + margin_m)
    xc, yc = grid.centers()
    dist = np.hypot(xc - px, yc - py)
    ok = np.isfinite(safety) & (dist <= reach_m)
    if min_score is not None:
        ok &= safety >= float(min_score)
    n = int(ok.sum())
    if n == 0:
        return Site(px, py, math.nan, 0.0, None, 0, False)
    j, i = np.nonzero(ok)
    objective = safety[j, i] - distance_weight * dist[j, i] / reach_m
    best = np.lexsort((i, j, dist[j, i], -objective))[0]   # last key sorts first
    jb, ib = int(j[best]), int(i[best])
    return Site(float(xc[jb, ib]), float(yc[jb, ib]), float(safety[jb, ib]),
                float(dist[jb, ib]), (jb, ib), n, True)
