"""Detector scoring against a catalogue, on hand-built detections."""

from types import SimpleNamespace as NS

import numpy as np
import pytest

from landsafe.datasets.evaluation.truth_scores import project_catalogue, score_craters, score_rocks
from landsafe.fusion.craters import Crater as Det
from landsafe.fusion.rocks import Rock as RockDet
from landsafe.terrain.frames import focal_length_px, nadir_pose

POSE = nadir_pose([0.0, 0.0, 100.0])
SHAPE, FOV = (200, 200), 20.0
F = focal_length_px(200, FOV)  # pixels per metre at 100 m: F / 100


def _px(x, y):
    r, c, d = project_catalogue([NS(x=x, y=y, diameter=1.0)], POSE, SHAPE, FOV)
    return float(r[0]), float(c[0]), float(d[0])


def test_projection_of_catalogue_items():
    r, c, d = _px(0.0, 0.0)
    assert (r, c) == pytest.approx((100.0, 100.0))
    assert d == pytest.approx(F / 100.0)
    r, c, _ = _px(1.0, 2.0)  # east = +col, north = -row
    assert c - 100 == pytest.approx(F / 100.0) and 100 - r == pytest.approx(2 * F / 100.0)


def test_crater_scores():
    m_to_px = F / 100.0
    craters = [NS(x=0.0, y=0.0, diameter=20.0 / m_to_px), NS(x=5.0, y=5.0, diameter=12 / m_to_px),
               NS(x=-5.0, y=5.0, diameter=4 / m_to_px),  # too small to count in recall
               NS(x=500.0, y=0.0, diameter=30 / m_to_px)]  # outside the image
    r1, c1, _ = _px(0.0, 0.0)
    r3, c3, _ = _px(-5.0, 5.0)
    dets = [Det(r1 + 1, c1, 11.0, 11.0, 0.0, 0.0, 1.0),  # radius 11 vs 10: +10 %
            Det(r3, c3, 2.0, 2.0, 0.0, 0.0, 1.0),  # the small one: a correct detection
            Det(20.0, 20.0, 5.0, 5.0, 0.0, 0.0, 1.0)]  # a false positive
    s = score_craters(dets, craters, pose=POSE, shape=SHAPE, fov_deg=FOV, min_diameter_px=10)
    assert s["n_true"] == 2 and s["n_matched"] == 1
    assert s["recall"] == pytest.approx(0.5)
    assert s["precision"] == pytest.approx(2 / 3)
    assert s["radius_error_median"] == pytest.approx(0.1, rel=1e-6)


def test_rock_scores_by_height_bin():
    m_to_px = F / 100.0
    rocks = [NS(x=0.0, y=0.0, diameter=6 / m_to_px, height=0.3, ground_z=0.0),
             NS(x=3.0, y=0.0, diameter=6 / m_to_px, height=0.8, ground_z=0.0),
             NS(x=-3.0, y=0.0, diameter=6 / m_to_px, height=0.1, ground_z=0.0)]
    r0, c0, _ = _px(0.0, 0.0)
    r1, c1, _ = _px(3.0, 0.0)
    dets = [RockDet(r0, c0 + 1, 0.33, 6.0, 3.0), RockDet(r1, c1, 0.72, 6.0, 7.0)]
    s = score_rocks(dets, rocks, pose=POSE, shape=SHAPE, fov_deg=FOV,
                    height_bins=(0.0, 0.25, 0.5, 1.0))
    assert s["n_by_bin"] == [1, 1, 1]
    assert s["recall_by_bin"] == [0.0, 1.0, 1.0]
    assert s["recall"] == pytest.approx(2 / 3) and s["precision"] == 1.0
    assert s["height_error_median"] == pytest.approx(0.1)
    assert s["height_bias"] == pytest.approx(0.0, abs=1e-12)
    assert np.isnan(score_rocks([], [], pose=POSE, shape=SHAPE, fov_deg=FOV)["recall"])
