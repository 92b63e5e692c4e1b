"""Resources up front: estimates against measured truth, refusals before any work, the override.

The truth of the estimates is what a real render does: the arrays a real Mitsuba
render of a small rig allocates (``SampleData.layers``), the bytes of the files it
writes, and the peak RSS the kernel measured for a fresh process rendering one frame
(``ru_maxrss``). The refusals are the probe's requests (reliability probe, section
8): 3e9 planned samples, 2e6 rocks, an 8192^2 radar, ``render frame --camera-size
8192`` and ``terrain export --resolution 100000``, each on a machine made small by
monkeypatching what it has, so they are refused the same way everywhere. (The
8192^2 camera at 1024 spp is refused by Mitsuba's samples-per-pass rule:
tests/render/test_render_spp.py.)
"""

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from _datasets_helpers import FAKE, TINY_FAKE, write_recipe

from landsafe.datasets.build import build
from landsafe.datasets.cli import main
from landsafe.datasets.plan import plan_samples
from landsafe.datasets.recipe import load_recipe, recipe_from_mapping, sensor_rig
from landsafe.datasets.resources import (
    MAX_PLANNED_SAMPLES,
    check_build,
    estimate_recipe,
    frame_estimate,
    layer_bytes,
    plan_line,
    planned_count,
    sample_layers,
)
from landsafe.terrain import resources as machine
from landsafe.terrain.config import ConfigError
from landsafe.terrain.resources import ResourceError
from landsafe.terrain.tables import TIER_SENSORS

GiB = 1 << 30

#: The probe's tiny recipe (64^2 camera, 32^2 lidar, a cheap radar): one frame per tier.
MICRO = {
    "name": "micro", "seed": 7, "splits": {"train": 1, "val": 0, "test": 0},
    "terrain": {"spec": {"extent_m": 3000.0, "rocks": {"field_size_m": 100.0}}},
    "descent": {"per_terrain": 1, "altitudes_m": [9000.0, 2500.0, 400.0]},
    "rig": {"camera": {"shape": [64, 64], "spp": 1}, "lidar": {"shape": [32, 32]},
            "radar": {"subrays": 8, "n_bins": 64}},
    "grid": {"cells": 16},
}


def _with(**changes) -> dict:
    d = json.loads(json.dumps(MICRO))
    for dotted, value in changes.items():
        *head, last = dotted.split("__")
        t = d
        for h in head:
            t = t.setdefault(h, {})
        t[last] = value
    return d


def _toml(tmp_path, mapping, name="r.toml"):
    from landsafe.datasets.recipe import recipe_to_toml

    p = tmp_path / name
    p.write_text(recipe_to_toml(mapping))
    return p


@pytest.fixture
def small_machine(monkeypatch):
    """A machine with 3 GiB available, no address-space limit and 500 GiB of free disk."""
    monkeypatch.setattr(machine, "available_memory", lambda: 3 * GiB)
    monkeypatch.setattr(machine, "address_space_limit", lambda: None)
    monkeypatch.setattr(machine, "free_disk", lambda path: 500 * GiB)


def _one_line(capsys) -> str:
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("landsafe: error: "), err
    return err


# -- the plan's size ----------------------------------------------------------------

@pytest.mark.parametrize("mapping", [
    MICRO,
    _with(splits={"train": 3, "val": 2, "test": 1}, descent__per_terrain=4),
    {**_with(), "descent": {"per_terrain": 2}},  # no altitudes_m: the default trajectory
])
def test_the_planned_count_is_the_plan_s_length(mapping):
    recipe = recipe_from_mapping(mapping)
    n, how = planned_count(recipe)
    assert n == len(plan_samples(recipe)) == how["terrains"] * how["per_terrain"] * how["frames"]


def test_3e9_planned_samples_are_refused_in_well_under_a_second(tmp_path):
    recipe = recipe_from_mapping(_with(splits={"train": 100000, "val": 100000, "test": 100000},
                                       descent__per_terrain=10000, descent__altitudes_m=[2500.0]))
    t0 = time.perf_counter()
    with pytest.raises(ResourceError, match=r"3,000,000,000 samples: expected at most "
                                            r"10,000,000 in one dataset"):
        check_build(recipe, tmp_path / "ds", workers=2, ignore=True)  # not overridable
    assert time.perf_counter() - t0 < 0.5
    assert MAX_PLANNED_SAMPLES == 10_000_000


