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

import dataclasses
import json
import math
import time
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from landsafe.datasets import metrics as M
from landsafe.datasets.io import atomic_path, atomic_write_text, json_safe
from landsafe.datasets.metrics import ENGINES, FUSIONS, SENSORS, SINGLE_ENGINES, TIERS
from landsafe.terrain.config import LandsafeError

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
    "perturb_observation",
    "grid_geometry",
    "registration_error",
    "evaluate",
]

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
    extra : {name: (ny, nx) float}
        Further layers of fault runs (``evidential_absent``: the evidential score
        with the failed sensor left out of the frame's active sensors).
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
    extra: dict = field(default_factory=dict)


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
        cat = lambda v: np.concatenate(v) if v else np.zeros(0)  # noqa: E731
        mean = lambda v: float(np.mean(v)) if v.size else math.nan  # noqa: E731
        ca, cd, ta, td = cat(cert[True]), cat(cert[False]), cat(theta[True]), cat(theta[False])
        kk, ce = cat(conflicts), cat(certs)
        if not (ca.size or cd.size or kk.size):
            continue
        d = {"certainty_agree": mean(ca), "certainty_disagree": mean(cd),
             "m_theta_agree": mean(ta), "m_theta_disagree": mean(td),
             "n_agree": int(ca.size), "n_disagree": int(cd.size), "n_cells": int(kk.size)}
        if kk.size >= 3 and np.ptp(kk) > 0 and np.ptp(ce) > 0:
            lo, hi = np.quantile(kk, [1 / 3, 2 / 3])
            d["spearman_conflict_certainty"] = float(spearmanr(kk, ce).statistic)
            d["certainty_low_conflict"] = mean(ce[kk <= lo])
            d["certainty_high_conflict"] = mean(ce[kk >= hi])
            d["mean_conflict"] = mean(kk)
            d["conflict_terciles"] = [float(lo), float(hi)]
        out[str(tier)] = d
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


def evidential_fault_summary(nominal: list[FrameResult], faulty: list[FrameResult]) -> dict:
    """How the engines react when one sensor fails or degrades, cell by cell, per tier.

    Both lists hold the same frames in the same order. Per tier: the evidential
    engine's mean score shift, mean m(Θ) change and the share of the cells it
    scored safe (>= 0.5) that it now scores unsafe; where the fault run carries
    ``extra["evidential_absent"]``, the largest difference between the faulty
    score and the score with the sensor left out (0 = the failure is treated
    exactly as "no information"); the same shift and flip share for fuzzy and Bayes.
    """
    engines = ("evidential", "fuzzy", "bayes")
    by_tier: dict = defaultdict(lambda: {"ds": defaultdict(list), "flip": defaultdict(list),
                                         "n_safe": defaultdict(int), "dth": [], "absent": []})
    for a, b in zip(nominal, faulty, strict=True):
        if a.sample != b.sample:
            raise ValueError(f"frames out of order: {a.sample} vs {b.sample}")
        if "evidential" not in a.scores:
            continue
        acc = by_tier[str(a.tier)]
        for e in engines:
            if e not in a.scores or e not in b.scores:
                continue
            keep = a.observed & np.isfinite(a.scores[e]) & np.isfinite(b.scores[e])
            sa, sb = a.scores[e][keep], b.scores[e][keep]
            acc["ds"][e].append(sb - sa)
            acc["flip"][e].append((sa >= 0.5) & (sb < 0.5))
            acc["n_safe"][e] += int((sa >= 0.5).sum())
            if e == "evidential":
                if a.m_theta is not None and b.m_theta is not None:
                    acc["dth"].append(np.asarray(b.m_theta)[keep] - np.asarray(a.m_theta)[keep])
                absent = b.extra.get("evidential_absent")
                if absent is not None:
                    k2 = a.observed & np.isfinite(b.scores[e]) & np.isfinite(absent)
                    acc["absent"].append(np.abs(b.scores[e][k2] - np.asarray(absent)[k2]))
    out = {}
    cat = lambda v: np.concatenate(v) if v else np.zeros(0)  # noqa: E731
    mean = lambda v: float(np.mean(v)) if v.size else math.nan  # noqa: E731
    for tier, acc in by_tier.items():
        flip = {e: (float(cat(acc["flip"][e]).sum() / acc["n_safe"][e]) if acc["n_safe"][e]
                    else math.nan) for e in acc["flip"]}
        absent = cat(acc["absent"])
        out[tier] = {
            "mean_score_shift": mean(cat(acc["ds"]["evidential"])),
            "m_theta_change": mean(cat(acc["dth"])),
            "frac_safe_to_unsafe": flip.get("evidential", math.nan),
            "max_abs_diff_vs_sensor_absent": float(absent.max()) if absent.size else math.nan,
            "n_cells": int(cat(acc["ds"]["evidential"]).size),
            "other_engines_score_shift": {e: mean(cat(acc["ds"][e])) for e in ("fuzzy", "bayes")
                                          if e in acc["ds"]},
            "other_engines_frac_safe_to_unsafe": {e: flip[e] for e in ("fuzzy", "bayes")
                                                  if e in flip},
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
    for k, v in f.extra.items():
        arrays[f"extra_{k}"] = np.asarray(v, np.float32)
    arrays["tier"] = np.int8(f.tier)
    arrays["margin"] = np.int16(f.margin)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **arrays)


def load_frame(path: str | Path) -> FrameResult:
    """Read a frame written by :func:`save_frame`."""
    with np.load(path, allow_pickle=False) as z:
        scores = {k[6:]: z[k] for k in z.files if k.startswith("score_")}
        sensors = {k[7:]: z[k] for k in z.files if k.startswith("sensor_")}
        extra = {k[6:]: z[k] for k in z.files if k.startswith("extra_")}
        return FrameResult(Path(path).stem, int(z["tier"]), scores, z["safe"], z["observed"],
                           int(z["margin"]), z["m_theta"] if "m_theta" in z.files else None,
                           sensors, extra=extra)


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



# --------------------------------------------------------------------------- sensor faults
#: Observation attributes of each sensor (the arrays a fault acts on).
SENSOR_ARRAYS = {"radar": ("radar_range",), "camera": ("camera",),
                 "lidar": ("lidar_range", "lidar_intensity")}
DEGRADE_NOISE_FACTOR = 5.0
DEGRADE_DROPOUT = 0.2


def noise_sigma(a: np.ndarray) -> float:
    """Robust white-noise level of a 2-D array from its second differences along rows.

    ``d = x[i, j-1] - 2 x[i, j] + x[i, j+1]`` has variance ``6 sigma^2`` for white
    noise; sigma = 1.4826 MAD(d) / sqrt(6). Smooth signal (terrain) adds little.
    """
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] < 3:
        return 0.0
    d = a[:, :-2] - 2 * a[:, 1:-1] + a[:, 2:]
    d = d[np.isfinite(d)]
    if d.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(6.0))


