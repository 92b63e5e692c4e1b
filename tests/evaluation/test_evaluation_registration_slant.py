"""Onboard camera registration against the truth on slanted frames (real Mitsuba renders)."""

import math

import numpy as np
import pytest

from landsafe.datasets.evaluation.registration_error import camera_registration_error
from landsafe.render import Descent, SensorRig, Sun, render_frame
from landsafe.terrain.config import LandsafeError

SMALL = SensorRig.from_mapping({"camera": {"shape": [64, 64], "spp": 2},
                                "lidar": {"shape": [40, 40]}})


class TiltedPlane:
    """``z = a x + b y + c`` (~7.7 deg tilt)."""

    a, b, c = 0.12, -0.06, 5.0

    def height(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return self.a * x + self.b * y + self.c


@pytest.mark.parametrize("altitude", [600.0, 2000.0])
def test_slanted_frame_registers_within_one_cell(altitude):
    d = Descent(approach_deg=45.0, heading_deg=30.0, pointing="target", ground_z=5.0,
                rig=SMALL, seed=4, frame_altitudes=[altitude], nav_position_sigma_m=0.2,
                nav_position_sigma_frac=0.0, nav_attitude_sigma_deg=0.005)
    f = d.frames[0]
    assert math.degrees(math.acos(-f.pose[2, 2])) > 35.0
    obs = render_frame(TiltedPlane(), f, SMALL, Sun(40.0, 100.0), seed=1, truth=False,
                       vertex_budget=150_000)
    err = camera_registration_error(obs, cells=64)
    assert err["n"] == 64 * 64 and err["off_nadir_deg"] > 35.0
    assert err["median_m"] < err["p95_m"] < err["cell_m"]
    assert err["p95_cells"] < 1.0
    if altitude < 1000.0:  # tier 3: the lidar gives the range of the middle of the image
        assert err["sources"]["lidar"] > 0.3
    assert err["sources"]["plane"] == 0.0
    # onboard data alone give no truth to score against
    with pytest.raises(LandsafeError, match="camera_points"):
        camera_registration_error(obs.onboard(), truth={})
