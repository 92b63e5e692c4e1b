"""The schema of the model file: one pydantic model per part, checked where a file is read.

``landsafe train`` writes one JSON model file (:mod:`landsafe.fusion.model`);
``evaluate``, ``assess`` and ``land`` read it. :class:`ModelFile` is its one
definition: types, lengths and the physical ranges of every parameter, so a
tampered or damaged file is refused before any engine is built from it, with
one line naming the file, the key path, the value and what was expected
(:func:`landsafe.fusion._modelio.describe`). The engines' ``from_dict`` take the
validated parts (each part also validates on its own, for the engines' own
files: :meth:`FuzzyEngine.load <landsafe.fusion.fuzzy.FuzzyEngine.load>`, ...).

What is checked beyond types:

* Bayes (per tier): in a model file the features are the tier's features of
  the feature set (Table 3 / ``FEATURE_SETS``; an engine's own file may name any
  known features), each feature is used or dropped, each Gaussian feature has two finite means and
  two variances > 0, each Boolean feature two probabilities in (0, 1) (0 and 1
  are log(0)), the class priors lie in (0, 1) and sum to 1; the tier stored
  under key "2" is a tier-2 model.
* Calibrators: x strictly increasing, y in [0, 1] and non-decreasing (a
  calibrator is monotone), as many y as x.
* Fuzzy: membership breakpoints finite and non-decreasing, as many as the labels
  need, the labels those of the shipped table (the rule tables are written in
  them); the defuzzifier's resolution in [2, 100 000]; veto safeties in [0, 1].
* Evidential reliabilities in [0, 1]; fusion weights finite, >= 0, not all 0;
  learned fusion coefficients finite and >= 0 (as fitted), one per known engine.
* Unknown keys are refused everywhere (a schema-versioned file: a misspelt key
  would otherwise be silently ignored); the writer's output is unchanged, so the
  model's ``schema_version`` stays 2.

:func:`model_json_schema` emits the JSON Schema shipped as
``landsafe/datasets/schemas/model.schema.json`` (``python -m
landsafe.datasets.schema --write``).
"""

from __future__ import annotations

import functools
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, model_validator

from landsafe.fusion._modelio import FieldProblem, describe, read_json_file
from landsafe.fusion.membership import INPUT_VARIABLES, LANDER_SCALES, load_membership
from landsafe.fusion.names import (
    ALL_FEATURES,
    BOOLEAN_FEATURES,
    ENGINES,
    FEATURE_SETS,
    FORMS,
    PRINTED_FORM_SETS,
    SCORES,
    SENSORS,
    TIER_KEYS,
)
from landsafe.fusion.rules import NORMS
from landsafe.terrain.config import ConfigError

__all__ = [
    "BAYES_SCHEMA", "CEILING_SCHEMA", "FUZZY_SCHEMA", "LEARNED_SCHEMA", "MODEL_SCHEMA",
    "MODEL_VERSION", "TIERED_BAYES_SCHEMA", "MAX_RESOLUTION", "BayesTierModel",
    "CalibratorModel", "CeilingModel", "FeatureSetModel", "FuzzyModel", "LearnedFusionModel",
    "ModelFile", "OperatingPointModel", "TieredBayesModel", "model_json_schema",
]

MODEL_SCHEMA = "landsafe.model"
MODEL_VERSION = 2
BAYES_SCHEMA = "landsafe.fusion.bayes"
TIERED_BAYES_SCHEMA = "landsafe.fusion.tiered_bayes"
BAYES_VERSION = 2
FUZZY_SCHEMA = "landsafe.fusion.fuzzy"
FUZZY_VERSION = 2
LEARNED_SCHEMA = "landsafe.fusion.learned_fusion"
LEARNED_VERSION = 1
CEILING_SCHEMA = "landsafe.fusion.ceiling"
CEILING_VERSION = 1

#: Samples of the centroid defuzzifier's output universe: at least 2 (a line),
#: at most 100 000 (the defuzzifier works in chunks of about 2^22 samples).
MAX_RESOLUTION = 100_000
#: Breakpoints a calibrator may have (isotonic regression keeps at most one per
#: distinct validation score).
MAX_CALIBRATOR_POINTS = 1_000_000
MAX_LABELS = 16
PRIOR_SUM_TOL = 1e-6


