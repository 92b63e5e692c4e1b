"""``landsafe train`` and the onboard pipeline the evaluation runs.

:class:`OnboardPipeline` is the whole onboard chain for one frame: features
(:func:`landsafe.fusion.extract_features`, paper section 3) -> the fuzzy
(Eq. 9), naive-Bayes (Eq. 13) and Dempster-Shafer (Eqs. 14-15) engines ->
decision fusion min / max / avg (Eqs. 16-18) and the learned stacking. It
reads only what a spacecraft has: the sensor arrays, the onboard frame meta
and the lander spec; never ``sample.truth`` or ``sample.labels``.

:func:`train` fits what has to be learned and writes one JSON model file
(never pickle)::

    {"schema": "landsafe.model", "schema_version": 1,
     "fuzzy": FuzzyEngine.to_dict(),            # camera breakpoints from train f3
     "bayes": TieredBayes.to_dict(),            # one naive Bayes per tier, train split
     "evidential": {"score", "reliability", "use_certainty"},
     "weights": {"fuzzy", "bayes", "evidential"},          # Eq. 18
     "learned": {"1": LearnedFusion.to_dict(), ...},     # val split, per tier
     "calibrators": {ENGINE: {"1": {"x", "y", "n_fit"}}},  # isotonic, val split
     "provenance": {...}}
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from landsafe.datasets import metrics as M
from landsafe.datasets.io import atomic_write_text, json_safe
from landsafe.datasets.metrics import ENGINES, SENSORS, SINGLE_ENGINES
from landsafe.terrain.config import ConfigError, LandsafeError

__all__ = [
    "MODEL_SCHEMA",
    "PipelineOutput",
    "OnboardPipeline",
    "load_model",
    "frame_inputs",
    "train",
    "assess_sample",
    "progress_bar",
]

MODEL_SCHEMA = "landsafe.model"
MODEL_VERSION = 1


def progress_bar(enabled: bool = True):
    """A rich progress bar with ETA (disabled: a no-op stand-in with the same methods)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                    disable=not enabled, transient=False)


# --------------------------------------------------------------------------- inputs
def frame_inputs(sample) -> tuple:
    """The onboard inputs of a dataset sample: ``(observation, onboard_meta, grid, lander)``."""
    obs = sample.observation
    meta = getattr(obs, "meta", None) or sample.meta.get("onboard", {})
    lander = sample.meta.get("lander") or {}
    return obs, meta, sample.grid, lander


def _safe_mask(labels) -> np.ndarray:
    safe = labels["safe"] if isinstance(labels, Mapping) else labels.safe
    return np.asarray(safe, dtype=bool)


def _split_features(result, tier: int):
    """(features, aux, observed) from what ``extract_features`` returns.

    A :class:`landsafe.fusion.features.FeatureSet` (a mapping of the feature
    grids with ``.aux`` and ``.observed``), or a plain mapping of grids (aux
    under ``aux``, the mask under ``observed``; derived from the features if absent).
    """
    from landsafe.fusion import FEATURES_BY_TIER

    names = tuple(FEATURES_BY_TIER[tier])
    if hasattr(result, "features") and hasattr(result, "observed"):
        raw = dict(result.features)
        aux = dict(getattr(result, "aux", None) or {})
        observed = result.observed
    else:
        raw = dict(result)
        aux = dict(raw.pop("aux", None) or {})
        observed = raw.pop("observed", None)
    features = {k: np.asarray(raw[k], dtype=float) for k in names if raw.get(k) is not None}
    detections = {k: list(getattr(result, k, None) or []) for k in ("craters", "rocks")}
    if observed is None:
        observed = np.zeros(np.shape(next(iter(features.values()))), bool)
        for v in features.values():
            observed |= np.isfinite(v)
    return features, aux, np.asarray(observed, dtype=bool), detections


#: Certainty inputs (landsafe.fusion.certainty) under the names of the feature
#: extractor's auxiliary layers (landsafe.fusion.features.AUX_LAYERS).
_CONTEXT_ALIASES = {
    "lidar_incidence": "incidence_angle",
    "radar_incidence": "incidence_angle",
    "lidar_range": "range_lidar",
    "radar_range": "range_radar",
    "camera_range": "range_camera",
}


