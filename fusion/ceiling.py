"""The ceiling engine: gradient-boosted trees on the same features, per tier.

How much the features can tell, as a yardstick beside the paper's engines:
scikit-learn's ``HistGradientBoostingClassifier`` per tier on the tier's
features (NaN = missing, handled natively by the trees), fitted with the
training targets' sample weights (:mod:`landsafe.datasets.evaluation.targets`).
Its score is P(safe) (score name ``"ceiling"`` in ``SCORES``); it is reported
beside the engines and is never an input to the decision fusions.

Saved without pickle: each tier's model is written by ``skops.io.dumps`` and
read by ``skops.io.loads`` with an explicit list of trusted types
(:data:`TRUSTED_TYPES`); a file naming any other type is refused with a
ConfigError before anything is built from it. The bytes travel base64-encoded
inside the model JSON.
"""

from __future__ import annotations

import base64
import zipfile
from collections.abc import Mapping

import numpy as np

from landsafe.fusion.certainty import apply_observed, context_tier, resolve_context
from landsafe.fusion.model_schema import CEILING_SCHEMA, CEILING_VERSION, CeilingModel
from landsafe.fusion.names import FEATURE_SETS, check_feature_set, check_tier
from landsafe.terrain.config import ConfigError, LandsafeError

__all__ = ["CeilingEngine", "TRUSTED_TYPES"]

SCHEMA = CEILING_SCHEMA
SCHEMA_VERSION = CEILING_VERSION

#: The only types a ceiling file may contain beyond skops' own safe defaults.
TRUSTED_TYPES: tuple[str, ...] = (
    "sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor",
)

#: Trees and learning rate: small enough to fit in seconds on 10^5 cells. Early
#: stopping on a 10 % stratified hold-out of the training rows (no change in the
#: loss for 10 rounds) keeps the model, the file and the per-frame time small.
DEFAULT_PARAMS = {"max_iter": 200, "max_leaf_nodes": 15, "learning_rate": 0.1,
                  "min_samples_leaf": 40, "l2_regularization": 1.0, "early_stopping": True,
                  "validation_fraction": 0.1, "n_iter_no_change": 10}


def _loads(data: bytes):
    import skops.io as sio

    untrusted = [t for t in sio.get_untrusted_types(data=data) if t not in TRUSTED_TYPES]
    if untrusted:
        raise ConfigError(f"ceiling model: refusing untrusted types {untrusted}; allowed "
                          f"beyond skops' defaults: {list(TRUSTED_TYPES)}")
    return sio.loads(data, trusted=list(TRUSTED_TYPES))


class CeilingEngine:
    """One ``HistGradientBoostingClassifier`` per tier on the feature set's features.

    Parameters
    ----------
    feature_set : {"paper", "landsafe"}
    params : mapping, optional
        Replaces entries of :data:`DEFAULT_PARAMS`.
    seed : int
    """

    def __init__(self, feature_set: str = "landsafe", *, params: Mapping | None = None,
                 seed: int = 0):
        self.feature_set = check_feature_set(feature_set)
        self.params = {**DEFAULT_PARAMS, **dict(params or {})}
        self.seed = int(seed)
        self.models: dict = {}
        self.provenance: dict = {}

    def features(self, tier: int) -> tuple[str, ...]:
        return FEATURE_SETS[self.feature_set][check_tier(tier)]

    def _matrix(self, features: Mapping, tier: int):
        names = self.features(tier)
        given = [np.asarray(features[n], float) for n in names if features.get(n) is not None]
        if not given:
            raise LandsafeError(f"ceiling: none of the tier-{tier} features {list(names)} given")
        shape = given[0].shape
        cols = [np.asarray(features[n], float).reshape(-1) if features.get(n) is not None
                else np.full(int(np.prod(shape)), np.nan) for n in names]
        return np.stack(cols, axis=1), shape

    def fit(self, tier: int, X, y, *, sample_weight=None) -> CeilingEngine:
        """Fit tier ``tier`` on ``X`` (mapping name -> (n,) or (n, d) array), ``y`` 1 = safe."""
        from sklearn.ensemble import HistGradientBoostingClassifier

        tier = check_tier(tier)
        M = X if not isinstance(X, Mapping) else self._matrix(X, tier)[0]
        y = np.asarray(y).reshape(-1).astype(int)
        if len(np.unique(y)) < 2:
            raise LandsafeError(f"ceiling tier {tier}: needs both safe and unsafe cells")
        model = HistGradientBoostingClassifier(random_state=self.seed, **self.params)
        self.models[tier] = model.fit(M, y, sample_weight=sample_weight)
        return self

    def predict_safety(self, features: Mapping, tier: int) -> np.ndarray:
        """P(safe) over the grid; NaN where every feature is missing."""
        try:
            model = self.models[int(tier)]
        except KeyError:
            raise ConfigError(f"ceiling: no model for tier {tier}; this one has tiers "
                              f"{sorted(self.models)}") from None
        M, shape = self._matrix(features, int(tier))
        p = model.predict_proba(M)[:, list(model.classes_).index(1)]
        p = np.where(np.isfinite(M).any(axis=1), p, np.nan)
        return p.reshape(shape)

    def assess(self, features: Mapping, context: Mapping | None = None) -> np.ndarray:
        context = resolve_context(features, context)
        return apply_observed(self.predict_safety(features, context_tier(context, features)),
                              context)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        import skops.io as sio

        return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION,
                "feature_set": self.feature_set, "params": self.params, "seed": self.seed,
                "format": "skops", "trusted_types": list(TRUSTED_TYPES),
                "tiers": {str(t): {"features": list(self.features(t)),
                                   "skops_base64": base64.b64encode(sio.dumps(m)).decode("ascii")}
                          for t, m in sorted(self.models.items())},
                "provenance": self.provenance}

    @classmethod
    def from_dict(cls, data) -> CeilingEngine:
        """The engine of a :class:`~landsafe.fusion.model_schema.CeilingModel` (or its dict,
        validated first: ConfigError naming the key); the trees are read by skops with the
        trusted types only."""
        m = CeilingModel.check(data, source="ceiling model")
        obj = cls(m.feature_set, params=m.params, seed=m.seed)
        for t, d in m.tiers.items():
            try:
                raw = base64.b64decode(d.skops_base64, validate=True)
            except ValueError as exc:
                raise ConfigError(f"ceiling model: tiers.{t}.skops_base64: not base64 "
                                  f"({exc})") from None
            try:
                obj.models[int(t)] = _loads(raw)
            except ConfigError:
                raise
            except (ValueError, TypeError, KeyError, OSError, zipfile.BadZipFile) as exc:
                raise ConfigError(f"ceiling model: tiers.{t}.skops_base64: unreadable skops "
                                  f"data ({type(exc).__name__}: {exc})") from None
        obj.provenance = dict(m.provenance)
        return obj
