"""Fuzzy reasoning engine (paper section 4, Tables 4-8, Eq. 9), vectorised.

Two forms (``form``): ``"printed"`` (the paper, below; the default of the
``paper`` feature set) and ``"veto"`` (the default of the ``landsafe`` set).

**Veto form.** Table 5's rule (a detected rock or crater makes a cell highly
unsafe), applied per hazard cause by the sensors that resolve it. Every
feature f has a safety s_f in [0, 1] from its own partition (``[veto]`` in
``membership.toml``). A feature of the area (``AREA_FEATURES``: radar relief,
camera texture) measures its cause at the scale of the area; every other
feature resolves its cause with the certainty c_f in [0, 1] that its sensor
sees it (:func:`~landsafe.fusion.certainty.feature_certainty`: ground sample
spacing against the hazard size, not Table 8's range bins). Per cause c
(``FEATURE_CAUSE``): the resolving features veto, v_c = min_f [1 - c_f (1 - s_f)];
the area features' mean a_c speaks only as far as the cause is unresolved,
C_c = max_f c_f; the cause's safety is S_c = min(v_c, C_c + (1 - C_c) a_c), and
the score is the engine's t-norm of the S_c over the causes with any evidence in
the cell ("safe iff every cause is absent": the product by default, min_c S_c
with ``tnorm="min"``). An
unresolved feature (c_f = 0) gives 1 and cannot veto; a cause seen only at
area scale is judged by its area features (Eq. 9 with beta = 1 per feature); a
resolved hazard (s_f = 0, c_f = 1) gives 0 whatever the other sensors say, and
a resolved clear cause is not dragged down by the area texture of the frame.

Per sensor, the rule tables give a safety score (radar: Table 4, camera: Table 5,
lidar: Table 6) and a certainty (radar and lidar: Table 7, camera: Table 8); the
scores are fused by Eq. 9,

    s_f = sum_s beta_s s_s / sum_s beta_s,

over the sensors that have data in the cell (a sensor with any of its features
missing in a cell gets beta = 0 there; all sensors missing -> NaN). Membership
breakpoints and rules are data (``fusion/data/membership.toml``,
``fusion/data/fuzzy_rules.toml``). numpy over the whole grid: scikit-fuzzy and
simpful evaluate one cell at a time and serve as test oracles
(:mod:`landsafe.fusion.testing`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from landsafe.fusion._modelio import write_model
from landsafe.fusion.certainty import (
    AREA_FEATURES,
    active_sensors,
    apply_observed,
    certainty_inputs,
    context_tier,
    feature_certainty,
    resolve_context,
)
from landsafe.fusion.membership import (
    INPUT_VARIABLES,
    BooleanPartition,
    load_membership,
    resolve_partition,
)
from landsafe.fusion.model_schema import (
    FUZZY_SCHEMA,
    FUZZY_VERSION,
    MAX_RESOLUTION,
    FuzzyModel,
)
from landsafe.fusion.names import (
    DEFAULT_FORM,
    FEATURE_CAUSE,
    FEATURE_SENSOR,
    FEATURE_SETS,
    FORMS,
    check_feature_set,
    check_printed_form,
)
from landsafe.fusion.rules import NORMS, load_rule_tables
from landsafe.terrain.config import ConfigError

__all__ = ["FuzzyEngine", "SAFETY_TABLES", "CERTAINTY_TABLES", "SENSOR_FEATURES"]

SCHEMA = FUZZY_SCHEMA
SCHEMA_VERSION = FUZZY_VERSION

#: Safety rule table and certainty rule table of each sensor.
SAFETY_TABLES = {"radar": "table4", "camera": "table5", "lidar": "table6"}
CERTAINTY_TABLES = {"radar": "table7", "camera": "table8", "lidar": "table7"}

#: Input variable -> feature name per sensor and tier (Table 3; hazard = craters in
#: tier 2, rocks in tier 3).
SENSOR_FEATURES = {
    "radar": {"height": "height", "slope": "radar_slope"},
    "camera": {"hazard": None, "camera_roughness": "camera_roughness"},
    "lidar": {"lidar_roughness": "lidar_roughness", "slope": "lidar_slope"},
}
HAZARD_BY_TIER = {2: "craters", 3: "rocks"}


def _sensor_features(sensor: str, tier: int) -> dict:
    feats = dict(SENSOR_FEATURES[sensor])
    if sensor == "camera":
        feats["hazard"] = HAZARD_BY_TIER.get(tier, "craters")
    return feats


class FuzzyEngine:
    """Fuzzy safety assessment over a safety grid.

    Parameters
    ----------
    tnorm : {"product", "min"}
        Fuzzy AND / OR: product / probabilistic sum (default) or min / max.
        Product is the default because with Ruspini partitions the product
        firings of a complete rule table sum to one (the partition of unity
        carries over to the rules), so the weighted-centres score is monotone:
        more slope or roughness never raises it. With min the firings of a table
        do not sum to one; moving one input can add firing weight to a consequent
        above the current score, and the score rises (by up to ~0.03 here; see
        ``tests/test_engines_fuzzy.py::test_min_tnorm_breaks_monotonicity``).
    defuzz : {"weighted", "centroid"}
        Firing-weighted average of the output labels' centres (default) or the
        centroid of the aggregated output sets sampled at ``resolution`` points
        (scikit-fuzzy's Mamdani method; ~100x slower and not guaranteed monotone).
    rules : {"reinterpreted", "printed"}
        Rule rows as reinterpreted in the data file (default) or as printed.
    membership : path or mapping, optional
        Replaces ``fusion/data/membership.toml``.
    membership_overrides : mapping, optional
        Nested overrides of the membership table, e.g. ``{"slope": {"points": [...]}}``.
    camera_mode : {"absolute", "quantile", "frame_quantile"}, optional
        How the camera roughness breakpoints are obtained (default: the file's mode).
    camera_points : sequence of 6 floats, optional
        Absolute camera roughness breakpoints (intensity variance); implies
        ``camera_mode="absolute"`` unless set otherwise. Set by
        :meth:`fit_camera_breakpoints` in quantile mode.
    use_certainty : bool
        If False every sensor gets beta = 1 in Eq. 9 (veto form: every resolving
        feature vetoes with certainty 1, whatever its sensor's spacing).
    resolution : int
        Samples of the output universe for the centroid defuzzifier.
    feature_set : {"paper", "landsafe"}
        Which features each tier uses (``terrain.tables.FEATURE_SETS``).
    form : {"printed", "veto"}, optional
        Eq. 9 over the sensors (Tables 4-8) or the per-cause veto (module
        docstring); default ``DEFAULT_FORM[feature_set]``.
    tier_points : {tier: {variable: points}}, optional
        Breakpoints fitted per tier (:meth:`fit_breakpoints`); they replace the
        file's points of that variable in that tier.
    """

    def __init__(self, *, tnorm: str = "product", defuzz: str = "weighted",
                 rules: str = "reinterpreted", membership=None,
                 membership_overrides: Mapping | None = None, camera_mode: str | None = None,
                 camera_points=None, use_certainty: bool = True, resolution: int = 101,
                 feature_set: str = "paper", form: str | None = None,
                 tier_points: Mapping | None = None):
        if tnorm not in NORMS:
            raise ConfigError(f"tnorm: {tnorm!r} is not allowed; expected one of {sorted(NORMS)}")
        if defuzz not in ("weighted", "centroid"):
            raise ConfigError(f"defuzz: {defuzz!r} is not allowed; expected 'weighted' or "
                              "'centroid'")
        self.tnorm = tnorm
        self.defuzz = defuzz
        self.rules = rules
        self.use_certainty = bool(use_certainty)
        if isinstance(resolution, bool) or not 2 <= resolution <= MAX_RESOLUTION:
            raise ConfigError(f"resolution: {resolution!r} is not allowed; expected an integer "
                              f"in [2, {MAX_RESOLUTION}]")
        self.resolution = int(resolution)
        self.membership = load_membership(membership, overrides=membership_overrides)
        self.tables = load_rule_tables(variant=rules, membership=self.membership)
        cam = self.membership["camera_roughness"]
        mode = camera_mode or ("absolute" if camera_points is not None else cam.get("mode",
                                                                                    "absolute"))
        if mode not in ("absolute", "quantile", "frame_quantile"):
            raise ConfigError(f"camera_mode: {mode!r} is not allowed; expected 'absolute', "
                              "'quantile' or 'frame_quantile'")
        self.camera_mode = mode
        self.camera_points = None if camera_points is None else [float(v) for v in camera_points]
        self.feature_set = check_feature_set(feature_set)
        self.form = DEFAULT_FORM[self.feature_set] if form is None else form
        if self.form not in FORMS:
            raise ConfigError(f"form: {self.form!r} is not allowed; expected one of {FORMS}")
        check_printed_form(self.form, self.feature_set)
        self.tier_points = {str(t): {v: [float(x) for x in p] for v, p in d.items()}
                            for t, d in (tier_points or {}).items()}
        self.provenance: dict = {}

    # ------------------------------------------------------------------ config
    def fit_camera_breakpoints(self, values, *, quantiles=None, provenance=None):
        """Learn the camera roughness breakpoints as quantiles of training f3 values.

        Parameters
        ----------
        values : array_like
            Camera roughness (f3) of training cells, any shape; NaN ignored.
        quantiles : sequence of 6 floats in [0, 1], optional
            Default: ``membership.toml`` ``camera_roughness.quantiles``.
        """
        v = np.asarray(values, dtype=float).ravel()
        v = v[np.isfinite(v)]
        if v.size == 0:
            raise ConfigError("camera roughness: no finite training values to learn "
                              "breakpoints from")
        q = self.membership["camera_roughness"]["quantiles"] if quantiles is None else quantiles
        self.camera_points = np.quantile(v, np.asarray(q, dtype=float)).tolist()
        self.camera_mode = "quantile"
        self.membership["camera_roughness"]["quantiles"] = [float(x) for x in q]
        if provenance:
            self.provenance = dict(provenance)
        return self

    def fit_breakpoints(self, variable: str, tier: int, values, *, quantiles=None):
        """Breakpoints of ``variable`` in ``tier`` = quantiles of training ``values``.

        ``quantiles`` default to the variable's ``quantiles`` in ``membership.toml``.
        Equal quantiles (e.g. a feature that is 0 in most cells) are spread by a
        millionth of the value range, so a value at the lowest quantile stays in
        the first label. Returns the points (also stored in ``tier_points``).
        """
        v = np.asarray(values, dtype=float).ravel()
        v = v[np.isfinite(v)]
        if v.size == 0:
            raise ConfigError(f"{variable}: no finite training values in tier {tier} to learn "
                              "breakpoints from")
        q = self.membership[variable]["quantiles"] if quantiles is None else quantiles
        p = np.maximum.accumulate(np.quantile(v, np.asarray(q, dtype=float)))
        eps = 1e-6 * max(float(np.ptp(v)), float(np.abs(v).max()), 1e-12)
        for i in range(1, p.size):
            p[i] = max(p[i], p[i - 1] + eps)
        self.tier_points.setdefault(str(int(tier)), {})[variable] = p.tolist()
        return p.tolist()

    def veto_variable(self, feature: str) -> str:
        """The membership variable whose partition gives ``feature``'s safety (veto form)."""
        try:
            return self.membership["veto"]["features"][feature]
        except KeyError:
            raise ConfigError(f"membership.veto.features: no variable for feature "
                              f"{feature!r}") from None

    def partitions(self, context=None, features=None) -> dict:
        """Membership partitions of every input variable, scaled for ``context["lander"]``.

        Points fitted for the context's tier (``tier_points``) replace the file's.
        """
        lander = (context or {}).get("lander")
        tier = str(context_tier(context, features)) if context or features else None
        fitted = self.tier_points.get(tier, {})
        names = [n for n in INPUT_VARIABLES if n != "camera_roughness"]
        if self.form == "veto":
            names += [v for v in dict.fromkeys(self.membership["veto"]["features"].values())
                      if v not in names and v != "camera_roughness"]
        parts = {n: resolve_partition(self.membership, n, lander, points=fitted.get(n))
                 for n in names}
        parts["camera_roughness"] = resolve_partition(
            self.membership, "camera_roughness", lander,
            points=fitted.get("camera_roughness") or self._camera_points(features))
        return parts

    def _camera_points(self, features):
        if self.camera_mode == "absolute":
            return self.camera_points  # None -> the file's points
        if self.camera_mode == "quantile":
            if self.camera_points is None:
                raise ConfigError("camera_mode: 'quantile' needs fit_camera_breakpoints() "
                                  "first (or a loaded model)")
            return self.camera_points
        f3 = None if features is None else features.get("camera_roughness")
        q = self.membership["camera_roughness"]["quantiles"]
        if f3 is None or not np.any(np.isfinite(f3)):
            return None
        return np.nanquantile(np.asarray(f3, dtype=float), q).tolist()

    # ------------------------------------------------------------------ scoring
    def _evaluate(self, table_name, inputs: Mapping, parts: Mapping):
        table = self.tables[table_name]
        need = table.labels_needed()
        mships = {v: parts[v].memberships(inputs[v], labels) for v, labels in need.items()}
        return table.evaluate(mships, tnorm=self.tnorm, defuzz=self.defuzz,
                              resolution=self.resolution)

    def sensor_score(self, sensor: str, features: Mapping, context=None, *, parts=None,
                     tier=None):
        """Safety score of one sensor (Table 4, 5 or 6); NaN where a feature is missing.

        Returns None if the sensor's features are absent from ``features``.
        """
        tier = context_tier(context, features) if tier is None else tier
        parts = self.partitions(context, features) if parts is None else parts
        inputs = {}
        for var, name in _sensor_features(sensor, tier).items():
            if name not in features or features[name] is None:
                return None
            inputs[var] = np.asarray(features[name], dtype=float)
        return self._evaluate(SAFETY_TABLES[sensor], inputs, parts)

    def sensor_certainty(self, sensor: str, context=None, *, parts=None):
        """Certainty beta of one sensor (Table 7 or 8): a scalar or a layer."""
        parts = self.partitions(context) if parts is None else parts
        return self._evaluate(CERTAINTY_TABLES[sensor], certainty_inputs(sensor, context), parts)

    def feature_safety(self, feature: str, x, parts: Mapping):
        """Safety in [0, 1] of one feature from its own partition (veto form); NaN stays NaN."""
        var = self.veto_variable(feature)
        part = parts[var]
        v = [float(a) for a in self.membership["veto"]["safety"][var]]
        x = np.asarray(x, dtype=float)
        if isinstance(part, BooleanPartition):
            return v[0] + (v[1] - v[0]) * np.clip(x, 0.0, 1.0)
        if len(v) != len(part.labels):
            raise ConfigError(f"membership.veto.safety.{var}: {len(v)} values for "
                              f"{len(part.labels)} labels")
        acc = np.full(x.shape, v[0])
        for j, r in enumerate(part.ramps(x)):
            if v[j + 1] != v[j]:
                acc = acc + (v[j + 1] - v[j]) * r
        return acc

    def veto_features(self, features: Mapping, context: Mapping | None, tier: int) -> list:
        """The features of this set's tier that are given and whose sensor is active."""
        active = set(active_sensors(context, tier))
        return [f for f in FEATURE_SETS[self.feature_set][tier]
                if features.get(f) is not None and FEATURE_SENSOR[f] in active]

    def _veto_layers(self, features: Mapping, context: Mapping) -> dict:
        tier = context_tier(context, features)
        parts = self.partitions(context, features)
        lander = context.get("lander")
        shape = np.shape(next(iter(features.values())))
        layers: dict = {}
        by_cause: dict = {}   # cause -> [veto v_c, certainty C_c, area sum, area count, seen]
        for f in self.veto_features(features, context, tier):
            s = self.feature_safety(f, features[f], parts)
            ok = ~np.isnan(s)
            s0 = np.where(ok, s, 0.0)
            layers[f"s_{f}"] = s
            acc = by_cause.setdefault(FEATURE_CAUSE[f], [np.ones(shape), np.zeros(shape),
                                                         np.zeros(shape), np.zeros(shape),
                                                         np.zeros(shape, bool)])
            acc[4] |= ok
            if f in AREA_FEATURES:
                acc[2] += s0
                acc[3] += ok
                continue
            c = np.where(ok, np.broadcast_to(feature_certainty(f, context, lander)
                                             if self.use_certainty else 1.0, shape), 0.0)
            layers[f"c_{f}"] = c
            acc[0] = np.minimum(acc[0], 1.0 - c * (1.0 - s0))
            acc[1] = np.maximum(acc[1], c)
        score = np.full(shape, np.nan)
        veto = np.ones(shape)
        area = [np.zeros(shape), np.zeros(shape)]
        for cause, (v, cert, a_sum, a_n, seen) in by_cause.items():
            with np.errstate(invalid="ignore", divide="ignore"):
                a = np.where(a_n > 0, a_sum / a_n, 1.0)
            # the area evidence speaks only as far as the resolving sensors cannot
            s_c = np.where(seen, np.minimum(v, cert + (1.0 - cert) * a), np.nan)
            layers[f"veto_{cause}"] = s_c
            # "safe iff every cause is absent": the engine's t-norm over the causes
            # (product by default, as the rule tables use; min with tnorm="min")
            if self.tnorm == "min":
                score = np.fmin(score, s_c)
            else:
                score = np.where(np.isnan(score), s_c, np.where(np.isnan(s_c), score,
                                                                 score * s_c))
            veto = np.minimum(veto, v)
            area[0] += a_sum
            area[1] += a_n
        with np.errstate(invalid="ignore", divide="ignore"):
            layers["base"] = np.where(area[1] > 0, area[0] / area[1], np.nan)
        layers["veto"] = veto
        layers["score"] = apply_observed(np.clip(score, 0.0, 1.0), context)
        return layers

    def assess_layers(self, features: Mapping, context: Mapping | None = None) -> dict:
        """Score s_f plus its layers.

        Printed form: every sensor's score ``s_<sensor>`` and certainty
        ``beta_<sensor>``. Veto form: every feature's safety ``s_<feature>`` and
        certainty ``c_<feature>``, the per-cause vetoes ``veto_<cause>``, ``base``
        and ``veto``.
        """
        context = resolve_context(features, context)
        if self.form == "veto":
            return self._veto_layers(features, context)
        tier = context_tier(context, features)
        parts = self.partitions(context, features)
        shape = np.shape(next(iter(features.values())))
        num = np.zeros(shape)
        den = np.zeros(shape)
        layers: dict = {}
        for sensor in active_sensors(context, tier):
            s = self.sensor_score(sensor, features, context, parts=parts, tier=tier)
            if s is None:
                continue
            beta = self.sensor_certainty(sensor, context, parts=parts) if self.use_certainty \
                else 1.0
            beta = np.broadcast_to(np.asarray(beta, dtype=float), shape)
            ok = ~np.isnan(s)  # beta = 0 where the sensor has no data (Eq. 9)
            b = np.where(ok, beta, 0.0)
            b0 = np.where(ok, s, 0.0)
            b0 *= b
            num += b0
            den += b
            layers[f"s_{sensor}"] = s
            layers[f"beta_{sensor}"] = beta
        with np.errstate(invalid="ignore", divide="ignore"):
            score = np.asarray(np.divide(num, den))  # Eq. 9; 0/0 (no sensor has data) -> NaN
        np.clip(score, 0.0, 1.0, out=score)
        layers["score"] = apply_observed(score, context)
        return layers

    def assess(self, features: Mapping, context: Mapping | None = None) -> np.ndarray:
        """Fuzzy safety score s_f (Eq. 9), shape ``(ny, nx)``, in [0, 1] (NaN: no data).

        Reads ``context["tier"]`` (else meta tier, else inferred from the features),
        ``context["lander"]`` (slope / rock limits scale the breakpoints),
        ``context["meta"]`` (``active``, ``altitude``, ``sun``, ``angular_rate``,
        ``sensors.<name>.range_min/max``) and the optional layers listed in
        :mod:`landsafe.fusion.certainty` (``observed`` = False -> NaN).
        """
        return self.assess_layers(features, context)["score"]

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA, "schema_version": SCHEMA_VERSION,
            "tnorm": self.tnorm, "defuzz": self.defuzz, "rules": self.rules,
            "use_certainty": self.use_certainty, "resolution": self.resolution,
            "camera_mode": self.camera_mode, "camera_points": self.camera_points,
            "membership": self.membership, "provenance": self.provenance,
            "feature_set": self.feature_set, "form": self.form, "tier_points": self.tier_points,
        }

    @classmethod
    def from_dict(cls, data) -> FuzzyEngine:
        """The engine of a :class:`~landsafe.fusion.model_schema.FuzzyModel` (or its dict,
        validated first: ConfigError naming the key)."""
        m = FuzzyModel.check(data, source="fuzzy model")
        eng = cls(tnorm=m.tnorm, defuzz=m.defuzz, rules=m.rules,
                  membership=m.membership.to_dict(), camera_mode=m.camera_mode,
                  camera_points=m.camera_points, use_certainty=m.use_certainty,
                  resolution=m.resolution, feature_set=m.feature_set, form=m.form,
                  tier_points=m.tier_points)
        eng.provenance = dict(m.provenance)
        return eng

    def save(self, path) -> Path:
        """Write the engine as JSON (atomically); returns the path."""
        return write_model(path, self.to_dict())

    @classmethod
    def load(cls, path) -> FuzzyEngine:
        """Read a file written by :meth:`save`; ConfigError naming the path if it is not one."""
        return cls.from_dict(FuzzyModel.read(path, what="fuzzy model"))
