"""Least Median of Squares plane fits over every window of a height grid.

The lidar slope f6 and roughness f7 of the paper (Eqs. 6-7) come from a plane
``z = a x + b y + c`` fitted by Least Median of Squares (LMedS, Rousseeuw
1984) around every lidar point.  Fitting each window on its own is slow in
Python (about 13 ms per window with scikit-learn's RANSAC), so this module
solves all windows together:

* Every window of a regular grid has the same local coordinates, so it shares
  one design matrix ``A`` (``w*w`` rows of ``[x, y, 1]``).
* ``n_subsets`` random 3-point subsets of window positions are drawn once; the
  3×3 inverse of each subset's rows of ``A`` is computed once and applied to
  the heights of every window at the same time (``einsum``).
* The squared residuals of every candidate plane in every window are ranked
  with ``np.partition``; each window keeps the candidate with the smallest
  median squared residual.
* A robust scale from that median selects the inliers (``|r| <= 2.5 s``),
  and a weighted least-squares refit on them gives the final plane.

Breakdown point
---------------
The median criterion tolerates up to ``floor((n - p) / 2)`` arbitrary
outliers among ``n = w*w`` points with ``p = 3`` parameters, a breakdown point
of ``floor((n - 3) / 2) / n`` (39/81 = 48 % for a 9×9 window, 50 % as n grows).
Beyond it the outliers may form their own plane that the fit then follows.
With random subsets the fit also needs one all-inlier subset among
``n_subsets``: the chance of missing it in a window with an outlier fraction
``e`` is ``(1 - (1 - e)**3) ** n_subsets`` (30 subsets: 3e-6 at e = 0.3,
7e-4 at e = 0.4).  ``tests/test_features_lmeds.py`` checks both sides.

Windows at the grid border are shifted inward so that they stay whole (the
plane of the nearest whole window is evaluated at the border point); points
whose window holds fewer than ``min_valid`` finite heights get NaN.
"""

from __future__ import annotations

import contextlib

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from landsafe.terrain.config import ConfigError

__all__ = ["lmeds_plane_fit", "LMedSPlanes", "lmeds_planes", "breakdown_point"]

#: Rousseeuw's consistency factor for the median of squared Gaussian residuals.
_MAD_GAUSS = 1.4826