# --------------------------------------------------------------------------- pipeline
@dataclass
class PipelineOutput:
    """Everything the onboard pipeline made for one frame.

    ``scores`` maps every engine and fusion (fuzzy, bayes, evidential, min, max,
    avg, learned) to a ``(ny, nx)`` grid, NaN outside ``observed``; ``layers``
    holds the evidential ``m_theta`` and ``conflict`` and the fuzzy per-sensor
    scores; ``timings`` seconds per stage; ``detections`` the crater and rock
    detections (image coordinates) behind the features.
    """

    tier: int
    features: dict
    aux: dict
    observed: np.ndarray
    scores: dict
    layers: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    detections: dict = field(default_factory=dict)


class OnboardPipeline:
    """Features -> three engines -> decision fusion, for one frame at a time.

    Parameters
    ----------
    fuzzy : landsafe.fusion.FuzzyEngine
    bayes : landsafe.fusion.bayes.TieredBayes
    evidential : landsafe.fusion.EvidentialEngine
    learned : {tier: LearnedFusion}, optional
        Per-tier stacking; a tier without one falls back to ``avg``.
    weights : {engine: float}, optional
        Eq. 18 weights (default 1/3 each).
    """

    def __init__(self, *, fuzzy, bayes, evidential, learned: Mapping | None = None,
                 weights: Mapping | None = None):
        self.fuzzy = fuzzy
        self.bayes = bayes
        self.evidential = evidential
        self.learned = {int(k): v for k, v in (learned or {}).items()}
        self.weights = dict(weights) if weights else None

    # construction ----------------------------------------------------------------------
    @classmethod
    def default(cls, bayes=None) -> OnboardPipeline:
        from landsafe.fusion import EvidentialEngine, FuzzyEngine
        from landsafe.fusion.bayes import TieredBayes

        fuzzy = FuzzyEngine()
        return cls(fuzzy=fuzzy, bayes=bayes or TieredBayes(),
                   evidential=EvidentialEngine(fuzzy=fuzzy))

    @classmethod
    def from_model(cls, model: Mapping) -> OnboardPipeline:
        from landsafe.fusion import EvidentialEngine, FuzzyEngine
        from landsafe.fusion.bayes import TieredBayes
        from landsafe.fusion.decision import LearnedFusion

        _check_model(model)
        fuzzy = FuzzyEngine.from_dict(model["fuzzy"])
        ev = model.get("evidential") or {}
        evidential = EvidentialEngine(score=ev.get("score", "betp"),
                                      reliability=ev.get("reliability"),
                                      use_certainty=ev.get("use_certainty", True), fuzzy=fuzzy)
        learned = {int(t): LearnedFusion.from_dict(d)
                   for t, d in (model.get("learned") or {}).items()}
        return cls(fuzzy=fuzzy, bayes=TieredBayes.from_dict(model["bayes"]),
                   evidential=evidential, learned=learned, weights=model.get("weights"))

    # stages ----------------------------------------------------------------------------
    def extract(self, observation, meta: Mapping, grid,
                lander=None) -> tuple[dict, dict, np.ndarray, dict]:
        """Features of the frame's tier, auxiliary layers, the observed mask, detections.

        ``lander`` (LanderSpec or its dict, the dataset's: the one its labels use)
        sets the rock-height limit of f5 and the footprint margin of the hazard
        maps f4/f5; without one the default LanderSpec's.
        """
        from landsafe.fusion import extract_features

        tier = int(meta["tier"])
        return _split_features(extract_features(observation, meta, grid,
                                                lander=lander or None), tier)

    @staticmethod
    def context(meta: Mapping, aux: Mapping, lander) -> dict:
        """The engines' context: tier, lander, onboard meta and the auxiliary layers.

        The layers are passed both under ``aux`` and at the top level, plus the
        names the certainty rules look up (``<sensor>_incidence``, ``range``).
        """
        layers = dict(aux)
        for name, src in _CONTEXT_ALIASES.items():
            if name not in layers and aux.get(src) is not None:
                layers[name] = aux[src]
        ranges = {s: layers[f"{s}_range"] for s in SENSORS if layers.get(f"{s}_range") is not None}
        return {**layers, "tier": int(meta["tier"]), "lander": lander, "meta": meta,
                "aux": dict(aux), "range": ranges}

    def assess(self, features: Mapping, context: Mapping, observed: np.ndarray,
               *, timings: dict | None = None) -> tuple[dict, dict]:
        """All engine and fusion scores (NaN outside ``observed``) and extra layers."""
        from landsafe.fusion import decision_fusion

        timings = {} if timings is None else timings
        mask = lambda s: np.where(observed, np.asarray(s, float), np.nan)  # noqa: E731
        scores, layers = {}, {}
        t = time.perf_counter()
        fl = self.fuzzy.assess_layers(features, context)
        scores["fuzzy"] = mask(fl["score"])
        timings["fuzzy"] = time.perf_counter() - t
        layers.update({f"fuzzy_{k}": v for k, v in fl.items() if k != "score"})
        t = time.perf_counter()
        tier = int(context["tier"])
        try:
            scores["bayes"] = mask(self.bayes.model(tier).predict_safety(features))
        except ConfigError:  # no Bayes model for this tier (nothing to train it on)
            scores["bayes"] = np.full(observed.shape, np.nan)
        timings["bayes"] = time.perf_counter() - t
        t = time.perf_counter()
        el = self.evidential.assess_layers(features, context)
        scores["evidential"] = mask(el["score"])
        timings["evidential"] = time.perf_counter() - t
        layers["m_theta"] = np.asarray(el["m_theta"], float)
        layers["conflict"] = np.asarray(el["conflict"], float)
        t = time.perf_counter()
        single = {e: scores[e] for e in SINGLE_ENGINES}
        scores["min"] = decision_fusion(single, "min")                      # Eq. 16
        scores["max"] = decision_fusion(single, "max")                      # Eq. 17
        scores["avg"] = decision_fusion(single, "avg", self.weights)        # Eq. 18
        model = self.learned.get(tier)
        scores["learned"] = (decision_fusion(single, "learned", model=model) if model
                             is not None else scores["avg"].copy())
        timings["decision_fusion"] = time.perf_counter() - t
        return {k: mask(v) for k, v in scores.items()}, layers

    def sensor_scores(self, features: Mapping, context: Mapping) -> dict:
        """The evidential score from each active sensor alone (for sensor agreement)."""
        meta = dict(context.get("meta") or {})
        tier = int(context["tier"])
        active = [s for s in meta.get("active", SENSORS) if s in SENSORS[:tier]]
        out = {}
        if len(active) < 2:
            return out
        for s in active:
            ctx = dict(context)
            ctx["meta"] = {**meta, "active": [s]}
            out[s] = np.asarray(self.evidential.assess(features, ctx), float)
        return out

    def run(self, observation, meta: Mapping, grid, lander) -> PipelineOutput:
        """The whole onboard chain for one frame (features timed as ``features``)."""
        t = time.perf_counter()
        features, aux, observed, detections = self.extract(observation, meta, grid, lander)
        timings = {"features": time.perf_counter() - t}
        ctx = self.context(meta, aux, lander)
        scores, layers = self.assess(features, ctx, observed, timings=timings)
        timings["total"] = sum(timings.values())
        return PipelineOutput(int(meta["tier"]), features, aux, observed, scores, layers,
                              timings, detections)


