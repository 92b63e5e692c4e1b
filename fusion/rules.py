"""Fuzzy rule tables as data, and their vectorised evaluation (paper Tables 4-8).

A rule's firing strength is its antecedent memberships joined by the t-norm
("and") or t-conorm ("or"). Outputs are defuzzified either by the
firing-weighted average of the consequents' centres (default; zero-order
Sugeno, as simpful computes it: every rule counts with its own firing) or by
the centroid of the max-aggregated, min-clipped output sets on a sampled
universe (as scikit-fuzzy's control system computes it).
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from landsafe.fusion.membership import DATA_DIR
from landsafe.terrain.config import ConfigError

__all__ = ["NORMS", "Rule", "RuleTable", "load_rule_tables", "centroid_piecewise"]


def _probsum(a, b):
    return a + b - a * b


#: t-norm / t-conorm pairs (fuzzy AND / OR).
NORMS: dict[str, tuple[Callable, Callable]] = {
    "min": (np.minimum, np.maximum),
    "product": (np.multiply, _probsum),
}


class Rule:
    """One row: ``IF terms[0] op terms[1] ... THEN then``."""

    __slots__ = ("terms", "op", "then", "status", "printed")

    def __init__(self, terms: Mapping, op: str, then: str, status: str = "", printed: str = ""):
        if op not in ("and", "or"):
            raise ConfigError(f"rule op: {op!r} is not allowed; expected 'and' or 'or'")
        if not terms:
            raise ConfigError(f"rule {printed!r}: no antecedent terms")
        self.terms = dict(terms)
        self.op = op
        self.then = then
        self.status = status
        self.printed = printed


class RuleTable:
    """A rule table with its output labels.

    Parameters
    ----------
    name : str
        ``"table4"`` ... ``"table8"``.
    rules : list of Rule
    outputs : mapping
        Output label -> ``{"centre": float, "mf": [a, b, c]}`` (triangle on [0, 1]).
    """

    def __init__(self, name: str, rules, outputs: Mapping, *, inputs=None, sensor=""):
        self.name = name
        self.rules = list(rules)
        self.outputs = {k: dict(v) for k, v in outputs.items()}
        self.inputs = dict(inputs or {})
        self.sensor = sensor
        for r in self.rules:
            if r.then not in self.outputs:
                raise ConfigError(f"{name}: consequent {r.then!r} is not allowed; expected one "
                                  f"of {sorted(self.outputs)}")

    @property
    def variables(self) -> list[str]:
        seen = []
        for r in self.rules:
            for v in r.terms:
                if v not in seen:
                    seen.append(v)
        return seen

    def labels_needed(self) -> dict:
        need: dict = {}
        for r in self.rules:
            for v, lab in r.terms.items():
                need.setdefault(v, [])
                if lab not in need[v]:
                    need[v].append(lab)
        return need

    def firing(self, memberships: Mapping, *, tnorm: str = "min") -> list:
        """Firing strength of each rule. ``memberships[var][label]`` are arrays."""
        t, s = NORMS[tnorm]
        out = []
        for r in self.rules:
            vals = [memberships[v][lab] for v, lab in r.terms.items()]
            join = t if r.op == "and" else s
            f = vals[0]
            for v in vals[1:]:
                f = join(f, v)  # a new array each time: membership arrays stay untouched
            out.append(f)
        return out

    def evaluate(self, memberships: Mapping, *, tnorm: str = "min", defuzz: str = "weighted",
                 resolution: int = 101) -> np.ndarray:
        """Defuzzified output. Cells where no rule fires (or inputs are NaN) give NaN."""
        fire = self.firing(memberships, tnorm=tnorm)
        if defuzz == "weighted":
            # firing per consequent, then sum_l c_l w_l / sum_l w_l (zero-order Sugeno)
            per: dict = {}
            for r, f in zip(self.rules, fire, strict=True):
                per[r.then] = f if r.then not in per else per[r.then] + f
            num = den = None
            for lab, w in per.items():
                den = w if den is None else den + w
                c = float(self.outputs[lab]["centre"])
                if c != 0.0:
                    t = w if c == 1.0 else w * c
                    num = t if num is None else num + t
            if num is None:
                num = np.zeros_like(den)
            with np.errstate(invalid="ignore", divide="ignore"):
                return np.divide(num, den)   # 0 / 0 (no rule fired) or NaN input -> NaN
        if defuzz == "centroid":
            return self._centroid(fire, resolution)
        raise ConfigError(f"defuzz: {defuzz!r} is not allowed; expected 'weighted' or "
                          "'centroid'")

    def _centroid(self, fire, resolution: int, chunk: int | None = None) -> np.ndarray:
        """Mamdani centroid: labels aggregated by max, clipped by min, centroid.

        Follows scikit-fuzzy's control system exactly: the output sets are sampled
        on ``resolution`` points of [0, 1]; the universe is refined with the points
        where each sampled set crosses its cut level; the aggregate is integrated
        as piecewise linear between those points. Cells are done in chunks of at most
        16384 and of about 2^21 universe samples (16 MB per array), so a fine
        ``resolution`` costs time, not memory.
        """
        act: dict = {}
        for r, f in zip(self.rules, fire, strict=True):
            act[r.then] = f if r.then not in act else np.maximum(act[r.then], f)
        labels = list(act)
        shape = np.broadcast(*act.values()).shape
        cuts = np.stack([np.broadcast_to(np.asarray(act[k], float), shape).reshape(-1)
                         for k in labels], axis=1)
        x = np.linspace(0.0, 1.0, int(resolution))
        mfs = np.stack([triangle(x, *self.outputs[k]["mf"]) for k in labels])
        if chunk is None:
            chunk = int(min(16384, max(1, 2**21 // (x.size + 2 * len(labels)))))
        out = np.empty(cuts.shape[0])
        for i0 in range(0, cuts.shape[0], chunk):
            out[i0:i0 + chunk] = _centroid_rows(x, mfs, cuts[i0:i0 + chunk])
        total = cuts.max(axis=1)
        out = np.where(np.isnan(total) | ~(total > 0), np.nan, out)
        return out.reshape(shape)


def _crossings(x, mf, cut):
    """Where the sampled ``mf`` crosses level ``cut`` (n,) on its rising and falling
    edges (as scikit-fuzzy's ``_interp_universe_fast``); NaN where it does not.

    A zero cut only crosses at grid points, which change nothing, so it is skipped.
    """
    peak = int(np.argmax(mf))
    rise, fall = mf[:peak + 1], mf[peak:]
    # rising: first k with mf[k] >= cut; falling: first k after the peak with mf[k] < cut
    k_r = np.searchsorted(rise, cut, side="left")
    ok_r = (k_r > 0) & (k_r <= peak)
    k_f = peak + np.searchsorted(-fall, -cut, side="right")
    ok_f = (k_f > peak) & (k_f < mf.size)
    out = []
    for k, ok in ((k_r, ok_r), (k_f, ok_f)):
        ok = ok & (cut > 0)
        k = np.clip(k, 1, mf.size - 1)
        y0, y1 = mf[k - 1], mf[k]
        with np.errstate(invalid="ignore", divide="ignore"):
            xc = x[k - 1] + (cut - y0) * (x[k] - x[k - 1]) / (y1 - y0)
        out.append(np.where(ok & (y1 != y0), xc, np.nan))
    return out


def _centroid_rows(x, mfs, cuts):
    """Centroid per row of max_l min(cut_l, mf_l) on the cut-refined universe."""
    n = cuts.shape[0]
    extra = []
    for j in range(mfs.shape[0]):
        extra.extend(_crossings(x, mfs[j], cuts[:, j]))
    ex = np.stack(extra, axis=1)
    ex = np.where(np.isnan(ex), 0.0, ex)  # a duplicate grid point adds a zero-width segment
    u = np.sort(np.concatenate([np.broadcast_to(x, (n, x.size)), ex], axis=1), axis=1)
    # linear interpolation of the sampled sets at u (uniform grid)
    m = x.size - 1
    pos = np.clip(u * m, 0.0, m)
    i = np.minimum(pos.astype(np.intp), m - 1)
    t = pos - i
    agg = np.zeros_like(u)
    for j in range(mfs.shape[0]):
        v = mfs[j][i] * (1.0 - t) + mfs[j][i + 1] * t
        np.maximum(agg, np.minimum(cuts[:, j:j + 1], v), out=agg)
    return centroid_piecewise(u, agg)


def triangle(x, a: float, b: float, c: float) -> np.ndarray:
    """Triangular membership (a <= b <= c); ``a == b`` or ``b == c`` give shoulders."""
    x = np.asarray(x, dtype=float)
    left = np.ones_like(x) if b == a else np.clip((x - a) / (b - a), 0.0, 1.0)
    right = np.ones_like(x) if c == b else np.clip((c - x) / (c - b), 0.0, 1.0)
    out = np.minimum(left, right)
    return np.where((x < a) | (x > c), 0.0, out)


def centroid_piecewise(x: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Centroid of a membership sampled at ``x`` (last axis), linear between samples.

    ``x`` is 1-D or shaped like ``mu``. Exact integral of the piecewise-linear curve
    (the figure scikit-fuzzy's ``defuzz(..., 'centroid')`` integrates).
    """
    dx = np.diff(x, axis=-1)
    y1, y2 = mu[..., :-1], mu[..., 1:]
    x1 = x[..., :-1]
    area = 0.5 * dx * (y1 + y2)
    moment = x1 * area + dx * dx * (y1 + 2.0 * y2) / 6.0
    a = area.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return moment.sum(axis=-1) / np.maximum(a, np.finfo(float).eps)


def load_rule_tables(source=None, *, variant: str = "reinterpreted",
                     membership: Mapping | None = None) -> dict:
    """Rule tables 4-8 from ``fusion/data/fuzzy_rules.toml`` (or ``source``).

    Parameters
    ----------
    variant : {"reinterpreted", "printed"}
        ``"printed"`` uses each row as the paper prints it and drops our added rows.
    membership : mapping
        The membership table (for the output labels' centres and sets).
    """
    if variant not in ("reinterpreted", "printed"):
        raise ConfigError(f"rules: {variant!r} is not allowed; expected 'reinterpreted' or "
                          "'printed'")
    if source is None:
        source = DATA_DIR / "fuzzy_rules.toml"
    if isinstance(source, Mapping):
        data = copy.deepcopy(dict(source))
    else:
        with open(Path(source), "rb") as fh:
            data = tomllib.load(fh)
    if membership is None:
        from landsafe.fusion.membership import load_membership

        membership = load_membership()
    tables = {}
    for name, spec in data.items():
        outputs = membership["outputs"][spec["output"]]
        rows = []
        for row in spec["rows"]:
            status = row.get("status", "")
            if variant == "printed":
                if status == "added":
                    continue
                terms = row.get("printed_terms", row["terms"])
            else:
                terms = row["terms"]
            rows.append(Rule(terms, row["op"], row["then"], status, row.get("printed", "")))
        tables[name] = RuleTable(name, rows, outputs, inputs=spec.get("inputs"),
                                 sensor=spec.get("sensor", ""))
    return tables
