"""The world-fixed safety map (issue 12): accumulation per engine, age discount, levels.

Oracles: hand-computed log-odds sums and weighted averages, py-dempster-shafer
(``pyds``) for Dempster's rule with Shafer discounting, and the frame pipeline's
own scores for a single frame.
"""

from __future__ import annotations

import numpy as np
import pytest
from _engines_helpers import context, landsafe_context, random_features, random_landsafe_features
from pyds import MassFunction

from landsafe.fusion import OnboardPipeline, PipelineOutput, decision_fusion
from landsafe.fusion.decision import LearnedFusion
from landsafe.fusion.features import FeatureSet
from landsafe.fusion.names import ENGINES, FUSIONS, SCORES
from landsafe.fusion.temporal import SafetyMap, frame_masses, fuzzy_weight
from landsafe.terrain.config import ConfigError
from landsafe.terrain.grid import SafetyGrid


def _logit(p):
    return np.log(p) - np.log1p(-p)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def _output(grid, *, fuzzy, bayes, evidential, m_theta, weight=None, ceiling=None,
            observed=None, tier=3):
    """A PipelineOutput built by hand: engine scores, m_theta and (printed-form style)
    a fuzzy certainty layer ``weight`` (one sensor, beta = weight)."""
    shape = grid.shape

    def full(v):
        return np.broadcast_to(np.asarray(v, float), shape).copy()

    obs = np.ones(shape, bool) if observed is None else np.asarray(observed, bool)
    fs = FeatureSet(features={}, aux={}, observed=obs, observed_by={}, tier=tier, grid=grid)
    scores = {"fuzzy": full(fuzzy), "bayes": full(bayes), "evidential": full(evidential),
              "ceiling": full(np.nan if ceiling is None else ceiling)}
    scores = {k: np.where(obs, v, np.nan) for k, v in scores.items()}
    layers = {"m_theta": full(m_theta)}
    if weight is not None:
        layers["fuzzy_beta_camera"] = full(weight)
        layers["fuzzy_s_camera"] = scores["fuzzy"]
    return PipelineOutput(tier, fs, scores, layers)


def _pyds(m):
    return MassFunction({"s": m[0], "u": m[1], "su": m[2]})


def _pyds_discount(m, alpha):
    return _pyds([alpha * m[0], alpha * m[1], 1.0 - alpha * (m[0] + m[1])])


# ------------------------------------------------------------------ single frame

@pytest.mark.parametrize("feature_set, form, kind", [("landsafe", "veto", "pl"),
                                                     ("paper", "printed", "betp")])
def test_a_single_frame_queried_on_its_own_grid_gives_the_frame_scores(rng, feature_set, form,
                                                                        kind):
    shape = (12, 10)
    grid = SafetyGrid(x0=-8.0, y0=4.0, cell=1.0, nx=10, ny=12)
    if feature_set == "landsafe":
        f, ctx = random_landsafe_features(rng, shape), landsafe_context(rng, shape)
    else:
        f, ctx = random_features(rng, shape), context(rng, shape)
    pipe = OnboardPipeline.default(feature_set=feature_set, form=form)
    pipe.weights = {"fuzzy": 0.5, "bayes": 0.2, "evidential": 0.3}
    pipe.learned = {3: LearnedFusion().fit({e: rng.random(40) for e in ENGINES},
                                           rng.random(40) < 0.5)}
    observed = rng.random(shape) < 0.85
    scores, layers = pipe.assess(f, ctx, observed)
    fs = FeatureSet(features=dict(f), aux={}, observed=observed, observed_by={}, tier=3,
                    grid=grid)
    smap = SafetyMap.from_pipeline(pipe)
    assert smap.evidential_score == kind
    smap.update(PipelineOutput(3, fs, scores, layers), grid)
    got = smap.scores(grid)
    assert list(got) == list(SCORES)
    for k in SCORES:
        np.testing.assert_allclose(got[k], scores[k], atol=1e-12, err_msg=k)
    np.testing.assert_array_equal(smap.observed(grid), observed)
    np.testing.assert_array_equal(np.isfinite(smap.finest_cell(grid)), observed)
    # the evidential masses are the frame's: m_theta as the engine gave it
    m = smap.masses(grid)
    np.testing.assert_allclose(m[observed, 2], layers["m_theta"][observed], atol=1e-12)


