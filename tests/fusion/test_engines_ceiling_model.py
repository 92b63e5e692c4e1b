"""The ceiling engine's file format (skops, trusted types only) and the model per feature set."""

from __future__ import annotations

import base64
import copy
import json
import operator

import numpy as np
import pytest
import skops.io as sio
from _engines_helpers import landsafe_context, random_features, random_landsafe_features
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.preprocessing import FunctionTransformer

from landsafe.fusion import BayesEngine, EvidentialEngine, FuzzyEngine, OnboardPipeline
from landsafe.fusion.bayes import TieredBayes
from landsafe.fusion.ceiling import CeilingEngine
from landsafe.fusion.model import MODEL_SCHEMA, MODEL_VERSION, check_model
from landsafe.fusion.names import SCORES
from landsafe.terrain.config import ConfigError

RNG = np.random.default_rng(3)
TREES = {"max_iter": 25, "min_samples_leaf": 10}


def _fit_ceiling(fs="landsafe"):
    make = random_landsafe_features if fs == "landsafe" else random_features
    f = make(RNG, (2000,), nan_frac=0.1)
    key = "rock_height" if fs == "landsafe" else "rocks"
    y = (np.nan_to_num(f[key]) < 0.5).astype(int)
    return CeilingEngine(fs, params=TREES).fit(3, f, y, sample_weight=RNG.uniform(0.5, 1, 2000)), f


def test_ceiling_round_trips_through_the_model_file_with_identical_predictions(tmp_path):
    ceiling, f = _fit_ceiling()
    path = tmp_path / "ceiling.json"
    path.write_text(json.dumps(ceiling.to_dict()))
    back = CeilingEngine.from_dict(json.loads(path.read_text()))
    a, b = ceiling.predict_safety(f, 3), back.predict_safety(f, 3)
    np.testing.assert_array_equal(a, b)
    assert np.isfinite(a).all() and a.std() > 0    # NaN features handled by the trees
    # the same predictions as sklearn on the same matrix
    names = ceiling.features(3)
    X = np.column_stack([f[n] for n in names])
    np.testing.assert_array_equal(a, ceiling.models[3].predict_proba(X)[:, 1])


def test_ceiling_refuses_untrusted_types():
    ceiling, _ = _fit_ceiling()
    d = ceiling.to_dict()
    evil = sio.dumps(FunctionTransformer(func=operator.methodcaller("pop")))
    d["tiers"]["3"]["skops_base64"] = base64.b64encode(evil).decode()
    with pytest.raises(ConfigError, match="untrusted.*operator.methodcaller"):
        CeilingEngine.from_dict(d)
    d["tiers"]["3"]["skops_base64"] = "not base64!"
    with pytest.raises(ConfigError, match="ceiling model"):
        CeilingEngine.from_dict(d)


def test_ceiling_needs_both_classes():
    f = random_landsafe_features(RNG, (100,))
    with pytest.raises(Exception, match="both safe and unsafe"):
        CeilingEngine("landsafe").fit(3, f, np.ones(100, int))
    assert isinstance(CeilingEngine("landsafe").fit(3, f, np.r_[np.ones(50), np.zeros(50)])
                      .models[3], HistGradientBoostingClassifier)


def _part(fs):
    make = random_landsafe_features if fs == "landsafe" else random_features
    f = make(RNG, (2000,))
    key = "rock_height" if fs == "landsafe" else "rocks"
    y = (f[key] < 0.5).astype(int)
    fz = FuzzyEngine(feature_set=fs)
    ev = EvidentialEngine(fuzzy=fz)
    ceiling = CeilingEngine(fs, params=TREES).fit(3, f, y)
    op = {"threshold": 0.5, "target_false_safe": 0.01, "val_false_safe": 0.0,
          "val_safe_kept": 0.6}
    return {"fuzzy": fz.to_dict(),
            "bayes": TieredBayes({3: BayesEngine(3, feature_set=fs).fit(f, y)}).to_dict(),
            "evidential": {"form": ev.form, "score": ev.score,
                           "reliability": ev.reliability, "use_certainty": True},
            "weights": None, "learned": {}, "ceiling": ceiling.to_dict(), "calibrators": {},
            "operating_points": {"3": {s: dict(op) for s in SCORES}}}


