"""The issue-11 headline metrics against independent truth (sklearn, scipy, hand counts)."""

import math

import numpy as np
import pytest
from scipy.stats import spearmanr
from sklearn.metrics import roc_auc_score

from landsafe.datasets.evaluation import metrics as M
from landsafe.datasets.evaluation.aggregate import (
    FALLBACK_THRESHOLD,
    altitude_bin,
    headline,
    label_balance,
)
from landsafe.datasets.evaluation.results import FrameResult, label_targets
from landsafe.datasets.evaluation.targets import AREA_UNSAFE_THRESHOLD


class _Labels:
    def __init__(self, **arrays):
        self.__dict__.update(arrays)


def _frame(name, terrain, tier, scores, safe, *, safe_fraction=None, observed=None,
           altitude=400.0, binary=True, causes=None, assessable=None):
    safe = np.asarray(safe, bool)
    t = {"safe": safe, "binary": binary,
         "safe_fraction": safe.astype(float) if safe_fraction is None else safe_fraction,
         "assessable": np.ones(safe.shape, bool) if assessable is None else assessable,
         "causes": causes or {c: ~safe if c == "rock" else np.zeros(safe.shape, bool)
                              for c in ("slope", "roughness", "rock", "crater")}}
    t["assessable_causes"] = {c: t["assessable"] for c in t["causes"]}
    obs = np.ones(safe.shape, bool) if observed is None else observed
    return FrameResult(name, tier, scores, safe, obs, 1, terrain=terrain, altitude_m=altitude,
                       targets={"pose": t})


def _noisy_frames(rng, n_terrains=3, per_terrain=3, shape=(12, 12), tier=3):
    frames = []
    for k in range(n_terrains):
        for j in range(per_terrain):
            safe = rng.random(shape) > 0.25
            s = np.clip(np.where(safe, 0.65, 0.35) + rng.normal(0, 0.3, shape), 0, 1)
            frames.append(_frame(f"t{k}f{j}", f"t{k}", tier, {"fuzzy": s}, safe,
                                 altitude=[150.0, 400.0, 800.0][j]))
    return frames


def test_within_frame_mean_auc_matches_sklearn_per_frame(rng):
    frames = _noisy_frames(rng)
    # one frame with a single class: skipped and counted, not a crash
    one = np.ones((12, 12), bool)
    frames.append(_frame("t0f9", "t0", 3, {"fuzzy": rng.random((12, 12))}, one))
    # and one with 3 unsafe cells (< MIN_CLASS_CELLS): its AUC is noise, skipped too
    few = one.copy()
    few.ravel()[:3] = False
    frames.append(_frame("t1f9", "t1", 3, {"fuzzy": rng.random((12, 12))}, few))
    h = headline(frames)["3"]["fuzzy"]
    truth = [roc_auc_score(~f.safe.ravel(), 1 - f.scores["fuzzy"].ravel()) for f in frames[:-2]]
    assert h["auc"] == pytest.approx(np.mean(truth), abs=1e-12)
    assert h["n_frames"] == len(truth) and h["n_frames_undefined"] == 2
    pooled_s = np.concatenate([f.scores["fuzzy"].ravel() for f in frames])
    pooled_y = np.concatenate([f.safe.ravel() for f in frames])
    assert h["auc_pooled"] == pytest.approx(roc_auc_score(~pooled_y, 1 - pooled_s), abs=1e-12)
    # per altitude: the frames of each altitude bin, same rule
    for j, alt in enumerate((150.0, 400.0, 800.0)):
        sub = [truth[i] for i in range(len(truth)) if i % 3 == j]
        assert h["by_altitude"][altitude_bin(alt)]["auc"] == pytest.approx(np.mean(sub))


