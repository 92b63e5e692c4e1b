"""Aggregation, figures and the report on synthetic score grids with known answers."""

import base64
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
from _evaluation_helpers import embedded_images
from matplotlib.colors import to_rgb

from landsafe.datasets.evaluation import figures as Fg
from landsafe.datasets.evaluation import metrics as M
from landsafe.datasets.evaluation import report as R
from landsafe.datasets.evaluation.aggregate import aggregate, agreement_stats, headline
from landsafe.datasets.evaluation.claims import check_claims
from landsafe.datasets.evaluation.faults import evidential_fault_summary, fault_summary
from landsafe.datasets.evaluation.results import (
    FrameResult,
    figure_checksums,
    label_targets,
    load_frame,
    save_frame,
    write_metrics,
)
from landsafe.datasets.metrics_schema import METRICS_SCHEMA, METRICS_VERSION
from landsafe.fusion.names import SCORES, TIER_KEYS
from landsafe.terrain.fileio import json_safe

#: The scores the synthetic frames carry (the onboard chain may add more, e.g. veto).
SYN = ("fuzzy", "bayes", "evidential", "min", "max", "avg", "learned")


def _frames(rng, n=3, shape=(16, 16)):
    frames = []
    for k in range(n):
        for tier in (1, 2, 3):
            safe = rng.random(shape) > 0.3
            observed = np.ones(shape, bool)
            observed[0, :] = False  # one unobserved row per frame
            noisy = np.clip(np.where(safe, 0.7, 0.3) + rng.normal(0, 0.25, shape), 0, 1)
            scores = {
                "fuzzy": np.where(safe, 0.9, 0.1),  # perfect
                "bayes": np.full(shape, 0.5),  # constant
                "evidential": noisy,
            }
            scores.update({
                "min": np.minimum.reduce(list(scores.values())),
                "max": np.maximum.reduce(list(scores.values())),
                "avg": np.mean(list(scores.values()), axis=0),
            })
            scores["learned"] = scores["avg"]
            targets = {"pose": label_targets(SimpleNamespace(safe=safe), 2.0, 4.0)}
            frames.append(FrameResult(f"f{k}t{tier}", tier, scores, safe, observed, 1,
                                      terrain=f"t{k}", altitude_m=400.0, targets=targets))
    return frames


def test_aggregate_known_answers(rng):
    frames = _frames(rng)
    agg = aggregate(frames)
    assert set(agg) == set(SCORES)
    for t in ("1", "2", "3"):
        perfect, const = agg["fuzzy"][t], agg["bayes"][t]
        assert perfect["roc_auc"] == 1.0 and perfect["false_safe_rate"] == 0.0
        assert perfect["site_success"] == 1.0
        assert const["roc_auc"] == 0.5
        assert const["site_success"] == pytest.approx(const["site_success_random"])
        assert perfect["n_unobserved"] == 3 * 16  # three frames, one row each
        assert perfect["n_cells"] == 3 * 15 * 16
        assert perfect["n_frames"] == 3
        # pooled cells: same as computing on the concatenation
        s = np.concatenate([f.scores["evidential"][f.observed] for f in frames if f.tier == int(t)])
        y = np.concatenate([f.safe[f.observed] for f in frames if f.tier == int(t)])
        assert agg["evidential"][t]["roc_auc"] == pytest.approx(M.roc_auc(s, y))


def test_aggregate_missing_tier_and_calibrators(rng):
    frames = [f for f in _frames(rng) if f.tier != 2]
    cal = {"evidential": {"1": M.IsotonicCalibrator().fit(
        np.concatenate([f.scores["evidential"].ravel() for f in frames]),
        np.concatenate([f.safe.ravel() for f in frames]))}}
    agg = aggregate(frames, calibrators=cal)
    assert math.isnan(agg["fuzzy"]["2"]["roc_auc"])
    assert "no test frame in tier 2" in agg["fuzzy"]["2"]["undefined"]["roc_auc"]
    c = agg["evidential"]["1"]["calibrated"]
    assert c["ece"] < agg["evidential"]["1"]["ece"]
    assert "calibrated" in agg["evidential"]["3"]["undefined"]
    text = json.dumps(json_safe({"engines": agg}), allow_nan=False)
    back = json.loads(text)
    assert back["engines"]["fuzzy"]["2"]["roc_auc"] is None


