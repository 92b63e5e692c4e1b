"""Reference fuzzy systems built with scikit-fuzzy and simpful, for tests and benchmarks.

Not onboard code: nothing in the onboard chain (features, engines, decision
fusion) imports this module; ``tests/test_engines_fuzzy.py`` and
``landsafe.fusion.bench`` do (the benchmark runs from the installed package,
so the builders live here, once, rather than under ``tests/``).

They are built straight from the data files (``membership.toml``,
``fuzzy_rules.toml``) with ``tomllib``, independently of the engine's own
loaders, and evaluate one cell at a time: oracles, not engines (DESIGN.md).
scikit-fuzzy and simpful are test dependencies, imported inside the functions.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np

from landsafe.fusion.membership import DATA_DIR
from landsafe.terrain.lander import LanderSpec

__all__ = ["load_tables", "trapezoids", "simpful_system", "skfuzzy_system",
           "simpful_eval", "skfuzzy_eval"]

LO, HI = -1.0e3, 1.0e3


def load_tables(variant: str = "reinterpreted"):
    """(membership table, rule tables) as raw TOML dicts; ``variant`` as in the engine."""
    with open(DATA_DIR / "membership.toml", "rb") as fh:
        mem = tomllib.load(fh)
    with open(DATA_DIR / "fuzzy_rules.toml", "rb") as fh:
        rules = tomllib.load(fh)
    for spec in rules.values():
        rows = []
        for row in spec["rows"]:
            if variant == "printed":
                if row.get("status") == "added":
                    continue
                row = dict(row, terms=row.get("printed_terms", row["terms"]))
            rows.append(row)
        spec["rows"] = rows
    return mem, rules


def trapezoids(mem: dict, var: str, lander: dict | None = None, points=None) -> dict:
    """label -> (a, b, c, d) for ``var``, scaled as the file says, shoulders at +-1000."""
    spec = mem[var]
    if spec.get("boolean"):
        return {"ABSENT": (LO, LO, 0.0, 1.0), "PRESENT": (0.0, 1.0, HI, HI)}
    lander = LanderSpec.coerce(lander).to_dict()
    scale = spec.get("scale", "1")
    if points is None:
        factor = {"1": 1.0, "max_slope_rad": math.radians(lander["max_slope_deg"]),
                  "max_rock_height_m": lander["max_rock_height_m"]}.get(scale)
        if factor is None:
            factor = float(mem["scales"][scale])
        points = [p * factor for p in spec["points"]]
    labels = spec["labels"]
    n = len(labels)
    out = {}
    for k, lab in enumerate(labels):
        a, b = (LO, LO) if k == 0 else (points[2 * k - 2], points[2 * k - 1])
        c, d = (HI, HI) if k == n - 1 else (points[2 * k], points[2 * k + 1])
        out[lab] = (a, b, c, d)
    return out


def _antecedent_text(row, *, demorgan: bool) -> str:
    clauses = [f"({v} IS {lab})" for v, lab in row["terms"].items()]
    if len(clauses) == 1:
        return clauses[0]
    if row["op"] == "and":
        return "(" + " AND ".join(clauses) + ")"
    if demorgan:  # a OR b = NOT(NOT a AND NOT b): probabilistic sum under product AND
        # simpful's parser needs every NOT operand wrapped in an extra pair of brackets
        inner = "((NOT " + clauses[0] + "))"
        for c in clauses[1:]:
            inner = "(" + inner + " AND ((NOT " + c + ")))"
        return "NOT " + inner
    return "(" + " OR ".join(clauses) + ")"


def simpful_system(table: str, *, tnorm: str = "min", lander=None, points=None,
                   variant: str = "reinterpreted"):
    """A simpful Sugeno system for one rule table (crisp outputs = label centres).

    ``tnorm="product"`` uses simpful's AND_PRODUCT and writes OR as NOT(NOT a AND NOT b),
    i.e. the probabilistic sum. ``points`` replaces the camera roughness breakpoints.
    """
    import simpful as sf

    mem, rules = load_tables(variant)
    spec = rules[table]
    ops = ["AND_PRODUCT"] if tnorm == "product" else None
    fs = sf.FuzzySystem(show_banner=False, operators=ops)
    variables = []
    for row in spec["rows"]:
        for v in row["terms"]:
            if v not in variables:
                variables.append(v)
    for v in variables:
        tz = trapezoids(mem, v, lander, points if v == "camera_roughness" else None)
        sets = [sf.TrapezoidFuzzySet(*abcd, term=lab) for lab, abcd in tz.items()]
        fs.add_linguistic_variable(v, sf.LinguisticVariable(sets, universe_of_discourse=[LO, HI]))
    for lab, o in mem["outputs"][spec["output"]].items():
        fs.set_crisp_output_value(lab, o["centre"])
    fs.add_rules([f"IF {_antecedent_text(r, demorgan=tnorm == 'product')} THEN (out IS {r['then']})"
                  for r in spec["rows"]])
    return fs, variables


def simpful_eval(system, inputs: dict) -> float:
    fs, variables = system
    for v in variables:
        fs.set_variable(v, float(inputs[v]))
    return float(fs.Sugeno_inference(["out"], ignore_warnings=True)["out"])


def skfuzzy_system(table: str, *, lander=None, points=None, resolution: int = 101,
                   variant: str = "reinterpreted"):
    """A scikit-fuzzy control system (min/max, centroid) for one rule table.

    Antecedent universes are the breakpoints themselves: scikit-fuzzy interpolates
    memberships linearly between universe samples, which is exact for trapezoids.
    """
    import skfuzzy.control as ctrl

    mem, rules = load_tables(variant)
    spec = rules[table]
    variables = []
    for row in spec["rows"]:
        for v in row["terms"]:
            if v not in variables:
                variables.append(v)
    ants = {}
    for v in variables:
        tz = trapezoids(mem, v, lander, points if v == "camera_roughness" else None)
        uni = np.array(sorted({p for abcd in tz.values() for p in abcd}), dtype=float)
        ant = ctrl.Antecedent(uni, v)
        for lab, (a, b, c, d) in tz.items():
            xs, ys = [a, b, c, d], [0.0 if a < b else 1.0, 1.0, 1.0, 0.0 if c < d else 1.0]
            ant[lab] = np.interp(uni, xs, ys)
        ants[v] = ant
    out = ctrl.Consequent(np.linspace(0.0, 1.0, resolution), "out")
    for lab, o in mem["outputs"][spec["output"]].items():
        a, b, c = o["mf"]
        x = out.universe
        left = np.ones_like(x) if b == a else np.clip((x - a) / (b - a), 0, 1)
        right = np.ones_like(x) if c == b else np.clip((c - x) / (c - b), 0, 1)
        out[lab] = np.where((x < a) | (x > c), 0.0, np.minimum(left, right))
    crules = []
    for r in spec["rows"]:
        terms = [ants[v][lab] for v, lab in r["terms"].items()]
        ante = terms[0]
        for t in terms[1:]:
            ante = (ante & t) if r["op"] == "and" else (ante | t)
        crules.append(ctrl.Rule(ante, out[r["then"]]))
    sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(crules))
    return sim, variables


def skfuzzy_eval(system, inputs: dict) -> float:
    sim, variables = system
    for v in variables:
        sim.input[v] = float(inputs[v])
    sim.compute()
    return float(sim.output["out"])
