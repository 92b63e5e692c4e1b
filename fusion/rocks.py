"""Rock detection from cast shadows under a known sun (paper f5, Eq. 5).

A rock of height ``h`` on level ground casts a shadow of length
``h / tan(elevation)`` along the anti-sun direction, so the detector measures
each shadow's length from the lit/shadow boundary on the sun side to the
shadow's tip and returns ``height = length * gsd * tan(elevation)``.

Lengths are measured to a fraction of a pixel: the image is divided by its
local background and turned into a *darkness* fraction (0 on lit ground, 1 at
the shadow level), and the darkness is integrated along lines parallel to the
sun direction through the shadow region (bilinear samples, 0.25 px steps).
The longest line (mean of the two longest, to damp noise) gives the length:
the line through the rock's highest point.  The measured dark run starts at
the rock's own lit/shadow boundary (its terminator), so for a flat-topped rock
the estimate is exact; for a rounded rock it reads low by the part of the
rock between its top and its terminator (``rock_model="dome"`` corrects for a
hemisphere-like profile, see :func:`detect_rocks`).

Shadows at least 8 px wide that pair with a highlight on their anti-sun side
and whose sun-side edge bulges toward the sun like a rim
(:func:`~landsafe.fusion.craters.sun_side_curvature` >= 0.5) are crater walls,
not rocks
(:func:`landsafe.fusion.craters.pair_shadows_with_highlights`), and are
dropped unless ``keep_crater_shadows``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage

from landsafe.fusion.craters import (
    _check_inputs,
    _regions,
    background_ratio,
    pair_shadows_with_highlights,
    sun_side_curvature,
    sun_vector_image,
)
from landsafe.terrain.config import ConfigError
from landsafe.terrain.index import pairs_grid

__all__ = ["Rock", "detect_rocks", "footprint_rock_height", "rock_map"]


@dataclass(frozen=True)
class Rock:
    """One detected rock.

    Attributes
    ----------
    row, col : float
        Estimated centre of the rock, pixels (pixel (r, c) spans [r, r+1) × [c, c+1)).
    height : float
        Estimated height, metres.
    width_px : float
        Shadow width across the sun direction, pixels (about the rock's width).
    shadow_length_px : float
        Measured dark length along the sun direction, pixels.
    """

    row: float
    col: float
    height: float
    width_px: float
    shadow_length_px: float

    def to_dict(self) -> dict:
        return asdict(self)


def _shadow_level(ratio: np.ndarray, threshold: float) -> float:
    """Typical background ratio inside shadows (the ambient light level)."""
    dark = ratio[ratio < 0.5 * threshold]
    return float(np.median(dark)) if dark.size >= 8 else 0.0


def detect_rocks(
    image,
    sun_azimuth_rad: float,
    sun_elevation_rad: float,
    gsd: float,
    *,
    shadow_ratio: float = 0.55,
    min_shadow_px: int = 2,
    min_length_px: float = 1.5,
    max_width_px: float | None = None,
    rock_model: str = "flat",
    keep_crater_shadows: bool = False,
    background_block: int = 32,
    min_height_width_ratio: float = 0.2,
    max_height_width_ratio: float = 1.0,
) -> list[Rock]:
    """Detect rocks from their cast shadows and estimate their heights.

    Parameters
    ----------
    image : ndarray (rows, cols)
        Linear camera intensity; NaN pixels are ignored.
    sun_azimuth_rad : float
        Direction toward the sun in the image, radians from +column toward
        image up (−row).
    sun_elevation_rad : float
        Sun elevation, radians in (0, pi/2).
    gsd : float
        Ground sample distance, metres per pixel.
    shadow_ratio : float
        A pixel is shadow when ``image / background < shadow_ratio``.
    min_shadow_px : int
        Smallest shadow region kept, pixels.
    min_length_px : float
        Shortest measured shadow kept, pixels (shorter dark specks: facets of
        a rock's lit side, texture of the ground; their heights are noise).
    max_width_px : float, optional
        Widest shadow kept (default: a quarter of the image's smaller side).
    rock_model : {"flat", "dome"}
        ``"flat"``: height = dark length × gsd × tan(elevation) (exact for a
        flat-topped rock).  ``"dome"``: the same divided by
        ``(1 + cos(elevation)) / 2`` (exact for a sphere resting on the ground,
        whose terminator sits below its top).
    keep_crater_shadows : bool
        Keep shadows that pair with a highlight (crater walls).
    background_block : int
        Tile side of the background estimate, pixels.
    min_height_width_ratio : float
        Smallest ``height / width`` of a kept rock (the height its shadow's
        length implies over the shadow's width across the sun).  Rocks are
        compact (a half-buried boulder stands 0.3-0.5 of its diameter; the
        terminator makes the measured height read somewhat low): a wide, short
        shadow is the self-shadow of a terrain ridge or hummock under a low
        sun, whose "height" would otherwise read as a rock's (its length grows
        with the relief, its width with the ridge's extent across the sun).
        0 keeps every shadow.
    max_height_width_ratio : float
        A dark run no longer than the shadow is wide may be the rock's own
        shaded side rather than its cast shadow (under a high sun the cast
        shadow hides behind the body, and ``tan(elevation)`` turns a 3 px speck
        into metres): its height is capped at this multiple of the width
        (``width × gsd``; a sphere on the ground stands as tall as it is wide).
        ``inf``: no cap.

    Returns
    -------
    list of Rock, tallest first.
    """
    img = _check_inputs(image, sun_elevation_rad, gsd)
    if rock_model not in ("flat", "dome"):
        raise ConfigError(f"rock_model = {rock_model!r}: expected one of 'flat', 'dome'")
    if not np.isfinite(img).any():
        return []
    h, w = img.shape
    max_w = float(max_width_px) if max_width_px else 0.25 * min(h, w)
    ratio = background_ratio(img, block=background_block)
    finite = np.isfinite(ratio)
    sun = sun_vector_image(sun_azimuth_rad)
    u_dir = -sun  # along the shadow
    v_dir = np.array([-u_dir[1], u_dir[0]])
    shadows = _regions(finite & (ratio < shadow_ratio), u_dir, max(1, int(min_shadow_px)))
    shadows = [s for s in shadows if s.width <= max_w]
    if not shadows:
        return []
    if not keep_crater_shadows:
        # a crater wall's shadow pairs with the far wall's highlight *and* starts at a
        # rim that bulges toward the sun; a rock's shadow, even when some bright
        # ground or the next rock's lit face lies down-sun of it, curves the other way
        big = [sh for sh in shadows if sh.width >= 8]
        crater_like = set()
        if big:
            highs = _regions(finite & (ratio > 1.2), u_dir, 2)
            crater_like = {id(sh) for sh, _, _ in pair_shadows_with_highlights(big, highs)
                           if sun_side_curvature(sh, u_dir) >= 0.5}
        shadows = [s for s in shadows if id(s) not in crater_like]
        if not shadows:  # every shadow was a crater wall
            return []
    level = _shadow_level(ratio, shadow_ratio)  # NaN is never below the threshold
    dark = np.where(finite, ratio, np.float32(1.0))  # then (1 - ratio) / (1 - level), in place
    np.subtract(np.float32(1.0), dark, out=dark)
    dark /= max(1e-3, 1.0 - level)
    np.clip(dark, 0.0, 1.0, out=dark)
    tan_el = np.tan(float(sun_elevation_rad))
    model = 1.0 if rock_model == "flat" else 0.5 * (1.0 + np.cos(float(sun_elevation_rad)))
    step = 0.25
    # Lines parallel to the sun direction, 0.5 px apart, across each region (pixel
    # centres at +0.5), from 1.5 px before its sun-side edge to 1.5 px past its tip;
    # all regions' samples in one bilinear interpolation call.
    grids, pts_all = [], []
    for s in shadows:
        rc = np.c_[s.rows, s.cols] + 0.5
        u = rc @ u_dir
        v = rc @ v_dir
        vs = np.arange(v.min(), v.max() + 1e-9, 0.5)
        ts = np.arange(u.min() - 1.5, u.max() + 1.5 + 1e-9, step)
        grids.append((vs, ts, float(v.max() - v.min() + 1.0)))
        pts_all.append((vs[:, None, None] * v_dir + ts[None, :, None] * u_dir).reshape(-1, 2))
    pts = np.concatenate(pts_all)
    flat = ndimage.map_coordinates(dark, [pts[:, 0] - 0.5, pts[:, 1] - 0.5], order=1,
                                   mode="constant", cval=0.0)
    rocks = []
    offset = 0
    for vs, ts, width in grids:
        samples = flat[offset: offset + len(vs) * len(ts)].reshape(len(vs), len(ts))
        offset += len(vs) * len(ts)
        lengths = samples.sum(axis=1) * step
        top2 = np.partition(lengths, len(lengths) - 2)[-2:] if len(lengths) > 1 else lengths
        length = float(top2.mean())
        if length < min_length_px:
            continue
        height = length * gsd * tan_el / model
        if length * tan_el / model < min_height_width_ratio * width:
            continue  # too flat for a rock: a terrain (ridge) shadow
        if length < width:  # maybe the rock's shaded side: no taller than it is wide
            height = min(height, max_height_width_ratio * width * gsd)
        # The rock sits on the sun side of where the shadow begins: take the lines that
        # run through it (dark length >= 80 % of the longest), their lateral centre and
        # their median start, and step back half the rock's width toward the sun.
        through = lengths >= 0.8 * lengths.max()
        starts = np.sort(ts[np.argmax(samples[through] > 0.5, axis=1)])
        v_through = vs[through]
        rock_w = float(v_through[-1] - v_through[0] + 0.5)
        start = starts[len(starts) // 2]
        centre = v_through.mean() * v_dir + (start - 0.5 * rock_w) * u_dir
        rocks.append(Rock(float(centre[0]), float(centre[1]), float(height), width, length))
    rocks.sort(key=lambda r: -r.height)
    return rocks


def rock_map(rocks, shape, *, min_height: float = 0.0, margin_px=0.0) -> np.ndarray:
    """Boolean map of the pixels covered by rocks taller than ``min_height`` (Eq. 5).

    Each rock covers a disk of diameter ``width_px`` around its centre, widened
    by ``margin_px`` (pixels; a scalar or one value per rock): with the lander
    footprint radius as the margin, the map marks every pixel where a lander
    centred there would touch the rock (see :func:`extract_features`'s
    ``hazard_margin_m``).  ``margin_px = 0`` is Eq. 5 literally.
    """
    out = np.zeros(shape, dtype=bool)
    margins = np.broadcast_to(np.asarray(margin_px, dtype=float), (len(rocks),))
    for r, m in zip(rocks, margins, strict=True):
        if r.height <= min_height:
            continue
        rad = max(0.5, 0.5 * r.width_px) + max(0.0, float(m))
        r0, r1 = int(max(0, np.floor(r.row - rad))), int(min(shape[0], np.ceil(r.row + rad)))
        c0, c1 = int(max(0, np.floor(r.col - rad))), int(min(shape[1], np.ceil(r.col + rad)))
        if r0 >= r1 or c0 >= c1:
            continue
        yy, xx = np.mgrid[r0:r1, c0:c1] + 0.5
        out[r0:r1, c0:c1] |= (yy - r.row) ** 2 + (xx - r.col) ** 2 <= rad**2 + 0.25
    return out


def footprint_rock_height(x, y, diameter, height, grid, footprint_radius_m, *,
                          position: str = "cell", margin_m: float = 0.0) -> np.ndarray:
    """Tallest rock whose nominal disc a landing footprint in each cell touches, metres.

    The ground truth's rock rule (:mod:`landsafe.terrain.truth`) with given rocks
    (onboard: the detected ones, their estimated ground position, diameter and
    height): a footprint of radius ``R_f`` centred at ``p`` touches the disc of
    a rock at ``c`` of diameter ``D`` when ``|p - c| < R_f + D / 2 + margin_m``.

    Parameters
    ----------
    x, y, diameter, height : array_like (n,)
        Rock centres on the ground (m), diameters (m), heights (m).
    grid : SafetyGrid
    footprint_radius_m : float
        ``R_f`` (m).
    position : {"cell", "centre"}
        Where the footprint may be centred: ``"cell"`` anywhere in the cell
        (the distance from the rock to the cell square counts), ``"centre"``
        only at the cell centre.
    margin_m : float
        Extra reach (m), e.g. for the navigation error; 0 is the truth's rule.

    Returns
    -------
    ndarray (ny, nx) float64: the tallest such rock's height, 0 where none.
    """
    if position not in ("cell", "centre"):
        raise ConfigError(f"position = {position!r}: expected 'cell' or 'centre'")
    x, y, d, h = (np.asarray(v, dtype=np.float64).ravel() for v in (x, y, diameter, height))
    if not x.size == y.size == d.size == h.size:
        raise ValueError("footprint_rock_height: x, y, diameter, height differ in length")
    if not (np.isfinite(footprint_radius_m) and footprint_radius_m > 0 and margin_m >= 0):
        raise ValueError(f"footprint_radius_m = {footprint_radius_m!r}, margin_m = "
                         f"{margin_m!r}: expected metres > 0 and >= 0")
    out = np.zeros(grid.ny * grid.nx)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(d) & np.isfinite(h)
    if not ok.any():
        return out.reshape(grid.shape)
    x, y, d, h = x[ok], y[ok], d[ok], h[ok]
    reach = float(footprint_radius_m) + 0.5 * np.maximum(d, 0.0) + float(margin_m)
    half = 0.5 * grid.cell if position == "cell" else 0.0
    xs = grid.x0 + (np.arange(grid.nx) + 0.5) * grid.cell
    ys = grid.y0 + (np.arange(grid.ny) + 0.5) * grid.cell
    for cell, rock in pairs_grid(xs, ys, x, y, reach + half):  # the boxes: a superset
        dx = np.maximum(np.abs(xs[cell % grid.nx] - x[rock]) - half, 0.0)
        dy = np.maximum(np.abs(ys[cell // grid.nx] - y[rock]) - half, 0.0)
        hit = np.hypot(dx, dy) < reach[rock]
        np.maximum.at(out, cell[hit], h[rock[hit]])
    return out.reshape(grid.shape)