class _Missing:
    def __repr__(self):
        return "missing"


MISSING = _Missing()

Name = Annotated[str, Field(pattern=r"^[A-Za-z0-9_]{1,64}$")]
Text = Annotated[str, Field(max_length=10_000)]
TierKey = Literal[TIER_KEYS]  # type: ignore[valid-type]
FeatureSetName = Literal[tuple(FEATURE_SETS)]  # type: ignore[valid-type]
EngineName = Literal[ENGINES]  # type: ignore[valid-type]
ScoreName = Literal[SCORES]  # type: ignore[valid-type]
SensorName = Literal[SENSORS]  # type: ignore[valid-type]
#: Every feature of every feature set (Table 3's and landsafe's own).
KNOWN_FEATURES = tuple(dict.fromkeys([*ALL_FEATURES, *(f for by_tier in FEATURE_SETS.values()
                                                       for fs in by_tier.values() for f in fs)]))
FeatureName = Literal[KNOWN_FEATURES]  # type: ignore[valid-type]
Probability = Annotated[float, Field(ge=0.0, le=1.0)]
OpenProbability = Annotated[float, Field(gt=0.0, lt=1.0)]
Positive = Annotated[float, Field(gt=0.0)]
NonNegative = Annotated[float, Field(ge=0.0)]
Count = Annotated[int, Field(ge=0)]
Json = dict[str, Any]


def _pair(item):
    return Annotated[list[item], Field(min_length=2, max_length=2,
                                       description="(unsafe, safe): one per class")]


def _non_decreasing(values, what: str):
    for i in range(1, len(values)):
        if values[i] < values[i - 1]:
            raise FieldProblem((i,), values[i], f"expected >= {values[i - 1]!r} ({what} must "
                                                "not decrease)")
    return values


def _increasing(values, what: str):
    for i in range(1, len(values)):
        if not values[i] > values[i - 1]:
            raise FieldProblem((i,), values[i], f"expected > {values[i - 1]!r} ({what} must "
                                                "strictly increase)")
    return values


def _unique(values):
    seen = set()
    for i, v in enumerate(values):
        if v in seen:
            raise FieldProblem((i,), v, "expected each name once")
        seen.add(v)
    return values


Breakpoints = Annotated[list[float], Field(max_length=2 * MAX_LABELS),
                        AfterValidator(lambda v: _non_decreasing(v, "breakpoints"))]


