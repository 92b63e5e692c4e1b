"""Build machinery with the cheap synthetic renderer: pool, Dask, resume, check, reader.

The real Mitsuba renderer is exercised in test_datasets_render.py; here the
renderer is tests/_datasets_helpers.FakeRenderer so the process pool, the
Dask backend, kill-and-resume and corruption checks run in seconds.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _datasets_helpers import FAKE, TESTS, TINY_FAKE, FakeRenderer, write_recipe

import landsafe.datasets as lds
from landsafe.datasets.build import build
from landsafe.datasets.plan import plan_samples
from landsafe.datasets.recipe import load_recipe
from landsafe.datasets.writer import BuildError

BIN = Path(sys.executable).parent / "landsafe"


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    return load_recipe(write_recipe(d))


@pytest.fixture(scope="module")
def built(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "inline"
    report = build(tiny, out, workers=0, renderer=FAKE, show_progress=False)
    return out, report


def test_build_writes_the_layout_and_checks_clean(built, tiny):
    out, report = built
    assert report.rendered == report.planned == 12 and not report.failed
    lines = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()]
    assert [x["sample"] for x in lines] == [t.sample_id for t in plan_samples(tiny)]
    assert (out / "recipe.toml").read_text() == tiny.to_toml()
    assert "| train | 2 | 2 | 2 | 2 | 6 |" in (out / "README.md").read_text()
    sample = out / lines[0]["path"]
    assert sorted(p.name for p in sample.iterdir()) == [
        "SHA256SUMS", "camera.exr", "labels.exr", "lidar.exr", "meta.json", "radar.exr",
        "radar_waveform.exr", "truth_camera.exr"]
    # sha256sum -c format, as the standard tool reads it
    res = subprocess.run(["sha256sum", "-c", "SHA256SUMS"], cwd=sample, capture_output=True)
    assert res.returncode == 0, res.stdout
    # standard OpenEXR readers get the channels by name; the mask is HALF 0/1, not UINT
    import OpenEXR
    with OpenEXR.File(str(sample / "lidar.exr"), separate_channels=True) as f:
        chans = f.parts[0].channels
        assert set(chans) == {"lidar.range", "lidar.intensity", "lidar.valid"}
        valid = chans["lidar.valid"].pixels
        assert valid.dtype == np.float16 and set(np.unique(valid)) <= {0.0, 1.0}
        np.testing.assert_array_equal(valid == 1, np.isfinite(chans["lidar.range"].pixels))
    for t in {x["terrain"] for x in lines}:
        assert (out / "terrains" / t / "catalogue.json").exists()
    rep = lds.check_dataset(out)
    assert rep.ok, rep.problems


def test_reader_returns_the_rendered_arrays(built, tiny):
    out, _ = built
    ds = lds.open(out)
    assert len(ds) == 12 and len(ds.split("train")) == 6 and len(ds.tier(3)) == 4
    assert {s.split for s in ds.split("val")} == {"val"}
    fake = FakeRenderer(tiny)
    for task in plan_samples(tiny)[:4]:
        direct = fake.render(task)
        s = ds.where(lambda r, sid=task.sample_id: r["sample"] == sid)[0]
        o = s.observation
        cam = direct.layers["camera"]
        np.testing.assert_array_equal(o.camera, cam["camera.Y"])
        assert o.camera_counts.dtype == np.uint16
        np.testing.assert_array_equal(o.camera_counts, cam["camera.counts"])
        np.testing.assert_array_equal(o.lidar_range, direct.layers["lidar"]["lidar.range"])
        np.testing.assert_array_equal(o.radar_range, direct.layers["radar"]["radar.range"])
        assert o.meta == json.loads(json.dumps(direct.meta["onboard"]))
        assert s.labels.safe.dtype == bool and s.labels.safe.shape == (8, 8)
        np.testing.assert_array_equal(s.labels.rock, direct.layers["labels"]["labels.rock"])
        np.testing.assert_array_equal(o.radar_waveform, fake_obs_waveform(fake, task))
        xyz = s.truth["camera_points"]
        assert xyz.shape == (16, 16, 3) and xyz.dtype == np.float32
        np.testing.assert_array_equal(xyz[..., 2], direct.layers["truth_camera"]["points.Z"])
        assert s.truth["hazards"]["camera"]["rock"].dtype == bool
        assert s.truth["altitude"] == task.altitude_m
        assert s.truth["render"]["noise"] is True
        assert s.meta["seeds"] == json.loads(json.dumps(task.seeds()))
        assert s.meta["truth"]["pose"] == np.eye(4).tolist()
    item = ds.torch_view()[0]
    assert {"camera", "lidar_range", "labels_safe", "tier", "nav_pose"} <= set(item)
    assert all(isinstance(v, (np.ndarray, int, float, str)) for v in item.values())
    assert "torch" not in sys.modules


def fake_obs_waveform(fake, task):
    return fake.render(task).layers["radar_waveform"]["radar.waveform"]


def test_no_terrain_in_two_splits(built):
    out, _ = built
    ds = lds.open(out)
    seeds = {}
    for s in ds:
        seed = s.meta["seeds"]["terrain"]["seed"]
        assert seeds.setdefault(seed, s.split) == s.split
    splits = [set(ds.split(x).terrains) for x in ("train", "val", "test")]
    assert not (splits[0] & splits[1] or splits[0] & splits[2] or splits[1] & splits[2])


def test_byte_identical_across_workers_and_seeds(built, tiny, tmp_path):
    out, _ = built
    build(tiny, tmp_path / "pool", workers=2, renderer=FAKE, show_progress=False, shard_size=2)
    assert tree_bytes(tmp_path / "pool") == tree_bytes(out)
    build(tiny.with_seed(8), tmp_path / "seed8", workers=0, renderer=FAKE, show_progress=False)
    a, b = tree_bytes(out), tree_bytes(tmp_path / "seed8")
    assert a.keys() == b.keys()
    # radar is active in every tier, so every radar file and every meta.json differs
    # (inactive sensors are all-NaN, the same whatever the seed)
    for name in ("radar.exr", "meta.json", "labels.exr"):
        keys = [k for k in a if k.endswith(name)]
        assert len(keys) == 12 and all(a[k] != b[k] for k in keys), name


def test_dask_local_cluster_writes_the_same_files(built, tiny, tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    out, _ = built
    monkeypatch.setenv("PYTHONPATH", TESTS + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        report = build(tiny, tmp_path / "dask", scheduler=cluster.scheduler_address,
                       renderer=FAKE, show_progress=False, shard_size=2)
    assert report.rendered == 12 and report.backend.startswith("dask")
    assert tree_bytes(tmp_path / "dask") == tree_bytes(out)


def test_failures_are_reported_with_seeds_and_the_build_goes_on(tiny, tmp_path, monkeypatch):
    monkeypatch.setenv("LANDSAFE_FAKE_FAIL", "t0001-d00-f001")
    report = build(tiny, tmp_path / "f", workers=0, renderer=FAKE, show_progress=False)
    assert report.rendered == 11 and len(report.failed) == 1
    fail = report.failed[0]
    assert fail["sample"] == "t0001-d00-f001" and "synthetic failure" in fail["error"]
    task = [t for t in plan_samples(tiny) if t.sample_id == "t0001-d00-f001"][0]
    assert fail["seeds"] == task.seeds()
    assert len(lds.open(tmp_path / "f")) == 11
    # the rerun renders only the missing sample
    monkeypatch.delenv("LANDSAFE_FAKE_FAIL")
    again = build(tiny, tmp_path / "f", workers=0, renderer=FAKE, show_progress=False)
    assert (again.skipped, again.rendered) == (11, 1)


def test_every_sample_failing_stops_the_build(tiny, tmp_path, monkeypatch):
    monkeypatch.setenv("LANDSAFE_FAKE_FAIL", ",".join(t.sample_id for t in plan_samples(tiny)))
    with pytest.raises(BuildError, match="every sample failed.*frame seed"):
        build(tiny, tmp_path / "all", workers=0, renderer=FAKE, show_progress=False)


def test_another_recipe_in_the_folder_is_refused(built, tiny):
    out, _ = built
    with pytest.raises(BuildError, match="another recipe"):
        build(tiny.with_seed(99), out, workers=0, renderer=FAKE, show_progress=False)


def test_check_names_a_corrupt_file(built, tmp_path):
    import shutil

    out, _ = built
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    victim = copy / "samples/val/t0002-d00-f001/lidar.exr"
    blob = bytearray(victim.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    victim.write_bytes(bytes(blob))
    (copy / "samples/train/t0000-d00-f000/radar.exr").unlink()
    res = subprocess.run([str(BIN), "dataset", "check", str(copy), "--quiet"],
                         capture_output=True, text=True)
    assert res.returncode == 1
    assert f"{victim}: checksum mismatch" in res.stdout
    assert "t0000-d00-f000/radar.exr: missing" in res.stdout
    assert res.stdout.count("\n") == 2, res.stdout
    # a rebuild repairs exactly those two samples
    recipe = load_recipe(copy / "recipe.toml")
    report = build(recipe, copy, workers=0, renderer=FAKE, show_progress=False)
    assert (report.skipped, report.rendered) == (10, 2)
    assert tree_bytes(copy) == tree_bytes(out)


def test_check_catches_nan_outside_the_valid_mask(built, tmp_path):
    import shutil

    from landsafe.datasets.writer import _sums_text
    from landsafe.terrain.exr import read_exr, write_exr

    out, _ = built
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    sample = copy / "samples/test/t0003-d00-f002"
    ch = read_exr(sample / "lidar.exr")
    r = ch["lidar.range"]
    i = np.argwhere(ch["lidar.valid"] == 1)[0]
    r[tuple(i)] = np.nan
    write_exr(sample / "lidar.exr", ch)
    # re-sign the sample and the manifest so only the NaN rule can catch it
    files = {p.name: p.read_bytes() for p in sample.iterdir() if p.name != "SHA256SUMS"}
    (sample / "SHA256SUMS").write_text(_sums_text(files))
    man = copy / "manifest.jsonl"
    import hashlib
    digest = hashlib.sha256((sample / "SHA256SUMS").read_bytes()).hexdigest()
    lines = [json.loads(x) for x in man.read_text().splitlines()]
    for x in lines:
        if x["sample"] == "t0003-d00-f002":
            x["sha256"] = digest
    man.write_text("".join(json.dumps(x) + "\n" for x in lines))
    rep = lds.check_dataset(copy)
    assert not rep.ok
    assert any("lidar.exr: channel lidar.range has 1 NaN where lidar.valid = 1" in p
               for p in rep.problems), rep.problems


def test_sigkill_halfway_then_rerun_completes(tmp_path):
    recipe = write_recipe(tmp_path, TINY_FAKE.replace(
        "altitudes_m = [9000.0, 2500.0, 400.0]", "altitudes_m = [9000.0, 5000.0, 2500.0, 400.0]"))
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": TESTS, "LANDSAFE_FAKE_DELAY_S": "0.25"}
    cmd = [str(BIN), "dataset", "build", str(recipe), "--out", str(out), "--workers", "2",
           "--renderer", FAKE, "--quiet", "--shard-size", "2"]
    proc = subprocess.Popen(cmd, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        done = 0
        while time.time() < deadline:
            done = len(list(out.glob("samples/*/*/SHA256SUMS")))
            if done >= 5:
                break
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # any worker of that build still alive
        except ProcessLookupError:
            pass
    assert proc.returncode == -signal.SIGKILL
    assert 5 <= done < 16
    assert not (out / "manifest.jsonl").exists()  # the killed build never got to the end
    time.sleep(0.3)
    present = len(list(out.glob("samples/*/*/SHA256SUMS")))
    res = subprocess.run(cmd + ["--report", str(tmp_path / "r.json")],
                         env={**env, "LANDSAFE_FAKE_DELAY_S": "0"}, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["planned"] == 16 and rep["failed"] == 0
    assert rep["skipped"] >= present and rep["skipped"] + rep["rendered"] == 16
    lines = (out / "manifest.jsonl").read_text().splitlines()
    assert len(lines) == len(set(lines)) == 16
    assert not (out / ".partial").exists()
    check = lds.check_dataset(out)
    assert check.ok, check.problems
    # and the result equals an uninterrupted build
    clean = tmp_path / "clean"
    build(load_recipe(recipe), clean, workers=0, renderer=FAKE, show_progress=False)
    assert tree_bytes(clean) == tree_bytes(out)


def test_a_second_build_into_a_busy_folder_is_refused(tiny, tmp_path):
    import fcntl

    out = tmp_path / "busy"
    out.mkdir()
    with open(out / ".build.lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        with pytest.raises(BuildError, match="another build is writing"):
            build(tiny, out, workers=0, renderer=FAKE, show_progress=False)
    assert not (out / "samples").exists()


def test_check_of_a_folder_that_is_no_dataset_is_a_usage_error(tmp_path, capsys):
    from landsafe.datasets.cli import main

    for where in (tmp_path / "nonexistent", tmp_path):  # no folder; a folder, no manifest
        assert main(["dataset", "check", str(where), "--quiet"]) == 2
        out, err = capsys.readouterr()
        assert out == "" and err.count("\n") == 1, (out, err)
        assert err.startswith("landsafe: error: ") and str(where) in err


def test_the_build_lock_file_is_one_inode_for_every_builder(tmp_path):
    import fcntl

    from landsafe.datasets.build import _Lock

    path = tmp_path / ".build.lock"
    with _Lock(path):
        late = open(path, "a")  # a second builder opens the file while the first holds it
    try:
        fcntl.flock(late, fcntl.LOCK_EX | fcntl.LOCK_NB)  # ...and gets it once released
        # a third builder must now be refused: it has to lock the very same file
        with pytest.raises(BuildError, match="another build is writing"), _Lock(path):
            pass
    finally:
        late.close()


def test_the_onboard_observation_cannot_reach_truth(built, monkeypatch):
    import dataclasses
    import gc

    from landsafe.datasets.reader import OnboardObservation, Sample
    from landsafe.render.observation import ONBOARD_ARRAYS

    out, _ = built
    s = lds.open(out).tier(3)[0]
    read = []
    orig = Sample.layer
    monkeypatch.setattr(Sample, "layer", lambda self, stem: read.append(stem) or orig(self, stem))
    o = s.observation
    assert isinstance(o, OnboardObservation)
    assert [f.name for f in dataclasses.fields(o)] == [
        "camera", "camera_counts", "lidar_range", "lidar_intensity", "radar_range", "meta",
        "radar_waveform", "radar_window_start"]
    assert set(ONBOARD_ARRAYS) | {"meta"} == {f.name for f in dataclasses.fields(o)}
    assert not hasattr(o, "truth") and not hasattr(o, "__dict__")
    with pytest.raises((AttributeError, TypeError)):
        o.truth = {}  # nothing can be attached to it either
    assert "truth" not in o.meta and "pose" not in o.meta
    # nothing it holds leads back to the sample (whose .truth loads the truth files)
    assert not any(isinstance(r, Sample) or (callable(r) and not isinstance(r, type))
                   for r in gc.get_referents(o))
    assert set(o.arrays()) == {k for k in ONBOARD_ARRAYS if getattr(o, k) is not None}
    assert not [stem for stem in read if stem.startswith("truth")]
    assert s.truth["camera_points"].shape == (16, 16, 3)  # truth stays on the sample


def test_onboard_arrays_follow_the_render_definition(built, monkeypatch):
    import landsafe.render.observation as render_obs

    out, _ = built
    o = lds.open(out).tier(3)[0].observation
    monkeypatch.setattr(render_obs, "ONBOARD_ARRAYS", ("lidar_range", "radar_range"))
    assert list(o.arrays()) == ["lidar_range", "radar_range"]


def test_the_card_names_the_renderer_that_was_used(built):
    out, _ = built
    card = (out / "README.md").read_text()
    assert "Mitsuba" not in card
    assert "Rendered by\n`_datasets_helpers:FakeRenderer`" in card
    assert f"--out <DIR> --renderer {FAKE}\n" in card
    line = json.loads((out / "manifest.jsonl").read_text().splitlines()[0])
    assert line["renderer"] == FAKE


def test_ctrl_c_says_what_was_kept_and_the_rerun_resumes(tiny, tmp_path, monkeypatch, capsys):
    out = tmp_path / "ctrl-c"
    fifth = plan_samples(tiny)[4].sample_id
    monkeypatch.setenv("LANDSAFE_FAKE_INTERRUPT", fifth)
    with pytest.raises(KeyboardInterrupt):
        build(tiny, out, workers=0, renderer=FAKE, show_progress=False)
    err = capsys.readouterr().err
    assert f"interrupted: 4 of 12 samples kept in {out}; rerun the same command to resume" in err
    monkeypatch.delenv("LANDSAFE_FAKE_INTERRUPT")
    report = build(tiny, out, workers=0, renderer=FAKE, show_progress=True)
    assert (report.skipped, report.rendered) == (4, 8)
    assert "resumed: 4 finished sample(s) were kept" in capsys.readouterr().out


def test_worker_recycling_finishes_every_sample(built, tmp_path):
    """More shards than ``workers * recycle``: workers retire and new ones take over.

    ``ProcessPoolExecutor(max_tasks_per_child=...)`` deadlocks here on CPython
    3.11-3.13 (gh-115634); the build must finish instead, in a subprocess so a
    hang fails the test rather than the suite.
    """
    out, _ = built
    recipe = write_recipe(tmp_path, TINY_FAKE)
    dest = tmp_path / "recycled"
    cmd = [str(BIN), "dataset", "build", str(recipe), "--out", str(dest), "--workers", "2",
           "--renderer", FAKE, "--quiet", "--shard-size", "1", "--recycle", "2"]
    res = subprocess.run(cmd, env={**os.environ, "PYTHONPATH": TESTS}, capture_output=True,
                         text=True, timeout=180)
    assert res.returncode == 0, res.stderr
    assert tree_bytes(dest) == tree_bytes(out)
