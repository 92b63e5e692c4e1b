"""End to end on a tiny rendered dataset: build -> train -> evaluate -> report -> assess.

The recipe is sized so that every tier of every split holds safe and unsafe
cells (rocky, cratered terrains; one frame per tier), with small sensors so
the whole module stays within about a minute and a half on two cores.
"""

import base64
import json
import math
import shutil

import numpy as np
import pytest
from _evaluation_helpers import embedded_images

from landsafe.datasets.cli import main
from landsafe.datasets.reader import Sample, open_dataset, open_sample
from landsafe.fusion.model import load_model
from landsafe.fusion.pipeline import OnboardPipeline

pytestmark = pytest.mark.slow

TINY = """
name = "tiny-eval"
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
shape = [96, 96]
[rig.lidar]
shape = [32, 32]
[grid]
cells = 16
"""

REQUIRED = ("roc_auc", "average_precision", "false_safe_rate", "brier", "ece", "site_success")
SCORES = ("fuzzy", "bayes", "evidential", "min", "max", "avg", "learned")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("e2e")
    recipe = root / "tiny.toml"
    recipe.write_text(TINY)
    ds, model, res = root / "ds", root / "model.json", root / "results"
    assert main(["dataset", "build", str(recipe), "--out", str(ds), "--workers", "1"]) == 0
    assert main(["train", str(ds), "--out", str(model), "--quiet"]) == 0
    assert main(["evaluate", str(ds), "--model", str(model), "--out", str(res), "--quiet"]) == 0
    return {"root": root, "dataset": ds, "model": model, "results": res}


def test_metrics_every_engine_tier_metric_finite(run):
    m = json.loads((run["results"] / "metrics.json").read_text())
    for e in SCORES:
        for t in ("1", "2", "3"):
            d = m["engines"][e][t]
            for k in REQUIRED:
                assert isinstance(d[k], float) and math.isfinite(d[k]), (e, t, k, d["undefined"])
            assert d["n_cells"] > 0 and d["n_safe"] > 0 and d["n_unsafe"] > 0
            assert 0.0 <= d["roc_auc"] <= 1.0
    # the fault runs, timings and claims are there
    assert set(m["faults"]) == {f"{s}_{k}" for s in ("radar", "camera", "lidar")
                                for k in ("failed", "degraded")}
    assert {"features", "fuzzy", "bayes", "evidential", "decision_fusion"} <= set(m["timings"])
    assert {c["id"] for c in m["claims"]} >= {"fuzzy_moderate", "bayes_contrast",
                                              "min_conservative", "evidential_failure_unknown"}
    # per-frame grids: one npz per test frame
    sets = m["evaluation"]["feature_sets"]
    assert len(list((run["results"] / "frames").glob("*/*.npz"))) == 3 * len(sets)
    assert m["dataset"]["frames_per_tier"] == {"1": 1, "2": 1, "3": 1}


def test_headline_every_feature_set_tier_and_score(run):
    m = json.loads((run["results"] / "metrics.json").read_text())
    ev = m["evaluation"]
    assert ev["default_feature_set"] == ev["feature_sets"][0]
    assert "pose" in ev["label_sets"]
    for fs in ev["feature_sets"]:
        for ls in ev["label_sets"]:
            for t in ("1", "2", "3"):
                by_score = m["headline"][fs][ls][t]
                assert set(SCORES) <= set(by_score)
                for e, d in by_score.items():
                    # one test terrain: the bootstrap interval is the point itself
                    assert d["n_terrains"] == 1 and d["n_frames"] == 1, (fs, t, e)
                    assert d["auc_ci95"] == [pytest.approx(d["auc"])] * 2
                    assert 0.0 <= d["auc"] <= 1.0
                    op = d["operating_point"]
                    assert op["source"] in ("val", "fallback")
                    assert 0.0 <= op["false_safe_rate"] <= 1.0
                    assert op["n_safe"] + op["n_unsafe"] == m["engines_by_feature_set"][fs][
                        e][t]["n_cells"]
                    assert 0.0 <= d["assessable"]["coverage"] <= 1.0
                    assert set(d["by_cause"]) == {"slope", "roughness", "rock", "crater"}
                    assert list(d["by_altitude"])
            assert m["labels"][ls]["3"]["binary"]


