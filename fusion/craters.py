"""Crater detection from shadows and highlights under a known sun (paper f4, Eq. 4).

A bowl-shaped crater lit by a low sun shows two crescents on either side of
its centre: the wall nearer to the sun faces away from it and lies in shadow,
the far wall faces the sun and is brighter than the plains.  The detector

1. divides the image by a coarse local background (block medians), so that
   albedo and exposure changes do not matter;
2. labels shadow regions (ratio below ``shadow_ratio``) and highlight regions
   (ratio above ``highlight_ratio``);
3. pairs each shadow region with the highlight region that lies on its
   anti-sun side, about one shadow width away and laterally aligned with it;
4. fits an ellipse (``skimage.measure.EllipseModel``) to the outline of the
   convex hull of the pair, whose sun-side and anti-sun-side edges are the
   crater rim.

Image conventions: ``image[row, col]``; ``sun_azimuth_rad`` is the direction
toward the sun in the image, radians from the +column axis toward image up
(−row), as :func:`landsafe.fusion.camera_features.sun_in_image` returns it.
Ellipse centres are in pixel coordinates whose pixel ``(r, c)`` spans
``[r, r+1) × [c, c+1)`` (so the centre of pixel (0, 0) is (0.5, 0.5));
``theta`` is the angle of the ``a`` axis from the +column axis toward +row.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage
from skimage.measure import EllipseModel

from landsafe.terrain.config import ConfigError

__all__ = [
    "Crater",
    "detect_craters",
    "crater_map",
    "background_ratio",
    "sun_vector_image",
    "sun_side_curvature",
]


@dataclass(frozen=True)
class Crater:
    """One detected crater: an ellipse in image coordinates.

    Attributes
    ----------
    row, col : float
        Centre, pixels.
    a, b : float
        Semi-major and semi-minor axes, pixels (``a >= b``).
    theta : float
        Angle of the ``a`` axis from +column toward +row, radians.
    diameter_m : float
        ``2 sqrt(a b) * gsd``, metres.
    score : float
        Pairing quality in (0, 1] (1 = shadow and highlight perfectly aligned).
    """

    row: float
    col: float
    a: float
    b: float
    theta: float
    diameter_m: float
    score: float

    def to_dict(self) -> dict:
        return asdict(self)


def sun_vector_image(sun_azimuth_rad: float) -> np.ndarray:
    """Unit vector toward the sun in ``(row, col)`` image axes."""
    az = float(sun_azimuth_rad)
    return np.array([-np.sin(az), np.cos(az)])


def _check_inputs(image, sun_elevation_rad, gsd) -> np.ndarray:
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2:
        raise ConfigError(f"camera image: shape {img.shape!r}, expected (rows, cols)")
    if not (0.0 < float(sun_elevation_rad) < 0.5 * np.pi):
        raise ConfigError(f"sun_elevation_rad = {sun_elevation_rad!r}: expected radians in "
                          "(0, pi/2)")
    if not (float(gsd) > 0.0 and np.isfinite(gsd)):
        raise ConfigError(f"gsd = {gsd!r}: expected metres per pixel > 0")
    return img


def background_ratio(image: np.ndarray, *, block: int = 32) -> np.ndarray:
    """Image divided by its coarse local background level.

    The background is the median of each ``block × block`` tile (from a regular
    subsample of at most 16 × 16 of its pixels; robust to the shadows and
    highlights inside the tile), interpolated bilinearly back to full
    resolution.  NaN pixels stay NaN.

    Returns
    -------
    ndarray (rows, cols), float32; about 1 on lit plains, near 0 in shadow.
    """
    img = np.asarray(image, dtype=np.float32)
    h, w = img.shape
    block = int(max(4, min(block, h, w)))
    ty, tx = max(1, h // block), max(1, w // block)
    step = max(1, block // 16)
    crop = img[: ty * block, : tx * block].reshape(ty, block, tx, block)[:, ::step, :, ::step]
    samples = crop.transpose(0, 2, 1, 3).reshape(ty, tx, -1)
    if np.isnan(samples).any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN tiles: filled below
            tiles = np.nanmedian(samples, axis=2)
    else:
        tiles = np.sort(samples, axis=2)[..., samples.shape[2] // 2]  # (upper) median, fast
    good = np.isfinite(tiles) & (tiles > 0)
    if not good.any():
        return np.full_like(img, np.nan)
    if not good.all():  # fill empty tiles with the nearest good one
        _, (iy, ix) = ndimage.distance_transform_edt(~good, return_indices=True)
        tiles = tiles[iy, ix]
    t = tiles.astype(np.float32)
    # separable bilinear upsampling, tile centres at (k + 0.5) * block
    a = _interp_axis(t, w, block, axis=1)  # (ty, w): small
    bg = _interp_axis(a, h, block, axis=0)  # (h, w): row gathers are contiguous copies
    return img / bg


def _interp_axis(t: np.ndarray, n: int, block: int, axis: int) -> np.ndarray:
    m = t.shape[axis]
    pos = np.clip((np.arange(n) + 0.5) / block - 0.5, 0, m - 1)
    i0 = np.minimum(pos.astype(int), max(m - 2, 0))
    i1 = np.minimum(i0 + 1, m - 1)
    f = (pos - i0).astype(np.float32)
    if axis == 0:  # full-size output: the same products, in place (no temporaries)
        out = t[i0]
        out *= (1 - f)[:, None]
        hi = t[i1]
        hi *= f[:, None]
        out += hi
        return out
    return t[:, i0] * (1 - f)[None, :] + t[:, i1] * f[None, :]


@dataclass
class _Region:
    label: int
    slices: tuple | None
    rows: np.ndarray  # pixel rows (centres at +0.5 applied later)
    cols: np.ndarray
    u_min: float  # extent along the anti-sun axis, pixels
    u_max: float
    v_min: float  # extent across it
    v_max: float
    cu: float  # centroid along / across
    cv: float

    @property
    def width(self) -> float:
        return self.v_max - self.v_min + 1.0

    @property
    def length(self) -> float:
        return self.u_max - self.u_min + 1.0


def _regions(mask: np.ndarray, u_dir: np.ndarray, min_area: int) -> list[_Region]:
    """Connected regions of ``mask`` with their extents along ``u_dir`` (anti-sun).

    8-connected labels; every region's statistics come from one sort of the
    labelled pixels and ``reduceat`` (no Python loop over the image).
    """
    lab, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
    if n == 0:
        return []
    # flat indices of the (boolean) mask: ~20x faster than np.nonzero on the labels,
    # same row-major order
    flat = np.flatnonzero(mask)
    rr, cc = np.divmod(flat, mask.shape[1])
    ll = lab.ravel()[flat]
    order = np.argsort(ll, kind="stable")  # row-major order kept inside each label
    rr, cc, ll = rr[order], cc[order], ll[order]
    starts = np.flatnonzero(np.r_[True, ll[1:] != ll[:-1]])
    counts = np.diff(np.r_[starts, len(ll)])
    v_dir = np.array([-u_dir[1], u_dir[0]])
    u = rr * u_dir[0] + cc * u_dir[1]
    v = rr * v_dir[0] + cc * v_dir[1]
    u_min, u_max = np.minimum.reduceat(u, starts), np.maximum.reduceat(u, starts)
    v_min, v_max = np.minimum.reduceat(v, starts), np.maximum.reduceat(v, starts)
    cu, cv = np.add.reduceat(u, starts) / counts, np.add.reduceat(v, starts) / counts
    out = []
    for k in np.flatnonzero(counts >= min_area):
        s0, s1 = starts[k], starts[k] + counts[k]
        out.append(_Region(int(ll[s0]), None, rr[s0:s1], cc[s0:s1], u_min[k], u_max[k],
                           v_min[k], v_max[k], cu[k], cv[k]))
    return out


def pair_shadows_with_highlights(shadows, highlights, *, max_gap: float = 1.5):
    """Pair each shadow region with the best highlight on its anti-sun side.

    A highlight qualifies when its centroid lies beyond the shadow's centroid
    along the anti-sun axis by 0.1-``max_gap`` shadow widths, their lateral
    centroids differ by less than 0.35 of the wider one's width, and the widths
    agree within a factor of 3.  Returns ``[(shadow, highlight, score)]``.
    """
    pairs = []
    if not highlights:
        return pairs
    h_cu = np.array([h.cu for h in highlights])
    h_cv = np.array([h.cv for h in highlights])
    h_w = np.array([h.width for h in highlights])
    used = set()
    order = sorted(range(len(shadows)), key=lambda i: -len(shadows[i].rows))
    for i in order:
        s = shadows[i]
        w = s.width
        du = h_cu - s.cu
        dv = np.abs(h_cv - s.cv)
        wmax = np.maximum(h_w, w)
        ok = (du > 0.1 * w) & (du < max_gap * w) & (dv < 0.35 * wmax)
        ok &= (h_w < 3.0 * w) & (h_w > w / 3.0)
        if not ok.any():
            continue
        # prefer laterally aligned, similar-width highlights near one radius away
        cost = dv / wmax + np.abs(np.log(h_w / w)) + np.abs(du / w - 0.6)
        cost[~ok] = np.inf
        for j in np.argsort(cost):
            if not np.isfinite(cost[j]):
                break
            if j in used:
                continue
            used.add(j)
            pairs.append((s, highlights[j], float(1.0 / (1.0 + cost[j]))))
            break
    return pairs


def sun_side_curvature(region, u_dir) -> float:
    """Curvature of a shadow's sun-side edge, normalised by its width.

    For every lateral position across the sun direction, the sun-most pixel of
    the region; a parabola ``u = g x^2 + ...`` fitted to those (``x`` across,
    in region widths; ``u`` along the anti-sun direction, in widths) gives
    ``g``.  A crater's shadow begins at the rim, an arc that bulges toward the
    sun: ``g > 0`` (about 1 for a circle).  A rock's shadow begins at the
    rock's terminator or base, wrapped around the lit body: ``g <= 0``.
    NaN for regions fewer than 5 px wide.
    """
    v_dir = np.array([-u_dir[1], u_dir[0]])
    u = region.rows * u_dir[0] + region.cols * u_dir[1]
    vb = np.rint(region.rows * v_dir[0] + region.cols * v_dir[1]).astype(np.int64)
    order = np.argsort(vb, kind="stable")
    vb, u = vb[order], u[order]
    starts = np.flatnonzero(np.r_[True, vb[1:] != vb[:-1]])
    if len(starts) < 5:
        return float("nan")
    u_min = np.minimum.reduceat(u, starts)
    v = vb[starts].astype(np.float64)
    width = v.max() - v.min() + 1.0
    return float(np.polyfit((v - v.mean()) / width, u_min / width, 2)[0])


def _hull_outline(rows: np.ndarray, cols: np.ndarray, step: float = 0.5) -> np.ndarray | None:
    """Evenly spaced points on the convex hull of the pixels' squares, as (x=col, y=row)."""
    from scipy.spatial import ConvexHull, QhullError

    corners = np.concatenate(
        [np.c_[cols + dc, rows + dr] for dr in (0.0, 1.0) for dc in (0.0, 1.0)]
    ).astype(np.float64)
    try:
        hull = ConvexHull(corners)
    except (QhullError, ValueError):
        return None
    poly = corners[hull.vertices]
    nxt = np.roll(poly, -1, axis=0)
    pts = []
    for p, q in zip(poly, nxt, strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(q - p) / step)))
        t = np.arange(n)[:, None] / n
        pts.append(p + t * (q - p))
    return np.concatenate(pts)