def test_a_single_frame_probabilities_come_back_clipped():
    grid = SafetyGrid(0.0, 0.0, 1.0, 3, 1)
    p = np.array([[0.0, 0.3, 1.0]])
    out = _output(grid, fuzzy=0.5, bayes=p, evidential=0.5, m_theta=0.5, ceiling=p)
    got = SafetyMap().update(out, grid).scores(grid)
    for k in ("bayes", "ceiling"):
        np.testing.assert_allclose(got[k], np.clip(p, 1e-4, 1 - 1e-4), rtol=1e-12)


# ------------------------------------------------------------------ agreeing frames

def test_two_agreeing_frames_are_more_certain_than_one():
    grid = SafetyGrid(0.0, 0.0, 1.0, 4, 4)
    out = _output(grid, fuzzy=0.8, bayes=0.8, evidential=0.9, m_theta=0.6, weight=0.7)
    one = SafetyMap(discount=0.5).update(out, grid)
    two = SafetyMap(discount=0.5).update(out, grid).update(out, grid)
    c1, c2 = one.certainty(grid), two.certainty(grid)
    # log-odds magnitude: (1 + 0.5) logit(0.8)
    np.testing.assert_allclose(c1["bayes"], _logit(0.8))
    np.testing.assert_allclose(c2["bayes"], 1.5 * _logit(0.8))
    assert np.all(two.scores(grid)["bayes"] > 0.8)
    # m_theta smaller: vacuous share after Dempster of (0.5-discounted frame, frame)
    assert np.all(c2["evidential"] > c1["evidential"])
    np.testing.assert_allclose(c1["evidential"], 0.4)
    # the fuzzy weight sum grows (0.7 + 0.5 x 0.7); the average stays the agreed score
    np.testing.assert_allclose(c2["fuzzy"], 0.7 * 1.5)
    np.testing.assert_allclose(two.scores(grid)["fuzzy"], 0.8)
    # n agreeing frames never weigh more than 1 / (1 - discount) = 2 frames
    many = SafetyMap(discount=0.5)
    for _ in range(30):
        many.update(out, grid)
    assert np.all(many.certainty(grid)["bayes"] < 2.0 * _logit(0.8))


def test_dempster_accumulation_across_frames_equals_py_dempster_shafer(rng):
    """Three frames, independent random masses per cell, discount 1 and 0.6."""
    grid = SafetyGrid(0.0, 0.0, 1.0, 5, 4)
    frames = []
    for _ in range(3):
        m = rng.dirichlet([1.0, 1.0, 1.0], size=grid.shape)
        frames.append(m)
    for d in (1.0, 0.6):
        smap = SafetyMap(discount=d)
        for m in frames:
            smap.update(_output(grid, fuzzy=0.5, bayes=0.5, evidential=1.0 - m[..., 1],
                                m_theta=m[..., 2]), grid)
        got = smap.masses(grid)
        score = smap.scores(grid)["evidential"]
        for j in range(grid.ny):
            for i in range(grid.nx):
                ref = _pyds(frames[0][j, i])
                for m in frames[1:]:
                    acc = [ref[frozenset("s")], ref[frozenset("u")], ref[frozenset("su")]]
                    ref = _pyds_discount(acc, d) & _pyds(m[j, i])
                want = [ref[frozenset("s")], ref[frozenset("u")], ref[frozenset("su")]]
                np.testing.assert_allclose(got[j, i], want, atol=1e-10)
                assert score[j, i] == pytest.approx(ref.pl({"s"}), abs=1e-10)


# ------------------------------------------------------------------ hazards are kept

def _hazard_frame(grid, hazard):
    """A frame of clear cells (scores 0.9) with a resolved hazard (scores 0.03)."""
    return _output(grid, fuzzy=np.where(hazard, 0.03, 0.9), bayes=np.where(hazard, 0.03, 0.9),
                   evidential=np.where(hazard, 0.03, 0.95), m_theta=np.where(hazard, 0.02, 0.05),
                   weight=1.0)