def test_agreement_and_fault_summaries():
    shape = (4, 4)
    safe = np.ones(shape, bool)
    obs = np.ones(shape, bool)
    radar = np.full(shape, 0.8)
    cam = np.full(shape, 0.8)
    cam[:2] = 0.2  # disagreement in the top half
    ev = np.where(cam > 0.5, 0.95, 0.55)  # certain where they agree
    conflict = np.where(cam > 0.5, 0.0, 0.5) + np.linspace(0, 0.01, 16).reshape(shape)
    f = FrameResult("a", 2, {"evidential": ev, "fuzzy": np.full(shape, 0.7)}, safe, obs,
                      m_theta=np.where(cam > 0.5, 0.05, 0.4),
                      sensor_scores={"radar": radar, "camera": cam},
                      extra={"conflict": conflict})
    a = agreement_stats([f])["2"]
    assert a["n_agree"] == 8 and a["n_disagree"] == 8
    assert a["certainty_agree"] == pytest.approx(0.9)
    assert a["certainty_disagree"] == pytest.approx(0.1)
    assert a["spearman_conflict_certainty"] < -0.5  # more conflict, less certainty
    assert a["certainty_low_conflict"] == pytest.approx(0.9)
    def verdict(a):
        return next(c["verdict"] for c in check_claims({"engines": {}, "agreement": {"2": a}})
                    if c["id"] == "evidential_agreement")

    assert verdict(a) == "supported"  # by the conflict correlation (too few cells per side)
    no_k = {k: v for k, v in a.items() if "conflict" not in k}
    assert verdict(no_k) == "undetermined"
    assert verdict({**no_k, "n_agree": 10, "n_disagree": 10}) == "supported"
    assert verdict({**a, "spearman_conflict_certainty": 0.3}) == "not supported"
    # failing the camera: vacuous -> the radar's opinion alone, m(theta) up
    g = FrameResult("a", 2, {"evidential": np.full(shape, 0.7), "fuzzy": np.full(shape, 0.2)},
                      safe, obs, m_theta=np.full(shape, 0.6))
    s = evidential_fault_summary([f], [g])["2"]
    assert s["mean_score_shift"] == pytest.approx(np.mean(0.7 - ev))
    assert s["m_theta_change"] == pytest.approx(np.mean(0.6 - f.m_theta))
    assert s["frac_safe_to_unsafe"] == 0.0
    assert s["other_engines_score_shift"]["fuzzy"] == pytest.approx(-0.5)


def test_save_load_frame(tmp_path, rng):
    f = _frames(rng, n=1)[0]
    f.m_theta = rng.random(f.safe.shape)
    save_frame(tmp_path / "x.npz", f)
    g = load_frame(tmp_path / "x.npz")
    assert g.tier == f.tier and g.margin == f.margin
    np.testing.assert_array_equal(g.safe, f.safe)
    np.testing.assert_allclose(g.scores["evidential"], f.scores["evidential"], rtol=1e-6)


def test_safety_colours_bands():
    c = Fg.safety_colours(np.array([0.1, 0.25, 0.3, 0.5, 0.6, 0.75, 1.0, np.nan]))
    expect = [Fg.SAFETY_COLOURS[i] for i in (0, 1, 1, 2, 2, 3, 3)]
    np.testing.assert_allclose(c[:7], [to_rgb(e) for e in expect])
    np.testing.assert_allclose(c[7], Fg.UNOBSERVED_RGB)


def test_nadir_render_orientation_and_lambert():
    """A flat plane under a 30-degree sun shades to sin(30) = 0.5; the image is a map."""
    h = np.zeros((9, 9))
    sun = np.array([0.0, np.cos(np.radians(30)), np.sin(np.radians(30))])
    v = Fg.render_terrain_view(h, (-10, 10, -10, 10), sun, view="nadir", size=(48, 48))
    assert v.hit[4:-4, 4:-4].all()
    np.testing.assert_allclose(v.shade[v.hit], 0.5, atol=0.02)
    assert v.uv[24, 2, 0] < 0.1 and v.uv[24, -3, 0] > 0.9  # west left, east right
    assert v.uv[2, 24, 1] > 0.9 and v.uv[-3, 24, 1] < 0.1  # north up
    # a grid whose east half is red drapes red on the right of the image only
    grid = np.zeros((4, 4, 3))
    grid[:, 2:, 0] = 1.0
    img = Fg.drape(v, grid, alpha=1.0, ambient=0.0)
    assert img[24, 40, 0] > 0.4 and img[24, 8, 0] < 0.05