def test_3e9_planned_samples_end_the_command_at_once_with_one_line(tmp_path):
    """The CLI in a subprocess (today's code plans for ever: the timeout is the oracle)."""
    recipe = _toml(tmp_path, _with(splits={"train": 100000, "val": 100000, "test": 100000},
                                   descent__per_terrain=10000, descent__altitudes_m=[2500.0]))
    out = tmp_path / "ds"
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "landsafe.datasets.cli", "dataset", "build",
                          str(recipe), "--out", str(out), "--quiet", "--ignore-resources"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "3,000,000,000 samples" in res.stderr
    assert time.monotonic() - t0 < 30
    assert not out.exists()


def test_2e6_rocks_are_refused_at_load(tmp_path):
    """A regression test of the probe's H-4 (refused since the rock-count cap,
    terrain.spec.MAX_ROCKS; it passes on the code the probe found it in too)."""
    path = _toml(tmp_path, _with(terrain__spec__rocks={"field_size_m": 100000.0,
                                                       "count": 2000000}))
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"rocks.count = 2000000: expected a number in "
                                          r"\[0, 200000\]"):
        load_recipe(path)
    assert time.perf_counter() - t0 < 1.0


# -- memory and disk refusals (the machine made small) --------------------------------

def test_an_8192_radar_is_refused_before_any_work(tmp_path, small_machine):
    recipe = recipe_from_mapping(_with(rig__radar__shape=[8192, 8192],
                                       splits={"train": 2, "val": 0, "test": 0}))
    out = tmp_path / "ds"
    with pytest.raises(ResourceError) as exc:
        build(recipe, out, workers=2, show_progress=False)
    msg = str(exc.value)
    assert msg.startswith("recipe micro (radar.shape = [8192, 8192]")
    assert "of memory per sample x 2 worker(s)" in msg and "3.0 GiB available" in msg
    assert msg.endswith("pass --ignore-resources to try anyway")
    need = float(msg.split("needs ~")[1].split(" GiB")[0])
    est = estimate_recipe(recipe)
    assert need == pytest.approx(est.memory_per_sample / GiB, rel=0.01) and need > 500
    assert not out.exists()  # refused before the folder, the lock or the plan