def test_bootstrap_interval_contains_estimate_and_is_degenerate_for_one_terrain(rng):
    frames = _noisy_frames(rng, n_terrains=4)
    h = headline(frames)["3"]["fuzzy"]
    lo, hi = h["auc_ci95"]
    assert lo < h["auc"] < hi and h["n_terrains"] == 4
    # seeded: the same interval twice
    assert headline(frames)["3"]["fuzzy"]["auc_ci95"] == [lo, hi]
    one = [f for f in frames if f.terrain == "t0"]
    h1 = headline(one)["3"]["fuzzy"]
    assert h1["auc_ci95"][0] == h1["auc_ci95"][1] == pytest.approx(h1["auc"])
    # resampling is by terrain: two terrains with frame means a, b; every resample is
    # a, b or their frame-weighted mean, so the interval lies within [min, max]
    lo2, hi2 = M.terrain_bootstrap_ci([0.6, 0.6, 0.9], ["a", "a", "b"], n_boot=500)
    assert 0.6 - 1e-12 <= lo2 < hi2 <= 0.9 + 1e-12
    with pytest.raises(ValueError, match="level"):
        M.terrain_bootstrap_ci([0.5], ["a"], level=1.5)


def test_spearman_matches_scipy_with_ties(rng):
    a = rng.integers(0, 5, 200).astype(float)
    b = a + rng.normal(0, 2, 200)
    assert M.spearman(a, b) == pytest.approx(spearmanr(a, b).statistic, abs=1e-12)
    assert math.isnan(M.spearman(np.ones(5), np.arange(5)))


def test_area_tier_spearman_and_threshold_auc(rng):
    shape = (10, 10)
    frames = []
    for k in range(2):
        sf = rng.random(shape)
        safe = (1 - sf) <= AREA_UNSAFE_THRESHOLD
        s = np.clip(sf + rng.normal(0, 0.2, shape), 0, 1)
        frames.append(_frame(f"a{k}", f"t{k}", 2, {"bayes": s}, safe, safe_fraction=sf,
                             binary=False, altitude=2500.0))
    h = headline(frames)["2"]["bayes"]
    s_all = np.concatenate([f.scores["bayes"].ravel() for f in frames])
    sf_all = np.concatenate([f.targets["pose"]["safe_fraction"].ravel() for f in frames])
    assert h["area"]["spearman_safe_fraction"] == pytest.approx(
        spearmanr(s_all, sf_all).statistic, abs=1e-12)
    per = [spearmanr(f.scores["bayes"].ravel(), f.targets["pose"]["safe_fraction"].ravel())
           .statistic for f in frames]
    assert h["area"]["spearman_frame_mean"] == pytest.approx(np.mean(per))
    # the balance of the stated threshold is reported
    bal = label_balance(frames)["2"]
    assert bal["unsafe_share"] == pytest.approx(np.mean(1 - sf_all > AREA_UNSAFE_THRESHOLD))
    assert bal["unsafe_share_at"]["0.5"] == pytest.approx(np.mean(1 - sf_all > 0.5))
    assert not bal["binary"]


def test_label_targets_area_cells_and_old_datasets_without_new_keys():
    uf = np.array([[0.0, 0.05], [0.3, 0.9]], np.float32)
    rock_f = np.array([[0.0, 0.05], [0.3, 0.0]], np.float32)
    old = _Labels(safe=np.array([[True, False], [False, False]]), unsafe_fraction=uf,
                  rock=np.array([[False, True], [True, False]]))
    t = label_targets(old, cell_m=16.0, footprint_m=4.0)  # area cells, no safe_fraction
    assert t["safe_fraction"] == pytest.approx(1 - uf)
    assert t["safe"].tolist() == [[True, True], [False, False]]
    assert t["assessable"].all() and not t["binary"]
    new = _Labels(safe=old.safe, safe_fraction=1 - uf, rock_fraction=rock_f,
                  assessable=np.array([[True, False], [True, True]]))
    t2 = label_targets(new, cell_m=16.0, footprint_m=4.0)
    assert t2["causes"]["rock"].tolist() == [[False, False], [True, False]]
    assert t2["assessable"].sum() == 3
    # binary cells: the label itself; cause masks only on unsafe cells
    t3 = label_targets(old, cell_m=2.0, footprint_m=4.0)
    assert t3["binary"] and t3["safe"].tolist() == old.safe.tolist()
    assert t3["causes"]["rock"].tolist() == [[False, True], [True, False]]
    with pytest.raises(ValueError, match="safe"):
        label_targets(_Labels(), cell_m=2.0, footprint_m=4.0)


