"""The contract every reasoning engine and decision fusion keeps (a check_estimator for landsafe).

A new engine joins by adding one entry to ``SCORERS`` (score name @ feature set;
both sets run the default veto forms, and ``@paper@printed`` the paper's printed
fuzzy and evidential forms).
Each scorer maps (features, context) to a safety grid; the checks:

* shape of the features, values in [0, 1], finite wherever every feature is present;
* NaN wherever ``context["observed"]`` is False, and where no feature has a value;
* more slope, more roughness or a detected rock never raises the score, for the
  engines whose rules promise it (the fuzzy rules and the evidence built on them,
  and min / max / avg / veto over those); the learned Bayes, stacking and
  ceiling promise nothing;
* the JSON form of a fitted engine gives the same scores after a round trip.
"""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest
from _engines_helpers import context, landsafe_context, random_features, random_landsafe_features

from landsafe.fusion import BayesEngine, EvidentialEngine, FuzzyEngine
from landsafe.fusion.bayes import TieredBayes
from landsafe.fusion.ceiling import CeilingEngine
from landsafe.fusion.decision import LearnedFusion, decision_fusion
from landsafe.fusion.names import ENGINES, FEATURE_SETS, FUSIONS, SCORES

SHAPE = (40,)
RNG = np.random.default_rng(20261215)
SMALL_TREES = {"max_iter": 30, "min_samples_leaf": 20}


def _labels(f):
    """A plausible truth: unsafe where slope, roughness or a rock is large."""
    return ~((f["lidar_slope"] > 0.2) | (f["lidar_roughness"] > 0.3) | (f["rocks"] > 0)
             | (f["radar_slope"] > 0.25))


def _ls_labels(f):
    """The same for the landsafe features: the lander limits of the test lander."""
    return ~((f["lidar_fp_slope"] > math.radians(15.0)) | (f["lidar_fp_roughness"] > 0.6)
             | (f["rock_height"] > 0.5) | (f["craters"] > 0))


FEATURES = {"paper": random_features, "landsafe": random_landsafe_features}
CONTEXTS = {"paper": context, "landsafe": landsafe_context}
_train = {fs: make(RNG, (4000,)) for fs, make in FEATURES.items()}
_y = {"paper": _labels(_train["paper"]).astype(int),
      "landsafe": _ls_labels(_train["landsafe"]).astype(int)}
_fuzzy = {fs: FuzzyEngine(feature_set=fs) for fs in FEATURES}
_evidential = {fs: EvidentialEngine(fuzzy=_fuzzy[fs]) for fs in FEATURES}
_bayes = {fs: TieredBayes({3: BayesEngine(3, feature_set=fs).fit(_train[fs], _y[fs])})
          for fs in FEATURES}
_ceiling = {fs: CeilingEngine(fs, params=SMALL_TREES).fit(3, _train[fs], _y[fs])
            for fs in FEATURES}


def _singles(fs, f, ctx, engines=ENGINES):
    eng = {"fuzzy": _fuzzy[fs], "bayes": _bayes[fs], "evidential": _evidential[fs]}
    return {e: eng[e].assess(f, ctx) for e in engines}


_learned = {fs: LearnedFusion(engines=ENGINES).fit(
    _singles(fs, _train[fs], CONTEXTS[fs](RNG, (4000,))), _y[fs]) for fs in FEATURES}


def _scorer(score, fs):
    engines = {"fuzzy": _fuzzy, "bayes": _bayes, "evidential": _evidential, "ceiling": _ceiling}
    if score in engines:
        return lambda f, c: engines[score][fs].assess(f, c)
    if score == "learned":
        return lambda f, c: decision_fusion(_singles(fs, f, c), "learned", model=_learned[fs])
    return lambda f, c: decision_fusion(_singles(fs, f, c), score)


_printed_fuzzy = FuzzyEngine(feature_set="paper", form="printed")
_printed = {"fuzzy": _printed_fuzzy,
            "evidential": EvidentialEngine(fuzzy=_printed_fuzzy, form="printed")}
SCORERS = {f"{s}@{fs}": (_scorer(s, fs), fs) for s in SCORES for fs in FEATURES}
SCORERS.update({f"{e}@paper@printed": (functools.partial(
    lambda f, c, e: _printed[e].assess(f, c), e=e), "paper") for e in _printed})
#: Scorers whose rules promise monotonicity, and what they are built from.
MONOTONE = {
    **{f"{e}@{fs}": SCORERS[f"{e}@{fs}"] for e in ("fuzzy", "evidential") for fs in FEATURES},
    **{f"{e}@paper@printed": SCORERS[f"{e}@paper@printed"] for e in _printed},
    **{f"{m}@{fs}": (functools.partial(lambda f, c, method, fs: decision_fusion(
        _singles(fs, f, c, ("fuzzy", "evidential")), method), method=m, fs=fs), fs)
       for m in ("min", "max", "avg", "veto") for fs in FEATURES},
}
#: Per feature set, (feature, step) pairs that add hazard (step None: 0 -> 1 detector).
WORSE = {
    "paper": [("radar_slope", 0.05), ("lidar_slope", 0.05), ("lidar_roughness", 0.1),
              ("rocks", None)],
    "landsafe": [("rock_height", 0.1), ("lidar_fp_slope", 0.05), ("lidar_fp_roughness", 0.1),
                 ("texture_gradient", 0.05), ("shadow_fraction", 0.02), ("craters", None)],
}


