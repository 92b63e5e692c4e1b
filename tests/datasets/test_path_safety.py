"""Paths confined (the probe's section 6: S-1, S-2, S-3, S-6 and L-1), with the cheap renderer.

* A recipe ``name`` is a plain name, so the default ``build/datasets/<name>`` cannot
  leave ``build/datasets`` (S-1); a planted link there is refused too.
* A build never adopts or cleans a folder that is not a landsafe dataset (L-1).
* A build follows no symbolic link planted below its output folder (S-6).
* A manifest ``path`` or a ``meta.json`` layer file that resolves outside the dataset
  is refused by the reader and reported by ``dataset check`` (S-2, S-3).

Every case checks the outside files byte for byte (and the outside folder's listing
and mtime, which any file made and removed there changes). The train and evaluate
cases, which need a real rendered dataset, are in
``tests/evaluation/test_evaluation_paths.py``.
"""

import json
import shutil
from pathlib import Path

import pytest
from _datasets_helpers import FAKE, TINY_FAKE, write_recipe
from _paths_helpers import one_error_line, resign, snapshot, tree_bytes

import landsafe.datasets as lds
from landsafe.datasets.build import build
from landsafe.datasets.cli import main
from landsafe.datasets.recipe import load_recipe
from landsafe.datasets.writer import BuildError
from landsafe.terrain.paths import UnsafePathError

#: 2 terrains (train, test), 2 frames each: 4 samples.
SMALL = TINY_FAKE.replace("train = 2\nval = 1\ntest = 1", "train = 1\nval = 0\ntest = 1").replace(
    "altitudes_m = [9000.0, 2500.0, 400.0]", "altitudes_m = [2500.0, 400.0]")