def test_evidential_failed_sensor_measured(run):
    m = json.loads((run["results"] / "metrics.json").read_text())
    lidar = m["evidential_fault"]["lidar"]["3"]
    assert lidar["n_cells"] > 0
    # a failed sensor is vacuous in Dempster's rule: ignorance can only grow
    assert lidar["m_theta_change"] >= -1e-9


def test_report_opens_and_embeds_figures(run, capsys):
    assert main(["report", str(run["results"]), "--print-table"]) == 0
    out = capsys.readouterr().out
    assert "learned" in out and "report:" in out
    html = (run["results"] / "report.html").read_text()
    srcs = embedded_images(html)
    m = json.loads((run["results"] / "metrics.json").read_text())
    assert set(m["figures"]) == {"figure1_features", "figure3_fuzzy", "figure4_bayes",
                                 "figure5_evidential", "figure6_decision_fusion", "roc",
                                 "reliability", "histograms", "headline_auc"}
    assert len(srcs) == len(m["figures"])
    for src in srcs:
        assert base64.b64decode(src.split(",", 1)[1])[:4] == b"\x89PNG"
    md = (run["results"] / "report.md").read_text().splitlines()
    # one pooled-metrics row per tier, and the headline table beside it
    assert sum(ln.startswith(("| learned | 1 |", "| learned | 2 |", "| learned | 3 |"))
               for ln in md) == 3
    assert sum(ln.startswith("| 3 | learned |") for ln in md) == len(
        m["evaluation"]["feature_sets"]) * len(m["evaluation"]["label_sets"])
    assert "## Where an engine is at or below chance" in md


def test_assess_one_sample(run, capsys):
    sample = next(p for p in sorted((run["dataset"]).rglob("meta.json"))
                  if ".partial" not in p.parts).parent
    assert main(["assess", str(sample), "--model", str(run["model"])]) == 0
    out = capsys.readouterr().out
    assert "safest cells by veto fusion" in out and "evidential" in out
    # the cells listed are the top veto scores among the cells a footprint margin inside
    from landsafe.datasets.evaluation.assess import assess_sample
    from landsafe.datasets.evaluation.metrics import eligible_sites, footprint_margin_cells
    from landsafe.datasets.reader import open_sample

    res = assess_sample(sample, run["model"])
    o = res["output"]
    margin = footprint_margin_cells(open_sample(sample).lander.footprint_diameter_m,
                                    o.features.grid.cell)
    s = np.where(eligible_sites(o.observed, margin), o.scores["veto"], -np.inf).ravel()
    s = s[np.isfinite(s)]
    top = np.sort(s)[::-1][:len(res["safest"])]
    np.testing.assert_allclose([c["veto"] for c in res["safest"]], top)


def test_model_json_and_bad_model(run, tmp_path, capsys):
    model = json.loads(run["model"].read_text())
    assert model["schema"] == "landsafe.model"
    assert set(model["feature_sets"]) == {"paper", "landsafe"}
    for part in model["feature_sets"].values():
        assert set(part["bayes"]["tiers"]) == {"1", "2", "3"}
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema": "something-else"}))
    assert main(["evaluate", str(run["dataset"]), "--model", str(bad), "--out",
                 str(tmp_path / "r"), "--quiet"]) == 2
    assert "schema" in capsys.readouterr().err


# ----------------------------------------------------------------- the pipeline never reads truth
class _Trap(AssertionError):
    pass


class _NoTruthMeta(dict):
    """meta.json without its "truth" key; asking for it raises."""

    def __init__(self, meta):
        super().__init__({k: v for k, v in meta.items() if k != "truth"})

    def __getitem__(self, key):
        if key == "truth":
            raise _Trap("onboard code read meta['truth']")
        return super().__getitem__(key)

    def get(self, key, default=None):
        if key == "truth":
            raise _Trap("onboard code read meta.get('truth')")
        return super().get(key, default)


class _NoTruthObservation:
    """The stored observation; any truth attribute raises."""

    def __init__(self, obs):
        self._obs = obs

    def __getattr__(self, name):
        if "truth" in name:
            raise _Trap(f"onboard code read observation.{name}")
        return getattr(self._obs, name)


