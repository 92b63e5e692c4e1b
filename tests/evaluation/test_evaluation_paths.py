"""train and evaluate read and write only inside their folders (the probe's S-2, S-3, S-4).

On a real rendered dataset of two frames (one train terrain, one test terrain, 64²
camera), with a model trained on it: a manifest ``path`` or a ``meta.json`` layer
file pointing outside the dataset is refused by ``train`` (which read it before); a
manifest ``sample`` that is not a plain name is refused by ``evaluate`` (which wrote
``frames/<set>/<sample>.npz`` wherever it pointed); links planted in the results
folder or at ``train --out`` are refused, not written through. Each tampering
re-signs the sample and the manifest, so only the path rules can catch it.
"""

import json
import shutil

import pytest
from _paths_helpers import one_error_line, resign, snapshot

from landsafe.datasets.cli import main

pytestmark = pytest.mark.slow

TINY = """
name = "tiny-paths"
seed = 11
[splits]
train = 1
val = 0
test = 1
[terrain.spec]
extent_m = 6000.0
[terrain.vary]
"rocks.abundance" = [0.15, 0.2]
"craters.count" = [100, 140]
[descent]
per_terrain = 1
top_altitude_m = 10000.0
altitudes_m = [2500.0]
[rig.camera]
shape = [64, 64]
spp = 1
[rig.lidar]
shape = [32, 32]
[grid]
cells = 16
"""
TRAIN_REL = "samples/train/t0000-d00-f000"
TEST_ID = "t0001-d00-f000"
EVAL = ["--no-figures", "--no-faults", "--quiet"]


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    root = tmp_path_factory.mktemp("paths")
    recipe = root / "tiny.toml"
    recipe.write_text(TINY)
    ds, model = root / "ds", root / "model.json"
    assert main(["dataset", "build", str(recipe), "--out", str(ds), "--workers", "0",
                 "--quiet"]) == 0
    assert main(["train", str(ds), "--out", str(model), "--quiet"]) == 0
    return ds, model


@pytest.fixture
def copy(real, tmp_path):
    """A fresh copy of the dataset and an empty folder ``outside`` beside it."""
    ds = tmp_path / "ds"
    shutil.copytree(real[0], ds)
    (tmp_path / "outside").mkdir()
    return ds, tmp_path / "outside"


def _edit_manifest(ds, sample_id, key, value) -> int:
    """Set ``key`` of ``sample_id``'s manifest line; returns its line number."""
    man = ds / "manifest.jsonl"
    lines = [json.loads(x) for x in man.read_text().splitlines()]
    n = [x["sample"] for x in lines].index(sample_id) + 1
    lines[n - 1][key] = value
    man.write_text("".join(json.dumps(x, sort_keys=True) + "\n" for x in lines))
    return n


@pytest.mark.parametrize("how", ["dotdot", "absolute"])
def test_train_refuses_a_manifest_path_outside_the_dataset(copy, tmp_path, capsys, how):
    """The probe's S-2: train read meta.json and the EXRs of samples/train/../../../outside."""
    ds, outside = copy
    planted = outside / "planted"
    shutil.move(ds / TRAIN_REL, planted)  # a sound sample, only somewhere else
    path = "samples/train/../../../outside/planted" if how == "dotdot" else str(planted)
    assert (ds / path).resolve() == planted.resolve()
    line = _edit_manifest(ds, "t0000-d00-f000", "path", path)
    model = tmp_path / "m.json"
    assert main(["train", str(ds), "--out", str(model), "--quiet"]) == 2
    err = one_error_line(capsys)
    assert f"{ds / 'manifest.jsonl'} line {line}: path" in err, err
    assert not model.exists()


def test_train_refuses_a_layer_file_outside_the_sample(copy, tmp_path, capsys):
    """The probe's S-3: layers.camera.file = ../../../../outside/x.exr was opened (a copy of
    the sample's own camera.exr there, so today's train succeeds on it)."""
    ds, outside = copy
    shutil.copy(ds / TRAIN_REL / "camera.exr", outside / "x.exr")
    meta_path = ds / TRAIN_REL / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["layers"]["camera"]["file"] = "../../../../outside/x.exr"
    assert (ds / TRAIN_REL / meta["layers"]["camera"]["file"]).resolve() == \
        (outside / "x.exr").resolve()
    meta_path.write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    resign(ds, TRAIN_REL)
    model = tmp_path / "m.json"
    assert main(["train", str(ds), "--out", str(model), "--quiet"]) == 2
    err = one_error_line(capsys)
    assert str(meta_path) in err and "layers.camera.file" in err, err
    assert "'../../../../outside/x.exr'" in err
    assert not model.exists()


@pytest.mark.parametrize("how", ["dotdot", "absolute"])
def test_evaluate_writes_no_file_named_by_the_manifest_outside_its_folder(real, copy, tmp_path,
                                                                        capsys, how):
    """The probe's S-4: a manifest sample ../../outside/written-by-evaluate made evaluate
    write frames/<set>/../../outside/written-by-evaluate.npz."""
    ds, outside = copy
    results = tmp_path / "results"
    name = ("../../../outside/written-by-evaluate" if how == "dotdot"
            else str(outside / "written-by-evaluate"))
    _edit_manifest(ds, TEST_ID, "sample", name)
    before = snapshot(outside)
    assert main(["evaluate", str(ds), "--model", str(real[1]), "--out", str(results),
                 *EVAL]) == 2
    err = one_error_line(capsys)
    assert "manifest.jsonl" in err and "sample" in err and repr(name) in err, err
    assert snapshot(outside) == before  # written-by-evaluate.npz is not there
    assert not list(tmp_path.rglob("written-by-evaluate*"))


@pytest.mark.parametrize("where", ["frames", "frames/landsafe", "metrics.json"])
def test_evaluate_writes_through_no_link_in_its_results_folder(real, tmp_path, capsys, where):
    outside = tmp_path / "outside"
    outside.mkdir()
    results = tmp_path / "results"
    (results / where).parent.mkdir(parents=True, exist_ok=True)
    if where == "metrics.json":
        (outside / "metrics.json").write_text("precious\n")
        (results / where).symlink_to(outside / "metrics.json")
    else:
        (results / where).symlink_to(outside)
    before = snapshot(outside)
    assert main(["evaluate", str(real[0]), "--model", str(real[1]), "--out", str(results),
                 *EVAL]) == 2
    err = one_error_line(capsys)
    assert str(results / where) in err and "symbolic link" in err, err
    assert snapshot(outside) == before


def test_train_out_that_is_a_link_is_refused_not_replaced(real, tmp_path, capsys):
    target = tmp_path / "elsewhere.json"
    target.write_text("precious\n")
    link = tmp_path / "model.json"
    link.symlink_to(target)
    assert main(["train", str(real[0]), "--out", str(link), "--quiet"]) == 2
    err = one_error_line(capsys)
    assert str(link) in err and "symbolic link" in err, err
    assert link.is_symlink() and target.read_text() == "precious\n"


def test_an_untouched_dataset_still_trains_and_evaluates(real, tmp_path, capsys):
    ds, model = real
    results = tmp_path / "results"
    assert main(["evaluate", str(ds), "--model", str(model), "--out", str(results),
                 *EVAL]) == 0
    frames = sorted(p.relative_to(results).as_posix() for p in results.rglob("*.npz"))
    sets = json.loads((results / "metrics.json").read_text())["evaluation"]["feature_sets"]
    assert frames == sorted(f"frames/{s}/{TEST_ID}.npz" for s in sets)
