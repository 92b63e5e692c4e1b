"""``landsafe train``: fit what the onboard chain has to learn, per feature set, on train and val.

:func:`train` runs the onboard chain (:class:`landsafe.fusion.pipeline.OnboardPipeline`)
of every feature set (``paper``, ``landsafe``; or a chosen subset) over the train
and validation splits and writes one JSON model file (:mod:`landsafe.fusion.model`,
never pickle) with one pipeline per set:

* train split: fuzzy breakpoints fitted per tier (training quantiles of the
  texture / camera-roughness features), Bayes per tier and the ceiling engine
  per tier, both on the training targets of :mod:`~landsafe.datasets.evaluation.targets`
  (binary cells once, area cells twice with their safe / unsafe area weights);
* val split: learned stacking per tier, isotonic calibrators and operating
  points per tier x score (:func:`operating_point`), against the binary target
  ``cell_targets(...)["safe"]``.

Labels are ``sample.labels`` (pose-consistent). :func:`load_calibrators` and
:func:`load_operating_points` read a feature set's parts back from a model.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from landsafe.datasets.evaluation.metrics import IsotonicCalibrator, roc_auc
from landsafe.datasets.evaluation.targets import cell_targets, training_targets
from landsafe.datasets.progress import progress_bar
from landsafe.datasets.reader import open_dataset
from landsafe.datasets.recipe import load_recipe
from landsafe.fusion.bayes import TieredBayes
from landsafe.fusion.ceiling import CeilingEngine
from landsafe.fusion.decision import LearnedFusion
from landsafe.fusion.model import MODEL_SCHEMA, MODEL_VERSION, feature_set_model
from landsafe.fusion.names import (
    DEFAULT_FEATURE_SET,
    ENGINES,
    FEATURE_SETS,
    PRINTED_FORM_SETS,
    SCORES,
    check_feature_set,
)
from landsafe.fusion.pipeline import OnboardPipeline
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.fileio import atomic_write_text, json_safe
from landsafe.terrain.lander import LanderSpec
from landsafe.terrain.paths import safe_file

__all__ = ["TARGET_FALSE_SAFE", "load_calibrators", "load_operating_points", "operating_point",
           "train"]

#: The operating points' target: at most 1 % of the unsafe val cells called safe.
TARGET_FALSE_SAFE = 0.01


def load_calibrators(model, feature_set: str | None = None) -> dict:
    """``{score: {tier (str): IsotonicCalibrator}}`` of one feature set (None: the default)."""
    _, part = feature_set_model(model, feature_set)
    return {e: {t: IsotonicCalibrator.from_dict(d) for t, d in by_tier.items()}
            for e, by_tier in part.calibrators.items()}


def load_operating_points(model, feature_set: str | None = None) -> dict:
    """``{tier (str): {score: operating point}}`` of one feature set (None: the default)."""
    _, part = feature_set_model(model, feature_set)
    return {t: {s: op.to_dict() for s, op in by.items()}
            for t, by in part.operating_points.items()}


def operating_point(scores, safe, target: float = TARGET_FALSE_SAFE) -> dict:
    """The lowest threshold whose false-safe rate is <= ``target`` (cells called safe: score >= t).

    The false-safe rate (unsafe cells called safe / unsafe cells) does not grow
    with the threshold, so the lowest admissible threshold keeps the most safe
    cells. ``val_safe_kept`` is the share of safe cells called safe. Without
    unsafe cells every cell is called safe; where even the highest score lets
    through too many unsafe cells, none is (threshold just above the maximum).
    """
    s = np.asarray(scores, float).ravel()
    y = np.asarray(safe, bool).ravel()
    ok = np.isfinite(s)
    s, y = s[ok], y[ok]
    if s.size == 0:
        raise LandsafeError("operating_point: no finite scores")
    n_unsafe, n_safe = int((~y).sum()), int(y.sum())
    order = np.argsort(-s, kind="stable")
    ss, yy = s[order], y[order]
    cu = np.cumsum(~yy)                   # unsafe cells with score >= ss[k] (before ties)
    cs = np.cumsum(yy)
    last = np.r_[ss[1:] != ss[:-1], True]  # end of each tie group: threshold = that value
    fs = cu / n_unsafe if n_unsafe else np.zeros(ss.size)
    good = np.flatnonzero(last & (fs <= target + 1e-12))
    if good.size:
        k = good[-1]
        t, vfs, kept = float(ss[k]), float(fs[k]), float(cs[k] / n_safe) if n_safe else 0.0
    else:
        t, vfs, kept = float(np.nextafter(ss[0], np.inf)), 0.0, 0.0
    return {"threshold": t, "target_false_safe": float(target), "val_false_safe": vfs,
            "val_safe_kept": kept, "val_cells": int(s.size), "val_unsafe": n_unsafe}


# --------------------------------------------------------------------------- collection
def _collect(samples, pipeline: OnboardPipeline, bar, description):
    """Per tier: list of dicts (features, labels, observed, context, cell_m, footprint_m)."""
    out = {1: [], 2: [], 3: []}
    task = bar.add_task(description, total=len(samples))
    for sample in samples:
        obs, meta, grid, lander = sample.onboard_inputs()
        fs = pipeline.extract(obs, meta, grid, lander)
        out[int(meta["tier"])].append({
            "features": fs, "labels": sample.labels, "observed": np.asarray(fs.observed, bool),
            "context": pipeline.context(meta, fs.aux, lander), "cell_m": float(grid.cell),
            "footprint_m": LanderSpec.coerce(lander).footprint_diameter_m})
        bar.advance(task)
    return out


def _assessable(fr) -> np.ndarray:
    """The frame's truth-assessable cells (all cells for labels made before the mask)."""
    a = getattr(fr["labels"], "assessable", None)
    return np.ones_like(fr["observed"]) if a is None else np.asarray(a, bool)