class _NoTruthSample:
    """A dataset sample whose truth, labels and meta["truth"] raise when read."""

    def __init__(self, sample):
        self.id, self.grid = sample.id, sample.grid
        self.meta = _NoTruthMeta(sample.meta)
        self.observation = _NoTruthObservation(sample.observation)

    # the reader's own code reads the onboard inputs of the trapped sample
    onboard_inputs = Sample.onboard_inputs
    lander = Sample.lander

    @property
    def truth(self):
        raise _Trap("onboard code read sample.truth")

    @property
    def labels(self):
        raise _Trap("onboard code read sample.labels")


def _scores(pipeline, sample):
    return pipeline.run(*sample.onboard_inputs()).scores


def test_onboard_pipeline_never_reads_truth(run):
    pipeline = OnboardPipeline.from_model(load_model(run["model"]))
    samples = list(open_dataset(run["dataset"]).split("test"))
    assert {s.tier for s in samples} == {1, 2, 3}
    for s in samples:
        trapped = _NoTruthSample(s)
        with pytest.raises(_Trap):  # the trap is armed
            trapped.meta["truth"]
        obs, meta, grid, lander = trapped.onboard_inputs()
        out = pipeline.run(obs, meta, grid, lander)               # run (evaluate, assess)
        ref = _scores(pipeline, s)
        ctx = pipeline.context(meta, out.aux, lander)
        again, _ = pipeline.assess(out.features, ctx, out.observed)  # assess alone
        pipeline.sensor_scores(out.features, ctx)
        for e, v in ref.items():
            np.testing.assert_array_equal(out.scores[e], v, err_msg=e)
            np.testing.assert_array_equal(again[e], v, err_msg=e)


def test_altered_true_pose_leaves_scores_unchanged(run, tmp_path):
    """A frame whose stored true pose is moved 40 m and turned scores exactly the same."""
    pipeline = OnboardPipeline.from_model(load_model(run["model"]))
    for s in open_dataset(run["dataset"]).split("test"):
        if s.tier != 3:
            continue
        copy = tmp_path / s.path.name
        shutil.copytree(s.path, copy)
        meta = json.loads((copy / "meta.json").read_text())
        pose = np.asarray(meta["truth"]["pose"], float)
        c, n = np.cos(0.3), np.sin(0.3)
        pose[:3, :3] = np.array([[c, -n, 0], [n, c, 0], [0, 0, 1]]) @ pose[:3, :3]
        pose[:3, 3] += (40.0, -25.0, 10.0)
        meta["truth"]["pose"] = pose.tolist()
        (copy / "meta.json").write_text(json.dumps(meta))
        altered = open_sample(copy)
        assert not np.allclose(altered.truth["pose"], s.truth["pose"])  # the change took
        ref, got = _scores(pipeline, s), _scores(pipeline, altered)
        assert np.isfinite(ref["fuzzy"]).any()
        for e, v in ref.items():
            np.testing.assert_array_equal(got[e], v, err_msg=e)
        break
    else:
        pytest.fail("no tier-3 test frame")


def test_land_monte_carlo_and_closed_loop(run):
    """``landsafe land`` on the tiny dataset: every guiding score and baseline gets a success
    rate with intervals, the closed loop re-renders after each divert, the report embeds the
    figures."""
    out = run["root"] / "landing"
    assert main(["land", str(run["dataset"]), "--model", str(run["model"]), "--out", str(out),
                 "--landings", "60", "--closed-loop", "1", "--quiet"]) == 0
    summary = json.loads((out / "landing.json").read_text())
    assert summary["landings"] >= 60 and summary["descents"] == 1
    for name in (*SCORES, "veto", "none", "random", "truth"):
        e = summary["success"][name]
        assert 0.0 <= e["success"] <= 1.0
        assert e["ci"][0] <= e["success"] <= e["ci"][1]
        assert e["wilson"][0] <= e["success"] <= e["wilson"][1]
    cl = summary["closed_loop"]["by_score"]["veto"]
    assert cl["closed_loop"]["n"] == summary["landings_per_descent"]
    # the temporal table has an entry for every tier that had frames with both classes
    assert set(summary["temporal"]["veto"]) <= {"1", "2", "3"}
    html = (out / "report.html").read_text()
    imgs = embedded_images(html)
    assert len(imgs) == 3 and all(s.startswith("data:image/png;base64,") for s in imgs)
    assert "Closed loop against the Monte Carlo" in html