def test_a_hazard_is_kept_by_a_frame_that_does_not_see_it():
    fine = SafetyGrid(0.0, 0.0, 0.5, 8, 8)
    hazard = np.zeros(fine.shape, bool)
    hazard[2:4, 5:7] = True
    smap = SafetyMap(discount=0.5).update(_hazard_frame(fine, hazard), fine)
    before = smap.scores(fine)
    elsewhere = SafetyGrid(8.0, 0.0, 0.5, 8, 8)   # beside it, no overlap
    smap.update(_output(elsewhere, fuzzy=1.0, bayes=0.99, evidential=1.0, m_theta=0.0,
                        weight=1.0), elsewhere)
    after = smap.scores(fine)
    for k in SCORES:
        np.testing.assert_array_equal(after[k], before[k], err_msg=k)
    assert np.all(after["veto"][hazard] < 0.1)


def test_a_hazard_is_kept_when_a_newer_frame_sees_it_at_coarser_scale():
    fine = SafetyGrid(0.0, 0.0, 0.5, 8, 8)
    hazard = np.zeros(fine.shape, bool)
    hazard[2:4, 5:7] = True
    coarse = SafetyGrid(-4.0, -4.0, 4.0, 3, 3)     # 4 m cells over the whole area
    d = 0.5
    smap = SafetyMap(discount=d).update(_hazard_frame(fine, hazard), fine)
    # the coarse frame calls the area fairly safe, with the uncertainty of area evidence
    smap.update(_output(coarse, fuzzy=0.7, bayes=0.7, evidential=0.9, m_theta=0.8,
                        weight=0.1), coarse)
    got = smap.scores(fine)
    for k in ("fuzzy", "bayes", "evidential", "min", "avg", "veto"):
        assert np.all(got[k][hazard] < 0.5), k
        assert got[k][hazard].max() < got[k][~hazard].min(), k
    # exactly: the older fine evidence discounted once, the coarse cell's added
    want = _sigmoid(d * _logit(0.03) + _logit(0.7))
    np.testing.assert_allclose(got["bayes"][hazard], want)
    np.testing.assert_allclose(got["fuzzy"][hazard], (d * 0.03 + 0.1 * 0.7) / (d + 0.1))
    np.testing.assert_array_equal(smap.finest_cell(fine), 0.5)


# ------------------------------------------------------------------ levels

def test_a_fine_query_combines_the_coarse_and_the_fine_frame():
    coarse = SafetyGrid(0.0, 0.0, 2.0, 4, 4)       # 8 m square
    fine = SafetyGrid(2.0, 2.0, 1.0, 4, 4)         # its centre, 1 m cells
    d = 0.7
    mc = np.array([0.3, 0.2, 0.5])
    mf = np.array([0.1, 0.6, 0.3])
    smap = SafetyMap(discount=d)
    smap.update(_output(coarse, fuzzy=0.6, bayes=0.65, evidential=1 - mc[1], m_theta=mc[2],
                        weight=0.2, ceiling=0.6, tier=2), coarse)
    smap.update(_output(fine, fuzzy=0.2, bayes=0.3, evidential=1 - mf[1], m_theta=mf[2],
                        weight=0.9, ceiling=0.4), fine)
    query = SafetyGrid(0.0, 0.0, 1.0, 8, 8)
    got = smap.scores(query)
    inner = np.zeros(query.shape, bool)
    inner[2:6, 2:6] = True
    np.testing.assert_allclose(got["bayes"][inner], _sigmoid(d * _logit(0.65) + _logit(0.3)))
    np.testing.assert_allclose(got["bayes"][~inner], 0.65)
    np.testing.assert_allclose(got["ceiling"][inner], _sigmoid(d * _logit(0.6) + _logit(0.4)))
    np.testing.assert_allclose(got["fuzzy"][inner], (d * 0.2 * 0.6 + 0.9 * 0.2) / (d * 0.2 + 0.9))
    ref = _pyds_discount(mc, d) & _pyds(mf)
    np.testing.assert_allclose(got["evidential"][inner], ref.pl({"s"}), atol=1e-12)
    np.testing.assert_allclose(got["evidential"][~inner], 1 - mc[1])
    # the fusions are the pipeline's functions on the accumulated engine maps
    single = {e: got[e] for e in ENGINES}
    np.testing.assert_array_equal(got["min"], decision_fusion(single, "min"))
    np.testing.assert_array_equal(got["veto"], decision_fusion(single, "veto"))
    np.testing.assert_array_equal(got["learned"], got["avg"])   # no stacking: avg
    finest = smap.finest_cell(query)
    np.testing.assert_array_equal(finest[inner], 1.0)
    np.testing.assert_array_equal(finest[~inner], 2.0)
    # outside everything: NaN and unobserved
    far = SafetyGrid(64.0, 64.0, 1.0, 2, 2)
    assert not smap.observed(far).any()
    assert np.isnan(smap.finest_cell(far)).all()
    assert all(np.isnan(v).all() for v in smap.scores(far).values())