@pytest.fixture(scope="module")
def synthetic_results(tmp_path_factory):
    rng = np.random.default_rng(7)
    out = tmp_path_factory.mktemp("results")
    frames = _frames(rng, n=2)
    agg = aggregate(frames)
    xs = np.linspace(-32, 32, 33)
    X, Y = np.meshgrid(xs, xs)
    heights = 4 * np.exp(-(X**2 + Y**2) / 200)
    view = Fg.render_terrain_view(heights, (-32, 32, -32, 32), [0.3, 0.3, 0.9], size=(120, 90))
    f = frames[0]
    figs = {
        "engine_fuzzy": Fg.figure_engine_maps(
            out / "figures" / "engine_fuzzy.png", engine="fuzzy",
            panels={t: {"scores": fr.scores["fuzzy"], "safe": fr.safe, "observed": fr.observed,
                        "view": view, "extent": (-32, 32, -32, 32)}
                    for t, fr in ((fr.tier, fr) for fr in frames[:3])}),
        "decision_fusion": Fg.figure_decision_fusion(
            out / "figures" / "fusion.png", scores=f.scores, safe=f.safe, observed=f.observed,
            view=None, extent=(-32, 32, -32, 32)),
    }
    cells = {str(t): {e: M.observed_cells(np.stack([fr.scores[e] for fr in frames if fr.tier == t]),
                                          np.stack([fr.safe for fr in frames if fr.tier == t]))[:2]
                      for e in SYN} for t in (1, 2, 3)}
    figs["roc"] = Fg.figure_roc(out / "figures" / "roc.png", cells=cells)
    figs["reliability"] = Fg.figure_reliability(out / "figures" / "rel.png", cells=cells)
    figs["histograms"] = Fg.figure_histograms(out / "figures" / "hist.png", cells=cells)
    # a second feature set whose evidential engine is inverted (below chance)
    other = [FrameResult(fr.sample, fr.tier, {**fr.scores, "evidential": 1 - fr.scores["fuzzy"]},
                         fr.safe, fr.observed, 1, terrain=fr.terrain, altitude_m=fr.altitude_m,
                         targets=fr.targets) for fr in frames]
    hl = {"landsafe": {"pose": headline(other)}, "paper": {"pose": headline(frames)}}
    figs["headline_auc"] = Fg.figure_headline(out / "figures" / "headline.png", headline=hl)
    rel = {k: str(p.relative_to(out)) for k, p in figs.items()}
    metrics = {"schema": METRICS_SCHEMA, "schema_version": METRICS_VERSION, "engines": agg,
               "figures": rel, "figure_sha256": figure_checksums(out, rel),
               "dataset": {"name": "synthetic"}, "headline": hl}
    write_metrics(out, metrics)
    return out, metrics


def test_report_embeds_every_figure(synthetic_results):
    out, metrics = synthetic_results
    res = R.write_report(out)
    srcs = embedded_images(res["html"].read_text())
    assert len(srcs) == len(metrics["figures"])
    for src in srcs:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    md = res["markdown"].read_text()
    assert "| fuzzy | 1 | 1.000 |" in md  # the perfect engine's AUC in the table
    assert res["missing"] == []


