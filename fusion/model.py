"""The onboard model file that ``landsafe train`` writes and the onboard chain loads.

One JSON object (never pickle), one pipeline per feature set::

    {"schema": "landsafe.model", "schema_version": 2,
     "default_feature_set": "landsafe",
     "feature_sets": {
       "landsafe": {
         "fuzzy": FuzzyEngine.to_dict(),           # form, per-tier breakpoints (train)
         "bayes": TieredBayes.to_dict(),           # per tier, train split, sample weights
         "evidential": {"form", "score", "reliability", "use_certainty"},
         "weights": {"fuzzy", "bayes", "evidential"} or null,   # Eq. 18 (null: 1/3 each)
         "learned": {"1": LearnedFusion.to_dict(), ...},       # val split, per tier
         "ceiling": CeilingEngine.to_dict() or null,           # skops bytes, base64
         "calibrators": {SCORE: {"1": {"x", "y", "n_fit"}}},   # isotonic, val split
         "operating_points": {"1": {SCORE: {"threshold", "target_false_safe",
                                            "val_false_safe", "val_safe_kept"}}},
         "validation_roc_auc": {...}},
       "paper": {...}},
     "provenance": {...}}

A cell is called safe when its score >= the operating point's threshold,
chosen on the val split (:mod:`landsafe.datasets.evaluation.train`).
:class:`~landsafe.fusion.pipeline.OnboardPipeline` reads the engine parts;
the calibrators, operating points and validation figures belong to the evaluation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

from landsafe.fusion._modelio import read_model
from landsafe.fusion.names import FEATURE_SETS, SCORES, TIER_KEYS
from landsafe.terrain.config import ConfigError, LandsafeError

__all__ = ["FEATURE_SET_KEYS", "MODEL_SCHEMA", "MODEL_VERSION", "check_model", "feature_set_model",
           "load_model"]

MODEL_SCHEMA = "landsafe.model"
MODEL_VERSION = 2

#: What every ``model["feature_sets"][name]`` holds.
FEATURE_SET_KEYS = ("fuzzy", "bayes", "evidential", "learned", "ceiling", "calibrators",
                    "operating_points")


def _check_operating_points(ops, where: str) -> None:
    if not isinstance(ops, Mapping):
        raise ConfigError(f"{where}: expected an object tier -> score -> operating point")
    for tier, by_score in ops.items():
        if tier not in TIER_KEYS or not isinstance(by_score, Mapping):
            raise ConfigError(f"{where}.{tier}: expected a tier in {list(TIER_KEYS)} mapping "
                              "scores to operating points")
        for score, op in by_score.items():
            w = f"{where}.{tier}.{score}"
            if score not in SCORES:
                raise ConfigError(f"{w}: unknown score; expected one of {list(SCORES)}")
            if not isinstance(op, Mapping):
                raise ConfigError(f"{w}: expected an object with threshold, target_false_safe, "
                                  "val_false_safe, val_safe_kept")
            for key in ("threshold", "target_false_safe", "val_false_safe", "val_safe_kept"):
                v = op.get(key)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ConfigError(f"{w}.{key}: {v!r} is not allowed; expected a finite "
                                      "number")


def check_model(model) -> None:
    """Raise ConfigError unless ``model`` is a ``landsafe.model`` of this version.

    Checks the schema, the version, ``default_feature_set`` and, for every entry
    of ``feature_sets``, that it names a feature set and holds every key of
    :data:`FEATURE_SET_KEYS` with well-formed operating points.
    """
    if not isinstance(model, Mapping) or model.get("schema") != MODEL_SCHEMA:
        got = model.get("schema") if isinstance(model, Mapping) else type(model).__name__
        raise ConfigError(f"model: schema {got!r} is not allowed; expected {MODEL_SCHEMA!r} "
                          "(a file written by `landsafe train`)")
    if model.get("schema_version") != MODEL_VERSION:
        raise ConfigError(f"model: schema_version {model.get('schema_version')!r} is not "
                          f"allowed; expected {MODEL_VERSION} (retrain with `landsafe train`)")
    sets = model.get("feature_sets")
    if not isinstance(sets, Mapping) or not sets:
        raise ConfigError("model: feature_sets missing or empty; expected an object "
                          f"feature set -> pipeline ({', '.join(FEATURE_SETS)})")
    for name, part in sets.items():
        if name not in FEATURE_SETS:
            raise ConfigError(f"model: feature_sets.{name}: unknown feature set; expected one "
                              f"of {', '.join(FEATURE_SETS)}")
        if not isinstance(part, Mapping):
            raise ConfigError(f"model: feature_sets.{name}: expected an object with keys "
                              f"{', '.join(FEATURE_SET_KEYS)}")
        missing = [k for k in FEATURE_SET_KEYS if k not in part]
        if missing:
            raise ConfigError(f"model: feature_sets.{name}: missing key(s) {missing}")
        for key in ("fuzzy", "bayes", "evidential", "learned", "calibrators"):
            if not isinstance(part[key], Mapping):
                raise ConfigError(f"model: feature_sets.{name}.{key}: expected an object")
        if part["ceiling"] is not None and not isinstance(part["ceiling"], Mapping):
            raise ConfigError(f"model: feature_sets.{name}.ceiling: expected an object or null")
        _check_operating_points(part["operating_points"],
                                f"model: feature_sets.{name}.operating_points")
    default = model.get("default_feature_set")
    if default not in sets:
        raise ConfigError(f"model: default_feature_set {default!r} is not one of the model's "
                          f"feature sets {sorted(sets)}")


def feature_set_model(model: Mapping, feature_set: str | None = None) -> tuple[str, Mapping]:
    """``(name, model["feature_sets"][name])``; ``None`` = the model's default set."""
    check_model(model)
    name = model["default_feature_set"] if feature_set is None else feature_set
    if name not in model["feature_sets"]:
        raise ConfigError(f"feature_set = {name!r}: this model has {sorted(model['feature_sets'])}"
                          " (train it with `landsafe train --feature-sets ...`)")
    return name, model["feature_sets"][name]


def load_model(path: str | Path) -> dict:
    """Read and check a model file written by ``landsafe train``."""
    path = Path(path)
    if not path.exists():
        raise LandsafeError(f"model {path}: no such file; run `landsafe train` first")
    model = read_model(path, what="model")
    check_model(model)
    return model
