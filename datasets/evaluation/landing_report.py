"""``landing.json``, the landing figures and the landing report of ``landsafe land``."""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

import numpy as np

from landsafe.datasets.evaluation.figures import _plt, _save
from landsafe.datasets.evaluation.landing import BASELINES, query_grid, truth_scores
from landsafe.datasets.evaluation.report import _CSS, _html_table, _md_table
from landsafe.terrain.fileio import atomic_write_text, json_safe

__all__ = ["FUSION_SCORES", "best_score", "success_rows", "temporal_rows", "write_landing"]

#: The decision fusions, among which "the best fusion" is chosen.
FUSION_SCORES = ("min", "max", "avg", "veto", "learned")

_BASELINE_LABEL = {"none": "no avoidance (planned target)", "random": "random reachable site",
                   "truth": "true map (upper bound)"}


def best_score(summary: dict, among=FUSION_SCORES) -> str | None:
    """The guiding score of ``among`` with the highest landing success (ties: first)."""
    cands = [(summary["success"][s]["success"], -i, s) for i, s in enumerate(among)
             if s in summary["success"] and math.isfinite(summary["success"][s]["success"])]
    return max(cands)[2] if cands else None


def _pct(x) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{100 * x:.1f}"


def success_rows(summary: dict) -> tuple[list[str], list[list[str]]]:
    """Landing-success table: guiding score or baseline, success, both 95 % intervals."""
    header = ["guided by", "success %", "95 % CI (descents)", "Wilson 95 %", "landings",
              "descents"]
    rows = []
    for name, e in summary["success"].items():
        label = _BASELINE_LABEL.get(name, name)
        rows.append([label, _pct(e["success"]), f"[{_pct(e['ci'][0])}, {_pct(e['ci'][1])}]",
                     f"[{_pct(e['wilson'][0])}, {_pct(e['wilson'][1])}]", str(e["n"]),
                     str(e["descents"])])
    return header, rows


def temporal_rows(summary: dict) -> tuple[list[str], list[list[str]]]:
    """Accumulated map against the frame alone: mean within-frame AUC per score and tier."""
    header = ["score", "tier", "accumulated AUC", "frame-alone AUC", "gain", "frames better",
              "frames"]
    rows = []
    for name, by_tier in summary.get("temporal", {}).items():
        for tier, e in by_tier.items():
            rows.append([name, tier, f"{e['accumulated']:.3f}", f"{e['frame']:.3f}",
                         f"{e['gain']:+.3f}", str(e["frames_better"]), str(e["frames"])])
    return header, rows


def closed_loop_rows(summary: dict) -> tuple[list[str], list[list[str]]]:
    cl = summary.get("closed_loop") or {}
    header = ["guided by", "closed loop %", "95 % CI", "Monte Carlo, same descents %",
              "95 % CI", "agree", "mean divert m", "landings", "descents"]
    rows = []
    for name, e in (cl.get("by_score") or {}).items():
        c, m = e["closed_loop"], e["monte_carlo"]
        rows.append([name, _pct(c["success"]), f"[{_pct(c['ci'][0])}, {_pct(c['ci'][1])}]",
                     _pct(m["success"]), f"[{_pct(m['ci'][0])}, {_pct(m['ci'][1])}]",
                     "yes" if e.get("agrees") else "no",
                     f"{e.get('mean_divert_m', math.nan):.1f}", str(c["n"]),
                     str(c["descents"])])
    for name, e in (cl.get("baselines") or {}).items():
        rows.append([_BASELINE_LABEL.get(name, name), "", "", _pct(e["success"]),
                     f"[{_pct(e['ci'][0])}, {_pct(e['ci'][1])}]", "", "", str(e["n"]),
                     str(e["descents"])])
    return header, rows


# -- figures -------------------------------------------------------------------------


def figure_success(path, summary: dict) -> Path:
    """Landing success with 95 % intervals: closed-loop runs (green), the decision-level
    Monte Carlo of every guiding score (blue) and the baselines (grey)."""
    plt = _plt()
    entries = [(f"{n} (closed loop)", e["closed_loop"], "#1e8449") for n, e in
               ((summary.get("closed_loop") or {}).get("by_score") or {}).items()]
    entries += [(_BASELINE_LABEL.get(n, n) if n in BASELINES else f"{n} (Monte Carlo)", e,
                 "#999999" if n in BASELINES else "#3a7bd5")
                for n, e in summary["success"].items()]
    vals = np.array([e["success"] for _, e, _ in entries], float)
    lo = np.array([e["ci"][0] for _, e, _ in entries], float)
    hi = np.array([e["ci"][1] for _, e, _ in entries], float)
    fig, ax = plt.subplots(figsize=(7, 0.35 * len(entries) + 1.2))
    y = np.arange(len(entries))[::-1]
    ax.barh(y, 100 * vals, color=[c for _, _, c in entries])
    ax.errorbar(100 * vals, y, xerr=[100 * (vals - lo), 100 * (hi - vals)], fmt="none",
                ecolor="k", capsize=3, lw=1)
    ax.set_yticks(y, [label for label, _, _ in entries])
    ax.set_xlabel("landing success, % (95 % interval, bootstrap over descents)")
    ax.set_xlim(0, 100)
    ax.set_title(f"{summary['landings']} landings over {summary['descents']} descents")
    fig.tight_layout()
    return _save(fig, Path(path))


