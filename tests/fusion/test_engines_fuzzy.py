"""Fuzzy engine (issue 6): oracles simpful / scikit-fuzzy, properties, data files."""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest
from _engines_helpers import LANDER, META, context, random_features
from hypothesis import given, settings
from hypothesis import strategies as st

from landsafe.fusion import FuzzyEngine
from landsafe.fusion import testing as oracles
from landsafe.fusion.membership import DATA_DIR
from landsafe.terrain.config import ConfigError

N_ORACLE = 40

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning:skfuzzy")


def _oracle_inputs(feat, ctx, i):
    """Inputs of Tables 4-8 for cell i, computed here from the raw layers."""
    meta = ctx["meta"]
    sens = meta["sensors"]

    def rnorm(s):
        return (ctx["range"][s][i] - sens[s]["range_min"]) / (sens[s]["range_max"]
                                                              - sens[s]["range_min"])

    inten = ctx["lidar_intensity"]
    return {
        "table4": {"height": feat["height"][i], "slope": feat["radar_slope"][i]},
        "table5": {"hazard": feat["rocks"][i], "camera_roughness": feat["camera_roughness"][i]},
        "table6": {"lidar_roughness": feat["lidar_roughness"][i],
                   "slope": feat["lidar_slope"][i]},
        "radar7": {"reflectance": 1.0, "incidence": ctx["radar_incidence"][i],
                   "range": rnorm("radar")},
        "lidar7": {"reflectance": inten[i] / np.median(inten),
                   "incidence": ctx["lidar_incidence"][i], "range": rnorm("lidar")},
        "table8": {"sun_angle": math.radians(meta["sun"]["elevation_deg"]),
                   "angular_motion": float(np.linalg.norm(meta["angular_rate"])),
                   "range": rnorm("camera")},
    }


@pytest.mark.parametrize("tnorm", ["min", "product"])
def test_fuzzy_engine_equals_simpful(rng, tnorm):
    shape = (N_ORACLE,)
    feat = random_features(rng, shape)
    ctx = context(rng, shape)
    eng = FuzzyEngine(form="printed", tnorm=tnorm)
    layers = eng.assess_layers(feat, ctx)
    systems = {t: oracles.simpful_system(t, tnorm=tnorm, lander=LANDER)
               for t in ("table4", "table5", "table6", "table7", "table8")}
    for i in range(N_ORACLE):
        inp = _oracle_inputs(feat, ctx, i)
        s = {"radar": oracles.simpful_eval(systems["table4"], inp["table4"]),
             "camera": oracles.simpful_eval(systems["table5"], inp["table5"]),
             "lidar": oracles.simpful_eval(systems["table6"], inp["table6"])}
        b = {"radar": oracles.simpful_eval(systems["table7"], inp["radar7"]),
             "camera": oracles.simpful_eval(systems["table8"], inp["table8"]),
             "lidar": oracles.simpful_eval(systems["table7"], inp["lidar7"])}
        for k in s:
            assert layers[f"s_{k}"][i] == pytest.approx(s[k], abs=1e-6)
            assert layers[f"beta_{k}"][i] == pytest.approx(b[k], abs=1e-6)
        eq9 = sum(b[k] * s[k] for k in s) / sum(b.values())   # Eq. 9
        assert layers["score"][i] == pytest.approx(eq9, abs=1e-6)


def test_centroid_equals_scikit_fuzzy(rng):
    shape = (25,)
    feat = random_features(rng, shape)
    ctx = context(rng, shape)
    layers = FuzzyEngine(form="printed", tnorm="min", defuzz="centroid").assess_layers(feat, ctx)
    sims = {t: oracles.skfuzzy_system(t, lander=LANDER)
            for t in ("table4", "table5", "table6", "table7")}
    for i in range(shape[0]):
        inp = _oracle_inputs(feat, ctx, i)
        assert layers["s_radar"][i] == pytest.approx(
            oracles.skfuzzy_eval(sims["table4"], inp["table4"]), abs=1e-6)
        assert layers["s_camera"][i] == pytest.approx(
            oracles.skfuzzy_eval(sims["table5"], inp["table5"]), abs=1e-6)
        assert layers["s_lidar"][i] == pytest.approx(
            oracles.skfuzzy_eval(sims["table6"], inp["table6"]), abs=1e-6)
        assert layers["beta_lidar"][i] == pytest.approx(
            oracles.skfuzzy_eval(sims["table7"], inp["lidar7"]), abs=1e-6)


def test_printed_rules_variant_equals_simpful_printed(rng):
    shape = (20,)
    ctx = context(rng, shape)
    ctx["meta"] = dict(META, angular_rate=[0.0, 0.0, 0.004])  # SMALL motion
    eng = FuzzyEngine(form="printed", tnorm="min", rules="printed")
    sysm = oracles.simpful_system("table8", variant="printed", lander=LANDER)
    beta = eng.sensor_certainty("camera", ctx)
    for i in range(shape[0]):
        inp = _oracle_inputs(random_features(rng, shape), ctx, i)["table8"]
        assert beta[i] == pytest.approx(oracles.simpful_eval(sysm, inp), abs=1e-6)
    # as printed, SMALL angular motion lowers the camera certainty (row 1);
    # as reinterpreted it is the good case
    good = FuzzyEngine(form="printed", tnorm="min").sensor_certainty("camera", ctx)
    assert np.all(good > beta)


