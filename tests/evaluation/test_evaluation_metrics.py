"""Metric functions against hand-made cases with known answers and sklearn.metrics as oracle."""

import math

import numpy as np
import pytest
from sklearn import metrics as skm
from sklearn.calibration import calibration_curve

from landsafe.datasets.evaluation import metrics as M


@pytest.fixture
def noisy(rng):
    """1000 cells, 30 % unsafe, scores informative but imperfect, with ties."""
    safe = rng.random(1000) > 0.3
    s = np.clip(0.5 + 0.25 * np.where(safe, 1, -1) + rng.normal(0, 0.3, safe.size), 0, 1)
    s = np.round(s, 2)  # plenty of ties
    return s, safe


def test_perfect_engine_auc_one_false_safe_zero():
    safe = np.array([True] * 6 + [False] * 4)
    s = np.where(safe, 0.9, 0.1)
    assert M.roc_auc(s, safe) == 1.0
    assert M.average_precision(s, safe) == 1.0
    assert M.false_safe_rate(s, safe) == 0.0
    assert M.safe_area_at_recall(s, safe) == 1.0
    assert M.brier_score(s, safe) == pytest.approx(0.01)


def test_constant_engine_auc_half():
    safe = np.array([True] * 7 + [False] * 3)
    s = np.full(safe.shape, 0.6)
    assert M.roc_auc(s, safe) == 0.5
    # AP of a constant ranking = prevalence of the positive (unsafe) class
    assert M.average_precision(s, safe) == pytest.approx(0.3)
    assert M.false_safe_rate(s, safe) == 1.0  # every unsafe cell is >= 0.5
    assert M.safe_area_at_recall(s, safe) == 0.0  # must flag everything for 99 % recall
    # constant 0.6 against 70 % safe: one bin, |0.6 - 0.7|
    assert M.expected_calibration_error(s, safe) == pytest.approx(0.1)


def test_inverted_engine_auc_zero():
    safe = np.array([True, True, False, False])
    assert M.roc_auc(np.array([0.1, 0.2, 0.8, 0.9]), safe) == 0.0


def test_roc_and_ap_match_sklearn(noisy):
    s, safe = noisy
    unsafe_score = 1 - s
    assert M.roc_auc(s, safe) == pytest.approx(skm.roc_auc_score(~safe, unsafe_score), abs=1e-12)
    assert M.average_precision(s, safe) == pytest.approx(
        skm.average_precision_score(~safe, unsafe_score), abs=1e-12)
    fpr, tpr, thr = M.roc_curve(s, safe)
    fpr_o, tpr_o, thr_o = skm.roc_curve(~safe, unsafe_score, drop_intermediate=False)
    np.testing.assert_allclose(fpr, fpr_o)
    np.testing.assert_allclose(tpr, tpr_o)
    np.testing.assert_allclose(thr[1:], thr_o[1:])
    assert M.brier_score(s, safe) == pytest.approx(skm.brier_score_loss(safe, s), abs=1e-12)


def test_safe_area_at_recall_from_sklearn_roc(noisy):
    s, safe = noisy
    fpr, tpr, _ = skm.roc_curve(~safe, 1 - s, drop_intermediate=False)
    expected = 1 - fpr[tpr >= 0.99].min()
    assert M.safe_area_at_recall(s, safe, recall=0.99) == pytest.approx(expected)
    # and by brute force over thresholds: flag cells with s <= t
    best = 0.0
    for t in np.unique(s):
        flagged = s <= t
        if flagged[~safe].mean() >= 0.99:
            best = max(best, (~flagged[safe]).mean())
    assert M.safe_area_at_recall(s, safe, recall=0.99) == pytest.approx(best)


def test_reliability_and_ece_match_calibration_curve(rng):
    s = rng.random(5000)
    safe = rng.random(5000) < s**2  # miscalibrated on purpose
    mean_s, frac, counts = M.reliability_curve(s, safe, n_bins=10)
    prob_true, prob_pred = calibration_curve(safe, s, n_bins=10, strategy="uniform")
    nz = counts > 0
    np.testing.assert_allclose(frac[nz], prob_true)
    np.testing.assert_allclose(mean_s[nz], prob_pred)
    ece = np.sum(counts[nz] / counts.sum() * np.abs(prob_true - prob_pred))
    assert M.expected_calibration_error(s, safe) == pytest.approx(ece)
    assert M.expected_calibration_error(s, safe) > 0.05


