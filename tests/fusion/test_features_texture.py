"""Scale-free camera texture: background ratio statistics on hand-built images."""

import numpy as np
import pytest
from _features_helpers import analytic_frame

from landsafe.fusion import extract_features
from landsafe.fusion.camera_features import TEXTURE_FEATURES, texture_blocks
from landsafe.terrain import SafetyGrid
from landsafe.terrain.frames import nadir_pose


def test_shadow_fraction_is_the_dark_squares_area_share():
    img = np.ones((128, 128), np.float32)
    img[20:30, 12:22] = 0.1  # a 10 x 10 px shadow across four 16 px blocks
    tex = texture_blocks(img, 16, 64.0, 0.55)
    frac = tex["shadow"] / tex["n"]
    expect = np.zeros((8, 8))
    expect[1, 0], expect[1, 1] = 10 * 4 / 256, 10 * 6 / 256
    np.testing.assert_array_equal(frac, expect)
    assert tex["n"].sum() == 128 * 128


def test_spread_of_a_two_level_pattern():
    """Tiles of 1 and 3 (every block mean 2): ratio 0.5 / 1.5, std exactly 0.5."""
    tile = np.kron(np.indices((32, 32)).sum(0) % 2, np.ones((4, 4)))
    img = (1.0 + 2.0 * tile).astype(np.float32)
    tex = texture_blocks(img, 16, 48.0, 0.55)
    mean = tex["r1"] / tex["n"]
    std = np.sqrt(tex["r2"] / tex["n"] - mean**2)
    np.testing.assert_allclose(mean, 1.0, atol=1e-12)
    np.testing.assert_allclose(std, 0.5, atol=1e-6)
    assert np.all(tex["shadow"] == 128)  # the ratio-0.5 half is below 0.55
    assert np.all(tex["grad"] > 0.4)  # every block holds tile edges: |grad| = 1 / 2


def test_nan_pixels_are_left_out():
    img = np.ones((64, 64), np.float32)
    img[:, :16] = np.nan
    img[40:48, 40:48] = 0.2
    tex = texture_blocks(img, 16, 32.0, 0.55, np.isfinite(img))
    assert np.all(tex["n"][:, 0] == 0) and np.all(np.isnan(tex["grad"][:, 0]))
    assert tex["shadow"].sum() == 64 and np.isfinite(tex["grad"][:, 1:]).all()


@pytest.mark.parametrize("scale", [3.7, 0.013])
def test_texture_features_do_not_change_with_exposure(scale):
    pose = nadir_pose([0.0, 0.0, 201.0], yaw=0.25)
    obs, meta, _ = analytic_frame(pose, (0.05, 0.0, 1.0))
    grid = SafetyGrid(x0=-16.0, y0=-16.0, cell=1.0, nx=32, ny=32)
    img = obs["camera"].copy()
    img[100:110, 60:64] *= 0.2  # some shadow, for shadow_fraction to see
    base = extract_features({**obs, "camera": img}, meta, grid, features=TEXTURE_FEATURES)
    scaled = extract_features({**obs, "camera": img * np.float32(scale)}, meta, grid,
                              features=TEXTURE_FEATURES)
    assert np.nansum(base["shadow_fraction"]) > 0
    for name in TEXTURE_FEATURES:
        a, b = base[name], scaled[name]
        assert np.isfinite(a).sum() > 500
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6, err_msg=name)
    # and the raw variance of Table 3 does change (it is not scale-free)
    raw = extract_features({**obs, "camera": img}, meta, grid, features=("camera_roughness",))
    raw2 = extract_features({**obs, "camera": img * np.float32(scale)}, meta, grid,
                            features=("camera_roughness",))
    assert np.nanmedian(raw2["camera_roughness"]) == pytest.approx(
        scale**2 * np.nanmedian(raw["camera_roughness"]), rel=1e-3)
