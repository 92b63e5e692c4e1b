"""Probabilistic reasoning engine: naive Bayes per tier (paper section 4, Eqs. 10-13).

Features are conditionally independent given the safety class S (Eq. 12):
continuous features are Gaussian with maximum-likelihood means and variances
(as scikit-learn's ``GaussianNB``, including its ``var_smoothing``), Boolean
features (craters, rocks) Bernoulli with Laplace smoothing ``alpha`` (as
``BernoulliNB``). The per-feature log-likelihoods are added to one log prior;
s_p = P(S = safe | f) (Eq. 13).

Missing features (NaN: inactive or failed sensor, unobserved cell) are
marginalised out: their log-likelihood term is dropped in that cell, which is
exact for naive Bayes (the marginal of a product over one factor integrates that
factor to 1). Models persist as JSON, never pickle.

Two fixes of the paper's naive Bayes, both recorded in the model:

* **No duplicated evidence**: a feature whose training values correlate with an
  earlier one (feature order) by ``|r| > max_correlation`` (0.95) is dropped
  (``dropped``: feature -> [kept feature, r]); f6 and f2 at tier 3 are one
  measurement (r = 0.994) and would otherwise count twice.
* **Heavy tails**: a Gaussian feature that is nonnegative in training and has a
  skewness > ``max_skew`` (1) is modelled as ``log1p(x / scale)``, ``scale`` =
  the median of its positive training values (``transforms``: feature ->
  {"kind": "log1p", "scale"}).

``fit`` takes ``sample_weight`` (the area tiers' training targets give every
cell twice, safe and unsafe, weighted by its safe / unsafe area fraction,
:mod:`landsafe.datasets.evaluation.targets`): weighted counts, means and
variances (as ``GaussianNB.fit(..., sample_weight)``).

JSON layout of one tier (``BayesEngine.save``)::

    {"schema": "landsafe.fusion.bayes", "schema_version": 2, "tier": 3,
     "features": ["height", ...], "kinds": {"height": "gaussian", "rocks": "bernoulli"},
     "classes": [0, 1], "class_names": ["unsafe", "safe"],
     "class_count": [n0, n1], "class_prior": [p0, p1],
     "var_smoothing": 1e-9, "epsilon": ..., "alpha": 1.0, "all_missing": "nan",
     "gaussian": {"height": {"theta": [mu0, mu1], "var": [v0, v1], "count": [...]}},
     "bernoulli": {"rocks": {"p": [P(f=1|unsafe), P(f=1|safe)], "count": [...]}},
     "used": [...], "dropped": {...}, "transforms": {...}, "provenance": {...}}

and of the container (``TieredBayes.save``)::

    {"schema": "landsafe.fusion.tiered_bayes", "schema_version": 1,
     "tiers": {"1": {<one tier>}, "2": {...}, "3": {...}}, "provenance": {...}}

A file of another schema or version, or with any value out of its range, raises
``ConfigError`` naming the key and the value (:mod:`landsafe.fusion.model_schema`
defines both layouts).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from landsafe.fusion._modelio import read_json_file, write_model
from landsafe.fusion.certainty import apply_observed, context_tier, resolve_context
from landsafe.fusion.model_schema import (
    BAYES_SCHEMA,
    BAYES_VERSION,
    TIERED_BAYES_SCHEMA,
    BayesTierModel,
    TieredBayesModel,
)
from landsafe.fusion.names import (
    BOOLEAN_FEATURES,
    FEATURE_SETS,
    FEATURES_BY_TIER,
    check_feature_set,
    check_tier,
)
from landsafe.terrain.config import ConfigError, LandsafeError

__all__ = ["BayesEngine", "TieredBayes", "load_bayes", "BOOLEAN_FEATURES",
           "TIER_FEATURES"]

SCHEMA = BAYES_SCHEMA
TIERED_SCHEMA = TIERED_BAYES_SCHEMA
SCHEMA_VERSION = BAYES_VERSION


#: Table 3 (the tier's features), from the one copy in :mod:`landsafe.fusion.names`.
TIER_FEATURES = FEATURES_BY_TIER


def _as_matrix(X, names) -> tuple[np.ndarray, tuple]:
    """(n, d) float matrix from a 2-D array or a mapping of columns; returns (X, shape)."""
    if isinstance(X, Mapping):
        shape = None
        cols = []
        for name in names:
            if X.get(name) is not None:
                a = np.asarray(X[name], dtype=float)
                shape = a.shape if shape is None else shape
                if a.shape != shape:
                    raise LandsafeError(f"features: {name!r} has shape {a.shape}; expected "
                                        f"{shape} like the others")
        if shape is None:
            if not X:
                raise LandsafeError("features: empty mapping")
            shape = np.shape(next(iter(X.values())))
        n = int(np.prod(shape))
        for name in names:
            a = X.get(name)
            cols.append(np.full(n, np.nan) if a is None else np.asarray(a, float).reshape(n))
        return np.stack(cols, axis=1), shape
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != len(names):
        raise LandsafeError(f"X: shape {X.shape}; expected (n_cells, {len(names)}) with "
                            f"columns {list(names)}")
    return X, (X.shape[0],)


def _wvar(v, w):
    """Weighted (ML) variance of the finite entries of ``v``."""
    ok = np.isfinite(v)
    v, w = v[ok], w[ok]
    if v.size == 0 or w.sum() <= 0:
        return 0.0
    m = np.average(v, weights=w)
    return float(np.average((v - m) ** 2, weights=w))


class BayesEngine:
    """Gaussian/Bernoulli naive Bayes for one tier, sklearn-style.

    Parameters
    ----------
    tier : {1, 2, 3}
        Selects the features of Table 3 unless ``features`` is given.
    features : sequence of str, optional
    var_smoothing : float
        Added to every variance: ``var_smoothing * max_j var(X_j)`` (as GaussianNB).
    alpha : float
        Laplace smoothing of the Bernoulli features (as BernoulliNB).
    all_missing : {"nan", "prior"}
        Score where every feature is missing: NaN (default, "no assessment") or the
        class prior (the exact marginal).
    feature_set : {"paper", "landsafe"}
        The set whose tier features are used unless ``features`` is given.
    max_correlation : float or None
        Drop a feature correlating above this with an earlier one (None: keep all).
    max_skew : float or None
        Log-transform nonnegative Gaussian features more skewed than this (None: never).

    Attributes
    ----------
    classes_ : [0, 1]  (0 = unsafe, 1 = safe)
    class_count_, class_prior_ : arrays (2,)
    theta_, var_ : dict feature -> array (2,) for Gaussian features
    prob_ : dict feature -> array (2,) P(f = 1 | S) for Boolean features
    epsilon_ : float
    """

    def __init__(self, tier: int = 3, *, features=None, var_smoothing: float = 1e-9,
                 alpha: float = 1.0, all_missing: str = "nan", feature_set: str = "paper",
                 max_correlation: float | None = 0.95, max_skew: float | None = 1.0):
        check_tier(tier, "BayesEngine tier")
        if all_missing not in ("nan", "prior"):
            raise ConfigError(f"all_missing: {all_missing!r} is not allowed; expected 'nan' "
                              "or 'prior'")
        self.tier = int(tier)
        self.feature_set = check_feature_set(feature_set)
        self.features = (tuple(features) if features is not None
                         else FEATURE_SETS[self.feature_set][self.tier])
        self.max_correlation = None if max_correlation is None else float(max_correlation)
        self.max_skew = None if max_skew is None else float(max_skew)
        self.used = self.features
        self.dropped: dict = {}
        self.transforms: dict = {}
        self.var_smoothing = float(var_smoothing)
        self.alpha = float(alpha)
        self.all_missing = all_missing
        self.provenance: dict = {}

    @property
    def kinds(self) -> dict:
        return {f: ("bernoulli" if f in BOOLEAN_FEATURES else "gaussian") for f in self.features}

    def fit(self, X, y, *, sample_weight=None,
            provenance: Mapping | None = None) -> BayesEngine:
        """Fit by weighted maximum likelihood from training cells.

        Parameters
        ----------
        X : array (n, d) with columns ``self.features``, or mapping name -> array
            NaN = missing; each feature is fitted on the cells where it is present.
        y : array (n,) or the mapping's shape
            Cell labels, 1/True = safe, 0/False = unsafe; NaN labels are dropped.
        sample_weight : array (n,), optional
            Nonnegative row weights (default 1).
        provenance : mapping, optional
            Stored in the JSON (training set, split, seed, ...).
        """
        X, _ = _as_matrix(X, self.features)
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape[0] != X.shape[0]:
            raise LandsafeError(f"y: {y.shape[0]} labels for {X.shape[0]} cells")
        w = (np.ones(y.size) if sample_weight is None
             else np.asarray(sample_weight, dtype=float).reshape(-1))
        if w.shape != y.shape or not np.all(np.isfinite(w) & (w >= 0)):
            raise ConfigError(f"sample_weight: expected {y.size} finite weights >= 0")
        keep = np.isfinite(y) & (w > 0)
        X, y, w = X[keep], y[keep].astype(int), w[keep]
        if not np.isin(y, (0, 1)).all():
            raise LandsafeError("y: labels must be 0 (unsafe) or 1 (safe)")
        count = np.array([w[y == 0].sum(), w[y == 1].sum()], dtype=float)
        if (count == 0).any():
            raise LandsafeError(f"y: both classes needed to fit; got weight {count[0]:g} "
                                f"unsafe and {count[1]:g} safe")
        self._select(X)
        cols = {f: self._transform(f, X[:, self.features.index(f)]) for f in self.used}
        self.classes_ = np.array([0, 1])
        self.class_count_ = count
        self.class_prior_ = count / count.sum()
        variances = [_wvar(c, w) for f, c in cols.items()
                     if self.kinds[f] == "gaussian" and np.isfinite(c).any()]
        self.epsilon_ = self.var_smoothing * (max(variances) if variances else 0.0)
        self.theta_, self.var_, self.prob_, self.feature_count_ = {}, {}, {}, {}
        for f, col in cols.items():
            th, va, pr, cnt = np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)
            for c in (0, 1):
                sel = (y == c) & np.isfinite(col)
                v, wc = col[sel], w[sel]
                cnt[c] = wc.sum()
                if self.kinds[f] == "gaussian":
                    th[c] = np.average(v, weights=wc) if cnt[c] > 0 else 0.0
                    va[c] = (_wvar(v, wc) if cnt[c] > 0 else 0.0) + self.epsilon_
                else:
                    pr[c] = (wc[v > 0].sum() + self.alpha) / (cnt[c] + 2.0 * self.alpha)
            self.feature_count_[f] = cnt
            if self.kinds[f] == "gaussian":
                if (cnt == 0).any() or (va <= 0).any():
                    raise LandsafeError(f"feature {f!r}: needs values with non-zero variance "
                                        f"in both classes to fit (counts {cnt.tolist()})")
                self.theta_[f], self.var_[f] = th, va
            else:
                self.prob_[f] = pr
        self.provenance = dict(provenance or {})
        return self

    def _select(self, X):
        """Choose ``used`` (drop near-duplicates) and ``transforms`` from training X."""
        self.dropped, self.transforms, used = {}, {}, []
        for j, f in enumerate(self.features):
            x = X[:, j]
            dup = None
            if self.max_correlation is not None:
                for g in used:
                    z = X[:, self.features.index(g)]
                    ok = np.isfinite(x) & np.isfinite(z)
                    if ok.sum() > 2 and x[ok].std() > 0 and z[ok].std() > 0:
                        r = float(np.corrcoef(x[ok], z[ok])[0, 1])
                        if abs(r) > self.max_correlation:
                            dup = [g, r]
                            break
            if dup is not None:
                self.dropped[f] = dup
                continue
            used.append(f)
            v = x[np.isfinite(x)]
            if (self.max_skew is not None and self.kinds[f] == "gaussian" and v.size > 2
                    and v.min() >= 0 and v.std() > 0):
                skew = float(np.mean((v - v.mean()) ** 3) / v.std() ** 3)
                if skew > self.max_skew:
                    pos = v[v > 0]
                    self.transforms[f] = {"kind": "log1p", "scale": float(np.median(pos)),
                                          "skew": skew}
        self.used = tuple(used)

    def _transform(self, f, x):
        """Feature ``f`` as modelled (``log1p(max(x, 0) / scale)`` where transformed)."""
        t = self.transforms.get(f)
        x = np.asarray(x, dtype=float)
        if t is None:
            return x
        return np.log1p(np.maximum(x, 0.0) / t["scale"])

    def _check_fitted(self):
        if not hasattr(self, "class_prior_"):
            raise LandsafeError("BayesEngine: not fitted (call fit or load)")

    def joint_log_likelihood(self, X) -> tuple[np.ndarray, np.ndarray, tuple]:
        """log P(S) + sum of present features' log P(f | S): (n, 2), n_present (n,), shape."""
        self._check_fitted()
        X, shape = _as_matrix(X, self.features)
        jll = np.tile(np.log(self.class_prior_), (X.shape[0], 1))
        n_present = np.zeros(X.shape[0], dtype=int)
        for f in self.used:
            x = self._transform(f, X[:, self.features.index(f)])
            ok = np.isfinite(x)
            if not ok.any():
                continue
            n_present += ok
            x0 = np.where(ok, x, 0.0)[:, None]
            if f in self.theta_:
                th, va = self.theta_[f], self.var_[f]
                ll = -0.5 * np.log(2.0 * math.pi * va) - 0.5 * (x0 - th) ** 2 / va
            else:
                p = self.prob_[f]
                b = (x0 > 0)
                ll = np.where(b, np.log(p), np.log1p(-p))
            jll += np.where(ok[:, None], ll, 0.0)  # missing -> term dropped (marginalised)
        return jll, n_present, shape

    def predict_proba(self, X) -> np.ndarray:
        """Posterior (n, 2) over classes [unsafe, safe] (Eq. 12)."""
        jll, n_present, _ = self.joint_log_likelihood(X)
        jll = jll - jll.max(axis=1, keepdims=True)
        p = np.exp(jll)
        p /= p.sum(axis=1, keepdims=True)
        if self.all_missing == "nan":
            p[n_present == 0] = np.nan
        return p

    def log_odds_terms(self) -> dict:
        """Per feature, the log-likelihood ratio log P(f|safe) - log P(f|unsafe) as
        coefficients: Gaussian ``(A, B, C)`` of ``A x^2 + B x + C``, Bernoulli
        ``(l0, l1)`` for f = 0 / f = 1."""
        self._check_fitted()
        out = {}
        for f in self.used:
            if f in self.theta_:
                (t0, t1), (v0, v1) = self.theta_[f], self.var_[f]
                out[f] = ("gaussian", 0.5 * (1.0 / v0 - 1.0 / v1), t1 / v1 - t0 / v0,
                          -0.5 * math.log(v1 / v0) - 0.5 * t1 * t1 / v1 + 0.5 * t0 * t0 / v0)
            else:
                p0, p1 = self.prob_[f]
                out[f] = ("bernoulli", math.log1p(-p1) - math.log1p(-p0),
                          math.log(p1) - math.log(p0))
        return out

    def predict_safety(self, features) -> np.ndarray:
        """s_p = P(safe | f) (Eq. 13), shaped like the feature grids (or (n,) for a matrix).

        Computed as a sigmoid of the prior log-odds plus each present feature's
        log-likelihood ratio (Eq. 12; the same posterior as :meth:`predict_proba`).
        """
        self._check_fitted()
        if not isinstance(features, Mapping):
            X, _ = _as_matrix(features, self.features)
            features = {f: X[:, j] for j, f in enumerate(self.features)}
        present = [f for f in self.used if features.get(f) is not None]
        if not present:
            raise LandsafeError(f"features: none of {list(self.features)} given")
        shape = np.shape(features[present[0]])
        d = np.full(shape, math.log(self.class_prior_[1] / self.class_prior_[0]))
        n_ok = np.zeros(shape, dtype=np.int8)
        for f, terms in self.log_odds_terms().items():
            if features.get(f) is None:
                continue            # feature absent everywhere: marginalised out
            x = self._transform(f, features[f])
            ok = ~np.isnan(x)
            if terms[0] == "gaussian":
                _, a, b, c = terms
                t = (a * x + b) * x + c
            else:
                t = np.where(x > 0, terms[2], terms[1])
            d += np.where(ok, t, 0.0)  # missing -> term dropped (marginalised)
            n_ok += ok
        s = 1.0 / (1.0 + np.exp(-np.clip(d, -700.0, 700.0)))
        if self.all_missing == "nan":
            s = np.where(n_ok == 0, np.nan, s)
        return s

    def assess(self, features: Mapping, context: Mapping | None = None) -> np.ndarray:
        """s_p over the grid. Reads ``context["tier"]`` (must be this model's) and the
        optional ``observed`` layer (False -> NaN)."""
        context = resolve_context(features, context)
        if context:
            tier = context_tier(context, features)
            if tier != self.tier:
                raise ConfigError(f"context.tier: {tier} is not allowed for a tier-{self.tier}"
                                  " BayesEngine; use TieredBayes for several tiers")
        return apply_observed(self.predict_safety(features), context)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        self._check_fitted()
        return {
            "schema": SCHEMA, "schema_version": SCHEMA_VERSION,
            "tier": self.tier, "features": list(self.features), "kinds": self.kinds,
            "classes": [0, 1], "class_names": ["unsafe", "safe"],
            "class_count": self.class_count_.tolist(),
            "class_prior": self.class_prior_.tolist(),
            "var_smoothing": self.var_smoothing, "epsilon": self.epsilon_,
            "alpha": self.alpha, "all_missing": self.all_missing,
            "feature_set": self.feature_set, "max_correlation": self.max_correlation,
            "max_skew": self.max_skew, "used": list(self.used), "dropped": self.dropped,
            "transforms": self.transforms,
            "gaussian": {f: {"theta": self.theta_[f].tolist(), "var": self.var_[f].tolist(),
                             "count": self.feature_count_[f].tolist()} for f in self.theta_},
            "bernoulli": {f: {"p": self.prob_[f].tolist(),
                              "count": self.feature_count_[f].tolist()} for f in self.prob_},
            "provenance": self.provenance,
        }

    @classmethod
    def from_dict(cls, data) -> BayesEngine:
        """The engine of a :class:`~landsafe.fusion.model_schema.BayesTierModel` (or its
        dict, validated first: ConfigError naming the key)."""
        m = BayesTierModel.check(data, source="bayes model")
        eng = cls(m.tier, features=m.features, var_smoothing=m.var_smoothing, alpha=m.alpha,
                  all_missing=m.all_missing, feature_set=m.feature_set,
                  max_correlation=m.max_correlation, max_skew=m.max_skew)
        eng.used = tuple(m.used)
        eng.dropped = {f: list(v) for f, v in m.dropped.items()}
        eng.transforms = {f: t.to_dict() for f, t in m.transforms.items()}
        eng.classes_ = np.array([0, 1])
        eng.class_count_ = np.asarray(m.class_count, float)
        eng.class_prior_ = np.asarray(m.class_prior, float)
        eng.epsilon_ = float(m.epsilon)
        eng.theta_ = {f: np.asarray(v.theta, float) for f, v in m.gaussian.items()}
        eng.var_ = {f: np.asarray(v.var, float) for f, v in m.gaussian.items()}
        eng.prob_ = {f: np.asarray(v.p, float) for f, v in m.bernoulli.items()}
        eng.feature_count_ = {f: np.asarray(v.count, float) for d in (m.gaussian, m.bernoulli)
                              for f, v in d.items()}
        eng.provenance = dict(m.provenance)
        return eng

    def save(self, path) -> Path:
        return write_model(path, self.to_dict())

    @classmethod
    def load(cls, path) -> BayesEngine:
        return cls.from_dict(BayesTierModel.read(path, what="bayes model"))


