"""The onboard pipeline works with the dataset's lander, not the default one."""

import json

import numpy as np
from _features_helpers import analytic_frame

from landsafe.datasets.reader import open_sample
from landsafe.fusion.pipeline import OnboardPipeline
from landsafe.terrain import LanderSpec, SafetyGrid
from landsafe.terrain.frames import nadir_pose

POSE = nadir_pose([0.0, 0.0, 201.0], yaw=0.25, tilt=(0.02, 0.01))
PLANE = (0.2, 0.0, 1.0)  # an 11.3 deg slope: between the two landers' slope limits
GRID = SafetyGrid(x0=-24.0, y0=-24.0, cell=3.0, nx=16, ny=16)
# limits the default LanderSpec does not have, so the test can tell them apart
LANDER = {"footprint_diameter_m": 4.0, "max_rock_height_m": 0.27, "max_slope_deg": 12.0}


def test_the_lander_given_is_the_lander_used():
    assert LanderSpec().max_slope_deg != LANDER["max_slope_deg"]
    obs, meta, _ = analytic_frame(POSE, PLANE)
    pipe = OnboardPipeline.default()
    as_dict = pipe.run(obs, meta, GRID, LANDER)  # what evaluate and assess call
    as_spec = pipe.run(obs, meta, GRID, LanderSpec(**LANDER))
    default = pipe.run(obs, meta, GRID, None)
    seen = as_dict.observed
    assert seen.any() and np.isfinite(as_dict.scores["fuzzy"][seen]).all()
    np.testing.assert_array_equal(as_dict.scores["fuzzy"], as_spec.scores["fuzzy"])
    # the slope is closer to this lander's 12 deg limit than to the default 15 deg one
    assert np.nanmean(as_dict.scores["fuzzy"]) < np.nanmean(default.scores["fuzzy"])
    # the engines' context carries the same lander
    ctx = pipe.context(meta, as_dict.aux, LANDER)
    assert ctx["lander"] == LanderSpec(**LANDER)


def test_a_sample_hands_its_recorded_lander_to_the_onboard_chain(tmp_path):
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "meta.json").write_text(json.dumps({"lander": LANDER}))
    assert open_sample(tmp_path / "s").lander == LanderSpec(**LANDER)
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "meta.json").write_text(json.dumps({}))
    assert open_sample(tmp_path / "t").lander == LanderSpec()  # nothing recorded: defaults