class _Schema(BaseModel):
    """Strict JSON types (no "1.5" for 1.5, no true for 1), finite numbers, no unknown keys."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    @classmethod
    def check(cls, data, *, source: str):
        """``data`` validated (an instance passes as it is); ConfigError naming ``source``."""
        if isinstance(data, cls):
            return data
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise ConfigError(describe(exc, source)) from None

    @classmethod
    def read(cls, path, *, what: str):
        """Read ``path`` at the boundary (:func:`read_json_file`) and validate it."""
        return cls.check(read_json_file(path, what=what), source=str(path))

    def to_dict(self) -> dict:
        """The JSON object again (keys as in the file; unset defaults left out)."""
        return self.model_dump(by_alias=True, exclude_unset=True)


# ----------------------------------------------------------------------------- Bayes
class GaussianParams(_Schema):
    theta: _pair(float) = Field(description="class means (unsafe, safe), feature units")
    var: _pair(Positive) = Field(description="class variances > 0, feature units squared")
    count: _pair(NonNegative) = Field(description="weighted training cells per class")


class BernoulliParams(_Schema):
    p: _pair(OpenProbability) = Field(description="P(f = 1 | class) in (0, 1)")
    count: _pair(NonNegative)


class Transform(_Schema):
    kind: Literal["log1p"]
    scale: Positive = Field(description="log1p(max(x, 0) / scale)")
    skew: float = None


def _raise(loc, value, expected):
    raise FieldProblem(loc, value, expected)


def _dropped_pair(v):
    if len(v) != 2 or not isinstance(v[0], str) or isinstance(v[1], bool) \
            or not isinstance(v[1], (int, float)) or not -1.0 <= v[1] <= 1.0:
        raise FieldProblem((), v, "expected [kept feature, correlation in [-1, 1]]")
    return v


class BayesTierModel(_Schema):
    """One tier's naive Bayes (``BayesEngine.to_dict``)."""

    schema_: Literal[BAYES_SCHEMA] = Field(alias="schema")  # type: ignore[valid-type]
    schema_version: Literal[BAYES_VERSION]  # type: ignore[valid-type]
    tier: Annotated[int, Field(ge=1, le=3)]
    features: Annotated[list[FeatureName], Field(min_length=1, max_length=len(KNOWN_FEATURES)),
                        AfterValidator(_unique)]
    kinds: dict[FeatureName, Literal["gaussian", "bernoulli"]]
    classes: Annotated[list[int], AfterValidator(
        lambda v: v if v == [0, 1] else _raise((), v, "expected [0, 1]"))]
    class_names: Annotated[list[str], AfterValidator(
        lambda v: v if v == ["unsafe", "safe"] else _raise((), v, 'expected ["unsafe", "safe"]'))]
    class_count: _pair(NonNegative)
    class_prior: _pair(OpenProbability) = Field(description="P(unsafe), P(safe): in (0, 1), "
                                                            "summing to 1")
    var_smoothing: NonNegative
    epsilon: NonNegative
    alpha: NonNegative
    all_missing: Literal["nan", "prior"] = "nan"
    feature_set: FeatureSetName
    max_correlation: Probability | None
    max_skew: float | None
    used: Annotated[list[FeatureName], AfterValidator(_unique)]
    dropped: dict[FeatureName, Annotated[list[Any], AfterValidator(_dropped_pair)]]
    transforms: dict[FeatureName, Transform]
    gaussian: dict[FeatureName, GaussianParams]
    bernoulli: dict[FeatureName, BernoulliParams]
    provenance: Json = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self):
        want = tuple(self.features)
        kind = {f: "bernoulli" if f in BOOLEAN_FEATURES else "gaussian" for f in want}
        for f in want:
            if self.kinds.get(f) != kind[f]:
                raise FieldProblem(("kinds", f), self.kinds.get(f, MISSING),
                                   f"expected {kind[f]!r}")
        for f in self.kinds:
            if f not in kind:
                raise FieldProblem(("kinds", f), self.kinds[f], "not a feature of this tier")
        for i, f in enumerate(self.used):
            if f not in want or f in self.dropped:
                raise FieldProblem(("used", i), f, "expected a feature of this tier that is "
                                                   "not dropped")
        for f, (kept, _) in self.dropped.items():
            if f not in want:
                raise FieldProblem(("dropped", f), self.dropped[f], "not a feature of this tier")
            if kept not in self.used:
                raise FieldProblem(("dropped", f, 0), kept, f"expected a used feature "
                                                            f"{self.used}")
        for f in want:
            if f not in self.used and f not in self.dropped:
                raise FieldProblem(("used",), self.used, f"expected every feature used or "
                                                         f"dropped; {f!r} is neither")
        for section, k in (("gaussian", "gaussian"), ("bernoulli", "bernoulli")):
            have = getattr(self, section)
            need = [f for f in self.used if kind[f] == k]
            for f in need:
                if f not in have:
                    raise FieldProblem((section, f), MISSING, f"expected the {k} parameters "
                                                              f"of used feature {f!r}")
            for f in have:
                if f not in need:
                    raise FieldProblem((section, f), have[f].to_dict(),
                                       f"not a used {k} feature of this tier {need}")
        for f, g in self.gaussian.items():
            (t0, t1), (v0, v1) = g.theta, g.var
            with np.errstate(all="ignore"):  # the log-odds terms the engine computes
                terms = np.array([1.0 / v0, 1.0 / v1, t0 / v0, t1 / v1, t0 * t0 / v0,
                                  t1 * t1 / v1, np.log(v1 / v0)])
            if not np.isfinite(terms[[0, 1, 6]]).all():
                raise FieldProblem(("gaussian", f, "var"), g.var, "expected variances whose "
                                   "log-likelihood ratio is finite (1/var overflows)")
            if not np.isfinite(terms).all():
                raise FieldProblem(("gaussian", f, "theta"), g.theta, "expected means whose "
                                   "log-likelihood ratio is finite (mean^2/var overflows)")
        for f in self.transforms:
            if f not in self.gaussian:
                raise FieldProblem(("transforms", f), self.transforms[f].to_dict(),
                                   "expected a transform of a used Gaussian feature only")
        if abs(sum(self.class_prior) - 1.0) > PRIOR_SUM_TOL:
            raise FieldProblem(("class_prior",), self.class_prior,
                               f"expected class priors summing to 1 (within {PRIOR_SUM_TOL:g})")
        if not sum(self.class_count) > 0:
            raise FieldProblem(("class_count",), self.class_count, "expected some training "
                                                                   "cells")
        return self


