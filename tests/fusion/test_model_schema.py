"""The model file's schema (fusion/model_schema.py) and its boundary reader (fusion/_modelio.py).

Independent truth: the shipped JSON Schema checked by the ``jsonschema`` library
(which knows nothing of pydantic), hand-built JSON text for the byte-level
bounds, and tracemalloc for the defuzzifier's memory.
"""

from __future__ import annotations

import copy
import json
import math
import tracemalloc

import numpy as np
import pytest
from _engines_helpers import context, landsafe_context, random_features, random_landsafe_features
from _evaluation_helpers import untrained_model
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from landsafe.fusion import FuzzyEngine, OnboardPipeline
from landsafe.fusion._modelio import MAX_DEPTH, read_json_file
from landsafe.fusion.model import check_model
from landsafe.terrain.config import ConfigError

MODEL = untrained_model(("landsafe", "paper"))


def _gauss(m, t="2"):
    tier = m["feature_sets"]["landsafe"]["bayes"]["tiers"][t]
    name = next(iter(tier["gaussian"]))
    return f"feature_sets.landsafe.bayes.tiers.{t}.gaussian.{name}", tier["gaussian"][name]


def test_the_shipped_json_schemas_are_the_generated_ones():
    from landsafe.datasets.schema import main as schema_main
    from landsafe.datasets.schema import schema_texts, shipped_schema_path

    texts = schema_texts()
    assert {"model.schema.json", "metrics.schema.json"} <= set(texts)
    for name, text in texts.items():
        assert shipped_schema_path(name).read_text("utf-8") == text, name
    assert schema_main(["--check"]) == 0


def test_jsonschema_and_pydantic_agree_on_a_model_and_its_variance():
    import jsonschema

    from landsafe.datasets.schema import shipped_schema_path

    schema = json.loads(shipped_schema_path("model.schema.json").read_text("utf-8"))
    validator = jsonschema.Draft202012Validator(schema)
    good = json.loads(json.dumps(MODEL))
    assert list(validator.iter_errors(good)) == []
    check_model(good)
    key, g = _gauss(good)
    g["var"][1] = -0.5
    errors = list(validator.iter_errors(good))
    assert [list(e.absolute_path) for e in errors] == [key.split(".") + ["var", 1]]
    with pytest.raises(ConfigError, match=rf"^model: {key}\.var\[1\]: -0\.5: expected greater "
                                          "than 0$"):
        check_model(good)


def test_a_nan_parameter_is_refused_not_dropped_from_the_fusions():
    """Before: theta NaN made Bayes NaN everywhere, and min / max / avg silently fused the
    other two engines."""
    m = copy.deepcopy(MODEL)
    key, g = _gauss(m)
    g["theta"][0] = math.nan
    with pytest.raises(ConfigError, match=rf"^model: {key}\.theta\[0\]: NaN: expected a finite"):
        OnboardPipeline.from_model(m)


def test_the_untrained_model_round_trips_exactly():
    m = json.loads(json.dumps(MODEL))
    assert check_model(m).to_dict() == m


def _paths(node, loc=()):
    yield loc
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, loc + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, loc + (i,))


PATHS = [p for p in _paths(MODEL) if p]
JSON = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6)
                    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=4),
                    lambda inner: st.lists(inner, max_size=3)
                    | st.dictionaries(st.text(max_size=3), inner, max_size=3), max_leaves=6)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(PATHS), st.sampled_from(["replace", "delete", "add"]), JSON)
def test_any_edit_is_refused_in_one_line_or_still_a_working_model(path, how, value):
    m = copy.deepcopy(MODEL)
    parent = m
    for k in path[:-1]:
        parent = parent[k]
    last = path[-1]
    if how == "replace":
        parent[last] = value
    elif how == "delete":
        del parent[last]
    elif isinstance(parent, dict):
        parent["added_key"] = value
    else:
        parent.append(value)
    try:
        check_model(m)
    except ConfigError as exc:
        text = str(exc)
        assert text.startswith("model: ") and "\n" not in text
        return
    # what the schema accepts builds and assesses without an error
    pipeline = OnboardPipeline.from_model(m)
    rng = np.random.default_rng(0)
    for tier in (1, 2, 3):
        f = random_landsafe_features(rng, (6, 6), tier=tier)
        ctx = {**landsafe_context(rng, (6, 6), tier=tier), "tier": tier}
        scores, _ = pipeline.assess(f, ctx, np.ones((6, 6), bool))
        assert set(scores) >= {"fuzzy", "bayes", "evidential", "min", "max", "avg"}


def test_the_boundary_reader_bounds_size_and_depth(tmp_path):
    p = tmp_path / "m.json"
    deepest = '{"a": ' + "[" * (MAX_DEPTH - 1) + "]" * (MAX_DEPTH - 1) + "}"  # MAX_DEPTH levels
    p.write_text(deepest)
    assert read_json_file(p, what="model") == json.loads(deepest)
    p.write_text('{"a": ' + "[" * MAX_DEPTH + "]" * MAX_DEPTH + "}")
    with pytest.raises(ConfigError, match=rf"m\.json: character {6 + MAX_DEPTH - 1}: nesting "
                                          rf"deeper than {MAX_DEPTH} levels"):
        read_json_file(p, what="model")
    p.write_text(json.dumps({"a": "[" * 100 + '\\"[' * 100}))
    assert read_json_file(p, what="model") == {"a": "[" * 100 + '\\"[' * 100}  # in strings
    p.write_text(json.dumps({"a": "x" * 2000}))
    with pytest.raises(ConfigError, match=r"m\.json: larger than 1000 bytes"):
        read_json_file(p, what="model", max_bytes=1000)
    p.write_text('{"a": {"b": [1, {"c": 1, "c": 2}]}}')
    with pytest.raises(ConfigError, match=r'm\.json: a\.b\[1\]\.c: 2: duplicate key'):
        read_json_file(p, what="model")
    p.write_text('{"a": [1, -Infinity]}')
    with pytest.raises(ConfigError, match=r"m\.json: a\[1\]: -Infinity: expected a finite"):
        read_json_file(p, what="model")
    with pytest.raises(ConfigError, match="is a folder"):
        read_json_file(tmp_path, what="model")


def test_the_centroid_defuzzifier_works_in_bounded_memory():
    """16 384 cells at resolution 500 took 16384 x 508 x 8 B = 67 MB per array, ~0.7 GB in
    all; the chunks now hold about 2^21 samples (17 MB per array)."""
    rng = np.random.default_rng(1)
    shape = (128, 128)
    eng = FuzzyEngine(defuzz="centroid", resolution=500, feature_set="paper", form="printed")
    f = random_features(rng, shape, tier=2)
    ctx = {**context(rng, shape, tier=2), "tier": 2}
    tracemalloc.start()
    try:
        eng.assess(f, ctx)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 300e6, peak
    # chunking changes nothing: the same centroids in chunks of 3 cells as in one
    table = next(iter(eng.tables.values()))
    fire = [rng.random(16) for _ in table.rules]
    np.testing.assert_array_equal(table._centroid(fire, 500, chunk=3),
                                  table._centroid(fire, 500, chunk=16384))


@pytest.mark.parametrize("resolution", [0, 1, 2_000_000_000, True])
def test_the_fuzzy_engine_refuses_a_resolution_it_cannot_sample(resolution):
    """2e9 samples of the output universe asked for 14.9 GiB (probe TB-6)."""
    with pytest.raises(ConfigError, match=rf"^resolution: {resolution!r} is not allowed; "
                                          r"expected an integer in \[2, 100000\]$"):
        FuzzyEngine(defuzz="centroid", resolution=resolution)
