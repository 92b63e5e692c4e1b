"""Mitsuba's samples-per-pass rule, checked when a camera spec is made, not in a render.

Mitsuba 3 (JIT variants) renders at most 2^32 - 1 samples a pass; a bigger image x spp
is split into passes and the sampler needs spp to be a multiple of the samples per pass
(the probe's 8192^2 camera at spp 1024 failed in every sample with "sample_count should
be a multiple of samples_per_wavefront"). The truth is Mitsuba itself: a real render of
each refused size fails at once.
"""

import time

import pytest

from landsafe.datasets.recipe import load_recipe, recipe_to_toml
from landsafe.render.sensors import CameraSpec, mitsuba_passes
from landsafe.terrain.config import ConfigError


@pytest.mark.parametrize("shape, spp, passes, per_pass", [
    ((8192, 8192), 1024, 17, 60),  # the probe's request
    ((8192, 8192), 65, 2, 32),
    ((4096, 4096), 257, 2, 128),
])
def test_an_spp_mitsuba_cannot_split_is_refused_with_renderable_ones(shape, spp, passes,
                                                                      per_pass):
    assert mitsuba_passes(shape[0] * shape[1], spp) == (passes, per_pass)
    with pytest.raises(ConfigError, match=rf"camera.spp = {spp}: .* in {passes} passes of "
                                          rf"{per_pass} spp .* such as \d+"):
        CameraSpec(shape=shape, spp=spp)
    near = [int(x) for x in str(pytest.raises(ConfigError, CameraSpec, shape=shape, spp=spp)
                                .value).split("such as ")[1].split(" or ")]
    for s in near:
        CameraSpec(shape=shape, spp=s)  # the suggestions are renderable


@pytest.mark.parametrize("shape, spp", [((8192, 8192), 64), ((8192, 8192), 1008),
                                        ((1024, 1024), 1024), ((4096, 4096), 258)])
def test_an_spp_mitsuba_can_split_is_accepted(shape, spp):
    n, per_pass = mitsuba_passes(shape[0] * shape[1], spp)
    assert spp % per_pass == 0 and shape[0] * shape[1] * per_pass <= 2**32 - 1
    CameraSpec(shape=shape, spp=spp)


def test_the_probe_s_8192_camera_recipe_is_refused_at_load(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text(recipe_to_toml({"name": "micro", "splits": {"train": 1, "val": 0, "test": 0},
                                    "descent": {"altitudes_m": [2500.0]},
                                    "rig": {"camera": {"shape": [8192, 8192], "spp": 1024}}}))
    with pytest.raises(ConfigError, match=r"\[rig\] camera.spp = 1024: .*such as 1008"):
        load_recipe(path)


def test_the_refused_spp_values_are_refused_by_mitsuba_itself():
    """The rule is Mitsuba's: a real render at those sizes fails at once, before any sample."""
    from landsafe.render._mitsuba import mitsuba

    mi = mitsuba()
    scene = mi.load_dict({"type": "scene", "integrator": {"type": "direct"},
                          "r": {"type": "rectangle"},
                          "e": {"type": "directional", "direction": [0, 0, -1]}})
    for (w, h), spp in [((8192, 8192), 1024), ((8192, 8192), 65), ((4096, 4096), 257)]:
        sensor = mi.load_dict({
            "type": "perspective", "fov": 10.0,
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0],
                                                       up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"},
                     "pixel_format": "luminance"},
            "sampler": {"type": "independent", "sample_count": spp}})
        t0 = time.perf_counter()
        with pytest.raises(RuntimeError):
            mi.render(scene, sensor=sensor, spp=spp)
        assert time.perf_counter() - t0 < 5
