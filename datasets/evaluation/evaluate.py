"""Evaluate the engines and decision fusion on a dataset's test split.

The evaluation runs the onboard pipeline (features -> fuzzy, Bayes,
evidential -> min, max, avg, learned;
:class:`landsafe.fusion.pipeline.OnboardPipeline`) on every test frame, then
scores it against the truth. Evaluation code may read the truth layers; the
pipeline it calls never does.

Outputs in ``RESULTS/``:

* ``metrics.json``: ``{"engines": {ENGINE: {TIER: {metric: value}}}, ...}``
  with ENGINE in fuzzy, bayes, evidential, min, max, avg, learned and TIER in
  "1", "2", "3", plus sensor-fault runs, the evidential engine under failed
  sensors, sensor agreement, timings, detector quality, registration error,
  the claims of the paper checked, and the list of figures. Undefined values
  are ``null`` with the reason under ``undefined``; what the evaluation had to
  do without (a terrain it could not rebuild, a missing hazard catalogue) is
  listed under ``warnings``.
* ``frames/<sample>.npz``: the per-frame score grids of every engine, the
  truth (``safe``), the ``observed`` mask and the evidential ``m_theta``.
* ``figures/*.png``.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from landsafe.datasets.evaluation.aggregate import aggregate, agreement_stats
from landsafe.datasets.evaluation.claims import check_claims
from landsafe.datasets.evaluation.faults import fault_metrics, run_faults
from landsafe.datasets.evaluation.figure_set import (
    catalogue_of,
    make_figures,
    representatives,
    terrain_of,
)
from landsafe.datasets.evaluation.metrics import footprint_margin_cells
from landsafe.datasets.evaluation.results import (
    frame_result,
    save_frame,
    timing_summary,
    write_metrics,
)
from landsafe.datasets.evaluation.train import load_calibrators
from landsafe.datasets.evaluation.truth_scores import (
    merge_detector_scores,
    registration_error,
    score_detectors,
    summarise_detector_scores,
)
from landsafe.datasets.progress import progress_bar
from landsafe.datasets.reader import open_dataset
from landsafe.fusion.model import load_model
from landsafe.fusion.names import SCORES, TIERS
from landsafe.fusion.pipeline import OnboardPipeline
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.fileio import json_safe

__all__ = ["evaluate"]


def evaluate(dataset_dir: str | Path, model_path: str | Path, out_dir: str | Path, *,
             faults: bool = True, figures: bool = True, split: str = "test",
             progress: bool = True, seed: int = 0) -> dict:
    """Run the onboard pipeline on every frame of ``split`` and score it.

    Parameters
    ----------
    dataset_dir : path
    model_path : path
        Model JSON from :func:`landsafe.datasets.evaluation.train.train`.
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
    out_dir = Path(out_dir)
    ds = open_dataset(dataset_dir)
    samples = list(ds.split(split))
    if not samples:
        raise LandsafeError(f"{dataset_dir}: the {split} split is empty; nothing to evaluate")
    model = load_model(model_path)
    pipeline = OnboardPipeline.from_model(model)
    calibrators = load_calibrators(model)
    by_id = {s.id: s for s in samples}
    groups = {s.id: f"{s.meta.get('terrain')}/{s.meta.get('descent')}" for s in samples}
    nominal, features_of, det_acc = [], {}, {}
    reg: dict = defaultdict(lambda: defaultdict(list))
    rng = np.random.default_rng(seed)
    notes: list[str] = []
    terrains: dict = {}
    catalogues: dict = {}
    with progress_bar(progress) as bar:
        task = bar.add_task(f"{split}: onboard pipeline", total=len(samples))
        for s in samples:
            obs, meta, grid, lander = s.onboard_inputs()
            out = pipeline.run(obs, meta, grid, lander)
            t = time.perf_counter()
            ctx = pipeline.context(meta, out.aux, lander)
            sens = pipeline.sensor_scores(out.features, ctx)
            out.timings["agreement_eval"] = time.perf_counter() - t
            f = frame_result(s, out, _margin(lander, grid), sensor_scores=sens)
            nominal.append(f)
            features_of[s.id] = out.features
            save_frame(out_dir / "frames" / f"{s.id}.npz", f)
            terrain_id = s.meta.get("terrain")
            if terrain_id not in terrains:  # one rebuild and one catalogue read per terrain
                terrains[terrain_id] = terrain_of(s, notes)
                catalogues[terrain_id] = catalogue_of(ds, s, notes)
            merge_detector_scores(det_acc, score_detectors(
                s, out.detections, meta, catalogues[terrain_id], terrains[terrain_id]), f.tier)
            try:
                for sensor, r in registration_error(obs, meta, s.truth).items():
                    for k in ("median_m", "p95_m"):
                        reg[sensor][k].append(r[k])
                    reg[sensor]["cell_m"].append(grid.cell)
            except Exception as exc:  # reported in metrics.json, not fatal
                reg["errors"]["message"].append(f"{type(exc).__name__}: {exc}")
            bar.advance(task)
        if faults:
            fault_frames, fault_noise = run_faults(pipeline, samples, nominal, rng,
                                                   progress=bar, label=split)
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
        "timings": timing_summary(nominal),
    }
    if faults:
        metrics.update(fault_metrics(engines_metrics, nominal, fault_frames, fault_noise,
                                     samples))
    metrics["detectors"] = summarise_detector_scores(det_acc)
    metrics["registration"] = {
        sensor: {"median_m": float(np.median(v["median_m"])), "p95_m": float(np.median(
            v["p95_m"])), "median_cells": float(np.median(np.asarray(v["median_m"])
                                                          / np.asarray(v["cell_m"]))),
                 "n_frames": len(v["median_m"])}
        for sensor, v in reg.items() if sensor != "errors"}
    if reg.get("errors"):
        metrics["registration"]["errors"] = sorted(set(reg["errors"]["message"]))[:5]
    if figures:
        reps = representatives(nominal, groups)
        with progress_bar(progress) as bar:
            metrics["figures"], metrics["figure_captions"] = make_figures(
                out_dir, nominal, reps, by_id, features_of, terrains, catalogues, bar, notes)
    if notes:
        metrics["warnings"] = list(dict.fromkeys(notes))
    metrics["claims"] = check_claims(json_safe(metrics))
    write_metrics(out_dir, metrics)
    return {"metrics": metrics, "lines": _summary_lines(metrics)}


def _margin(lander, grid) -> int:
    return footprint_margin_cells(lander.footprint_diameter_m, grid.cell)


def _recipe_name(ds) -> str:
    try:
        return ds.recipe.name
    except LandsafeError:  # no readable recipe.toml beside the dataset: name it by its folder
        return Path(ds.root).name


def _summary_lines(metrics: dict) -> list[str]:
    lines = []
    for t in ("1", "2", "3"):
        n = metrics["dataset"]["frames_per_tier"].get(t, 0)
        if not n:
            lines.append(f"tier {t}: no test frames")
            continue
        aucs = ", ".join(
            f"{e} {metrics['engines'][e][t]['roc_auc']:.3f}" for e in SCORES
            if isinstance(metrics["engines"][e][t]["roc_auc"], float)
            and math.isfinite(metrics["engines"][e][t]["roc_auc"]))
        lines.append(f"tier {t}: {n} frames; ROC-AUC {aucs or 'undefined'}")
    tm = metrics.get("timings", {})
    if tm:
        lines.append("median time per frame: " + ", ".join(
            f"{k} {v['median_s'] * 1e3:.1f} ms" for k, v in tm.items()))
    lines += [f"warning: {w}" for w in metrics.get("warnings", ())]
    return lines
