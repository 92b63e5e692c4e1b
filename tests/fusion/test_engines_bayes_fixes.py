"""Bayes without duplicated evidence, with heavy tails transformed and sample weights.

scikit-learn's GaussianNB (fitted on the transformed, de-duplicated columns with the
same sample weights) is the oracle.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.naive_bayes import GaussianNB

from landsafe.fusion import BayesEngine

RNG = np.random.default_rng(5)
N = 3000


def _data():
    y = (RNG.random(N) < 0.7).astype(int)
    slope = RNG.normal(0.1 + 0.1 * (1 - y), 0.05).clip(0)
    f = {"radar_slope": slope,
         "lidar_slope": slope + RNG.normal(0.0, 0.002, N),           # the same measurement
         "camera_roughness": RNG.lognormal(-6.0 + (1 - y), 1.0),      # heavy tail, skew >> 1
         "height": RNG.normal(0.0, 5.0, N)}
    return f, y


FEATURES = ("height", "radar_slope", "camera_roughness", "lidar_slope")


def test_a_duplicate_is_dropped_and_a_heavy_tail_log_transformed():
    f, y = _data()
    eng = BayesEngine(3, features=FEATURES).fit(f, y)
    assert eng.used == ("height", "radar_slope", "camera_roughness")
    assert eng.dropped["lidar_slope"][0] == "radar_slope"
    assert eng.dropped["lidar_slope"][1] > 0.95
    assert set(eng.transforms) == {"camera_roughness"}
    assert eng.transforms["camera_roughness"]["scale"] == pytest.approx(
        np.median(f["camera_roughness"]))
    back = BayesEngine.from_dict(json.loads(json.dumps(eng.to_dict())))
    assert back.used == eng.used and back.dropped == eng.dropped
    np.testing.assert_allclose(back.predict_safety(f), eng.predict_safety(f), rtol=1e-12)


def test_weighted_fit_matches_gaussian_nb_on_the_transformed_columns():
    f, y = _data()
    w = RNG.uniform(0.1, 1.0, N)
    eng = BayesEngine(3, features=FEATURES, var_smoothing=0.0).fit(f, y, sample_weight=w)
    s = eng.transforms["camera_roughness"]["scale"]
    X = np.column_stack([f["height"], f["radar_slope"], np.log1p(f["camera_roughness"] / s)])
    ref = GaussianNB(var_smoothing=0.0).fit(X, y, sample_weight=w)
    np.testing.assert_allclose(eng.predict_safety(f), ref.predict_proba(X)[:, 1], rtol=1e-7,
                               atol=1e-10)


def test_area_rows_twice_with_fraction_weights_equal_fractional_counts():
    """A cell seen twice (safe with weight p, unsafe with 1 - p) counts p and 1 - p."""
    p = RNG.uniform(0.0, 1.0, 500)
    x = RNG.normal(0.0, 1.0, 500)
    f = {"height": np.r_[x, x]}
    y = np.r_[np.ones(500, int), np.zeros(500, int)]
    eng = BayesEngine(1, features=("height",), var_smoothing=0.0).fit(
        f, y, sample_weight=np.r_[p, 1 - p])
    np.testing.assert_allclose(eng.class_prior_[1], p.mean())
    np.testing.assert_allclose(eng.theta_["height"][1], np.average(x, weights=p))
    np.testing.assert_allclose(eng.theta_["height"][0], np.average(x, weights=1 - p))


def test_the_fixes_can_be_switched_off():
    f, y = _data()
    eng = BayesEngine(3, features=FEATURES, max_correlation=None, max_skew=None).fit(f, y)
    assert eng.used == FEATURES and not eng.dropped and not eng.transforms


def test_bad_weights_are_refused():
    f, y = _data()
    with pytest.raises(ValueError, match="sample_weight"):
        BayesEngine(3, features=FEATURES).fit(f, y, sample_weight=-np.ones(N))