def _pick_descent(runs, best: str):
    """The descent whose best-fusion landing gains most over no avoidance."""
    def gain(r):
        return float(r.landings[best]["safe"].mean() - r.landings["none"]["safe"].mean())
    return max(runs, key=lambda r: (gain(r), r.key))


def figure_path(path, run, best: str, lander) -> Path:
    """The descent path over the map: targets per frame and touchdowns by outcome."""
    plt = _plt()
    frames = run.frames
    first, last = frames[0], frames[-1]
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.2))
    committed = run.committed[best]
    panels = (("whole divert envelope", run.planned, first["reach_m"],
               max(f["cell_m"] for f in frames if f["tier"] >= 2) if any(
                   f["tier"] >= 2 for f in frames) else first["cell_m"]),
              ("last frame's envelope", committed, max(last["reach_m"], 8.0), last["cell_m"]))
    tier_colour = {1: "#8e44ad", 2: "#e67e22", 3: "#16a085"}
    for ax, (title, centre, reach, cell) in zip(axes, panels, strict=True):
        grid = query_grid(centre, reach, 0.0, cell)
        if grid.nx * grid.ny > 250_000:  # a readable background, not a huge one
            cell = cell * math.ceil(math.sqrt(grid.nx * grid.ny / 250_000))
            grid = query_grid(centre, reach, 0.0, cell)
        s = run.map.scores(grid)[best]
        x0, x1, y0, y1 = grid.extent
        im = ax.imshow(s, origin="lower", extent=(x0, x1, y0, y1), cmap="RdYlGn", vmin=0,
                       vmax=1, interpolation="nearest")
        if hasattr(run, "terrain") and grid.nx * grid.ny <= 20_000:
            t = truth_scores(run.terrain, grid, lander)
            xc, yc = grid.centers()
            ax.contour(xc, yc, (t < 1.0 - 1e-9).astype(float), levels=[0.5], colors="k",
                       linewidths=0.6)
        track = np.array([f["true_xy"] for f in frames])
        ax.plot(track[:, 0], track[:, 1], "-", color="#555555", lw=1, label="ground track")
        tg = np.array(run.targets[best])
        for k, f in enumerate(frames):
            ax.plot(tg[k, 0], tg[k, 1], "o", ms=6, mfc=tier_colour[f["tier"]], mec="k",
                    label=f"target after a tier-{f['tier']} frame" if k == 0 or f["tier"]
                    != frames[k - 1]["tier"] else None)
        ax.plot(*run.planned, "kx", ms=9, mew=2, label="planned target")
        td = run.landings[best]
        ok = td["safe"]
        ax.scatter(td["touchdown"][ok, 0], td["touchdown"][ok, 1], s=6, c="#1e8449",
                   label="touchdown, safe")
        ax.scatter(td["touchdown"][~ok, 0], td["touchdown"][~ok, 1], s=6, c="#c0392b",
                   label="touchdown, unsafe")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_title(f"{run.key}: {title}, {best} map", fontsize=9)
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
    axes[0].legend(fontsize=7, loc="upper left")
    fig.colorbar(im, ax=axes, shrink=0.8, label=f"accumulated {best} safety")
    return _save(fig, Path(path))


