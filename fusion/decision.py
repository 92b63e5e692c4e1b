"""Decision fusion of the engines' safety scores (paper section 5, Eqs. 16-18).

``scores`` maps an engine name (``fuzzy``, ``bayes``, ``evidential``) to a score
grid. NaN means "this engine has no assessment here" and is skipped cell by
cell: min / max over the engines present (Eqs. 16, 17), the weighted average
over the engines present with their weights renormalised to sum to 1 (Eq. 18);
a cell with no engine is NaN. The **veto** fusion (``method="veto"``) is the
weighted average (Eq. 18) unless some engine calls the cell highly unsafe
(score < :data:`HUNSAFE_CALL` = 1/6, below the midpoint of the HUNSAFE and
MUNSAFE centres 0 and 1/3), and then the minimum (Eq. 16): one engine's
resolved hazard is not averaged away, and elsewhere the engines still vote.
It is monotone: lowering any engine's score never raises it. A learned fusion
(logistic stacking fitted on validation cells) is ``method="learned"`` with ``model=LearnedFusion``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from landsafe.fusion._modelio import write_model
from landsafe.fusion.model_schema import LEARNED_SCHEMA, LEARNED_VERSION, LearnedFusionModel
from landsafe.fusion.names import ENGINES
from landsafe.terrain.config import ConfigError, LandsafeError

__all__ = ["DEFAULT_WEIGHTS", "ENGINES", "HUNSAFE_CALL", "LearnedFusion", "decision_fusion",
           "fuse_scores"]

#: An engine score below this calls the cell highly unsafe (the veto fusion's switch).
HUNSAFE_CALL = 1.0 / 6.0

#: Eq. 18 with w_f = w_p = w_e = 1/3 (the paper's equal setting).
DEFAULT_WEIGHTS = {"fuzzy": 1.0 / 3.0, "bayes": 1.0 / 3.0, "evidential": 1.0 / 3.0}

SCHEMA = LEARNED_SCHEMA
SCHEMA_VERSION = LEARNED_VERSION
_EPS = 1e-6


def _stack(scores: Mapping):
    if not scores:
        raise LandsafeError("decision_fusion: scores is empty; expected engine name -> grid")
    names = list(scores)
    arrs = [np.asarray(scores[n], dtype=float) for n in names]
    shape = np.broadcast_shapes(*(a.shape for a in arrs))
    return names, np.stack([np.broadcast_to(a, shape) for a in arrs])


def decision_fusion(scores: Mapping, method: str = "avg", weights: Mapping | None = None, *,
                    model: LearnedFusion | None = None) -> np.ndarray:
    """Fuse engine scores into one safety grid.

    Parameters
    ----------
    scores : mapping engine name -> array (ny, nx)
    method : {"min", "max", "avg", "veto", "learned"}
        Eq. 16 (conservative), Eq. 17 (aggressive), Eq. 18 (weighted average), the
        veto fusion (avg, or min where an engine scores < HUNSAFE_CALL), or the
        learned stacking ``model``.
    weights : mapping engine name -> float >= 0, optional
        For ``avg``; default 1/3 each (engines without a weight get 0 when weights
        are given). Renormalised per cell over the engines present.
    model : LearnedFusion
        Required for ``method="learned"``.
    """
    if method == "learned":
        if model is None:
            raise ConfigError("method: 'learned' needs model=LearnedFusion(...).fit(...)")
        return model.predict(scores)
    if method == "veto":
        lo = decision_fusion(scores, "min")
        return np.where(lo < HUNSAFE_CALL, lo, decision_fusion(scores, "avg", weights))
    names, s = _stack(scores)
    present = np.isfinite(s)
    anyp = present.any(axis=0)
    if method == "min":                                  # Eq. 16
        out = np.where(present, s, np.inf).min(axis=0)
    elif method == "max":                                # Eq. 17
        out = np.where(present, s, -np.inf).max(axis=0)
    elif method == "avg":                                # Eq. 18
        w = DEFAULT_WEIGHTS if weights is None else weights
        bad = {k: v for k, v in w.items() if not (np.isfinite(v) and v >= 0)}
        if bad:
            raise ConfigError(f"weights: {bad!r} is not allowed; expected numbers >= 0")
        wv = np.array([float(w.get(n, 0.0)) for n in names]).reshape((-1,) + (1,) * (s.ndim - 1))
        if weights is None:
            wv = np.where(wv == 0, 1.0 / 3.0, wv)  # an unknown engine name counts as 1/3
        wp = np.where(present, wv, 0.0)
        den = wp.sum(axis=0)
        num = (wp * np.where(present, s, 0.0)).sum(axis=0)
        anyp &= den > 0
        out = num / np.where(den > 0, den, 1.0)
    else:
        raise ConfigError(f"method: {method!r} is not allowed; expected 'min', 'max', 'avg', "
                          "'veto' or 'learned'")
    return np.where(anyp, out, np.nan)


def fuse_scores(single: Mapping, *, weights: Mapping | None = None,
                learned: LearnedFusion | None = None) -> dict:
    """Every decision fusion of ``FUSIONS`` over the engines' scores ``single``.

    ``min`` (Eq. 16), ``max`` (Eq. 17), ``avg`` (Eq. 18 with ``weights``), ``veto``
    (with ``weights``) and ``learned`` (the stacking ``learned``; without one a copy
    of ``avg``). The frame pipeline (:meth:`OnboardPipeline.fuse
    <landsafe.fusion.pipeline.OnboardPipeline.fuse>`) and the world-fixed map
    (:mod:`landsafe.fusion.temporal`) both fuse through here.
    """
    out = {"min": decision_fusion(single, "min"),                        # Eq. 16
           "max": decision_fusion(single, "max")}                        # Eq. 17
    out["avg"] = decision_fusion(single, "avg", weights)                 # Eq. 18
    out["veto"] = decision_fusion(single, "veto", weights)
    out["learned"] = (decision_fusion(single, "learned", model=learned) if learned
                      is not None else out["avg"].copy())
    return out


def _logit(p):
    p = np.clip(p, _EPS, 1.0 - _EPS)
    return np.log(p) - np.log1p(-p)


class LearnedFusion:
    """Logistic stacking of engine scores, fitted on validation cells.

    P(safe) = sigmoid(b + sum_k w_k logit(s_k)). A missing score (NaN) contributes
    logit(0.5) = 0, i.e. its term is dropped; a cell with no score is NaN.

    Parameters
    ----------
    C : float
        Inverse L2 regularisation strength (scikit-learn's ``LogisticRegression``).
    engines : sequence of str, optional
        Engine order; default: the keys given to :meth:`fit`.
    """

    def __init__(self, *, C: float = 1.0, engines=None):
        self.C = float(C)
        self.engines = None if engines is None else tuple(engines)
        self.provenance: dict = {}

    def _design(self, scores: Mapping):
        names = self.engines
        missing = [n for n in names if n not in scores]
        if missing and len(missing) == len(names):
            raise LandsafeError(f"LearnedFusion: none of the engines {list(names)} in scores")
        shape = np.broadcast_shapes(*(np.shape(scores[n]) for n in names if n in scores))
        cols = [np.broadcast_to(np.asarray(scores[n], float), shape).reshape(-1)
                if n in scores else np.full(int(np.prod(shape)), np.nan) for n in names]
        S = np.stack(cols, axis=1)
        ok = np.isfinite(S)
        return np.where(ok, _logit(np.where(ok, S, 0.5)), 0.0), ok.any(axis=1), shape

    def fit(self, scores: Mapping, y, *, provenance: Mapping | None = None) -> LearnedFusion:
        """Fit on validation cells: ``scores`` engine -> grid(s), ``y`` 1 = safe.

        The weights are constrained to be >= 0: every engine's score says "higher
        is safer", so a safer engine score may never lower the fused safety. An
        unconstrained fit on a small, lopsided validation split can invert an
        engine (a negative weight), which then ranks unseen frames backwards.
        Minimises ``C * sum(log-loss) + |w|^2 / 2`` (scikit-learn's convention)
        with L-BFGS-B, the bias unbounded.
        """
        from scipy.optimize import minimize

        if self.engines is None:
            self.engines = tuple(scores)
        Z, anyp, _ = self._design(scores)
        y = np.asarray(y, dtype=float).reshape(-1)
        keep = anyp & np.isfinite(y)
        Zk, yk = Z[keep], y[keep].astype(int)
        if len(np.unique(yk)) < 2:
            raise LandsafeError("LearnedFusion.fit: needs both safe and unsafe cells")
        sign = 2.0 * yk - 1.0
        k = Zk.shape[1]

        def loss(theta):
            w, b = theta[:k], theta[k]
            m = sign * (Zk @ w + b)
            # log(1 + exp(-m)) and its gradient, stable for large |m|
            lv = np.logaddexp(0.0, -m)
            g = -sign * 0.5 * (1.0 - np.tanh(0.5 * m))
            grad = np.concatenate([self.C * (Zk.T @ g) + w, [self.C * g.sum()]])
            return self.C * lv.sum() + 0.5 * w @ w, grad

        theta0 = np.zeros(k + 1)
        res = minimize(loss, theta0, jac=True, method="L-BFGS-B",
                       bounds=[(0.0, None)] * k + [(None, None)])
        self.coef_ = res.x[:k].astype(float)
        self.intercept_ = float(res.x[k])
        self.provenance = dict(provenance or {})
        return self

    def predict(self, scores: Mapping) -> np.ndarray:
        if not hasattr(self, "coef_"):
            raise LandsafeError("LearnedFusion: not fitted (call fit or load)")
        Z, anyp, shape = self._design(scores)
        z = Z @ self.coef_ + self.intercept_
        p = 1.0 / (1.0 + np.exp(-z))
        return np.where(anyp, p, np.nan).reshape(shape)

    def to_dict(self) -> dict:
        return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "C": self.C,
                "engines": list(self.engines), "coef": self.coef_.tolist(),
                "intercept": self.intercept_, "provenance": self.provenance}

    @classmethod
    def from_dict(cls, data) -> LearnedFusion:
        """The stacking of a :class:`~landsafe.fusion.model_schema.LearnedFusionModel` (or
        its dict, validated first: ConfigError naming the key)."""
        m = LearnedFusionModel.check(data, source="learned fusion model")
        obj = cls(C=m.C, engines=m.engines)
        obj.coef_ = np.asarray(m.coef, float)
        obj.intercept_ = float(m.intercept)
        obj.provenance = dict(m.provenance)
        return obj

    def save(self, path) -> Path:
        """Write the fitted stacking as JSON (atomically); returns the path."""
        return write_model(path, self.to_dict())

    @classmethod
    def load(cls, path) -> LearnedFusion:
        """Read a file written by :meth:`save`; ConfigError naming the path if it is not one."""
        return cls.from_dict(LearnedFusionModel.read(path, what="learned fusion model"))
