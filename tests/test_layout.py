"""The architecture, checked from the code: imports flow one way, each table lives once.

Floors (README, "Architecture"): ``terrain`` is the ground floor and imports no
other stage; ``render`` and ``fusion`` stand side by side on it and import only
``terrain``; ``datasets`` is on top, and its experiment wing
(``landsafe.datasets.evaluation``) is imported by nothing outside it except the
toolkit-wide front ends (the root ``landsafe`` command and the bench runner).
No module takes part in an import circle (imports inside functions count).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import landsafe.fusion.bayes
import landsafe.fusion.certainty
import landsafe.fusion.features
import landsafe.fusion.names
import landsafe.render.sensors
import landsafe.terrain.tables
from landsafe.render import SensorRig

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("terrain", "render", "fusion", "datasets")
ALLOWED = {"terrain": {"terrain"}, "render": {"terrain", "render"},
           "fusion": {"terrain", "fusion"}, "datasets": set(STAGES)}
WING = "landsafe.datasets.evaluation"
FRONT_ENDS = {"landsafe.datasets.cli", "landsafe.datasets.bench"}


def _modules() -> dict[str, Path]:
    mods = {}
    for stage in STAGES:
        for path in sorted((ROOT / stage).rglob("*.py")):
            parts = list(path.relative_to(ROOT / stage).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(["landsafe", stage, *parts])] = path
    return mods


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The landsafe module an import of ``name`` loads (deepest existing prefix)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str, path: Path) -> set[tuple[str, int]]:
    """(imported landsafe module, line) for every import in the file, anywhere in it."""
    out = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text("utf-8"))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names = [f"{base}.{a.name}" if _resolve(f"{base}.{a.name}") == f"{base}.{a.name}"
                     else base for a in node.names]
        else:
            continue
        for n in names:
            target = _resolve(n) if n.startswith("landsafe.") else None
            if target and target != module:
                out.add((target, node.lineno))
    return out


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def _stage(module: str) -> str:
    return module.split(".")[1]


def test_the_tree_was_found():
    assert len(MODULES) > 60 and WING in MODULES and "landsafe.terrain.tables" in MODULES


def test_imports_only_flow_down_or_sideways_within_a_floor():
    bad = [f"{MODULES[m].relative_to(ROOT)}:{line} imports {t}"
           for m, targets in GRAPH.items() for t, line in targets
           if _stage(t) not in ALLOWED[_stage(m)]]
    assert not bad, "upward imports:\n" + "\n".join(sorted(bad))


def test_nothing_outside_the_experiment_wing_imports_it():
    bad = [f"{MODULES[m].relative_to(ROOT)}:{line} imports {t}"
           for m, targets in GRAPH.items() for t, line in targets
           if t.startswith(WING) and not m.startswith(WING) and m not in FRONT_ENDS]
    assert not bad, "\n".join(sorted(bad))


def test_no_import_circles():
    edges = {m: {t for t, _ in ts} for m, ts in GRAPH.items()}
    # Tarjan's strongly connected components
    index, low, stack, on, comps, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert not comps, f"import circles: {comps}"


def test_the_checker_sees_an_upward_import(tmp_path):
    """The checker itself can fail: a made-up terrain module importing datasets is caught."""
    fake = tmp_path / "x.py"
    fake.write_text("def f():\n    from landsafe.datasets.reader import open_dataset\n")
    found = _imports("landsafe.terrain.x", fake)
    assert {t for t, _ in found} == {"landsafe.datasets.reader"}
    assert _stage("landsafe.datasets.reader") not in ALLOWED["terrain"]


# ---------------------------------------------------------------- one home per table

def test_sensor_and_feature_tables_are_one_object_everywhere():
    tables = landsafe.terrain.tables
    assert landsafe.render.sensors.TIER_SENSORS is tables.TIER_SENSORS
    assert landsafe.fusion.names.TIER_SENSORS is tables.TIER_SENSORS
    assert landsafe.fusion.certainty.TIER_SENSORS is tables.TIER_SENSORS
    assert landsafe.fusion.features.FEATURES_BY_TIER is tables.FEATURES_BY_TIER
    assert landsafe.fusion.bayes.TIER_FEATURES is tables.FEATURES_BY_TIER
    assert landsafe.render.sensors.SENSORS is tables.SENSORS is landsafe.fusion.names.SENSORS
    rig = SensorRig()
    for altitude in (9000.0, 3000.0, 500.0):  # what render fires is what fusion reads
        tier = rig.tier(altitude)
        assert rig.active(altitude) is tables.TIER_SENSORS[tier]
        needed = {tables.FEATURE_SENSOR[f] for f in tables.FEATURES_BY_TIER[tier]}
        assert needed <= set(rig.active(altitude))


def _literals():
    """(where, value) of every tuple/list/dict literal in the packages' code."""
    for path in MODULES.values():
        for node in ast.walk(ast.parse(path.read_text("utf-8"))):
            if isinstance(node, (ast.Tuple, ast.List, ast.Dict)):
                try:
                    yield f"{path.relative_to(ROOT)}:{node.lineno}", ast.literal_eval(node)
                except ValueError:
                    continue


LITERALS = list(_literals())


@pytest.mark.parametrize("name", ["SENSORS", "TIER_SENSORS", "FEATURES_BY_TIER",
                                  "ALL_FEATURES", "FEATURE_SENSOR"])
def test_paper_tables_are_written_once(name):
    value = getattr(landsafe.terrain.tables, name)

    def same(lit) -> bool:
        if isinstance(value, dict):
            return isinstance(lit, dict) and lit.keys() == value.keys() and all(
                isinstance(v, (tuple, list, str)) and tuple(v) == tuple(value[k])
                if not isinstance(v, str) else v == value[k] for k, v in lit.items())
        return isinstance(lit, (tuple, list)) and tuple(lit) == value

    where = [loc for loc, lit in LITERALS if same(lit)]
    assert len(where) == 1 and where[0].startswith("terrain/tables.py"), \
        f"{name} written at {where}"


def test_lander_defaults_are_written_once():
    """No dict literal outside terrain/lander.py gives the lander a default number."""
    keys = {"footprint_diameter_m", "max_slope_deg", "max_rock_height_m", "max_roughness_m"}
    where = [loc for loc, lit in LITERALS if isinstance(lit, dict) and keys & set(lit)
             and any(isinstance(lit[k], (int, float)) for k in keys & set(lit))]
    assert not where, f"lander numbers typed outside LanderSpec: {where}"