MODEL = {"schema": MODEL_SCHEMA, "schema_version": MODEL_VERSION,
         "default_feature_set": "landsafe",
         "feature_sets": {"landsafe": _part("landsafe"), "paper": _part("paper")}}


def test_from_model_picks_the_feature_set_and_its_form():
    check_model(json.loads(json.dumps(MODEL)))
    default = OnboardPipeline.from_model(MODEL)
    paper = OnboardPipeline.from_model(MODEL, "paper")
    assert default.feature_set == "landsafe" and default.fuzzy.form == "veto"
    assert default.evidential.form == "veto" and default.ceiling is not None
    assert paper.feature_set == "paper" and paper.fuzzy.form == "veto"
    f, ctx = random_landsafe_features(RNG, (30,)), landsafe_context(RNG, (30,))
    obs = np.ones(30, bool)
    scores, _ = default.assess(f, ctx, obs)
    assert set(scores) == set(SCORES)
    assert np.isfinite(scores["ceiling"]).all() and np.isfinite(scores["veto"]).all()
    with pytest.raises(ConfigError, match="feature_set"):
        OnboardPipeline.from_model({**MODEL, "feature_sets": {"paper": MODEL["feature_sets"]
                                                              ["paper"]},
                                    "default_feature_set": "paper"}, "landsafe")


def test_default_pipeline_per_feature_set():
    assert OnboardPipeline.default().feature_set == "landsafe"
    p = OnboardPipeline.default(feature_set="paper")
    assert p.fuzzy.form == "veto" and p.evidential.form == "veto"
    p = OnboardPipeline.default(feature_set="paper", form="printed")
    assert p.fuzzy.form == "printed" and p.evidential.form == "printed"


def _broken(edit):
    m = copy.deepcopy(MODEL)
    edit(m)
    return m


@pytest.mark.parametrize(("edit", "match"), [
    (lambda m: m.update(schema_version=1), "^model: schema_version: 1: expected 2$"),
    (lambda m: m.pop("feature_sets"), "^model: feature_sets: missing"),
    (lambda m: m.update(feature_sets={}), r"^model: feature_sets: \{\}: expected at least 1"),
    (lambda m: m["feature_sets"].update(table3=m["feature_sets"]["paper"]),
     "^model: feature_sets.table3 \\(key\\): \"table3\": expected 'paper' or 'landsafe'"),
    (lambda m: m["feature_sets"]["paper"].pop("ceiling"),
     "^model: feature_sets.paper.ceiling: missing"),
    (lambda m: m["feature_sets"].update(paper=[1, 2]),
     r"^model: feature_sets.paper: \[1, 2\]: expected a JSON object$"),
    (lambda m: m["feature_sets"]["paper"].update(fuzzy=None),
     "^model: feature_sets.paper.fuzzy: null: expected a JSON object$"),
    (lambda m: m["feature_sets"]["paper"].update(ceiling="abc"),
     "^model: feature_sets.paper.ceiling: \"abc\": expected a JSON object$"),
    (lambda m: m["feature_sets"]["landsafe"]["operating_points"]["3"]["veto"].update(
        threshold=float("nan")),
     "^model: feature_sets.landsafe.operating_points.3.veto.threshold: NaN: expected a finite"),
    (lambda m: m["feature_sets"]["landsafe"]["operating_points"].update({"4": {}}),
     "^model: feature_sets.landsafe.operating_points.4 \\(key\\): \"4\": expected '1'"),
    (lambda m: m["feature_sets"]["landsafe"]["operating_points"]["3"].update(best={}),
     "^model: feature_sets.landsafe.operating_points.3.best \\(key\\): \"best\": expected "
     "'fuzzy'"),
    (lambda m: m.update(default_feature_set="table3"),
     "^model: default_feature_set: \"table3\": expected 'paper' or 'landsafe'$"),
])
def test_check_model_rejects_malformed_feature_sets(edit, match):
    with pytest.raises(ConfigError, match=match):
        check_model(_broken(edit))