def perturb_observation(obs, sensor: str, mode: str, rng: np.random.Generator):
    """A copy of ``obs`` with ``sensor`` failed or degraded (the onboard meta unchanged).

    * ``failed``: every array of the sensor is NaN (the sensor is on but returns
      nothing, so the frame meta still lists it as active).
    * ``degraded``: white Gaussian noise added so the total noise is
      ``DEGRADE_NOISE_FACTOR`` (5) times the sensor's own level
      (std ``sqrt(5^2 - 1) sigma``, sigma from :func:`noise_sigma` of the frame) and
      ``DEGRADE_DROPOUT`` (20 %) of its pixels set to NaN.

    The camera's raw counts are dropped (None) in both modes so that the float
    image is the camera data.

    Returns
    -------
    (observation, info) : info records the sigma and dropout used per array.
    """
    if sensor not in SENSOR_ARRAYS:
        raise ValueError(f"sensor = {sensor!r}: expected one of {', '.join(SENSOR_ARRAYS)}")
    if mode not in ("failed", "degraded"):
        raise ValueError(f"mode = {mode!r}: expected failed or degraded")
    changes, info = {}, {}
    drop = None
    for attr in SENSOR_ARRAYS[sensor]:
        a = getattr(obs, attr, None)
        if a is None:
            continue
        a = np.asarray(a, dtype=np.float32)
        if mode == "failed":
            changes[attr] = np.full(a.shape, np.nan, np.float32)
            continue
        sigma = noise_sigma(a)
        extra = math.sqrt(DEGRADE_NOISE_FACTOR**2 - 1.0) * sigma
        b = a + rng.normal(0.0, extra, a.shape).astype(np.float32) if extra > 0 else a.copy()
        if attr == "camera":
            b = np.clip(b, 0, None)
        if drop is None or drop.shape != a.shape:  # the same pixels drop in every array
            drop = rng.random(a.shape) < DEGRADE_DROPOUT
        b[drop] = np.nan
        changes[attr] = b.astype(np.float32)
        info[attr] = {"sigma": sigma, "added_sigma": extra, "dropout": float(drop.mean())}
    if sensor == "camera" and hasattr(obs, "camera_counts"):
        changes["camera_counts"] = None
    if dataclasses.is_dataclass(obs) and not isinstance(obs, type):
        return dataclasses.replace(obs, **changes), info
    import copy

    new = copy.copy(obs)
    for k, v in changes.items():
        setattr(new, k, v)
    return new, info