def test_false_safe_rate_counts_threshold_inclusive():
    safe = np.array([False, False, False, False, True])
    s = np.array([0.49, 0.5, 0.7, 0.1, 0.9])
    assert M.false_safe_rate(s, safe) == 0.5  # 0.5 and 0.7 of four unsafe cells
    assert M.true_safe_rate(s, safe) == 1.0


def test_one_class_gives_nan_with_reason():
    safe = np.ones(5, bool)
    s = np.linspace(0, 1, 5)
    assert math.isnan(M.roc_auc(s, safe))
    assert math.isnan(M.average_precision(s, safe))
    assert math.isnan(M.false_safe_rate(s, safe))
    out = M.score_metrics(s, safe)
    assert set(out["undefined"]) >= {"roc_auc", "average_precision", "false_safe_rate"}
    assert "all 5 observed cells are safe" in out["undefined"]["roc_auc"]
    assert math.isfinite(out["brier"])  # defined with one class
    assert "brier" not in out["undefined"]


def test_nan_scores_rejected_and_observed_filter():
    with pytest.raises(ValueError, match="NaN"):
        M.roc_auc(np.array([0.2, np.nan]), np.array([True, False]))
    s = np.array([[0.1, np.nan], [0.8, 0.9]])
    safe = np.array([[False, True], [True, True]])
    observed = np.array([[True, True], [False, True]])
    ks, ky, n_ex = M.observed_cells(s, safe, observed)
    np.testing.assert_array_equal(ks, [0.1, 0.9])
    np.testing.assert_array_equal(ky, [False, True])
    assert n_ex == 2


def test_moderate_share_and_contrast():
    s = np.array([0.0, 0.25, 0.5, 0.74, 0.75, 1.0])
    assert M.moderate_share(s) == pytest.approx(3 / 6)
    assert M.contrast(np.array([0.0, 1.0])) == 1.0
    assert M.contrast(np.array([0.5, 0.5])) == 0.0


def test_isotonic_calibrator_round_trip_and_improves_ece(rng):
    s = rng.random(4000)
    safe = rng.random(4000) < s**3
    cal = M.IsotonicCalibrator().fit(s, safe)
    c = cal.transform(s)
    assert np.all(np.diff(c[np.argsort(s)]) >= -1e-12)  # monotone
    assert M.expected_calibration_error(c, safe) < 0.5 * M.expected_calibration_error(s, safe)
    cal2 = M.IsotonicCalibrator.from_dict(cal.to_dict())
    np.testing.assert_allclose(cal2.transform(s), c)
    assert np.isnan(cal.transform(np.array([np.nan])))[0]
    # outside the fitted range: clipped to the end values
    assert cal.transform(np.array([-1.0]))[0] == pytest.approx(cal.y_[0])


def test_footprint_margin_and_eligible_sites():
    assert M.footprint_margin_cells(4.0, 4.0) == 1
    assert M.footprint_margin_cells(4.0, 2.0) == 1
    assert M.footprint_margin_cells(10.0, 2.0) == 3
    assert M.footprint_margin_cells(0.0, 2.0) == 0
    obs = np.ones((7, 7), bool)
    obs[3, 5] = False
    e = M.eligible_sites(obs, 1)
    assert not e[0].any() and not e[-1].any() and not e[:, 0].any() and not e[:, -1].any()
    assert not e[2:5, 4:6].any()  # the unobserved cell and its neighbours
    assert e[3, 3] and e[1, 1] and e[5, 3] and e[1, 5]
    assert e.sum() == 25 - 6  # inner 5x5 less the 3x2 block next to the hole


def test_site_success_ties_and_random_baseline():
    safe = np.array([[True, False, True], [True, True, False]])
    elig = np.ones_like(safe)
    # constant engine -> expected success equals the random baseline
    s = np.full(safe.shape, 0.4)
    assert M.site_success(s, safe, elig) == pytest.approx(M.random_site_success(safe, elig))
    assert M.random_site_success(safe, elig) == pytest.approx(4 / 6)
    # best cell unsafe -> 0; best cell safe -> 1
    s2 = np.zeros(safe.shape)
    s2[0, 1] = 1.0
    assert M.site_success(s2, safe, elig) == 0.0
    s2[0, 1] = 0.0
    s2[1, 1] = 1.0
    assert M.site_success(s2, safe, elig) == 1.0
    # the best cell is ineligible -> the next best eligible one is chosen
    elig2 = elig.copy()
    elig2[1, 1] = False
    s2[0, 1] = 0.5
    assert M.site_success(s2, safe, elig2) == 0.0
    assert math.isnan(M.site_success(s2, safe, np.zeros_like(elig)))
