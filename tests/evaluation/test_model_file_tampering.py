"""The model file under tampering (probe section 5 and TB-6), on a real small trained model.

A tiny dataset is rendered and a model trained on it once per module. Every
tampered copy of the model must make ``evaluate`` and ``assess`` exit 2 with one
line ``landsafe: error: <model file>: <key path>: <value>: <expected>`` naming the
key, before anything is written; the untampered model must work, with the scores
its parameters say (an independent naive-Bayes and logistic computation from the
file's numbers).
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from scipy.stats import norm

from landsafe.datasets.cli import main
from landsafe.datasets.reader import open_dataset

pytestmark = pytest.mark.slow

TINY = """
name = "tiny-model-file"
seed = 11
[splits]
train = 1
val = 1
test = 1
[terrain.spec]
extent_m = 6000.0
[terrain.vary]
"rocks.abundance" = [0.15, 0.2]
"craters.count" = [100, 140]
[descent]
per_terrain = 1
top_altitude_m = 10000.0
altitudes_m = [9000.0, 2500.0, 400.0]
[rig.camera]
shape = [64, 64]
spp = 1
[rig.lidar]
shape = [32, 32]
[rig.radar]
subrays = 8
n_bins = 64
[grid]
cells = 16
"""

P = "feature_sets.landsafe"


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("model-file")
    recipe = root / "tiny.toml"
    recipe.write_text(TINY)
    ds, model = root / "ds", root / "model.json"
    assert main(["dataset", "build", str(recipe), "--out", str(ds), "--workers", "0",
                 "--quiet"]) == 0
    assert main(["train", str(ds), "--out", str(model), "--quiet"]) == 0
    sample = next(s for s in open_dataset(ds).split("test") if s.tier == 2).path
    return {"root": root, "dataset": ds, "model": model, "sample": sample,
            "json": json.loads(model.read_text())}


def _part(m):
    return m["feature_sets"]["landsafe"]


def _tier(m, t):
    return _part(m)["bayes"]["tiers"][t]


def _gauss(m, t="2"):
    name = next(iter(_tier(m, t)["gaussian"]))
    return f"{P}.bayes.tiers.{t}.gaussian.{name}", _tier(m, t)["gaussian"][name]


def _bern(m, t="2"):
    name = next(iter(_tier(m, t)["bernoulli"]))
    return f"{P}.bayes.tiers.{t}.bernoulli.{name}", _tier(m, t)["bernoulli"][name]


CASES = []


def case(fn):
    CASES.append(pytest.param(fn, id=fn.__name__))
    return fn


# --- probe section 5, "clean" row: refused before, still refused, now naming the key
@case
def other_schema(m):
    m["schema"] = "landsafe.other"
    return m, "schema"


@case
def another_schema_version(m):
    m["schema_version"] = 3
    return m, "schema_version"


@case
def no_bayes(m):
    del _part(m)["bayes"]
    return m, f"{P}.bayes"


@case
def top_level_a_list(m):
    return [m], "(top level)"


@case
def tier_key_holding_another_tiers_model(m):
    tiers = _part(m)["bayes"]["tiers"]
    tiers["1"] = tiers["2"]
    return m, f"{P}.bayes.tiers.1.tier"


@case
def learned_coef_too_short(m):
    lf = _part(m)["learned"]["1"]
    lf["coef"] = lf["coef"][:2]
    return m, f"{P}.learned.1.coef"


@case
def evidential_score_bogus(m):
    _part(m)["evidential"]["score"] = "bogus"
    return m, f"{P}.evidential.score"


@case
def fuzzy_camera_points_nan(m):
    _part(m)["fuzzy"]["camera_points"] = [math.nan] * 6
    return m, f"{P}.fuzzy.camera_points[0]"


@case
def fuzzy_camera_points_descending(m):
    _part(m)["fuzzy"]["camera_points"] = [6.0, 5.0, 4.0, 3.0, 2.0, 1.0]
    return m, f"{P}.fuzzy.camera_points[1]"


@case
def bogus_tnorm(m):
    _part(m)["fuzzy"]["tnorm"] = "lukasiewicz"
    return m, f"{P}.fuzzy.tnorm"


@case
def reliability_5(m):
    _part(m)["evidential"]["reliability"]["camera"] = 5.0
    return m, f"{P}.evidential.reliability.camera"


@case
def reliability_minus_2(m):
    _part(m)["evidential"]["reliability"]["camera"] = -2.0
    return m, f"{P}.evidential.reliability.camera"


@case
def reliability_nan(m):
    _part(m)["evidential"]["reliability"]["camera"] = math.nan
    return m, f"{P}.evidential.reliability.camera"


@case
def negative_weight(m):
    _part(m)["weights"] = {"fuzzy": -1.0, "bayes": 1.0, "evidential": 1.0}
    return m, f"{P}.weights.fuzzy"


# --- tier-1 Bayes with another tier's features or an unknown feature set (assess: "ok")
@case
def tier1_bayes_with_tier2_features(m):
    _tier(m, "1")["features"] = list(_tier(m, "2")["features"])
    return m, f"{P}.bayes.tiers.1.kinds.craters"


@case
def tier1_bayes_unknown_feature_set(m):
    _tier(m, "1")["feature_set"] = "table9"
    return m, f"{P}.bayes.tiers.1.feature_set"


# --- TB-6 tracebacks: math domain error, bad types, unbounded sizes
@case
def bernoulli_p_5_and_minus_3(m):
    key, b = _bern(m)
    b["p"] = [5.0, -3.0]
    return m, f"{key}.p[0]"


@case
def bernoulli_p_zero(m):
    key, b = _bern(m)
    b["p"] = [0.0, b["p"][1]]
    return m, f"{key}.p[0]"


@case
def variance_infinite(m):
    key, g = _gauss(m)
    g["var"] = [math.inf, g["var"][1]]
    return m, f"{key}.var[0]"


@case
def class_prior_out_of_range(m):
    _tier(m, "1")["class_prior"] = [-0.5, 1.5]
    return m, f"{P}.bayes.tiers.1.class_prior[0]"


@case
def class_prior_not_summing_to_1(m):
    _tier(m, "1")["class_prior"] = [0.5, 0.7]
    return m, f"{P}.bayes.tiers.1.class_prior"


@case
def theta_strings(m):
    key, g = _gauss(m)
    g["theta"] = ["a", "b"]
    return m, f"{key}.theta[0]"


@case
def membership_points_a_string(m):
    _part(m)["fuzzy"]["membership"]["slope"]["points"] = "abc"
    return m, f"{P}.fuzzy.membership.slope.points"


@case
def membership_points_descending(m):
    _part(m)["fuzzy"]["membership"]["slope"]["points"] = [1.0, 0.8, 0.6, 0.4]
    return m, f"{P}.fuzzy.membership.slope.points[1]"


@case
def veto_safety_above_1(m):
    _part(m)["fuzzy"]["membership"]["veto"]["safety"]["slope"] = [2.0, 0.5, 0.0]
    return m, f"{P}.fuzzy.membership.veto.safety.slope[0]"


@case
def tier_key_x(m):
    tiers = _part(m)["bayes"]["tiers"]
    tiers["x"] = tiers.pop("3")
    return m, f"{P}.bayes.tiers.x (key)"


@case
def tiers_a_string(m):
    _part(m)["bayes"]["tiers"] = "abc"
    return m, f"{P}.bayes.tiers"


@case
def weights_a_string(m):
    _part(m)["weights"] = {"fuzzy": "x"}
    return m, f"{P}.weights.fuzzy"


@case
def centroid_resolution_0(m):
    _part(m)["fuzzy"].update(defuzz="centroid", resolution=0)
    return m, f"{P}.fuzzy.resolution"


@case
def centroid_resolution_2e9(m):
    _part(m)["fuzzy"].update(defuzz="centroid", resolution=2_000_000_000)
    return m, f"{P}.fuzzy.resolution"


@case
def theta_of_length_5(m):
    key, g = _gauss(m)
    g["theta"] = [0.1] * 5
    return m, f"{key}.theta"


@case
def theta_of_5e6_entries(m):
    key, g = _gauss(m)
    g["theta"] = [0.5] * 5_000_000
    return m, f"{key}.theta"


@case
def calibrator_x_unsorted(m):
    c = _part(m)["calibrators"]["bayes"]["1"]
    c["x"] = c["x"][::-1]
    return m, f"{P}.calibrators.bayes.1.x[1]"


@case
def calibrator_x_of_another_length(m):
    c = _part(m)["calibrators"]["bayes"]["1"]
    c["x"] = c["x"][:-1]
    return m, f"{P}.calibrators.bayes.1.y"


@case
def calibrator_not_monotone(m):
    c = _part(m)["calibrators"]["bayes"]["1"]
    c["y"] = np.linspace(1.0, 0.0, len(c["x"])).tolist()  # falling: safer scores, lower P
    return m, f"{P}.calibrators.bayes.1.y[1]"


# --- probe section 5, "wrong" rows: accepted silently before (exit 0, scores changed)
@case
def variances_negative(m):
    # both classes: log(v1 / v0) is defined, so it used to pass silently (probe: Bayes
    # AUC 0.93 -> 0.21, exit 0)
    key, g = _gauss(m)
    g["var"] = [-v for v in g["var"]]
    return m, f"{key}.var[0]"


@case
def variance_negative_in_one_class(m):
    key, g = _gauss(m)
    g["var"] = [g["var"][0], -0.5]  # log of a negative ratio: "math domain error" before
    return m, f"{key}.var[1]"


@case
def theta_nan(m):
    key, g = _gauss(m)
    g["theta"] = [math.nan, g["theta"][1]]
    return m, f"{key}.theta[0]"


@case
def variance_zero(m):
    key, g = _gauss(m)
    g["var"] = [0.0, g["var"][1]]
    return m, f"{key}.var[0]"


@case
def learned_coef_nan(m):
    _part(m)["learned"]["1"]["coef"][0] = math.nan
    return m, f"{P}.learned.1.coef[0]"


@case
def learned_intercept_nan(m):
    _part(m)["learned"]["1"]["intercept"] = math.nan
    return m, f"{P}.learned.1.intercept"


@case
def all_weights_zero(m):
    _part(m)["weights"] = {"fuzzy": 0.0, "bayes": 0.0, "evidential": 0.0}
    return m, f"{P}.weights"


@case
def learned_engines_bogus(m):
    _part(m)["learned"]["1"]["engines"] = ["bogus", "bayes", "evidential"]
    return m, f"{P}.learned.1.engines[0]"


@case
def calibrator_y_all_nan(m):
    c = _part(m)["calibrators"]["bayes"]["1"]
    c["y"] = [math.nan] * len(c["y"])
    return m, f"{P}.calibrators.bayes.1.y[0]"


# --- probe section 5, "ok" row: extra keys at 4 levels, ignored before; now refused
@case
def extra_key_at_the_top(m):
    m["extra"] = 1
    return m, "extra"


@case
def extra_key_in_a_feature_set(m):
    _part(m)["extra"] = 1
    return m, f"{P}.extra"


@case
def extra_key_in_a_bayes_tier(m):
    _tier(m, "2")["extra"] = 1
    return m, f"{P}.bayes.tiers.2.extra"


@case
def extra_key_in_gaussian_parameters(m):
    key, g = _gauss(m)
    g["extra"] = 1
    return m, f"{key}.extra"


@case
def ceiling_not_base64(m):
    _part(m)["ceiling"]["tiers"]["1"]["skops_base64"] = "not base64!"
    return m, f"{P}.ceiling.tiers.1.skops_base64"


def _write(path, content):
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str):
        path.write_text(content)
    else:
        path.write_text(json.dumps(content))  # NaN / Infinity written as JSON does


def _one_error_line(capsys) -> str:
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("landsafe: error: "), cap.err
    assert "Traceback" not in cap.err + cap.out
    return err[0]


def _refused(trained, path, tmp_path, capsys) -> list[str]:
    """Both readers of the model (evaluate on the test split, assess on a tier-2 sample)
    exit 2 with one line and write nothing; returns the two lines."""
    res = tmp_path / "results"
    lines = []
    assert main(["evaluate", str(trained["dataset"]), "--model", str(path), "--out", str(res),
                 "--no-figures", "--no-faults", "--quiet"]) == 2
    lines.append(_one_error_line(capsys))
    assert not res.exists()
    assert main(["assess", str(trained["sample"]), "--model", str(path)]) == 2
    lines.append(_one_error_line(capsys))
    return lines


@pytest.mark.parametrize("tamper", CASES)
def test_a_tampered_model_is_one_line_naming_the_key(tamper, trained, tmp_path, capsys):
    m, key = tamper(copy.deepcopy(trained["json"]))
    path = tmp_path / "tampered.json"
    _write(path, m)
    for line in _refused(trained, path, tmp_path, capsys):
        assert line.startswith(f"landsafe: error: {path}: {key}: "), line


def test_the_model_file_at_the_byte_level(trained, tmp_path, capsys):
    text = trained["model"].read_text()
    assert text.startswith("{")
    path = tmp_path / "m.json"
    cases = [
        # a 200 000-deep nesting: one line, not a RecursionError
        (text[:-1] + ', "deep": ' + "[" * 200_000 + "]" * 200_000 + "}", "character",
         "nesting deeper than 64 levels"),
        # a duplicate key (the last one used to win)
        ('{"schema_version": 1, ' + text[1:], "schema_version: ", "duplicate key"),
        # non-UTF-8 and binary files (UnicodeDecodeError before)
        (b'{"schema": "\xff"}', "byte 12: ", "expected UTF-8"),
        (bytes(range(256)), "byte 128: ", "expected UTF-8"),
        (text[: len(text) // 2], "not JSON", "line "),
        ("", "not JSON", "line 1"),
    ]
    for content, where, what in cases:
        _write(path, content)
        for line in _refused(trained, path, tmp_path, capsys):
            assert line.startswith(f"landsafe: error: {path}: {where}"), line
            assert what in line, line


def test_the_trained_model_is_valid_and_scores_what_its_parameters_say(trained, tmp_path,
                                                                        capsys):
    from landsafe.datasets.evaluation.assess import assess_sample
    from landsafe.fusion.model import load_model

    load_model(trained["model"])  # nothing of what train writes is refused
    res = tmp_path / "results"
    assert main(["evaluate", str(trained["dataset"]), "--model", str(trained["model"]),
                 "--out", str(res), "--no-figures", "--no-faults", "--quiet"]) == 0
    assert main(["assess", str(trained["sample"]), "--model", str(trained["model"])]) == 0
    assert "safest cells by veto fusion" in capsys.readouterr().out
    out = assess_sample(trained["sample"], trained["model"])["output"]
    part = _part(trained["json"])
    # Bayes: Eq. 12-13 from the file's numbers (scipy's normal density), features as given
    m = part["bayes"]["tiers"][str(out.tier)]
    d = np.full(out.observed.shape, math.log(m["class_prior"][1] / m["class_prior"][0]))
    seen = np.zeros(out.observed.shape, bool)
    for f in m["used"]:
        x = np.asarray(out.features[f], float)
        if f in m["transforms"]:
            x = np.log1p(np.maximum(x, 0.0) / m["transforms"][f]["scale"])
        ok = np.isfinite(x)
        if f in m["gaussian"]:
            th, va = m["gaussian"][f]["theta"], m["gaussian"][f]["var"]
            ll = [norm.logpdf(x, th[c], math.sqrt(va[c])) for c in (0, 1)]
        else:
            p = m["bernoulli"][f]["p"]
            ll = [np.where(x > 0, math.log(p[c]), math.log1p(-p[c])) for c in (0, 1)]
        d += np.where(ok, ll[1] - ll[0], 0.0)
        seen |= ok
    bayes = np.where(seen & out.observed, 1.0 / (1.0 + np.exp(-d)), np.nan)
    np.testing.assert_allclose(out.scores["bayes"], bayes, rtol=1e-9, atol=1e-12)
    assert np.isfinite(out.scores["bayes"][out.observed]).all()
    # learned stacking: sigmoid(b + sum_k w_k logit(s_k)) from the file's coefficients
    lf = part["learned"][str(out.tier)]
    z = np.full(out.observed.shape, lf["intercept"])
    for e, w in zip(lf["engines"], lf["coef"], strict=True):
        s = np.clip(out.scores[e], 1e-6, 1 - 1e-6)
        z += np.where(np.isfinite(s), w * (np.log(s) - np.log1p(-s)), 0.0)
    np.testing.assert_allclose(out.scores["learned"][out.observed],
                               (1.0 / (1.0 + np.exp(-z)))[out.observed], rtol=1e-9)
    # evaluate scored the same frame with the same numbers
    with np.load(res / "frames" / "landsafe" / f"{trained['sample'].name}.npz") as z:
        for e in ("fuzzy", "bayes", "evidential", "min", "max", "avg", "learned"):
            np.testing.assert_array_equal(z[f"score_{e}"],
                                          np.asarray(out.scores[e], np.float32), err_msg=e)