class TieredBayesModel(_Schema):
    """One Bayes model per tier (``TieredBayes.to_dict``)."""

    schema_: Literal[TIERED_BAYES_SCHEMA] = Field(alias="schema")  # type: ignore[valid-type]
    schema_version: Literal[BAYES_VERSION]  # type: ignore[valid-type]
    tiers: Annotated[dict[TierKey, BayesTierModel], Field(min_length=1)]
    provenance: Json = Field(default_factory=dict)

    @model_validator(mode="after")
    def _tiers(self):
        sets = {m.feature_set for m in self.tiers.values()}
        for t, m in self.tiers.items():
            if m.tier != int(t):
                raise FieldProblem(("tiers", t, "tier"), m.tier,
                                   f"expected {t}: tiers.{t} must hold the tier-{t} model")
            if len(sets) > 1:
                raise FieldProblem(("tiers", t, "feature_set"), m.feature_set,
                                   "expected one feature set for every tier")
        return self


# ----------------------------------------------------------------------------- fuzzy
class Variable(_Schema):
    """One linguistic variable: a Ruspini partition of trapezoids (or a Boolean one)."""

    unit: Text = None
    scale: Name = Field(default=None, description="'1' (absent: 1), a lander limit or a key of "
                                                  "scales: the points' multiplier")
    labels: Annotated[list[Name], Field(min_length=2, max_length=MAX_LABELS),
                      AfterValidator(_unique)]
    points: Breakpoints = Field(default=None, description="2 (labels - 1) breakpoints, "
                                                          "non-decreasing")
    boolean: bool = None
    mode: Literal["absolute", "quantile", "frame_quantile"] = None
    quantiles: Annotated[list[Probability], Field(max_length=2 * MAX_LABELS),
                         AfterValidator(lambda v: _non_decreasing(v, "quantiles"))] = None
    reason: Text = None

    @model_validator(mode="after")
    def _points(self):
        n = 2 * (len(self.labels) - 1)
        if self.boolean:
            if len(self.labels) != 2:
                raise FieldProblem(("labels",), self.labels, "expected 2 labels (ABSENT, "
                                                             "PRESENT) of a Boolean variable")
            return self
        if self.points is None:
            raise FieldProblem(("points",), MISSING, f"expected {n} breakpoints for "
                                                     f"{len(self.labels)} labels")
        if len(self.points) != n:
            raise FieldProblem(("points",), self.points, f"expected {n} breakpoints for "
                                                         f"{len(self.labels)} labels")
        if self.quantiles is not None and len(self.quantiles) != n:
            raise FieldProblem(("quantiles",), self.quantiles, f"expected {n} quantiles, one "
                                                               "per breakpoint")
        return self


Triangle = Annotated[list[Probability], Field(min_length=3, max_length=3),
                     AfterValidator(lambda v: _non_decreasing(v, "triangle corners"))]


class OutputLabel(_Schema):
    centre: Probability
    mf: Triangle = Field(description="triangle (a, b, c) on [0, 1]")


class Outputs(_Schema):
    safety: Annotated[dict[Name, OutputLabel], Field(min_length=2, max_length=MAX_LABELS)]
    certainty: Annotated[dict[Name, OutputLabel], Field(min_length=2, max_length=MAX_LABELS)]


class VetoTable(_Schema):
    reason: Text = None
    features: dict[FeatureName, Name] = Field(description="feature -> its variable")
    safety: dict[Name, Annotated[list[Probability], Field(min_length=2, max_length=MAX_LABELS)]]


@functools.cache
def _shipped_membership() -> dict:
    """``fusion/data/membership.toml``: the label vocabulary the rule tables are written in."""
    return load_membership()