# --------------------------------------------------------------------------- helpers
def grid_geometry(grid) -> tuple[float, float, float, int, int]:
    """``(x0, y0, cell, nx, ny)`` of a SafetyGrid or its dict."""
    g = grid if isinstance(grid, Mapping) else vars(grid) if hasattr(grid, "__dict__") else {}
    get = (lambda k: g[k]) if g else (lambda k: getattr(grid, k))
    return float(get("x0")), float(get("y0")), float(get("cell")), int(get("nx")), int(get("ny"))


def _extent(grid):
    x0, y0, cell, nx, ny = grid_geometry(grid)
    return (x0, x0 + nx * cell, y0, y0 + ny * cell)


def _truth_points(truth, sensor):
    if not isinstance(truth, Mapping):
        return None
    if truth.get(f"{sensor}_points") is not None:
        return np.asarray(truth[f"{sensor}_points"], dtype=float)
    t = truth.get(sensor)
    if not isinstance(t, Mapping):
        return None
    for key in ("points", "xyz", "true_xyz"):
        if t.get(key) is not None:
            return np.asarray(t[key], dtype=float)
    return None


def registration_error(obs, meta: Mapping, truth: Mapping) -> dict:
    """Ground error of registering each sensor's pixels with the navigation pose.

    Radar and lidar pixels are placed at their measured range along their ray
    from ``meta["nav_pose"]`` (what the onboard registration does); camera pixels
    where their navigation ray meets the horizontal plane through the pixel's true
    ground point (the best surface the onboard estimate could give), so the
    camera number is the part of the error due to the pose alone. The error is
    the horizontal distance to the true point (metres).

    Returns
    -------
    {sensor: {"median_m", "p95_m", "n"}} for sensors with truth points.
    """
    from landsafe.render.geometry import pixel_directions, rays_world

    pose = np.asarray(meta["nav_pose"], dtype=float)
    out = {}
    for sensor, attr in (("radar", "radar_range"), ("lidar", "lidar_range"),
                         ("camera", "camera")):
        true = _truth_points(truth, sensor)
        spec = (meta.get("sensors") or {}).get(sensor) or {}
        arr = getattr(obs, attr, None)
        if true is None or arr is None or "fov_deg" not in spec:
            continue
        shape = np.shape(arr)
        if true.shape[:2] != shape:
            continue
        o, d = rays_world(pose, pixel_directions(shape, float(spec["fov_deg"])))
        if sensor == "camera":
            with np.errstate(invalid="ignore", divide="ignore"):
                t = (true[..., 2] - o[2]) / d[..., 2]
            valid = np.isfinite(np.asarray(arr, float)) & np.isfinite(t)
        else:
            t = np.asarray(arr, dtype=float)
            valid = np.isfinite(t)
        valid &= np.isfinite(true).all(axis=-1)
        if not valid.any():
            continue
        p = o + t[..., None] * d
        err = np.hypot(*(p[..., :2] - true[..., :2])[valid].T)
        out[sensor] = {"median_m": float(np.median(err)),
                       "p95_m": float(np.percentile(err, 95)), "n": int(err.size)}
    return out


