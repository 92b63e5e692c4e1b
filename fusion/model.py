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

The file's schema, with the physical range of every parameter, is defined once
in :mod:`landsafe.fusion.model_schema` (:class:`ModelFile`); :func:`load_model`
reads a file at the boundary and validates it, and the engines are built from
the validated parts only.
"""

from __future__ import annotations

from pathlib import Path

from landsafe.fusion.model_schema import MODEL_SCHEMA, MODEL_VERSION, FeatureSetModel, ModelFile
from landsafe.terrain.config import ConfigError

__all__ = ["FEATURE_SET_KEYS", "MODEL_SCHEMA", "MODEL_VERSION", "ModelFile", "check_model",
           "feature_set_model", "load_model"]

#: What every ``model["feature_sets"][name]`` holds.
FEATURE_SET_KEYS = ("fuzzy", "bayes", "evidential", "learned", "ceiling", "calibrators",
                    "operating_points")


def check_model(model, *, source: str = "model") -> ModelFile:
    """``model`` (a dict as read from a file, or a :class:`ModelFile`) validated.

    Raises
    ------
    ConfigError
        One line ``source: key path: value: expected`` for the first value that breaks
        the schema (:mod:`landsafe.fusion.model_schema`).
    """
    return ModelFile.check(model, source=source)


def feature_set_model(model, feature_set: str | None = None) -> tuple[str, FeatureSetModel]:
    """``(name, its validated part)`` of a model (dict or ModelFile); ``None`` = the default set."""
    model = check_model(model)
    name = model.default_feature_set if feature_set is None else feature_set
    if name not in model.feature_sets:
        raise ConfigError(f"feature_set = {name!r}: this model has {sorted(model.feature_sets)}"
                          " (train it with `landsafe train --feature-sets ...`)")
    return name, model.feature_sets[name]


def load_model(path: str | Path) -> ModelFile:
    """Read and validate a model file written by ``landsafe train``.

    The file is read at the boundary (size, UTF-8, depth, duplicate keys,
    non-finite numbers: :func:`~landsafe.fusion._modelio.read_json_file`) and
    validated against :class:`ModelFile`; every failure is one ConfigError line
    naming the file, the key path, the value and what was expected.
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such file; run `landsafe train` first")
    return ModelFile.read(path, what="model")