def _check_model(model) -> None:
    if not isinstance(model, Mapping) or model.get("schema") != MODEL_SCHEMA:
        got = model.get("schema") if isinstance(model, Mapping) else type(model).__name__
        raise ConfigError(f"model: schema {got!r} is not allowed; expected {MODEL_SCHEMA!r} "
                          "(a file written by `landsafe train`)")
    if model.get("schema_version") != MODEL_VERSION:
        raise ConfigError(f"model: schema_version {model.get('schema_version')!r} is not "
                          f"allowed; expected {MODEL_VERSION}")
    for key in ("fuzzy", "bayes"):
        if key not in model:
            raise ConfigError(f"model: missing key {key!r}")


def load_model(path: str | Path) -> dict:
    """Read and check a model JSON written by :func:`train`."""
    path = Path(path)
    try:
        model = json.loads(path.read_text())
    except FileNotFoundError:
        raise LandsafeError(f"model {path}: no such file; run `landsafe train` first") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"model {path}: not JSON ({exc})") from None
    _check_model(model)
    return model


def load_calibrators(model: Mapping) -> dict:
    """``{engine: {tier (str): IsotonicCalibrator}}`` from a model dict."""
    return {e: {t: M.IsotonicCalibrator.from_dict(d) for t, d in by_tier.items()}
            for e, by_tier in (model.get("calibrators") or {}).items()}