def _detector_quality(sample, detections: Mapping, meta: Mapping, catalogue,
                      terrain) -> dict | None:
    """Crater (tier 2) and rock (tier 3) detector scores of one frame against the catalogue.

    Uses :mod:`landsafe.fusion.detector_quality` with the frame's true pose
    (``sample.truth["pose"]``) and, for craters, the true terrain height as ground.
    """
    from landsafe.fusion import detector_quality as dq

    cam = (meta.get("sensors") or {}).get("camera") or {}
    if catalogue is None or "camera" not in meta.get("active", ()) or "fov_deg" not in cam:
        return None
    pose = np.asarray(sample.truth["pose"], dtype=float)
    shape = tuple(int(v) for v in cam["shape"])
    out = {}
    tier = int(meta["tier"])
    try:
        if tier == 2:
            ground = terrain.height if terrain is not None else None
            out["craters"] = dq.score_craters(detections.get("craters", []), catalogue.craters,
                                              pose=pose, shape=shape, fov_deg=cam["fov_deg"],
                                              ground=ground)
        elif tier == 3:
            out["rocks"] = dq.score_rocks(detections.get("rocks", []), catalogue.rocks,
                                          pose=pose, shape=shape, fov_deg=cam["fov_deg"])
    except Exception as exc:  # reported, not fatal
        return {"error": f"{type(exc).__name__}: {exc}"}
    return out


_COUNT_KEYS = ("n_true", "n_detected", "n_matched")


def _nanmean(v) -> float:
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan


def _merge_detector(acc: dict, q: Mapping | None, tier: int) -> None:
    if not q or "error" in q:
        if q:
            acc.setdefault("errors", []).append(q["error"])
        return
    for det, vals in q.items():
        if not isinstance(vals, Mapping):
            continue
        d = acc.setdefault(det, {}).setdefault(str(tier), defaultdict(list))
        for k, v in vals.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                d[k].append(float(v))
            elif k in ("recall_by_bin", "n_by_bin", "bins"):
                d[k].append(np.asarray(v, dtype=float))


def _summarise_detector(acc: dict) -> dict:
    """Counts summed over frames; recall = matched / true, precision = matched / detected
    when the counts are there; other numbers are means over frames."""
    out = {}
    for det, by_tier in acc.items():
        if det == "errors":
            out["errors"] = sorted(set(by_tier))[:5]
            continue
        out[det] = {}
        for tier, vals in by_tier.items():
            d = {k: float(np.nansum(v)) if k in _COUNT_KEYS else _nanmean(v)
                 for k, v in vals.items() if k not in ("recall_by_bin", "n_by_bin", "bins")}
            if d.get("n_true") and "n_matched" in d:
                d["recall"] = d["n_matched"] / d["n_true"]
            if d.get("n_detected") and "n_matched" in d:
                d["precision"] = d["n_matched"] / d["n_detected"]
            if vals.get("n_by_bin"):
                n = np.sum(vals["n_by_bin"], axis=0)
                hit = np.nansum(np.asarray(vals["recall_by_bin"]) * np.asarray(vals["n_by_bin"]),
                                axis=0)
                d["bins_m"] = np.asarray(vals["bins"][0]).tolist()
                d["recall_by_bin"] = np.where(n > 0, hit / np.maximum(n, 1), np.nan).tolist()
                d["n_by_bin"] = n.tolist()
            d["n_frames"] = max(len(v) for v in vals.values())
            out[det][tier] = d
    return out


def _balance(f: FrameResult) -> float:
    y = f.safe[f.observed]
    return float(min(y.mean(), 1 - y.mean())) if y.size else 0.0


