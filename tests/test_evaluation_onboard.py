"""The onboard pipeline extracts features with the dataset's lander, not the default one."""

import numpy as np
import pytest
from _features_helpers import analytic_frame

import landsafe.fusion
from landsafe.datasets import training as T
from landsafe.render.geometry import nadir_pose
from landsafe.terrain import LanderSpec, SafetyGrid

POSE = nadir_pose([0.0, 0.0, 201.0], yaw=0.25, tilt=(0.02, 0.01))
PLANE = (0.05, 0.0, 1.0)
GRID = SafetyGrid(x0=-24.0, y0=-24.0, cell=3.0, nx=16, ny=16)
# a limit the default LanderSpec does not have, so the test can tell them apart
LANDER = {"footprint_diameter_m": 4.0, "max_rock_height_m": 0.27, "max_slope_deg": 12.0}


@pytest.fixture
def spy(monkeypatch):
    real = landsafe.fusion.extract_features
    calls = []

    def extract(*args, **kwargs):
        calls.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(landsafe.fusion, "extract_features", extract)
    return calls


class _Sample:
    def __init__(self, obs, meta, lander):
        self.observation = obs
        self.meta = {"onboard": meta, "lander": lander}
        self.grid = GRID
        self.labels = {"safe": np.ones(GRID.shape, bool)}


def test_dataset_lander_reaches_extract_features(spy):
    assert LanderSpec().max_rock_height_m != LANDER["max_rock_height_m"]
    obs, meta, _ = analytic_frame(POSE, PLANE)
    pipe = T.OnboardPipeline.default()
    out = pipe.run(obs, meta, GRID, LANDER)  # what evaluate and assess call
    assert spy[-1]["lander"] == LANDER
    assert np.isfinite(out.scores["fuzzy"][out.observed]).all()
    other = LanderSpec(footprint_diameter_m=4.0, max_rock_height_m=0.31)
    pipe.run(obs, meta, GRID, other)
    assert spy[-1]["lander"] is other
    # training collects its features through the sample's lander too
    T._collect_features([_Sample(obs, meta, LANDER)], pipe, T.progress_bar(False), "train")
    assert spy[-1]["lander"] == LANDER
    # no lander recorded: extract_features falls back to its own default
    pipe.run(obs, meta, GRID, {})
    assert spy[-1]["lander"] is None
