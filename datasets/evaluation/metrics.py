"""Scoring functions for safety maps: pure functions over numpy arrays.

Conventions
-----------
* A *score* ``s`` is a safety score in [0, 1], 1 = highly safe (paper Eq. 8).
* ``safe`` is the Boolean ground truth of the same cells (True = safe).
* Detection metrics treat **unsafe as the positive class** (a hazard is what
  must be found), so they rank cells by the *unsafe score* ``1 - s``.
* Calibration metrics treat ``s`` as the predicted probability that the cell
  is safe (exactly what the Bayes engine claims, Eq. 13; the fuzzy and
  evidential scores make no such claim, which is why the evaluation reports
  them both raw and after isotonic calibration).
* Cells no sensor observed are excluded *before* these functions are called
  (see :func:`observed_cells`); NaN scores are rejected here.
* A metric that is undefined on the data (e.g. ROC-AUC with one class only)
  is ``nan``; :func:`undefined_reason` says why, so a results file can record
  ``null`` with a reason instead of crashing.

Every function is independent of the rest of landsafe; ``tests/
test_evaluation_metrics.py`` checks them against ``sklearn.metrics`` and
hand-made cases with known answers.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from landsafe.fusion.model_schema import CalibratorModel

__all__ = [
    "FALSE_SAFE_THRESHOLD",
    "MIN_CLASS_CELLS",
    "MODERATE_BAND",
    "observed_cells",
    "undefined_reason",
    "roc_curve",
    "roc_auc",
    "average_precision",
    "false_safe_rate",
    "true_safe_rate",
    "safe_area_at_recall",
    "brier_score",
    "reliability_curve",
    "expected_calibration_error",
    "moderate_share",
    "contrast",
    "IsotonicCalibrator",
    "footprint_margin_cells",
    "eligible_sites",
    "site_success",
    "random_site_success",
    "score_metrics",
    "within_frame_aucs",
    "terrain_bootstrap_ci",
    "spearman",
]


#: A cell scored at or above this is declared safe (the "moderately safe" band starts here).
FALSE_SAFE_THRESHOLD = 0.5
#: The paper's moderate bands (moderately unsafe + moderately safe), [0.25, 0.75).
MODERATE_BAND = (0.25, 0.75)


def _check(scores, safe) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(scores, dtype=float).ravel()
    y = np.asarray(safe).ravel()
    if s.shape != y.shape:
        raise ValueError(f"scores ({s.size} cells) and safe ({y.size} cells) differ in size")
    if y.dtype != bool:
        if not np.isin(y, (0, 1)).all():
            raise ValueError("safe must be Boolean (or 0/1)")
        y = y.astype(bool)
    if np.isnan(s).any():
        raise ValueError("scores contain NaN: exclude unobserved cells first (observed_cells)")
    return s, y


def observed_cells(scores, safe, observed=None) -> tuple[np.ndarray, np.ndarray, int]:
    """Flatten the observed cells of one or more grids.

    Parameters
    ----------
    scores : array_like, any shape
        Safety scores; NaN marks a cell the engine could not score.
    safe : array_like of bool, same shape
        Ground truth.
    observed : array_like of bool, same shape, optional
        Cells some sensor saw. Cells that are unobserved *or* NaN-scored are dropped.

    Returns
    -------
    s, y : ndarray, shape (n,)
        Scores and truth of the kept cells.
    n_excluded : int
        How many cells were dropped.
    """
    s = np.asarray(scores, dtype=float)
    y = np.asarray(safe, dtype=bool)
    keep = np.isfinite(s)
    if observed is not None:
        keep &= np.asarray(observed, dtype=bool)
    return s[keep], y[keep], int(keep.size - keep.sum())


def undefined_reason(safe) -> str | None:
    """Why ranking metrics are undefined on ``safe`` (None when both classes are present)."""
    y = np.asarray(safe, dtype=bool).ravel()
    if y.size == 0:
        return "no observed cells"
    if y.all():
        return f"all {y.size} observed cells are safe (no unsafe cell to detect)"
    if not y.any():
        return f"all {y.size} observed cells are unsafe (no safe cell)"
    return None


def roc_curve(scores, safe) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ROC curve for detecting unsafe cells with the unsafe score ``1 - s``.

    Returns
    -------
    fpr : ndarray
        Fraction of safe cells flagged unsafe at each threshold (starts at 0).
    tpr : ndarray
        Fraction of unsafe cells flagged (hazard recall), same length.
    thresholds : ndarray
        Unsafe-score thresholds, decreasing; a cell is flagged when ``1 - s >= t``.
        The first one is ``inf`` (nothing flagged).

    ``nan`` arrays when only one class is present.
    """
    s, y = _check(scores, safe)
    u = 1.0 - s
    pos = ~y  # unsafe = positive
    order = np.argsort(-u, kind="mergesort")
    u, pos = u[order], pos[order]
    last_of_run = np.r_[np.flatnonzero(np.diff(u)), u.size - 1]  # distinct thresholds
    tps = np.cumsum(pos)[last_of_run]
    fps = (last_of_run + 1) - tps
    tps = np.r_[0, tps]
    fps = np.r_[0, fps]
    thresholds = np.r_[np.inf, u[last_of_run]]
    n_pos, n_neg = tps[-1], fps[-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        tpr = tps / n_pos if n_pos else np.full(tps.shape, np.nan)
        fpr = fps / n_neg if n_neg else np.full(fps.shape, np.nan)
    return fpr, tpr, thresholds


def roc_auc(scores, safe) -> float:
    """Area under the ROC curve, unsafe positive (trapezoidal; ties count one half).

    Equals the probability that a random unsafe cell scores lower than a random
    safe cell. 1 for a perfect engine, 0.5 for a constant one, nan for one class.
    """
    fpr, tpr, _ = roc_curve(scores, safe)
    if np.isnan(fpr).any() or np.isnan(tpr).any():
        return math.nan
    return float(np.trapezoid(tpr, fpr))


def average_precision(scores, safe) -> float:
    """Average precision for unsafe cells: ``sum_n (R_n - R_{n-1}) P_n`` over thresholds.

    The step-wise (non-interpolated) definition of ``sklearn.metrics.
    average_precision_score``. nan when there is no unsafe cell.
    """
    s, y = _check(scores, safe)
    n_pos = int((~y).sum())
    if n_pos == 0:
        return math.nan
    # precision and recall at each distinct threshold of the unsafe score
    u = 1.0 - s
    order = np.argsort(-u, kind="mergesort")
    u, pos = u[order], ~y[order]
    last = np.r_[np.flatnonzero(np.diff(u)), u.size - 1]
    tps = np.cumsum(pos)[last]
    precision = tps / (last + 1)
    recall = tps / n_pos
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


def false_safe_rate(scores, safe, *, threshold: float = FALSE_SAFE_THRESHOLD) -> float:
    """Fraction of truly unsafe cells scored ``>= threshold`` (declared safe).

    The error that kills a lander. nan when there is no unsafe cell.
    """
    s, y = _check(scores, safe)
    unsafe = ~y
    return float(np.mean(s[unsafe] >= threshold)) if unsafe.any() else math.nan


def true_safe_rate(scores, safe, *, threshold: float = FALSE_SAFE_THRESHOLD) -> float:
    """Fraction of truly safe cells scored ``>= threshold`` (safe area kept at that threshold)."""
    s, y = _check(scores, safe)
    return float(np.mean(s[y] >= threshold)) if y.any() else math.nan


def safe_area_at_recall(scores, safe, *, recall: float = 0.99) -> float:
    """Fraction of the truly safe cells still declared safe at ``recall`` hazard recall.

    The threshold on the unsafe score is the highest one at which at least
    ``recall`` of the unsafe cells are flagged; the result is ``1 - FPR`` there.
    A perfect engine keeps 1.0; a constant one must flag everything and keeps 0.
    """
    fpr, tpr, _ = roc_curve(scores, safe)
    if np.isnan(fpr).any() or np.isnan(tpr).any():
        return math.nan
    ok = tpr >= recall - 1e-12
    return float(1.0 - fpr[ok].min())


def brier_score(scores, safe) -> float:
    """Mean squared difference between the score and the safe indicator, ``mean((s - y)^2)``."""
    s, y = _check(scores, safe)
    return float(np.mean((s - y) ** 2)) if s.size else math.nan


def reliability_curve(scores, safe, *, n_bins: int = 10):
    """Per-bin mean score, observed safe fraction and count (uniform bins on [0, 1]).

    Bin edges ``linspace(0, 1, n_bins + 1)``; a score on an inner edge belongs to
    the lower bin (the convention of ``sklearn.calibration.calibration_curve``).

    Returns
    -------
    mean_score, frac_safe : ndarray, shape (n_bins,)
        nan in empty bins.
    counts : ndarray of int, shape (n_bins,)
    """
    s, y = _check(scores, safe)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    ids = np.searchsorted(edges[1:-1], s)
    counts = np.bincount(ids, minlength=n_bins)
    sums = np.bincount(ids, weights=s, minlength=n_bins)
    trues = np.bincount(ids, weights=y.astype(float), minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        return sums / counts, trues / counts, counts


def expected_calibration_error(scores, safe, *, n_bins: int = 10) -> float:
    """ECE: ``sum_b (n_b / n) |mean score_b - safe fraction_b|`` over uniform bins."""
    mean_s, frac, counts = reliability_curve(scores, safe, n_bins=n_bins)
    n = counts.sum()
    if n == 0:
        return math.nan
    nz = counts > 0
    return float(np.sum(counts[nz] / n * np.abs(mean_s[nz] - frac[nz])))


def moderate_share(scores, *, band: tuple[float, float] = MODERATE_BAND) -> float:
    """Share of cells in the moderate bands ``[0.25, 0.75)`` (moderately unsafe or safe)."""
    s = np.asarray(scores, dtype=float).ravel()
    s = s[np.isfinite(s)]
    return float(np.mean((s >= band[0]) & (s < band[1]))) if s.size else math.nan


def contrast(scores) -> float:
    """Mean distance from indifference, ``mean |2 s - 1|`` in [0, 1] (1 = all scores 0 or 1)."""
    s = np.asarray(scores, dtype=float).ravel()
    s = s[np.isfinite(s)]
    return float(np.mean(np.abs(2.0 * s - 1.0))) if s.size else math.nan


class IsotonicCalibrator:
    """Monotone map from a raw score to P(safe), fitted by isotonic regression.

    Fitted with ``sklearn.isotonic.IsotonicRegression`` (pool adjacent
    violators); applied and persisted as its breakpoints, so a JSON file holds
    it and loading runs no code. Scores outside the fitted range are clipped.

    Attributes
    ----------
    x_, y_ : ndarray
        Breakpoints (raw score, calibrated probability), x increasing.
    n_fit_ : int
        Cells it was fitted on.
    """

    def __init__(self):
        self.x_ = np.array([0.0, 1.0])
        self.y_ = np.array([0.0, 1.0])
        self.n_fit_ = 0

    def fit(self, scores, safe) -> IsotonicCalibrator:
        from sklearn.isotonic import IsotonicRegression

        s, y = _check(scores, safe)
        if s.size == 0:
            raise ValueError("cannot fit a calibrator on zero cells")
        iso = IsotonicRegression(y_min=0.0, y_max=1.0, out_of_bounds="clip")
        iso.fit(s, y.astype(float))
        self.x_ = np.asarray(iso.X_thresholds_, dtype=float)
        self.y_ = np.asarray(iso.y_thresholds_, dtype=float)
        self.n_fit_ = int(s.size)
        return self

    def transform(self, scores) -> np.ndarray:
        """Calibrated scores, same shape as ``scores``; NaN stays NaN."""
        s = np.asarray(scores, dtype=float)
        if self.x_.size == 1:
            out = np.full(s.shape, self.y_[0])
        else:
            out = np.interp(s, self.x_, self.y_)
        return np.where(np.isnan(s), np.nan, out)

    def to_dict(self) -> dict:
        return {"x": self.x_.tolist(), "y": self.y_.tolist(), "n_fit": self.n_fit_}

    @classmethod
    def from_dict(cls, d) -> IsotonicCalibrator:
        """A calibrator from its validated breakpoints
        (:class:`~landsafe.fusion.model_schema.CalibratorModel`, or their dict: x strictly
        increasing, y in [0, 1] non-decreasing, equal lengths; ConfigError otherwise)."""
        m = CalibratorModel.check(d, source="calibrator")
        self = cls()
        self.x_ = np.asarray(m.x, dtype=float)
        self.y_ = np.asarray(m.y, dtype=float)
        self.n_fit_ = int(m.n_fit)
        return self


def footprint_margin_cells(footprint_diameter_m: float, cell_m: float) -> int:
    """Cells of margin around a landing cell for the lander footprint: ``ceil(D / 2 / cell)``."""
    if cell_m <= 0:
        raise ValueError(f"cell size {cell_m!r} m must be positive")
    return int(math.ceil(0.5 * footprint_diameter_m / cell_m - 1e-9))


def eligible_sites(observed, margin: int) -> np.ndarray:
    """Cells that may be chosen as a landing site.

    A cell is eligible when every cell within ``margin`` cells of it (Chebyshev
    distance, a ``(2 margin + 1)^2`` square) lies inside the grid and was observed.

    Parameters
    ----------
    observed : (ny, nx) bool
    margin : int >= 0

    Returns
    -------
    (ny, nx) bool
    """
    obs = np.asarray(observed, dtype=bool)
    if margin <= 0:
        return obs.copy()
    structure = np.ones((2 * margin + 1, 2 * margin + 1), dtype=bool)
    return ndimage.binary_erosion(obs, structure=structure, border_value=0)


def site_success(scores, safe, eligible, *, tol: float = 1e-9) -> float:
    """Is the best-scored eligible cell truly safe?

    Ties at the best score are broken uniformly at random; the value returned
    is the expected success over that choice (the fraction of the tied cells
    that are safe), so a constant engine scores exactly the random baseline.

    Returns nan when no cell is eligible.
    """
    s = np.asarray(scores, dtype=float)
    y = np.asarray(safe, dtype=bool)
    e = np.asarray(eligible, dtype=bool) & np.isfinite(s)
    if not e.any():
        return math.nan
    best = s[e].max()
    tied = e & (s >= best - tol)
    return float(y[tied].mean())


def random_site_success(safe, eligible) -> float:
    """Expected success of a uniformly random eligible cell: its safe fraction (analytic)."""
    y = np.asarray(safe, dtype=bool)
    e = np.asarray(eligible, dtype=bool)
    return float(y[e].mean()) if e.any() else math.nan


def score_metrics(scores, safe, *, n_bins: int = 10, recall: float = 0.99) -> dict:
    """All pooled cell-level metrics of one engine on one set of observed cells.

    Parameters
    ----------
    scores : (n,) float, no NaN
    safe : (n,) bool

    Returns
    -------
    dict
        ``roc_auc, average_precision, false_safe_rate, true_safe_rate,
        safe_area_at_99_recall, brier, ece, moderate_share, contrast,
        mean_score, n_cells, n_safe, n_unsafe`` and ``undefined`` (a dict
        from metric name to the reason it is nan; empty when all are defined).
    """
    s, y = _check(scores, safe)
    out = {
        "roc_auc": roc_auc(s, y),
        "average_precision": average_precision(s, y),
        "false_safe_rate": false_safe_rate(s, y),
        "true_safe_rate": true_safe_rate(s, y),
        f"safe_area_at_{round(recall * 100)}_recall": safe_area_at_recall(s, y, recall=recall),
        "brier": brier_score(s, y),
        "ece": expected_calibration_error(s, y, n_bins=n_bins),
        "moderate_share": moderate_share(s),
        "contrast": contrast(s),
        "mean_score": float(s.mean()) if s.size else math.nan,
        "n_cells": int(s.size),
        "n_safe": int(y.sum()),
        "n_unsafe": int((~y).sum()),
    }
    reason = undefined_reason(y)
    out["undefined"] = {
        k: reason for k, v in out.items()
        if isinstance(v, float) and math.isnan(v) and reason is not None
    }
    return out


#: A frame counts in the within-frame mean only with at least this many cells of each
#: class: an AUC from one or two unsafe cells is 0, 0.5 or 1 by chance (its standard
#: error with n unsafe cells is about 0.3 / sqrt(n)), and would swamp the mean.
MIN_CLASS_CELLS = 10


def within_frame_aucs(frames, *, min_class_cells: int = MIN_CLASS_CELLS) -> np.ndarray:
    """ROC-AUC of each frame on its own (unsafe positive); nan where a frame has too few
    cells of either class (fewer than ``min_class_cells``; one class at all with 1).

    Parameters
    ----------
    frames : iterable of (scores (n,), safe (n,) bool)
        One pair per frame, observed cells only (no NaN scores).

    Returns
    -------
    (n_frames,) float
        The headline is the mean of the finite values (frames skipped are counted by
        the caller).
    """
    out = []
    for s, y in frames:
        y = np.asarray(y, bool)
        n_unsafe, n_safe = int((~y).sum()), int(y.sum())
        ok = undefined_reason(y) is None and min(n_unsafe, n_safe) >= max(min_class_cells, 1)
        out.append(roc_auc(s, y) if ok else math.nan)
    return np.array(out, dtype=float)


def terrain_bootstrap_ci(values, groups, *, n_boot: int = 2000, level: float = 0.95,
                         seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values``, resampling whole groups.

    The unit of resampling is the group (the test terrain): ``n_boot`` times, as
    many groups as there are are drawn with replacement and the statistic is the
    mean of every value of the drawn groups (a group drawn twice counts twice).
    One group gives the degenerate interval ``(mean, mean)``; no finite value gives
    ``(nan, nan)``.

    Parameters
    ----------
    values : (n,) float
        Per-frame statistics (non-finite entries are ignored).
    groups : (n,) hashable
        The terrain of each value.
    level : float in (0, 1)
    seed : int
        Seed of the resampling (the interval is reproducible).
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level = {level!r}: expected a number in (0, 1)")
    if n_boot < 1:
        raise ValueError(f"n_boot = {n_boot!r}: expected at least 1")
    v = np.asarray(values, dtype=float).ravel()
    g = np.asarray(groups, dtype=object).ravel()
    if v.shape != g.shape:
        raise ValueError(f"values ({v.size}) and groups ({g.size}) differ in size")
    keep = np.isfinite(v)
    v, g = v[keep], g[keep]
    if v.size == 0:
        return math.nan, math.nan
    _, gid = np.unique(g.astype(str), return_inverse=True)
    sums = np.bincount(gid, weights=v)
    counts = np.bincount(gid).astype(float)
    if sums.size == 1:
        m = float(sums[0] / counts[0])
        return m, m
    draw = np.random.default_rng(seed).integers(0, sums.size, size=(n_boot, sums.size))
    stats = sums[draw].sum(1) / counts[draw].sum(1)
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def spearman(a, b) -> float:
    """Spearman rank correlation: Pearson correlation of the average ranks of ``a`` and ``b``.

    nan when either is constant or fewer than two values are given.
    """
    from scipy.stats import rankdata

    x = np.asarray(a, dtype=float).ravel()
    y = np.asarray(b, dtype=float).ravel()
    if x.shape != y.shape:
        raise ValueError(f"a ({x.size}) and b ({y.size}) differ in size")
    if x.size < 2:
        return math.nan
    rx, ry = rankdata(x) - (x.size + 1) / 2, rankdata(y) - (y.size + 1) / 2
    den = math.sqrt(float(np.sum(rx * rx) * np.sum(ry * ry)))
    return float(np.sum(rx * ry) / den) if den > 0 else math.nan