def _representatives(frames: list[FrameResult], groups: Mapping[str, str]) -> dict:
    """One frame per tier, all from the descent that covers the most tiers best."""
    by_group: dict = defaultdict(lambda: defaultdict(list))
    for f in frames:
        by_group[groups.get(f.sample, "")][f.tier].append(f)
    best_group = max(by_group, key=lambda g: (len(by_group[g]), sum(
        max(_balance(f) for f in fs) for fs in by_group[g].values())))
    reps = {t: max(fs, key=_balance) for t, fs in by_group[best_group].items()}
    for tier in TIERS:  # tiers the chosen descent lacks: the best frame from anywhere
        cands = [f for f in frames if f.tier == tier]
        if tier not in reps and cands:
            reps[tier] = max(cands, key=_balance)
    return dict(sorted(reps.items()))


def _terrain_of(sample):
    """Rebuild the procedural terrain of a sample from its recorded spec and seed."""
    try:
        from landsafe.terrain import Terrain, TerrainSpec

        spec = sample.meta.get("terrain_spec")
        seed = sample.meta["seeds"]["terrain"]["seed"]
        if not spec:
            return None
        mk = getattr(TerrainSpec, "from_mapping", None)
        ts = mk(spec) if mk else TerrainSpec(**spec)
        return Terrain(ts, seed=seed)
    except Exception:
        return None


def _catalogue_of(ds, sample):
    """The terrain's hazard catalogue (landsafe.terrain.Catalogue), or None."""
    try:
        from landsafe.terrain import Catalogue

        return Catalogue.from_dict(ds.catalogue(sample.terrain))
    except Exception:
        return None


def _heights(terrain, extent, n: int = 129) -> np.ndarray:
    x0, x1, y0, y1 = extent
    X, Y = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    return np.asarray(terrain.height(X, Y), dtype=float)


def _sun_dir(meta) -> np.ndarray:
    sun = meta.get("sun") or {}
    if sun.get("direction") is not None:
        return np.asarray(sun["direction"], float)
    el, az = math.radians(sun.get("elevation_deg", 30)), math.radians(sun.get("azimuth_deg", 135))
    return np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])