def breakdown_point(window: int) -> float:
    """Breakdown point of the LMedS plane fit for a ``window × window`` window.

    ``floor((n - p) / 2) / n`` with ``n = window**2`` points, ``p = 3``.
    """
    n = int(window) ** 2
    return ((n - 3) // 2) / n


class LMedSPlanes:
    """Plane parameters fitted at every grid point (the result of :func:`lmeds_planes`).

    Attributes
    ----------
    gradient_row, gradient_col : ndarray (ny, nx)
        ``dz/drow`` and ``dz/dcol`` of the fitted plane, metres per grid step.
    offset : ndarray (ny, nx)
        Height of the fitted plane at the point itself, metres.
    residual : ndarray (ny, nx)
        ``z - offset`` (signed, metres; Eq. 7 is its absolute value).
    inlier_fraction : ndarray (ny, nx)
        Fraction of the window's valid points kept as inliers by the refit.
    max_residual : ndarray (ny, nx)
        Largest ``|z - plane|`` of the point over the planes of every window that
        contains it, metres (NaN where ``z`` is NaN).
    """

    def __init__(self, gradient_row, gradient_col, offset, residual, inlier_fraction,
                 max_residual):
        self.max_residual = max_residual
        self.gradient_row = gradient_row
        self.gradient_col = gradient_col
        self.offset = offset
        self.residual = residual
        self.inlier_fraction = inlier_fraction


def _check(z, window, n_subsets, min_valid):
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2:
        raise ConfigError(f"lmeds z: shape {z.shape!r}, expected a 2-D height grid")
    if not isinstance(window, int | np.integer) or window < 3 or window % 2 == 0:
        raise ConfigError(f"lmeds window = {window!r}: expected an odd integer >= 3")
    if not isinstance(n_subsets, int | np.integer) or n_subsets < 1:
        raise ConfigError(f"lmeds n_subsets = {n_subsets!r}: expected an integer >= 1")
    n = window * window
    if min_valid is None:
        min_valid = max(6, n // 2)
    if not 3 <= min_valid <= n:
        raise ConfigError(f"lmeds min_valid = {min_valid!r}: expected an integer in [3, {n}]")
    return z, int(min_valid)


def _draw_subsets(window: int, n_subsets: int, rng: np.random.Generator):
    """Random non-collinear 3-point subsets of window positions and their inverses."""
    k = window * window
    rr, cc = np.divmod(np.arange(k), window)
    design = np.stack([rr, cc, np.ones(k)], axis=1).astype(np.float64)  # (k, 3) = [row, col, 1]
    subsets, inverses = [], []
    min_area = 0.5 * max(1.0, window / 3.0)  # twice the triangle area, in grid steps^2
    while len(subsets) < n_subsets:
        idx = rng.choice(k, size=3, replace=False)
        m = design[idx]
        if abs(np.linalg.det(m)) < min_area:  # |det| = twice the triangle's area
            continue
        subsets.append(idx)
        inverses.append(np.linalg.inv(m))
    return design, np.array(subsets), np.array(inverses)


def lmeds_planes(
    z,
    window: int = 9,
    *,
    n_subsets: int = 30,
    seed: int | np.random.Generator | None = 0,
    min_valid: int | None = None,
    inlier_k: float = 2.5,
) -> LMedSPlanes:
    """LMedS plane fit around every point of a regular height grid, in grid units.

    Parameters
    ----------
    z : ndarray (ny, nx)
        Heights, metres; NaN = missing.
    window : int
        Odd window side, grid points.
    n_subsets : int
        Random 3-point subsets shared by all windows.
    seed : int, Generator or None
        Seed of the subset draw (results are deterministic for a seed).
    min_valid : int, optional
        Fewest finite heights a window needs (default ``max(6, window**2 // 2)``).
    inlier_k : float
        Inliers of the refit: ``|r| <= inlier_k * s`` with the robust scale
        ``s = 1.4826 (1 + 5 / (n - 3)) sqrt(median r^2)``.

    Returns
    -------
    LMedSPlanes
        Gradients in metres per grid step (divide by the spacing for slopes).
    """
    z, min_valid = _check(z, window, n_subsets, min_valid)
    with _single_threaded_blas():
        return _lmeds_planes(z, window, n_subsets, seed, min_valid, inlier_k)


def _single_threaded_blas():
    """The products here are tiny ((n, 3) @ (3, w*w)): BLAS threads only add overhead
    (3x slower with 2 threads on a loaded machine), so run them on one thread."""
    global _BLAS_CONTROLLER
    if _BLAS_CONTROLLER is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
            return contextlib.nullcontext()
        # scanning the loaded libraries costs ~0.5 ms: do it once per process
        _BLAS_CONTROLLER = ThreadpoolController()
    return _BLAS_CONTROLLER.limit(limits=1, user_api="blas")


_BLAS_CONTROLLER = None


#: Windows per chunk of the candidate search (residuals of a chunk fit in L2 cache).
_CHUNK = 1024


def _search_chunk(zt, finite_t, penalty_t, med_rank, subsets, inv_t, design, best_med,
                  best_par, res_buf, below_buf):
    """LMedS candidate search over ``subsets`` for one chunk of windows (in place).

    Transposed layout: ``zt`` is (k, m), window point by window, so that the per-window
    best median broadcasts along contiguous rows.
    """
    k, m = zt.shape
    res = res_buf[:, :m]
    below = below_buf[:, :m]
    for idx, inv in zip(subsets, inv_t, strict=True):
        # Plane through the subset's three points in every window at once (one shared
        # inverse per subset), then |r| of every window point (|r| ranks like r^2).
        par = inv @ zt[idx]  # (3, m)
        np.matmul(design, par, out=res)
        np.subtract(zt, res, out=res)
        np.abs(res, out=res)
        if penalty_t is not None:
            res += penalty_t
        # The candidate beats the best so far iff more than med_rank residuals lie below
        # the best median: a counting pass, then exact medians (row sorts) only there.
        np.less(res, best_med, out=below)
        count = (np.einsum("kn->n", below.view(np.uint8)) if k < 256 else below.sum(axis=0))
        cand = count > med_rank
        if finite_t is not None:
            cand &= finite_t[idx].all(axis=0)
        rows = np.flatnonzero(cand)
        if len(rows) == 0:
            continue
        sub = res[:, rows].T.copy()
        sub.sort(axis=1)
        best_med[rows] = sub[np.arange(len(rows)), med_rank[rows]]
        best_par[rows] = par[:, rows].T


def _lmeds_planes(z, window, n_subsets, seed, min_valid, inlier_k):
    ny, nx = z.shape
    nan = np.full(z.shape, np.nan)
    if ny < window or nx < window:
        return LMedSPlanes(nan, nan.copy(), nan.copy(), nan.copy(), nan.copy(), nan.copy())
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    design, subsets, inverses = _draw_subsets(window, n_subsets, rng)
    k = window * window

    # every whole window, flattened: (n_windows, k); heights relative to the grid's median
    # so that float32 keeps sub-millimetre precision far from the origin
    finite_z = np.isfinite(z)
    if not finite_z.any():
        return LMedSPlanes(nan, nan.copy(), nan.copy(), nan.copy(), nan.copy(), nan.copy())
    z0 = float(np.median(z[finite_z]))
    zc = (z - z0).astype(np.float32)
    windows = sliding_window_view(zc, (window, window)).reshape(-1, k)
    finite = np.isfinite(windows)
    n_valid = finite.sum(axis=1)
    usable = n_valid >= min_valid
    any_missing = not bool(finite.all())
    zw = np.where(finite, windows, np.float32(0.0)) if any_missing else windows
    design_t = np.ascontiguousarray(design.T, dtype=np.float32)  # (3, k)

    # rank of the (low) median among each window's valid residuals; invalid ones sort last
    med_rank = np.maximum(n_valid - 1, 0) // 2
    penalty = np.where(finite, np.float32(0.0), np.float32(np.inf)) if any_missing else None
    best_med = np.full(len(zw), np.inf, dtype=np.float32)
    best_par = np.zeros((len(zw), 3), dtype=np.float32)
    inv_t = [inv.astype(np.float32) for inv in inverses]
    design32 = design.astype(np.float32)  # (k, 3)
    # Windows are independent: search them in chunks whose residuals stay in the CPU
    # cache across the candidate subsets (same arithmetic, same order per window).
    n_win = len(zw)
    res_buf = np.empty((k, min(_CHUNK, n_win)), dtype=np.float32)
    below_buf = np.empty(res_buf.shape, dtype=bool)
    for c0 in range(0, n_win, _CHUNK):
        sl = slice(c0, min(c0 + _CHUNK, n_win))
        _search_chunk(np.ascontiguousarray(zw[sl].T),
                      np.ascontiguousarray(finite[sl].T) if any_missing else None,
                      np.ascontiguousarray(penalty[sl].T) if any_missing else None,
                      med_rank[sl], subsets, inv_t, design32, best_med[sl], best_par[sl],
                      res_buf, below_buf)

    # Robust scale (Rousseeuw & Leroy) and inliers, then a least-squares refit on them.
    n_eff = np.maximum(n_valid, 4).astype(np.float32)
    scale = _MAD_GAUSS * (1.0 + 5.0 / (n_eff - 3.0)) * best_med
    floor = np.float32(1e-6 * max(1.0, float(np.max(np.abs(zc[finite_z])))))  # exact planes
    thr = np.maximum(np.float32(inlier_k) * scale, floor)
    res = best_par @ design_t
    np.subtract(zw, res, out=res)
    np.abs(res, out=res)
    inl = res <= thr[:, None]
    if any_missing:
        inl &= finite
    w = inl.astype(np.float32)
    outer = np.einsum("ki,kj->kij", design, design).reshape(k, 9).astype(np.float32)
    ata = (w @ outer).reshape(-1, 3, 3).astype(np.float64)
    atb = ((w * zw) @ design_t.T).astype(np.float64)
    n_in = w.sum(axis=1)
    good = usable & np.isfinite(best_med) & (n_in >= 3)
    det = np.linalg.det(ata)
    good &= det > 1e-9 * np.maximum(n_in, 1) ** 3
    ata[~good] = np.eye(3)
    par = np.linalg.solve(ata, atb[..., None])[..., 0]
    par[~good] = np.nan
    par[:, 2] += z0
    frac = np.where(good, n_in / np.maximum(n_valid, 1), np.nan)

    # Largest |residual| of every point over the planes of all the windows holding it.
    nwy, nwx = ny - window + 1, nx - window + 1
    par32 = par.astype(np.float32)
    par32[:, 2] -= np.float32(z0)
    full_res = np.abs(windows - par32 @ design_t).reshape(nwy, nwx, window, window)
    worst = np.full(z.shape, -np.inf, dtype=np.float32)
    for i in range(window):
        for j in range(window):
            view = worst[i : i + nwy, j : j + nwx]
            np.fmax(view, full_res[:, :, i, j], out=view)
    worst = np.where(np.isfinite(worst) & finite_z, worst, np.nan).astype(np.float64)

    # Map every grid point to its window (shifted inward at the borders).
    h = window // 2
    jr = np.clip(np.arange(ny) - h, 0, nwy - 1)
    jc = np.clip(np.arange(nx) - h, 0, nwx - 1)
    widx = (jr[:, None] * nwx + jc[None, :]).ravel()
    # position of the point inside its window
    pr = (np.arange(ny) - jr)[:, None] * np.ones((1, nx))
    pc = np.ones((ny, 1)) * (np.arange(nx) - jc)[None, :]
    p = par[widx].reshape(ny, nx, 3)
    offset = p[..., 0] * pr + p[..., 1] * pc + p[..., 2]
    residual = z - offset
    return LMedSPlanes(
        p[..., 0].copy(), p[..., 1].copy(), offset, residual, frac[widx].reshape(ny, nx), worst
    )


def lmeds_plane_fit(
    z,
    spacing,
    window: int = 9,
    *,
    n_subsets: int = 30,
    seed: int | np.random.Generator | None = 0,
    min_valid: int | None = None,
    roughness: str = "max",
) -> tuple[np.ndarray, np.ndarray]:
    """Lidar slope and roughness from LMedS plane fits (paper Eqs. 6-7).

    Parameters
    ----------
    z : ndarray (ny, nx)
        Heights on a regular grid, metres (row index along y, column along x);
        NaN = missing.
    spacing : float or (float, float)
        Grid spacing in metres, one value or ``(row_spacing, col_spacing)``.
    window : int
        Odd window side in grid points (9 = the paper-scale 9×9 neighbourhood).
    n_subsets : int
        Random 3-point subsets, shared by all windows.
    seed : int, Generator or None
        Seed for the subset draw.
    min_valid : int, optional
        Fewest finite heights a window needs; points with fewer get NaN.
    roughness : {"max", "centre"}
        ``"centre"``: Eq. 7 literally, the point's residual about the plane of
        the window centred on it.  ``"max"`` (default): Eq. 7 evaluated for the
        plane of every window that contains the point, largest value kept.  An
        isolated rock reads the same either way; a step does not: the centred
        window always fits the side the centre lies on (residual 0 on both
        sides), while ``"max"`` reports the step height next to it.

    Returns
    -------
    slope_rad : ndarray (ny, nx)
        ``arctan(sqrt(a^2 + b^2))`` of the fitted plane (Eq. 6 gives the
        gradient magnitude; here as an angle), radians.
    roughness_m : ndarray (ny, nx)
        ``|z - (a x + b y + c)|`` at the point (Eq. 7, see ``roughness``),
        metres; NaN where ``z`` is NaN.
    """
    sr, sc = (float(spacing), float(spacing)) if np.ndim(spacing) == 0 else map(float, spacing)
    if not (sr > 0 and sc > 0 and np.isfinite(sr) and np.isfinite(sc)):
        raise ConfigError(f"lmeds spacing = {spacing!r}: expected positive metres")
    if roughness not in ("max", "centre"):
        raise ConfigError(f"lmeds roughness = {roughness!r}: expected one of 'max', 'centre'")
    planes = lmeds_planes(z, window, n_subsets=n_subsets, seed=seed, min_valid=min_valid)
    grad = np.hypot(planes.gradient_row / sr, planes.gradient_col / sc)  # Eq. 6
    slope = np.arctan(grad)
    rough = planes.max_residual if roughness == "max" else np.abs(planes.residual)  # Eq. 7
    return slope, rough
