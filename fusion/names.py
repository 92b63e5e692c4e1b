"""Names of the onboard chain: sensors, tiers, features, engines and fusions.

The sensor and tier tables (Tables 2 and 3) are the project's shared
vocabulary and live on the ground floor (:mod:`landsafe.terrain.tables`); they
are re-exported here so onboard code has one place to import names from. The
engine and fusion names are onboard knowledge and are defined here.
"""

from __future__ import annotations

from landsafe.terrain.config import ConfigError
from landsafe.terrain.tables import (
    ALL_FEATURES,
    DEFAULT_FEATURE_SET,
    FEATURE_CAUSE,
    FEATURE_SENSOR,
    FEATURE_SETS,
    FEATURES_BY_TIER,
    SENSORS,
    TIER_KEYS,
    TIER_SENSORS,
    TIERS,
    check_feature_set,
    check_tier,
)

__all__ = [
    "BOOLEAN_FEATURES",
    "PRINTED_FORM_SETS",
    "check_printed_form",
    "ALL_FEATURES",
    "CEILING",
    "DEFAULT_FEATURE_SET",
    "DEFAULT_FORM",
    "ENGINES",
    "FEATURE_CAUSE",
    "FEATURE_SENSOR",
    "FEATURE_SETS",
    "FORMS",
    "FEATURES_BY_TIER",
    "FUSIONS",
    "SCORES",
    "SENSORS",
    "TIER_KEYS",
    "TIER_SENSORS",
    "TIERS",
    "check_feature_set",
    "check_tier",
]

#: The Boolean (detector) features: Bernoulli in the Bayes engine, Gaussian all others.
BOOLEAN_FEATURES: tuple[str, ...] = ("craters", "rocks")
#: The three reasoning engines of section 4 (fuzzy s_f, Bayes s_p, evidential s_e).
ENGINES: tuple[str, ...] = ("fuzzy", "bayes", "evidential")
#: Decision fusions: Eqs. 16-18 (min, max, weighted average), the veto fusion (the
#: weighted average unless an engine calls the cell highly unsafe, then the minimum)
#: and the learned stacking.
FUSIONS: tuple[str, ...] = ("min", "max", "avg", "veto", "learned")
#: The gradient-boosted ceiling engine: reported beside the engines, never fused.
CEILING = "ceiling"
#: Every per-cell safety score the onboard chain produces, in report order.
SCORES: tuple[str, ...] = ENGINES + FUSIONS + (CEILING,)
#: The engines' form per feature set: ``veto`` (the default of both sets) lets the
#: sensors that resolve a hazard decide it (:mod:`landsafe.fusion.fuzzy`,
#: ``evidential``); ``printed`` (Eq. 9 over sensors, Dempster over sensors, Table 7-8
#: certainty) is the paper as printed, an option (``landsafe train --form printed``).
#: Both sets default to the veto form so that the two sets differ only in features.
DEFAULT_FORM: dict[str, str] = {"paper": "veto", "landsafe": "veto"}
FORMS: tuple[str, ...] = ("printed", "veto")
#: The feature sets whose features the printed rule tables (Tables 4-8) read.
PRINTED_FORM_SETS: tuple[str, ...] = ("paper",)


def check_printed_form(form: str, feature_set: str) -> None:
    """A ConfigError unless ``form`` can run on ``feature_set`` (printed: Table 3 only)."""
    if form == "printed" and feature_set not in PRINTED_FORM_SETS:
        raise ConfigError(f"form 'printed' reads the features of Tables 4-8 (Table 3); "
                          f"feature set {feature_set!r} has no printed form (use 'veto')")