def _make_figures(out_dir: Path, frames, reps, samples, features, progress) -> tuple[dict, dict]:
    from landsafe.datasets import figures as Fg

    figdir = out_dir / "figures"
    figs, caps = {}, {}
    n_steps = len(reps) + 1 + len(SINGLE_ENGINES) + 1 + 3
    task = progress.add_task("figures", total=n_steps)
    views, terrain_img = {}, None
    terrains = {}
    for tier, f in reps.items():
        s = samples[f.sample]
        terrain = terrains.setdefault(s.meta.get("terrain"), _terrain_of(s))
        if terrain is not None:
            ext = _extent(s.grid)
            try:
                views[tier] = Fg.render_terrain_view(_heights(terrain, ext), ext,
                                                     _sun_dir(s.observation.meta))
            except Exception:  # a figure without relief is still a figure
                views[tier] = None
        progress.advance(task)
    # Figure 1: terrain + features per tier
    tiers = {}
    for tier, f in reps.items():
        s = samples[f.sample]
        tiers[tier] = {"features": features.get(f.sample, {}), "extent": _extent(s.grid)}
    big = max(reps.values(), key=lambda f: _extent(samples[f.sample].grid)[1]
              - _extent(samples[f.sample].grid)[0])
    bs = samples[big.sample]
    terrain = terrains.get(bs.meta.get("terrain"))
    if terrain is not None:
        ext = _extent(bs.grid)
        try:
            nadir = Fg.render_terrain_view(_heights(terrain, ext, 193), ext,
                                           _sun_dir(bs.observation.meta), view="nadir",
                                           size=(360, 360))
            terrain_img = np.clip(0.15 + 0.85 * nadir.shade, 0, 1)
        except Exception:
            terrain_img = None
    if terrain_img is None:
        terrain_img = np.zeros((2, 2))
        ext = _extent(bs.grid)
    catalogue = []
    try:
        from landsafe.datasets.reader import open_dataset

        cat = open_dataset(bs.root).catalogue(bs.terrain)
        lander = bs.meta.get("lander") or {}
        # the hazards the lander cares about: deep craters, tall rocks
        for h in cat.get("craters", []):
            if h.get("depth", 1.0) > lander.get("min_crater_depth_m", 0.0):
                catalogue.append({"x": h["x"], "y": h["y"], "diameter": h["diameter"],
                                  "kind": "crater"})
        for h in cat.get("rocks", []):
            if h.get("height", 1.0) > lander.get("max_rock_height_m", 0.0):
                catalogue.append({"x": h["x"], "y": h["y"], "diameter": h["diameter"],
                                  "kind": "rock"})
    except Exception:
        catalogue = []
    figs["figure1_features"] = Fg.figure_features(
        figdir / "figure1_features.png", terrain_image=terrain_img, terrain_extent=ext,
        tiers=tiers, catalogue=catalogue)
    caps["figure1_features"] = ("Figure 1 style: the terrain (Mitsuba render of the tier-1 "
                                "window, boxes = each tier's safety grid) and the features "
                                "extracted at each tier, registered on the terrain frame; red "
                                "circles = catalogued craters and rocks.")
    progress.advance(task)
    for k, engine in enumerate(SINGLE_ENGINES, start=3):
        panels = {t: {"scores": f.scores[engine], "safe": f.safe, "observed": f.observed,
                      "view": views.get(t), "extent": _extent(samples[f.sample].grid),
                      "label": f"{f.sample}"} for t, f in reps.items()}
        name = f"figure{k}_{engine}"
        figs[name] = Fg.figure_engine_maps(figdir / f"{name}.png", engine=engine, panels=panels)
        caps[name] = (f"Figure {k} style: {engine} safety per tier draped over the terrain "
                      "rendered in Mitsuba (red highly unsafe, orange moderately unsafe, "
                      "yellow moderately safe, green highly safe), ground truth below.")
        progress.advance(task)
    t6 = 1 if 1 in reps else min(reps)
    f6 = reps[t6]
    figs["figure6_decision_fusion"] = Fg.figure_decision_fusion(
        figdir / "figure6_decision_fusion.png", scores=f6.scores, safe=f6.safe,
        observed=f6.observed, view=views.get(t6), extent=_extent(samples[f6.sample].grid),
        label=f"(tier {t6}, {f6.sample})")
    caps["figure6_decision_fusion"] = (f"Figure 6 style: min, max, average and learned "
                                       f"decision fusion for one tier-{t6} frame.")
    progress.advance(task)
    cells = {}
    for tier in TIERS:
        fr = [f for f in frames if f.tier == tier]
        if not fr:
            continue
        cells[str(tier)] = {}
        for e in ENGINES:
            s, y, _, _ = _pool(fr, e, tier)
            if s.size:
                cells[str(tier)][e] = (s, y)
    for name, fn, cap in (
            ("roc", Fg.figure_roc, "ROC curves per tier, unsafe cells as positives (AUC in "
             "the legend)."),
            ("reliability", Fg.figure_reliability, "Reliability diagrams of the raw scores "
             "(fuzzy and evidential scores are not probabilities)."),
            ("histograms", Fg.figure_histograms, "Score histograms per engine and tier, "
             "cells coloured by ground truth; moderate share = cells in 0.25-0.75.")):
        figs[name] = fn(figdir / f"{name}.png", cells=cells)
        caps[name] = cap
        progress.advance(task)
    return {k: str(Path(p).relative_to(out_dir)) for k, p in figs.items()}, caps


def _frame_result(sample, out, margin, *, sensor_scores=None) -> FrameResult:
    from landsafe.datasets.training import _safe_mask

    extra = {"conflict": out.layers["conflict"]} if "conflict" in out.layers else {}
    return FrameResult(sample.id, out.tier, out.scores, _safe_mask(sample.labels),
                       out.observed, margin, out.layers.get("m_theta"),
                       sensor_scores or {}, dict(out.timings), extra)


