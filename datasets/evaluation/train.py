"""``landsafe train``: fit what the onboard chain has to learn, on train and val.

:func:`train` runs the onboard chain (:class:`landsafe.fusion.pipeline.OnboardPipeline`)
over the train and validation splits, fits what has to be learned (Bayes per
tier on train; learned fusion and isotonic calibrators on val) and writes one
JSON model file (:mod:`landsafe.fusion.model`, never pickle).
:func:`load_calibrators` reads the calibrators back from a model.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from landsafe.datasets.evaluation.metrics import IsotonicCalibrator, roc_auc
from landsafe.datasets.progress import progress_bar
from landsafe.datasets.reader import open_dataset
from landsafe.datasets.recipe import load_recipe
from landsafe.fusion.bayes import TieredBayes
from landsafe.fusion.decision import LearnedFusion
from landsafe.fusion.model import MODEL_SCHEMA, MODEL_VERSION
from landsafe.fusion.names import ENGINES, FEATURES_BY_TIER, SCORES
from landsafe.fusion.pipeline import OnboardPipeline
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.fileio import atomic_write_text, json_safe

__all__ = ["train", "load_calibrators"]


def load_calibrators(model: Mapping) -> dict:
    """``{engine: {tier (str): IsotonicCalibrator}}`` from a model dict."""
    return {e: {t: IsotonicCalibrator.from_dict(d) for t, d in by_tier.items()}
            for e, by_tier in (model.get("calibrators") or {}).items()}


# --------------------------------------------------------------------------- training
def _collect_features(samples, pipeline: OnboardPipeline, progress, description):
    """Per tier: list of (features dict, safe, observed, context) of the given samples."""
    out = {1: [], 2: [], 3: []}
    task = progress.add_task(description, total=len(samples))
    for sample in samples:
        obs, meta, grid, lander = sample.onboard_inputs()
        fs = pipeline.extract(obs, meta, grid, lander)
        out[int(meta["tier"])].append((fs, np.asarray(sample.labels.safe, bool), fs.observed,
                                       pipeline.context(meta, fs.aux, lander)))
        progress.advance(task)
    return out


def _training_matrix(frames, names, max_cells, rng):
    cols = {n: [] for n in names}
    ys = []
    for feats, safe, observed, _ in frames:
        for n in names:
            v = feats.get(n)
            cols[n].append(np.asarray(v, float)[observed] if v is not None
                           else np.full(int(observed.sum()), np.nan))
        ys.append(safe[observed])
    X = {n: np.concatenate(v) if v else np.zeros(0) for n, v in cols.items()}
    y = np.concatenate(ys) if ys else np.zeros(0, bool)
    if y.size > max_cells:
        keep = rng.choice(y.size, max_cells, replace=False)
        X = {n: v[keep] for n, v in X.items()}
        y = y[keep]
    return X, y


def train(dataset_dir: str | Path, out: str | Path, *, max_cells: int = 200_000, seed: int = 0,
          progress: bool = True) -> dict:
    """Fit the Bayes engines (train split), learned fusion and calibrators (val split).

    Parameters
    ----------
    dataset_dir : path
        A dataset built by ``landsafe dataset build``.
    out : path
        Model JSON to write.
    max_cells : int
        At most this many training cells per tier (uniform random subsample).

    Returns
    -------
    dict with ``model`` (what was written) and ``lines`` (a printable summary).
    """
    ds = open_dataset(dataset_dir)
    train_s, val_s = list(ds.split("train")), list(ds.split("val"))
    if not train_s:
        raise LandsafeError(f"{dataset_dir}: the train split is empty; nothing to train on")
    rng = np.random.default_rng(seed)
    pipeline = OnboardPipeline.default()
    lines = []
    with progress_bar(progress) as bar:
        tr = _collect_features(train_s, pipeline, bar, "train: features")
        va = _collect_features(val_s, pipeline, bar, "val: features") if val_s else {}
    # fuzzy camera-roughness breakpoints: quantiles of the training f3 values. f3 is an
    # intensity variance in the camera's radiometric units, so absolute breakpoints do not
    # carry over between rigs (fusion/data/membership.toml recommends the quantile mode)
    f3 = [f["camera_roughness"][o] for t in (2, 3) for f, _, o, _ in tr[t]
          if f.get("camera_roughness") is not None]
    f3 = np.concatenate(f3) if f3 else np.zeros(0)
    if np.isfinite(f3).any():
        pipeline.fuzzy.fit_camera_breakpoints(f3, provenance={"dataset": str(dataset_dir),
                                                              "cells": int(f3.size)})
        lines.append("fuzzy: camera roughness breakpoints = training quantiles "
                     + ", ".join(f"{v:.3g}" for v in pipeline.fuzzy.camera_points))
    data, provenance = {}, {"dataset": str(Path(dataset_dir).resolve()),
                            "train_frames": {}, "train_cells": {}, "train_safe_fraction": {}}
    for tier in (1, 2, 3):
        if not tr[tier]:
            lines.append(f"tier {tier}: no training frames; no Bayes model")
            continue
        X, y = _training_matrix(tr[tier], FEATURES_BY_TIER[tier], max_cells, rng)
        if y.size == 0 or y.all() or not y.any():
            lines.append(f"tier {tier}: {y.size} training cells of one class only; "
                         "no Bayes model")
            continue
        data[tier] = (X, y.astype(int))
        provenance["train_frames"][str(tier)] = len(tr[tier])
        provenance["train_cells"][str(tier)] = int(y.size)
        provenance["train_safe_fraction"][str(tier)] = float(y.mean())
        lines.append(f"tier {tier}: Bayes on {len(tr[tier])} frames, {y.size} cells "
                     f"({y.mean():.0%} safe), features {', '.join(FEATURES_BY_TIER[tier])}")
    if not data:
        raise LandsafeError(f"{dataset_dir}: no tier has training cells of both classes")
    try:
        recipe = load_recipe(Path(dataset_dir) / "recipe.toml")
        provenance["recipe"], provenance["recipe_hash"] = recipe.name, recipe.hash
    except LandsafeError:  # provenance only; a dataset without a readable recipe still trains
        pass
    pipeline.bayes = TieredBayes().fit(data, provenance=provenance)

    # validation split: learned stacking per tier, then isotonic calibrators per engine x tier
    learned, calibrators, val_report = {}, {}, {}
    for tier, frames in sorted(va.items()):
        if not frames:
            continue
        per_engine = {e: [] for e in SCORES}
        ys = []
        for feats, safe, observed, ctx in frames:
            scores, _ = pipeline.assess(feats, ctx, observed)
            for e in ENGINES:
                per_engine[e].append(scores[e][observed])
            ys.append(safe[observed])
        y = np.concatenate(ys)
        single = {e: np.concatenate(per_engine[e]) for e in ENGINES}
        if y.size and y.any() and not y.all():
            lf = LearnedFusion(engines=ENGINES).fit(
                single, y.astype(int), provenance={"split": "val", "tier": tier,
                                                   "cells": int(y.size)})
            learned[tier] = lf
            pipeline.learned[tier] = lf
            lines.append(f"tier {tier}: learned fusion on {y.size} val cells, weights "
                         + ", ".join(f"{e} {w:+.2f}" for e, w in zip(ENGINES, lf.coef_,
                                                                     strict=True))
                         + f", bias {lf.intercept_:+.2f}")
        else:
            lines.append(f"tier {tier}: val cells of one class only; learned fusion = avg")
        # scores of every engine on val (fusions recomputed now that learned exists)
        allv = {e: [] for e in SCORES}
        for feats, _safe, observed, ctx in frames:
            scores, _ = pipeline.assess(feats, ctx, observed)
            for e in SCORES:
                allv[e].append(scores[e][observed])
        val_report[str(tier)] = {}
        for e in SCORES:
            s = np.concatenate(allv[e])
            ok = np.isfinite(s)
            if ok.sum() == 0:
                continue
            calibrators.setdefault(e, {})[str(tier)] = IsotonicCalibrator().fit(s[ok], y[ok])
            val_report[str(tier)][e] = roc_auc(s[ok], y[ok])
        aucs = ", ".join(f"{e} {v:.3f}" for e, v in val_report[str(tier)].items()
                         if math.isfinite(v))
        lines.append(f"tier {tier}: val ROC-AUC (unsafe positive) {aucs or 'undefined'}")
    model = {
        "schema": MODEL_SCHEMA, "schema_version": MODEL_VERSION,
        "fuzzy": pipeline.fuzzy.to_dict(),
        "bayes": pipeline.bayes.to_dict(),
        "evidential": {"score": pipeline.evidential.score,
                       "reliability": dict(pipeline.evidential.reliability),
                       "use_certainty": pipeline.evidential.use_certainty},
        "weights": pipeline.weights,
        "learned": {str(t): lf.to_dict() for t, lf in learned.items()},
        "calibrators": {e: {t: c.to_dict() for t, c in by.items()}
                        for e, by in calibrators.items()},
        "validation_roc_auc": val_report,
        "provenance": {**provenance, "val_frames": {str(t): len(f) for t, f in va.items()},
                       "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())},
    }
    atomic_write_text(out, json.dumps(json_safe(model), indent=1, allow_nan=False))
    return {"model": model, "lines": lines}
