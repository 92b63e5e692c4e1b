"""The result of rendering one frame, and truth hazard masks per sensor pixel.

:class:`Observation` keeps what the spacecraft measures (sensor arrays and
the onboard-safe ``meta``; :class:`OnboardObservation` is that part alone)
apart from ``truth`` (scoring only).

Truth hazard masks (:func:`hazard_masks`): a sensor pixel is ``rock`` when
its true hit point lies inside the footprint of a catalogued rock (horizontal
distance to the rock centre <= its radius; ``max_radius`` when the rock has
an irregular outline), and ``crater`` when it lies inside a crater's rim
(distance <= diameter / 2). Large pixel sets (the camera) use a raster of
half the pixel spacing, so the masks are exact to about half a pixel. Every
rock and crater counts, whatever its size: thresholds belong to the labels
(``landsafe.terrain.ground_truth``). Without
a catalogue the masks are all False.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Observation", "OnboardObservation", "hazard_masks", "ONBOARD_ARRAYS"]

#: Sensor arrays of an observation (onboard-safe).
ONBOARD_ARRAYS = ("camera", "camera_counts", "lidar_range", "lidar_intensity", "radar_range",
                  "radar_waveform", "radar_window_start")


@dataclass(frozen=True, slots=True)
class OnboardObservation:
    """A frame's onboard view (rendered or stored): what the spacecraft measured, nothing true.

    The fields are those of :class:`Observation` that onboard code may read
    (:data:`ONBOARD_ARRAYS`) plus ``meta``: ``camera``, ``lidar_range``,
    ``lidar_intensity``, ``radar_range`` float32 arrays (NaN = invalid / inactive),
    ``camera_counts`` uint16 or None, ``radar_waveform`` (rows, cols, n_bins)
    and ``radar_window_start`` or None, ``meta`` the onboard-safe frame
    metadata (``meta.json["onboard"]``).

    There is no ``truth`` attribute and no reference back to the sample or
    its folder (frozen, slotted: none can be attached), so fusion code handed
    this object cannot reach the truth layers. :meth:`Observation.onboard`
    gives this view of a freshly rendered frame, ``Sample.observation`` of a
    stored one; evaluation code reads truth from ``Sample.truth``.
    """

    camera: np.ndarray
    camera_counts: np.ndarray | None
    lidar_range: np.ndarray
    lidar_intensity: np.ndarray
    radar_range: np.ndarray
    meta: dict
    radar_waveform: np.ndarray | None = None
    radar_window_start: np.ndarray | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        """Onboard sensor arrays by name (``None`` entries left out)."""
        return {k: getattr(self, k) for k in ONBOARD_ARRAYS if getattr(self, k) is not None}


@dataclass
class Observation:
    """One rendered frame.

    Attributes
    ----------
    camera : float32 (H, W)
        Linear image, calibrated radiance W m^-2 sr^-1 (NaN if inactive).
    camera_counts : uint16 (H, W) or None
        Quantised detector counts (None if inactive).
    lidar_range, lidar_intensity : float32 (rows, cols)
        Range along each scan ray (m) and relative return power (NaN = none).
    radar_range : float32 (rows, cols)
        Range along each beam axis (m, NaN = none).
    radar_waveform : float32 (rows, cols, n_bins) or None
        Return waveform of every beam; bin ``b`` spans ranges
        ``radar_window_start + [b, b+1) * bin_m``.
    radar_window_start : float32 (rows, cols) or None
    meta : dict
        Onboard-safe, JSON-able frame metadata (:func:`frame_meta`).
    truth : dict
        Scoring only: ``pose`` (true), ``altitude``, per sensor
        ``<sensor>_points`` (true hit XYZ, float32 (rows, cols, 3), NaN = miss),
        ``<sensor>_true_range``, ``hazards`` {sensor: {"rock", "crater"}},
        ``camera_radiance`` (noise-free), ``render`` (seeds, mesh).
    """

    camera: np.ndarray
    camera_counts: np.ndarray | None
    lidar_range: np.ndarray
    lidar_intensity: np.ndarray
    radar_range: np.ndarray
    meta: dict
    truth: dict = field(repr=False)
    radar_waveform: np.ndarray | None = field(default=None, repr=False)
    radar_window_start: np.ndarray | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        """Onboard sensor arrays by name (``None`` entries left out)."""
        return self.onboard().arrays()

    def onboard(self) -> OnboardObservation:
        """The onboard view of this frame: sensor arrays and meta, no truth."""
        return OnboardObservation(meta={k: v for k, v in self.meta.items() if k != "truth"},
                                  **{k: getattr(self, k) for k in ONBOARD_ARRAYS})

    def truth_arrays(self) -> dict[str, np.ndarray]:
        """Truth arrays by flat name (``hazards`` flattened to ``<sensor>_<kind>``)."""
        out = {}
        for k, v in self.truth.items():
            if isinstance(v, np.ndarray):
                out[k] = v
            elif k == "hazards":
                for s, masks in v.items():
                    for kind, m in masks.items():
                        out[f"{s}_{kind}"] = m
        return out


def _items_array(items, keys):
    rows = []
    for it in items:
        rows.append([float(it[k]) if isinstance(it, dict) else float(getattr(it, k))
                     for k in keys])
    return np.array(rows, dtype=float).reshape(-1, len(keys))


def _rock_radii(rocks):
    out = []
    for r in rocks:
        mr = r.get("max_radius") if isinstance(r, dict) else getattr(r, "max_radius", None)
        if mr is None:
            d = r["diameter"] if isinstance(r, dict) else r.diameter
            mr = 0.5 * float(d)
        out.append(float(mr))
    return np.array(out)


def _disc_mask(points_xy, centres, radii, cell=None):
    """True where a point lies within any disc (centre, radius).

    Exact (k-d tree over the points) for up to 20000 points; above that the
    discs are rasterised on a grid of ``cell`` metres (default: half the
    median point spacing) and each point looks up its cell, so a point within
    about half a pixel of a disc edge may be classified either way.
    """
    mask = np.zeros(len(points_xy), dtype=bool)
    good = np.all(np.isfinite(points_xy), axis=1)
    if len(centres) == 0 or not good.any():
        return mask
    pts = points_xy[good]
    lo, hi = pts.min(0), pts.max(0)
    near = np.all((centres + radii[:, None] >= lo) & (centres - radii[:, None] <= hi), axis=1)
    centres, radii = centres[near], radii[near]
    if len(centres) == 0:
        return mask
    sub = np.zeros(len(pts), dtype=bool)
    if len(pts) <= 20000 or cell is None:
        from scipy.spatial import cKDTree

        tree = cKDTree(pts)
        for c, r in zip(centres, radii, strict=True):
            idx = tree.query_ball_point(c, r)
            if idx:
                sub[idx] = True
    else:
        ext = hi - lo
        cell = max(float(cell), float(ext.max()) / 8192.0, 1e-6)
        nx, ny = (np.ceil(ext / cell).astype(int) + 1)
        raster = np.zeros((ny, nx), dtype=bool)
        for (cx, cy), r in zip(centres, radii, strict=True):
            i0 = max(int(np.floor((cx - r - lo[0]) / cell)), 0)
            i1 = min(int(np.ceil((cx + r - lo[0]) / cell)) + 1, nx)
            j0 = max(int(np.floor((cy - r - lo[1]) / cell)), 0)
            j1 = min(int(np.ceil((cy + r - lo[1]) / cell)) + 1, ny)
            if i0 >= i1 or j0 >= j1:
                continue
            xs = lo[0] + (np.arange(i0, i1) + 0.5) * cell - cx
            ys = lo[1] + (np.arange(j0, j1) + 0.5) * cell - cy
            raster[j0:j1, i0:i1] |= (xs[None, :] ** 2 + ys[:, None] ** 2) <= r * r
        ij = np.minimum(((pts - lo) / cell).astype(int), [nx - 1, ny - 1])
        sub = raster[ij[:, 1], ij[:, 0]]
    mask[good] = sub
    return mask


def _point_spacing(points) -> float | None:
    """Median horizontal distance between column neighbours of a (rows, cols, 3) grid."""
    if points.ndim != 3 or points.shape[1] < 2:
        return None
    d = np.linalg.norm(np.diff(points[..., :2], axis=1), axis=-1)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else None


def hazard_masks(terrain, points) -> dict[str, np.ndarray]:
    """Rock and crater masks at true hit ``points`` (..., 3) from ``terrain.catalogue``."""
    shape = points.shape[:-1]
    xy = np.asarray(points, dtype=float).reshape(-1, 3)[:, :2]
    cat = getattr(terrain, "catalogue", None)
    rocks = tuple(getattr(cat, "rocks", ()) or ()) if cat is not None else ()
    craters = tuple(getattr(cat, "craters", ()) or ()) if cat is not None else ()
    if cat is not None and hasattr(cat, "rock_array") and hasattr(cat, "crater_array"):
        ra, ca = cat.rock_array, cat.crater_array  # (n, 5): x, y, diameter, ...
        rc, rr = ra[:, :2], np.array([r.max_radius for r in rocks]) if rocks else ra[:, 2] / 2
        cc, cr = ca[:, :2], 0.5 * ca[:, 2]
    else:
        rc, rr = _items_array(rocks, ("x", "y")), _rock_radii(rocks)
        cc = _items_array(craters, ("x", "y"))
        cr = 0.5 * _items_array(craters, ("diameter",)).ravel()
    sp = _point_spacing(np.asarray(points))
    cell = None if sp is None else 0.5 * sp
    rock = _disc_mask(xy, rc, rr, cell)
    crater = _disc_mask(xy, cc, cr, cell)
    return {"rock": rock.reshape(shape), "crater": crater.reshape(shape)}