def evaluate(dataset_dir: str | Path, model_path: str | Path, out_dir: str | Path, *,
             faults: bool = True, figures: bool = True, split: str = "test",
             progress: bool = True, seed: int = 0) -> dict:
    """Run the onboard pipeline on every frame of ``split`` and score it.

    Parameters
    ----------
    dataset_dir : path
    model_path : path
        Model JSON from :func:`landsafe.datasets.training.train`.
    out_dir : path
        Results folder (created): metrics.json, frames/*.npz, figures/*.png.
    faults : bool
        Also run the split with each sensor failed and degraded.
    figures : bool
    seed : int
        Seed of the degradation noise.

    Returns
    -------
    dict with ``metrics`` and ``lines`` (a printable summary).
    """
    from landsafe.datasets.report import check_claims
    from landsafe.datasets.training import (
        OnboardPipeline,
        _open,
        frame_inputs,
        load_calibrators,
        load_model,
        progress_bar,
    )

    out_dir = Path(out_dir)
    ds = _open(dataset_dir)
    samples = list(ds.split(split))
    if not samples:
        raise LandsafeError(f"{dataset_dir}: the {split} split is empty; nothing to evaluate")
    model = load_model(model_path)
    pipeline = OnboardPipeline.from_model(model)
    calibrators = load_calibrators(model)
    by_id = {s.id: s for s in samples}
    groups = {s.id: f"{s.meta.get('terrain')}/{s.meta.get('descent')}" for s in samples}
    nominal, features_of, det_acc, reg = [], {}, {}, defaultdict(lambda: defaultdict(list))
    rng = np.random.default_rng(seed)
    fault_frames: dict = {}
    fault_info: dict = defaultdict(list)
    terrains: dict = {}
    catalogues: dict = {}
    with progress_bar(progress) as bar:
        task = bar.add_task(f"{split}: onboard pipeline", total=len(samples))
        for s in samples:
            obs, meta, grid, lander = frame_inputs(s)
            out = pipeline.run(obs, meta, grid, lander)
            t = time.perf_counter()
            ctx = pipeline.context(meta, out.aux, lander)
            sens = pipeline.sensor_scores(out.features, ctx)
            out.timings["agreement_eval"] = time.perf_counter() - t
            margin = _margin(lander, grid)
            f = _frame_result(s, out, margin, sensor_scores=sens)
            nominal.append(f)
            features_of[s.id] = out.features
            save_frame(out_dir / "frames" / f"{s.id}.npz", f)
            terrain = terrains.setdefault(s.meta.get("terrain"), _terrain_of(s))
            cat = catalogues.setdefault(s.meta.get("terrain"), _catalogue_of(ds, s))
            _merge_detector(det_acc, _detector_quality(s, out.detections, meta, cat, terrain),
                            f.tier)
            try:
                for sensor, r in registration_error(obs, meta, s.truth).items():
                    for k in ("median_m", "p95_m"):
                        reg[sensor][k].append(r[k])
                    reg[sensor]["cell_m"].append(grid_geometry(grid)[2])
            except Exception as exc:
                reg["errors"]["message"].append(f"{type(exc).__name__}: {exc}")
            bar.advance(task)
        if faults:
            for sensor in SENSORS:
                for mode in ("failed", "degraded"):
                    key = f"{sensor}_{mode}"
                    task = bar.add_task(f"{split}: {sensor} {mode}", total=len(samples))
                    frs = []
                    for s, nom in zip(samples, nominal, strict=True):
                        obs, meta, grid, lander = frame_inputs(s)
                        if sensor not in meta.get("active", SENSORS):
                            frs.append(nom)  # the sensor is off in this tier anyway
                        else:
                            bad, info = perturb_observation(obs, sensor, mode, rng)
                            fault_info[key].append(info)
                            out = pipeline.run(bad, meta, grid, lander)
                            fr = _frame_result(s, out, nom.margin)
                            if mode == "failed":
                                ctx = pipeline.context(
                                    {**meta, "active": [a for a in meta.get("active", SENSORS)
                                                        if a != sensor]}, out.aux, lander)
                                fr.extra["evidential_absent"] = np.where(
                                    out.observed, pipeline.evidential.assess(out.features, ctx),
                                    np.nan)
                            frs.append(fr)
                        bar.advance(task)
                    fault_frames[key] = frs
    engines_metrics = aggregate(nominal, calibrators=calibrators)
    metrics: dict = {
        "schema": "landsafe.metrics", "schema_version": 1,
        "dataset": {"path": str(Path(dataset_dir).resolve()), "split": split,
                    "name": _recipe_name(ds),
                    "frames_per_tier": {str(t): sum(f.tier == t for f in nominal)
                                        for t in TIERS}},
        "model": {"path": str(Path(model_path).resolve()),
                  "provenance": model.get("provenance", {})},
        "engines": engines_metrics,
        "agreement": agreement_stats(nominal),
        "timings": _timing_summary(nominal),
    }
    if faults:
        metrics["faults"] = {
            key: {"description": _fault_text(key), "noise": _fault_noise(fault_info[key]),
                  "delta": fault_summary(engines_metrics, aggregate(frs))}
            for key, frs in fault_frames.items()}
        for mode in ("failed", "degraded"):
            metrics[f"evidential_{'fault' if mode == 'failed' else 'degraded'}"] = {
                sensor: {t: v for t, v in evidential_fault_summary(
                    nominal, fault_frames[f"{sensor}_{mode}"]).items()
                    if any(s.tier == int(t) and sensor in frame_inputs(s)[1].get("active", ())
                           for s in samples)}
                for sensor in SENSORS}
    metrics["detectors"] = _summarise_detector(det_acc)
    metrics["registration"] = {
        sensor: {"median_m": float(np.median(v["median_m"])), "p95_m": float(np.median(
            v["p95_m"])), "median_cells": float(np.median(np.asarray(v["median_m"])
                                                          / np.asarray(v["cell_m"]))),
                 "n_frames": len(v["median_m"])}
        for sensor, v in reg.items() if sensor != "errors"}
    if reg.get("errors"):
        metrics["registration"]["errors"] = sorted(set(reg["errors"]["message"]))[:5]
    if figures:
        reps = _representatives(nominal, groups)
        with progress_bar(progress) as bar:
            metrics["figures"], metrics["figure_captions"] = _make_figures(
                out_dir, nominal, reps, by_id, features_of, bar)
    metrics["claims"] = check_claims(json_safe(metrics))
    write_metrics(out_dir, metrics)
    return {"metrics": metrics, "lines": _summary_lines(metrics)}


