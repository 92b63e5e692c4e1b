"""The whole onboard chain for one frame: features, three engines, decision fusion.

:class:`OnboardPipeline` runs features (:func:`~landsafe.fusion.features.extract_features`,
paper section 3, for the pipeline's feature set) -> the fuzzy (Eq. 9 or veto),
naive-Bayes (Eq. 13) and Dempster-Shafer (Eqs. 14-15 or veto) engines -> decision
fusion min / max / avg (Eqs. 16-18), veto and the learned stacking; beside them
the ceiling engine (gradient boosting, never fused). It reads only what a
spacecraft has: the sensor arrays, the onboard frame meta and the lander spec;
never ground truth.

>>> pipeline = OnboardPipeline.from_model(load_model("build/models/small.json"))  # default set
>>> paper = OnboardPipeline.from_model(load_model("build/models/small.json"), "paper")
>>> out = pipeline.run(observation, meta, grid, lander)
>>> out.scores["min"]            # (ny, nx), NaN outside out.observed
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from landsafe.fusion.bayes import TieredBayes
from landsafe.fusion.ceiling import CeilingEngine
from landsafe.fusion.decision import LearnedFusion, fuse_scores
from landsafe.fusion.evidential import EvidentialEngine
from landsafe.fusion.features import FeatureSet, extract_features
from landsafe.fusion.fuzzy import FuzzyEngine
from landsafe.fusion.model import feature_set_model
from landsafe.fusion.names import DEFAULT_FEATURE_SET, ENGINES, TIER_SENSORS, check_feature_set
from landsafe.terrain.config import ConfigError
from landsafe.terrain.lander import LanderSpec

__all__ = ["OnboardPipeline", "PipelineOutput"]


@dataclass
class PipelineOutput:
    """Everything the onboard pipeline made for one frame.

    ``features`` are the tier's features of the pipeline's feature set
    (FeatureSet: ``.aux``, ``.observed``, detections); ``scores`` maps every
    score of ``SCORES`` (fuzzy, bayes, evidential, min, max, avg, veto, learned,
    ceiling) to a ``(ny, nx)`` grid, NaN outside ``observed`` (ceiling NaN
    without a ceiling model); ``layers`` holds the evidential ``m_theta`` and
    ``conflict`` and the fuzzy engine's layers (``fuzzy_*``); ``timings``
    seconds per stage.
    """

    tier: int
    features: FeatureSet
    scores: dict
    layers: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    @property
    def observed(self) -> np.ndarray:
        return self.features.observed

    @property
    def aux(self) -> dict:
        return self.features.aux

    @property
    def detections(self) -> dict:
        """The crater and rock detections (image coordinates) behind f4 / f5."""
        return {"craters": list(self.features.craters), "rocks": list(self.features.rocks)}


class OnboardPipeline:
    """Features -> three engines -> decision fusion, for one frame at a time.

    Parameters
    ----------
    fuzzy : FuzzyEngine
    bayes : TieredBayes
    evidential : EvidentialEngine
    learned : {tier: LearnedFusion}, optional
        Per-tier stacking; a tier without one falls back to ``avg``.
    weights : {engine: float}, optional
        Eq. 18 weights (default 1/3 each).
    ceiling : CeilingEngine, optional
        The ceiling score (NaN without one).
    feature_set : {"paper", "landsafe"}
        The features :meth:`extract` computes; default the fuzzy engine's.
    """

    def __init__(self, *, fuzzy, bayes, evidential, learned: Mapping | None = None,
                 weights: Mapping | None = None, ceiling: CeilingEngine | None = None,
                 feature_set: str | None = None):
        self.fuzzy = fuzzy
        self.bayes = bayes
        self.evidential = evidential
        self.learned = {int(k): v for k, v in (learned or {}).items()}
        self.weights = dict(weights) if weights else None
        self.ceiling = ceiling
        self.feature_set = check_feature_set(
            feature_set or getattr(fuzzy, "feature_set", DEFAULT_FEATURE_SET))

    # construction ----------------------------------------------------------------------
    @classmethod
    def default(cls, bayes=None, *, feature_set: str = DEFAULT_FEATURE_SET,
                form: str | None = None) -> OnboardPipeline:
        """Untrained engines of ``feature_set`` (an empty Bayes unless given one).

        ``form`` (``"veto"`` or ``"printed"``) picks the fuzzy and evidential
        forms; None = ``DEFAULT_FORM[feature_set]``.
        """
        fuzzy = FuzzyEngine(feature_set=feature_set, form=form)
        return cls(fuzzy=fuzzy, bayes=bayes or TieredBayes(feature_set=feature_set),
                   evidential=EvidentialEngine(fuzzy=fuzzy, form=form), feature_set=feature_set)

    @classmethod
    def from_model(cls, model, feature_set: str | None = None) -> OnboardPipeline:
        """The pipeline of one feature set of a model (None: the model's default set).

        ``model`` as :func:`~landsafe.fusion.model.load_model` returns it (a validated
        :class:`~landsafe.fusion.model_schema.ModelFile`), or the file's dict, which is
        validated first.
        """
        name, part = feature_set_model(model, feature_set)
        fuzzy = FuzzyEngine.from_dict(part.fuzzy)
        ev = part.evidential
        evidential = EvidentialEngine(form=ev.form, score=ev.score,
                                      reliability=dict(ev.reliability),
                                      use_certainty=ev.use_certainty, fuzzy=fuzzy)
        learned = {int(t): LearnedFusion.from_dict(d) for t, d in part.learned.items()}
        ceiling = CeilingEngine.from_dict(part.ceiling) if part.ceiling is not None else None
        return cls(fuzzy=fuzzy, bayes=TieredBayes.from_dict(part.bayes),
                   evidential=evidential, learned=learned,
                   weights=dict(part.weights) if part.weights is not None else None,
                   ceiling=ceiling, feature_set=name)

    # stages ----------------------------------------------------------------------------
    def extract(self, observation, meta: Mapping, grid, lander=None) -> FeatureSet:
        """The frame tier's features of the pipeline's feature set (with aux layers,
        observed mask, detections).

        ``lander`` (LanderSpec or its dict; the dataset's, the one its labels use)
        sets the rock-height limit and the footprint reach of the hazard features;
        without one the default LanderSpec's.
        """
        return extract_features(observation, meta, grid, lander=LanderSpec.coerce(lander),
                                feature_set=self.feature_set)

    @staticmethod
    def context(meta: Mapping, aux: Mapping, lander) -> dict:
        """The engines' context: tier, lander, onboard meta and the auxiliary layers.

        The layer names are those of ``FeatureSet.aux`` (``AUX_LAYERS``), which
        the certainty rules read (:mod:`landsafe.fusion.certainty`).
        """
        return {"tier": int(meta["tier"]), "lander": LanderSpec.coerce(lander), "meta": meta,
                "aux": dict(aux)}

    def assess(self, features: Mapping, context: Mapping, observed: np.ndarray,
               *, timings: dict | None = None) -> tuple[dict, dict]:
        """All engine and fusion scores (NaN outside ``observed``) and extra layers."""
        timings = {} if timings is None else timings

        def masked(s):
            return np.where(observed, np.asarray(s, float), np.nan)

        scores, layers = {}, {}
        t = time.perf_counter()
        fl = self.fuzzy.assess_layers(features, context)
        scores["fuzzy"] = masked(fl["score"])
        timings["fuzzy"] = time.perf_counter() - t
        layers.update({f"fuzzy_{k}": v for k, v in fl.items() if k != "score"})
        t = time.perf_counter()
        tier = int(context["tier"])
        try:
            scores["bayes"] = masked(self.bayes.model(tier).predict_safety(features))
        except ConfigError:  # no Bayes model for this tier (nothing to train it on)
            scores["bayes"] = np.full(observed.shape, np.nan)
        timings["bayes"] = time.perf_counter() - t
        t = time.perf_counter()
        el = self.evidential.assess_layers(features, context)
        scores["evidential"] = masked(el["score"])
        timings["evidential"] = time.perf_counter() - t
        layers["m_theta"] = np.asarray(el["m_theta"], float)
        layers["conflict"] = np.asarray(el["conflict"], float)
        t = time.perf_counter()
        scores.update(self.fuse({e: scores[e] for e in ENGINES}, tier))
        timings["decision_fusion"] = time.perf_counter() - t
        t = time.perf_counter()
        scores["ceiling"] = np.full(observed.shape, np.nan)
        if self.ceiling is not None and tier in self.ceiling.models:  # beside, never fused
            scores["ceiling"] = self.ceiling.predict_safety(features, tier)
        timings["ceiling"] = time.perf_counter() - t
        return {k: masked(v) for k, v in scores.items()}, layers

    def fuse(self, single_scores: Mapping, tier: int) -> dict:
        """The decision fusions (``FUSIONS``) of the engines' scores, for ``tier``.

        ``single_scores`` maps each engine of ``ENGINES`` to a ``(ny, nx)`` grid
        (NaN: no assessment). Eqs. 16-18, veto with the pipeline's ``weights`` and
        the learned stacking of ``tier`` (``avg`` without one); see
        :func:`~landsafe.fusion.decision.fuse_scores`. The world-fixed map
        (:class:`~landsafe.fusion.temporal.SafetyMap`) fuses its accumulated
        engine maps through the same call.
        """
        return fuse_scores(single_scores, weights=self.weights,
                           learned=self.learned.get(int(tier)))

    def sensor_scores(self, features: Mapping, context: Mapping) -> dict:
        """The evidential score from each active sensor alone (for sensor agreement)."""
        meta = dict(context.get("meta") or {})
        tier_sensors = TIER_SENSORS[int(context["tier"])]
        active = [s for s in meta.get("active", tier_sensors) if s in tier_sensors]
        out = {}
        if len(active) < 2:
            return out
        for s in active:
            ctx = dict(context)
            ctx["meta"] = {**meta, "active": [s]}
            out[s] = np.asarray(self.evidential.assess(features, ctx), float)
        return out

    def run(self, observation, meta: Mapping, grid, lander=None) -> PipelineOutput:
        """The whole onboard chain for one frame (features timed as ``features``)."""
        t = time.perf_counter()
        fs = self.extract(observation, meta, grid, lander)
        timings = {"features": time.perf_counter() - t}
        ctx = self.context(meta, fs.aux, lander)
        scores, layers = self.assess(fs, ctx, fs.observed, timings=timings)
        timings["total"] = sum(timings.values())
        return PipelineOutput(int(meta["tier"]), fs, scores, layers, timings)