BUILD = ["--workers", "0", "--renderer", FAKE, "--quiet"]
MARKER = ".landsafe-dataset"


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A finished dataset of SMALL (the cheap renderer) and its recipe file."""
    d = tmp_path_factory.mktemp("small")
    recipe = write_recipe(d, SMALL)
    out = d / "ds"
    build(load_recipe(recipe), out, workers=0, renderer=FAKE, show_progress=False)
    return recipe, out


# -- S-1 and L-1: the recipe name is a plain name ---------------------------------------------

@pytest.mark.parametrize("name", ["../../escaped-by-name", "ABS", "../..", "a/b", ".hidden",
                                  "x" * 65])
def test_a_recipe_name_that_is_not_a_plain_name_is_refused(tmp_path, monkeypatch, capsys,
                                                           name):
    """Without --out, a name like ../.. or /abs wrote the dataset anywhere (S-1), or into the
    working folder, replacing its README.md and deleting its .partial/ (L-1)."""
    work = tmp_path / "a" / "b" / "work"
    (work / ".partial").mkdir(parents=True)
    (work / "README.md").write_text("my notes\n")
    (work / "manifest.jsonl").write_text("mine\n")
    (work / ".partial" / "x").write_text("keep\n")
    if name == "ABS":
        name = str(tmp_path / "abs-target")
    recipe = write_recipe(tmp_path, SMALL.replace('name = "tiny-fake"', f"name = {name!r}"))
    before = snapshot(tmp_path)
    monkeypatch.chdir(work)
    assert main(["dataset", "build", str(recipe), *BUILD]) == 2
    err = one_error_line(capsys)
    assert str(recipe) in err and "name = " in err and repr(name) in err, err
    assert "expected a plain name" in err
    assert snapshot(tmp_path) == before  # nothing written anywhere, the notes kept


def test_plain_names_still_build_in_the_default_folder(tmp_path, monkeypatch, capsys):
    recipe = write_recipe(tmp_path, SMALL.replace('name = "tiny-fake"', 'name = "Tiny_1.v2-a"'))
    monkeypatch.chdir(tmp_path)
    assert main(["dataset", "build", str(recipe), *BUILD]) == 0
    assert lds.check_dataset(tmp_path / "build" / "datasets" / "Tiny_1.v2-a").ok


def test_a_link_planted_at_the_default_folder_is_refused(tmp_path, monkeypatch, capsys):
    """build/datasets/<name> is checked to resolve inside build/datasets."""
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("precious\n")
    (tmp_path / "build" / "datasets").mkdir(parents=True)
    (tmp_path / "build" / "datasets" / "tiny-fake").symlink_to(outside)
    recipe = write_recipe(tmp_path, SMALL)
    before = snapshot(outside)
    monkeypatch.chdir(tmp_path)
    assert main(["dataset", "build", str(recipe), *BUILD]) == 2
    err = one_error_line(capsys)
    assert "build/datasets/tiny-fake" in err and "resolves outside" in err and "--out" in err
    assert snapshot(outside) == before


# -- L-1: no folder adopted --------------------------------------------------------------

@pytest.mark.parametrize("extra", [{}, {"recipe.toml": None}, {"samples/x.txt": "mine\n"}])
def test_a_folder_that_is_not_a_dataset_is_never_adopted_or_cleaned(small, tmp_path, capsys,
                                                                      extra):
    """--out of a folder with README.md and .partial/ (and even this very recipe as
    recipe.toml, the project folder of a user who keeps the recipe there)."""
    recipe, _ = small
    victim = tmp_path / "victim"
    (victim / ".partial").mkdir(parents=True)
    (victim / "README.md").write_text("my notes\n")
    (victim / ".partial" / "x").write_text("keep\n")
    for name, text in extra.items():
        (victim / name).parent.mkdir(parents=True, exist_ok=True)
        (victim / name).write_text(text if text is not None else recipe.read_text())
    before = snapshot(victim)
    assert main(["dataset", "build", str(recipe), "--out", str(victim), *BUILD]) == 2
    err = one_error_line(capsys)
    assert str(victim) in err and "not a landsafe dataset" in err and "README.md" in err
    assert snapshot(victim) == before  # not even a lock file was made in it


def test_empty_folders_and_older_datasets_are_built_and_resumed(small, tmp_path):
    recipe, ref = small
    empty = tmp_path / "empty"
    empty.mkdir()
    report = build(load_recipe(recipe), empty, workers=0, renderer=FAKE, show_progress=False)
    assert report.rendered == 4 and tree_bytes(empty) == tree_bytes(ref)
    assert (empty / MARKER).read_text() == load_recipe(recipe).hash + "\n"
    # a dataset built before the marker existed (recipe.toml and manifest.jsonl, no marker)
    # still resumes, byte for byte, and is marked now
    old = tmp_path / "old"
    shutil.copytree(ref, old)
    (old / MARKER).unlink()
    shutil.rmtree(old / "samples" / "test" / "t0001-d00-f001")
    report = build(load_recipe(recipe), old, workers=0, renderer=FAKE, show_progress=False)
    assert (report.skipped, report.rendered) == (3, 1)
    assert tree_bytes(old) == tree_bytes(ref)


def test_a_marked_folder_of_another_recipe_is_refused(small, tmp_path):
    recipe, ref = small
    copy = tmp_path / "copy"
    shutil.copytree(ref, copy)
    (copy / "recipe.toml").unlink()  # the marker alone says whose dataset it is
    before = snapshot(copy)
    with pytest.raises(BuildError, match="another recipe"):
        build(load_recipe(recipe).with_seed(99), copy, workers=0, renderer=FAKE,
              show_progress=False)
    assert snapshot(copy) == before


# -- S-6: no planted link followed --------------------------------------------------------

def _partly_built(ref: Path, tmp_path: Path) -> Path:
    """A copy of ``ref`` missing the train terrain t0000 (its samples and catalogue), so a
    rerun renders and writes there."""
    ds = tmp_path / "ds"
    shutil.copytree(ref, ds)
    shutil.rmtree(ds / "terrains" / "t0000")
    shutil.rmtree(ds / "samples" / "train")
    return ds


def _plant(ds: Path, outside: Path, where: str) -> Path:
    """A link at ``ds/where`` to something outside; returns the link."""
    link = ds / where
    if where == "terrains/t0000":
        target = outside / "tgt"
        target.mkdir()
        (target / "catalogue.json").write_text("precious\n")  # what a write through would hit
    elif where in ("samples/train", ".partial"):
        target = outside / "tgt"
        target.mkdir()
        (target / "x").write_text("keep\n")
    elif where == "samples/train/t0000-d00-f000":
        (ds / "samples" / "train").mkdir()
        target = outside / "tgt"
        target.mkdir()
    elif where == ".build.lock":
        link.unlink()
        target = outside / "lock-target"  # absent: open(path, "a") made it
    else:  # a root file
        link.unlink()
        target = outside / "file.txt"
        target.write_text("precious\n")
    link.symlink_to(target)
    return link


@pytest.mark.parametrize("where", ["terrains/t0000", "samples/train",
                                   "samples/train/t0000-d00-f000", ".build.lock", ".partial",
                                   "manifest.jsonl", "README.md", "recipe.toml"])
def test_a_link_planted_in_the_dataset_is_refused_before_any_work(small, tmp_path, capsys,
                                                                   where):
    recipe, ref = small
    ds = _partly_built(ref, tmp_path)
    outside = tmp_path / "outside"
    outside.mkdir()
    link = _plant(ds, outside, where)
    before_out, before_ds = snapshot(outside), snapshot(ds)
    assert main(["dataset", "build", str(recipe), "--out", str(ds), *BUILD]) == 2
    err = one_error_line(capsys)
    assert str(link) in err and "symbolic link" in err, err
    assert snapshot(outside) == before_out  # nothing made, changed or removed outside
    assert snapshot(ds) == before_ds  # and nothing rendered: the link is found first


def test_commit_sample_follows_no_link_even_when_planted_after_the_checks(tmp_path):
    """The writer checks on its own (a worker commits while the driver's checks are past)."""
    from landsafe.datasets.writer import commit_sample, commit_terrain_files

    root, outside = tmp_path / "ds", tmp_path / "outside"
    (root / "samples").mkdir(parents=True)
    (root / "terrains").mkdir()
    outside.mkdir()
    (root / "samples" / "train").symlink_to(outside)
    (root / "terrains" / "t0000").symlink_to(outside)
    files = {"meta.json": b"{}\n", "SHA256SUMS": b"x\n"}
    with pytest.raises(UnsafePathError, match="samples/train: is a symbolic link"):
        commit_sample(root, "samples/train/t0000-d00-f000", files)
    with pytest.raises(UnsafePathError, match="terrains/t0000: is a symbolic link"):
        commit_terrain_files(root, "t0000", {"catalogue.json": b"{}"})
    with pytest.raises(UnsafePathError, match="'..'"):
        commit_sample(root, "samples/../../outside/x", files)
    with pytest.raises(UnsafePathError, match="expected a plain name"):
        commit_sample(root, "samples/test/x", {"../../evil": b"", "SHA256SUMS": b""})
    assert list(outside.iterdir()) == []


# -- S-2, S-3: paths read from data files stay in the dataset --------------------------------

def _moved_outside(ref: Path, tmp_path: Path, how: str) -> tuple[Path, Path, int]:
    """A copy whose first sample lives outside, its manifest path pointing there by ``how``
    (``dotdot``, ``absolute`` or ``link``: samples/train a link, the path unchanged)."""
    ds = tmp_path / "ds"
    shutil.copytree(ref, ds)
    outside = tmp_path / "outside"
    outside.mkdir()
    planted = outside / "planted"
    rel = "samples/train/t0000-d00-f000"
    if how == "link":
        shutil.move(ds / "samples" / "train", planted)
        (ds / "samples" / "train").symlink_to(planted)
        return ds, planted, 1
    shutil.move(ds / rel, planted)
    new = ("samples/train/../../../outside/planted" if how == "dotdot" else str(planted))
    text = (ds / "manifest.jsonl").read_text().replace(f'"path": "{rel}"', f'"path": "{new}"')
    assert new in text
    (ds / "manifest.jsonl").write_text(text)
    return ds, planted, 1


@pytest.mark.parametrize("how", ["dotdot", "absolute", "link"])
def test_check_reports_a_manifest_path_outside_the_dataset(small, tmp_path, capsys, how):
    """samples/train/../../.. passed check as "all sound" (S-2)."""
    _, ref = small
    ds, planted, line = _moved_outside(ref, tmp_path, how)
    assert main(["dataset", "check", str(ds), "--quiet"]) == 1
    out, err = capsys.readouterr()
    assert "all sound" not in out
    assert f"{ds / 'manifest.jsonl'} line {line}: path" in out and "resolves outside" in out
    if how == "link":
        assert f"{ds / 'samples' / 'train'}: a symbolic link" in out


@pytest.mark.parametrize("how", ["dotdot", "absolute", "link"])
def test_the_reader_refuses_a_manifest_path_outside_the_dataset(small, tmp_path, how):
    """The reader (and so train, evaluate, table, export) read meta.json and the EXRs from
    wherever the manifest pointed (S-2)."""
    _, ref = small
    ds, planted, line = _moved_outside(ref, tmp_path, how)
    data = lds.open(ds)
    assert data[-1].meta["sample"] == data[-1].id  # the others read as before
    with pytest.raises(UnsafePathError) as exc:
        _ = data[0].meta  # today: the outside meta.json, read as if it were the dataset's
    msg = str(exc.value)
    assert f"{ds / 'manifest.jsonl'} line {line}: path" in msg and "resolves outside" in msg


def test_a_layer_file_outside_the_sample_is_refused(small, tmp_path):
    """meta.json layers.<stem>.file = ../../../../outside/x.exr was opened (S-3)."""
    _, ref = small
    ds = tmp_path / "ds"
    shutil.copytree(ref, ds)
    outside = tmp_path / "outside"
    outside.mkdir()
    rel = "samples/train/t0000-d00-f001"  # tier 3: camera active
    shutil.copy(ds / rel / "camera.exr", outside / "x.exr")
    meta_path = ds / rel / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["layers"]["camera"]["file"] = "../../../../outside/x.exr"
    meta_path.write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    resign(ds, rel)
    sample = [s for s in lds.open(ds) if s.id == "t0000-d00-f001"][0]
    with pytest.raises(UnsafePathError, match=r"meta.json: layers.camera.file: "
                                              r"'../../../../outside/x.exr' resolves outside"):
        _ = sample.observation  # today: the outside file's pixels
    rep = lds.check_dataset(ds)
    assert any("layers.camera.file" in p and "resolves outside" in p for p in rep.problems), \
        rep.problems


def test_a_catalogue_through_a_terrain_link_is_reported(small, tmp_path):
    _, ref = small
    ds = tmp_path / "ds"
    shutil.copytree(ref, ds)
    outside = tmp_path / "outside"
    shutil.move(ds / "terrains" / "t0000", outside)
    (ds / "terrains" / "t0000").symlink_to(outside)
    rep = lds.check_dataset(ds)
    assert any("terrains/t0000/catalogue.json" in p and "resolves outside" in p
               for p in rep.problems), rep.problems
    with pytest.raises(UnsafePathError, match="resolves outside"):
        lds.open(ds).catalogue("t0000")
    with pytest.raises(UnsafePathError, match="expected a plain name"):
        lds.open(ds).catalogue("../../outside")


def test_a_lone_sample_folder_still_opens_by_any_spelling(small, monkeypatch):
    from landsafe.datasets.reader import open_sample

    _, ref = small
    folder = ref / "samples" / "test" / "t0001-d00-f001"
    monkeypatch.chdir(folder)
    for spelling in (".", str(folder), "../t0001-d00-f001"):
        assert open_sample(spelling).labels.safe.shape == (8, 8)