def _margin(lander, grid) -> int:
    d = lander.get("footprint_diameter_m") if isinstance(lander, Mapping) else getattr(
        lander, "footprint_diameter_m", None)
    return M.footprint_margin_cells(float(d or 0.0), grid_geometry(grid)[2])


def _recipe_name(ds) -> str:
    try:
        return ds.recipe.name
    except Exception:
        return Path(ds.root).name


def _fault_text(key: str) -> str:
    sensor, mode = key.split("_")
    if mode == "failed":
        return f"{sensor} returns no data (all its arrays NaN; still listed as active)"
    return (f"{sensor} degraded: noise x{DEGRADE_NOISE_FACTOR:g} and "
            f"{DEGRADE_DROPOUT:.0%} dropouts")


def _fault_noise(infos: list) -> dict:
    acc = defaultdict(list)
    for info in infos:
        for attr, d in info.items():
            acc[attr].append(d["sigma"])
    return {attr: {"median_sigma": float(np.median(v)), "n_frames": len(v)}
            for attr, v in acc.items()}


def _summary_lines(metrics: dict) -> list[str]:
    lines = []
    for t in ("1", "2", "3"):
        n = metrics["dataset"]["frames_per_tier"].get(t, 0)
        if not n:
            lines.append(f"tier {t}: no test frames")
            continue
        aucs = ", ".join(
            f"{e} {metrics['engines'][e][t]['roc_auc']:.3f}" for e in ENGINES
            if isinstance(metrics["engines"][e][t]["roc_auc"], float)
            and math.isfinite(metrics["engines"][e][t]["roc_auc"]))
        lines.append(f"tier {t}: {n} frames; ROC-AUC {aucs or 'undefined'}")
    tm = metrics.get("timings", {})
    if tm:
        lines.append("median time per frame: " + ", ".join(
            f"{k} {v['median_s'] * 1e3:.1f} ms" for k, v in tm.items()))
    return lines
