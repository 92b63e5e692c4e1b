"""landsafe.fusion: the onboard side of the method.

Features f1-f7 from the sensors (paper section 3), the fuzzy, naive-Bayes and
Dempster-Shafer reasoning engines (section 4) and decision fusion (section 5).
Onboard code sees only sensor outputs, the navigation pose and the sun
direction, never ground truth.

Names are imported lazily so ``import landsafe.fusion`` stays cheap.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    # features (paper section 3)
    "lmeds_plane_fit": "landsafe.fusion.lmeds",
    "detect_craters": "landsafe.fusion.craters",
    "detect_rocks": "landsafe.fusion.rocks",
    "extract_features": "landsafe.fusion.features",
    "FEATURES_BY_TIER": "landsafe.fusion.features",
    # reasoning engines (section 4)
    "FuzzyEngine": "landsafe.fusion.fuzzy",
    "BayesEngine": "landsafe.fusion.bayes",
    "TieredBayes": "landsafe.fusion.bayes",
    "load_bayes": "landsafe.fusion.bayes",
    "EvidentialEngine": "landsafe.fusion.evidential",
    "dempster_combine": "landsafe.fusion.evidential",
    # decision fusion (section 5)
    "decision_fusion": "landsafe.fusion.decision",
    "LearnedFusion": "landsafe.fusion.decision",
    # the whole onboard chain and its model file
    "OnboardPipeline": "landsafe.fusion.pipeline",
    "PipelineOutput": "landsafe.fusion.pipeline",
    "load_model": "landsafe.fusion.model",
    "FeatureSet": "landsafe.fusion.features",
    # closed-loop landing: the world-fixed map and site selection
    "SafetyMap": "landsafe.fusion.temporal",
    "Site": "landsafe.fusion.guidance",
    "select_site": "landsafe.fusion.guidance",
    "site_safety": "landsafe.fusion.guidance",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'landsafe.fusion' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
