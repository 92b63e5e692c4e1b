"""The evaluation report: claims checked with numbers, metrics table, HTML and Markdown.

:func:`check_claims` turns a ``metrics.json`` dict into one statement per
qualitative claim of the paper (sections 4-6) with a verdict
(``supported``, ``partly supported``, ``not supported`` or ``undetermined``)
and the numbers behind it. :func:`write_report` writes ``report.html`` (self-
contained: every figure embedded as base64 PNG) and ``report.md`` (figures
linked beside it) into the results folder.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

from landsafe.datasets.io import atomic_write_text
from landsafe.datasets.metrics import ENGINES, FUSIONS, SINGLE_ENGINES, TIER_KEYS

__all__ = [
    "ENGINES",
    "SINGLE_ENGINES",
    "FUSIONS",
    "TIER_KEYS",
    "TABLE_COLUMNS",
    "load_metrics",
    "check_claims",
    "metrics_table",
    "format_table",
    "fault_table",
    "write_report",
]


#: (key in metrics.json, column header, format)
TABLE_COLUMNS = (
    ("roc_auc", "AUC", ".3f"),
    ("average_precision", "AP", ".3f"),
    ("false_safe_rate", "false-safe", ".3f"),
    ("safe_area_at_99_recall", "safe@99%", ".3f"),
    ("brier", "Brier", ".3f"),
    ("calibrated.brier", "Brier cal", ".3f"),
    ("ece", "ECE", ".3f"),
    ("calibrated.ece", "ECE cal", ".3f"),
    ("site_success", "site", ".2f"),
    ("site_success_random", "site rnd", ".2f"),
    ("moderate_share", "moderate", ".2f"),
    ("n_cells", "cells", "d"),
)


def load_metrics(results_dir: str | Path) -> dict:
    """Read ``RESULTS/metrics.json``; a clear error when it is missing or not ours."""
    from landsafe.terrain.config import LandsafeError

    path = Path(results_dir) / "metrics.json"
    if not path.is_file():
        raise LandsafeError(f"{path}: no metrics.json; run `landsafe evaluate` first")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise LandsafeError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or "engines" not in data:
        raise LandsafeError(f"{path}: no 'engines' table; not a landsafe metrics file")
    return data


def _get(d: dict | None, dotted: str):
    for part in dotted.split("."):
        if not isinstance(d, dict) or part not in d:
            return None
        d = d[part]
    return d


def _num(v) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def _tiers_with(m: dict, engines, key) -> list[str]:
    return [t for t in TIER_KEYS
            if all(math.isfinite(_num(_get(m["engines"], f"{e}.{t}.{key}"))) for e in engines)]


def _verdict(flags: list[bool]) -> str:
    if not flags:
        return "undetermined"
    if all(flags):
        return "supported"
    return "partly supported" if any(flags) else "not supported"


def _claim(cid, claim, verdict, evidence, numbers):
    return {"id": cid, "claim": claim, "verdict": verdict, "evidence": evidence,
            "numbers": numbers}


def _claim_fuzzy_moderate(m):
    tiers = _tiers_with(m, SINGLE_ENGINES, "moderate_share")
    flags, parts, nums = [], [], {}
    for t in tiers:
        v = {e: _num(m["engines"][e][t]["moderate_share"]) for e in SINGLE_ENGINES}
        nums[t] = v
        flags.append(v["fuzzy"] > max(v["bayes"], v["evidential"]))
        parts.append(f"tier {t}: fuzzy {v['fuzzy']:.1%}, Bayes {v['bayes']:.1%}, "
                     f"evidential {v['evidential']:.1%}")
    return _claim("fuzzy_moderate",
                  "Fuzzy reasoning gives more moderate scores (more cells in 0.25-0.75) "
                  "than the probabilistic and evidential engines (Fig. 3).",
                  _verdict(flags), "share of observed test cells in the moderate bands: "
                  + "; ".join(parts) if parts else "no tier with all three engines scored", nums)


def _claim_bayes_contrast(m):
    tiers = _tiers_with(m, SINGLE_ENGINES, "contrast")
    flags, parts, nums = [], [], {}
    for t in tiers:
        v = {e: _num(m["engines"][e][t]["contrast"]) for e in SINGLE_ENGINES}
        ext = {e: 1 - _num(m["engines"][e][t].get("moderate_share")) for e in SINGLE_ENGINES}
        nums[t] = {"contrast": v, "extreme_share": ext}
        flags.append(v["bayes"] > max(v["fuzzy"], v["evidential"]))
        parts.append(f"tier {t}: mean |2s-1| Bayes {v['bayes']:.3f}, fuzzy {v['fuzzy']:.3f}, "
                     f"evidential {v['evidential']:.3f} (highly safe/unsafe share Bayes "
                     f"{ext['bayes']:.1%})")
    return _claim("bayes_contrast",
                  "Probabilistic reasoning gives more contrast: most cells highly unsafe or "
                  "highly safe (Fig. 4).",
                  _verdict(flags), "; ".join(parts) or "no tier with all engines scored", nums)


def _claim_evidential_agreement(m):
    agree = m.get("agreement") or {}
    flags, parts, nums = [], [], {}
    for t in TIER_KEYS:
        a = agree.get(t)
        if not a:
            continue
        ca, cd = _num(a.get("certainty_agree")), _num(a.get("certainty_disagree"))
        rho = _num(a.get("spearman_conflict_certainty"))
        n_a, n_d = a.get("n_agree") or 0, a.get("n_disagree") or 0
        sides = math.isfinite(ca) and math.isfinite(cd) and min(n_a, n_d) >= 10
        if not sides and not math.isfinite(rho):
            continue
        nums[t] = a
        ok = []
        text = f"tier {t}:"
        if sides:
            ok.append(ca > cd)
            text += (f" certainty |2s-1| {ca:.3f} where the sensors' claims agree ({n_a} cells) "
                     f"vs {cd:.3f} where they contradict ({n_d} cells);")
        if math.isfinite(rho):
            ok.append(rho < 0)
            text += (f" rank correlation of Dempster's conflict K with certainty {rho:+.3f} "
                     f"(certainty {_num(a.get('certainty_low_conflict')):.3f} in the lowest "
                     f"third of K, {_num(a.get('certainty_high_conflict')):.3f} in the highest)")
        flags.append(all(ok))
        parts.append(text)
    return _claim("evidential_agreement",
                  "Evidential certainty follows sensor agreement: agreeing sensors raise "
                  "certainty, disagreeing ones lower it (Fig. 5).",
                  _verdict(flags),
                  "; ".join(parts) or "needs tiers with two or more sensors that both had an "
                  "opinion (tier 1 has the radar only)", nums)


def _fusion_numbers(m, t):
    out = {}
    for e in ("min", "avg", "max"):
        d = m["engines"][e][t]
        fs, ts = _num(d.get("false_safe_rate")), _num(d.get("true_safe_rate"))
        out[e] = {"false_safe_rate": fs, "true_safe_rate": ts,
                  "mean_score": _num(d.get("mean_score")),
                  "balanced_accuracy": 0.5 * (ts + 1 - fs)}
    return out


def _claims_fusion(m):
    tiers = _tiers_with(m, ("min", "avg", "max"), "false_safe_rate")
    cons, aggr, bal = [], [], []
    pc, pa, pb, nums = [], [], [], {}
    for t in tiers:
        v = _fusion_numbers(m, t)
        nums[t] = v
        mn, av, mx = v["min"], v["avg"], v["max"]
        cons.append(mn["false_safe_rate"] <= min(av["false_safe_rate"], mx["false_safe_rate"])
                    and mn["true_safe_rate"] <= av["true_safe_rate"])
        aggr.append(mx["false_safe_rate"] >= max(av["false_safe_rate"], mn["false_safe_rate"])
                    and mx["true_safe_rate"] >= av["true_safe_rate"])
        between = mn["false_safe_rate"] <= av["false_safe_rate"] <= mx["false_safe_rate"]
        best_ba = av["balanced_accuracy"] >= max(mn["balanced_accuracy"],
                                                 mx["balanced_accuracy"]) - 1e-12
        bal.append(between and best_ba)
        pc.append(f"tier {t}: false-safe min {mn['false_safe_rate']:.3f} / avg "
                  f"{av['false_safe_rate']:.3f} / max {mx['false_safe_rate']:.3f}, safe area "
                  f"kept at 0.5 min {mn['true_safe_rate']:.3f} / avg {av['true_safe_rate']:.3f}"
                  f" / max {mx['true_safe_rate']:.3f}")
        pa.append(pc[-1])
        pb.append(f"tier {t}: balanced accuracy at 0.5 min {mn['balanced_accuracy']:.3f}, avg "
                  f"{av['balanced_accuracy']:.3f}, max {mx['balanced_accuracy']:.3f}")
    note = (" Min ≤ avg ≤ max holds cell by cell by construction (Eqs. 16-18), so the "
            "ordering itself is guaranteed; the numbers show its price in safe area.")
    return [
        _claim("min_conservative", "Minimum decision fusion is conservative (Eq. 16): fewest "
               "false-safe cells, least safe area.", _verdict(cons), "; ".join(pc) + note, nums),
        _claim("max_aggressive", "Maximum decision fusion is aggressive (Eq. 17): most "
               "false-safe cells, most safe area.", _verdict(aggr), "; ".join(pa) + note, nums),
        _claim("avg_balanced", "Weighted-average decision fusion is balanced (Eq. 18): between "
               "min and max and the best trade-off of the three (balanced accuracy at 0.5).",
               _verdict(bal), "; ".join(pb), nums),
    ]


def _claim_evidential_failure(m):
    ef = m.get("evidential_fault") or {}
    flags, parts, nums = [], [], {}
    for sensor, by_tier in sorted(ef.items()):
        for t, d in sorted(by_tier.items()):
            ds = _num(d.get("mean_score_shift"))
            dth = _num(d.get("m_theta_change"))
            flip = _num(d.get("frac_safe_to_unsafe"))
            if not (math.isfinite(ds) and math.isfinite(dth)):
                continue
            nums.setdefault(sensor, {})[t] = d
            other = d.get("other_engines_score_shift", {})
            diff = _num(d.get("max_abs_diff_vs_sensor_absent"))
            # unknown, not unsafe: ignorance grows and the score is what the remaining sensors
            # say on their own (a vacuous mass changes nothing in Dempster's rule); without
            # that layer: no more than 5 % of the safe-scored cells turn unsafe
            flags.append(dth >= -1e-9 and (diff <= 1e-6 if math.isfinite(diff) else
                                           (not math.isfinite(flip) or flip <= 0.05)))
            others = ", ".join(f"{k} {v:+.3f}" for k, v in other.items()
                               if isinstance(v, (int, float)))
            parts.append(f"{sensor} failed, tier {t}: evidential mean score {ds:+.3f}, "
                         f"m(Θ) {dth:+.3f}, "
                         + (f"{flip:.1%} of safe-scored cells turned unsafe" if
                            math.isfinite(flip) else "no cell was scored safe before")
                         + (f"; score vs the sensor left out: max |diff| {diff:.2g}"
                            if math.isfinite(diff) else "")
                         + (f" (other engines' mean shift: {others})" if others else ""))
    return _claim("evidential_failure_unknown",
                  "A failed sensor makes the evidential engine's assessment unknown, not unsafe "
                  "(section 4): m(Θ) rises, scores do not drop toward unsafe.",
                  _verdict(flags), "; ".join(parts) or "no sensor-failure run", nums)


def _claim_fusion_beats_engines(m):
    tiers = _tiers_with(m, ENGINES, "roc_auc")
    flags, parts, nums = [], [], {}
    for t in tiers:
        se = {e: _num(m["engines"][e][t]["roc_auc"]) for e in SINGLE_ENGINES}
        fu = {e: _num(m["engines"][e][t]["roc_auc"]) for e in FUSIONS}
        be, bf = max(se, key=se.get), max(fu, key=fu.get)
        nums[t] = {"best_engine": be, "best_engine_auc": se[be], "best_fusion": bf,
                   "best_fusion_auc": fu[bf]}
        flags.append(fu[bf] > se[be])
        parts.append(f"tier {t}: best fusion {bf} AUC {fu[bf]:.3f} vs best engine {be} "
                     f"{se[be]:.3f}")
    return _claim("fusion_beats_best_engine",
                  "Decision fusion gives a more definitive decision than any single engine "
                  "(section 6): the best fusion's ROC-AUC beats the best engine's.",
                  _verdict(flags), "; ".join(parts) or "no tier with every engine scored", nums)


def check_claims(metrics: dict) -> list[dict]:
    """One statement per qualitative claim of the paper, with a verdict and its numbers.

    Parameters
    ----------
    metrics : dict
        The contents of ``metrics.json`` (``engines`` is required; ``agreement`` and
        ``evidential_fault`` feed the evidential claims when present).

    Returns
    -------
    list of dict
        ``id, claim, verdict, evidence, numbers``.
    """
    return [
        _claim_fuzzy_moderate(metrics),
        _claim_bayes_contrast(metrics),
        _claim_evidential_agreement(metrics),
        *_claims_fusion(metrics),
        _claim_evidential_failure(metrics),
        _claim_fusion_beats_engines(metrics),
    ]


def metrics_table(metrics: dict) -> tuple[list[str], list[list[str]]]:
    """The engine × tier metrics table as header and string rows ('—' for null)."""
    header = ["engine", "tier"] + [h for _, h, _ in TABLE_COLUMNS]
    rows = []
    for e in ENGINES:
        for t in TIER_KEYS:
            d = _get(metrics.get("engines"), f"{e}.{t}")
            if d is None:
                continue
            row = [e, t]
            prob = d.get("score_is_probability", e in ("bayes", "learned"))
            for key, _, fmt in TABLE_COLUMNS:
                v = _get(d, key)
                cell = "—" if v is None else format(int(v) if fmt == "d" else v, fmt)
                if key in ("brier", "ece") and not prob and v is not None:
                    cell += "*"  # the raw score is not a probability (uncalibrated)
                row.append(cell)
            rows.append(row)
    return header, rows


TABLE_FOOTNOTE = ("* Brier/ECE of a score that is not a probability (fuzzy, evidential and "
                  "their min/max/avg): uncalibrated; 'cal' = after isotonic calibration on val.")


def format_table(metrics: dict) -> str:
    """The metrics table as fixed-width text (what ``landsafe report --print-table`` prints)."""
    header, rows = metrics_table(metrics)
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    line = lambda r: "  ".join(c.rjust(w) if i > 1 else c.ljust(w)  # noqa: E731
                               for i, (c, w) in enumerate(zip(r, widths, strict=True)))
    out = [line(header), "  ".join("-" * w for w in widths)]
    last = None
    for r in rows:
        if last is not None and r[0] != last:
            out.append("")
        out.append(line(r))
        last = r[0]
    out += ["", TABLE_FOOTNOTE]
    return "\n".join(out)


_FAULT_COLUMNS = (("roc_auc", "ΔAUC"), ("false_safe_rate", "Δfalse-safe"),
                  ("safe_area_at_99_recall", "Δsafe@99%"), ("brier", "ΔBrier"),
                  ("site_success", "Δsite"), ("mean_score", "Δmean score"))


def fault_table(metrics: dict) -> tuple[list[str], list[list[str]]]:
    """Fault runs as rows (fault, engine, tier) of metric changes; unchanged tiers left out."""
    header = ["fault", "engine", "tier"] + [h for _, h in _FAULT_COLUMNS]
    rows = []
    for key, f in (metrics.get("faults") or {}).items():
        sensor = key.split("_")[0]
        for e in ENGINES:
            for t in TIER_KEYS:
                d = _get(f, f"delta.{e}.{t}")
                if d is None or sensor not in _tier_sensors(t):
                    continue
                rows.append([key.replace("_", " "), e, t] + [
                    "—" if d.get(k) is None else f"{d[k]:+.3f}" for k, _ in _FAULT_COLUMNS])
    return header, rows


def _tier_sensors(t: str) -> tuple:
    return ("radar", "camera", "lidar")[:int(t)]


def _md_table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def _html_table(header, rows) -> str:
    h = "".join(f"<th>{html.escape(c)}</th>" for c in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
                   for r in rows)
    return f"<table class='metrics'><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>"


def _kv_rows(d: dict, prefix="") -> list[list[str]]:
    rows = []
    for k, v in d.items():
        if isinstance(v, dict):
            rows += _kv_rows(v, f"{prefix}{k}.")
        elif isinstance(v, float):
            rows.append([prefix + k, f"{v:.4g}"])
        elif v is None or isinstance(v, (int, str, bool)):
            rows.append([prefix + k, "—" if v is None else str(v)])
    return rows


_CSS = """
body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;font-size:12px;margin:1em 0}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:right}
th{background:#f0f0f0}td:first-child,td:nth-child(2){text-align:left}
.supported{color:#1a7f37}.partly{color:#9a6700}.not{color:#cf222e}.undetermined{color:#666}
figure{margin:1.5em 0}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:13px;color:#555}
"""


def _verdict_class(v: str) -> str:
    return {"supported": "supported", "partly supported": "partly",
            "not supported": "not"}.get(v, "undetermined")


def write_report(results_dir: str | Path, *, metrics: dict | None = None) -> dict:
    """Write ``report.html`` (self-contained) and ``report.md`` into ``results_dir``.

    Figures are the PNGs listed in ``metrics["figures"]`` (name -> path relative
    to the results folder), in that order; missing files are reported, not fatal.

    Returns
    -------
    dict with ``html``, ``markdown`` (paths), ``claims`` and ``figures`` (embedded names).
    """
    results_dir = Path(results_dir)
    metrics = metrics if metrics is not None else load_metrics(results_dir)
    claims = check_claims(metrics)
    header, rows = metrics_table(metrics)
    figures = metrics.get("figures") or {}
    captions = metrics.get("figure_captions") or {}
    title = f"landsafe evaluation: {metrics.get('dataset', {}).get('name', results_dir.name)}"

    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
             f"</title><style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"]
    md = [f"# {title}", ""]
    info = {k: metrics[k] for k in ("dataset",) if k in metrics}
    if "model" in metrics:
        prov = metrics["model"].get("provenance") or {}
        info["model"] = {"path": metrics["model"].get("path"),
                         **{k: prov[k] for k in ("recipe", "train_frames", "train_cells",
                                                 "val_frames", "created") if k in prov}}
    if info:
        parts.append("<h2>Data</h2>" + _html_table(["key", "value"], _kv_rows(info)))
        md += ["## Data", "", _md_table(["key", "value"], _kv_rows(info)), ""]
    parts.append("<h2>The paper's claims, tested</h2><ul>")
    md += ["## The paper's claims, tested", ""]
    for c in claims:
        parts.append(f"<li><b>{html.escape(c['claim'])}</b> <span class='"
                     f"{_verdict_class(c['verdict'])}'>[{c['verdict']}]</span><br>"
                     f"{html.escape(c['evidence'])}</li>")
        md.append(f"- **{c['claim']}** [{c['verdict']}] {c['evidence']}")
    parts.append("</ul>")
    md.append("")
    notes = ("Unsafe cells are the positive class for AUC and AP. false-safe = share of unsafe "
             "cells scored ≥ 0.5. safe@99% = share of safe cells still declared safe at 99 % "
             "hazard recall. Brier and ECE treat the score as P(safe): fuzzy and evidential "
             "scores are not probabilities (uncalibrated); 'cal' = after isotonic calibration "
             "fitted on the validation split. site = the best-scored cell (lander-footprint "
             "margin from unobserved cells and the grid edge) is truly safe, mean over test "
             "frames; 'site rnd' = a random eligible cell (expected value). Unobserved cells "
             "are excluded and counted. " + TABLE_FOOTNOTE)
    parts.append(f"<h2>Metrics (test split)</h2><p>{html.escape(notes)}</p>"
                 + _html_table(header, rows))
    md += ["## Metrics (test split)", "", notes, "", _md_table(header, rows), ""]
    if metrics.get("faults"):
        fh, fr = fault_table(metrics)
        fnote = ("Each sensor in turn failed (no data) or degraded (noise x5, 20 % dropouts) "
                 "on every test frame where it is active; change of each metric, fault minus "
                 "nominal (tiers where the sensor is off are unchanged and left out).")
        parts.append("<h2>Sensor faults: metric change (fault - nominal)</h2>"
                     f"<p>{html.escape(fnote)}</p>" + _html_table(fh, fr))
        md += ["## Sensor faults: metric change (fault - nominal)", "", fnote, "",
               _md_table(fh, fr), ""]
    for key, heading in (("evidential_fault", "Failed sensor: how each engine reacts"),
                         ("evidential_degraded", "Degraded sensor: how each engine reacts"),
                         ("agreement", "Evidential certainty and sensor agreement"),
                         ("timings", "Time per frame"),
                         ("detectors", "Detector quality"),
                         ("registration", "Registration error")):
        if metrics.get(key):
            kv = _kv_rows(metrics[key])
            parts.append(f"<h2>{heading}</h2>" + _html_table(["quantity", "value"], kv))
            md += [f"## {heading}", "", _md_table(["quantity", "value"], kv), ""]
    embedded, missing = [], []
    parts.append("<h2>Figures</h2>")
    md += ["## Figures", ""]
    for name, rel in figures.items():
        p = results_dir / rel
        cap = captions.get(name, name)
        if not p.is_file():
            missing.append(rel)
            continue
        b64 = base64.b64encode(p.read_bytes()).decode("ascii")
        parts.append(f"<figure id='{html.escape(name)}'><img alt='{html.escape(name)}' "
                     f"src='data:image/png;base64,{b64}'><figcaption>{html.escape(cap)}"
                     "</figcaption></figure>")
        md += [f"![{cap}]({rel})", ""]
        embedded.append(name)
    if missing:
        parts.append("<p>Missing figures: " + html.escape(", ".join(missing)) + "</p>")
    parts.append("</body></html>")
    html_path, md_path = results_dir / "report.html", results_dir / "report.md"
    atomic_write_text(html_path, "\n".join(parts))
    atomic_write_text(md_path, "\n".join(md))
    return {"html": html_path, "markdown": md_path, "claims": claims, "figures": embedded,
            "missing": missing}
