"""Ground-truth landing safety per cell of a terrain-fixed grid (never from sensors).

Definition
----------
A lander (:class:`LanderSpec`) has a circular footprint of diameter ``D_f``
(radius ``R_f``). Each cell of a :class:`SafetyGrid` is represented by
``m x m`` candidate landing positions on a regular lattice inside it,
``m = clip(ceil(cell / R_f), 1, max_positions_per_axis)`` (spacing ``cell/m``,
positions at ``(k + 1/2) cell / m`` from the cell's south-west corner; with
``m = 1`` the position is the cell centre). A lander centred at a position is
judged on the terrain's rock-free surface (``terrain.ground_height`` when the
terrain has it, else ``terrain.height``), sampled on a square lattice of
spacing ``s <= D_f / 6`` (commensurate with the position spacing) at the
points within ``R_f`` of the position (about 28 samples; at least 9). A
position is unsafe

* by **slope** if the least-squares plane through those samples is inclined
  more than ``max_slope_deg``;
* by **roughness** if the RMS residual of that plane fit exceeds
  ``max_roughness_m``;
* by **rock** if a catalogued rock taller than ``max_rock_height_m`` has its
  centre closer than ``R_f + diameter / 2`` (the footprint touches its
  nominal disc);
* by **crater** if a catalogued crater deeper than ``min_crater_depth_m``
  (rim crest to floor) has its centre closer than ``R_f + diameter / 2`` (the
  footprint reaches inside the rim crest).

Terrains without a catalogue (e.g. an imported DEM) have no rock or crater
hazards; their rocks and pits show up through slope and roughness only.

A cell is **unsafe** if the fraction of its positions that are unsafe (any
hazard) is greater than ``unsafe_fraction`` (default 0: one unsafe position
makes the cell unsafe, i.e. "a lander aimed anywhere on the cell's lattice
would be safe" defines safe). Each hazard mask uses the same rule with that
hazard alone, so with ``unsafe_fraction = 0``,
``safe == ~(slope | rock | crater | roughness)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from landsafe.terrain.config import ConfigError
from landsafe.terrain.grid import SafetyGrid
from landsafe.terrain.index import pairs_points
from landsafe.terrain.lander import LanderSpec

__all__ = ["GroundTruth", "ground_truth", "candidate_positions"]

HAZARDS = ("slope", "rock", "crater", "roughness")
_MAX_SAMPLES = 4_000_000


@dataclass
class GroundTruth:
    """Per-cell labels, all arrays (ny, nx).

    Attributes
    ----------
    safe, slope, rock, crater, roughness : bool arrays
        Safe cells and per-hazard unsafe masks (see module docstring).
    unsafe_fraction : float32
        Fraction of the cell's candidate positions that are unsafe.
    slope_deg, roughness_m, rock_height_m : float32
        Worst value over the cell's positions: plane inclination (degrees),
        RMS plane residual (m), tallest catalogued rock touching the
        footprint (m, 0 if none).
    """

    safe: np.ndarray
    slope: np.ndarray
    rock: np.ndarray
    crater: np.ndarray
    roughness: np.ndarray
    unsafe_fraction: np.ndarray
    slope_deg: np.ndarray
    roughness_m: np.ndarray
    rock_height_m: np.ndarray
    grid: SafetyGrid
    lander: LanderSpec
    params: dict

    def arrays(self) -> dict[str, np.ndarray]:
        """The label arrays by name (for writing to disk)."""
        return {k: getattr(self, k) for k in ("safe", *HAZARDS, "unsafe_fraction", "slope_deg",
                                              "roughness_m", "rock_height_m")}


def candidate_positions(grid: SafetyGrid, lander: LanderSpec, *,
                        max_positions_per_axis: int = 4) -> tuple[np.ndarray, np.ndarray, int]:
    """Candidate landing positions of every cell (see module docstring).

    Returns
    -------
    x : ndarray, shape (nx * m,)
        Position x coordinates (m), cell ``i`` owning ``x[i*m:(i+1)*m]``.
    y : ndarray, shape (ny * m,)
        Position y coordinates (m), likewise per row of cells.
    m : int
        Positions per cell and axis.
    """
    m = _positions_per_axis(grid, lander, max_positions_per_axis)
    step = grid.cell / m
    x = grid.x0 + (np.arange(grid.nx * m) + 0.5) * step
    y = grid.y0 + (np.arange(grid.ny * m) + 0.5) * step
    return x, y, m


def _positions_per_axis(grid, lander, max_positions_per_axis) -> int:
    r = 0.5 * lander.footprint_diameter_m
    return int(min(max(math.ceil(grid.cell / r - 1e-9), 1), max_positions_per_axis))


def _footprint_lattice(step: float, radius: float):
    """Sample lattice of a footprint: (n, s, ox, oy).

    ``s = step / n <= radius / 3`` is the sample spacing (so a position
    spacing ``step`` is ``n`` samples), ``ox, oy`` the integer offsets (units
    of ``s``) of the samples within ``radius``.
    """
    n = max(1, math.ceil(step / (radius / 3.0) - 1e-9))
    s = step / n
    a = int(math.floor(radius / s + 1e-9))
    oa = np.arange(-a, a + 1)
    ox, oy = np.meshgrid(oa, oa)
    keep = ox ** 2 + oy ** 2 <= (radius / s) ** 2 + 1e-9
    return n, s, ox[keep], oy[keep]


def _surface_samples(terrain, px, py, n, s, ox, oy):
    """Heights (len(py), len(px), S) of the footprint samples of the lattice px x py.

    The samples of all positions lie on one tensor grid (shared x and y
    coordinates), evaluated in one call.
    """
    ix = (np.arange(px.size) * n)[:, None] + ox[None, :]
    iy = (np.arange(py.size) * n)[:, None] + oy[None, :]
    ux, cx = np.unique(ix, return_inverse=True)
    uy, cy = np.unique(iy, return_inverse=True)
    cx = cx.reshape(ix.shape)
    cy = cy.reshape(iy.shape)
    xs = px[0] + ux * s
    ys = py[0] + uy * s
    surface = getattr(terrain, "ground_height", None) or terrain.height
    h = np.asarray(surface(xs[None, :], ys[:, None]), dtype=np.float64)
    return h[cy[:, None, :], cx[None, :, :]]


def _plane_fit(z, offsets):
    """Least-squares plane per position: (slope rad, RMS residual m)."""
    design = np.column_stack([np.ones(len(offsets)), offsets])
    pinv = np.linalg.pinv(design)  # (3, S)
    coef = z @ pinv.T  # (..., 3)
    resid = z - coef @ design.T
    slope = np.arctan(np.hypot(coef[..., 1], coef[..., 2]))
    rough = np.sqrt(np.mean(resid * resid, axis=-1))
    return slope, rough


def _disc_hazard(px, py, cx, cy, reach, value):
    """Per position (flattened lattice px x py): max ``value`` of discs within ``reach``."""
    gx = np.broadcast_to(px[None, :], (py.size, px.size)).ravel()
    gy = np.broadcast_to(py[:, None], (py.size, px.size)).ravel()
    out = np.zeros(gx.size)
    for p, d in pairs_points(gx, gy, cx, cy, reach):
        hit = np.hypot(gx[p] - cx[d], gy[p] - cy[d]) < reach[d]
        np.maximum.at(out, p[hit], value[d[hit]])
    return out.reshape(py.size, px.size)


def ground_truth(terrain, grid: SafetyGrid, lander: LanderSpec | None = None, *,
                 unsafe_fraction: float = 0.0,
                 max_positions_per_axis: int = 4) -> GroundTruth:
    """Label every cell of ``grid`` from the true ``terrain`` (module docstring).

    Parameters
    ----------
    terrain : object with ``height(x, y)``
        Optionally ``ground_height(x, y)`` (rock-free surface) and
        ``catalogue`` (``.rocks``, ``.craters``).
    grid : SafetyGrid
    lander : LanderSpec, optional
        Defaults to ``LanderSpec()``.
    unsafe_fraction : float in [0, 1)
        A cell is unsafe when more than this fraction of its positions is.
    max_positions_per_axis : int >= 1
        Bound on candidate positions per cell and axis.

    Returns
    -------
    GroundTruth
    """
    lander = lander if lander is not None else LanderSpec()
    if not 0.0 <= unsafe_fraction < 1.0:
        raise ConfigError(f"unsafe_fraction = {unsafe_fraction!r}: expected a number in [0, 1)")
    if int(max_positions_per_axis) < 1:
        raise ConfigError(f"max_positions_per_axis = {max_positions_per_axis!r}: "
                          "expected an integer >= 1")
    px, py, m = candidate_positions(grid, lander, max_positions_per_axis=max_positions_per_axis)
    radius = 0.5 * lander.footprint_diameter_m
    n, s, ox, oy = _footprint_lattice(grid.cell / m, radius)
    offsets = np.column_stack([ox * s, oy * s])
    slope = np.empty((py.size, px.size))
    rough = np.empty((py.size, px.size))
    rows = max(1, _MAX_SAMPLES // (px.size * len(ox)))  # bound memory on huge grids
    for r0 in range(0, py.size, rows):
        z = _surface_samples(terrain, px, py[r0:r0 + rows], n, s, ox, oy)
        slope[r0:r0 + rows], rough[r0:r0 + rows] = _plane_fit(z, offsets)
    pos = {
        "slope": slope > math.radians(lander.max_slope_deg),
        "roughness": rough > lander.max_roughness_m,
    }
    cat = getattr(terrain, "catalogue", None)
    rocks = list(getattr(cat, "rocks", ()) or ())
    craters = list(getattr(cat, "craters", ()) or ())
    rock_h = np.zeros_like(slope)
    if rocks:
        ra = np.array([[r.x, r.y, r.diameter, r.height] for r in rocks], dtype=np.float64)
        rock_h = _disc_hazard(px, py, ra[:, 0], ra[:, 1], radius + 0.5 * ra[:, 2], ra[:, 3])
    pos["rock"] = rock_h > lander.max_rock_height_m
    pos["crater"] = np.zeros_like(pos["slope"])
    if craters:
        ca = np.array([[c.x, c.y, c.diameter, c.depth] for c in craters], dtype=np.float64)
        deep = ca[:, 3] > lander.min_crater_depth_m
        if deep.any():
            ca = ca[deep]
            pos["crater"] = _disc_hazard(px, py, ca[:, 0], ca[:, 1], radius + 0.5 * ca[:, 2],
                                         np.ones(len(ca))) > 0

    def per_cell(a, how):
        b = a.reshape(grid.ny, m, grid.nx, m)
        return getattr(b, how)(axis=(1, 3))

    any_unsafe = pos["slope"] | pos["roughness"] | pos["rock"] | pos["crater"]
    frac = per_cell(any_unsafe.astype(np.float64), "mean")
    masks = {k: per_cell(v.astype(np.float64), "mean") > unsafe_fraction for k, v in pos.items()}
    return GroundTruth(
        safe=~(frac > unsafe_fraction),
        slope=masks["slope"], rock=masks["rock"], crater=masks["crater"],
        roughness=masks["roughness"],
        unsafe_fraction=frac.astype(np.float32),
        slope_deg=np.degrees(per_cell(slope, "max")).astype(np.float32),
        roughness_m=per_cell(rough, "max").astype(np.float32),
        rock_height_m=per_cell(rock_h, "max").astype(np.float32),
        grid=grid, lander=lander,
        params={"unsafe_fraction": float(unsafe_fraction), "positions_per_axis": m,
                "samples_per_footprint": int(len(ox)), "sample_spacing_m": float(s)},
    )
