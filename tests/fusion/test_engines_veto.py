"""The veto forms: a hazard the sensors resolve makes a cell unsafe, whatever else is seen.

Independent truths: the clear cells are built inside every feature's safe label
(membership.toml), the rock cell is one of them with a rock twice the lander limit;
the certainty is checked against terrain.resolvability's rule; the evidential
scores against masses worked out by hand from evidential.toml.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _engines_helpers import LANDER, random_landsafe_features

from landsafe.fusion import BayesEngine, EvidentialEngine, FuzzyEngine
from landsafe.fusion.decision import HUNSAFE_CALL, decision_fusion
from landsafe.terrain.resolvability import resolution_certainty, sensor_spacing_m

N = 200
RNG = np.random.default_rng(11)
ROCK = 2.0 * LANDER["max_rock_height_m"]
SLOPE = math.radians(LANDER["max_slope_deg"])
RMS = LANDER["max_roughness_m"]


def _clear(rng, n):
    """Tier-3 landsafe features inside every feature's safe (first) label."""
    return {"craters": np.zeros(n), "rock_height": np.zeros(n),
            "texture_gradient": rng.uniform(0.0, 0.05, n),
            "texture_spread": rng.uniform(0.0, 0.05, n),
            "shadow_fraction": rng.uniform(0.0, 0.01, n),
            "lidar_fp_slope": rng.uniform(0.0, 0.5 * SLOPE, n),
            "lidar_fp_roughness": rng.uniform(0.0, 1.0 * RMS, n)}


def _with_rock(f):
    """The clear cells plus one more: a copy of the first with a detected rock."""
    out = {k: np.append(v, v[0]) for k, v in f.items()}
    out["rock_height"][-1] = ROCK
    return out


def _ctx(n, camera):
    return {"tier": 3, "lander": dict(LANDER), "meta": {"tier": 3},
            "aux": {"spacing_camera": np.full(n, camera), "spacing_lidar": np.full(n, 0.3),
                    "spacing_radar": np.full(n, 30.0)}}


def _labels(f):
    return ~((f["lidar_fp_slope"] > SLOPE) | (f["lidar_fp_roughness"] > 3 * RMS)
             | (f["rock_height"] > LANDER["max_rock_height_m"]) | (f["craters"] > 0))


_fuzzy = FuzzyEngine(feature_set="landsafe")
_evidential = EvidentialEngine(fuzzy=_fuzzy)
_train = random_landsafe_features(RNG, (5000,))
_bayes = BayesEngine(3, feature_set="landsafe").fit(_train, _labels(_train).astype(int))
ENGINES = {"fuzzy": _fuzzy.assess, "evidential": _evidential.assess,
           "bayes": lambda f, c: _bayes.assess(f, c)}


def _all_scores(f, ctx):
    s = {e: np.asarray(fn(f, ctx)) for e, fn in ENGINES.items()}
    s["veto"] = decision_fusion(s, "veto")
    return s


@pytest.mark.parametrize("score", ["fuzzy", "bayes", "evidential", "veto"])
def test_a_detected_rock_scores_below_every_clear_cell(score):
    f = _with_rock(_clear(RNG, N))
    s = _all_scores(f, _ctx(N + 1, camera=0.1))[score]   # 10 px across a 1 m rock
    assert np.isfinite(s).all()
    assert s[-1] < s[:-1].min(), (score, s[-1], s[:-1].min())


def test_the_veto_fusion_takes_the_minimum_only_below_the_hunsafe_call():
    s = _all_scores(_with_rock(_clear(RNG, N)), _ctx(N + 1, camera=0.1))
    lo = np.minimum.reduce([s["fuzzy"], s["bayes"], s["evidential"]])
    avg = (s["fuzzy"] + s["bayes"] + s["evidential"]) / 3.0
    np.testing.assert_allclose(s["veto"], np.where(lo < HUNSAFE_CALL, lo, avg))
    assert s["fuzzy"][-1] == 0.0 and s["veto"][-1] == 0.0
    assert np.isclose(s["veto"][:-1], avg[:-1]).mean() > 0.9   # clear cells keep the vote


