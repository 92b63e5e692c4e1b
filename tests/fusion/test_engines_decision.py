"""Decision fusion (issue 6): Eqs. 16-18, NaN handling, learned stacking."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from landsafe.fusion import decision_fusion
from landsafe.fusion.decision import LearnedFusion
from landsafe.terrain.config import ConfigError

unit = st.floats(0, 1)


@settings(max_examples=60, deadline=None)
@given(arrays(float, (3, 6), elements=st.one_of(unit, st.just(np.nan))),
       st.tuples(st.floats(0.01, 5), st.floats(0.01, 5), st.floats(0.01, 5)))
def test_min_le_avg_le_max(a, w):
    scores = {"fuzzy": a[0], "bayes": a[1], "evidential": a[2]}
    weights = dict(zip(scores, w, strict=True))
    lo = decision_fusion(scores, "min")
    hi = decision_fusion(scores, "max")
    for wt in (None, weights):
        avg = decision_fusion(scores, "avg", wt)
        ok = np.isfinite(a).any(axis=0)
        assert np.array_equal(np.isfinite(avg), ok)
        assert np.all(lo[ok] <= avg[ok] + 1e-12) and np.all(avg[ok] <= hi[ok] + 1e-12)
        assert np.all((avg[ok] >= 0) & (avg[ok] <= 1))


def test_equations_and_nan_handling():
    s = {"fuzzy": np.array([0.2, 0.2, np.nan, np.nan]),
         "bayes": np.array([0.8, np.nan, 0.5, np.nan]),
         "evidential": np.array([0.5, 0.6, np.nan, np.nan])}
    np.testing.assert_allclose(decision_fusion(s, "min"), [0.2, 0.2, 0.5, np.nan])
    np.testing.assert_allclose(decision_fusion(s, "max"), [0.8, 0.6, 0.5, np.nan])
    np.testing.assert_allclose(decision_fusion(s, "avg"), [0.5, 0.4, 0.5, np.nan])
    w = {"fuzzy": 0.5, "bayes": 0.25, "evidential": 0.25}
    np.testing.assert_allclose(decision_fusion(s, "avg", w),
                               [0.425, (0.5 * 0.2 + 0.25 * 0.6) / 0.75, 0.5, np.nan])
    two = decision_fusion({"fuzzy": np.array([0.2]), "bayes": np.array([0.6])}, "avg")
    np.testing.assert_allclose(two, [0.4])          # renormalised over engines present
    with pytest.raises(ConfigError, match="method"):
        decision_fusion(s, "median")
    with pytest.raises(ConfigError, match="weights"):
        decision_fusion(s, "avg", {"fuzzy": -1})
    with pytest.raises(ConfigError, match="model"):
        decision_fusion(s, "learned")


def _logit(p):
    p = np.clip(p, 1e-6, 1 - 1e-6)
    return np.log(p / (1 - p))


def test_learned_fusion_matches_logistic_regression_when_no_weight_is_negative(rng):
    from sklearn.linear_model import LogisticRegression

    n = 3000
    y = rng.random(n) < 0.6
    a = np.clip(np.where(y, 0.7, 0.3) + rng.normal(0, 0.15, n), 0, 1)
    b = np.clip(np.where(y, 0.6, 0.4) + rng.normal(0, 0.2, n), 0, 1)
    scores = {"fuzzy": a, "bayes": b}
    model = LearnedFusion(C=0.5).fit(scores, y)
    lr = LogisticRegression(C=0.5, tol=1e-10, max_iter=1000).fit(
        np.column_stack([_logit(a), _logit(b)]), y.astype(int))
    assert (lr.coef_ > 0).all()
    np.testing.assert_allclose(model.coef_, lr.coef_[0], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(model.intercept_, lr.intercept_[0], rtol=1e-4, atol=1e-5)


def test_learned_fusion_weighs_the_informative_engine_and_never_inverts_one(rng, tmp_path):
    n = 4000
    y = rng.random(n) < 0.6
    good = np.clip(np.where(y, 0.75, 0.25) + rng.normal(0, 0.15, n), 0, 1)
    noise = rng.random(n)
    inverted = 1 - np.clip(np.where(y, 0.7, 0.3) + rng.normal(0, 0.2, n), 0, 1)
    scores = {"fuzzy": good, "bayes": noise, "evidential": inverted}
    model = LearnedFusion().fit(scores, y, provenance={"split": "val"})
    c = dict(zip(model.engines, model.coef_, strict=True))
    # the anti-correlated engine gets weight 0, not a negative one
    assert c["fuzzy"] > 1.0 and 0 <= c["bayes"] < 0.3 and c["evidential"] == 0.0
    p = decision_fusion(scores, "learned", model=model)
    acc_learned = np.mean((p > 0.5) == y)
    acc_avg = np.mean((decision_fusion(scores, "avg") > 0.5) == y)
    assert acc_learned > acc_avg + 0.1
    again = LearnedFusion.load(model.save(tmp_path / "fusion.json"))
    np.testing.assert_array_equal(again.predict(scores), p)
    # NaN score = its term dropped; no score at all = NaN
    part = dict(scores, bayes=np.full(n, np.nan))
    z = model.intercept_ + c["fuzzy"] * _logit(good) + c["evidential"] * _logit(inverted)
    np.testing.assert_allclose(model.predict(part), 1 / (1 + np.exp(-z)), atol=1e-12)
    empty = {k: np.full(3, np.nan) for k in scores}
    assert np.isnan(model.predict(empty)).all()
