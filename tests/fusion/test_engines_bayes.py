"""Naive-Bayes engine (issue 6): sklearn oracle, marginalisation, JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _engines_helpers import random_features
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.naive_bayes import BernoulliNB, GaussianNB

from landsafe.fusion import BayesEngine
from landsafe.fusion.bayes import TieredBayes, load_bayes
from landsafe.terrain.config import ConfigError, LandsafeError


def _labelled(rng, n, tier):
    f = random_features(rng, (n,), tier=tier)
    hazard = f.get("rocks", f.get("craters", np.zeros(n)))
    risk = f["radar_slope"] / 0.26 + np.abs(f["height"]) / 30 + hazard + rng.normal(0, 0.3, n)
    y = (risk < 1.0).astype(int)
    return f, y


def test_tier1_equals_sklearn_gaussian_nb(rng):
    f, y = _labelled(rng, 2000, 1)
    X = np.column_stack([f["height"], f["radar_slope"]])
    ref = GaussianNB().fit(X, y)
    eng = BayesEngine(1).fit(f, y)
    ft, _ = _labelled(rng, 500, 1)
    Xt = np.column_stack([ft["height"], ft["radar_slope"]])
    np.testing.assert_allclose(eng.predict_safety(ft), ref.predict_proba(Xt)[:, 1], atol=1e-9)
    np.testing.assert_allclose(eng.predict_proba(Xt), ref.predict_proba(Xt), atol=1e-9)
    np.testing.assert_allclose(eng.theta_["height"], ref.theta_[:, 0])
    np.testing.assert_allclose(eng.var_["radar_slope"], ref.var_[:, 1])


@pytest.mark.parametrize("tier", [2, 3])
def test_equals_gaussian_plus_bernoulli_composition(rng, tier):
    f, y = _labelled(rng, 3000, tier)
    eng = BayesEngine(tier).fit(f, y)
    cont = [k for k in eng.features if k not in ("craters", "rocks")]
    boo = [k for k in eng.features if k in ("craters", "rocks")]
    gnb = GaussianNB().fit(np.column_stack([f[k] for k in cont]), y)
    bnb = BernoulliNB().fit(np.column_stack([f[k] for k in boo]), y)
    ft, _ = _labelled(rng, 400, tier)
    Xc, Xb = np.column_stack([ft[k] for k in cont]), np.column_stack([ft[k] for k in boo])
    # joint log-likelihoods added, one (shared) log prior subtracted
    jll = (gnb.predict_joint_log_proba(Xc) + bnb.predict_joint_log_proba(Xb)
           - np.log(gnb.class_prior_))
    ref = np.exp(jll - np.logaddexp(jll[:, 0], jll[:, 1])[:, None])[:, 1]
    np.testing.assert_allclose(eng.predict_safety(ft), ref, atol=1e-9)
    grid = {k: v.reshape(20, 20) for k, v in ft.items()}
    np.testing.assert_allclose(eng.assess(grid, {"tier": tier}), ref.reshape(20, 20), atol=1e-9)


def test_missing_features_are_marginalised_not_imputed(rng):
    f, y = _labelled(rng, 3000, 3)
    eng = BayesEngine(3, var_smoothing=0.0).fit(f, y)
    ft, _ = _labelled(rng, 200, 3)
    ft["lidar_slope"][:100] = np.nan
    ft["lidar_roughness"][:100] = np.nan
    sub = BayesEngine(3, features=("height", "radar_slope", "rocks", "camera_roughness"),
                      var_smoothing=0.0).fit(f, y)
    got = eng.predict_safety(ft)
    np.testing.assert_allclose(got[:100], sub.predict_safety(ft)[:100], atol=1e-12)
    filled = dict(ft, lidar_slope=np.nan_to_num(ft["lidar_slope"]),
                  lidar_roughness=np.nan_to_num(ft["lidar_roughness"]))
    assert not np.allclose(got[:100], eng.predict_safety(filled)[:100])   # not zero-imputed
    # a feature absent from the dict is marginalised everywhere; all missing -> NaN
    del ft["rocks"]
    assert np.isfinite(eng.predict_safety(ft)).all()
    none = {k: np.full(5, np.nan) for k in eng.features}
    assert np.isnan(eng.predict_safety(none)).all()
    prior = BayesEngine(3, all_missing="prior").fit(f, y).predict_safety(none)
    np.testing.assert_allclose(prior, y.mean())
    # training features with NaN are fitted on the cells where they are present
    f["lidar_slope"][:1500] = np.nan
    part = BayesEngine(3, var_smoothing=0.0).fit(f, y)
    keep = slice(1500, None)
    ref = GaussianNB(var_smoothing=0.0).fit(f["lidar_slope"][keep, None], y[keep])
    np.testing.assert_allclose(part.theta_["lidar_slope"], ref.theta_[:, 0])


def test_json_round_trip_and_wrong_schema(rng, tmp_path):
    data = {t: _labelled(rng, 1500, t) for t in (1, 2, 3)}
    prov = {"dataset": "build/ds", "split": "train", "cells": 1500}
    tb = TieredBayes().fit(data, provenance=prov)
    path = tb.save(tmp_path / "bayes.json")
    again = load_bayes(path)
    assert isinstance(again, TieredBayes) and again.provenance == prov
    for t in (1, 2, 3):
        ft, _ = _labelled(rng, 50, t)
        np.testing.assert_array_equal(again.assess(ft, {"tier": t}), tb.assess(ft, {"tier": t}))
    raw = json.loads(path.read_text())
    assert raw["tiers"]["3"]["features"] == list(tb.model(3).features)
    assert raw["tiers"]["2"]["kinds"]["craters"] == "bernoulli"
    one = tb.model(2).save(tmp_path / "t2.json")
    assert BayesEngine.load(one).tier == 2
    with pytest.raises(ConfigError, match="schema"):
        BayesEngine.load(path)                       # a tiered file is not a single model
    raw["schema_version"] = 99
    (tmp_path / "v99.json").write_text(json.dumps(raw))
    with pytest.raises(ConfigError, match="schema_version"):
        TieredBayes.load(tmp_path / "v99.json")
    (tmp_path / "junk.json").write_text("[1, 2]")
    with pytest.raises(ConfigError):
        load_bayes(tmp_path / "junk.json")
    with pytest.raises(ConfigError, match="tier"):
        tb.model(3).assess(_labelled(rng, 5, 1)[0], {"tier": 1})
    with pytest.raises(LandsafeError, match="both classes"):
        BayesEngine(1).fit(data[1][0], np.ones(1500))


_MODEL = {}


def _model():
    if not _MODEL:
        rng = np.random.default_rng(3)
        f, y = _labelled(rng, 2000, 3)
        _MODEL[3] = BayesEngine(3).fit(f, y)
    return _MODEL[3]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.one_of(st.floats(-1e3, 1e3), st.just(np.nan)), min_size=6, max_size=6))
def test_bayes_scores_in_unit_interval(vals):
    eng = _model()
    f = {k: np.array([v]) for k, v in zip(eng.features, vals, strict=True)}
    s = eng.predict_safety(f)[0]
    assert np.isnan(s) == all(np.isnan(vals))
    assert np.isnan(s) or 0.0 <= s <= 1.0