def test_the_radar_estimate_is_its_sub_rays_and_waveform():
    """The 8192^2 radar's peak is the per-beam terms times 8192^2: 12 sub-rays of 20 taps
    and 64 bins each (render.radar.beam_pattern and the waveform's taps)."""
    rig = sensor_rig(recipe_from_mapping(_with(rig__radar__shape=[8192, 8192])))
    small = sensor_rig(recipe_from_mapping(_with(rig__radar__shape=[8, 8])))
    big = frame_estimate(rig, ("radar",), cells=16).terms["radar"][0]
    little = frame_estimate(small, ("radar",), cells=16).terms["radar"][0]
    assert big == little * (8192 // 8) ** 2
    assert little == 64 * (12 * (180 + 20 * 34) + 64 * 34)


def test_the_cli_build_refusal_is_one_line_and_the_override_starts_it(tmp_path, capsys,
                                                                       monkeypatch):
    recipe = _toml(tmp_path, _with(splits={"train": 1, "val": 0, "test": 0},
                                   descent__altitudes_m=[9000.0]))
    monkeypatch.setattr(machine, "available_memory", lambda: 64 << 20)  # 64 MiB
    monkeypatch.setattr(machine, "address_space_limit", lambda: None)
    out = tmp_path / "ds"
    assert main(["dataset", "build", str(recipe), "--out", str(out), "--workers", "0",
                 "--quiet"]) == 2
    err = _one_line(capsys)
    assert "needs ~" in err and "of memory per sample, 64.0 MiB available; pass " \
        "--ignore-resources to try anyway" in err
    assert not out.exists()
    # the override renders it for real (one tier-1 frame of the tiny rig)
    assert main(["dataset", "build", str(recipe), "--out", str(out), "--workers", "0",
                 "--quiet", "--ignore-resources"]) == 0
    assert len(list(out.glob("samples/*/*/SHA256SUMS"))) == 1


def test_a_build_beyond_the_free_disk_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(machine, "available_memory", lambda: 500 * GiB)
    monkeypatch.setattr(machine, "address_space_limit", lambda: None)
    monkeypatch.setattr(machine, "free_disk", lambda path: 1 << 17)
    recipe = recipe_from_mapping(MICRO)
    out = tmp_path / "ds"
    with pytest.raises(ResourceError, match=rf"of disk, 128 KiB free at {out}; pass "
                                            "--ignore-resources"):
        build(recipe, out, workers=0, show_progress=False)
    assert not out.exists()


def test_an_address_space_limit_below_a_worker_is_refused(tmp_path, monkeypatch):
    """``ulimit -v``, as the probe ran it (6 GB): an 8192^2 camera needs more."""
    monkeypatch.setattr(machine, "available_memory", lambda: 500 * GiB)
    monkeypatch.setattr(machine, "address_space_limit", lambda: 6_000_000 * 1024)
    recipe = recipe_from_mapping(_with(rig__camera__shape=[8192, 8192]))
    with pytest.raises(ResourceError, match=r"beyond the address-space limit \(ulimit -v\) "
                                            r"of 5.7 GiB"):
        check_build(recipe, tmp_path / "ds", workers=2)


def test_a_dask_build_checks_no_local_memory(tmp_path, small_machine):
    recipe = recipe_from_mapping(_with(rig__camera__shape=[4096, 4096]))
    with pytest.raises(ResourceError):
        check_build(recipe, tmp_path / "ds", workers=2)
    check_build(recipe, tmp_path / "ds", workers=2, scheduler="tcp://elsewhere:8786")


def test_another_renderer_is_not_held_to_the_mitsuba_model(tmp_path, small_machine):
    recipe = load_recipe(write_recipe(tmp_path, TINY_FAKE + "[rig.camera]\nshape = [8192, 8192]\n"))
    with pytest.raises(ResourceError):
        build(recipe, tmp_path / "refused", workers=0, show_progress=False)
    report = build(recipe, tmp_path / "fake", workers=0, renderer=FAKE, show_progress=False)
    assert report.rendered == 12


def test_render_frame_camera_size_8192_is_refused_up_front(tmp_path, capsys, small_machine):
    out = tmp_path / "frame"
    t0 = time.perf_counter()
    assert main(["render", "frame", "--altitude", "3000", "--camera-size", "8192",
                 "--out", str(out)]) == 2
    assert time.perf_counter() - t0 < 20  # nothing was rendered
    err = _one_line(capsys)
    assert err.startswith("landsafe: error: --camera-size 8192: needs ~15.")
    assert "GiB of memory for the frame, 3.0 GiB available" in err
    assert not out.exists()


def test_terrain_export_resolution_100000_is_refused_and_the_override_works(tmp_path, capsys,
                                                                            monkeypatch):
    out = tmp_path / "big.npy"
    assert main(["terrain", "export", "--seed", "1", "--resolution", "100000",
                 "--out", str(out)]) == 2
    err = _one_line(capsys)
    # 10^10 nodes at 70 bytes a node: the grid alone
    assert err.startswith("landsafe: error: --resolution 100000: a 100000 x 100000 grid: "
                          "needs ~652 GiB of memory for the grid")
    assert not out.exists()
    monkeypatch.setattr(machine, "available_memory", lambda: 50 << 20)
    small = tmp_path / "small.npy"
    assert main(["terrain", "export", "--seed", "1", "--resolution", "201",
                 "--out", str(small)]) == 2
    assert "50.0 MiB available" in _one_line(capsys)
    assert main(["terrain", "export", "--seed", "1", "--resolution", "201",
                 "--out", str(small), "--ignore-resources"]) == 0
    assert np.load(small).shape == (201, 201)


def test_terrain_preview_is_estimated_at_the_resolution_it_draws(tmp_path, monkeypatch, capsys):
    """A preview draws at most 2048^2 samples whatever --resolution says: 100000 is not
    refused for the grid it would not draw, and the estimate refuses on a tiny machine."""
    monkeypatch.setattr(machine, "available_memory", lambda: 200 << 20)
    out = tmp_path / "p.png"
    assert main(["terrain", "preview", "--seed", "1", "--resolution", "100000",
                 "--out", str(out)]) == 2
    assert "a 2048 x 2048 grid: needs ~460 MiB of memory" in _one_line(capsys)


# -- the estimates against a real render ---------------------------------------------------

@pytest.fixture(scope="module")
def rendered():
    """The tiny rig's three frames (tiers 1, 2, 3) rendered for real, with their files."""
    from landsafe.datasets.renderer import MitsubaRenderer
    from landsafe.datasets.writer import encode_sample

    recipe = recipe_from_mapping(MICRO)
    renderer = MitsubaRenderer(recipe)
    out = []
    for task in plan_samples(recipe):
        data = renderer.render(task)
        out.append((task, data, encode_sample(data)))
    return recipe, out


def test_the_layer_estimate_is_the_arrays_a_real_render_allocates(rendered):
    recipe, frames = rendered
    rig = sensor_rig(recipe)
    for task, data, _ in frames:
        active = tuple(data.meta["active"])
        assert set(active) == set(TIER_SENSORS[task.tier])
        planned = sample_layers(rig, active, cells=recipe.grid.cells)
        assert set(planned) == set(data.layers), task.tier
        for stem, chans in planned.items():
            real = data.layers[stem]
            required = {c for c, (_, _, opt) in chans.items() if not opt}
            assert required <= set(real) <= set(chans), (stem, set(real) ^ set(chans))
            for c, a in real.items():
                shape, dtype, _ = chans[c]
                assert (tuple(a.shape), str(a.dtype)) == (tuple(shape), dtype), (stem, c)
        nbytes = sum(a.nbytes for chans in data.layers.values() for a in chans.values())
        assert layer_bytes(planned, optional=False) <= nbytes <= layer_bytes(planned)


def test_the_disk_estimate_bounds_the_real_sample_folders(rendered):
    """The files of each real sample are 40-100 % of the estimate (it counts the EXR
    channels uncompressed; ZIP compresses the NaN images of idle sensors to almost nothing)."""
    recipe, frames = rendered
    est = estimate_recipe(recipe)
    for task, data, files in frames:
        frame = next(f for f in est.frames if set(f.active) == set(data.meta["active"]))
        real = sum(len(b) for b in files.values())
        assert 0.4 * frame.disk <= real <= frame.disk, (task.tier, real, frame.disk)


def test_the_memory_estimate_against_the_measured_peak():
    """A fresh process renders the tier-3 frame; its peak RSS against the estimate: with
    the vertex budget (what a build checks) an upper bound within 3x; with the vertices
    it really meshed (the calibration) within 0.7-1.5x. The lower of two runs is the
    measurement (a machine shared with other work once gave one run 1.7x the usual peak)."""
    from landsafe.datasets.dataset_bench import frame_peak

    recipe = recipe_from_mapping(MICRO)
    est = estimate_recipe(recipe)
    rig = sensor_rig(recipe)
    runs = [frame_peak(MICRO, 2) for _ in range(2)]  # tier 3: every sensor active
    got = min(runs, key=lambda g: g["peak_rss"])
    frame = next(f for f in est.frames if len(f.active) == 3)
    meshed = frame_estimate(rig, frame.active, cells=16, vertex_budget=got["vertices"],
                            rocks=est.rocks)
    assert max(g["peak_rss"] for g in runs) <= frame.memory <= 3 * got["peak_rss"], runs
    assert 0.7 <= meshed.memory / got["peak_rss"] <= 1.5, (meshed.memory, runs)


# -- where the estimate is shown ---------------------------------------------------------

def test_dataset_info_and_the_plan_line_show_the_estimate(tmp_path, capsys):
    recipe = recipe_from_mapping(MICRO)
    out = tmp_path / "ds"
    build(recipe, out, workers=0, renderer=FAKE, show_progress=False)
    assert main(["dataset", "info", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    est = estimate_recipe(recipe)
    assert info["estimate"]["samples"] == 3 == est.samples
    assert info["estimate"]["memory_per_sample_bytes"] == est.memory_per_sample
    assert info["estimate"]["disk_bytes"] == est.disk
    line = plan_line(est, workers=2, shard_size=1)
    assert line.startswith("plan: 3 samples (1 terrains x 1 descent(s) x 3 frame(s)); memory ~")
    assert "per sample x 2 worker(s)" in line and "disk ~" in line
    # one descent in one shard of 8 frames: one worker renders it, whatever --workers says
    assert "per sample x 1 worker(s)" in plan_line(est, workers=2, shard_size=8)

