"""observed_ground_points on steep ground seen at a slant (the fixed point does not contract)."""

import numpy as np
import pytest

from landsafe.terrain.frames import observed_ground_points


def _look_at(position, point):
    z = np.asarray(point, float) - position
    z /= np.linalg.norm(z)
    y = -(np.array([0.0, 1.0, 0.0]) - z[1] * z)
    y /= np.linalg.norm(y)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    pose[:3, 3] = position
    return pose


@pytest.mark.parametrize("slope", [0.2, -0.4, 0.8, -0.8])
def test_observed_points_at_45_deg_over_steep_planes(slope):
    pos = np.array([0.0, -600.0, 600.0])  # 45 deg off nadir, looking north at the origin
    pose = _look_at(pos, [0.0, 0.0, 0.0])
    g = np.linspace(-40, 40, 9)
    x, y = np.meshgrid(g, g)
    xo, yo = observed_ground_points(pose, pose, x, y, 0.0, lambda a, b: slope * b)
    d = np.stack([x - pos[0], y - pos[1], np.full_like(x, -pos[2])], -1)
    t = (slope * pos[1] - pos[2]) / (d[..., 2] - slope * d[..., 1])  # ray meets z = slope y
    assert np.max(np.hypot(xo - (pos[0] + t * d[..., 0]), yo - (pos[1] + t * d[..., 1]))) < 1e-3