def _training_rows(frames, names, max_rows, rng):
    """Feature matrix (mapping name -> rows), targets and weights of the observed cells."""
    cols = {n: [] for n in names}
    ys, ws = [], []
    for fr in frames:
        y, w, idx = training_targets(fr["labels"], fr["cell_m"], fr["footprint_m"],
                                     cells=fr["observed"])
        for n in names:
            v = fr["features"].get(n)
            cols[n].append(np.asarray(v, float).ravel()[idx] if v is not None
                           else np.full(idx.size, np.nan))
        ys.append(y)
        ws.append(w)
    X = {n: np.concatenate(v) for n, v in cols.items()}
    y, w = np.concatenate(ys), np.concatenate(ws)
    if y.size > max_rows:
        keep = rng.choice(y.size, max_rows, replace=False)
        X, y, w = {n: v[keep] for n, v in X.items()}, y[keep], w[keep]
    return X, y, w


def _fit_breakpoints(pipeline: OnboardPipeline, tr, lines):
    """Per tier, training quantiles of the quantile-mode variables (and camera roughness)."""
    fz = pipeline.fuzzy
    for tier, frames in tr.items():
        for f in FEATURE_SETS[pipeline.feature_set][tier]:
            var = fz.veto_variable(f) if fz.form == "veto" else f
            if var not in fz.membership or not (fz.membership[var].get("mode") == "quantile"
                                                or var == "camera_roughness"):
                continue
            vals = [np.asarray(fr["features"][f], float)[fr["observed"]] for fr in frames
                    if fr["features"].get(f) is not None]
            vals = np.concatenate(vals) if vals else np.zeros(0)
            if np.isfinite(vals).any():
                pts = fz.fit_breakpoints(var, tier, vals)
                lines.append(f"  tier {tier}: fuzzy {var} breakpoints = training quantiles "
                             + ", ".join(f"{v:.3g}" for v in pts))