def test_data_files_mark_every_reinterpretation():
    with open(DATA_DIR / "fuzzy_rules.toml", "rb") as fh:
        rules = tomllib.load(fh)
    assert [len(rules[t]["rows"]) for t in ("table4", "table5", "table6", "table7",
                                            "table8")] == [8, 5, 5, 5, 5]
    for spec in rules.values():
        for row in spec["rows"]:
            if row.get("status"):
                assert row["status"] in ("reinterpreted", "added")
                assert len(row["reason"]) > 40
                if row["status"] == "reinterpreted":
                    assert row["printed_terms"] != row["terms"]
    assert rules["table8"]["rows"][0]["printed_terms"] == {"angular_motion": "SMALL"}
    assert rules["table8"]["rows"][0]["terms"] == {"angular_motion": "LARGE"}
    with open(DATA_DIR / "membership.toml", "rb") as fh:
        mem = tomllib.load(fh)
    for name, spec in mem.items():
        if name not in ("scales", "outputs"):
            assert "Ours" in spec["reason"] or spec.get("boolean"), name


def test_hazard_present_is_hunsafe_whatever_roughness():
    rough = np.linspace(0.0, 0.05, 200)
    feat = {"rocks": np.ones_like(rough), "camera_roughness": rough}
    ctx = {"tier": 3}
    assert np.all(FuzzyEngine(form="printed").sensor_score("camera", feat, ctx) == 0.0)
    cen = FuzzyEngine(form="printed", tnorm="min", defuzz="centroid").sensor_score(
        "camera", feat, ctx)
    sim = oracles.skfuzzy_system("table5")
    only_hunsafe = oracles.skfuzzy_eval(sim, {"hazard": 1.0, "camera_roughness": 0.0})
    np.testing.assert_allclose(cen, only_hunsafe, atol=1e-9)


def test_lander_limits_scale_the_slope_breakpoints():
    slope = np.full((1,), math.radians(12.0))
    feat = {"height": np.zeros(1), "radar_slope": slope}
    strict = FuzzyEngine(form="printed").assess(
        feat, {"tier": 1, "lander": {"max_slope_deg": 12.0}})
    lenient = FuzzyEngine(form="printed").assess(
        feat, {"tier": 1, "lander": {"max_slope_deg": 30.0}})
    assert strict[0] == 0.0          # at the limit: fully STEEP -> HUNSAFE
    assert lenient[0] == 1.0         # 40 % of the limit, EVEN: fully FLAT -> HSAFE


def test_eq9_excludes_sensors_without_data(rng):
    shape = (30,)
    feat = random_features(rng, shape)
    ctx = context(rng, shape)
    eng = FuzzyEngine(form="printed")
    full = eng.assess_layers(feat, ctx)
    feat["lidar_slope"][:10] = np.nan                 # lidar missing in 10 cells
    for k in ("height", "radar_slope", "rocks", "camera_roughness", "lidar_roughness",
              "lidar_slope"):
        feat[k][20:] = np.nan                         # nothing at all in 10 cells
    part = eng.assess_layers(feat, ctx)
    s, b = full, full
    want = (b["beta_radar"] * s["s_radar"] + b["beta_camera"] * s["s_camera"]) / (
        b["beta_radar"] + b["beta_camera"])
    np.testing.assert_allclose(part["score"][:10], want[:10], atol=1e-12)
    np.testing.assert_allclose(part["score"][10:20], full["score"][10:20], atol=1e-12)
    assert np.isnan(part["score"][20:]).all()
    # a sensor the frame lists as inactive is left out too, whatever its features say
    ctx["meta"] = dict(ctx["meta"], active=["radar", "camera"])
    feat = random_features(rng, shape)
    lay = eng.assess_layers(feat, ctx)
    assert "s_lidar" not in lay
    want = (lay["beta_radar"] * lay["s_radar"] + lay["beta_camera"] * lay["s_camera"]) / (
        lay["beta_radar"] + lay["beta_camera"])
    np.testing.assert_allclose(lay["score"], want, atol=1e-12)


def test_camera_quantile_breakpoints_round_trip(rng, tmp_path):
    train = rng.lognormal(-7.0, 1.0, 5000)
    eng = FuzzyEngine(form="printed").fit_camera_breakpoints(train, provenance={"split": "train"})
    assert eng.camera_mode == "quantile"
    np.testing.assert_allclose(eng.camera_points, np.quantile(
        train, [0.30, 0.45, 0.60, 0.72, 0.84, 0.93]))
    feat = random_features(rng, (50,))
    feat["camera_roughness"] = rng.lognormal(-7.0, 1.0, 50)
    ctx = context(rng, (50,))
    path = eng.save(tmp_path / "fuzzy.json")
    again = FuzzyEngine.load(path)
    np.testing.assert_array_equal(again.assess(feat, ctx), eng.assess(feat, ctx))
    assert again.provenance == {"split": "train"}
    data = json.loads(path.read_text())
    data["schema"] = "landsafe.fusion.bayes"
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="schema"):
        FuzzyEngine.load(tmp_path / "bad.json")
    with pytest.raises(ConfigError, match="fit_camera_breakpoints"):
        FuzzyEngine(form="printed", camera_mode="quantile").assess(feat, ctx)