class Membership(_Schema):
    """The membership table (``fusion/data/membership.toml``, as the engine holds it)."""

    model_config = ConfigDict(extra="allow", strict=True, allow_inf_nan=False)
    __pydantic_extra__: dict[Name, Variable]
    scales: dict[Name, Positive] = Field(default_factory=dict)
    outputs: Outputs
    veto: VetoTable = None

    def variables(self) -> dict:
        return dict(self.__pydantic_extra__ or {})

    @model_validator(mode="after")
    def _tables(self):
        variables = self.variables()
        for name in INPUT_VARIABLES:
            if name not in variables:
                raise FieldProblem((name,), MISSING, "expected this membership variable (the "
                                                     "engines read it)")
        shipped = _shipped_membership()
        for name, v in variables.items():
            want = (shipped.get(name) or {}).get("labels")
            if want is not None and v.labels != want:
                raise FieldProblem((name, "labels"), v.labels, f"expected {want} (the labels "
                                                               "the rule tables use)")
        for kind in ("safety", "certainty"):
            have, want = list(getattr(self.outputs, kind)), list(shipped["outputs"][kind])
            if sorted(have) != sorted(want):
                raise FieldProblem(("outputs", kind), have, f"expected the labels {want} (the "
                                                            "rule tables' consequents)")
        allowed = {"1", *LANDER_SCALES, *self.scales}
        for name, v in variables.items():
            if v.scale is not None and v.scale not in allowed:
                raise FieldProblem((name, "scale"), v.scale, f"expected '1', a lander limit "
                                   f"{list(LANDER_SCALES)} or a key of scales "
                                   f"{sorted(self.scales)}")
        if self.veto is not None:
            for f, var in self.veto.features.items():
                if var not in variables:
                    raise FieldProblem(("veto", "features", f), var, "expected a variable of "
                                                                     "this table")
            for var, vals in self.veto.safety.items():
                if var not in variables:
                    raise FieldProblem(("veto", "safety", var), vals, "expected a variable of "
                                                                      "this table")
                if len(vals) != len(variables[var].labels):
                    raise FieldProblem(("veto", "safety", var), vals,
                                       f"expected {len(variables[var].labels)} safeties, one "
                                       f"per label of {var!r}")
            for var in dict.fromkeys(self.veto.features.values()):
                if var not in self.veto.safety:
                    raise FieldProblem(("veto", "safety", var), MISSING,
                                       "expected the safety of every label of a veto variable")
        return self


class FuzzyModel(_Schema):
    """The fuzzy engine (``FuzzyEngine.to_dict``)."""

    schema_: Literal[FUZZY_SCHEMA] = Field(alias="schema")  # type: ignore[valid-type]
    schema_version: Literal[FUZZY_VERSION]  # type: ignore[valid-type]
    tnorm: Literal[tuple(NORMS)]  # type: ignore[valid-type]
    defuzz: Literal["weighted", "centroid"]
    rules: Literal["reinterpreted", "printed"]
    use_certainty: bool
    resolution: Annotated[int, Field(ge=2, le=MAX_RESOLUTION,
                                     description="samples of the centroid's output universe")]
    camera_mode: Literal["absolute", "quantile", "frame_quantile"]
    camera_points: Breakpoints | None
    membership: Membership
    provenance: Json = Field(default_factory=dict)
    feature_set: FeatureSetName
    form: Literal[FORMS]  # type: ignore[valid-type]
    tier_points: dict[TierKey, dict[Name, Breakpoints]] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self):
        variables = self.membership.variables()
        if self.form == "printed" and self.feature_set not in PRINTED_FORM_SETS:
            raise FieldProblem(("form",), self.form, f"expected 'veto': the printed tables read "
                                                     f"the features of {PRINTED_FORM_SETS}")
        if self.form == "veto":
            if self.membership.veto is None:
                raise FieldProblem(("membership", "veto"), MISSING, "expected the veto table "
                                                                    "(form 'veto')")
            for f in dict.fromkeys(f for fs in FEATURE_SETS[self.feature_set].values()
                                   for f in fs):
                if f not in self.membership.veto.features:
                    raise FieldProblem(("membership", "veto", "features", f), MISSING,
                                       f"expected the variable of feature {f!r}")
        cam = variables["camera_roughness"]
        n = 2 * (len(cam.labels) - 1)
        if self.camera_points is not None and len(self.camera_points) != n:
            raise FieldProblem(("camera_points",), self.camera_points,
                               f"expected {n} breakpoints (camera_roughness has "
                               f"{len(cam.labels)} labels)")
        if self.camera_mode == "frame_quantile" and cam.quantiles is None:
            raise FieldProblem(("membership", "camera_roughness", "quantiles"), MISSING,
                               "expected the quantiles of camera_mode 'frame_quantile'")
        if self.camera_mode == "quantile" and self.camera_points is None:
            raise FieldProblem(("camera_points",), None, f"expected {n} fitted breakpoints "
                                                         "(camera_mode 'quantile')")
        for t, by_var in self.tier_points.items():
            for var, pts in by_var.items():
                if var not in variables or variables[var].boolean:
                    raise FieldProblem(("tier_points", t, var), pts, "expected breakpoints of "
                                                                     "a membership variable")
                want = 2 * (len(variables[var].labels) - 1)
                if len(pts) != want:
                    raise FieldProblem(("tier_points", t, var), pts,
                                       f"expected {want} breakpoints for "
                                       f"{len(variables[var].labels)} labels")
        return self


