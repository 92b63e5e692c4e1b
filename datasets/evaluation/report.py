"""The evaluation report: headline tables, chance findings, claims, HTML and Markdown.

:func:`write_report` writes ``report.html`` (self-contained: every figure
embedded as base64 PNG) and ``report.md`` (figures linked beside it) into the
results folder: the headline table (tier x score x feature set), where an
engine is at or below chance, the per-tier tables (AUC per cause and altitude,
Spearman) of every feature set, the pooled metrics, and the paper's claims as
:func:`landsafe.datasets.evaluation.claims.check_claims` judges them.
:func:`format_table` is the headline table as text (``landsafe report
--print-table``).
"""

from __future__ import annotations

import base64
import errno
import hashlib
import html
import math
import os
import stat
from pathlib import Path

from landsafe.datasets.evaluation.claims import as_number, chance_findings, check_claims, lookup
from landsafe.datasets.metrics_schema import METRICS_VERSION, MetricsFile, read_metrics
from landsafe.fusion.names import SCORES, TIER_KEYS, TIER_SENSORS
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.fileio import atomic_write_text
from landsafe.terrain.tables import CAUSES

__all__ = [
    "TABLE_COLUMNS",
    "load_metrics",
    "headline_table",
    "tier_table",
    "metrics_table",
    "format_table",
    "format_pooled_table",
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
    """Read and validate ``RESULTS/metrics.json`` (:mod:`landsafe.datasets.metrics_schema`).

    Raises
    ------
    LandsafeError
        One line: no metrics.json, or the file's first problem (``<file>: <key path>:
        <value>: <expected>``).
    """
    path = Path(results_dir) / "metrics.json"
    if not path.is_file():
        raise LandsafeError(f"{path}: no metrics.json; run `landsafe evaluate` first")
    data, _ = read_metrics(path)
    return data


def _figure_bytes(results_dir: Path, name: str, rel: str, sha256: str | None,
                  source: str) -> bytes | None:
    """The bytes of figure ``rel`` if it is the file the evaluation wrote; None if it is gone.

    The path is ``figures/<name>.png`` (the schema's pattern); the figures folder and
    the file must not be symbolic links, and the bytes read must have the SHA-256 the
    evaluation recorded. Anything else is a LandsafeError naming the figure.
    """
    figdir = results_dir / "figures"
    where = f"{source}: figures.{name}: {rel!r}"
    if figdir.is_symlink():
        raise LandsafeError(f"{where}: {figdir} is a symbolic link; expected the folder the "
                            "evaluation wrote")
    path = figdir / Path(rel).name  # a plain name (the schema): inside figures/, not a link
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except FileNotFoundError:
        return None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise LandsafeError(f"{where}: a symbolic link; expected the file the evaluation "
                                "wrote") from None
        raise LandsafeError(f"{where}: cannot read ({exc.strerror})") from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
            raise LandsafeError(f"{where}: not a file; expected the figure the evaluation "
                                "wrote")
        data = fh.read()
    got = hashlib.sha256(data).hexdigest()
    if got != sha256:
        raise LandsafeError(f"{source}: figure_sha256.{name}: {sha256!r}: {path} now has SHA-256 "
                            f"{got}; expected the file the evaluation wrote (re-run `landsafe "
                            "evaluate`)")
    return data


def _num(v, fmt=".3f") -> str:
    x = as_number(v)
    return format(x, fmt) if math.isfinite(x) else "—"


def _score_order(names) -> list[str]:
    names = list(dict.fromkeys(names))
    return [e for e in SCORES if e in names] + [e for e in names if e not in SCORES]


HEADLINE_HEADER = ["tier", "score", "features", "AUC [95% CI]", "≤ chance", "pooled",
                   "assessable (cov)",
                   "false-safe @op", "safe kept @op", "assessable FS / kept @op", "site ≥20%",
                   "Spearman"]

HEADLINE_NOTE = ("AUC = mean of within-frame ROC-AUCs (unsafe cells positive; frames with "
                 "fewer than 10 cells of either class skipped), [95 % bootstrap interval "
                 "over test terrains]; pooled = cells "
                 "of all frames together. assessable = the same on cells whose hazards the "
                 "sensors could resolve (cov = share of observed cells assessable). @op = at "
                 "the model's threshold chosen on val for false-safe ≤ 1 % († = no threshold in "
                 "the model, 0.5 used; tier-3 thresholds are chosen on val assessable cells); "
                 "assessable FS / kept = the same on assessable cells. site ≥20% = "
                 "best-scored cell truly safe, frames with ≥ "
                 "20 % unsafe area only. Spearman = rank correlation of the score with the "
                 "safe-area fraction (tiers scored on the area label). ≤ chance = the AUC or "
                 "its interval reaches 0.5.")


def headline_table(metrics: dict, *, label_set: str = "pose"):
    """Header and rows of the headline table: tier x score x feature set (label set given)."""
    hl = metrics.get("headline") or {}
    sets = list(hl)
    rows = []
    for t in TIER_KEYS:
        names = [e for fs in sets for e in ((hl[fs].get(label_set) or {}).get(t) or {})]
        for e in _score_order(names):
            for fs in sets:
                d = lookup(hl, f"{fs}.{label_set}.{t}.{e}")
                if d is None:
                    continue
                ci = d.get("auc_ci95") or [None, None]
                auc = _num(d.get("auc"))
                if auc != "—":
                    auc += f" [{_num(ci[0])}, {_num(ci[1])}]"
                a = d.get("assessable") or {}
                op = d.get("operating_point") or {}
                mark = "†" if op.get("source") == "fallback" else ""
                rows.append([t, e, fs, auc, "yes" if d.get("at_or_below_chance") else "",
                             _num(d.get("auc_pooled")),
                             f"{_num(a.get('auc'))} ({_num(a.get('coverage'), '.0%')})",
                             _num(op.get("false_safe_rate")) + mark,
                             _num(op.get("safe_kept")) + mark,
                             f"{_num(lookup(a, 'operating_point.false_safe_rate'))} / "
                             f"{_num(lookup(a, 'operating_point.safe_kept'))}",
                             _num(lookup(d, "site.success"), ".2f")
                             + f" ({lookup(d, 'site.n_frames') or 0})",
                             _num(lookup(d, "area.spearman_safe_fraction"))])
    return list(HEADLINE_HEADER), rows


def tier_table(metrics: dict, tier: str, *, label_set: str = "pose"):
    """One tier's detail, rows score x feature set: AUC per cause and per altitude bin."""
    hl = metrics.get("headline") or {}
    entries = {fs: (by.get(label_set) or {}).get(tier) or {} for fs, by in hl.items()}
    bins = list(dict.fromkeys(b for by_s in entries.values() for d in by_s.values()
                              for b in (d.get("by_altitude") or {})))
    header = ["score", "features", "AUC", *[f"{c} (n)" for c in CAUSES],
              *[f"alt {b}" for b in bins]]
    rows = []
    for e in _score_order(e for by_s in entries.values() for e in by_s):
        for fs, by_s in entries.items():
            d = by_s.get(e)
            if d is None:
                continue
            causes = [f"{_num(lookup(d, f'by_cause.{c}.auc'))} "
                      f"({lookup(d, f'by_cause.{c}.n_cells') or 0})" for c in CAUSES]
            alts = [_num(lookup(d, f"by_altitude.{b}.auc")) for b in bins]
            rows.append([e, fs, _num(d.get("auc")), *causes, *alts])
    return header, rows


def _label_rows(metrics: dict) -> tuple[list[str], list[list[str]]]:
    header = ["labels", "tier", "target", "cells", "unsafe share", "assessable",
              "unsafe share at unsafe fraction > 0 / 0.05 / 0.1 / 0.2 / 0.3 / 0.5"]
    rows = []
    for ls, by_t in (metrics.get("labels") or {}).items():
        for t, d in by_t.items():
            at = d.get("unsafe_share_at") or {}
            target = ("binary label" if d.get("binary") else
                      f"unsafe fraction > {as_number(d.get('area_unsafe_threshold')):g}")
            rows.append([ls, t, target, str(d.get("n_cells", 0)), _num(d.get("unsafe_share")),
                         _num(d.get("assessable_coverage")),
                         " / ".join(_num(v) for v in at.values())])
    return header, rows


def metrics_table(metrics: dict) -> tuple[list[str], list[list[str]]]:
    """The engine × tier metrics table as header and string rows ('—' for null)."""
    header = ["engine", "tier"] + [h for _, h, _ in TABLE_COLUMNS]
    rows = []
    for e in SCORES:
        for t in TIER_KEYS:
            d = lookup(metrics.get("engines"), f"{e}.{t}")
            if d is None:
                continue
            row = [e, t]
            prob = d.get("score_is_probability", e in ("bayes", "learned"))
            for key, _, fmt in TABLE_COLUMNS:
                v = lookup(d, key)
                cell = "—" if v is None else format(int(v) if fmt == "d" else v, fmt)
                if key in ("brier", "ece") and not prob and v is not None:
                    cell += "*"  # the raw score is not a probability (uncalibrated)
                row.append(cell)
            rows.append(row)
    return header, rows


TABLE_FOOTNOTE = ("* Brier/ECE of a score that is not a probability (fuzzy, evidential and "
                  "their min/max/avg): uncalibrated; 'cal' = after isotonic calibration on val.")


def _text_table(header, rows, *, left: int = 2, group: int = 0) -> list[str]:
    """Fixed width: the first ``left`` columns left-aligned; a blank line where column
    ``group`` changes."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(r):
        return "  ".join(c.ljust(w) if i < left else c.rjust(w)
                         for i, (c, w) in enumerate(zip(r, widths, strict=True))).rstrip()

    out = [line(header), "  ".join("-" * w for w in widths)]
    last = None
    for r in rows:
        if last is not None and r[group] != last:
            out.append("")
        out.append(line(r))
        last = r[group]
    return out


def format_table(metrics: dict, *, label_set: str = "pose") -> str:
    """The headline table as fixed-width text (what ``landsafe report --print-table`` prints).

    Falls back to the pooled table (:func:`format_pooled_table`) for a metrics file
    without a ``headline`` section (written before schema version 2).
    """
    if not metrics.get("headline"):
        return format_pooled_table(metrics)
    header, rows = headline_table(metrics, label_set=label_set)
    what = {"pose": "pose-consistent labels", "terrain": "terrain-fixed labels"}.get(
        label_set, label_set)
    out = [f"Headline ({what}), test split", *_text_table(header, rows, left=3)]
    found = chance_findings(metrics, label_set=label_set)
    out += ["", "At or below chance:"] + ([f"  {f['text']}" for f in found] or [
        "  none: every headline AUC interval lies above 0.5"])
    out += ["", HEADLINE_NOTE]
    return "\n".join(out)


def format_pooled_table(metrics: dict) -> str:
    """The pooled engine x tier metrics table (default feature set) as fixed-width text."""
    header, rows = metrics_table(metrics)
    return "\n".join([*_text_table(header, rows), "", TABLE_FOOTNOTE])


_FAULT_COLUMNS = (("roc_auc", "ΔAUC"), ("false_safe_rate", "Δfalse-safe"),
                  ("safe_area_at_99_recall", "Δsafe@99%"), ("brier", "ΔBrier"),
                  ("site_success", "Δsite"), ("mean_score", "Δmean score"))


def fault_table(metrics: dict) -> tuple[list[str], list[list[str]]]:
    """Fault runs as rows (fault, engine, tier) of metric changes; unchanged tiers left out."""
    header = ["fault", "engine", "tier"] + [h for _, h in _FAULT_COLUMNS]
    rows = []
    for key, f in (metrics.get("faults") or {}).items():
        sensor = key.split("_")[0]
        for e in SCORES:
            for t in TIER_KEYS:
                d = lookup(f, f"delta.{e}.{t}")
                if d is None or sensor not in _tier_sensors(t):
                    continue
                rows.append([key.replace("_", " "), e, t] + [
                    "—" if d.get(k) is None else f"{d[k]:+.3f}" for k, _ in _FAULT_COLUMNS])
    return header, rows


def _tier_sensors(t: str) -> tuple:
    return TIER_SENSORS[int(t)]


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

    Figures are the PNGs listed in ``metrics["figures"]`` (name -> ``figures/<name>.png``
    in the results folder), in that order, each embedded only if it is the file the
    evaluation wrote (its SHA-256 in ``figure_sha256``; no symbolic links): a changed
    or linked figure is a LandsafeError; a missing one is reported, not fatal.

    Returns
    -------
    dict with ``html``, ``markdown`` (paths), ``claims`` and ``figures`` (embedded names).
    """
    results_dir = Path(results_dir)
    source = str(results_dir / "metrics.json")  # the figures are this folder's
    if metrics is None:
        metrics = load_metrics(results_dir)
    else:
        MetricsFile.check(metrics, source="metrics")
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
    if metrics.get("headline"):
        for ls, what in (("pose", "pose-consistent labels (headline)"),
                         ("terrain", "terrain-fixed labels")):
            hh, hr = headline_table(metrics, label_set=ls)
            if not hr:
                continue
            title_ls = f"Headline: {what}, test split"
            parts.append(f"<h2>{html.escape(title_ls)}</h2><p>{html.escape(HEADLINE_NOTE)}"
                         "</p>" + _html_table(hh, hr))
            md += [f"## {title_ls}", "", HEADLINE_NOTE, "", _md_table(hh, hr), ""]
            if ls == "pose":
                found = chance_findings(metrics)
                items = [f["text"] for f in found] or [
                    "No engine or fusion is at or below chance: every headline AUC interval "
                    "lies above 0.5."]
                parts.append("<h2>Where an engine is at or below chance</h2><ul>" + "".join(
                    f"<li>{html.escape(x)}</li>" for x in items) + "</ul>")
                md += ["## Where an engine is at or below chance", "",
                       *(f"- {x}" for x in items), ""]
        for t in TIER_KEYS:
            th, tr = tier_table(metrics, t)
            if not tr:
                continue
            cap = (f"Tier {t}, pose-consistent labels: mean within-frame AUC per cause "
                   "(cells failing that cause against safe cells; n = cells failing it) and "
                   "per frame-altitude bin, every feature set")
            parts.append(f"<h3>{html.escape(cap)}</h3>" + _html_table(th, tr))
            md += [f"### {cap}", "", _md_table(th, tr), ""]
        lh, lr = _label_rows(metrics)
        if lr:
            lnote = ("Class balance of the targets on observed test cells. Cells no larger "
                     "than a footprint are scored on their binary label; larger cells count "
                     "as unsafe when more than the stated share of their landing area is "
                     "unsafe (the other thresholds show how the balance would move).")
            parts.append(f"<h2>Targets</h2><p>{html.escape(lnote)}</p>"
                         + _html_table(lh, lr))
            md += ["## Targets", "", lnote, "", _md_table(lh, lr), ""]
    parts.append("<h2>The paper's claims, tested</h2><ul>")
    md += ["## The paper's claims, tested", ""]
    for c in claims:
        parts.append(f"<li><b>{html.escape(c['claim'])}</b> <span class='"
                     f"{_verdict_class(c['verdict'])}'>[{c['verdict']}]</span><br>"
                     f"{html.escape(c['evidence'])}</li>")
        md.append(f"- **{c['claim']}** [{c['verdict']}] {c['evidence']}")
    parts.append("</ul>")
    md.append("")
    notes = ("Cells of all test frames of a tier pooled, scored against the pose-consistent "
             "targets (the binary label where a cell is no larger than a footprint, else "
             "unsafe when more than the stated share of its area is unsafe). "
             "Unsafe cells are the positive class for AUC and AP. false-safe = share of unsafe "
             "cells scored ≥ 0.5. safe@99% = share of safe cells still declared safe at 99 % "
             "hazard recall. Brier and ECE treat the score as P(safe): fuzzy and evidential "
             "scores are not probabilities (uncalibrated); 'cal' = after isotonic calibration "
             "fitted on the validation split. site = the best-scored cell (lander-footprint "
             "margin from unobserved cells and the grid edge) is truly safe, mean over test "
             "frames; 'site rnd' = a random eligible cell (expected value). Unobserved cells "
             "are excluded and counted. " + TABLE_FOOTNOTE)
    default = (metrics.get("evaluation") or {}).get("default_feature_set")
    pooled = "Pooled metrics (test split" + (f", {default} features)" if default else ")")
    parts.append(f"<h2>{html.escape(pooled)}</h2><p>{html.escape(notes)}</p>"
                 + _html_table(header, rows))
    md += [f"## {pooled}", "", notes, "", _md_table(header, rows), ""]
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
    if metrics.get("warnings"):  # what the evaluation had to do without
        parts.append("<h2>Warnings</h2><ul>" + "".join(
            f"<li>{html.escape(w)}</li>" for w in metrics["warnings"]) + "</ul>")
        md += ["## Warnings", "", *(f"- {w}" for w in metrics["warnings"]), ""]
    embedded, missing = [], []
    checksums = metrics.get("figure_sha256") or {}
    parts.append("<h2>Figures</h2>")
    md += ["## Figures", ""]
    if figures and metrics.get("schema_version", METRICS_VERSION) < 3:
        note = ("Figures not embedded: this metrics.json (schema version "
                f"{metrics.get('schema_version')}) records no figure checksums; re-run "
                "`landsafe evaluate` to embed them.")
        parts.append(f"<p>{html.escape(note)}</p>")
        md += [note, ""]
        figures = {}
    for name, rel in figures.items():
        data = _figure_bytes(results_dir, name, rel, checksums.get(name), source)
        cap = captions.get(name, name)
        if data is None:
            missing.append(rel)
            continue
        b64 = base64.b64encode(data).decode("ascii")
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