def _train_set(name, train_s, val_s, dataset_dir, *, max_cells, seed, target_false_safe, bar,
               lines, form=None):
    rng = np.random.default_rng(seed)
    if form == "printed" and name not in PRINTED_FORM_SETS:
        form = None  # the printed tables read Table 3: this set keeps its default form
    pipeline = OnboardPipeline.default(feature_set=name, form=form)
    lines.append(f"feature set {name!r} (fuzzy / evidential form {pipeline.fuzzy.form})")
    tr = _collect(train_s, pipeline, bar, f"{name} train: features")
    va = _collect(val_s, pipeline, bar, f"{name} val: features") if val_s else {}
    _fit_breakpoints(pipeline, tr, lines)
    data = {}
    ceiling = CeilingEngine(name, seed=seed)
    provenance = {"dataset": str(Path(dataset_dir).resolve()), "feature_set": name,
                  "train_frames": {}, "train_rows": {}, "train_safe_weight": {}}
    for tier in (1, 2, 3):
        if not tr[tier]:
            lines.append(f"  tier {tier}: no training frames; no Bayes or ceiling model")
            continue
        names = FEATURE_SETS[name][tier]
        X, y, w = _training_rows(tr[tier], names, max_cells, rng)
        if y.size == 0 or y.all() or not y.any():
            lines.append(f"  tier {tier}: {y.size} training rows of one class only; "
                         "no Bayes or ceiling model")
            continue
        data[tier] = (X, y, w)
        ceiling.fit(tier, np.column_stack([X[n] for n in names]), y, sample_weight=w)
        provenance["train_frames"][str(tier)] = len(tr[tier])
        provenance["train_rows"][str(tier)] = int(y.size)
        provenance["train_safe_weight"][str(tier)] = float(w[y == 1].sum() / w.sum())
        lines.append(f"  tier {tier}: Bayes and ceiling on {len(tr[tier])} frames, {y.size} "
                     f"rows ({w[y == 1].sum() / w.sum():.0%} safe weight)")
    if not data:
        raise LandsafeError(f"{dataset_dir}: no tier has training cells of both classes")
    try:
        recipe = load_recipe(Path(dataset_dir) / "recipe.toml")
        provenance["recipe"], provenance["recipe_hash"] = recipe.name, recipe.hash
    except LandsafeError:  # provenance only; a dataset without a readable recipe still trains
        pass
    pipeline.bayes = TieredBayes(feature_set=name).fit(data, provenance=provenance)
    pipeline.ceiling = ceiling
    for t, m in sorted(pipeline.bayes.models.items()):
        if m.dropped or m.transforms:
            lines.append(f"  tier {t}: Bayes dropped {m.dropped or 'none'}, log1p of "
                         f"{sorted(m.transforms) or 'none'}")

    learned, calibrators, ops, val_report = {}, {}, {}, {}
    for tier, frames in sorted(va.items()):
        if not frames:
            continue
        y = np.concatenate([cell_targets(fr["labels"], fr["cell_m"], fr["footprint_m"])
                            ["safe"][fr["observed"]] for fr in frames])
        per = [pipeline.assess(fr["features"], fr["context"], fr["observed"])[0]
               for fr in frames]
        single = {e: np.concatenate([s[e][fr["observed"]] for s, fr in zip(per, frames,
                                                                           strict=True)])
                  for e in ENGINES}
        if y.size and y.any() and not y.all():
            lf = LearnedFusion(engines=ENGINES).fit(
                single, y.astype(int), provenance={"split": "val", "tier": tier,
                                                   "cells": int(y.size)})
            learned[tier] = pipeline.learned[tier] = lf
        else:
            lines.append(f"  tier {tier}: val cells of one class only; learned fusion = avg")
        allv = {e: [] for e in SCORES}
        for fr in frames:  # every score again, now that the learned fusion exists
            scores, _ = pipeline.assess(fr["features"], fr["context"], fr["observed"])
            for e in SCORES:
                allv[e].append(scores[e][fr["observed"]])
        # Operating points on the cells whose hazards the sensors resolve (tier 3:
        # where camera and lidar saw the footprint reach), the cells a lander would
        # choose among; tiers without assessable cells (1-2) use every observed cell.
        ass = np.concatenate([_assessable(fr)[fr["observed"]] for fr in frames])
        op_cells = "assessable" if ass.any() else "observed"
        if not ass.any():
            ass = np.ones_like(ass)
        t = str(tier)
        val_report[t], ops[t] = {}, {}
        for e in SCORES:
            s = np.concatenate(allv[e])
            ok = np.isfinite(s)
            if ok.sum() == 0:
                continue
            calibrators.setdefault(e, {})[t] = IsotonicCalibrator().fit(s[ok], y[ok])
            val_report[t][e] = roc_auc(s[ok], y[ok])
            if (ok & ass).any():
                ops[t][e] = {**operating_point(s[ok & ass], y[ok & ass], target_false_safe),
                             "cells": op_cells}
        aucs = ", ".join(f"{e} {v:.3f}" for e, v in val_report[t].items() if math.isfinite(v))
        lines.append(f"  tier {tier}: val ROC-AUC (unsafe positive) {aucs or 'undefined'}")
        kept = ", ".join(f"{e} {o['val_safe_kept']:.0%}" for e, o in ops[t].items())
        lines.append(f"  tier {tier}: safe cells kept at <= {target_false_safe:.0%} false-safe "
                     f"(val, {op_cells} cells) {kept}")
    ev = pipeline.evidential
    return {
        "fuzzy": pipeline.fuzzy.to_dict(),
        "bayes": pipeline.bayes.to_dict(),
        "evidential": {"form": ev.form, "score": ev.score, "reliability": dict(ev.reliability),
                       "use_certainty": ev.use_certainty},
        "weights": pipeline.weights,
        "learned": {str(t): lf.to_dict() for t, lf in learned.items()},
        "ceiling": ceiling.to_dict() if ceiling.models else None,
        "calibrators": {e: {t: c.to_dict() for t, c in by.items()}
                        for e, by in calibrators.items()},
        "operating_points": ops,
        "validation_roc_auc": val_report,
        "provenance": {**provenance, "val_frames": {str(t): len(f) for t, f in va.items()}},
    }


