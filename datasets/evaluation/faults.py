"""Sensor faults: each sensor failed or degraded on every frame, and what that changes.

* :func:`perturb_observation`: one observation with one sensor ``failed`` (all
  its arrays NaN, still listed as active) or ``degraded`` (noise x5 and 20 %
  dropouts, :func:`noise_sigma` measuring the sensor's own noise);
* :func:`run_faults`: the onboard pipeline again on every frame, each sensor
  failed then degraded in turn;
* :func:`fault_metrics`: the ``faults``, ``evidential_fault`` and
  ``evidential_degraded`` sections of ``metrics.json``, from
  :func:`fault_summary` (metric changes) and :func:`evidential_fault_summary`
  (how each engine reacts, cell by cell).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections import defaultdict

import numpy as np

from landsafe.datasets.evaluation.aggregate import aggregate, concat_or_empty, mean_or_nan
from landsafe.datasets.evaluation.results import FrameResult, frame_result
from landsafe.fusion.names import SENSORS

__all__ = ["SENSOR_ARRAYS", "FAULT_MODES", "DEGRADE_NOISE_FACTOR", "DEGRADE_DROPOUT",
           "noise_sigma", "perturb_observation", "run_faults", "fault_summary",
           "evidential_fault_summary", "fault_metrics"]

#: Observation attributes of each sensor (the arrays a fault acts on).
SENSOR_ARRAYS = {"radar": ("radar_range",), "camera": ("camera",),
                 "lidar": ("lidar_range", "lidar_intensity")}
FAULT_MODES = ("failed", "degraded")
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
    if mode not in FAULT_MODES:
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
    new = copy.copy(obs)
    for k, v in changes.items():
        setattr(new, k, v)
    return new, info


def run_faults(pipeline, samples, nominal: list[FrameResult], rng: np.random.Generator, *,
               progress, label: str = "test") -> tuple[dict, dict]:
    """Run the onboard pipeline on every frame with each sensor failed, then degraded.

    Parameters
    ----------
    pipeline : landsafe.fusion.pipeline.OnboardPipeline
    samples : list of dataset samples
    nominal : list of FrameResult
        The fault-free results of ``samples``, in the same order (a frame whose
        tier has the sensor off keeps its nominal result; the margins are reused).
    rng : numpy Generator
        Draws the degradation noise and dropouts.
    progress : rich Progress
        One task per fault, described as ``"<label>: <sensor> <mode>"``.

    Returns
    -------
    (frames, noise) : ``frames[f"{sensor}_{mode}"]`` is the list of FrameResult in
    the order of ``samples``; ``noise`` holds the :func:`perturb_observation` info
    of every perturbed frame under the same keys. A failed sensor's frames carry
    ``extra["evidential_absent"]``: the evidential score with the sensor left out
    of the frame's active sensors.
    """
    frames: dict = {}
    noise: dict = defaultdict(list)
    for sensor in SENSORS:
        for mode in FAULT_MODES:
            key = f"{sensor}_{mode}"
            task = progress.add_task(f"{label}: {sensor} {mode}", total=len(samples))
            frs = []
            for s, nom in zip(samples, nominal, strict=True):
                obs, meta, grid, lander = s.onboard_inputs()
                if sensor not in meta.get("active", SENSORS):
                    frs.append(nom)  # the sensor is off in this tier anyway
                else:
                    bad, info = perturb_observation(obs, sensor, mode, rng)
                    noise[key].append(info)
                    out = pipeline.run(bad, meta, grid, lander)
                    fr = frame_result(s, out, nom.margin, targets=nom.targets or None)
                    if mode == "failed":
                        ctx = pipeline.context(
                            {**meta, "active": [a for a in meta.get("active", SENSORS)
                                                if a != sensor]}, out.aux, lander)
                        fr.extra["evidential_absent"] = np.where(
                            out.observed, pipeline.evidential.assess(out.features, ctx),
                            np.nan)
                    frs.append(fr)
                progress.advance(task)
            frames[key] = frs
    return frames, noise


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
    for tier, acc in by_tier.items():
        flip = {e: (float(concat_or_empty(acc["flip"][e]).sum() / acc["n_safe"][e])
                    if acc["n_safe"][e] else math.nan) for e in acc["flip"]}
        absent = concat_or_empty(acc["absent"])
        shift = concat_or_empty(acc["ds"]["evidential"])
        out[tier] = {
            "mean_score_shift": mean_or_nan(shift),
            "m_theta_change": mean_or_nan(concat_or_empty(acc["dth"])),
            "frac_safe_to_unsafe": flip.get("evidential", math.nan),
            "max_abs_diff_vs_sensor_absent": float(absent.max()) if absent.size else math.nan,
            "n_cells": int(shift.size),
            "other_engines_score_shift": {e: mean_or_nan(concat_or_empty(acc["ds"][e]))
                                          for e in ("fuzzy", "bayes") if e in acc["ds"]},
            "other_engines_frac_safe_to_unsafe": {e: flip[e] for e in ("fuzzy", "bayes")
                                                  if e in flip},
        }
    return out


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


def fault_metrics(nominal_metrics: dict, nominal: list[FrameResult], frames: dict, noise: dict,
                  samples) -> dict:
    """The fault sections of ``metrics.json`` from :func:`run_faults`'s output.

    Parameters
    ----------
    nominal_metrics : dict
        :func:`~landsafe.datasets.evaluation.aggregate.aggregate` of ``nominal``.
    nominal : list of FrameResult
    frames, noise : what :func:`run_faults` returned
    samples : the samples of ``nominal``, in the same order

    Returns
    -------
    dict with ``faults`` (per fault: description, measured noise, metric changes),
    ``evidential_fault`` and ``evidential_degraded`` (per sensor and tier where
    the sensor is active: :func:`evidential_fault_summary`).
    """
    out = {"faults": {
        key: {"description": _fault_text(key), "noise": _fault_noise(noise.get(key, [])),
              "delta": fault_summary(nominal_metrics, aggregate(frs))}
        for key, frs in frames.items()}}
    for mode in FAULT_MODES:
        out[f"evidential_{'fault' if mode == 'failed' else 'degraded'}"] = {
            sensor: {t: v for t, v in evidential_fault_summary(
                nominal, frames[f"{sensor}_{mode}"]).items()
                if any(s.tier == int(t) and sensor in s.observation.meta.get("active", ())
                       for s in samples)}
            for sensor in SENSORS}
    return out
