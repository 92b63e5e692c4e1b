"""Names of the onboard chain: sensors, tiers, features, engines and fusions.

The sensor and tier tables (Tables 2 and 3) are the project's shared
vocabulary and live on the ground floor (:mod:`landsafe.terrain.tables`); they
are re-exported here so onboard code has one place to import names from. The
engine and fusion names are onboard knowledge and are defined here.
"""

from __future__ import annotations

from landsafe.terrain.tables import (
    ALL_FEATURES,
    FEATURE_SENSOR,
    FEATURES_BY_TIER,
    SENSORS,
    TIER_KEYS,
    TIER_SENSORS,
    TIERS,
    check_tier,
)

__all__ = [
    "ALL_FEATURES",
    "ENGINES",
    "FEATURE_SENSOR",
    "FEATURES_BY_TIER",
    "FUSIONS",
    "SCORES",
    "SENSORS",
    "TIER_KEYS",
    "TIER_SENSORS",
    "TIERS",
    "check_tier",
]

#: The three reasoning engines of section 4 (fuzzy s_f, Bayes s_p, evidential s_e).
ENGINES: tuple[str, ...] = ("fuzzy", "bayes", "evidential")
#: Decision fusions: Eqs. 16-18 (min, max, weighted average) and the learned stacking.
FUSIONS: tuple[str, ...] = ("min", "max", "avg", "learned")
#: Every per-cell safety score the onboard chain produces, in report order.
SCORES: tuple[str, ...] = ENGINES + FUSIONS