@pytest.mark.parametrize("score", ["fuzzy", "evidential", "veto"])
def test_an_unresolved_sensor_cannot_veto(score):
    """A 2 m camera spacing cannot see a 1 m rock: the rock changes nothing."""
    f = _with_rock(_clear(RNG, N))
    no_rock = {k: v.copy() for k, v in f.items()}
    no_rock["rock_height"][-1] = 0.0
    ctx = _ctx(N + 1, camera=2.0)
    assert resolution_certainty("camera", "rock", 2.0, LANDER) == 0.0
    fused = ("fuzzy", "evidential")
    a = {e: np.asarray(ENGINES[e](f, ctx)) for e in fused}
    b = {e: np.asarray(ENGINES[e](no_rock, ctx)) for e in fused}
    a["veto"], b["veto"] = decision_fusion(a, "veto"), decision_fusion(b, "veto")
    assert a[score][-1] == b[score][-1]
    assert a[score][-1] >= np.median(a[score][:-1]) - 0.2  # scored like the clear cells


def test_fuzzy_veto_strength_is_the_resolution_certainty():
    """0.4 m spacing: 2.5 samples across a 1 m rock, certainty 0.5 -> score 1 - 0.5."""
    f = {"rock_height": np.array([ROCK, 0.0]), "texture_gradient": np.zeros(2),
         "texture_spread": np.zeros(2), "shadow_fraction": np.zeros(2)}
    c = resolution_certainty("camera", "rock", 0.4, LANDER)
    assert c == pytest.approx(0.5)
    layers = _fuzzy.assess_layers(f, _ctx(2, camera=0.4))
    np.testing.assert_allclose(layers["score"], [1.0 - c, 1.0])
    np.testing.assert_allclose(layers["c_rock_height"], [c, c])
    np.testing.assert_allclose(layers["base"], [1.0, 1.0])


def test_certainty_falls_back_to_the_altimeter_spacing():
    """Without the aux layer the spacing is sensor_spacing_m(altitude, sensor meta)."""
    cam = {"fov_deg": 10.0, "shape": [512, 512]}
    meta = {"tier": 3, "altitude": 1800.0, "sensors": {"camera": cam}}
    spacing = sensor_spacing_m("camera", 1800.0, cam)
    f = {"rock_height": np.array([ROCK]), "texture_gradient": np.zeros(1)}
    via_meta = _fuzzy.assess(f, {"tier": 3, "lander": LANDER, "meta": meta})
    via_aux = _fuzzy.assess(f, {"tier": 3, "lander": LANDER, "meta": meta,
                                "aux": {"spacing_camera": np.array([spacing])}})
    c = resolution_certainty("camera", "rock", spacing, LANDER)
    assert 0.0 < c < 1.0
    np.testing.assert_allclose(via_meta, [1.0 - c])
    np.testing.assert_array_equal(via_meta, via_aux)


@pytest.mark.parametrize("score", ["pl", "betp"])
def test_evidential_veto_matches_hand_worked_masses(score):
    """Camera reliability 0.7, certainty 0.5: the rock feature gives m(present) = 0.35 on
    the rock frame; the three LOW texture features (rock evidence at area scale) give
    m(absent) = 0.6 each, discounted by 0.7 x (1 - 0.5), on the same frame; Dempster."""
    ev = EvidentialEngine(fuzzy=_fuzzy, score=score)
    f = {"rock_height": np.array([ROCK]), "texture_gradient": np.zeros(1),
         "texture_spread": np.zeros(1), "shadow_fraction": np.zeros(1)}
    got = ev.assess(f, _ctx(1, camera=0.4))
    r, c = 0.7, 0.5
    rock = (0.0, r * c, 1.0 - r * c)                       # (absent, present, theta)
    theta_tex = (1.0 - 0.6 * r * (1.0 - c)) ** 3           # three texture masses, no conflict
    tex = (1.0 - theta_tex, 0.0, theta_tex)
    k = tex[0] * rock[1]                                   # conflict absent x present
    m_absent = tex[0] * rock[2] / (1.0 - k)
    m_present = rock[1] * tex[2] / (1.0 - k)
    m_theta = rock[2] * tex[2] / (1.0 - k)
    want = 1.0 - m_present if score == "pl" else m_absent + 0.5 * m_theta
    np.testing.assert_allclose(got, [want], rtol=1e-12)