def train(dataset_dir: str | Path, out: str | Path, *, feature_sets: Sequence[str] | None = None,
          max_cells: int = 200_000, seed: int = 0, target_false_safe: float = TARGET_FALSE_SAFE,
          form: str | None = None, progress: bool = True) -> dict:
    """Fit every chosen feature set's pipeline (train split) and its val-side parts.

    Parameters
    ----------
    dataset_dir : path
        A dataset built by ``landsafe dataset build``.
    out : path
        Model JSON to write.
    feature_sets : sequence of str, optional
        Which sets to train (default all of ``FEATURE_SETS``).
    max_cells : int
        At most this many training rows per tier and set (uniform random subsample).
    target_false_safe : float
        The operating points' false-safe target on val (0.01).
    form : {"veto", "printed"}, optional
        Fuzzy and evidential engine form (default: each set's ``DEFAULT_FORM``,
        the veto form; ``printed`` is the paper as printed and applies to the
        sets whose features the printed tables read, ``PRINTED_FORM_SETS``: the
        ``paper`` set; the others keep their default).

    Returns
    -------
    dict with ``model`` (what was written) and ``lines`` (a printable summary).
    """
    names = list(FEATURE_SETS) if feature_sets is None else list(dict.fromkeys(feature_sets))
    if not names:
        raise LandsafeError("feature_sets: empty; expected some of " + ", ".join(FEATURE_SETS))
    for n in names:
        check_feature_set(n)
    ds = open_dataset(dataset_dir)
    train_s, val_s = list(ds.split("train")), list(ds.split("val"))
    if not train_s:
        raise LandsafeError(f"{dataset_dir}: the train split is empty; nothing to train on")
    lines: list = []
    sets = {}
    with progress_bar(progress) as bar:
        for n in names:
            sets[n] = _train_set(n, train_s, val_s, dataset_dir, max_cells=max_cells, seed=seed,
                                 target_false_safe=target_false_safe, bar=bar, lines=lines,
                                 form=form)
    model = {
        "schema": MODEL_SCHEMA, "schema_version": MODEL_VERSION,
        "default_feature_set": DEFAULT_FEATURE_SET if DEFAULT_FEATURE_SET in sets else names[0],
        "feature_sets": sets,
        "provenance": {"dataset": str(Path(dataset_dir).resolve()), "seed": int(seed),
                       "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())},
    }
    out = Path(out)  # a link at --out is refused, not replaced (its folder is the user's)
    atomic_write_text(safe_file(out.parent, out.name),
                      json.dumps(json_safe(model), indent=1, allow_nan=False))
    return {"model": model, "lines": lines}