def test_operating_point_false_safe_and_safe_kept_by_hand():
    safe = np.array([[True, True, True, False], [True, False, False, False]])
    s = np.array([[0.9, 0.7, 0.3, 0.8], [0.75, 0.2, 0.71, 0.1]])
    f = _frame("x", "t0", 3, {"avg": s}, safe)
    ops = {"3": {"avg": {"threshold": 0.72, "val_false_safe": 0.01}}}
    op = headline([f], operating_points=ops)["3"]["avg"]["operating_point"]
    # unsafe cells scored >= 0.72: 0.8 only -> 1 of 4; safe cells >= 0.72: 0.9, 0.75 -> 2 of 4
    assert op["threshold"] == 0.72 and op["source"] == "val"
    assert op["false_safe_rate"] == pytest.approx(1 / 4)
    assert op["safe_kept"] == pytest.approx(2 / 4)
    assert op["val_false_safe"] == 0.01
    fb = headline([f])["3"]["avg"]["operating_point"]
    # no threshold in the model: 0.5, flagged; unsafe >= 0.5: 0.8, 0.71; safe: 0.9, 0.7, 0.75
    assert fb["source"] == "fallback" and fb["threshold"] == FALLBACK_THRESHOLD
    assert fb["false_safe_rate"] == pytest.approx(2 / 4)
    assert fb["safe_kept"] == pytest.approx(3 / 4)


def test_site_success_only_on_frames_with_enough_unsafe_area():
    shape = (6, 6)
    hazardous = np.ones(shape, bool)
    hazardous[:, :3] = False  # 50 % unsafe
    calm = np.ones(shape, bool)
    calm[0, 0] = False  # 1 of 36 unsafe: below 20 %, excluded
    best_bad = np.full(shape, 0.5)
    best_bad[2, 1] = 1.0  # the best cell is unsafe on the hazardous frame
    best_bad_calm = np.full(shape, 0.5)
    best_bad_calm[2, 3] = 1.0  # safe on the calm frame: would lift the mean if counted
    frames = [_frame("h", "t0", 3, {"fuzzy": best_bad}, hazardous),
              _frame("c", "t1", 3, {"fuzzy": best_bad_calm}, calm)]
    site = headline(frames)["3"]["fuzzy"]["site"]
    assert site["n_frames"] == 1 and site["n_frames_excluded"] == 1
    assert site["success"] == 0.0
    elig = M.eligible_sites(np.ones(shape, bool), 1)
    assert site["random"] == pytest.approx(hazardous[elig].mean())


def test_per_cause_and_assessable_auc(rng):
    shape = (8, 8)
    safe = np.ones(shape, bool)
    safe[:2, :6] = False  # rock cells: scored low (found)
    safe[7, :4] = False  # slope cells: scored high (missed)
    rock = np.zeros(shape, bool)
    rock[:2, :6] = True
    slope = np.zeros(shape, bool)
    slope[7, :4] = True
    s = np.full(shape, 0.6) + rng.uniform(0, 0.1, shape)
    s[:2, :6] = 0.1
    s[7, :4] = 0.95
    assessable = np.ones(shape, bool)
    assessable[7, :] = False  # the slope row is not assessable
    causes = {"slope": slope, "roughness": np.zeros(shape, bool), "rock": rock,
              "crater": np.zeros(shape, bool)}
    f = _frame("x", "t0", 3, {"fuzzy": s}, safe, causes=causes, assessable=assessable)
    h = headline([f])["3"]["fuzzy"]
    assert h["by_cause"]["rock"]["auc"] == pytest.approx(1.0)
    assert h["by_cause"]["slope"]["auc"] == pytest.approx(0.0)
    assert h["by_cause"]["rock"]["n_cells"] == 12
    assert math.isnan(h["by_cause"]["crater"]["auc"])
    assert h["by_cause"]["crater"]["n_frames_undefined"] == 1
    assert h["assessable"]["auc"] == pytest.approx(1.0)
    assert h["assessable"]["coverage"] == pytest.approx(56 / 64)
    truth = roc_auc_score(~safe.ravel(), 1 - s.ravel())
    assert h["auc"] == pytest.approx(truth)


