"""Inputs of the sensor-certainty rules (paper Tables 7 and 8) from a context.

The ``context`` dict an engine receives (contract: ``tier``, ``lander``, the frame
``meta`` and auxiliary per-cell layers) is read here, in one place:

=====================  =====================================================  =============
certainty input        read from (first found)                                 if missing
=====================  =====================================================  =============
reflectance (r, l)     ``<sensor>_intensity`` layer / its median over valid     1.0 (LIGHT)
                       cells (relative brightness; no calibrated unit)
incidence (r, l) rad   ``<sensor>_incidence``, else ``incidence_angle`` layer   0 (nadir)
range (r, c, l)        ``range[<sensor>]`` (layer or scalar),                   0.5 (DISTANT)
                       ``range_<sensor>``, ``<sensor>_range``, else
                       ``meta["altitude"]``; normalised as
                       (r - range_min) / (range_max - range_min) with
                       ``meta["sensors"][<sensor>]``
sun_angle (c) rad      ``meta["sun"]["direction"]`` (else ``elevation_deg``)    ConfigError
angular_motion (c)     norm of ``meta["angular_rate"]`` (rad/s)                 0 rad/s
=====================  =====================================================  =============

The names match ``landsafe.fusion.features.AUX_LAYERS`` (``FeatureSet.aux``). If
the features passed to an engine are a ``FeatureSet`` and the context has no
``aux``, its ``.aux``, ``.observed`` and ``.tier`` are used
(:func:`resolve_context`). ``context["observed"]`` (bool layer) = False gives NaN
scores.

NaN entries of a layer take the value of the last column. Layers are looked
up in ``context`` itself and then in ``context["aux"]``; the frame meta is
``context["meta"]`` (or ``context`` itself when it has no "meta").
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from landsafe.fusion.names import FEATURE_CAUSE, FEATURE_SENSOR, SENSORS, TIER_SENSORS, check_tier
from landsafe.terrain.config import ConfigError
from landsafe.terrain.resolvability import resolution_certainty, sensor_spacing_m

__all__ = ["AREA_FEATURES", "SENSORS", "active_sensors", "apply_observed", "certainty_inputs",
           "context_layer", "context_meta", "context_tier", "feature_certainty",
           "resolve_context", "sensor_spacing"]

#: Features that measure a cell's area, not a footprint-sized hazard: the radar's
#: relief over its beam baseline (hundreds of m) and the camera's texture statistics
#: (breakpoints fitted from training quantiles, not a hazard size). In the veto form
#: they rank cells (the Eq. 9 base) but never veto one; every other feature vetoes
#: with the certainty its sensor resolves the feature's hazard cause at.
AREA_FEATURES = frozenset({"height", "radar_slope", "camera_roughness", "texture_gradient",
                           "texture_spread", "shadow_fraction"})


DEFAULT_RANGE_NORM = 0.5


def resolve_context(features, context: Mapping | None) -> dict:
    """The context, completed from a ``FeatureSet`` (``.aux``, ``.observed``, ``.tier``)."""
    ctx = dict(context or {})
    aux = getattr(features, "aux", None)
    if isinstance(aux, Mapping) and "aux" not in ctx:
        ctx["aux"] = aux
        if "observed" not in ctx and getattr(features, "observed", None) is not None:
            ctx["observed"] = features.observed
    if ctx.get("tier") is None and context_meta(ctx).get("tier") is None and \
            getattr(features, "tier", None) is not None:
        ctx["tier"] = features.tier
    return ctx


def context_meta(context: Mapping | None) -> Mapping:
    if not context:
        return {}
    meta = context.get("meta")
    return meta if isinstance(meta, Mapping) else context


def context_layer(context: Mapping | None, key: str):
    """A layer or value named ``key`` from the context (or its ``aux`` dict), else None."""
    if not context:
        return None
    if key in context and context[key] is not None:
        return context[key]
    aux = context.get("aux")
    if isinstance(aux, Mapping) and aux.get(key) is not None:
        return aux[key]
    return None


def context_tier(context: Mapping | None, features: Mapping | None = None) -> int:
    """The tier: ``context["tier"]``, ``meta["tier"]``, else inferred from the features
    (lidar features or f5: 3; camera features: 2; else 1)."""
    tier = None
    if context:
        tier = context.get("tier")
        if tier is None:
            tier = context_meta(context).get("tier")
    if tier is None and features is not None:  # the tier whose sensors the features need
        sensors = {FEATURE_SENSOR.get(k) for k in features}
        tier = 3 if "lidar" in sensors or "rocks" in features else 2 if "camera" in sensors else 1
    if tier is None:
        tier = 3
    return check_tier(tier, "context.tier")


def active_sensors(context: Mapping | None, tier: int) -> tuple:
    """Sensors of the tier that the frame meta lists as active (all if not listed)."""
    sensors = TIER_SENSORS[tier]
    active = context_meta(context).get("active")
    if active is None:
        return sensors
    return tuple(s for s in sensors if s in set(active))


def apply_observed(score, context):
    """NaN where ``context["observed"]`` (bool layer, if given) is False."""
    obs = context_layer(context, "observed")
    if obs is None:
        return score
    return np.where(np.asarray(obs, dtype=bool), score, np.nan)


def _range_norm(context, sensor):
    meta = context_meta(context)
    rng = None
    ranges = context_layer(context, "range")
    if isinstance(ranges, Mapping):
        rng = ranges.get(sensor)
    for key in (f"range_{sensor}", f"{sensor}_range"):
        if rng is None:
            rng = context_layer(context, key)
    if rng is None:
        rng = meta.get("altitude")
    spec = (meta.get("sensors") or {}).get(sensor) or {}
    lo, hi = spec.get("range_min"), spec.get("range_max")
    if rng is None or lo is None or hi is None or not hi > lo:
        return DEFAULT_RANGE_NORM
    norm = (np.asarray(rng, dtype=float) - float(lo)) / (float(hi) - float(lo))
    return _fill(norm, DEFAULT_RANGE_NORM)


def _fill(x, default):
    """NaN entries of a layer (no return there) take the documented default."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 0:
        return default if np.isnan(x) else float(x)
    return np.where(np.isnan(x), default, x)


