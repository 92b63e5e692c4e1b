"""The scored frames of an evaluation and how they are stored.

* :class:`FrameResult`: one test frame's score grids, its truth and onboard masks;
* ``frames/<sample>.npz``: :func:`save_frame` / :func:`load_frame`;
* ``metrics.json``: :func:`write_metrics` (NaN written as ``null``);
* :func:`timing_summary`: the per-stage times of the frames, for ``metrics.json``.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from landsafe.terrain.fileio import atomic_path, atomic_write_text, json_safe

__all__ = ["FrameResult", "frame_result", "save_frame", "load_frame", "timing_summary",
           "write_metrics"]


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


def frame_result(sample, out, margin: int, *, sensor_scores=None) -> FrameResult:
    """The :class:`FrameResult` of a dataset sample and its onboard ``PipelineOutput``."""
    extra = {"conflict": out.layers["conflict"]} if "conflict" in out.layers else {}
    return FrameResult(sample.id, out.tier, out.scores, np.asarray(sample.labels.safe, bool),
                       out.observed, margin, out.layers.get("m_theta"),
                       sensor_scores or {}, dict(out.timings), extra)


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


def timing_summary(frames: list[FrameResult]) -> dict:
    """``{stage: {median_s, mean_s, n}}`` over the frames' onboard timings."""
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