def test_print_table_and_claims(synthetic_results):
    out, _ = synthetic_results
    metrics = R.load_metrics(out)
    text = R.format_pooled_table(metrics)
    assert text.splitlines()[0].split()[:3] == ["engine", "tier", "AUC"]
    assert len([ln for ln in text.splitlines() if ln.startswith("learned")]) == 3
    head = R.format_table(metrics).splitlines()
    assert head[1].split()[:4] == ["tier", "score", "features", "AUC"]
    # tier x score x feature set: both feature sets side by side for every score
    rows = [ln.split() for ln in head[3:] if ln[:1] in "123" and ln.strip()]
    assert len(rows) == 3 * len(SYN) * 2
    assert {(r[1], r[2]) for r in rows if r[0] == "2"} == {(e, fs) for e in SYN
                                                            for fs in ("landsafe", "paper")}
    perfect = next(r for r in rows if r[:3] == ["3", "fuzzy", "paper"])
    assert perfect[3:6] == ["1.000", "[1.000,", "1.000]"]
    claims = {c["id"]: c for c in check_claims(metrics)}
    # fuzzy is perfect (0.1/0.9: no moderate cells), so it is NOT the most moderate engine
    assert claims["fuzzy_moderate"]["verdict"] == "not supported"
    # min <= avg <= max cell by cell: min conservative and max aggressive hold
    assert claims["min_conservative"]["verdict"] == "supported"
    assert claims["max_aggressive"]["verdict"] == "supported"
    assert claims["evidential_agreement"]["verdict"] == "undetermined"  # no sensor layers


def test_claims_flip_with_the_numbers():
    def m(fm, bm, em):
        eng = {e: {t: {"moderate_share": 0.3, "contrast": 0.5} for t in TIER_KEYS}
               for e in SCORES}
        for t in TIER_KEYS:
            eng["fuzzy"][t]["moderate_share"] = fm
            eng["bayes"][t]["moderate_share"] = bm
            eng["evidential"][t]["moderate_share"] = em
        return {"engines": eng}

    ok = {c["id"]: c["verdict"] for c in check_claims(m(0.6, 0.2, 0.3))}
    bad = {c["id"]: c["verdict"] for c in check_claims(m(0.1, 0.2, 0.3))}
    assert ok["fuzzy_moderate"] == "supported" and bad["fuzzy_moderate"] == "not supported"


def test_load_metrics_errors(tmp_path):
    from landsafe.terrain.config import LandsafeError

    with pytest.raises(LandsafeError, match="run `landsafe evaluate` first"):
        R.load_metrics(tmp_path)
    (tmp_path / "metrics.json").write_text("{}")
    with pytest.raises(LandsafeError, match=r"metrics\.json: schema: missing"):
        R.load_metrics(tmp_path)
    (tmp_path / "metrics.json").write_text(json.dumps({"schema": METRICS_SCHEMA,
                                                       "schema_version": METRICS_VERSION}))
    with pytest.raises(LandsafeError, match=r"metrics\.json: engines: missing"):
        R.load_metrics(tmp_path)


def test_cli_report_prints_table_and_path(synthetic_results, capsys):
    from landsafe.datasets.cli import main

    out, _ = synthetic_results
    assert main(["report", str(out), "--print-table"]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].startswith("Headline (pose-consistent labels)")
    assert "AUC [95% CI]" in text.splitlines()[1]
    assert f"report: {(out / 'report.html').resolve()}" in text
    assert "[supported] Minimum decision fusion is conservative" in text


def test_cli_report_without_metrics_is_one_line_exit_2(tmp_path, capsys):
    from landsafe.datasets.cli import main

    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no metrics.json" in err[0]