# --------------------------------------------------------------------------- training
def _open(dataset_dir):
    from landsafe.datasets.reader import open_dataset

    return open_dataset(dataset_dir)


def _collect_features(samples, pipeline: OnboardPipeline, progress, description):
    """Per tier: list of (features dict, safe, observed, context) of the given samples."""
    out = {1: [], 2: [], 3: []}
    task = progress.add_task(description, total=len(samples))
    for sample in samples:
        obs, meta, grid, lander = frame_inputs(sample)
        feats, aux, observed, _ = pipeline.extract(obs, meta, grid, lander)
        out[int(meta["tier"])].append(
            (feats, _safe_mask(sample.labels), observed, pipeline.context(meta, aux, lander)))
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
    from landsafe.fusion import FEATURES_BY_TIER
    from landsafe.fusion.bayes import TieredBayes
    from landsafe.fusion.decision import LearnedFusion

    ds = _open(dataset_dir)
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
        from landsafe.datasets.recipe import load_recipe

        recipe = load_recipe(Path(dataset_dir) / "recipe.toml")
        provenance["recipe"], provenance["recipe_hash"] = recipe.name, recipe.hash
    except Exception:  # provenance only; a dataset without its recipe still trains
        pass
    pipeline.bayes = TieredBayes().fit(data, provenance=provenance)

    # validation split: learned stacking per tier, then isotonic calibrators per engine x tier
    learned, calibrators, val_report = {}, {}, {}
    for tier, frames in sorted(va.items()):
        if not frames:
            continue
        per_engine = {e: [] for e in ENGINES}
        ys = []
        for feats, safe, observed, ctx in frames:
            scores, _ = pipeline.assess(feats, ctx, observed)
            for e in SINGLE_ENGINES:
                per_engine[e].append(scores[e][observed])
            ys.append(safe[observed])
        y = np.concatenate(ys)
        single = {e: np.concatenate(per_engine[e]) for e in SINGLE_ENGINES}
        if y.size and y.any() and not y.all():
            lf = LearnedFusion(engines=SINGLE_ENGINES).fit(
                single, y.astype(int), provenance={"split": "val", "tier": tier,
                                                   "cells": int(y.size)})
            learned[tier] = lf
            pipeline.learned[tier] = lf
            lines.append(f"tier {tier}: learned fusion on {y.size} val cells, weights "
                         + ", ".join(f"{e} {w:+.2f}" for e, w in zip(SINGLE_ENGINES, lf.coef_,
                                                                     strict=True))
                         + f", bias {lf.intercept_:+.2f}")
        else:
            lines.append(f"tier {tier}: val cells of one class only; learned fusion = avg")
        # scores of every engine on val (fusions recomputed now that learned exists)
        allv = {e: [] for e in ENGINES}
        for feats, _safe, observed, ctx in frames:
            scores, _ = pipeline.assess(feats, ctx, observed)
            for e in ENGINES:
                allv[e].append(scores[e][observed])
        val_report[str(tier)] = {}
        for e in ENGINES:
            s = np.concatenate(allv[e])
            ok = np.isfinite(s)
            if ok.sum() == 0:
                continue
            calibrators.setdefault(e, {})[str(tier)] = M.IsotonicCalibrator().fit(s[ok], y[ok])
            val_report[str(tier)][e] = M.roc_auc(s[ok], y[ok])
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


