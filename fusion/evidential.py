"""Evidential (Dempster-Shafer) reasoning engine (paper section 4, Eqs. 14-15).

Frame of discernment {safe, unsafe}; every mass function is an array whose last
axis is ``(m_safe, m_unsafe, m_theta)``. Each sensor's features are mapped to a
mass function by the heuristic in ``fusion/data/evidential.toml``, discounted by the
sensor's reliability, and the sensors are combined by Dempster's rule (Eq. 14).

The score is the pignistic probability BetP(safe) = m(safe) + m(Theta)/2 by
default. The printed Eq. 15, s_e = 1 - [m(unsafe) + m(safe)]/2 = (1 + m(Theta))/2,
is available as ``score="eq15"``: it ignores which way the evidence points (see
DESIGN.md and the tests). That is the ``printed`` form (Dempster over sensors,
Table 7-8 certainty; default of the ``paper`` feature set).

**Veto form** (``form="veto"``, default of the ``landsafe`` set). Each hazard
cause c (slope, roughness, rock, crater) has its own frame {absent, present}.
Every feature gives a mass on its cause's frame (``[veto]`` in
``evidential.toml``), discounted by ``reliability[sensor] x c_f``, the
certainty that the sensor resolves the cause
(:func:`~landsafe.fusion.certainty.feature_certainty`), so an unresolved
feature is vacuous; an area feature (``AREA_FEATURES``: relief at the radar
baseline, camera texture) is discounted by ``reliability x (1 - C_c)`` with
``C_c`` the largest certainty of the cause's resolving features in the cell, so
it speaks only where the cause is not resolved. The masses of one frame are combined by
Dempster's rule. A cell is safe iff every cause is absent: on the product frame
of the (independent) causes, the conjunctive combination of the cylindrical
extensions has no conflict and its plausibility of "all absent" is the product
``Pl(safe) = prod_c (1 - m_c(present))`` (``score="pl"``, the default): a vacuous
cause gives 1 (cannot veto), a resolved hazard ~0 (vetoes). ``score="betp"``
gives the pignistic probability of the same product frame, which also
factorises, ``prod_c (m_c(absent) + m_c(Theta) / 2)`` (each ignorant cause
halves it).
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Mapping

import numpy as np

from landsafe.fusion.certainty import (
    AREA_FEATURES,
    active_sensors,
    apply_observed,
    context_tier,
    feature_certainty,
    resolve_context,
)
from landsafe.fusion.fuzzy import FuzzyEngine, _sensor_features
from landsafe.fusion.membership import DATA_DIR
from landsafe.fusion.names import (
    DEFAULT_FORM,
    FEATURE_CAUSE,
    FEATURE_SENSOR,
    FORMS,
    SENSORS,
    check_printed_form,
)
from landsafe.terrain.config import ConfigError, LandsafeError

__all__ = ["EvidentialEngine", "dempster_combine", "discount", "VACUOUS"]

#: The vacuous mass function (total ignorance), ``(m_safe, m_unsafe, m_theta)``.
VACUOUS = np.array([0.0, 0.0, 1.0])


def discount(mass, reliability):
    """Shafer discounting: ``m'(A) = r m(A)`` for A != Theta, ``m'(Theta) = 1 - r + r m(Theta)``.

    Parameters
    ----------
    mass : array (..., 3)
    reliability : float or array broadcastable to ``mass[..., 0]``, in [0, 1]
    """
    m = np.asarray(mass, dtype=float)
    r = np.clip(np.asarray(reliability, dtype=float), 0.0, 1.0)
    out = np.empty(np.broadcast(m[..., 0], r).shape + (3,))
    out[..., 0] = r * m[..., 0]
    out[..., 1] = r * m[..., 1]
    out[..., 2] = 1.0 - out[..., 0] - out[..., 1]
    return out


def dempster_combine(*masses, tol: float = 1e-12, validate: bool = True):
    """Dempster's rule of combination for any number of sources (Eq. 14), vectorised.

    Parameters
    ----------
    *masses : arrays (..., 3)
        ``(m_safe, m_unsafe, m_theta)`` per source, broadcastable against each
        other. A source whose masses are NaN in a cell is vacuous there (a failed
        or inactive sensor changes nothing).
    tol : float
        Total conflict is declared where ``1 - K <= tol`` (1 - K is then rounding
        noise and dividing by it would amplify that noise).
    validate : bool
        Check that masses are non-negative and sum to 1 (within 1e-6).

    Returns
    -------
    combined : array (..., 3)
        Normalised combined masses. Where the sources are in total conflict
        (K = 1: e.g. one says certainly safe, another certainly unsafe) there is no
        normalised combination; there we return the vacuous mass (0, 0, 1) instead
        of dividing by zero, and ``conflict`` is 1.
    conflict : array (...)
        K, the mass the unnormalised conjunctive combination puts on the empty set.

    Notes
    -----
    With commonalities q(safe) = m_s + m_t, q(unsafe) = m_u + m_t, q(Theta) = m_t,
    the unnormalised conjunctive rule multiplies them across sources; then
    m(Theta) = Q_t, m(safe) = Q_s - Q_t, m(unsafe) = Q_u - Q_t and
    K = 1 - m(safe) - m(unsafe) - m(Theta). Dividing by 1 - K is Eq. 14, for all
    sources at once (Dempster's rule is associative).
    """
    if not masses:
        raise LandsafeError("dempster_combine: needs at least one mass function")
    planes = []
    for k, m in enumerate(masses):
        m = np.asarray(m, dtype=float)
        if m.shape[-1:] != (3,):
            raise LandsafeError(f"dempster_combine: mass {k} has shape {m.shape}; expected "
                                "(..., 3) = (m_safe, m_unsafe, m_theta)")
        ms, mu, mt = m[..., 0], m[..., 1], m[..., 2]
        if validate and m.size:
            dev = ms + mu
            dev += mt
            dev -= 1.0
            lo, hi = m.min(), max(dev.max(), -dev.min())
            if np.isnan(lo) or np.isnan(hi):  # NaN rows are vacuous: check the others
                lo, hi = np.nanmin(m, initial=0.0), np.nanmax(np.abs(dev), initial=0.0)
            if lo < -1e-9 or hi > 1e-6:
                raise LandsafeError(f"dempster_combine: mass {k} has negative entries or does "
                                    "not sum to 1")
        planes.append((ms, mu, mt))
    s, u, t, conflict = _combine_planes(planes, tol=tol)
    return np.stack([s, u, t], axis=-1), conflict


def _combine_planes(planes, *, tol: float = 1e-12):
    """Dempster's rule on masses given as (m_safe, m_unsafe, m_theta) planes.

    Assumes each source sums to 1, so q(safe) = 1 - m_unsafe, q(unsafe) = 1 - m_safe.
    """
    qs = qu = qt = None
    for ms, mu, mt in planes:
        bad = np.isnan(mt)
        if bad.any():  # failed / inactive source: vacuous
            ms, mu, mt = (np.where(bad, 0.0, ms), np.where(bad, 0.0, mu),
                          np.where(bad, 1.0, mt))
        if qs is None:
            qs, qu = np.array(1.0 - mu, dtype=float), np.array(1.0 - ms, dtype=float)
            qt = np.array(mt, dtype=float)
        else:
            qs *= 1.0 - mu
            qu *= 1.0 - ms
            qt = qt * mt
    s = qs
    s -= qt
    u = qu
    u -= qt
    norm = s + u
    norm += qt                     # 1 - K
    total = norm <= tol
    conflict = np.clip(1.0 - norm, 0.0, 1.0)
    if np.any(total):  # no normalised combination: vacuous, conflict 1 (no division by 0)
        norm = np.where(total, 1.0, norm)
        s, u = np.where(total, 0.0, s), np.where(total, 0.0, u)
        qt = np.where(total, 1.0, qt)
        conflict = np.where(total, 1.0, conflict)
    inv = 1.0 / norm
    return s * inv, u * inv, qt * inv, conflict


def _load_mapping(source=None) -> dict:
    if source is None:
        source = DATA_DIR / "evidential.toml"
    if isinstance(source, Mapping):
        return copy.deepcopy(dict(source))
    with open(source, "rb") as fh:
        return tomllib.load(fh)


def _feature_mass(part, labels: Mapping, x):
    """(m_safe, m_unsafe) of one feature: sum over labels of membership x label mass.

    With a Ruspini partition, sum_k v_k mu_k(x) = v_0 + sum_j (v_{j+1} - v_j) r_j(x)
    over the partition's ramps r_j, which are computed once for both masses.
    """
    x = np.asarray(x, dtype=float)
    if not hasattr(part, "ramps"):  # Boolean partition: degree = clipped value
        mu = part.memberships(x, list(labels))
        return (sum(mu[k] * float(v[0]) for k, v in labels.items()),
                sum(mu[k] * float(v[1]) for k, v in labels.items()))
    unknown = [k for k in labels if k not in part.labels]
    if unknown:
        raise ConfigError(f"evidential mapping: unknown label(s) {unknown} for "
                          f"{part.name!r}; allowed: {list(part.labels)}")
    ramps = part.ramps(x)
    out = []
    for col in (0, 1):
        v = [float(labels[k][col]) if k in labels else 0.0 for k in part.labels]
        acc = np.full(x.shape, v[0])
        for j, r in enumerate(ramps):
            dv = v[j + 1] - v[j]
            if dv:
                acc += dv * r
        out.append(acc)
    return out[0], out[1]


class EvidentialEngine:
    """Dempster-Shafer safety assessment over a safety grid.

    Parameters
    ----------
    score : {"betp", "eq15"}
        BetP(safe) = ½[1 + m(safe) - m(unsafe)] (default) or the printed Eq. 15.
    reliability : mapping, optional
        Base reliability per sensor, overriding ``evidential.toml``.
    use_certainty : bool
        Multiply the base reliability by the fuzzy certainty of Tables 7-8.
    mapping : path or mapping, optional
        Replaces ``fusion/data/evidential.toml``.
    fuzzy : FuzzyEngine, optional
        Supplies the membership partitions and certainties (default ``FuzzyEngine()``),
        and the feature set (its ``feature_set``).
    form : {"printed", "veto"}, optional
        Dempster over sensors or the per-cause veto (module docstring); default
        ``DEFAULT_FORM[fuzzy.feature_set]``.

    ``score``: printed form ``"betp"`` (default) or ``"eq15"``; veto form ``"pl"``
    (default) or ``"betp"`` (None picks the form's default).
    """

    def __init__(self, *, score: str | None = None, reliability: Mapping | None = None,
                 use_certainty: bool = True, mapping=None, fuzzy: FuzzyEngine | None = None,
                 form: str | None = None):
        self.fuzzy = fuzzy if fuzzy is not None else FuzzyEngine()
        self.form = DEFAULT_FORM[self.fuzzy.feature_set] if form is None else form
        if self.form not in FORMS:
            raise ConfigError(f"form: {self.form!r} is not allowed; expected one of {FORMS}")
        check_printed_form(self.form, self.fuzzy.feature_set)
        allowed = ("betp", "eq15") if self.form == "printed" else ("pl", "betp")
        score = allowed[0] if score is None else score
        if score not in allowed:
            raise ConfigError(f"score: {score!r} is not allowed in the {self.form} form; "
                              f"expected one of {allowed}")
        self.score = score
        self.use_certainty = bool(use_certainty)
        self.mapping = _load_mapping(mapping)
        self.reliability = {s: float(self.mapping[s]["reliability"]) for s in SENSORS}
        for s, r in (reliability or {}).items():
            if s not in self.reliability or not 0.0 <= float(r) <= 1.0:
                raise ConfigError(f"reliability.{s}: {r!r} is not allowed; expected a sensor "
                                  "in radar/camera/lidar and a number in [0, 1]")
            self.reliability[s] = float(r)

    def sensor_mass(self, sensor: str, features: Mapping, context=None, *, parts=None,
                    tier=None):
        """Undiscounted mass planes (m_safe, m_unsafe, m_theta); NaN where a feature is missing.

        Returns None if the sensor's features are absent.
        """
        tier = context_tier(context, features) if tier is None else tier
        parts = self.fuzzy.partitions(context, features) if parts is None else parts
        table = self.mapping[sensor]
        safe = unsafe = None
        for var, name in _sensor_features(sensor, tier).items():
            if features.get(name) is None:
                return None
            fs, fu = _feature_mass(parts[var], table[var], features[name])
            safe = fs if safe is None else np.minimum(safe, fs)      # all features must agree
            unsafe = fu if unsafe is None else np.maximum(unsafe, fu)  # one hazard suffices
        return safe, unsafe, 1.0 - safe - unsafe

    def _veto_layers(self, features: Mapping, context: Mapping) -> dict:
        tier = context_tier(context, features)
        fz = self.fuzzy
        parts = fz.partitions(context, features)
        lander = context.get("lander")
        shape = np.shape(next(iter(features.values())))
        groups: dict = {}
        seen = np.zeros(shape, dtype=bool)
        feats = fz.veto_features(features, context, tier)
        cert, resolved = {}, {}      # per feature c_f; per cause C_c = max_f c_f
        for f in feats:
            if f in AREA_FEATURES:
                continue
            ok = ~np.isnan(np.asarray(features[f], float))
            c = (np.broadcast_to(feature_certainty(f, context, lander), shape)
                 if self.use_certainty else np.ones(shape))
            cert[f] = np.where(ok, c, 0.0)
            cause = FEATURE_CAUSE[f]
            resolved[cause] = np.maximum(resolved.get(cause, 0.0), cert[f])
        for f in feats:
            var = fz.veto_variable(f)
            try:
                table = self.mapping["veto"][var]
            except KeyError:
                raise ConfigError(f"evidential mapping: veto.{var} missing (feature "
                                  f"{f!r})") from None
            ma, mp = _feature_mass(parts[var], table, features[f])
            seen |= ~np.isnan(ma)
            r = self.reliability[FEATURE_SENSOR[f]]
            cause = FEATURE_CAUSE[f]
            if f in AREA_FEATURES:
                # area evidence speaks only as far as the resolving sensors cannot
                r = r * (1.0 - resolved.get(cause, 0.0))
            else:
                r = r * cert[f]
            da, dp = r * ma, r * mp                       # Shafer discounting
            groups.setdefault(cause, []).append((da, dp, 1.0 - da - dp))  # NaN -> vacuous
        layers: dict = {}
        score = np.ones(shape)
        m_theta = np.ones(shape)
        conflict = np.zeros(shape)
        for g, planes in groups.items():
            ma, mp, mt, k = _combine_planes(planes)
            layers[f"m_present_{g}"] = mp
            score = score * ((1.0 - mp) if self.score == "pl" else (ma + 0.5 * mt))
            m_theta = m_theta * mt
            conflict = np.maximum(conflict, k)
        layers.update({"m_theta": m_theta, "conflict": conflict})
        layers["score"] = apply_observed(np.where(seen, np.clip(score, 0.0, 1.0), np.nan),
                                         context)
        return layers

    def assess_layers(self, features: Mapping, context: Mapping | None = None) -> dict:
        """``score``, ``m_safe``, ``m_unsafe``, ``m_theta``, ``conflict`` layers (ny, nx).

        Cells no sensor observed are vacuous (m_theta = 1); ``score`` is NaN there
        (no evidence at all), like the other engines. Veto form: ``score``,
        ``m_present_<cause>``, ``m_theta`` (product of the
        causes' ignorance) and ``conflict`` (the largest within a cause).
        """
        context = resolve_context(features, context)
        if self.form == "veto":
            return self._veto_layers(features, context)
        tier = context_tier(context, features)
        parts = self.fuzzy.partitions(context, features)
        shape = np.shape(next(iter(features.values())))
        planes = []
        seen = np.zeros(shape, dtype=bool)
        for sensor in active_sensors(context, tier):
            m = self.sensor_mass(sensor, features, context, parts=parts, tier=tier)
            if m is None:
                continue
            r = self.reliability[sensor]
            if self.use_certainty:
                r = r * np.asarray(self.fuzzy.sensor_certainty(sensor, context, parts=parts))
            seen |= ~np.isnan(m[2])
            ds, du = r * m[0], r * m[1]          # Shafer discounting
            planes.append((ds, du, 1.0 - ds - du))  # NaN stays NaN -> vacuous
        if planes:
            ms, mu, mt, conflict = _combine_planes(planes)
        else:
            ms, mu = np.zeros(shape), np.zeros(shape)
            mt, conflict = np.ones(shape), np.zeros(shape)
        if self.score == "betp":
            s = 0.5 * (1.0 + ms - mu)          # BetP(safe) = m(safe) + m(Theta)/2
        else:
            s = 1.0 - 0.5 * (mu + ms)          # Eq. 15 as printed
        s = apply_observed(np.where(seen, np.clip(s, 0.0, 1.0), np.nan), context)
        return {"score": s, "m_safe": ms, "m_unsafe": mu, "m_theta": mt, "conflict": conflict}

    def assess(self, features: Mapping, context: Mapping | None = None) -> np.ndarray:
        """Evidential safety score s_e (BetP by default), shape ``(ny, nx)``.

        Reads the same ``context`` keys as :meth:`FuzzyEngine.assess` (tier, lander,
        meta, certainty layers).
        """
        return self.assess_layers(features, context)["score"]