class TieredBayes:
    """One :class:`BayesEngine` per tier; ``assess`` picks ``context["tier"]``.

    Parameters
    ----------
    models : mapping tier -> BayesEngine, optional
    **engine_options
        Passed to each BayesEngine that :meth:`fit` creates.
    """

    def __init__(self, models: Mapping | None = None, **engine_options):
        self.models = {int(t): m for t, m in (models or {}).items()}
        self.engine_options = engine_options
        self.provenance: dict = {}

    def fit(self, data: Mapping, *, provenance: Mapping | None = None) -> TieredBayes:
        """``data`` maps tier -> (X, y) or (X, y, sample_weight) as :meth:`BayesEngine.fit`."""
        for tier, (X, y, *w) in data.items():
            self.models[int(tier)] = BayesEngine(int(tier), **self.engine_options).fit(
                X, y, sample_weight=w[0] if w else None, provenance=provenance)
        self.provenance = dict(provenance or {})
        return self

    def model(self, tier: int) -> BayesEngine:
        try:
            return self.models[int(tier)]
        except KeyError:
            raise ConfigError(f"tier: {tier!r} is not allowed; this model has tiers "
                              f"{sorted(self.models)}") from None

    def predict_safety(self, features, *, tier: int) -> np.ndarray:
        return self.model(tier).predict_safety(features)

    def assess(self, features: Mapping, context: Mapping | None = None) -> np.ndarray:
        """s_p with the model of ``context["tier"]`` (else inferred from the features)."""
        context = resolve_context(features, context)
        return self.model(context_tier(context, features)).assess(features, context)

    def to_dict(self) -> dict:
        return {"schema": TIERED_SCHEMA, "schema_version": SCHEMA_VERSION,
                "tiers": {str(t): m.to_dict() for t, m in sorted(self.models.items())},
                "provenance": self.provenance}

    @classmethod
    def from_dict(cls, data) -> TieredBayes:
        """The engines of a :class:`~landsafe.fusion.model_schema.TieredBayesModel` (or its
        dict, validated first: ConfigError naming the key)."""
        m = TieredBayesModel.check(data, source="tiered bayes model")
        obj = cls({int(t): BayesEngine.from_dict(d) for t, d in m.tiers.items()})
        obj.provenance = dict(m.provenance)
        return obj

    def save(self, path) -> Path:
        return write_model(path, self.to_dict())

    @classmethod
    def load(cls, path) -> TieredBayes:
        return cls.from_dict(TieredBayesModel.read(path, what="tiered bayes model"))


def load_bayes(path):
    """Load a BayesEngine or a TieredBayes JSON file, whichever it holds."""
    data = read_json_file(path, what="bayes model")
    if data.get("schema") == TIERED_SCHEMA:
        return TieredBayes.from_dict(TieredBayesModel.check(data, source=str(path)))
    return BayesEngine.from_dict(BayesTierModel.check(data, source=str(path)))