def detect_craters(
    image,
    sun_azimuth_rad: float,
    sun_elevation_rad: float,
    gsd: float,
    *,
    shadow_ratio: float = 0.5,
    highlight_ratio: float = 1.2,
    min_diameter_px: float = 10.0,
    max_diameter_px: float | None = None,
    min_axis_ratio: float = 0.5,
    background_block: int | None = None,
    min_rim_curvature: float = 0.5,
    min_shadow_fill: float = 0.48,
    min_shadow_span: float = 0.6,
) -> list[Crater]:
    """Detect craters in a camera image by shadow-highlight pairing.

    Parameters
    ----------
    image : ndarray (rows, cols)
        Linear camera intensity (any scale); NaN pixels are ignored.
    sun_azimuth_rad : float
        Direction toward the sun in the image, radians from +column toward
        image up (−row).
    sun_elevation_rad : float
        Sun elevation above the horizon, radians, in (0, pi/2).
    gsd : float
        Ground sample distance, metres per pixel (for ``diameter_m``).
    shadow_ratio, highlight_ratio : float
        Thresholds on the image divided by its local background.
    min_diameter_px, max_diameter_px : float
        Size range of the craters to report, pixels.  Below about 10 px a
        shadow-highlight pair is often a rock's shadow next to the lit face of
        the next rock, or ground texture.
    min_axis_ratio : float
        Smallest ``b / a`` accepted (rejects slivers).
    background_block : int, optional
        Tile side of the background estimate, pixels (default: 4× the largest
        crater diameter sought, at least 32).
    min_rim_curvature : float
        Smallest :func:`sun_side_curvature` of a shadow paired as a crater
        wall: a crater's shadow starts at its rim, which bulges toward the sun
        (about 1); a rock's shadow, wrapped around the lit rock, curves the
        other way.  Without this test a rock's shadow and the lit face of the
        next rock down-sun pair like a small crater.
    min_shadow_fill : float
        Smallest share of its bounding box (along × across the sun) that the
        paired shadow fills.  A bowl's shadow is one solid crescent between the
        rim arc and the shadow's curved edge on the floor (fills about 0.5-0.65);
        on rough terrain under a low sun the self-shadows of many small facets
        merge into ragged, branching regions (0.25-0.45) that pair with the
        next lit slope like a crater.
    min_shadow_span : float
        Smallest width of the shadow across the sun over the fitted diameter:
        a bowl's shadow spans its rim chord (0.85-1.05), while a small shadow
        paired with a large lit slope fits an ellipse far wider than the shadow.

    Returns
    -------
    list of Crater, largest first.
    """
    img = _check_inputs(image, sun_elevation_rad, gsd)
    if not np.isfinite(img).any():
        return []
    h, w = img.shape
    max_d = float(max_diameter_px) if max_diameter_px else 0.5 * min(h, w)
    block = int(background_block or max(32, min(4 * max_d, min(h, w) // 2)))
    ratio = background_ratio(img, block=block)
    u_dir = -sun_vector_image(sun_azimuth_rad)  # anti-sun, (row, col)
    min_area = max(2, int(0.02 * min_diameter_px**2))
    finite = np.isfinite(ratio)
    shadows = _regions(finite & (ratio < shadow_ratio), u_dir, min_area)
    highs = _regions(finite & (ratio > highlight_ratio), u_dir, min_area)
    shadows = [s for s in shadows if 0.5 * min_diameter_px <= s.width <= max_d]
    found: list[Crater] = []
    for s, hl, score in pair_shadows_with_highlights(shadows, highs):
        if not sun_side_curvature(s, u_dir) >= min_rim_curvature:  # NaN fails too
            continue
        if len(s.rows) < min_shadow_fill * s.width * s.length:
            continue  # ragged: merged facet shadows of rough terrain, not a crater's crescent
        rows = np.concatenate([s.rows, hl.rows])
        cols = np.concatenate([s.cols, hl.cols])
        pts = _hull_outline(rows, cols)
        if pts is None or len(pts) < 6:
            continue
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # degenerate fits: rejected below
            model = EllipseModel.from_estimate(pts)
        if not model:
            continue
        (xc, yc), (ax1, ax2), th = model.center, model.axis_lengths, model.theta
        if not np.all(np.isfinite([xc, yc, ax1, ax2, th])):
            continue
        a, b = (ax1, ax2) if ax1 >= ax2 else (ax2, ax1)
        if ax1 < ax2:
            th = th + 0.5 * np.pi
        if b / a < min_axis_ratio or 2 * np.sqrt(a * b) < min_diameter_px:
            continue
        if s.width < min_shadow_span * 2 * np.sqrt(a * b):
            continue  # the shadow does not span the crater: a lit slope's ellipse
        if 2 * a > max_d * 1.5:
            continue
        th = float((th + 0.5 * np.pi) % np.pi - 0.5 * np.pi)
        found.append(
            Crater(float(yc), float(xc), float(a), float(b), th,
                   float(2 * np.sqrt(a * b) * gsd), score)
        )
    return _suppress_overlaps(found)


def _suppress_overlaps(craters: list[Crater]) -> list[Crater]:
    """Drop a crater whose centre lies inside a larger one already kept."""
    kept: list[Crater] = []
    for c in sorted(craters, key=lambda c: -c.a * c.b):
        if any(np.hypot(c.row - k.row, c.col - k.col) < 0.5 * k.b for k in kept):
            continue
        kept.append(c)
    return kept


def crater_map(craters, shape, *, margin_px=0.0) -> np.ndarray:
    """Rasterise ellipses into a Boolean map (paper Eq. 4).

    Pixel ``(r, c)`` (centre ``(r+0.5, c+0.5)``) is set when ``v^T v <= 1`` with
    ``v = [x / a', y / b']`` in the crater's rotated, translated frame, where
    ``a' = a + margin_px``, ``b' = b + margin_px`` (pixels; a scalar or one value
    per crater).  A margin of the lander footprint radius marks every pixel
    where a lander centred there would reach inside the rim; ``margin_px = 0``
    is Eq. 4 literally.
    """
    out = np.zeros(shape, dtype=bool)
    margins = np.broadcast_to(np.asarray(margin_px, dtype=float), (len(craters),))
    for c, m in zip(craters, margins, strict=True):
        m = max(0.0, float(m))
        a, b = c.a + m, c.b + m
        r0 = int(max(0, np.floor(c.row - a - 1)))
        r1 = int(min(shape[0], np.ceil(c.row + a + 1)))
        c0 = int(max(0, np.floor(c.col - a - 1)))
        c1 = int(min(shape[1], np.ceil(c.col + a + 1)))
        if r0 >= r1 or c0 >= c1:
            continue
        yy, xx = np.mgrid[r0:r1, c0:c1] + 0.5
        dx, dy = xx - c.col, yy - c.row
        ct, st = np.cos(c.theta), np.sin(c.theta)
        x = dx * ct + dy * st  # Eq. 4: rotate by theta, translate by the centre
        y = -dx * st + dy * ct
        out[r0:r1, c0:c1] |= (x / a) ** 2 + (y / b) ** 2 <= 1.0
    return out
