"""Evaluate the engines and decision fusion on a dataset's test split.

The evaluation runs the onboard pipeline (features -> fuzzy, Bayes,
evidential -> min, max, avg, learned; :class:`landsafe.datasets.training.
OnboardPipeline`) on every test frame, then scores it against the truth.
Evaluation code may read the truth layers; the pipeline it calls never does.

Outputs in ``RESULTS/``:

* ``metrics.json``: ``{"engines": {ENGINE: {TIER: {metric: value}}}, ...}``
  with ENGINE in fuzzy, bayes, evidential, min, max, avg, learned and TIER in
  "1", "2", "3", plus sensor-fault runs, the evidential engine under failed
  sensors, sensor agreement, timings, detector quality, registration error,
  the claims of the paper checked, and the list of figures. Undefined values
  are ``null`` with the reason under ``undefined``.
* ``frames/<sample>.npz``: the per-frame score grids of every engine, the
  truth (``safe``), the ``observed`` mask and the evidential ``m_theta``.
* ``figures/*.png``.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from landsafe.datasets import metrics as M
from landsafe.datasets.io import atomic_path, atomic_write_text

__all__ = [
    "ENGINES",
    "SINGLE_ENGINES",
    "FUSIONS",
    "TIERS",
    "SENSORS",
    "FrameResult",
    "aggregate",
    "agreement_stats",
    "fault_summary",
    "evidential_fault_summary",
    "json_safe",
    "save_frame",
    "load_frame",
    "write_metrics",
]

SINGLE_ENGINES = ("fuzzy", "bayes", "evidential")
FUSIONS = ("min", "max", "avg", "learned")
ENGINES = SINGLE_ENGINES + FUSIONS
TIERS = (1, 2, 3)
SENSORS = ("radar", "camera", "lidar")
#: Engines whose score is meant as P(safe) (Eq. 13 and the stacked fusion).
PROBABILISTIC = ("bayes", "learned")


@dataclass
class FrameResult:
    """The scored output of one test frame.

    Attributes
    ----------
    sample : str
        Sample id (its folder name).
    tier : int
    scores : {engine: (ny, nx) float}
        Safety scores; NaN where the engine gave none.
    safe : (ny, nx) bool
        Ground truth (True = safe).
    observed : (ny, nx) bool
        Cells some active sensor saw (onboard notion).
    margin : int
        Lander-footprint margin in cells for site selection.
    m_theta : (ny, nx) float, optional
        Evidential ignorance m(Θ) after combination.
    sensor_scores : {sensor: (ny, nx) float}
        The evidential score from each sensor alone (NaN where it had no opinion);
        used to measure sensor agreement.
    timings : {stage: seconds}
    """

    sample: str
    tier: int
    scores: dict
    safe: np.ndarray
    observed: np.ndarray
    margin: int = 1
    m_theta: np.ndarray | None = None
    sensor_scores: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


def json_safe(obj):
    """Recursively turn numpy scalars/arrays into Python and non-finite floats into None."""
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _pool(frames: Iterable[FrameResult], engine: str, tier: int, calibrator=None):
    s_all, y_all, n_unobs, n_frames = [], [], 0, 0
    for f in frames:
        if f.tier != tier or engine not in f.scores:
            continue
        n_frames += 1
        sc = f.scores[engine]
        if calibrator is not None:
            sc = calibrator.transform(sc)
        s, y, n_ex = M.observed_cells(sc, f.safe, f.observed)
        s_all.append(s)
        y_all.append(y)
        n_unobs += n_ex
    if not s_all:
        return np.zeros(0), np.zeros(0, bool), 0, 0
    return np.concatenate(s_all), np.concatenate(y_all), n_unobs, n_frames


def _site(frames, engine, tier):
    succ, rnd, rnd_obs, none = [], [], [], 0
    for f in frames:
        if f.tier != tier or engine not in f.scores:
            continue
        elig = M.eligible_sites(f.observed, f.margin) & np.isfinite(f.scores[engine])
        if not elig.any():
            none += 1
            continue
        succ.append(M.site_success(f.scores[engine], f.safe, elig))
        rnd.append(M.random_site_success(f.safe, elig))
        rnd_obs.append(M.random_site_success(f.safe, f.observed))
    mean = lambda v: float(np.mean(v)) if v else math.nan  # noqa: E731
    return {"site_success": mean(succ), "site_success_random": mean(rnd),
            "site_success_random_observed": mean(rnd_obs), "n_site_frames": len(succ),
            "n_frames_no_site": none}


def aggregate(frames: list[FrameResult], *, calibrators: Mapping | None = None,
              engines: Iterable[str] = ENGINES, tiers: Iterable[int] = TIERS) -> dict:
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
        :func:`landsafe.datasets.metrics.score_metrics` keys plus ``site_success``,
        ``site_success_random`` (random eligible cell, expected value),
        ``n_frames``, ``n_unobserved`` and ``score_is_probability``.
    """
    calibrators = calibrators or {}
    out: dict = {}
    for engine in engines:
        out[engine] = {}
        for tier in tiers:
            s, y, n_unobs, n_frames = _pool(frames, engine, tier)
            d = M.score_metrics(s, y) if s.size else _empty_metrics()
            d.update(_site(frames, engine, tier))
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
                cs, cy, _, _ = _pool(frames, engine, tier, calibrator=cal)
                cf = [FrameResult(f.sample, f.tier, {engine: cal.transform(f.scores[engine])},
                                  f.safe, f.observed, f.margin)
                      for f in frames if f.tier == tier and engine in f.scores]
                d["calibrated"] = {
                    "brier": M.brier_score(cs, cy),
                    "ece": M.expected_calibration_error(cs, cy),
                    "false_safe_rate": M.false_safe_rate(cs, cy),
                    "site_success": _site(cf, engine, tier)["site_success"],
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
    """Evidential certainty where the sensors agree against where they disagree (per tier).

    A cell has an *agreement* verdict when at least two sensors gave it an
    opinion (a finite single-sensor evidential score away from 0.5 by more than
    0.01): they agree when all those opinions fall on the same side of 0.5.
    Certainty is ``|2 s_e - 1|`` of the combined evidential score; m(Θ) is
    reported beside it when the frames carry it.
    """
    out = {}
    for tier in tiers:
        cert = {True: [], False: []}
        theta = {True: [], False: []}
        for f in frames:
            if f.tier != tier or "evidential" not in f.scores or len(f.sensor_scores) < 2:
                continue
            stack = np.stack([np.asarray(v, float) for v in f.sensor_scores.values()])
            opinion = np.isfinite(stack) & (np.abs(stack - 0.5) > 0.01)
            n_op = opinion.sum(0)
            side = np.where(opinion, stack > 0.5, False)
            n_safe_side = side.sum(0)
            ok = (n_op >= 2) & f.observed & np.isfinite(f.scores["evidential"])
            agree = ok & ((n_safe_side == 0) | (n_safe_side == n_op))
            disagree = ok & ~agree
            c = np.abs(2 * f.scores["evidential"] - 1)
            for flag, mask in ((True, agree), (False, disagree)):
                cert[flag].append(c[mask])
                if f.m_theta is not None:
                    theta[flag].append(np.asarray(f.m_theta)[mask])
        if not cert[True] and not cert[False]:
            continue
        cat = lambda v: np.concatenate(v) if v else np.zeros(0)  # noqa: E731
        mean = lambda v: float(np.mean(v)) if v.size else math.nan  # noqa: E731
        ca, cd, ta, td = cat(cert[True]), cat(cert[False]), cat(theta[True]), cat(theta[False])
        out[str(tier)] = {"certainty_agree": mean(ca), "certainty_disagree": mean(cd),
                          "m_theta_agree": mean(ta), "m_theta_disagree": mean(td),
                          "n_agree": int(ca.size), "n_disagree": int(cd.size)}
    return out


_DELTA_KEYS = ("roc_auc", "average_precision", "false_safe_rate", "safe_area_at_99_recall",
               "brier", "ece", "site_success", "mean_score")


def fault_summary(nominal: dict, faulty: dict) -> dict:
    """Metric changes (faulty - nominal) per engine and tier for the headline metrics."""
    out = {}
    for engine, by_tier in faulty.items():
        out[engine] = {}
        for tier, d in by_tier.items():
            base = nominal.get(engine, {}).get(tier, {})
            out[engine][tier] = {
                k: (d.get(k, math.nan) - base.get(k, math.nan))
                if isinstance(d.get(k), float) and isinstance(base.get(k), float) else math.nan
                for k in _DELTA_KEYS}
            out[engine][tier]["value"] = {k: d.get(k) for k in _DELTA_KEYS}
    return out


def evidential_fault_summary(nominal: list[FrameResult], failed: list[FrameResult]) -> dict:
    """How the engines react when one sensor fails, cell by cell, per tier.

    Both lists hold the same frames in the same order. For the evidential engine:
    the mean score shift, the mean m(Θ) change and the share of the cells it
    scored safe (>= 0.5) that it now scores unsafe; for the other engines, their
    mean score shift.
    """
    by_tier: dict = defaultdict(lambda: {"ds": [], "dth": [], "flip": [], "n_safe": 0,
                                         "other": defaultdict(list)})
    for a, b in zip(nominal, failed, strict=True):
        if a.sample != b.sample:
            raise ValueError(f"frames out of order: {a.sample} vs {b.sample}")
        if "evidential" not in a.scores:
            continue
        acc = by_tier[str(a.tier)]
        keep = a.observed & np.isfinite(a.scores["evidential"]) & np.isfinite(
            b.scores["evidential"])
        sa, sb = a.scores["evidential"][keep], b.scores["evidential"][keep]
        acc["ds"].append(sb - sa)
        if a.m_theta is not None and b.m_theta is not None:
            acc["dth"].append(np.asarray(b.m_theta)[keep] - np.asarray(a.m_theta)[keep])
        acc["flip"].append((sa >= 0.5) & (sb < 0.5))
        acc["n_safe"] += int((sa >= 0.5).sum())
        for e in ("fuzzy", "bayes"):
            if e in a.scores and e in b.scores:
                k = a.observed & np.isfinite(a.scores[e]) & np.isfinite(b.scores[e])
                acc["other"][e].append(b.scores[e][k] - a.scores[e][k])
    out = {}
    for tier, acc in by_tier.items():
        cat = lambda v: np.concatenate(v) if v else np.zeros(0)  # noqa: E731
        mean = lambda v: float(np.mean(v)) if v.size else math.nan  # noqa: E731
        flips = cat(acc["flip"])
        out[tier] = {
            "mean_score_shift": mean(cat(acc["ds"])),
            "m_theta_change": mean(cat(acc["dth"])),
            "frac_safe_to_unsafe": float(flips.sum() / acc["n_safe"]) if acc["n_safe"]
            else math.nan,
            "n_cells": int(flips.size),
            "other_engines_score_shift": {e: mean(cat(v)) for e, v in acc["other"].items()},
        }
    return out


def save_frame(path: str | Path, f: FrameResult) -> None:
    """Write one frame's grids to an npz (float32 scores, bool masks), atomically."""
    arrays = {f"score_{e}": np.asarray(v, np.float32) for e, v in f.scores.items()}
    arrays.update({f"sensor_{k}": np.asarray(v, np.float32) for k, v in f.sensor_scores.items()})
    arrays["safe"] = np.asarray(f.safe, bool)
    arrays["observed"] = np.asarray(f.observed, bool)
    if f.m_theta is not None:
        arrays["m_theta"] = np.asarray(f.m_theta, np.float32)
    arrays["tier"] = np.int8(f.tier)
    arrays["margin"] = np.int16(f.margin)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **arrays)


def load_frame(path: str | Path) -> FrameResult:
    """Read a frame written by :func:`save_frame`."""
    with np.load(path, allow_pickle=False) as z:
        scores = {k[6:]: z[k] for k in z.files if k.startswith("score_")}
        sensors = {k[7:]: z[k] for k in z.files if k.startswith("sensor_")}
        return FrameResult(Path(path).stem, int(z["tier"]), scores, z["safe"], z["observed"],
                           int(z["margin"]), z["m_theta"] if "m_theta" in z.files else None,
                           sensors)


def _timing_summary(frames: list[FrameResult]) -> dict:
    acc = defaultdict(list)
    for f in frames:
        for k, v in f.timings.items():
            acc[k].append(v)
    return {k: {"median_s": float(np.median(v)), "mean_s": float(np.mean(v)), "n": len(v)}
            for k, v in acc.items()}


def write_metrics(out_dir: str | Path, metrics: dict) -> Path:
    """Write ``metrics.json`` (NaN -> null) atomically; returns its path."""
    path = Path(out_dir) / "metrics.json"
    atomic_write_text(path, json.dumps(json_safe(metrics), indent=1, allow_nan=False))
    return path