# ----------------------------------------------------------------------------- the rest
class EvidentialModel(_Schema):
    form: Literal[FORMS]  # type: ignore[valid-type]
    score: Literal["betp", "eq15", "pl"]
    reliability: dict[SensorName, Probability] = Field(
        default_factory=dict, description="base reliability per sensor, in [0, 1]")
    use_certainty: bool = True

    @model_validator(mode="after")
    def _score(self):
        allowed = ("betp", "eq15") if self.form == "printed" else ("pl", "betp")
        if self.score not in allowed:
            raise FieldProblem(("score",), self.score, f"expected one of {list(allowed)} in "
                                                       f"the {self.form} form")
        return self


def _not_all_zero(w):
    if not sum(w.values()) > 0:
        raise FieldProblem((), w, "expected weights not all 0 (Eq. 18 divides by their sum)")
    return w


Weights = Annotated[dict[EngineName, NonNegative], Field(min_length=1),
                    AfterValidator(_not_all_zero)]


class LearnedFusionModel(_Schema):
    """Logistic stacking of one tier (``LearnedFusion.to_dict``)."""

    schema_: Literal[LEARNED_SCHEMA] = Field(alias="schema")  # type: ignore[valid-type]
    schema_version: Literal[LEARNED_VERSION]  # type: ignore[valid-type]
    C: Positive
    engines: Annotated[list[EngineName], Field(min_length=1, max_length=len(ENGINES)),
                       AfterValidator(_unique)]
    coef: Annotated[list[NonNegative], Field(max_length=len(ENGINES),
                                             description="one weight >= 0 per engine")]
    intercept: float
    provenance: Json = Field(default_factory=dict)

    @model_validator(mode="after")
    def _lengths(self):
        if len(self.coef) != len(self.engines):
            raise FieldProblem(("coef",), self.coef, f"expected {len(self.engines)} "
                                                     f"coefficients, one per engine "
                                                     f"{self.engines}")
        return self


class CeilingTier(_Schema):
    features: list[FeatureName]
    skops_base64: Annotated[str, Field(pattern=r"^[A-Za-z0-9+/]*={0,2}$",
                                       description="skops bytes, base64")]


def _scalars(params):
    for k, v in params.items():
        if v is not None and not isinstance(v, (bool, int, float, str)):
            raise FieldProblem((k,), v, "expected a number, string, boolean or null")
    return params


class CeilingModel(_Schema):
    """The gradient-boosted ceiling engine (``CeilingEngine.to_dict``)."""

    schema_: Literal[CEILING_SCHEMA] = Field(alias="schema")  # type: ignore[valid-type]
    schema_version: Literal[CEILING_VERSION]  # type: ignore[valid-type]
    feature_set: FeatureSetName
    params: Annotated[dict[Name, Any], AfterValidator(_scalars)] = Field(default_factory=dict)
    seed: Count = 0
    format: Literal["skops"]
    trusted_types: list[Annotated[str, Field(max_length=200)]] = Field(default_factory=list)
    tiers: dict[TierKey, CeilingTier]
    provenance: Json = Field(default_factory=dict)

    @model_validator(mode="after")
    def _features(self):
        for t, d in self.tiers.items():
            want = list(FEATURE_SETS[self.feature_set][int(t)])
            if d.features != want:
                raise FieldProblem(("tiers", t, "features"), d.features,
                                   f"expected the {self.feature_set!r} set's tier-{t} features "
                                   f"{want}")
        return self