def test_a_coarse_query_pools_finer_evidence_by_the_least_safe_sub_cell():
    fine = SafetyGrid(0.0, 0.0, 1.0, 4, 4)
    p = np.full(fine.shape, 0.9)
    p[1, 2] = 0.2                                  # one bad footprint in the NE 2 m cell
    smap = SafetyMap().update(_output(fine, fuzzy=p, bayes=p, evidential=p, m_theta=0.1,
                                      weight=1.0), fine)
    query = SafetyGrid(0.0, 0.0, 2.0, 2, 2)
    got = smap.scores(query)
    for k in ("fuzzy", "bayes", "evidential"):
        np.testing.assert_allclose(got[k], [[0.9, 0.2], [0.9, 0.9]], err_msg=k)
    np.testing.assert_array_equal(smap.finest_cell(query), 1.0)


# ------------------------------------------------------------------ age discount

@pytest.mark.parametrize("order", ["safe_first", "unsafe_first"])
def test_an_old_contradicting_frame_weighs_less_than_a_new_one(order):
    grid = SafetyGrid(0.0, 0.0, 1.0, 2, 2)
    safe = _output(grid, fuzzy=0.9, bayes=0.9, evidential=0.9, m_theta=0.3, weight=1.0)
    unsafe = _output(grid, fuzzy=0.1, bayes=0.1, evidential=0.1, m_theta=0.3, weight=1.0)
    frames = [safe, unsafe] if order == "safe_first" else [unsafe, safe]
    newest_safe = order == "unsafe_first"
    for d in (0.5, 1.0):
        smap = SafetyMap(discount=d)
        for f in frames:
            smap.update(f, grid)
        got = smap.scores(grid)
        for k in ("fuzzy", "bayes", "evidential"):
            if d == 1.0 and k != "evidential":     # symmetric evidence cancels exactly
                np.testing.assert_allclose(got[k], 0.5, err_msg=k)
            elif d < 1.0:
                assert np.all((got[k] > 0.5) == newest_safe), k


def test_the_discount_per_second_uses_the_frame_times():
    grid = SafetyGrid(0.0, 0.0, 1.0, 1, 1)
    a = _output(grid, fuzzy=0.9, bayes=0.9, evidential=0.9, m_theta=0.3, weight=1.0)
    b = _output(grid, fuzzy=0.2, bayes=0.2, evidential=0.2, m_theta=0.3, weight=1.0)
    smap = SafetyMap(discount=0.5, age_unit="s")
    smap.update(a, grid, time_s=10.0).update(b, grid, time_s=12.0)     # 2 s: factor 1/4
    got = smap.scores(grid)
    assert got["bayes"][0, 0] == pytest.approx(_sigmoid(0.25 * _logit(0.9) + _logit(0.2)))
    assert got["fuzzy"][0, 0] == pytest.approx((0.25 * 0.9 + 0.2) / 1.25)
    with pytest.raises(ConfigError, match="time_s"):
        smap.update(a, grid)
    with pytest.raises(ConfigError, match="earlier"):
        smap.update(a, grid, time_s=11.0)


def test_the_prior_log_odds_is_subtracted_once_per_frame():
    grid = SafetyGrid(0.0, 0.0, 1.0, 1, 1)
    out = _output(grid, fuzzy=0.5, bayes=0.8, evidential=0.5, m_theta=0.5)
    l0 = _logit(0.7)
    smap = SafetyMap(discount=1.0, prior_logodds=l0).update(out, grid).update(out, grid)
    want = _sigmoid(l0 + 2 * (_logit(0.8) - l0))
    assert smap.scores(grid)["bayes"][0, 0] == pytest.approx(want)
    assert smap.scores(grid)["bayes"][0, 0] > 0.8


# ------------------------------------------------------------------ pieces

