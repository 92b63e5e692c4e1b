"""How the engines read ``context`` (issue 6): lander, meta, layers, defaults."""

from __future__ import annotations

import numpy as np
import pytest
from _engines_helpers import LANDER, context, random_features

from landsafe.fusion import BayesEngine, EvidentialEngine, FuzzyEngine
from landsafe.fusion.bayes import TieredBayes
from landsafe.terrain import LanderSpec
from landsafe.terrain.config import ConfigError


def test_observed_mask_blanks_every_engine(rng):
    shape = (6, 7)
    feat = random_features(rng, shape)
    ctx = context(rng, shape)
    ctx["observed"] = rng.random(shape) < 0.5
    y = rng.random(500) < 0.5
    bayes = TieredBayes({3: BayesEngine(3).fit(random_features(rng, (500,)), y)})
    for eng in (FuzzyEngine(form="printed"), EvidentialEngine(form="printed"), bayes):
        s = eng.assess(feat, ctx)
        assert s.shape == shape
        assert np.isnan(s[~ctx["observed"]]).all() and np.isfinite(s[ctx["observed"]]).all()


def test_lander_spec_equals_its_dict_and_aux_layers_equal_top_level(rng):
    shape = (30,)
    feat = random_features(rng, shape)
    ctx = context(rng, shape)
    eng = FuzzyEngine(form="printed")
    ref = eng.assess(feat, ctx)
    obj = dict(ctx, lander=LanderSpec(**LANDER))
    np.testing.assert_array_equal(eng.assess(feat, obj), ref)
    aux = {k: ctx[k] for k in ("lidar_intensity", "lidar_incidence", "radar_incidence", "range")}
    nested = {"tier": 3, "lander": LANDER, "meta": ctx["meta"], "aux": aux}
    np.testing.assert_array_equal(eng.assess(feat, nested), ref)


def test_certainty_defaults_and_degradation(rng):
    eng = FuzzyEngine(form="printed")
    # nothing known: reflectance LIGHT, incidence 0, range DISTANT, no motion; the sun
    # has no default (the camera's certainty needs it), here at 45 deg as a vector
    sun45 = {"direction": [0.0, np.sqrt(0.5), np.sqrt(0.5)]}
    for s in ("radar", "lidar"):
        assert eng.sensor_certainty(s, {}) == 1.0
    assert eng.sensor_certainty("camera", {"meta": {"sun": sun45}}) == 1.0
    assert eng.sensor_certainty("camera", {"meta": {"sun": {"elevation_deg": 45.0}}}) == 1.0
    with pytest.raises(ConfigError, match="no default sun"):
        eng.sensor_certainty("camera", {})
    inc = np.radians([0.0, 45.0, 70.0])
    beta = eng.sensor_certainty("lidar", {"lidar_incidence": inc})
    assert beta[0] == 1.0 and beta[0] > beta[1] > beta[2]
    dark = eng.sensor_certainty("lidar", {"lidar_intensity": np.array([1.0, 1.0, 0.1])})
    assert dark[0] == 1.0 and dark[2] < 0.2
    far = {"meta": {"altitude": 990.0, "sensors": {"lidar": {"range_min": 0.0,
                                                             "range_max": 1000.0}}}}
    assert eng.sensor_certainty("lidar", far) == 0.5          # FAR -> MED (Table 7)
    low_sun = {"meta": {"sun": {"elevation_deg": 5.0}}}
    fast = {"meta": {"angular_rate": [0.1, 0.0, 0.0], "sun": sun45}}
    assert eng.sensor_certainty("camera", low_sun) < 0.2       # Table 8 row 2
    assert eng.sensor_certainty("camera", fast) < 0.2          # Table 8 row 1 (reinterpreted)


def test_tier_selects_sensors(rng):
    shape = (20,)
    feat = random_features(rng, shape)          # tier-3 features
    eng = FuzzyEngine(form="printed")
    t1 = eng.assess_layers(feat, {"tier": 1})
    assert set(t1) == {"s_radar", "beta_radar", "score"}
    np.testing.assert_array_equal(t1["score"], t1["s_radar"])
    t2 = eng.assess_layers(dict(feat, craters=feat["rocks"]),
                           {"tier": 2, "meta": {"sun": {"elevation_deg": 30.0}}})
    assert "s_camera" in t2 and "s_lidar" not in t2


def test_featureset_aux_layers_are_used(rng):
    """A FeatureSet from the features stage brings its aux layers, observed mask, tier."""
    from landsafe.fusion.features import FeatureSet

    shape = (5, 8)
    feat = random_features(rng, shape)
    aux = {"lidar_intensity": rng.uniform(0.05, 2.0, shape),
           "incidence_angle": rng.uniform(0.0, 1.4, shape),
           "range_lidar": rng.uniform(10.0, 1000.0, shape),
           "range_radar": rng.uniform(50.0, 12000.0, shape)}
    observed = rng.random(shape) < 0.8
    fs = FeatureSet(features=feat, aux=aux, observed=observed, observed_by={}, tier=3,
                    grid=None)
    base = {"lander": LANDER, "meta": context(rng, shape)["meta"]}
    explicit = dict(base, tier=3, observed=observed,
                    lidar_intensity=aux["lidar_intensity"],
                    lidar_incidence=aux["incidence_angle"], radar_incidence=aux["incidence_angle"],
                    range={"lidar": aux["range_lidar"], "radar": aux["range_radar"]})
    for eng in (FuzzyEngine(form="printed"), EvidentialEngine(form="printed")):
        got = eng.assess(fs, base)
        np.testing.assert_array_equal(got, eng.assess(feat, explicit))
        assert np.isnan(got[~observed]).all()
    beta = FuzzyEngine(form="printed").assess_layers(fs, base)["beta_lidar"]
    assert np.ptp(beta) > 0                       # the per-cell layers were read