# --------------------------------------------------------------------------- assess
def open_sample(sample_dir: str | Path):
    """A :class:`landsafe.datasets.reader.Sample` for one sample folder."""
    from landsafe.datasets.reader import Sample

    sample_dir = Path(sample_dir)
    meta_path = sample_dir / "meta.json"
    if not meta_path.is_file():
        raise LandsafeError(f"{sample_dir}: not a sample folder (no meta.json)")
    meta = json.loads(meta_path.read_text())
    record = {"sample": meta.get("sample", sample_dir.name), "path": sample_dir.name,
              "split": meta.get("split", "?"), "tier": meta.get("tier", 0),
              "terrain": meta.get("terrain", "?")}
    return Sample(sample_dir.parent, record)


def assess_sample(sample_dir: str | Path, model_path: str | Path, *, top: int = 3) -> dict:
    """One frame through the onboard pipeline: per-engine summaries and the safest cells.

    Returns
    -------
    dict with ``output`` (PipelineOutput), ``safest`` (list of cells) and ``lines``.
    """
    from landsafe.terrain import SafetyGrid

    sample = open_sample(sample_dir)
    pipeline = OnboardPipeline.from_model(load_model(model_path))
    obs, meta, grid, lander = frame_inputs(sample)
    out = pipeline.run(obs, meta, grid, lander)
    g = grid if isinstance(grid, SafetyGrid) else SafetyGrid.from_dict(dict(grid))
    n_obs = int(out.observed.sum())
    lines = [f"sample {sample.id}: tier {out.tier}, sensors {', '.join(meta.get('active', []))}"
             f", grid {g.ny}x{g.nx} cells of {g.cell:g} m, {n_obs} observed, "
             f"{out.observed.size - n_obs} unobserved",
             f"{'engine':<11}{'mean':>7}{'HUNSAFE':>9}{'MUNSAFE':>9}{'MSAFE':>8}{'HSAFE':>8}"]
    for e in ENGINES:
        s = out.scores[e][out.observed]
        s = s[np.isfinite(s)]
        if not s.size:
            lines.append(f"{e:<11}{'—':>7}")
            continue
        bands = np.histogram(s, bins=[0, 0.25, 0.5, 0.75, 1.0 + 1e-9])[0] / s.size
        lines.append(f"{e:<11}{s.mean():7.3f}" + "".join(f"{b:>{w}.0%}" for b, w in
                                                        zip(bands, (9, 9, 8, 8), strict=True)))
    margin = M.footprint_margin_cells(float(lander.get("footprint_diameter_m", 0.0)), g.cell)
    elig = M.eligible_sites(out.observed, margin)
    key = "learned" if np.isfinite(out.scores["learned"]).any() else "avg"
    s = np.where(elig, out.scores[key], -np.inf)
    order = np.argsort(-s, axis=None, kind="stable")[:top]
    cx, cy = g.centers() if hasattr(g, "centers") else (None, None)
    safest = []
    lines.append(f"safest cells by {key} fusion (margin {margin} cells):")
    for flat in order:
        j, i = np.unravel_index(flat, s.shape)
        if not np.isfinite(s[j, i]):
            break
        x = float(np.asarray(cx)[j, i]) if cx is not None else g.x0 + (i + 0.5) * g.cell
        y = float(np.asarray(cy)[j, i]) if cy is not None else g.y0 + (j + 0.5) * g.cell
        cell = {"row": int(j), "col": int(i), "x": x, "y": y,
                **{e: float(out.scores[e][j, i]) for e in ENGINES}}
        safest.append(cell)
        lines.append(f"  cell (row {j}, col {i}) at x {x:.1f} m, y {y:.1f} m: "
                     + ", ".join(f"{e} {out.scores[e][j, i]:.2f}" for e in ENGINES))
    if not safest:
        lines.append("  none: no observed cell clears the lander-footprint margin")
    t = ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in out.timings.items())
    lines.append(f"time: {t}")
    return {"output": out, "safest": safest, "lines": lines}
