"""The val operating point: lowest threshold with false-safe rate <= target (brute force oracle)."""

from __future__ import annotations

import numpy as np
import pytest

from landsafe.datasets.evaluation.train import operating_point


def _brute(s, safe, target):
    best = None
    for t in np.unique(s):
        called = s >= t
        fs = (called & ~safe).sum() / max((~safe).sum(), 1)
        if fs <= target + 1e-12 and (best is None or t < best[0]):
            best = (t, fs, (called & safe).sum() / safe.sum())
    return best


@pytest.mark.parametrize("seed", range(5))
def test_operating_point_matches_brute_force_with_ties(seed):
    rng = np.random.default_rng(seed)
    safe = rng.random(400) < 0.8
    s = np.round(np.where(safe, rng.beta(5, 2, 400), rng.beta(2, 4, 400)), 2)  # many ties
    got = operating_point(s, safe, 0.05)
    t, fs, kept = _brute(s, safe, 0.05)
    assert got["threshold"] == t
    assert got["val_false_safe"] == pytest.approx(fs)
    assert got["val_safe_kept"] == pytest.approx(kept)
    assert got["val_false_safe"] <= 0.05


def test_operating_point_edge_cases():
    s = np.array([0.9, 0.8, 0.7])
    allsafe = operating_point(s, np.ones(3, bool))
    assert allsafe["threshold"] == 0.7 and allsafe["val_safe_kept"] == 1.0
    worst_first = operating_point(s, np.array([False, True, True]))   # top cell unsafe
    assert worst_first["threshold"] > 0.9 and worst_first["val_safe_kept"] == 0.0
    assert operating_point([0.2, np.nan, 0.9], [False, True, True])["threshold"] == 0.9
