"""The onboard model file that ``landsafe train`` writes and the onboard chain loads.

One JSON object (never pickle)::

    {"schema": "landsafe.model", "schema_version": 1,
     "fuzzy": FuzzyEngine.to_dict(),            # camera breakpoints from train f3
     "bayes": TieredBayes.to_dict(),            # one naive Bayes per tier, train split
     "evidential": {"score", "reliability", "use_certainty"},
     "weights": {"fuzzy", "bayes", "evidential"},          # Eq. 18
     "learned": {"1": LearnedFusion.to_dict(), ...},     # val split, per tier
     "calibrators": {SCORE: {"1": {"x", "y", "n_fit"}}},   # isotonic, val split (evaluation)
     "validation_roc_auc": {...}, "provenance": {...}}

:class:`~landsafe.fusion.pipeline.OnboardPipeline` reads the engine parts;
the calibrators and the validation figures belong to the evaluation.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from landsafe.fusion._modelio import read_model
from landsafe.terrain.config import ConfigError, LandsafeError

__all__ = ["MODEL_SCHEMA", "MODEL_VERSION", "check_model", "load_model"]

MODEL_SCHEMA = "landsafe.model"
MODEL_VERSION = 1


def check_model(model) -> None:
    """Raise ConfigError unless ``model`` is a ``landsafe.model`` of this version."""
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
    """Read and check a model file written by ``landsafe train``."""
    path = Path(path)
    if not path.exists():
        raise LandsafeError(f"model {path}: no such file; run `landsafe train` first")
    model = read_model(path, what="model")
    check_model(model)
    return model
