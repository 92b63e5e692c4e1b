"""Fuzzy reasoning engine (paper section 4, Tables 4-8, Eq. 9), vectorised.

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

from landsafe.fusion._modelio import check_schema, read_model, write_model
from landsafe.fusion.certainty import (
    active_sensors,
    apply_observed,
    certainty_inputs,
    context_tier,
    resolve_context,
)
from landsafe.fusion.membership import load_membership, resolve_partition
from landsafe.fusion.rules import NORMS, load_rule_tables
from landsafe.terrain.config import ConfigError

__all__ = ["FuzzyEngine", "SAFETY_TABLES", "CERTAINTY_TABLES", "SENSOR_FEATURES"]

SCHEMA = "landsafe.fusion.fuzzy"
SCHEMA_VERSION = 1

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
        If False every sensor gets beta = 1 in Eq. 9.
    resolution : int
        Samples of the output universe for the centroid defuzzifier.
    """

    def __init__(self, *, tnorm: str = "product", defuzz: str = "weighted",
                 rules: str = "reinterpreted", membership=None,
                 membership_overrides: Mapping | None = None, camera_mode: str | None = None,
                 camera_points=None, use_certainty: bool = True, resolution: int = 101):
        if tnorm not in NORMS:
            raise ConfigError(f"tnorm: {tnorm!r} is not allowed; expected one of {sorted(NORMS)}")
        if defuzz not in ("weighted", "centroid"):
            raise ConfigError(f"defuzz: {defuzz!r} is not allowed; expected 'weighted' or "
                              "'centroid'")
        self.tnorm = tnorm
        self.defuzz = defuzz
        self.rules = rules
        self.use_certainty = bool(use_certainty)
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

    def partitions(self, context=None, features=None) -> dict:
        """Membership partitions of every input variable, scaled for ``context["lander"]``."""
        lander = (context or {}).get("lander")
        names = ("height", "slope", "lidar_roughness", "hazard", "reflectance", "incidence",
                 "range", "sun_angle", "angular_motion")
        parts = {n: resolve_partition(self.membership, n, lander) for n in names}
        parts["camera_roughness"] = resolve_partition(
            self.membership, "camera_roughness", lander, points=self._camera_points(features))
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

    def assess_layers(self, features: Mapping, context: Mapping | None = None) -> dict:
        """Score s_f plus every sensor's score ``s_<sensor>`` and certainty ``beta_<sensor>``."""
        context = resolve_context(features, context)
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
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> FuzzyEngine:
        check_schema(data, SCHEMA, SCHEMA_VERSION, "fuzzy model")
        eng = cls(tnorm=data["tnorm"], defuzz=data["defuzz"], rules=data["rules"],
                  membership=data["membership"], camera_mode=data["camera_mode"],
                  camera_points=data["camera_points"], use_certainty=data["use_certainty"],
                  resolution=data["resolution"])
        eng.provenance = dict(data.get("provenance") or {})
        return eng

    def save(self, path) -> Path:
        """Write the engine as JSON (atomically); returns the path."""
        return write_model(path, self.to_dict())

    @classmethod
    def load(cls, path) -> FuzzyEngine:
        """Read a file written by :meth:`save`; ConfigError naming the path if it is not one."""
        return cls.from_dict(read_model(path, what="fuzzy model", schema=SCHEMA,
                                        version=SCHEMA_VERSION))
