"""Evidential engine and Dempster's rule (issue 6): py-dempster-shafer oracle, properties."""

from __future__ import annotations

import numpy as np
import pytest
from _engines_helpers import context, random_features
from hypothesis import given, settings
from hypothesis import strategies as st
from pyds import MassFunction

from landsafe.fusion import EvidentialEngine, dempster_combine
from landsafe.fusion.evidential import discount
from landsafe.terrain.config import LandsafeError


def _random_masses(rng, n):
    m = rng.dirichlet([1.0, 1.0, 1.0], size=n)
    m[: n // 10] = rng.dirichlet([1.0, 1.0], size=n // 10) @ np.array([[1, 0, 0], [0, 0, 1.0]])
    return m


def _pyds(m):
    return MassFunction({"s": m[0], "u": m[1], "su": m[2]})


@pytest.mark.parametrize("k", [2, 3, 5])
def test_dempster_combine_equals_py_dempster_shafer(rng, k):
    n = 60
    masses = [_random_masses(rng, n) for _ in range(k)]
    comb, conflict = dempster_combine(*masses)
    for i in range(n):
        ref = _pyds(masses[0][i])
        unnorm = _pyds(masses[0][i])
        for m in masses[1:]:
            ref = ref & _pyds(m[i])                 # normalised conjunctive = Dempster
            unnorm = unnorm.combine_conjunctive(_pyds(m[i]), normalization=False)
        assert comb[i, 0] == pytest.approx(ref[frozenset("s")], abs=1e-9)
        assert comb[i, 1] == pytest.approx(ref[frozenset("u")], abs=1e-9)
        assert comb[i, 2] == pytest.approx(ref[frozenset("su")], abs=1e-9)
        assert conflict[i] == pytest.approx(unnorm[frozenset()], abs=1e-9)


def test_total_conflict_returns_vacuous_without_dividing_by_zero():
    comb, conflict = dempster_combine(np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_array_equal(comb, [0.0, 0.0, 1.0])
    assert conflict == 1.0
    with pytest.raises(LandsafeError, match="sum to 1"):
        dempster_combine(np.array([0.5, 0.6, 0.0]))


def test_nan_or_vacuous_source_changes_nothing(rng):
    a, b = _random_masses(rng, 20), _random_masses(rng, 20)
    ref, kref = dempster_combine(a, b)
    for third in (np.full((20, 3), np.nan), np.broadcast_to([0.0, 0.0, 1.0], (20, 3))):
        got, k = dempster_combine(a, b, third)
        np.testing.assert_allclose(got, ref, atol=1e-15)
        np.testing.assert_allclose(k, kref, atol=1e-15)


@settings(max_examples=50, deadline=None)
@given(st.floats(0, 1), st.floats(0, 1))
def test_two_agreeing_sensors_and_contradicting_sensors(p1, p2):
    safe1, safe2 = np.array([p1, 0, 1 - p1]), np.array([p2, 0, 1 - p2])
    comb, k = dempster_combine(safe1, safe2)
    assert comb[0] == pytest.approx(1 - (1 - p1) * (1 - p2), abs=1e-12)  # paper, after Eq. 14
    assert comb[0] >= max(p1, p2) - 1e-12 and k == pytest.approx(0.0, abs=1e-12)
    if p1 * p2 < 1 - 1e-9:  # within tol (1e-12) of total conflict it is treated as total
        comb, k = dempster_combine(safe1, np.array([0, p2, 1 - p2]))
        assert comb[0] == pytest.approx(p1 * (1 - p2) / (1 - p1 * p2), abs=1e-12)
        assert k == pytest.approx(p1 * p2, abs=1e-12)


def test_shafer_discounting():
    m = discount(np.array([0.6, 0.3, 0.1]), 0.5)
    np.testing.assert_allclose(m, [0.3, 0.15, 0.55])
    np.testing.assert_allclose(discount(np.array([0.6, 0.3, 0.1]), 0.0), [0, 0, 1])


def test_printed_eq15_ignores_the_direction_of_the_evidence():
    """Why BetP is the default: Eq. 15 as printed scores 'certainly safe' and
    'certainly unsafe' the same, (1 + m(Theta)) / 2."""
    shape = (2,)
    feats = {"height": np.zeros(shape), "radar_slope": np.array([0.0, 1.0])}  # FLAT, STEEP
    ctx = {"tier": 1}
    betp = EvidentialEngine(form="printed", use_certainty=False).assess_layers(feats, ctx)
    eq15 = EvidentialEngine(form="printed", use_certainty=False, score="eq15").assess(feats, ctx)
    r = 0.8                               # radar base reliability (evidential.toml)
    np.testing.assert_allclose(betp["m_safe"], [r, 0.0])
    np.testing.assert_allclose(betp["m_unsafe"], [0.0, r])
    np.testing.assert_allclose(betp["score"], [0.5 * (1 + r), 0.5 * (1 - r)])
    np.testing.assert_allclose(eq15, [1 - r / 2, 1 - r / 2])   # same for safe and unsafe
    assert eq15[0] == eq15[1]


def test_engine_layers_and_missing_sensors(rng):
    shape = (40,)
    feat = random_features(rng, shape, nan_frac=0.1)
    ctx = context(rng, shape)
    eng = EvidentialEngine(form="printed")
    lay = eng.assess_layers(feat, ctx)
    total = lay["m_safe"] + lay["m_unsafe"] + lay["m_theta"]
    np.testing.assert_allclose(total, 1.0, atol=1e-12)
    ok = np.isfinite(lay["score"])
    np.testing.assert_allclose(lay["score"][ok], (0.5 * (1 + lay["m_safe"] - lay["m_unsafe"]))[ok])
    assert ((lay["conflict"] >= 0) & (lay["conflict"] <= 1)).all()
    # a sensor whose features are all missing is vacuous: same as leaving it out
    f2 = dict(feat, lidar_slope=np.full(shape, np.nan))
    no_lidar = {k: v for k, v in feat.items() if not k.startswith("lidar")}
    np.testing.assert_allclose(eng.assess(f2, ctx), eng.assess(no_lidar, ctx), equal_nan=True)
    # nothing observed -> NaN score, vacuous masses
    empty = {k: np.full(shape, np.nan) for k in feat}
    lay = eng.assess_layers(empty, ctx)
    assert np.isnan(lay["score"]).all() and (lay["m_theta"] == 1).all()


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["betp", "eq15"]))
def test_evidential_scores_in_unit_interval(seed, score):
    rng = np.random.default_rng(seed)
    feat = random_features(rng, (8,), nan_frac=0.2)
    s = EvidentialEngine(form="printed", score=score).assess(feat, context(rng, (8,)))
    assert np.all((s[np.isfinite(s)] >= 0) & (s[np.isfinite(s)] <= 1))


@pytest.mark.parametrize("name,scale", [("radar_slope", 0.05), ("lidar_slope", 0.05),
                                        ("camera_roughness", 0.001), ("lidar_roughness", 0.05)])
def test_evidential_score_monotone_in_slope_and_roughness(name, scale):
    rng = np.random.default_rng(11)
    f = random_features(rng, (20_000,))
    ctx = context(rng, (20_000,))
    eng = EvidentialEngine(form="printed")
    base = eng.assess(f, ctx)
    g = dict(f)
    g[name] = f[name] + scale * rng.random(20_000)
    assert np.all(eng.assess(g, ctx) <= base + 1e-12)