def test_chance_flag_from_the_interval(rng):
    shape = (10, 10)
    frames = []
    for k in range(3):
        safe = rng.random(shape) > 0.3
        frames.append(_frame(f"f{k}", f"t{k}", 3,
                             {"good": np.where(safe, 0.9, 0.1), "constant": np.full(shape, 0.5),
                              "inverted": np.where(safe, 0.1, 0.9)}, safe))
    h = headline(frames)["3"]
    assert not h["good"]["at_or_below_chance"]
    assert h["inverted"]["at_or_below_chance"] and h["inverted"]["auc"] == 0.0
    # a constant score is exactly at chance in every frame: AUC 0.5, interval [0.5, 0.5]
    assert h["constant"]["auc_ci95"] == [0.5, 0.5] and h["constant"]["at_or_below_chance"]


def test_model_feature_sets_default_first_with_their_thresholds(monkeypatch):
    from _evaluation_helpers import untrained_model

    from landsafe.datasets.evaluation import evaluate as E
    from landsafe.terrain.config import ConfigError

    made = []

    def fake_from_model(model, feature_set=None):
        made.append(feature_set)
        return f"pipeline:{feature_set}"

    monkeypatch.setattr(E.OnboardPipeline, "from_model", staticmethod(fake_from_model))
    cal = {"fuzzy": {"3": {"x": [0.0, 1.0], "y": [0.2, 0.9], "n_fit": 5}}}
    ops = {"3": {"fuzzy": {"threshold": 0.8, "target_false_safe": 0.01,
                           "val_false_safe": 0.0, "val_safe_kept": 0.5}}}
    model = untrained_model(("paper", "landsafe"))
    model["default_feature_set"] = "landsafe"
    model["feature_sets"]["landsafe"]["operating_points"] = ops
    model["feature_sets"]["paper"]["calibrators"] = cal
    sets = E.model_feature_sets(model)
    assert list(sets) == ["landsafe", "paper"]  # the default set first
    assert made == ["landsafe", "paper"]
    assert sets["landsafe"]["pipeline"] == "pipeline:landsafe"
    assert sets["landsafe"]["operating_points"] == ops
    assert sets["landsafe"]["calibrators"] == {} and sets["paper"]["operating_points"] == {}
    assert sets["paper"]["calibrators"]["fuzzy"]["3"].y_.tolist() == [0.2, 0.9]
    # calibrators belong to a feature set: one at the top level is an unknown key
    with pytest.raises(ConfigError, match="^model: calibrators: .*unknown key"):
        E.model_feature_sets({**model, "calibrators": cal})


class _Sample:
    """A sample with pose-consistent labels only (a dataset written before issue 11)."""

    def __init__(self, labels):
        self.labels = labels
        self.grid = type("G", (), {"cell": 2.0})()
        self.lander = type("L", (), {"footprint_diameter_m": 4.0})()

    @property
    def labels_terrain(self):
        raise KeyError("no layer 'labels_terrain'")


def test_sample_targets_skip_a_missing_label_set_with_a_note():
    from landsafe.datasets.evaluation.results import sample_targets

    safe = np.array([[True, False]])
    notes = []
    t = sample_targets(_Sample(_Labels(safe=safe)), notes)
    assert list(t) == ["pose"] and t["pose"]["safe"].tolist() == [[True, False]]
    assert notes and "labels_terrain" in notes[0]
