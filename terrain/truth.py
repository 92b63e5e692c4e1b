"""Ground-truth landing safety per cell of a safety grid (never from sensors).

Footprint
---------
A lander (:class:`LanderSpec`) has a circular footprint of diameter ``D_f``
(radius ``R_f``). A lander centred at a landing position is judged on the
terrain's rock-free surface (``terrain.ground_height`` when the terrain has it,
else ``terrain.height``), sampled on a square lattice of spacing
``s <= D_f / 6`` at the points within ``R_f`` of the position (29 samples at
``s = D_f / 6``, more when ``s`` is smaller). A position is unsafe

* by **slope** if the least-squares plane through those samples is inclined
  more than ``max_slope_deg``;
* by **roughness** if the RMS residual of that plane fit exceeds
  ``max_roughness_m``;
* by **rock** if a catalogued rock taller than ``max_rock_height_m`` has its
  centre closer than ``R_f + diameter / 2`` (the footprint touches its
  nominal disc);
* by **crater** if a catalogued crater deeper than ``min_crater_depth_m``
  (rim crest to floor) has its centre closer than ``R_f + diameter / 2``.

The sample offsets are symmetric, so the plane fit decouples into moments
(``a = sum z / N``, ``b = sum(dx z) / sum(dx^2)``, ``c`` likewise,
``RSS = sum z^2 - N a^2 - b^2 sum dx^2 - c^2 sum dy^2``, with ``z`` taken
relative to the centre sample for precision); heights are sampled once per
tensor grid and shared between positions. Terrains without a catalogue (a
bare imported DEM) have no rock or crater hazards; their rocks and pits show up
through slope and roughness only.

Landing positions per cell
--------------------------
With ``m = ceil(cell / R_f)``:

* ``m <= 16`` (``max_positions_per_axis``): the full lattice of ``m x m``
  positions at ``(k + 1/2) cell / m`` from the cell's south-west corner
  (spacing ``<= R_f``); ``fraction_se = 0``.
* larger cells (tier 1, 64-128 m): stratified jittered random positions. A
  first set of 8 x 8 strata (one uniform position per stratum); while the
  Agresti-Coull standard error of the cell's unsafe fraction,
  ``sqrt(p~ (1 - p~) / n~)`` with ``n~ = n + 1.96^2``,
  ``p~ = (X + 1.96^2 / 2) / n~``, exceeds :data:`SE_TARGET` = 0.02, a further
  independent stratified set of ``k x k`` strata is added, ``k`` the smallest
  of :data:`_ADD_STRATA` that reaches the number of positions the current
  estimate needs (all sets of a cell are pooled). Every ``n >= 622`` meets the
  target for any fraction, so a cell gets 68 (all safe) to at most 640 random
  positions and reports ``fraction_se <= 0.02``. Where the positions still
  needed would cost more height samples than the cell's full lattice
  (``m x m``, spacing ``<= R_f``, footprints sharing samples: a mixed 64 m
  cell), the cell takes the full lattice instead: exact, ``fraction_se = 0``.
  The jitter of each set is one pattern drawn from ``seed`` (default: derived
  from the grid, so a build is byte-reproducible) and shared by the cells, so
  whole cell rows and columns evaluate on tensor grids; sets added to cells
  with strata at most 5 samples apart are randomly shifted ``k x k`` lattices
  (systematic sampling), whose footprints share samples.

A cell's ``unsafe_fraction`` is the share of its positions that are unsafe
(any cause), ``<cause>_fraction`` the share failing that cause,
``safe_fraction = 1 - unsafe_fraction``. The bool masks say whether *any*
position is unsafe (the ``unsafe_fraction`` argument raises that threshold):
``safe == ~(slope | rock | crater | roughness)``. Worst values (``slope_deg``,
``roughness_m``, ``rock_height_m``) are maxima over the positions. Tier 3
(cells no larger than a footprint) uses the binary ``safe``; the continuous
fraction is the target at tiers 1-2 (and stored at every tier).

Arbitrary positions
-------------------
:func:`position_safety` judges footprints centred anywhere (touchdown points
of a landing run) by the same rules and code: a candidate position of a cell
gets the verdict it has inside :func:`ground_truth` (same sample spacing).
:func:`safety_raster` does it on a regular raster (a "true map", a lookup of
touchdown outcomes), sharing height samples between footprints when the raster
spacing is a whole multiple of the sample spacing.

Pose-consistent labels (hazard-relative navigation)
---------------------------------------------------
The onboard grid (:func:`~landsafe.terrain.grid.frame_grid`) is laid out from
the navigation pose, and the lander guides relative to its own map, as
hazard-relative navigation does: a cell is where the sensors *saw* it. With
``observe`` (:func:`pose_mapping` / :func:`observed_ground_points`), every
landing position ``(x, y)`` of the onboard grid is replaced, before it is
judged, by the true ground point the sensors observed there: the point at the
nav ground estimate ``z = nav z - nav altitude`` is turned into a sensor-frame
direction with the nav pose, cast from the *true* pose and intersected with
the true surface. Each position is mapped on its own in cells of fewer than
4 x 4 lattice positions (tier 3) and on the random tier; larger lattices
(tier 2) move each cell's lattice by the displacement of the cell centre, so
its footprints share samples (near nadir the mapping changes by centimetres
across a cell: attitude error x cell size plus altitude error x cell / altitude).
Without ``observe`` the labels are terrain-fixed (the cell is the terrain area at
its nominal coordinates). Datasets store both
(``labels`` pose-consistent, ``labels_terrain`` terrain-fixed).

Assessable
----------
``assessable_<cause>`` is True where some active sensor that senses the cause
(:data:`~landsafe.terrain.resolvability.CAUSE_SENSORS`) resolves it at its
true ground spacing (:func:`~landsafe.terrain.resolvability.resolves`) and
its true view (:class:`SensorView`) contains the cell's whole footprint reach:
the disc around the cell's observed ground point (its centre, mapped with
``observe`` when given) of radius half the cell diagonal + ``R_f`` (+ the
largest catalogue rock radius for rocks). ``assessable`` is True where the cell
is assessable for every cause: a cell whose slope no active sensor resolves
cannot be judged safe whatever else is seen. So tiers 1-2 have no assessable
cells (the radar's 100-400 m baseline resolves no footprint-scale slope; the
camera alone sees rocks and craters, ``assessable_rock`` / ``_crater``), and in
tier 3 the assessable cells are those whose reach the lidar scan and the camera
both saw; False everywhere when no views are given.
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from landsafe.terrain.config import ConfigError
from landsafe.terrain.frames import observed_ground_points, project_points
from landsafe.terrain.grid import SafetyGrid
from landsafe.terrain.index import pairs_points
from landsafe.terrain.lander import LanderSpec
from landsafe.terrain.resolvability import CAUSE_SENSORS, resolves, sensor_spacing_m
from landsafe.terrain.tables import CAUSES

__all__ = ["GroundTruth", "SensorView", "ground_truth", "candidate_positions", "pose_mapping",
           "sensor_views", "assessable_masks", "position_safety", "safety_raster", "SE_TARGET"]

HAZARDS = ("slope", "rock", "crater", "roughness")
#: Standard error (Agresti-Coull) a randomly sampled cell's unsafe fraction must reach.
SE_TARGET = 0.02
_Z2 = 1.96 ** 2
_FIRST_STRATA = 8
_ADD_STRATA = (2, 3, 4, 6, 8, 12, 16, 20, 24)
_MAX_SAMPLES = 4_000_000
_TENSOR_MIN = 2500  # a cell raster of this many samples evaluates faster on its own grid
_MOVE_CELLS = 4  # pose-consistent lattices of >= 4 x 4 positions move cell by cell
_SHARED_STEPS = 5  # added sets share footprint samples when strata are <= 5 samples apart
_RANDOM_COST = 3.5  # a random position's sample costs about this many shared lattice samples
_FLOATS = ("unsafe_fraction", "safe_fraction", "slope_fraction", "roughness_fraction",
           "rock_fraction", "crater_fraction", "fraction_se", "slope_deg", "roughness_m",
           "rock_height_m")


@dataclass
class SensorView:
    """What one active sensor sees: true pose (world-from-sensor), image ``shape``
    (rows, cols), field of view across the columns (deg) and true ground spacing (m)."""

    name: str
    pose: np.ndarray
    shape: tuple[int, int]
    fov_deg: float
    spacing_m: float


def sensor_views(true_pose, altitude_m: float, active: Sequence[str],
                 sensors_meta: dict) -> list[SensorView]:
    """The :class:`SensorView` of each active sensor from the rig meta (``fov_deg``,
    ``shape``; a scanning lidar's ``scan_fov_deg``, nadir-centred) at the true pose
    and true altitude (m)."""
    out = []
    for name in active:
        m = sensors_meta[name]
        fov = float(m.get("scan_fov_deg") or m["fov_deg"])
        out.append(SensorView(name, np.asarray(true_pose, dtype=float),
                              tuple(int(v) for v in m["shape"]), fov,
                              sensor_spacing_m(name, altitude_m, m)))
    return out


def pose_mapping(nav_pose, true_pose, nav_altitude_m: float, surface) -> Callable:
    """``(x, y) -> (x_obs, y_obs)``: :func:`observed_ground_points` of a frame."""
    nav = np.asarray(nav_pose, dtype=float)
    z_nav = float(nav[2, 3]) - float(nav_altitude_m)
    return lambda x, y: observed_ground_points(nav, true_pose, x, y, z_nav, surface)


@dataclass
class GroundTruth:
    """Per-cell labels, all arrays (ny, nx) (see the module docstring).

    Attributes
    ----------
    safe, slope, rock, crater, roughness : bool
        Safe cells and per-cause unsafe masks (any position unsafe).
    unsafe_fraction, safe_fraction, <cause>_fraction : float32
        Shares (1) of the cell's landing positions unsafe / safe / failing a cause.
    fraction_se : float32
        Standard error of ``unsafe_fraction`` (0 on a full lattice).
    slope_deg, roughness_m, rock_height_m : float32
        Worst plane inclination (deg), RMS plane residual (m) and tallest
        catalogued rock touching a footprint (m, 0 if none) over the positions.
    assessable, assessable_<cause> : bool
        Whether the resolving sensors saw the whole footprint reach.
    """

    safe: np.ndarray
    slope: np.ndarray
    rock: np.ndarray
    crater: np.ndarray
    roughness: np.ndarray
    unsafe_fraction: np.ndarray
    safe_fraction: np.ndarray
    slope_fraction: np.ndarray
    roughness_fraction: np.ndarray
    rock_fraction: np.ndarray
    crater_fraction: np.ndarray
    fraction_se: np.ndarray
    slope_deg: np.ndarray
    roughness_m: np.ndarray
    rock_height_m: np.ndarray
    assessable: np.ndarray
    assessable_slope: np.ndarray
    assessable_roughness: np.ndarray
    assessable_rock: np.ndarray
    assessable_crater: np.ndarray
    grid: SafetyGrid
    lander: LanderSpec
    params: dict

    def arrays(self) -> dict[str, np.ndarray]:
        """The label arrays by name (for writing to disk)."""
        keys = ("safe", *HAZARDS, *_FLOATS, "assessable", *(f"assessable_{c}" for c in CAUSES))
        return {k: getattr(self, k) for k in keys}


def candidate_positions(grid: SafetyGrid, lander: LanderSpec, *,
                        max_positions_per_axis: int = 16) -> tuple[np.ndarray, np.ndarray, int]:
    """Lattice landing positions of every cell (cells with ``m <= max_positions_per_axis``).

    Returns ``(x (nx * m,), y (ny * m,), m)``: coordinates (m), cell ``i`` owning
    ``x[i*m:(i+1)*m]``, and positions per cell and axis.
    """
    m = _positions_per_axis(grid, lander)
    if m > max_positions_per_axis:
        raise ConfigError(f"cells of {grid.cell} m need {m} positions per axis, more than "
                          f"max_positions_per_axis = {max_positions_per_axis} (random tier)")
    step = grid.cell / m
    x = grid.x0 + (np.arange(grid.nx * m) + 0.5) * step
    y = grid.y0 + (np.arange(grid.ny * m) + 0.5) * step
    return x, y, m


def _positions_per_axis(grid, lander) -> int:
    return max(math.ceil(grid.cell / (0.5 * lander.footprint_diameter_m) - 1e-9), 1)


def _offsets(s: float, radius: float):
    """Integer sample offsets (units of ``s``) within ``radius``: (ox, oy)."""
    a = int(math.floor(radius / s + 1e-9))
    oa = np.arange(-a, a + 1)
    ox, oy = np.meshgrid(oa, oa)
    keep = ox ** 2 + oy ** 2 <= (radius / s) ** 2 + 1e-9
    return ox[keep], oy[keep]


def _surface(terrain):
    return getattr(terrain, "ground_height", None) or terrain.height


class _Fit:
    """Plane-fit moments over symmetric offsets (``ox``, ``oy`` in units of ``s`` m)."""

    def __init__(self, ox, oy, s):
        self.ox, self.oy, self.s = ox, oy, s
        self.n = len(ox)
        self.sxx = float((ox.astype(float) ** 2).sum())
        self.syy = float((oy.astype(float) ** 2).sum())

    def __call__(self, get):
        """``get(dx, dy)`` -> heights at that offset of every position; (slope rad, RMS m)."""
        h0 = get(0, 0)
        s0 = s1x = s1y = s2 = 0.0
        for dx, dy in zip(self.ox.tolist(), self.oy.tolist(), strict=True):
            z = get(dx, dy) - h0
            s0 = s0 + z
            s1x = s1x + dx * z
            s1y = s1y + dy * z
            s2 = s2 + z * z
        a = s0 / self.n
        b = s1x / self.sxx  # per sample step
        c = s1y / self.syy
        rss = s2 - self.n * a * a - b * b * self.sxx - c * c * self.syy
        slope = np.arctan(np.hypot(b, c) / self.s)
        return slope, np.sqrt(np.maximum(rss, 0.0) / self.n)


def _fit_lattice(surface, fit, px, py, n):
    """Fits of the tensor lattice px x py (spacing ``n`` samples): (Py, Px) each."""
    a = int(max(np.abs(fit.ox).max(), 1))
    s = fit.s
    xs = px[0] + (np.arange((px.size - 1) * n + 1 + 2 * a) - a) * s
    slope = np.empty((py.size, px.size))
    rough = np.empty_like(slope)
    rows = max(1, _MAX_SAMPLES // (xs.size * n))
    for r0 in range(0, py.size, rows):
        r1 = min(r0 + rows, py.size)
        ys = py[r0] + (np.arange((r1 - r0 - 1) * n + 1 + 2 * a) - a) * s
        h = np.asarray(surface(xs[None, :], ys[:, None]), dtype=np.float64)
        ny_, nx_ = (r1 - r0 - 1) * n + 1, (px.size - 1) * n + 1

        def get(dx, dy, h=h, ny_=ny_, nx_=nx_):
            return h[a + dy:a + dy + ny_:n, a + dx:a + dx + nx_:n]

        slope[r0:r1], rough[r0:r1] = fit(get)
    return slope, rough


def _fit_points(surface, fit, x, y):
    """Fits at scattered positions (P,): (slope, rough) each (P,)."""
    slope = np.empty(x.size)
    rough = np.empty(x.size)
    dx = fit.ox * fit.s
    dy = fit.oy * fit.s
    idx = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(fit.ox, fit.oy, strict=True))}
    step = max(1, _MAX_SAMPLES // fit.n)
    for p0 in range(0, x.size, step):
        xx = x[p0:p0 + step, None] + dx[None, :]
        yy = y[p0:p0 + step, None] + dy[None, :]
        h = np.asarray(surface(xx.ravel(), yy.ravel()), dtype=np.float64).reshape(xx.shape)
        slope[p0:p0 + step], rough[p0:p0 + step] = fit(lambda a, b, h=h: h[:, idx[(a, b)]])
    return slope, rough


def _fit_cells_moved(surface, fit, grid, m, n, ddx, ddy, cells=None):
    """Lattice fits of ``cells`` (flat ids, default all), each moved by its (ddx, ddy) (m).

    Returns positions and fits, each (ncells, m, m): x, y, slope, rough. A cell's
    samples lie on one local tensor grid, shared by its positions.
    """
    a = int(max(np.abs(fit.ox).max(), 1))
    step, span = grid.cell / m, (m - 1) * n + 1
    local = 0.5 * step + (np.arange(span + 2 * a) - a) * fit.s
    cells = np.arange(grid.nx * grid.ny) if cells is None else cells
    j, i = np.divmod(cells, grid.nx)
    ox = grid.x0 + i * grid.cell + ddx
    oy = grid.y0 + j * grid.cell + ddy
    out = [np.empty((j.size, m, m)) for _ in range(4)]
    # big rasters: one tensor call per cell; small ones: many cells per scattered call
    chunk = 1 if local.size ** 2 >= _TENSOR_MIN else max(1, _MAX_SAMPLES // local.size ** 2)
    for c0 in range(0, j.size, chunk):
        c = slice(c0, c0 + chunk)
        if chunk == 1:
            h = np.asarray(surface((ox[c0] + local)[None, :], (oy[c0] + local)[:, None]),
                           dtype=np.float64)[None]
        else:
            xx = np.broadcast_to((ox[c, None] + local)[:, None, :],
                                 (ox[c].size, local.size, local.size))
            yy = np.broadcast_to((oy[c, None] + local)[:, :, None], xx.shape)
            h = np.asarray(surface(xx.ravel(), yy.ravel()), dtype=np.float64).reshape(xx.shape)

        def get(dx, dy, h=h):
            return h[:, a + dy:a + dy + span:n, a + dx:a + dx + span:n]

        out[2][c], out[3][c] = fit(get)
        k = 0.5 * step + np.arange(m) * step
        out[0][c] = np.broadcast_to((ox[c, None] + k)[:, None, :], out[0][c].shape)
        out[1][c] = np.broadcast_to((oy[c, None] + k)[:, :, None], out[1][c].shape)
    return out


def _fit_tensor(surface, fit, xs, ys):
    """Fits of positions xs x ys (increasing, far apart), by one tensor call per sample row."""
    bands = {}
    for oy in np.unique(fit.oy).tolist():
        oxs = np.sort(fit.ox[fit.oy == oy])
        xx = (xs[:, None] + oxs[None, :] * fit.s).ravel()
        h = np.asarray(surface(xx[None, :], (ys + oy * fit.s)[:, None]), dtype=np.float64)
        bands[oy] = (h.reshape(ys.size, xs.size, oxs.size), {int(o): k for k, o in
                                                             enumerate(oxs.tolist())})

    def get(dx, dy):
        h, col = bands[dy]
        return h[:, :, col[dx]]

    return fit(get)


def _disc_hazard(gx, gy, cx, cy, reach, value):
    """Per position (flat arrays): max ``value`` of the discs within ``reach`` (0 if none)."""
    out = np.zeros(gx.size)
    for p, d in pairs_points(gx, gy, cx, cy, reach):
        hit = np.hypot(gx[p] - cx[d], gy[p] - cy[d]) < reach[d]
        np.maximum.at(out, p[hit], value[d[hit]])
    return out


class _Catalogue:
    def __init__(self, terrain, lander):
        cat = getattr(terrain, "catalogue", None)
        rocks = list(getattr(cat, "rocks", ()) or ())
        craters = list(getattr(cat, "craters", ()) or ())
        self.radius = 0.5 * lander.footprint_diameter_m
        self.rocks = np.array([[r.x, r.y, r.diameter, r.height] for r in rocks],
                              dtype=np.float64).reshape(-1, 4)
        self.max_rock_radius = max((getattr(r, "max_radius", 0.5 * r.diameter) for r in rocks),
                                   default=0.0)
        ca = np.array([[c.x, c.y, c.diameter, c.depth] for c in craters],
                      dtype=np.float64).reshape(-1, 4)
        self.craters = ca[ca[:, 3] > lander.min_crater_depth_m]

    def rock_height(self, x, y):
        r = self.rocks
        if not len(r):
            return np.zeros(x.size)
        return _disc_hazard(x, y, r[:, 0], r[:, 1], self.radius + 0.5 * r[:, 2], r[:, 3])

    def crater(self, x, y):
        c = self.craters
        if not len(c):
            return np.zeros(x.size, dtype=bool)
        return _disc_hazard(x, y, c[:, 0], c[:, 1], self.radius + 0.5 * c[:, 2],
                            np.ones(len(c))) > 0


def _judge(slope, rough, rock_h, crater, lander) -> dict:
    """Unsafe masks of positions by cause and ``any`` (the module docstring's four rules)."""
    bad = {"slope": slope > math.radians(lander.max_slope_deg),
           "roughness": rough > lander.max_roughness_m,
           "rock": rock_h > lander.max_rock_height_m,
           "crater": np.asarray(crater, dtype=bool)}
    bad["any"] = bad["slope"] | bad["roughness"] | bad["rock"] | bad["crater"]
    return bad


class _Tally:
    """Per-cell counts and maxima over evaluated positions."""

    def __init__(self, shape):
        self.shape = shape
        size = shape[0] * shape[1]
        self.n = np.zeros(size)
        self.count = {k: np.zeros(size) for k in ("any", *CAUSES)}
        self.worst = {k: np.zeros(size) for k in ("slope", "rough", "rock_h")}
        self.exact = np.zeros(size, dtype=bool)  # cells evaluated on their full lattice

    def add(self, cell, slope, rough, rock_h, crater, lander):
        cell = cell.ravel()
        bad = _judge(slope.ravel(), rough.ravel(), rock_h.ravel(), crater.ravel(), lander)
        size = self.n.size
        self.n += np.bincount(cell, minlength=size)
        for k, v in bad.items():
            self.count[k] += np.bincount(cell, weights=v, minlength=size)
        for k, v in (("slope", slope), ("rough", rough), ("rock_h", rock_h)):
            np.maximum.at(self.worst[k], cell, v.ravel())

    def reset(self, cells):
        """Forget what was tallied for ``cells`` (flat ids)."""
        for a in (self.n, *self.count.values(), *self.worst.values()):
            a[cells] = 0.0

    def se(self):
        nt = self.n + _Z2
        pt = (self.count["any"] + 0.5 * _Z2) / nt
        return np.where(self.exact, 0.0, np.sqrt(pt * (1.0 - pt) / nt))


def _needed_n(p):
    """Smallest n whose Agresti-Coull SE at fraction ``p`` is <= SE_TARGET (array)."""
    n = np.arange(1, 641, dtype=float)
    pt = (p[:, None] * n[None, :] + 0.5 * _Z2) / (n[None, :] + _Z2)
    ok = np.sqrt(pt * (1.0 - pt) / (n[None, :] + _Z2)) <= SE_TARGET
    return np.where(ok.any(axis=1), ok.argmax(axis=1) + 1, 640)


def _default_seed(grid: SafetyGrid) -> int:
    return zlib.crc32(json.dumps(grid.to_dict(), sort_keys=True).encode())


def _random_set(surface, grid, fit, cells, k, rng, observe):
    """Positions and fits of one stratified set (k x k strata) over ``cells`` (flat ids)."""
    u, v = rng.random((2, k, k))  # one jitter pattern per set, shared by the cells
    nx = grid.nx
    j, i = np.divmod(cells, nx)
    rows, cols = np.unique(j), np.unique(i)
    step = grid.cell / k
    ax = (np.arange(k)[None, :] + u) * step  # (b, a) offsets in the cell, m
    ay = (np.arange(k)[:, None] + v) * step
    radius = fit.s * 3.0
    n = math.ceil(step / fit.s - 1e-9)
    if observe is None and k > _FIRST_STRATA and n <= _SHARED_STEPS:
        # a randomly shifted k x k lattice per cell: its footprints share samples
        shift = rng.random(2) * step
        sub = _Fit(*_offsets(step / n, radius), step / n)
        out = []
        for c, jj, ii in zip(cells.tolist(), j.tolist(), i.tolist(), strict=True):
            px = grid.x0 + ii * grid.cell + shift[0] + np.arange(k) * step
            py = grid.y0 + jj * grid.cell + shift[1] + np.arange(k) * step
            sl, ro = _fit_lattice(surface, sub, px, py, n)
            out.append((np.full(k * k, c), np.tile(px, k), np.repeat(py, k), sl.ravel(),
                        ro.ravel()))
        return [np.concatenate(t) for t in zip(*out, strict=True)]
    if observe is None and cells.size >= max(16, 0.4 * rows.size * cols.size):
        keep = np.isin((rows[:, None] * nx + cols[None, :]).ravel(), cells)
        cid = (rows[:, None] * nx + cols[None, :]).ravel()[keep]
        out = []
        for b in range(k):
            for a in range(k):
                xs = grid.x0 + cols * grid.cell + ax[b, a]
                ys = grid.y0 + rows * grid.cell + ay[b, a]
                sl, ro = _fit_tensor(surface, fit, xs, ys)
                x = np.broadcast_to(xs[None, :], sl.shape).ravel()[keep]
                y = np.broadcast_to(ys[:, None], sl.shape).ravel()[keep]
                out.append((cid, x, y, sl.ravel()[keep], ro.ravel()[keep]))
        return [np.concatenate(t) for t in zip(*out, strict=True)]
    x = (grid.x0 + i * grid.cell)[:, None] + ax.ravel()[None, :]
    y = (grid.y0 + j * grid.cell)[:, None] + ay.ravel()[None, :]
    cid = np.repeat(cells, k * k)
    x, y = x.ravel(), y.ravel()
    if observe is not None:
        x, y = observe(x, y)
    sl, ro = _fit_points(surface, fit, x, y)
    return cid, x, y, sl, ro


def _lattice_cells(surface, grid, lander, cells, observe):
    """Full-lattice positions and fits of ``cells`` (flat ids): cid, x, y, slope, rough.

    With ``observe`` each cell's lattice moves with the displacement of its centre.
    """
    radius = 0.5 * lander.footprint_diameter_m
    m = _positions_per_axis(grid, lander)
    n = max(1, math.ceil(grid.cell / m / (radius / 3.0) - 1e-9))
    s = grid.cell / m / n
    fit = _Fit(*_offsets(s, radius), s)
    j, i = np.divmod(cells, grid.nx)
    ddx = ddy = np.zeros(cells.size)
    if observe is not None:
        cx, cy = grid.x0 + (i + 0.5) * grid.cell, grid.y0 + (j + 0.5) * grid.cell
        mx, my = observe(cx, cy)
        ddx, ddy = mx - cx, my - cy
    x, y, sl, ro = _fit_cells_moved(surface, fit, grid, m, n, ddx, ddy, cells)
    return np.repeat(cells, m * m), x.ravel(), y.ravel(), sl.ravel(), ro.ravel()


def _lattice_cost(grid, lander) -> float:
    """Height samples of one cell's full lattice (its footprints share samples)."""
    radius = 0.5 * lander.footprint_diameter_m
    m = _positions_per_axis(grid, lander)
    n = max(1, math.ceil(grid.cell / m / (radius / 3.0) - 1e-9))
    return float(((m - 1) * n + 1 + 2 * math.floor(radius / (grid.cell / m / n) + 1e-9)) ** 2)


def _random_tier(terrain, grid, lander, fit, cat, tally, observe, seed):
    surface = _surface(terrain)
    groups = [(_FIRST_STRATA, np.arange(grid.nx * grid.ny))]
    set_no = 0
    lattice_cost = _lattice_cost(grid, lander)
    while groups:
        for k, cells in groups:
            rng = np.random.default_rng([seed, set_no])
            cid, x, y, sl, ro = _random_set(surface, grid, fit, cells, k, rng, observe)
            tally.add(cid, sl, ro, cat.rock_height(x, y), cat.crater(x, y), lander)
            set_no += 1
        todo = np.flatnonzero(tally.se() > SE_TARGET)
        if not todo.size:
            break
        p = tally.count["any"][todo] / tally.n[todo]
        extra = np.maximum(_needed_n(p) - tally.n[todo], 1)
        # where the added positions would cost more height samples than the full lattice
        # (spacing <= R_f, footprints sharing samples), the cell takes its lattice: exact
        full = extra * fit.n * _RANDOM_COST >= lattice_cost
        if full.any():
            cells = todo[full]
            tally.reset(cells)
            cid, x, y, sl, ro = _lattice_cells(surface, grid, lander, cells, observe)
            tally.add(cid, sl, ro, cat.rock_height(x, y), cat.crater(x, y), lander)
            tally.exact[cells] = True
            todo, extra = todo[~full], extra[~full]
        sizes = np.array(_ADD_STRATA)
        ks = sizes[np.minimum(np.searchsorted(sizes ** 2, extra), sizes.size - 1)]
        groups = [(int(q), todo[ks == q]) for q in np.unique(ks)]


def ground_truth(terrain, grid: SafetyGrid, lander: LanderSpec | None = None, *,
                 unsafe_fraction: float = 0.0, max_positions_per_axis: int = 16,
                 observe: Callable | None = None, views: Sequence[SensorView] | None = None,
                 seed: int | None = None) -> GroundTruth:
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
        The bool masks are True where more than this share of positions fails.
    max_positions_per_axis : int >= 1
        Cells needing more lattice positions per axis are sampled randomly.
    observe : callable ``(x, y) -> (x, y)``, optional
        Maps each landing position (m) to the ground point judged there
        (:func:`pose_mapping`: pose-consistent labels); None = terrain-fixed.
    views : sequence of SensorView, optional
        The active sensors' true views, for the assessable masks.
    seed : int, optional
        Seed of the random positions (default derived from ``grid``).
    """
    lander = lander if lander is not None else LanderSpec()
    if not 0.0 <= unsafe_fraction < 1.0:
        raise ConfigError(f"unsafe_fraction = {unsafe_fraction!r}: expected a number in [0, 1)")
    if int(max_positions_per_axis) < 1:
        raise ConfigError(f"max_positions_per_axis = {max_positions_per_axis!r}: "
                          "expected an integer >= 1")
    radius = 0.5 * lander.footprint_diameter_m
    m = _positions_per_axis(grid, lander)
    cat = _Catalogue(terrain, lander)
    tally = _Tally(grid.shape)
    surface = _surface(terrain)
    seed = _default_seed(grid) if seed is None else int(seed)
    if m <= max_positions_per_axis:
        px, py, m = candidate_positions(grid, lander, max_positions_per_axis=m)
        n = max(1, math.ceil(grid.cell / m / (radius / 3.0) - 1e-9))
        s = grid.cell / m / n
        fit = _Fit(*_offsets(s, radius), s)
        cid = ((np.arange(py.size) // m)[:, None] * grid.nx
               + (np.arange(px.size) // m)[None, :]).ravel()
        x = np.broadcast_to(px[None, :], (py.size, px.size)).ravel()
        y = np.broadcast_to(py[:, None], (py.size, px.size)).ravel()
        if observe is None:
            slope, rough = _fit_lattice(surface, fit, px, py, n)
        elif m < _MOVE_CELLS:
            x, y = observe(x, y)
            slope, rough = _fit_points(surface, fit, x, y)
        else:  # each cell moved with the displacement of its centre
            cx, cy = (a.ravel() for a in grid.centers())
            mx, my = observe(cx, cy)
            x, y, slope, rough = (a.ravel() for a in _fit_cells_moved(
                surface, fit, grid, m, n, mx - cx, my - cy))
            cid = np.repeat(np.arange(grid.nx * grid.ny), m * m)
        tally.add(cid, slope, rough, cat.rock_height(x, y), cat.crater(x, y), lander)
        se = np.zeros(grid.shape)
        design = {"positions": "lattice", "positions_per_axis": m}
    else:
        s = radius / 3.0
        fit = _Fit(*_offsets(s, radius), s)
        _random_tier(terrain, grid, lander, fit, cat, tally, observe, seed)
        se = tally.se().reshape(grid.shape)
        design = {"positions": "stratified random", "seed": seed,
                  "se_target": SE_TARGET, "positions_max": int(tally.n.max()),
                  "positions_min": int(tally.n.min()), "lattice_cells": int(tally.exact.sum())}
    shape = grid.shape
    frac = {k: (v / tally.n).reshape(shape) for k, v in tally.count.items()}
    masks = {k: frac[k] > unsafe_fraction for k in CAUSES}
    centre = grid.centers()
    if observe is not None:
        centre = observe(centre[0].ravel(), centre[1].ravel())
        centre = (np.reshape(centre[0], shape), np.reshape(centre[1], shape))
    assess = assessable_masks(centre[0], centre[1], grid.cell, lander, views or (),
                              terrain.height, cat.max_rock_radius)
    return GroundTruth(
        safe=~(frac["any"] > unsafe_fraction),
        **masks,
        unsafe_fraction=frac["any"].astype(np.float32),
        safe_fraction=(1.0 - frac["any"]).astype(np.float32),
        **{f"{k}_fraction": frac[k].astype(np.float32) for k in CAUSES},
        fraction_se=se.astype(np.float32),
        slope_deg=np.degrees(tally.worst["slope"]).reshape(shape).astype(np.float32),
        roughness_m=tally.worst["rough"].reshape(shape).astype(np.float32),
        rock_height_m=tally.worst["rock_h"].reshape(shape).astype(np.float32),
        **assess,
        grid=grid, lander=lander,
        params={"unsafe_fraction": float(unsafe_fraction), **design,
                "samples_per_footprint": fit.n, "sample_spacing_m": float(s),
                "pose_consistent": observe is not None,
                "views": [v.name for v in views or ()]},
    )


def assessable_masks(cx, cy, cell: float, lander: LanderSpec, views: Sequence[SensorView],
                     surface, max_rock_radius: float = 0.0, *, n_edge: int = 32) -> dict:
    """``assessable`` and ``assessable_<cause>`` bool masks (module docstring).

    ``cx, cy`` (m) are the cells' observed ground points, ``cell`` the cell side
    (m), ``surface(x, y)`` the true height; a disc is in a view when ``n_edge``
    points of its rim (at their true heights) project inside the image, in front.
    """
    cx, cy = np.asarray(cx, dtype=float), np.asarray(cy, dtype=float)
    base = 0.5 * math.sqrt(2.0) * cell + 0.5 * lander.footprint_diameter_m
    ang = np.linspace(0.0, 2.0 * np.pi, n_edge, endpoint=False)
    out = {}
    for cause in CAUSES:
        reach = base + (max_rock_radius if cause == "rock" else 0.0)
        ex = cx[..., None] + reach * np.cos(ang)
        ey = cy[..., None] + reach * np.sin(ang)
        ez = None
        seen = np.zeros(cx.shape, dtype=bool)
        able = [v for v in views if v.name in CAUSE_SENSORS[cause]
                and resolves(v.name, cause, v.spacing_m, lander)]
        for v in able:
            if ez is None:
                ez = np.asarray(surface(ex, ey), dtype=float)
            rows, cols, depth = project_points(v.pose, np.stack([ex, ey, ez], axis=-1),
                                               v.shape, v.fov_deg)
            inside = ((depth > 0) & (rows >= 0) & (rows <= v.shape[0])
                      & (cols >= 0) & (cols <= v.shape[1]))
            seen |= inside.all(axis=-1)
        out[f"assessable_{cause}"] = seen
    # every cause must be resolved and seen: a cell whose slope nothing resolves
    # (tier 2: the radar baseline is 100-400 m) cannot be judged safe, whatever else
    overall = np.ones(cx.shape, dtype=bool)
    for cause in CAUSES:
        overall &= out[f"assessable_{cause}"]
    out["assessable"] = overall
    return out


# -- arbitrary positions (touchdown outcomes, true maps) -----------------------------

def _sample_fit(lander: LanderSpec, sample_spacing_m: float | None) -> _Fit:
    radius = 0.5 * lander.footprint_diameter_m
    s = radius / 3.0 if sample_spacing_m is None else float(sample_spacing_m)
    if not 0.0 < s <= radius / 3.0 * (1.0 + 1e-9):
        raise ConfigError(f"sample_spacing_m = {sample_spacing_m!r}: expected a number in "
                          f"(0, {radius / 3.0:g}] (footprint diameter / 6)")
    return _Fit(*_offsets(s, radius), s)


def _position_result(terrain, lander, x, y, slope, rough, shape) -> dict:
    cat = _Catalogue(terrain, lander)
    rock_h = cat.rock_height(x, y)
    bad = _judge(slope, rough, rock_h, cat.crater(x, y), lander)
    out = {"safe": ~bad["any"]}
    out.update({k: bad[k] for k in CAUSES})
    out["slope_deg"] = np.degrees(slope)
    out["roughness_m"] = np.asarray(rough, dtype=np.float64)
    out["rock_height_m"] = rock_h
    return {k: np.reshape(v, shape) for k, v in out.items()}


def position_safety(terrain, x, y, lander: LanderSpec | None = None, *,
                    sample_spacing_m: float | None = None) -> dict[str, np.ndarray]:
    """Ground-truth safety of a lander centred at arbitrary positions (not cells).

    The rules of the module docstring, the same code as :func:`ground_truth`
    applies to each of a cell's landing positions: a position of
    :func:`candidate_positions` is judged here exactly as there (with the
    grid's ``params["sample_spacing_m"]``).

    Parameters
    ----------
    terrain : object with ``height(x, y)``
        Optionally ``ground_height`` and ``catalogue`` (see :func:`ground_truth`).
    x, y : array_like
        Footprint centres (m, terrain frame), broadcast to one shape.
    lander : LanderSpec or its dict, optional
        Defaults to ``LanderSpec()``.
    sample_spacing_m : float, optional
        Footprint sample lattice spacing ``s`` (m), in ``(0, D_f / 6]``;
        default ``D_f / 6`` (29 samples per footprint).

    Returns
    -------
    dict of arrays shaped like the broadcast ``x, y``
        ``safe`` (bool, no cause fails), ``slope``, ``roughness``, ``rock``,
        ``crater`` (bool, True = unsafe by that cause); ``slope_deg`` (plane
        inclination, deg), ``roughness_m`` (RMS plane residual, m),
        ``rock_height_m`` (tallest catalogued rock touching the footprint, m,
        0 if none).
    """
    lander = LanderSpec.coerce(lander)
    fit = _sample_fit(lander, sample_spacing_m)
    x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    shape = x.shape
    px, py = x.ravel(), y.ravel()
    slope, rough = _fit_points(_surface(terrain), fit, px, py)
    return _position_result(terrain, lander, px, py, slope, rough, shape)


def safety_raster(terrain, x0: float, y0: float, spacing: float, nx: int, ny: int,
                  lander: LanderSpec | None = None, *,
                  sample_spacing_m: float | None = None) -> dict[str, np.ndarray]:
    """:func:`position_safety` on the raster ``x0 + i * spacing``, ``y0 + j * spacing``.

    Arrays are ``(ny, nx)``, row ``j`` at ``y0 + j * spacing`` (south first),
    column ``i`` at ``x0 + i * spacing``. When ``spacing`` is a whole multiple
    of the sample spacing, the footprints share one tensor lattice of height
    samples (fast: a 200 x 200 raster at 0.67 m is a 0.4 Mpx height grid);
    otherwise each position is sampled on its own. Same values as
    :func:`position_safety` at those positions either way.
    """
    lander = LanderSpec.coerce(lander)
    fit = _sample_fit(lander, sample_spacing_m)
    nx, ny, spacing = int(nx), int(ny), float(spacing)
    if nx < 1 or ny < 1:
        raise ConfigError(f"nx, ny = {nx}, {ny}: expected integers >= 1")
    if not (math.isfinite(spacing) and spacing > 0):
        raise ConfigError(f"spacing = {spacing!r}: expected a number > 0 (m)")
    px = float(x0) + np.arange(nx) * spacing
    py = float(y0) + np.arange(ny) * spacing
    x = np.broadcast_to(px[None, :], (ny, nx)).ravel()
    y = np.broadcast_to(py[:, None], (ny, nx)).ravel()
    surface = _surface(terrain)
    n = round(spacing / fit.s)
    if n >= 1 and abs(spacing / fit.s - n) < 1e-9:
        slope, rough = (a.ravel() for a in _fit_lattice(surface, fit, px, py, n))
    else:
        slope, rough = _fit_points(surface, fit, x, y)
    return _position_result(terrain, lander, x, y, slope, rough, (ny, nx))
