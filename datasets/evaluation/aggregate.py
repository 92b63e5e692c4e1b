"""Metrics of many scored frames: cells pooled per engine and tier, site success, agreement.

:func:`aggregate` gives the ``engines`` table of ``metrics.json`` and
:func:`agreement_stats` its ``agreement`` section (evidential certainty against
sensor agreement, paper section 6, Fig. 5).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from landsafe.datasets.evaluation.metrics import (
    brier_score,
    eligible_sites,
    expected_calibration_error,
    false_safe_rate,
    observed_cells,
    random_site_success,
    score_metrics,
    site_success,
)
from landsafe.datasets.evaluation.results import FrameResult
from landsafe.fusion.names import SCORES, TIERS

__all__ = ["PROBABILISTIC", "aggregate", "agreement_stats", "pool_cells", "mean_or_nan",
           "concat_or_empty"]

#: Engines whose score is meant as P(safe) (Eq. 13 and the stacked fusion).
PROBABILISTIC = ("bayes", "learned")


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
