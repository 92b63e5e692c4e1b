"""Metrics of many scored frames: the headline per frame, pooled cells, site success, agreement.

:func:`headline` gives the ``headline`` table of ``metrics.json`` (the mean of
within-frame AUCs with a bootstrap interval over test terrains, and what the
issue-11 evaluation reports beside it), :func:`label_balance` the class balance
of the targets, :func:`aggregate` the pooled ``engines`` table and
:func:`agreement_stats` its ``agreement`` section (evidential certainty against
sensor agreement, paper section 6, Fig. 5).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from landsafe.datasets.evaluation.metrics import (
    MIN_CLASS_CELLS,
    brier_score,
    eligible_sites,
    expected_calibration_error,
    false_safe_rate,
    observed_cells,
    random_site_success,
    roc_auc,
    score_metrics,
    site_success,
    spearman,
    terrain_bootstrap_ci,
    true_safe_rate,
    undefined_reason,
    within_frame_aucs,
)
from landsafe.datasets.evaluation.results import FrameResult
from landsafe.datasets.evaluation.targets import AREA_UNSAFE_THRESHOLD
from landsafe.fusion.names import SCORES, TIERS
from landsafe.terrain.tables import CAUSES

__all__ = ["PROBABILISTIC", "SITE_MIN_UNSAFE_AREA", "ALTITUDE_BINS_M", "FALLBACK_THRESHOLD",
           "BOOTSTRAP", "aggregate", "headline", "label_balance", "operating_threshold",
           "altitude_bin", "agreement_stats", "pool_cells", "mean_or_nan", "concat_or_empty"]

#: Engines whose score is meant as P(safe) (Eq. 13 and the stacked fusion).
PROBABILISTIC = ("bayes", "learned", "ceiling")
#: Site success counts only frames whose observed area is at least this share unsafe.
SITE_MIN_UNSAFE_AREA = 0.2
#: Edges of the frame-altitude bins of the AUC per altitude, m (between the usual altitudes).
ALTITUDE_BINS_M = (0.0, 250.0, 600.0, 1200.0, 2000.0, 3500.0, 7000.0, math.inf)
#: Operating threshold when the model holds no val-chosen one (flagged as such).
FALLBACK_THRESHOLD = 0.5
#: The bootstrap over test terrains: resamples, interval level, seed.
BOOTSTRAP = {"n": 2000, "level": 0.95, "seed": 0, "unit": "terrain"}


def mean_or_nan(values) -> float:
    """The mean of a list or array; NaN when it is empty."""
    return float(np.mean(values)) if np.size(values) else math.nan


def concat_or_empty(arrays: list) -> np.ndarray:
    """``np.concatenate(arrays)``; an empty array when the list is empty."""
    return np.concatenate(arrays) if arrays else np.zeros(0)


def pool_cells(frames: Iterable[FrameResult], engine: str, tier: int, calibrator=None):
    """The observed cells of one engine over the frames of one tier.

    Returns
    -------
    (scores, safe, n_unobserved, n_frames) : the pooled scores and truth, how many
    cells were left out as unobserved, and how many frames contributed.
    """
    s_all, y_all, n_unobs, n_frames = [], [], 0, 0
    for f in frames:
        if f.tier != tier or engine not in f.scores:
            continue
        n_frames += 1
        sc = f.scores[engine]
        if calibrator is not None:
            sc = calibrator.transform(sc)
        s, y, n_ex = observed_cells(sc, f.safe, f.observed)
        s_all.append(s)
        y_all.append(y)
        n_unobs += n_ex
    if not s_all:
        return np.zeros(0), np.zeros(0, bool), 0, 0
    return np.concatenate(s_all), np.concatenate(y_all), n_unobs, n_frames


def _site_selection(frames, engine, tier) -> dict:
    """Site success of the best-scored eligible cell, and of random cells, over the frames."""
    succ, rnd, rnd_obs, none = [], [], [], 0
    for f in frames:
        if f.tier != tier or engine not in f.scores:
            continue
        elig = eligible_sites(f.observed, f.margin) & np.isfinite(f.scores[engine])
        if not elig.any():
            none += 1
            continue
        succ.append(site_success(f.scores[engine], f.safe, elig))
        rnd.append(random_site_success(f.safe, elig))
        rnd_obs.append(random_site_success(f.safe, f.observed))
    return {"site_success": mean_or_nan(succ), "site_success_random": mean_or_nan(rnd),
            "site_success_random_observed": mean_or_nan(rnd_obs), "n_site_frames": len(succ),
            "n_frames_no_site": none}


def aggregate(frames: list[FrameResult], *, calibrators: Mapping | None = None,
              engines: Iterable[str] = SCORES, tiers: Iterable[int] = TIERS) -> dict:
    """Metrics per engine and tier, cells pooled over the frames of that tier.

    Parameters
    ----------
    frames : list of FrameResult
    calibrators : {engine: {tier (int or str): IsotonicCalibrator}}, optional
        Fitted on the validation split; adds ``calibrated: {brier, ece,
        false_safe_rate, site_success}`` per entry.

    Returns
    -------
    dict
        ``{engine: {"1": {...}, "2": {...}, "3": {...}}}``; each entry has the
        :func:`landsafe.datasets.evaluation.metrics.score_metrics` keys plus
        ``site_success``, ``site_success_random`` (random eligible cell, expected
        value), ``n_frames``, ``n_unobserved`` and ``score_is_probability``.
    """
    calibrators = calibrators or {}
    out: dict = {}
    for engine in engines:
        out[engine] = {}
        for tier in tiers:
            s, y, n_unobs, n_frames = pool_cells(frames, engine, tier)
            d = score_metrics(s, y) if s.size else _empty_metrics()
            d.update(_site_selection(frames, engine, tier))
            if math.isnan(d["site_success"]) and n_frames:
                d["undefined"]["site_success"] = "no frame had an eligible landing site"
            d["n_frames"] = n_frames
            d["n_unobserved"] = n_unobs
            d["score_is_probability"] = engine in PROBABILISTIC
            if n_frames == 0:
                d["undefined"] = {k: f"no test frame in tier {tier}" for k in d["undefined"]}
            cal = (calibrators.get(engine) or {})
            cal = cal.get(tier, cal.get(str(tier)))
            if cal is not None and s.size:
                cs, cy, _, _ = pool_cells(frames, engine, tier, calibrator=cal)
                cf = [FrameResult(f.sample, f.tier, {engine: cal.transform(f.scores[engine])},
                                  f.safe, f.observed, f.margin)
                      for f in frames if f.tier == tier and engine in f.scores]
                d["calibrated"] = {
                    "brier": brier_score(cs, cy),
                    "ece": expected_calibration_error(cs, cy),
                    "false_safe_rate": false_safe_rate(cs, cy),
                    "site_success": _site_selection(cf, engine, tier)["site_success"],
                    "fitted_on_cells": cal.n_fit_,
                }
            else:
                d["calibrated"] = {"brier": math.nan, "ece": math.nan,
                                   "false_safe_rate": math.nan, "site_success": math.nan}
                d["undefined"]["calibrated"] = ("no calibrator fitted on the validation split "
                                                "for this engine and tier" if s.size else
                                                f"no test cells in tier {tier}")
            out[engine][str(tier)] = d
    return out


def _empty_metrics() -> dict:
    d = {k: math.nan for k in ("roc_auc", "average_precision", "false_safe_rate",
                               "true_safe_rate", "safe_area_at_99_recall", "brier", "ece",
                               "moderate_share", "contrast", "mean_score")}
    d.update(n_cells=0, n_safe=0, n_unsafe=0)
    d["undefined"] = {k: "no observed cells" for k, v in d.items() if isinstance(v, float)}
    return d


def agreement_stats(frames: list[FrameResult], *, tiers: Iterable[int] = TIERS) -> dict:
    """Evidential certainty against sensor agreement, per tier (paper section 6, Fig. 5).

    Uses the cells where at least two sensors gave a single-sensor evidential
    score (``FrameResult.sensor_scores``). Two views:

    * sides: the sensors *agree* when all their scores fall on the same side of
      0.5 (each farther than 0.01 from it), *disagree* otherwise;
      ``certainty_agree`` / ``certainty_disagree`` are the mean ``|2 s_e - 1|`` of
      the combined evidential score there (``m_theta_*`` likewise when known);
    * conflict: Dempster's conflict ``K`` of the combination (Eq. 14's
      denominator is ``1 - K``), the engine's own measure of how much the sensors
      contradict each other; ``spearman_conflict_certainty`` is its rank
      correlation with ``|2 s_e - 1|`` (negative when certainty falls as the
      sensors disagree), ``certainty_low_conflict`` / ``certainty_high_conflict``
      the mean certainty in the lowest and highest third of conflict.
    """
    from scipy.stats import spearmanr

    out = {}
    for tier in tiers:
        cert = {True: [], False: []}
        theta = {True: [], False: []}
        conflicts, certs = [], []
        for f in frames:
            if f.tier != tier or "evidential" not in f.scores or len(f.sensor_scores) < 2:
                continue
            stack = np.stack([np.asarray(v, float) for v in f.sensor_scores.values()])
            has = np.isfinite(stack)
            opinion = has & (np.abs(stack - 0.5) > 0.01)
            n_op = opinion.sum(0)
            n_safe_side = np.where(opinion, stack > 0.5, False).sum(0)
            ev = np.asarray(f.scores["evidential"], float)
            base = f.observed & np.isfinite(ev)
            c = np.abs(2 * ev - 1)
            ok = (n_op >= 2) & base
            agree = ok & ((n_safe_side == 0) | (n_safe_side == n_op))
            for flag, mask in ((True, agree), (False, ok & ~agree)):
                cert[flag].append(c[mask])
                if f.m_theta is not None:
                    theta[flag].append(np.asarray(f.m_theta)[mask])
            k = f.extra.get("conflict")
            if k is not None:
                two = (has.sum(0) >= 2) & base & np.isfinite(k)
                conflicts.append(np.asarray(k, float)[two])
                certs.append(c[two])
        ca, cd = concat_or_empty(cert[True]), concat_or_empty(cert[False])
        ta, td = concat_or_empty(theta[True]), concat_or_empty(theta[False])
        kk, ce = concat_or_empty(conflicts), concat_or_empty(certs)
        if not (ca.size or cd.size or kk.size):
            continue
        d = {"certainty_agree": mean_or_nan(ca), "certainty_disagree": mean_or_nan(cd),
             "m_theta_agree": mean_or_nan(ta), "m_theta_disagree": mean_or_nan(td),
             "n_agree": int(ca.size), "n_disagree": int(cd.size), "n_cells": int(kk.size)}
        if kk.size >= 3 and np.ptp(kk) > 0 and np.ptp(ce) > 0:
            lo, hi = np.quantile(kk, [1 / 3, 2 / 3])
            d["spearman_conflict_certainty"] = float(spearmanr(kk, ce).statistic)
            d["certainty_low_conflict"] = mean_or_nan(ce[kk <= lo])
            d["certainty_high_conflict"] = mean_or_nan(ce[kk >= hi])
            d["mean_conflict"] = mean_or_nan(kk)
            d["conflict_terciles"] = [float(lo), float(hi)]
        out[str(tier)] = d
    return out


# --------------------------------------------------------------------------- headline
def altitude_bin(altitude_m: float) -> str | None:
    """The label of the :data:`ALTITUDE_BINS_M` bin holding ``altitude_m`` (None if unknown)."""
    if not math.isfinite(altitude_m):
        return None
    e = ALTITUDE_BINS_M
    k = int(np.searchsorted(e, altitude_m, side="right")) - 1
    k = min(max(k, 0), len(e) - 2)
    return f">{e[k]:g} m" if math.isinf(e[k + 1]) else f"{e[k]:g}-{e[k + 1]:g} m"


def operating_threshold(operating_points: Mapping | None, tier, score: str):
    """``(threshold, source, val numbers)`` of a score: the model's val-chosen one, else 0.5.

    ``operating_points[tier][score] = {"threshold": t, ...}`` (tier as str or int). The
    source is ``"val"`` or ``"fallback"`` (no threshold in the model: 0.5 used).
    """
    ops = operating_points or {}
    d = (ops.get(str(tier)) or ops.get(int(tier)) or {}).get(score) or {}
    t = d.get("threshold") if isinstance(d, Mapping) else None
    if isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t):
        return float(t), "val", {k: d.get(k) for k in ("target_false_safe", "val_false_safe",
                                                       "val_safe_kept") if k in d}
    return FALLBACK_THRESHOLD, "fallback", {}


def _frame_auc_summary(pairs, terrains, *, bootstrap: Mapping | None,
                       min_class_cells: int = MIN_CLASS_CELLS) -> dict:
    """Mean of within-frame AUCs (undefined frames skipped and counted), pooled AUC, CI."""
    aucs = within_frame_aucs(pairs, min_class_cells=min_class_cells)
    ok = np.isfinite(aucs)
    d = {"auc": float(aucs[ok].mean()) if ok.any() else math.nan,
         "n_frames": int(ok.sum()), "n_frames_undefined": int((~ok).sum())}
    if bootstrap is not None:
        lo, hi = terrain_bootstrap_ci(aucs, terrains, n_boot=bootstrap["n"],
                                      level=bootstrap["level"], seed=bootstrap["seed"])
        d["auc_ci95"] = [lo, hi]
        d["n_terrains"] = len({t for t, k in zip(terrains, ok, strict=True) if k})
    s = concat_or_empty([p[0] for p in pairs])
    y = concat_or_empty([p[1] for p in pairs]).astype(bool)
    d["auc_pooled"] = roc_auc(s, y) if undefined_reason(y) is None else math.nan
    return d


def _cells(f: FrameResult, score: str, label_set: str):
    s = np.asarray(f.scores[score], float)
    return s, f.targets[label_set], f.observed & np.isfinite(s)


def _headline_entry(frames, score, tier, label_set, operating_points, bootstrap) -> dict:
    terrains = [f.terrain for f in frames]
    pairs, apairs = [], []
    cpairs, capairs = {c: [] for c in CAUSES}, {c: [] for c in CAUSES}
    n_obs = n_ass = 0
    for f in frames:
        s, t, keep = _cells(f, score, label_set)
        pairs.append((s[keep], t["safe"][keep]))
        ak = keep & t["assessable"]
        apairs.append((s[ak], t["safe"][ak]))
        n_obs += int(keep.sum())
        n_ass += int(ak.sum())
        for c in CAUSES:  # cells failing that cause against safe cells
            ck = keep & (t["causes"][c] | t["safe"])
            cpairs[c].append((s[ck], t["safe"][ck]))
            ck &= t["assessable_causes"][c]
            capairs[c].append((s[ck], t["safe"][ck]))
    d = _frame_auc_summary(pairs, terrains, bootstrap=bootstrap)
    lo = d.get("auc_ci95", [math.nan])[0]
    d["at_or_below_chance"] = bool(math.isfinite(d["auc"])
                                   and (d["auc"] <= 0.5 or (math.isfinite(lo) and lo <= 0.5)))
    d["assessable"] = {**_frame_auc_summary(apairs, terrains, bootstrap=bootstrap),
                       "coverage": n_ass / n_obs if n_obs else math.nan}
    d["by_cause"] = {}
    for c in CAUSES:  # causes are rare per frame: every frame with both classes counts
        cd = _frame_auc_summary(cpairs[c], terrains, bootstrap=None, min_class_cells=1)
        cd["n_cells"] = int(sum(int((~y).sum()) for _, y in cpairs[c]))
        ca = _frame_auc_summary(capairs[c], terrains, bootstrap=None, min_class_cells=1)
        cd["auc_assessable"], cd["auc_assessable_pooled"] = ca["auc"], ca["auc_pooled"]
        d["by_cause"][c] = cd
    bins: dict = {}
    for f, p in zip(frames, pairs, strict=True):
        b = altitude_bin(f.altitude_m)
        if b is not None:
            bins.setdefault(b, []).append(p)
    d["by_altitude"] = {b: _frame_auc_summary(ps, [""] * len(ps), bootstrap=None)
                        for b, ps in sorted(bins.items(), key=lambda kv: _bin_lo(kv[0]))}
    # operating point: the model's val-chosen threshold, cells pooled
    thr, source, val = operating_threshold(operating_points, tier, score)
    s_all = concat_or_empty([p[0] for p in pairs])
    y_all = concat_or_empty([p[1] for p in pairs]).astype(bool)
    d["operating_point"] = {
        "threshold": thr, "source": source, **val,
        "false_safe_rate": false_safe_rate(s_all, y_all, threshold=thr) if s_all.size
        else math.nan,
        "safe_kept": true_safe_rate(s_all, y_all, threshold=thr) if s_all.size else math.nan,
        "n_unsafe": int((~y_all).sum()), "n_safe": int(y_all.sum())}
    s_a = concat_or_empty([p[0] for p in apairs])
    y_a = concat_or_empty([p[1] for p in apairs]).astype(bool)
    d["assessable"]["operating_point"] = {
        "threshold": thr,
        "false_safe_rate": false_safe_rate(s_a, y_a, threshold=thr) if s_a.size else math.nan,
        "safe_kept": true_safe_rate(s_a, y_a, threshold=thr) if s_a.size else math.nan,
        "n_unsafe": int((~y_a).sum()), "n_safe": int(y_a.sum())}
    d["site"] = _hazardous_site_success(frames, score, label_set)
    area = [f for f in frames if not f.targets[label_set]["binary"]]
    if area:
        fs_pairs = []
        for f in area:
            s, t, keep = _cells(f, score, label_set)
            fs_pairs.append((s[keep], t["safe_fraction"][keep]))
        rhos = np.array([spearman(a, b) for a, b in fs_pairs])
        ok = np.isfinite(rhos)
        d["area"] = {
            "spearman_safe_fraction": spearman(concat_or_empty([a for a, _ in fs_pairs]),
                                               concat_or_empty([b for _, b in fs_pairs])),
            "spearman_frame_mean": float(rhos[ok].mean()) if ok.any() else math.nan,
            "n_frames": int(ok.sum()), "unsafe_threshold": AREA_UNSAFE_THRESHOLD}
    return d


def _bin_lo(label: str) -> float:
    return float(label.lstrip(">").split("-")[0].split(" ")[0])


def _hazardous_site_success(frames, score, label_set) -> dict:
    """Best-scored eligible cell truly safe, only on frames with >= 20 % unsafe area."""
    succ, rnd, excluded, none = [], [], 0, 0
    for f in frames:
        s, t, keep = _cells(f, score, label_set)
        if not keep.any() or np.mean(1.0 - t["safe_fraction"][keep]) < SITE_MIN_UNSAFE_AREA:
            excluded += 1
            continue
        elig = eligible_sites(f.observed, f.margin) & np.isfinite(s)
        if not elig.any():
            none += 1
            continue
        succ.append(site_success(s, t["safe"], elig))
        rnd.append(random_site_success(t["safe"], elig))
    return {"success": mean_or_nan(succ), "random": mean_or_nan(rnd), "n_frames": len(succ),
            "n_frames_excluded": excluded, "n_frames_no_site": none,
            "min_unsafe_area": SITE_MIN_UNSAFE_AREA}


def headline(frames: list[FrameResult], *, label_set: str = "pose",
             scores: Iterable[str] | None = None, operating_points: Mapping | None = None,
             tiers: Iterable[int] = TIERS, bootstrap: Mapping | None = None) -> dict:
    """The headline metrics per tier and score, frames scored one by one.

    Parameters
    ----------
    frames : list of FrameResult
        With ``targets[label_set]`` (:func:`~landsafe.datasets.evaluation.results.
        label_targets`); frames without it are skipped.
    label_set : "pose" or "terrain"
    scores : score names (default: those of :data:`SCORES` that the frames carry, then
        any others they carry)
    operating_points : the model's ``operating_points`` ({tier: {score: {"threshold"}}})
    bootstrap : {"n", "level", "seed"} (default :data:`BOOTSTRAP`)

    Returns
    -------
    dict
        ``{tier: {score: entry}}`` (tiers without frames left out). Each entry:
        ``auc`` (mean of within-frame ROC-AUCs, unsafe positive), ``auc_ci95``
        (bootstrap over terrains), ``n_frames`` / ``n_frames_undefined`` (frames
        with one class only, skipped), ``n_terrains``, ``auc_pooled``,
        ``at_or_below_chance`` (the mean or the interval's low end <= 0.5),
        ``assessable`` (the same on assessable cells, plus ``coverage``: share of
        observed cells that are assessable), ``by_cause`` (cells failing a cause
        vs safe cells; ``auc_assessable`` on the cells assessable for that cause),
        ``by_altitude`` (frame-altitude bins), ``operating_point``
        (threshold, its ``source``, false-safe rate and safe area kept, cells
        pooled), ``site`` (success on frames with >= 20 % unsafe area) and, where
        cells are larger than a footprint, ``area`` (Spearman of the score with the
        safe-area fraction).
    """
    bootstrap = {**BOOTSTRAP, **(bootstrap or {})}
    frames = [f for f in frames if label_set in f.targets]
    if scores is None:
        have = list(dict.fromkeys(k for f in frames for k in f.scores))
        scores = [e for e in SCORES if e in have] + [e for e in have if e not in SCORES]
    out: dict = {}
    for tier in tiers:
        tf = [f for f in frames if f.tier == tier]
        if not tf:
            continue
        out[str(tier)] = {
            e: _headline_entry([f for f in tf if e in f.scores], e, tier, label_set,
                               operating_points, bootstrap)
            for e in scores if any(e in f.scores for f in tf)}
    return out


def label_balance(frames: list[FrameResult], *, label_set: str = "pose",
                  tiers: Iterable[int] = TIERS,
                  thresholds=(0.0, 0.05, 0.1, 0.2, 0.3, 0.5)) -> dict:
    """Class balance of the targets per tier (observed cells), so the threshold is visible.

    Returns ``{tier: {binary, n_cells, unsafe_share, assessable_coverage,
    area_unsafe_threshold, unsafe_share_at: {t: share of cells with unsafe fraction > t}}}``.
    """
    out = {}
    for tier in tiers:
        tf = [f for f in frames if f.tier == tier and label_set in f.targets]
        if not tf:
            continue
        safe = concat_or_empty([f.targets[label_set]["safe"][f.observed] for f in tf])
        uf = 1.0 - concat_or_empty([f.targets[label_set]["safe_fraction"][f.observed]
                                    for f in tf])
        ass = concat_or_empty([f.targets[label_set]["assessable"][f.observed] for f in tf])
        out[str(tier)] = {
            "binary": all(f.targets[label_set]["binary"] for f in tf),
            "n_cells": int(safe.size),
            "unsafe_share": float(np.mean(~safe.astype(bool))) if safe.size else math.nan,
            "assessable_coverage": float(np.mean(ass)) if ass.size else math.nan,
            "area_unsafe_threshold": AREA_UNSAFE_THRESHOLD,
            "unsafe_share_at": {f"{t:g}": float(np.mean(uf > t + 1e-12)) if uf.size
                                else math.nan for t in thresholds}}
    return out