def test_both_sets_default_to_the_veto_form_and_the_printed_form_stays_an_option():
    fz = FuzzyEngine()
    assert fz.feature_set == "paper" and fz.form == "veto"
    assert EvidentialEngine(fuzzy=fz).score == "pl"
    printed = FuzzyEngine(form="printed")
    assert EvidentialEngine(fuzzy=printed, form="printed").score == "betp"
    assert EvidentialEngine(fuzzy=_fuzzy).score == "pl"


def test_breakpoints_are_fitted_per_tier_and_zeros_stay_in_the_first_label():
    fz = FuzzyEngine(feature_set="landsafe")
    vals = np.r_[np.zeros(900), RNG.uniform(0.0, 0.3, 100)]  # 90 % of cells without shadow
    pts = fz.fit_breakpoints("shadow_fraction", 2, vals)
    assert np.all(np.diff(pts) > 0)
    p2 = fz.partitions({"tier": 2})["shadow_fraction"]
    p3 = fz.partitions({"tier": 3})["shadow_fraction"]
    np.testing.assert_allclose(p2.points, pts)
    np.testing.assert_allclose(p3.points, fz.membership["shadow_fraction"]["points"])
    assert p2.memberships(np.array([0.0]))["LOW"][0] == 1.0
    hi = np.quantile(vals, 0.95)
    assert p2.memberships(np.array([hi]))["HIGH"][0] == pytest.approx(1.0)


def test_without_certainty_every_resolving_feature_vetoes():
    f = _with_rock(_clear(RNG, 5))
    coarse = _ctx(6, camera=2.0)
    assert FuzzyEngine(feature_set="landsafe", use_certainty=False).assess(f, coarse)[-1] == 0.0
    assert _fuzzy.assess(f, coarse)[-1] > 0.5


def test_the_pipeline_asks_for_its_feature_set(monkeypatch):
    import landsafe.fusion.pipeline as P

    seen = {}

    def fake(observation, meta, grid, *, lander=None, feature_set=None):
        seen["feature_set"] = feature_set
        return "features"

    monkeypatch.setattr(P, "extract_features", fake)
    for fs in ("paper", "landsafe"):
        assert P.OnboardPipeline.default(feature_set=fs).extract(None, {}, None) == "features"
        assert seen["feature_set"] == fs


def test_fuzzy_veto_combines_the_causes_with_its_t_norm():
    """Safe iff every cause is absent: the product of the per-cause safeties by default,
    their minimum with tnorm="min"; two half-marginal causes score lower than either."""
    n = 200
    f = random_landsafe_features(RNG, (n,))
    ctx = _ctx(n, camera=0.1)
    for tnorm, combine in (("product", np.prod), ("min", np.min)):
        layers = FuzzyEngine(feature_set="landsafe", tnorm=tnorm).assess_layers(f, ctx)
        causes = np.stack([layers[k] for k in layers if k.startswith("veto_")])
        want = np.clip(combine(causes, axis=0), 0.0, 1.0)
        np.testing.assert_allclose(layers["score"], want, rtol=1e-12, err_msg=tnorm)
    prod = FuzzyEngine(feature_set="landsafe").assess(f, ctx)
    low = FuzzyEngine(feature_set="landsafe", tnorm="min").assess(f, ctx)
    assert np.all(prod <= low + 1e-12) and np.any(prod < low - 1e-3)


def test_the_printed_form_runs_on_table_3_features_only():
    from landsafe.terrain.config import ConfigError

    with pytest.raises(ConfigError, match="no printed form"):
        FuzzyEngine(feature_set="landsafe", form="printed")
    with pytest.raises(ConfigError, match="no printed form"):
        EvidentialEngine(fuzzy=_fuzzy, form="printed")
    assert FuzzyEngine(feature_set="paper", form="printed").form == "printed"