def test_cli_assess_and_train_bad_paths_one_line(tmp_path, capsys):
    from landsafe.datasets.cli import main

    assert main(["assess", str(tmp_path), "--model", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no meta.json" in err[0]
    assert main(["train", str(tmp_path), "--out", str(tmp_path / "m.json"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "manifest" in err[0]


def test_fault_table_rows_only_where_the_sensor_is_active(rng):
    frames = _frames(rng, n=1)
    nominal = aggregate(frames)
    worse = [FrameResult(f.sample, f.tier, {**f.scores, "fuzzy": np.full(f.safe.shape, 0.5)},
                           f.safe, f.observed) for f in frames]
    delta = fault_summary(nominal, aggregate(worse))
    header, rows = R.fault_table({"faults": {"camera_failed": {"delta": delta}}})
    assert header[:4] == ["fault", "engine", "tier", "ΔAUC"]
    tiers = {r[2] for r in rows}
    assert tiers == {"2", "3"}  # the camera is off in tier 1
    fuzzy2 = next(r for r in rows if r[1] == "fuzzy" and r[2] == "2")
    assert fuzzy2[3] == "-0.500"  # perfect (AUC 1) -> constant (AUC 0.5)
    bayes2 = next(r for r in rows if r[1] == "bayes" and r[2] == "2")
    assert bayes2[3] == "+0.000"


def test_report_states_chance_plainly(synthetic_results, tmp_path):
    out, metrics = synthetic_results
    md = R.write_report(out)["markdown"].read_text()
    sec = md.split("## Where an engine is at or below chance", 1)[1].split("\n## ", 1)[0]
    # the constant Bayes (AUC 0.5) in both sets, the inverted evidential of one set
    for t in TIER_KEYS:
        assert f"tier {t}, bayes (paper features): mean within-frame AUC 0.500" in sec
        assert f"tier {t}, evidential (landsafe features): mean within-frame AUC 0.000" in sec
        assert f"tier {t}, fuzzy (" not in sec  # perfect: not flagged
    assert "below chance" in sec
    claims = {c["id"]: c for c in check_claims(metrics)}
    assert claims["above_chance"]["verdict"] == "partly supported"
    # only the perfect engine: nothing is flagged, and the report says so
    good = {"engines": metrics["engines"], "headline": {"paper": {"pose": {
        t: {"fuzzy": metrics["headline"]["paper"]["pose"][t]["fuzzy"]} for t in TIER_KEYS}}}}
    text = R.format_table(good)
    assert "none: every headline AUC interval lies above 0.5" in text
    assert {c["id"]: c for c in check_claims(good)}["above_chance"]["verdict"] == "supported"


# ------------------------------------------------- metrics.json at the boundary (probe S-5)
def _results_copy(synthetic_results, tmp_path, edit=None):
    """A copy of the synthetic results folder, its metrics.json edited by ``edit``."""
    import shutil

    src, _ = synthetic_results
    out = tmp_path / "results"
    shutil.copytree(src, out, ignore=shutil.ignore_patterns("report.*"))
    if edit is not None:
        m = json.loads((out / "metrics.json").read_text())
        edit(m)
        (out / "metrics.json").write_text(json.dumps(m))
    return out


def _report_refused(out, capsys) -> str:
    from landsafe.datasets.cli import main

    assert main(["report", str(out)]) == 2
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("landsafe: error: "), cap.err
    assert "Traceback" not in cap.err
    assert not (out / "report.html").exists() and not (out / "report.md").exists()
    return err[0]


def test_report_never_embeds_a_file_outside_the_results_figures(synthetic_results, tmp_path,
                                                                 capsys):
    secret = tmp_path / "outside" / "secret.txt"
    secret.parent.mkdir()
    secret.write_text("SECRET-123")
    for rel in ("../outside/secret.txt", str(secret), "figures/../../outside/secret.txt",
                "figures/../metrics.json"):
        def edit(m, rel=rel):
            m["figures"]["roc"] = rel

        out = _results_copy(synthetic_results, tmp_path, edit)
        line = _report_refused(out, capsys)
        assert line.startswith(f"landsafe: error: {out / 'metrics.json'}: figures.roc: "), line
        assert "figures/" in line  # what is expected: a plain name in figures/
        for p in out.rglob("*"):
            assert b"SECRET-123" not in p.read_bytes() if p.is_file() else True
        import shutil

        shutil.rmtree(out)


def test_report_embeds_only_the_figures_evaluation_wrote(synthetic_results, tmp_path, capsys):
    from landsafe.datasets.cli import main

    secret = tmp_path / "outside.png"
    secret.write_bytes(b"\x89PNG\r\n\x1a\nSECRET-PNG")
    # a figure replaced by a link to an outside file, even one with the recorded checksum
    out = _results_copy(synthetic_results, tmp_path)
    m = json.loads((out / "metrics.json").read_text())
    roc = out / m["figures"]["roc"]
    secret.write_bytes(roc.read_bytes())
    roc.unlink()
    roc.symlink_to(secret)
    line = _report_refused(out, capsys)
    assert "figures.roc" in line and "symbolic link" in line
    # the figures folder itself a link out of the results
    import shutil

    shutil.rmtree(out)
    out = _results_copy(synthetic_results, tmp_path)
    shutil.move(out / "figures", tmp_path / "elsewhere")
    (out / "figures").symlink_to(tmp_path / "elsewhere")
    assert "symbolic link" in _report_refused(out, capsys)
    shutil.rmtree(out)
    shutil.rmtree(tmp_path / "elsewhere")
    # a figure whose bytes changed after the evaluation
    out = _results_copy(synthetic_results, tmp_path)
    (out / m["figures"]["histograms"]).write_bytes(b"\x89PNG\r\n\x1a\nnot the figure")
    line = _report_refused(out, capsys)
    assert line.startswith(f"landsafe: error: {out / 'metrics.json'}: figure_sha256."
                           "histograms: "), line
    # a missing figure is listed, not fatal (as before); the others are embedded
    shutil.rmtree(out)
    out = _results_copy(synthetic_results, tmp_path)
    (out / m["figures"]["histograms"]).unlink()
    assert main(["report", str(out)]) == 0
    srcs = embedded_images((out / "report.html").read_text())
    assert len(srcs) == len(m["figures"]) - 1
    assert "Missing figures: figures/hist.png" in (out / "report.html").read_text()


def test_a_schema_2_metrics_file_reports_without_its_unverified_figures(synthetic_results,
                                                                         tmp_path, capsys):
    from landsafe.datasets.cli import main

    def edit(m):
        m["schema_version"] = 2
        del m["figure_sha256"]

    out = _results_copy(synthetic_results, tmp_path, edit)
    assert main(["report", str(out)]) == 0
    html = (out / "report.html").read_text()
    assert embedded_images(html) == []
    assert "records no figure checksums" in html


@pytest.mark.parametrize(("edit", "key", "what"), [
    (lambda m: m.update(engines="x"), "engines", "expected a JSON object"),
    (lambda m: m.update(engines={}), "engines", "expected at least 1 item"),
    (lambda m: m["engines"].update(bogus=m["engines"]["fuzzy"]), "engines.bogus (key)",
     "expected 'fuzzy'"),
    (lambda m: m["engines"]["fuzzy"]["2"].update(roc_auc="0.9"), "engines.fuzzy.2.roc_auc",
     "expected a number"),
    (lambda m: m["engines"]["fuzzy"]["2"].update(roc_auc=1.5), "engines.fuzzy.2.roc_auc",
     "less than or equal to 1"),
    (lambda m: m["engines"]["fuzzy"]["2"].update(n_cells="many"), "engines.fuzzy.2.n_cells",
     "expected an integer"),
    (lambda m: m["engines"]["fuzzy"]["2"].update(roc_auc=math.nan),
     "engines.fuzzy.2.roc_auc", "expected a finite number"),
    (lambda m: m["headline"]["paper"]["pose"].update({"2": [1, 2]}), "headline.paper.pose.2",
     "expected a JSON object"),
    (lambda m: m.update(warnings=[5]), "warnings[0]", "expected a string"),
    (lambda m: m.update(figures=["figures/roc.png"]), "figures", "expected a JSON object"),
    (lambda m: m["figure_sha256"].pop("roc"), "figure_sha256.roc", "expected the SHA-256"),
    (lambda m: m.update(schema="landsafe.model"), "schema", "expected 'landsafe.metrics'"),
    (lambda m: m.update(unknown_section={}), "unknown_section", "unknown key"),
])
def test_a_malformed_metrics_file_is_one_line_naming_the_key(synthetic_results, tmp_path,
                                                             capsys, edit, key, what):
    out = _results_copy(synthetic_results, tmp_path, edit)
    line = _report_refused(out, capsys)
    assert line.startswith(f"landsafe: error: {out / 'metrics.json'}: {key}: "), line
    assert what in line, line


@pytest.mark.parametrize(("content", "what"), [
    (b'{"schema": "\xff"}', "expected UTF-8"),
    (bytes(range(256)), "expected UTF-8"),
    (b"[" * 100_000 + b"]" * 100_000, "nesting deeper than"),
    (b'{"schema": "landsafe.metrics", "schema": "landsafe.metrics"}', "duplicate key"),
    (b"[]", "expected a JSON object"),
])
def test_a_damaged_metrics_file_is_one_line(tmp_path, capsys, content, what):
    (tmp_path / "metrics.json").write_bytes(content)
    line = _report_refused(tmp_path, capsys)
    assert line.startswith(f"landsafe: error: {tmp_path / 'metrics.json'}: ") and what in line
