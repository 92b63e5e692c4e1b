"""The scored frames of an evaluation and how they are stored.

* :class:`FrameResult`: one test frame's score grids, its truth and onboard masks;
* :func:`label_targets`: what a frame is scored against, from one label set of a
  sample (pose-consistent ``labels`` or terrain-fixed ``labels_terrain``);
* ``frames/<sample>.npz``: :func:`save_frame` / :func:`load_frame`;
* ``metrics.json``: :func:`write_metrics` (NaN written as ``null``; its schema:
  :mod:`landsafe.datasets.metrics_schema`), :func:`figure_checksums` (the SHA-256
  of every figure written, so ``report`` embeds only those);
* :func:`timing_summary`: the per-stage times of the frames, for ``metrics.json``.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from landsafe.datasets.evaluation.targets import AREA_UNSAFE_THRESHOLD, cell_targets
from landsafe.terrain.fileio import atomic_path, atomic_write_text, json_safe
from landsafe.terrain.paths import safe_file
from landsafe.terrain.tables import CAUSES

__all__ = ["LABEL_SETS", "FrameResult", "figure_checksums", "label_targets", "sample_targets",
           "frame_result", "save_frame", "load_frame", "timing_summary", "write_metrics"]

#: Label sets of a sample: pose-consistent (the headline) and terrain-fixed, by attribute.
LABEL_SETS = {"pose": "labels", "terrain": "labels_terrain"}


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
    terrain : str
        Terrain id (the unit of the bootstrap over test terrains).
    altitude_m : float
        Frame altitude above ground, m (nan when unknown).
    targets : {label set: dict}
        :func:`label_targets` of each label set the sample has (``pose``,
        ``terrain``); ``safe`` above is ``targets["pose"]["safe"]`` when present.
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
    terrain: str = ""
    altitude_m: float = math.nan
    targets: dict = field(default_factory=dict)


class _Fractions:
    """A label set seen through :func:`cell_targets`: ``safe`` and ``safe_fraction``."""

    def __init__(self, safe, safe_fraction):
        self.safe, self.safe_fraction = safe, safe_fraction


def label_targets(labels, cell_m: float, footprint_m: float) -> dict:
    """What one frame is scored against, from one label set (``CellLabels``).

    Keys absent from older datasets get defaults: ``safe_fraction`` from
    ``1 - unsafe_fraction`` (or the binary ``safe`` when neither exists),
    ``assessable`` / ``assessable_<cause>`` all True, ``<cause>_fraction`` from
    the cause mask.

    Returns
    -------
    dict
        ``safe`` (bool, the target of :func:`~landsafe.datasets.evaluation.targets.
        cell_targets`: the binary label for cells no larger than the footprint, else
        unsafe fraction <= ``AREA_UNSAFE_THRESHOLD``), ``safe_fraction`` (float),
        ``binary`` (bool), ``assessable`` (bool), ``causes`` ({cause: bool}, cells that
        fail that cause: the cause mask for binary cells, ``<cause>_fraction >
        AREA_UNSAFE_THRESHOLD`` for area cells) and ``assessable_causes``.
    """
    def get(name):
        v = getattr(labels, name, None)
        return None if v is None else np.asarray(v)

    safe = get("safe")
    if safe is None:
        raise ValueError("labels: no 'safe' layer; cannot score this frame")
    safe = safe.astype(bool)
    sf = get("safe_fraction")
    if sf is None:
        uf = get("unsafe_fraction")
        sf = safe.astype(float) if uf is None else 1.0 - uf.astype(float)
    t = cell_targets(_Fractions(safe, sf.astype(float)), cell_m, footprint_m)
    ones = np.ones(safe.shape, bool)
    assessable = get("assessable")
    assessable = ones if assessable is None else assessable.astype(bool)
    causes, acauses = {}, {}
    for c in CAUSES:
        mask, frac = get(c), get(f"{c}_fraction")
        if t["binary"] or frac is None:
            causes[c] = (mask.astype(bool) if mask is not None
                         else np.zeros(safe.shape, bool)) & ~t["safe"]
        else:
            causes[c] = frac.astype(float) > AREA_UNSAFE_THRESHOLD + 1e-12
        a = get(f"assessable_{c}")
        acauses[c] = assessable if a is None else a.astype(bool)
    return {**t, "assessable": assessable, "causes": causes, "assessable_causes": acauses}


def sample_targets(sample, notes: list | None = None) -> dict:
    """``{label set: label_targets(...)}`` of a dataset sample (label sets it lacks skipped).

    A missing terrain-fixed set is noted in ``notes`` (older datasets have one set).
    """
    cell, fp = float(sample.grid.cell), float(sample.lander.footprint_diameter_m)
    out = {}
    for name, attr in LABEL_SETS.items():
        try:
            labels = getattr(sample, attr)
        except (AttributeError, KeyError):
            if notes is not None:
                notes.append(f"the dataset has no {attr} layer: the {name} label set is not "
                             "scored")
            continue
        out[name] = label_targets(labels, cell, fp)
    return out


def _altitude(sample) -> float:
    for d in (sample.record, sample.meta):
        v = d.get("altitude_m") if isinstance(d, dict) else None
        if isinstance(v, (int, float)):
            return float(v)
    return math.nan


def frame_result(sample, out, margin: int, *, sensor_scores=None,
                 targets: dict | None = None) -> FrameResult:
    """The :class:`FrameResult` of a dataset sample and its onboard ``PipelineOutput``.

    ``targets`` (from :func:`sample_targets`) is computed when not given; the frame's
    ``safe`` is the pose-consistent target.
    """
    extra = {"conflict": out.layers["conflict"]} if "conflict" in out.layers else {}
    targets = sample_targets(sample) if targets is None else targets
    first = targets.get("pose") or next(iter(targets.values()), None)
    safe = first["safe"] if first else np.asarray(sample.labels.safe, bool)
    return FrameResult(sample.id, out.tier, out.scores, np.asarray(safe, bool),
                       out.observed, margin, out.layers.get("m_theta"),
                       sensor_scores or {}, dict(out.timings), extra,
                       str(getattr(sample, "terrain", "")), _altitude(sample), targets)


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
    for name, t in f.targets.items():
        arrays[f"target_{name}_safe"] = np.asarray(t["safe"], bool)
        arrays[f"target_{name}_safe_fraction"] = np.asarray(t["safe_fraction"], np.float32)
        arrays[f"target_{name}_assessable"] = np.asarray(t["assessable"], bool)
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


def figure_checksums(out_dir: str | Path, figures: dict) -> dict:
    """``{name: SHA-256 hex}`` of each figure (path relative to ``out_dir``) as written now."""
    return {name: hashlib.sha256((Path(out_dir) / rel).read_bytes()).hexdigest()
            for name, rel in figures.items()}


def write_metrics(out_dir: str | Path, metrics: dict) -> Path:
    """Write ``metrics.json`` (NaN -> null) atomically; returns its path."""
    path = safe_file(out_dir, "metrics.json")  # a link planted there is refused
    atomic_write_text(path, json.dumps(json_safe(metrics), indent=1, allow_nan=False))
    return path
