"""Evaluate the engines and decision fusion on a dataset's test split.

The evaluation runs the onboard pipeline of every feature set the model holds
(features -> fuzzy, Bayes, evidential, ... -> decision fusions;
:class:`landsafe.fusion.pipeline.OnboardPipeline`) on every test frame, then
scores it against the truth. Evaluation code may read the truth layers; the
pipeline it calls never does.

Outputs in ``RESULTS/``:

* ``metrics.json``:

  - ``headline``: ``{FEATURE_SET: {LABEL_SET: {TIER: {SCORE: entry}}}}`` with
    LABEL_SET ``pose`` (pose-consistent labels, the headline) and ``terrain``
    (terrain-fixed), each entry from
    :func:`landsafe.datasets.evaluation.aggregate.headline` (mean of within-frame
    AUCs with a bootstrap interval over test terrains, pooled AUC, assessable AUC and
    coverage, AUC per cause and altitude, the val operating point, site success on
    hazardous frames, Spearman against the safe-area fraction);
  - ``labels``: the class balance of each label set per tier;
  - ``engines``: the pooled cell metrics of the default feature set ``{SCORE:
    {TIER: {metric: value}}}`` (``engines_by_feature_set`` for every set), which the
    paper's claims, the fault runs and the figures read;
  - sensor-fault runs, the evidential engine under failed sensors, sensor
    agreement, timings, detector quality, registration error (default feature set),
    the claims of the paper checked, and the list of figures with the SHA-256 of
    each (``figure_sha256``: ``report`` embeds only files with that checksum).
    Undefined values are ``null``; what the evaluation had to do without is listed
    under ``warnings``. The file's schema: :mod:`landsafe.datasets.metrics_schema`.
* ``frames/<feature set>/<sample>.npz``: the per-frame score grids of every engine,
  the targets, the ``observed`` mask and the evidential ``m_theta``.
* ``figures/*.png`` (default feature set).

Every file lands inside ``RESULTS/``: the sample ids (from the manifest) and the
feature-set names (from the model) that name files and folders must be plain
names (:func:`landsafe.terrain.paths.check_plain_name`), checked before any
work, and no symbolic link below ``RESULTS/`` is followed
(:func:`landsafe.terrain.paths.safe_dir`).
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from landsafe.datasets.evaluation.aggregate import (
    ALTITUDE_BINS_M,
    BOOTSTRAP,
    SITE_MIN_UNSAFE_AREA,
    aggregate,
    agreement_stats,
    headline,
    label_balance,
)
from landsafe.datasets.evaluation.claims import check_claims
from landsafe.datasets.evaluation.faults import fault_metrics, run_faults
from landsafe.datasets.evaluation.figure_set import (
    catalogue_of,
    make_figures,
    representatives,
    terrain_of,
)
from landsafe.datasets.evaluation.figures import figure_headline
from landsafe.datasets.evaluation.metrics import (
    MIN_CLASS_CELLS,
    IsotonicCalibrator,
    footprint_margin_cells,
)
from landsafe.datasets.evaluation.results import (
    LABEL_SETS,
    figure_checksums,
    frame_result,
    sample_targets,
    save_frame,
    timing_summary,
    write_metrics,
)
from landsafe.datasets.evaluation.targets import AREA_UNSAFE_THRESHOLD
from landsafe.datasets.evaluation.truth_scores import (
    merge_detector_scores,
    registration_error,
    score_detectors,
    summarise_detector_scores,
)
from landsafe.datasets.metrics_schema import METRICS_SCHEMA, METRICS_VERSION
from landsafe.datasets.progress import progress_bar
from landsafe.datasets.reader import open_dataset
from landsafe.fusion.model import check_model, load_model
from landsafe.fusion.names import SCORES, TIERS
from landsafe.fusion.pipeline import OnboardPipeline
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.fileio import json_safe
from landsafe.terrain.paths import check_plain_name, safe_dir, safe_file

__all__ = ["evaluate", "model_feature_sets"]


def model_feature_sets(model) -> dict:
    """``{feature set: {"pipeline", "operating_points", "calibrators"}}``, default set first.

    ``model`` is a validated :class:`~landsafe.fusion.model_schema.ModelFile` (as
    :func:`~landsafe.fusion.model.load_model` returns it) or the file's dict, which is
    validated first. A model holds one pipeline per feature set under
    ``feature_sets``; each set's operating points are plain dicts and its calibrators
    :class:`IsotonicCalibrator` objects.
    """
    model = check_model(model)
    first = model.default_feature_set
    return {name: {"pipeline": OnboardPipeline.from_model(model, feature_set=name),
                   "operating_points": {t: {s: op.to_dict() for s, op in by.items()}
                                        for t, by in part.operating_points.items()},
                   "calibrators": {e: {t: IsotonicCalibrator.from_dict(c)
                                       for t, c in by_tier.items()}
                                   for e, by_tier in part.calibrators.items()}}
            for name, part in sorted(model.feature_sets.items(),
                                     key=lambda kv: (kv[0] != first, kv[0]))}


def evaluate(dataset_dir: str | Path, model_path: str | Path, out_dir: str | Path, *,
             faults: bool = True, figures: bool = True, split: str = "test",
             progress: bool = True, seed: int = 0, n_boot: int = BOOTSTRAP["n"]) -> dict:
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
        Seed of the degradation noise and of the bootstrap over test terrains.
    n_boot : int
        Bootstrap resamples of the headline AUC interval.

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
    sets = model_feature_sets(model)
    default_set = next(iter(sets))
    pipeline = sets[default_set]["pipeline"]
    manifest = Path(dataset_dir) / "manifest.jsonl"
    for s in samples:  # each names a file under frames/: a plain name or nothing is written
        check_plain_name(s.id, where=f"{manifest}: sample")
    for name in sets:
        check_plain_name(name, where=f"{model_path}: feature_sets")
    frame_dirs = {name: safe_dir(out_dir, f"frames/{name}") for name in sets}
    by_id = {s.id: s for s in samples}
    groups = {s.id: f"{s.meta.get('terrain')}/{s.meta.get('descent')}" for s in samples}
    nominal, features_of, det_acc = [], {}, {}
    by_set: dict = {name: [] for name in sets}
    reg: dict = defaultdict(lambda: defaultdict(list))
    rng = np.random.default_rng(seed)
    notes: list[str] = []
    terrains: dict = {}
    catalogues: dict = {}
    with progress_bar(progress) as bar:
        task = bar.add_task(f"{split}: onboard pipeline ({', '.join(sets)})",
                            total=len(samples))
        for s in samples:
            obs, meta, grid, lander = s.onboard_inputs()
            targets = sample_targets(s, notes)
            for name, entry in sets.items():
                if name == default_set:
                    continue
                out = entry["pipeline"].run(obs, meta, grid, lander)
                f = frame_result(s, out, _margin(lander, grid), targets=targets)
                by_set[name].append(f)
                save_frame(safe_file(frame_dirs[name], f"{s.id}.npz"), f)
            out = pipeline.run(obs, meta, grid, lander)
            t = time.perf_counter()
            ctx = pipeline.context(meta, out.aux, lander)
            sens = pipeline.sensor_scores(out.features, ctx)
            out.timings["agreement_eval"] = time.perf_counter() - t
            f = frame_result(s, out, _margin(lander, grid), sensor_scores=sens, targets=targets)
            nominal.append(f)
            by_set[default_set].append(f)
            features_of[s.id] = out.features
            save_frame(safe_file(frame_dirs[default_set], f"{s.id}.npz"), f)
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
    engines_by_set = {name: aggregate(fr, calibrators=sets[name]["calibrators"],
                                      engines=_scores_of(fr))
                      for name, fr in by_set.items()}
    engines_metrics = engines_by_set[default_set]
    label_sets = [k for k in LABEL_SETS if any(k in f.targets for f in nominal)]
    boot = {**BOOTSTRAP, "n": int(n_boot), "seed": int(seed)}
    metrics: dict = {
        "schema": METRICS_SCHEMA, "schema_version": METRICS_VERSION,
        "evaluation": {
            "feature_sets": list(sets), "default_feature_set": default_set,
            "label_sets": label_sets, "headline_label_set": "pose",
            "bootstrap": boot, "area_unsafe_threshold": AREA_UNSAFE_THRESHOLD,
            "site_min_unsafe_area": SITE_MIN_UNSAFE_AREA,
            "altitude_bins_m": [e for e in ALTITUDE_BINS_M if math.isfinite(e)]},
        "headline": {name: {ls: headline(fr, label_set=ls,
                                         operating_points=sets[name]["operating_points"],
                                         bootstrap=boot)
                            for ls in label_sets}
                     for name, fr in by_set.items()},
        "labels": {ls: label_balance(nominal, label_set=ls) for ls in label_sets},
        "dataset": {"path": str(Path(dataset_dir).resolve()), "split": split,
                    "name": _recipe_name(ds),
                    "terrain": terrain_source(ds),
                    "frames_per_tier": {str(t): sum(f.tier == t for f in nominal)
                                        for t in TIERS}},
        "model": {"path": str(Path(model_path).resolve()),
                  "provenance": dict(model.provenance)},
        "engines": engines_metrics,
        "engines_by_feature_set": engines_by_set,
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
        figs_dir = safe_dir(out_dir, "figures")
        with progress_bar(progress) as bar:
            metrics["figures"], metrics["figure_captions"] = make_figures(
                out_dir, nominal, reps, by_id, features_of, terrains, catalogues, bar, notes)
        metrics["figures"]["headline_auc"] = str(figure_headline(
            figs_dir / "headline_auc.png", headline=metrics["headline"]).relative_to(out_dir))
        metrics["figure_captions"]["headline_auc"] = (
            "Headline AUC per tier: mean of within-frame ROC-AUCs (unsafe positive), pose-"
            "consistent labels, one marker per feature set, bars = 95 % bootstrap interval "
            "over test terrains; dotted line = chance.")
        metrics["figure_sha256"] = figure_checksums(out_dir, metrics["figures"])
    if notes:
        metrics["warnings"] = list(dict.fromkeys(notes))
    metrics["claims"] = check_claims(json_safe(metrics))
    write_metrics(out_dir, metrics)
    return {"metrics": metrics, "lines": _summary_lines(metrics)}


def _scores_of(frames) -> list[str]:
    """The score names the frames carry: those of ``SCORES`` in order, then any others."""
    have = list(dict.fromkeys(k for f in frames for k in f.scores))
    return [e for e in SCORES if e in have] + [e for e in have if e not in SCORES]


def _margin(lander, grid) -> int:
    return footprint_margin_cells(lander.footprint_diameter_m, grid.cell)


def terrain_source(ds) -> dict:
    """What the dataset's terrains are: ``{"kind": "procedural"}`` or the DEM and its map link.

    Read from the first sample's ``meta.json`` (``terrain_model``), so it needs no
    recipe and no DEM on this machine.
    """
    if not len(ds):
        return {}
    record = ds[0].meta.get("terrain_model") or {}
    if record.get("kind") != "dem":
        return {"kind": record.get("kind", "procedural")}
    geo = record.get("georef") or {}
    src = geo.get("source") or {}
    return {"kind": "dem", "dem": src.get("path"), "sha256": src.get("sha256"),
            "crs": geo.get("crs_name"), "origin": geo.get("origin"),
            "local_to_source": geo.get("local_to_source")}


def _recipe_name(ds) -> str:
    try:
        return ds.recipe.name
    except LandsafeError:  # no readable recipe.toml beside the dataset: name it by its folder
        return Path(ds.root).name


def _summary_lines(metrics: dict) -> list[str]:
    lines = []
    ev = metrics.get("evaluation") or {}
    for name in ev.get("feature_sets", ()):
        h = (metrics.get("headline") or {}).get(name, {}).get("pose", {})
        for t in ("1", "2", "3"):
            n = metrics["dataset"]["frames_per_tier"].get(t, 0)
            if not n:
                lines.append(f"[{name}] tier {t}: no test frames")
                continue
            by = h.get(t) or {}
            aucs = ", ".join(f"{e} {d['auc']:.3f}" for e, d in by.items()
                             if isinstance(d.get("auc"), float) and math.isfinite(d["auc"]))
            used = max((d.get("n_frames", 0) for d in by.values()), default=0)
            lines.append(f"[{name}] tier {t}: {n} frames ({used} with >= {MIN_CLASS_CELLS} "
                         f"cells of each class); mean within-frame ROC-AUC "
                         f"{aucs or 'undefined'}")
    tm = metrics.get("timings", {})
    if tm:
        lines.append("median time per frame: " + ", ".join(
            f"{k} {v['median_s'] * 1e3:.1f} ms" for k, v in tm.items()))
    lines += [f"warning: {w}" for w in metrics.get("warnings", ())]
    return lines