def _masked(score, observed):
    """What the onboard chain does with a scorer: NaN outside ``observed``."""
    return np.where(observed, score, np.nan)


def _inputs(fs):
    return FEATURES[fs](RNG, SHAPE), CONTEXTS[fs](RNG, SHAPE)


@pytest.mark.parametrize("name", sorted(SCORERS))
def test_unit_interval_and_finite_with_every_feature(name):
    scorer, fs = SCORERS[name]
    f, ctx = _inputs(fs)
    s = np.asarray(scorer(f, ctx))
    assert s.shape == SHAPE
    assert np.isfinite(s).all(), f"{name}: NaN although every feature is present"
    assert ((s >= 0) & (s <= 1)).all()
    assert s.std() > 0, f"{name}: the same score for every cell"


@pytest.mark.parametrize("name", sorted(SCORERS))
def test_nan_where_unobserved_or_without_any_feature(name):
    scorer, fs = SCORERS[name]
    f, ctx = _inputs(fs)
    for v in f.values():
        v[:5] = np.nan  # no feature at all in the first five cells
    observed = np.ones(SHAPE, bool)
    observed[5:10] = False
    ctx["observed"] = observed
    s = np.asarray(scorer(f, ctx))
    if name.split("@")[0] in ENGINES + ("ceiling",):  # the engines read the mask themselves
        assert np.isnan(s[5:10]).all()
    assert np.isnan(s[:5]).all(), f"{name}: a score invented where no feature exists"
    assert np.isfinite(s[10:]).all()
    assert np.isnan(_masked(s, observed)[5:10]).all()


@pytest.mark.parametrize(("name", "feature", "step"),
                         [(n, f, st) for n, (_, fs) in sorted(MONOTONE.items())
                          for f, st in WORSE[fs]])
def test_more_hazard_never_raises_the_score(name, feature, step):
    scorer, fs = MONOTONE[name]
    f, ctx = _inputs(fs)
    worse = {k: v.copy() for k, v in f.items()}
    if step is None:
        f[feature][:] = 0.0
        worse[feature][:] = 1.0
    else:
        worse[feature] = worse[feature] + step
    before, after = scorer(f, ctx), scorer(worse, ctx)
    assert np.all(np.asarray(after) <= np.asarray(before) + 1e-9), (name, feature)


def test_the_contract_covers_every_score_and_feature_set():
    assert {n.split("@")[0] for n in SCORERS} == set(SCORES) == set(ENGINES + FUSIONS
                                                                     + ("ceiling",))
    assert {n.split("@")[1] for n in SCORERS} == set(FEATURE_SETS)
    for fs in FEATURE_SETS:
        assert set(_bayes[fs].model(3).features) == set(FEATURE_SETS[fs][3])
    assert _fuzzy["paper"].form == "veto" and _fuzzy["landsafe"].form == "veto"
    assert _evidential["paper"].form == "veto" and _evidential["landsafe"].form == "veto"
    assert _printed["fuzzy"].form == "printed" and _printed["evidential"].form == "printed"


@pytest.mark.parametrize("fs", sorted(FEATURES))
@pytest.mark.parametrize("which", ["fuzzy", "bayes", "learned", "ceiling"])
def test_json_round_trip_keeps_the_scores(which, fs):
    f, ctx = _inputs(fs)
    if which == "fuzzy":
        back = FuzzyEngine.from_dict(json.loads(json.dumps(_fuzzy[fs].to_dict())))
        np.testing.assert_array_equal(back.assess(f, ctx), _fuzzy[fs].assess(f, ctx))
    elif which == "bayes":
        back = TieredBayes.from_dict(json.loads(json.dumps(_bayes[fs].to_dict())))
        np.testing.assert_allclose(back.assess(f, ctx), _bayes[fs].assess(f, ctx), rtol=1e-12)
    elif which == "ceiling":
        back = CeilingEngine.from_dict(json.loads(json.dumps(_ceiling[fs].to_dict())))
        np.testing.assert_array_equal(back.assess(f, ctx), _ceiling[fs].assess(f, ctx))
    else:
        back = LearnedFusion.from_dict(json.loads(json.dumps(_learned[fs].to_dict())))
        single = _singles(fs, f, ctx)
        np.testing.assert_allclose(back.predict(single), _learned[fs].predict(single),
                                   rtol=1e-12)
