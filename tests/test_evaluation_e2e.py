"""End to end on a tiny rendered dataset: build -> train -> evaluate -> report -> assess.

The recipe is sized so that every tier of every split holds safe and unsafe
cells (rocky, cratered terrains; one frame per tier), with small sensors so
the whole module stays within about a minute and a half on two cores.
"""

import base64
import json
import math
from html.parser import HTMLParser

import pytest

from landsafe.datasets.cli import main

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
ENGINES = ("fuzzy", "bayes", "evidential", "min", "max", "avg", "learned")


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
    for e in ENGINES:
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
    assert len(list((run["results"] / "frames").glob("*.npz"))) == 3


def test_evidential_failed_sensor_measured(run):
    m = json.loads((run["results"] / "metrics.json").read_text())
    lidar = m["evidential_fault"]["lidar"]["3"]
    assert lidar["n_cells"] > 0
    # a failed sensor is vacuous in Dempster's rule: ignorance can only grow
    assert lidar["m_theta_change"] >= -1e-9


class _Imgs(HTMLParser):
    def __init__(self):
        super().__init__()
        self.srcs = []

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.srcs.append(dict(attrs)["src"])


def test_report_opens_and_embeds_figures(run, capsys):
    assert main(["report", str(run["results"]), "--print-table"]) == 0
    out = capsys.readouterr().out
    assert "learned" in out and "report:" in out
    html = (run["results"] / "report.html").read_text()
    p = _Imgs()
    p.feed(html)
    m = json.loads((run["results"] / "metrics.json").read_text())
    assert set(m["figures"]) == {"figure1_features", "figure3_fuzzy", "figure4_bayes",
                                 "figure5_evidential", "figure6_decision_fusion", "roc",
                                 "reliability", "histograms"}
    assert len(p.srcs) == len(m["figures"])
    for src in p.srcs:
        assert base64.b64decode(src.split(",", 1)[1])[:4] == b"\x89PNG"
    md = (run["results"] / "report.md").read_text().splitlines()
    assert sum(ln.startswith("| learned |") for ln in md) == 3  # one metrics row per tier


def test_assess_one_sample(run, capsys):
    sample = next(p for p in sorted((run["dataset"]).rglob("meta.json"))
                  if ".partial" not in p.parts).parent
    assert main(["assess", str(sample), "--model", str(run["model"])]) == 0
    out = capsys.readouterr().out
    assert "safest cells" in out and "evidential" in out


def test_model_json_and_bad_model(run, tmp_path, capsys):
    model = json.loads(run["model"].read_text())
    assert model["schema"] == "landsafe.model"
    assert set(model["bayes"]["tiers"]) == {"1", "2", "3"}
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema": "something-else"}))
    assert main(["evaluate", str(run["dataset"]), "--model", str(bad), "--out",
                 str(tmp_path / "r"), "--quiet"]) == 2
    assert "schema" in capsys.readouterr().err