class CalibratorModel(_Schema):
    """An isotonic calibrator's breakpoints: raw score x -> P(safe) y, monotone."""

    x: Annotated[list[float], Field(min_length=1, max_length=MAX_CALIBRATOR_POINTS),
                 AfterValidator(lambda v: _increasing(v, "calibrator x"))]
    y: Annotated[list[Probability], Field(min_length=1, max_length=MAX_CALIBRATOR_POINTS),
                 AfterValidator(lambda v: _non_decreasing(v, "a monotone calibrator's y"))]
    n_fit: Count = 0

    @model_validator(mode="after")
    def _lengths(self):
        if len(self.y) != len(self.x):
            raise FieldProblem(("y",), self.y, f"expected {len(self.x)} values, as many as x")
        return self


class OperatingPointModel(_Schema):
    threshold: float = Field(description="a cell is called safe when its score >= this")
    target_false_safe: Probability
    val_false_safe: Probability
    val_safe_kept: Probability
    val_cells: Count = None
    val_unsafe: Count = None
    cells: Literal["assessable", "observed"] = None


class FeatureSetModel(_Schema):
    """One feature set's onboard pipeline and its val-side parts."""

    fuzzy: FuzzyModel
    bayes: TieredBayesModel
    evidential: EvidentialModel
    weights: Weights | None = Field(default=None, description="Eq. 18 weights (null: 1/3 each)")
    learned: dict[TierKey, LearnedFusionModel]
    ceiling: CeilingModel | None
    calibrators: dict[ScoreName, dict[TierKey, CalibratorModel]]
    operating_points: dict[TierKey, dict[ScoreName, OperatingPointModel]]
    validation_roc_auc: dict[TierKey, dict[ScoreName, Probability | None]] = Field(
        default_factory=dict)
    provenance: Json = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self):
        fs = self.fuzzy.feature_set
        for t, m in self.bayes.tiers.items():
            if m.feature_set != fs:
                raise FieldProblem(("bayes", "tiers", t, "feature_set"), m.feature_set,
                                   f"expected {fs!r}, the fuzzy engine's feature set")
            want = list(FEATURE_SETS[fs][m.tier])
            if m.features != want:
                raise FieldProblem(("bayes", "tiers", t, "features"), m.features,
                                   f"expected the tier-{t} features of the {fs!r} feature "
                                   f"set {want}")
        if self.ceiling is not None and self.ceiling.feature_set != fs:
            raise FieldProblem(("ceiling", "feature_set"), self.ceiling.feature_set,
                               f"expected {fs!r}, the fuzzy engine's feature set")
        if self.evidential.form == "printed" and fs not in PRINTED_FORM_SETS:
            raise FieldProblem(("evidential", "form"), "printed", f"expected 'veto': the "
                               f"printed form reads the features of {PRINTED_FORM_SETS}")
        return self


class ModelFile(_Schema):
    """The model file ``landsafe train`` writes (:mod:`landsafe.fusion.model`)."""

    schema_: Literal[MODEL_SCHEMA] = Field(alias="schema")  # type: ignore[valid-type]
    schema_version: Literal[MODEL_VERSION]  # type: ignore[valid-type]
    default_feature_set: FeatureSetName
    feature_sets: Annotated[dict[FeatureSetName, FeatureSetModel], Field(min_length=1)]
    provenance: Json = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self):
        if self.default_feature_set not in self.feature_sets:
            raise FieldProblem(("default_feature_set",), self.default_feature_set,
                               f"expected one of the model's feature sets "
                               f"{sorted(self.feature_sets)}")
        for name, part in self.feature_sets.items():
            if part.fuzzy.feature_set != name:
                raise FieldProblem(("feature_sets", name, "fuzzy", "feature_set"),
                                   part.fuzzy.feature_set,
                                   f"expected {name!r}, the feature set it is stored under")
        return self


def model_json_schema() -> dict:
    """The JSON Schema (draft 2020-12) of the model file (:class:`ModelFile`)."""
    schema = ModelFile.model_json_schema(by_alias=True)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": f"urn:landsafe:model:{MODEL_VERSION}", **schema}