def figure_scatter(path, runs, names) -> Path:
    """Touchdowns relative to each descent's planned target, coloured by outcome."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(names), figsize=(3.8 * len(names), 4), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        pts = np.concatenate([r.landings[name]["touchdown"] - r.planned[None, :] for r in runs])
        ok = np.concatenate([r.landings[name]["safe"] for r in runs])
        ax.scatter(pts[ok, 0], pts[ok, 1], s=3, c="#1e8449", label="safe")
        ax.scatter(pts[~ok, 0], pts[~ok, 1], s=3, c="#c0392b", label="unsafe")
        ax.plot(0, 0, "kx", ms=8)
        ax.set_aspect("equal")
        ax.set_title(f"{_BASELINE_LABEL.get(name, name)}: {100 * ok.mean():.1f} % safe",
                     fontsize=9)
        ax.set_xlabel("east of planned target (m)")
    axes[0][0].set_ylabel("north of planned target (m)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, Path(path))


# -- writing -------------------------------------------------------------------------


def write_landing(out_dir, result: dict, *, figures: bool = True, lander=None) -> dict:
    """Write ``landing.json``, ``figures/landing_*.png``, ``report.md`` and ``report.html``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = result["summary"]
    runs = result["runs"]
    best = best_score(summary)
    summary["best_fusion"] = best
    figs: dict = {}
    if figures and runs and best is not None:
        fdir = out_dir / "figures"
        fdir.mkdir(exist_ok=True)
        figure_success(fdir / "landing_success.png", summary)
        figs["landing_success"] = "figures/landing_success.png"
        cl_runs = result.get("closed_loop_runs") or []
        if cl_runs:  # the path the lander flew when its views followed its decisions
            cl_best = max(summary["closed_loop"]["by_score"].items(),
                          key=lambda kv: kv[1]["closed_loop"]["success"])[0]
            pool = [r for r in cl_runs if cl_best in r.targets]
            run, path_score = _pick_descent(pool, cl_best), cl_best
        else:
            run, path_score = _pick_descent(runs, best), best
        figure_path(fdir / "landing_path.png", run, path_score, lander or run.lander)
        figs["landing_path"] = "figures/landing_path.png"
        figure_scatter(fdir / "landing_scatter.png", runs, ["none", best, "truth"])
        figs["landing_scatter"] = "figures/landing_scatter.png"
    summary["figures"] = figs
    summary["descents_detail"] = [
        {"key": r.key, "planned": r.planned.tolist(),
         "targets": {k: np.asarray(v).tolist() for k, v in r.targets.items()},
         "frames": r.frames,
         "success": {k: float(v["safe"].mean()) for k, v in r.landings.items()}}
        for r in runs]
    summary["closed_loop_detail"] = [
        {"key": r.key, "planned": r.planned.tolist(),
         "targets": {k: np.asarray(v).tolist() for k, v in r.targets.items()},
         "frames": r.frames,
         "success": {k: float(v["safe"].mean()) for k, v in r.landings.items()}}
        for r in result.get("closed_loop_runs") or []]
    atomic_write_text(out_dir / "landing.json", json.dumps(json_safe(summary), indent=1))
    title = f"landsafe landings: {summary.get('dataset', '')}"
    sh, sr = success_rows(summary)
    th, tr = temporal_rows(summary)
    ch, cr = closed_loop_rows(summary)
    intro = (f"{summary['landings']} landings over {summary['descents']} rendered descents "
             f"({summary['split']} split), {summary['landings_per_descent']} per descent. "
             "Success = the true footprint at touchdown is safe. The 95 % interval resamples "
             "whole descents (landings of one descent share its map); the Wilson interval "
             "would hold for independent landings. Best fusion: " + str(best) + ".")
    md = [f"# {title}", "", intro, "", "## Landing success", "", _md_table(sh, sr), ""]
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
             f"</title><style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>",
             f"<p>{html.escape(intro)}</p><h2>Landing success</h2>" + _html_table(sh, sr)]
    if cr:
        by = summary["closed_loop"].get("by_score") or {}
        verdict = " ".join(
            f"{k}: the Monte Carlo {'reproduces' if e.get('agrees') else 'does NOT reproduce'} "
            "the closed loop within the intervals." for k, e in by.items())
        cnote = (summary["closed_loop"].get("note") or "") + " " + verdict
        md += ["## Closed loop against the Monte Carlo", "", cnote, "", _md_table(ch, cr), ""]
        parts.append("<h2>Closed loop against the Monte Carlo</h2>"
                     f"<p>{html.escape(cnote)}</p>" + _html_table(ch, cr))
    tnote = ("The accumulated map read on each frame's own grid against the frame's scores "
             "alone, on the cells both scored, against the frame's pose-consistent targets "
             "(frames with at least 10 cells of each class).")
    md += ["## The map over time", "", tnote, "", _md_table(th, tr), ""]
    parts.append(f"<h2>The map over time</h2><p>{html.escape(tnote)}</p>"
                 + _html_table(th, tr))
    tim = summary.get("timings", {})
    tl = ", ".join(f"{k} {v:.3g}" for k, v in tim.items())
    md += ["## Timings", "", tl, ""]
    parts.append(f"<h2>Timings</h2><p>{html.escape(tl)}</p><h2>Figures</h2>")
    md += ["## Figures", ""]
    for name, rel in figs.items():
        b64 = base64.b64encode((out_dir / rel).read_bytes()).decode("ascii")
        parts.append(f"<figure><img alt='{name}' src='data:image/png;base64,{b64}'>"
                     f"<figcaption>{html.escape(name)}</figcaption></figure>")
        md += [f"![{name}]({rel})", ""]
    parts.append("</body></html>")
    atomic_write_text(out_dir / "report.md", "\n".join(md))
    atomic_write_text(out_dir / "report.html", "\n".join(parts))
    return {"json": out_dir / "landing.json", "markdown": out_dir / "report.md",
            "html": out_dir / "report.html", "best": best}

