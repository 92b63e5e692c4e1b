"""The contract every reasoning engine and decision fusion keeps (a check_estimator for landsafe).

A new engine joins by adding one entry to ``SCORERS``. Each scorer maps
(features, context) to a safety grid; the checks:

* shape of the features, values in [0, 1], finite wherever every feature is present;
* NaN wherever ``context["observed"]`` is False, and where no feature has a value;
* more slope, more roughness or a detected rock never raises the score, for the
  engines whose rules promise it (the fuzzy rules and the evidence built on them,
  and min / max / avg over those); the learned Bayes and stacking promise nothing;
* the JSON form of a fitted engine gives the same scores after a round trip.
"""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from _engines_helpers import context, random_features

from landsafe.fusion import BayesEngine, EvidentialEngine, FuzzyEngine
from landsafe.fusion.bayes import TieredBayes
from landsafe.fusion.decision import LearnedFusion, decision_fusion
from landsafe.fusion.names import ENGINES, FEATURES_BY_TIER

SHAPE = (40,)
RNG = np.random.default_rng(20261215)


def _labels(f):
    """A plausible truth: unsafe where slope, roughness or a rock is large."""
    return ~((f["lidar_slope"] > 0.2) | (f["lidar_roughness"] > 0.3) | (f["rocks"] > 0)
             | (f["radar_slope"] > 0.25))


_train = random_features(RNG, (4000,))
_bayes = TieredBayes({3: BayesEngine(3).fit(_train, _labels(_train).astype(int))})
_fuzzy = FuzzyEngine()
_evidential = EvidentialEngine(fuzzy=_fuzzy)


def _singles(f, ctx, engines=("fuzzy", "bayes", "evidential")):
    eng = {"fuzzy": _fuzzy, "bayes": _bayes, "evidential": _evidential}
    return {e: eng[e].assess(f, ctx) for e in engines}


_train_ctx = context(RNG, (4000,))
_learned = LearnedFusion(engines=ENGINES).fit(_singles(_train, _train_ctx),
                                              _labels(_train).astype(int))

SCORERS = {
    "fuzzy": lambda f, c: _fuzzy.assess(f, c),
    "bayes": lambda f, c: _bayes.assess(f, c),
    "evidential": lambda f, c: _evidential.assess(f, c),
    "min": lambda f, c: decision_fusion(_singles(f, c), "min"),
    "max": lambda f, c: decision_fusion(_singles(f, c), "max"),
    "avg": lambda f, c: decision_fusion(_singles(f, c), "avg"),
    "learned": lambda f, c: decision_fusion(_singles(f, c), "learned", model=_learned),
}
#: Scorers whose rules promise monotonicity, and what they are built from.
MONOTONE = {
    "fuzzy": SCORERS["fuzzy"],
    "evidential": SCORERS["evidential"],
    **{m: functools.partial(lambda f, c, method: decision_fusion(
        _singles(f, c, ("fuzzy", "evidential")), method), method=m) for m in ("min", "max", "avg")},
}


def _masked(score, observed):
    """What the onboard chain does with a scorer: NaN outside ``observed``."""
    return np.where(observed, score, np.nan)


@pytest.mark.parametrize("name", sorted(SCORERS))
def test_unit_interval_and_finite_with_every_feature(name):
    f, ctx = random_features(RNG, SHAPE), context(RNG, SHAPE)
    s = np.asarray(SCORERS[name](f, ctx))
    assert s.shape == SHAPE
    assert np.isfinite(s).all(), f"{name}: NaN although every feature is present"
    assert ((s >= 0) & (s <= 1)).all()
    assert s.std() > 0, f"{name}: the same score for every cell"


@pytest.mark.parametrize("name", sorted(SCORERS))
def test_nan_where_unobserved_or_without_any_feature(name):
    f, ctx = random_features(RNG, SHAPE), context(RNG, SHAPE)
    for v in f.values():
        v[:5] = np.nan  # no feature at all in the first five cells
    observed = np.ones(SHAPE, bool)
    observed[5:10] = False
    ctx["observed"] = observed
    s = np.asarray(SCORERS[name](f, ctx))
    if name in ("fuzzy", "bayes", "evidential"):  # the engines read the mask themselves
        assert np.isnan(s[5:10]).all()
    assert np.isnan(s[:5]).all(), f"{name}: a score invented where no feature exists"
    assert np.isfinite(s[10:]).all()
    assert np.isnan(_masked(s, observed)[5:10]).all()


@pytest.mark.parametrize("name", sorted(MONOTONE))
@pytest.mark.parametrize(("feature", "step"), [("radar_slope", 0.05), ("lidar_slope", 0.05),
                                               ("lidar_roughness", 0.1), ("rocks", None)])
def test_more_hazard_never_raises_the_score(name, feature, step):
    f, ctx = random_features(RNG, SHAPE), context(RNG, SHAPE)
    worse = {k: v.copy() for k, v in f.items()}
    if step is None:
        f[feature][:] = 0.0
        worse[feature][:] = 1.0
    else:
        worse[feature] = worse[feature] + step
    before, after = MONOTONE[name](f, ctx), MONOTONE[name](worse, ctx)
    assert np.all(np.asarray(after) <= np.asarray(before) + 1e-9), (name, feature)


def test_the_contract_covers_every_engine_and_fusion():
    assert set(SCORERS) == {"fuzzy", "bayes", "evidential", "min", "max", "avg", "learned"}
    assert set(_bayes.model(3).features) == set(FEATURES_BY_TIER[3])


@pytest.mark.parametrize("which", ["fuzzy", "bayes", "learned"])
def test_json_round_trip_keeps_the_scores(which):
    f, ctx = random_features(RNG, SHAPE), context(RNG, SHAPE)
    if which == "fuzzy":
        back = FuzzyEngine.from_dict(json.loads(json.dumps(_fuzzy.to_dict())))
        np.testing.assert_array_equal(back.assess(f, ctx), _fuzzy.assess(f, ctx))
    elif which == "bayes":
        back = TieredBayes.from_dict(json.loads(json.dumps(_bayes.to_dict())))
        np.testing.assert_allclose(back.assess(f, ctx), _bayes.assess(f, ctx), rtol=1e-12)
    else:
        back = LearnedFusion.from_dict(json.loads(json.dumps(_learned.to_dict())))
        single = _singles(f, ctx)
        np.testing.assert_allclose(back.predict(single), _learned.predict(single), rtol=1e-12)