def _relative_intensity(layer):
    inten = np.asarray(layer, dtype=float)
    valid = inten[np.isfinite(inten) & (inten > 0)]
    if valid.size == 0:
        return 1.0
    return _fill(inten / float(np.median(valid)), 1.0)


def sun_elevation(meta: Mapping) -> float:
    """Sun elevation above the horizon, radians, from the frame meta (no default sun).

    ``meta["sun"]["direction"]`` (a terrain-frame unit vector) is the form inside
    the code; ``elevation_deg`` (the form at the edges) is read if there is no vector.
    """
    sun = meta.get("sun")
    if isinstance(sun, Mapping) and sun.get("direction") is not None:
        d = np.asarray(sun["direction"], dtype=float)
        if d.shape == (3,) and np.isfinite(d).all() and np.linalg.norm(d) > 0:
            return float(np.arcsin(np.clip(d[2] / np.linalg.norm(d), -1.0, 1.0)))
    elif isinstance(sun, Mapping) and sun.get("elevation_deg") is not None:
        return math.radians(float(sun["elevation_deg"]))
    raise ConfigError(f"frame meta sun = {sun!r}: the camera's certainty (Table 8) needs the "
                      "sun's 'direction' (or 'elevation_deg'); a frame has no default sun")


def certainty_inputs(sensor: str, context: Mapping | None) -> dict:
    """Inputs of Table 7 (radar, lidar) or Table 8 (camera), scalars or layers."""
    meta = context_meta(context)
    if sensor == "camera":
        rate = meta.get("angular_rate")
        return {
            "sun_angle": sun_elevation(meta),
            "angular_motion": 0.0 if rate is None else float(np.linalg.norm(rate)),
            "range": _range_norm(context, sensor),
        }
    inten = context_layer(context, f"{sensor}_intensity")
    inc = context_layer(context, f"{sensor}_incidence")
    if inc is None:
        inc = context_layer(context, "incidence_angle")
    return {
        "reflectance": 1.0 if inten is None else _relative_intensity(inten),
        "incidence": 0.0 if inc is None else _fill(inc, 0.0),
        "range": _range_norm(context, sensor),
    }


def sensor_spacing(context: Mapping | None, sensor: str):
    """Ground sample spacing (m) of ``sensor``: a layer or a scalar; NaN where unknown.

    The ``spacing_<sensor>`` aux layer (the onboard estimate per cell, NaN where
    the sensor does not see the cell) when present; else the nadir spacing
    :func:`~landsafe.terrain.resolvability.sensor_spacing_m` from
    ``meta["altitude"]`` and ``meta["sensors"][sensor]`` (``fov_deg``, ``shape``);
    NaN (nothing resolved) when neither is known.
    """
    layer = context_layer(context, f"spacing_{sensor}")
    if layer is not None:
        return np.asarray(layer, dtype=float)
    meta = context_meta(context)
    spec = (meta.get("sensors") or {}).get(sensor) or {}
    if meta.get("altitude") is None or "shape" not in spec or not (
            spec.get("fov_deg") or spec.get("scan_fov_deg")):
        return math.nan
    return sensor_spacing_m(sensor, float(meta["altitude"]), spec)


def feature_certainty(feature: str, context: Mapping | None, lander=None):
    """Certainty in [0, 1] that ``feature``'s sensor resolves its hazard cause (a layer or scalar).

    ``resolution_certainty(FEATURE_SENSOR[f], FEATURE_CAUSE[f], spacing, lander)``
    (:mod:`landsafe.terrain.resolvability`, the rule the truth's assessable masks
    use); 0 for the area features, which never veto.
    """
    if feature in AREA_FEATURES:
        return 0.0
    sensor = FEATURE_SENSOR[feature]
    if lander is None:
        lander = (context or {}).get("lander")
    return resolution_certainty(sensor, FEATURE_CAUSE[feature], sensor_spacing(context, sensor),
                                lander)