# ---------------------------------------------------------------- properties

_engines = {(t, d): FuzzyEngine(form="printed", tnorm=t, defuzz=d) for t in ("min", "product")
            for d in ("weighted", "centroid")}
finite = st.floats(allow_nan=False, allow_infinity=False)


def _cell(height, rs, cr, rock, lr, ls):
    return {"height": np.array([height]), "radar_slope": np.array([rs]),
            "camera_roughness": np.array([cr]), "rocks": np.array([rock]),
            "lidar_roughness": np.array([lr]), "lidar_slope": np.array([ls])}


cells = st.tuples(st.floats(-40, 40), st.floats(0, 0.5), st.floats(0, 0.012),
                  st.sampled_from([0.0, 1.0]), st.floats(0, 0.8), st.floats(0, 0.5))


@settings(max_examples=40, deadline=None)
@given(cells, st.sampled_from(sorted(_engines)), st.integers(0, 5))
def test_scores_in_unit_interval(cell, key, nan_at):
    """Finite and in [0, 1], also with one feature missing (its sensor keeps the others)."""
    f = _cell(*cell)
    if nan_at < 5:
        f[sorted(f)[nan_at]][:] = np.nan
    s = _engines[key].assess(f, {"tier": 3, "lander": LANDER, "meta": META})
    assert np.isfinite(s[0]) and 0.0 <= s[0] <= 1.0


@settings(max_examples=60, deadline=None)
@given(cells, st.sampled_from(["radar_slope", "lidar_slope", "camera_roughness",
                               "lidar_roughness"]), st.floats(0, 0.3))
def test_more_slope_or_roughness_never_raises_the_score(cell, name, delta):
    f = _cell(*cell)
    g = {k: v.copy() for k, v in f.items()}
    g[name] += delta * (0.04 if name == "camera_roughness" else 1.0)
    eng = FuzzyEngine(form="printed")  # default t-norm product, weighted centres
    ctx = {"tier": 3, "lander": LANDER, "meta": META}
    lf, lg = eng.assess_layers(f, ctx), eng.assess_layers(g, ctx)
    assert lg["score"][0] <= lf["score"][0] + 1e-12
    for s in ("s_radar", "s_camera", "s_lidar"):
        assert lg[s][0] <= lf[s][0] + 1e-12


@pytest.mark.parametrize("name,scale", [("radar_slope", 0.05), ("lidar_slope", 0.05),
                                        ("camera_roughness", 0.001), ("lidar_roughness", 0.05)])
def test_monotone_on_a_dense_sweep(name, scale):
    """Vectorised sweep of 20 000 cells (fractional hazards too): the narrow regions
    where two inputs are both in transition are hit many times."""
    rng = np.random.default_rng(7)
    f = random_features(rng, (20_000,))
    f["rocks"] = np.where(rng.random(20_000) < 0.5, f["rocks"], rng.random(20_000))
    ctx = {"tier": 3, "lander": LANDER, "meta": META}
    eng = FuzzyEngine(form="printed")
    base = eng.assess_layers(f, ctx)
    for step in (0.25, 0.5, 1.0, 2.0):
        g = dict(f)
        g[name] = f[name] + scale * step * rng.random(20_000)
        lay = eng.assess_layers(g, ctx)
        for s in ("score", "s_radar", "s_camera", "s_lidar"):
            assert np.all(lay[s] <= base[s] + 1e-12), (s, step)


def test_min_tnorm_breaks_monotonicity():
    """Why product is the default t-norm: a partly ROCKY lidar cell (HUNSAFE fires
    0.78) with a little ROUGH (0.22) gets more weight on MUNSAFE when it tilts from
    FLAT to partly SLOPED, min(0.22, F) + min(0.22, S) > 0.22, so its score rises."""
    f = {"lidar_roughness": np.array([0.455, 0.455]),
         "lidar_slope": np.array([0.0909, 0.1259])}   # fully FLAT -> 60 % FLAT, 40 % SLOPED
    ctx = {"tier": 3, "lander": LANDER}
    s_min = FuzzyEngine(form="printed", tnorm="min").sensor_score("lidar", f, ctx)
    s_prod = FuzzyEngine(form="printed", tnorm="product").sensor_score("lidar", f, ctx)
    rocky, rough = 0.775, 0.225
    assert s_min[0] == pytest.approx(rough * 2 / 3, abs=1e-9)
    assert s_min[1] == pytest.approx(rough / (rocky + 2 * rough), abs=1e-9)
    assert s_min[1] > s_min[0] + 0.03
    assert s_prod[1] < s_prod[0]