def test_fuzzy_weight_reads_the_veto_causes_resolution_certainty():
    nan = np.nan
    layers = {"fuzzy_veto_rock": np.array([[0.2, 0.9, nan]]),
              "fuzzy_veto_slope": np.array([[1.0, 1.0, 1.0]]),
              "fuzzy_c_rock_height": np.array([[1.0, 0.4, 0.0]]),
              "fuzzy_c_lidar_fp_slope": np.array([[0.5, 0.0, 0.0]]),
              "fuzzy_veto": np.array([[0.2, 0.9, 1.0]])}
    w = fuzzy_weight(layers, (1, 3), min_weight=0.1)
    # mean over the causes with evidence of C_c: (1 + .5)/2, (.4 + 0)/2, slope only: 0 -> floor
    np.testing.assert_allclose(w, [[0.75, 0.2, 0.1]])
    np.testing.assert_array_equal(fuzzy_weight({}, (2, 2)), np.ones((2, 2)))


def test_frame_masses_rebuild_the_engine_scores():
    s, mt = np.array([0.2, 0.7, 1.0]), np.array([0.3, 0.2, 1.0])
    pl = frame_masses(s, mt, "pl")
    np.testing.assert_allclose(pl.sum(-1), 1.0)
    np.testing.assert_allclose(1 - pl[:, 1], s)
    np.testing.assert_allclose(pl[:, 2], np.minimum(mt, s))   # m_theta <= Pl(safe), capped
    s = np.array([0.2, 0.7, 0.5])                  # BetP is 1/2 where m_theta = 1
    bp = frame_masses(s, mt, "betp")
    np.testing.assert_allclose(bp[:, 0] + 0.5 * bp[:, 2], s)
    np.testing.assert_allclose(bp[:, 2], mt)
    assert np.all(bp >= 0)


def test_update_rejects_a_grid_off_the_lattice_and_printed_eq15():
    out = _output(SafetyGrid(0.0, 0.0, 1.5, 2, 2), fuzzy=0.5, bayes=0.5, evidential=0.5,
                  m_theta=0.5)
    with pytest.raises(ConfigError, match="power of two"):
        SafetyMap().update(out, SafetyGrid(0.0, 0.0, 1.5, 2, 2))
    with pytest.raises(ConfigError, match="multiple"):
        SafetyMap().update(out, SafetyGrid(0.5, 0.0, 1.0, 2, 2))
    pipe = OnboardPipeline.default(feature_set="paper", form="printed")
    pipe.evidential.score = "eq15"
    with pytest.raises(ConfigError, match="Eq. 15"):
        SafetyMap.from_pipeline(pipe)


def test_pipeline_fuse_is_the_assess_fusion_step(rng):
    shape = (6, 7)
    pipe = OnboardPipeline.default()
    scores, _ = pipe.assess(random_landsafe_features(rng, shape), landsafe_context(rng, shape),
                            np.ones(shape, bool))
    fused = pipe.fuse({e: scores[e] for e in ENGINES}, 3)
    assert tuple(fused) == FUSIONS
    for k in FUSIONS:
        np.testing.assert_array_equal(fused[k], scores[k])


def test_levels_are_sparse_tiles_and_pool_across_them(rng):
    fine = SafetyGrid(-10.0, -6.0, 0.25, 96, 80)     # straddles tile edges at lattice 0
    p = rng.uniform(0.05, 0.95, fine.shape)
    smap = SafetyMap().update(_output(fine, fuzzy=p, bayes=p, evidential=p, m_theta=0.1), fine)
    far = SafetyGrid(5000.0, 5000.0, 0.25, 96, 80)    # 5 km away at the same level
    smap.update(_output(far, fuzzy=0.5, bayes=0.5, evidential=0.5, m_theta=0.5), far)
    assert len(smap.levels[0.25].tiles) <= 12          # the area seen, not the span
    # a 32 m query (128 x 128 fine sub-cells per cell, across tiles): the worst sub-cell
    query = SafetyGrid(-32.0, -32.0, 32.0, 2, 2)
    got = smap.scores(query)["bayes"]
    xc, yc = fine.centers()
    for j in range(2):
        for i in range(2):
            inside = ((xc >= -32 + 32 * i) & (xc < 32 * i) & (yc >= -32 + 32 * j) &
                      (yc < 32 * j))
            assert got[j, i] == pytest.approx(p[inside].min(), rel=1e-12)
    np.testing.assert_array_equal(smap.finest_cell(query), 0.25)
    # and the fine grid itself still reads back its own scores
    np.testing.assert_allclose(smap.scores(fine)["fuzzy"], p, rtol=1e-12)
