"""The base install reads datasets: no Mitsuba, drjit, scipy, scikit-*, matplotlib or Dask.

``import landsafe.datasets`` imports none of them; and in a real virtualenv that holds
only the base dependencies of pyproject (numpy, OpenEXR, pyarrow, rich, pydantic,
jsonschema and what they need, resolved from the installed metadata) and landsafe's
source, a dataset opens, every array reads the same as here, ``dataset info|check|table``
work, and a command that renders fails with one line naming the extra.
"""

import importlib.metadata
import importlib.util
import json
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from _datasets_helpers import FAKE, write_recipe
from packaging.requirements import Requirement

from landsafe.datasets.build import build
from landsafe.datasets.recipe import load_recipe

#: What the base install must do without (every optional extra's modules).
HEAVY = ("mitsuba", "drjit", "scipy", "sklearn", "skimage", "matplotlib", "trimesh",
         "rasterio", "pyproj", "dask", "distributed", "bokeh", "torch", "threadpoolctl", "skops")

#: Run in both interpreters: a digest of every array, label and meta of every sample.
READ_ALL = r"""
import hashlib, json, sys
import numpy as np
import landsafe.datasets as lds

def digest(value, h):
    if isinstance(value, dict):
        for k in sorted(value):
            h.update(str(k).encode()); digest(value[k], h)
    elif isinstance(value, (list, tuple)):
        for v in value:
            digest(v, h)
    else:
        a = np.asarray(value)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes() if a.dtype != object else repr(value).encode())

ds = lds.open(sys.argv[1])
out = {}
for s in ds:
    h = hashlib.sha256()
    digest({name: s.layer(name) for name in s.layer_names}, h)
    digest(s.labels.as_dict(), h)
    digest(s.as_dict(truth=True), h)
    h.update(json.dumps(s.meta, sort_keys=True).encode())
    out[s.id] = [s.tier, s.split, h.hexdigest()]
print(json.dumps({"samples": out, "recipe": ds.recipe.hash, "counts": len(ds)}))
"""


def _modules_after(code: str) -> set[str]:
    res = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint(' '.join(sorted("
                          "{m.split('.')[0] for m in sys.modules})))"],
                         capture_output=True, text=True, timeout=60, check=True)
    return set(res.stdout.split())


def test_importing_the_reader_imports_no_optional_module():
    loaded = _modules_after("import landsafe.datasets as lds\nlds.open; lds.Dataset")
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))
    loaded = _modules_after("from landsafe.datasets.cli import build_parser\nbuild_parser()")
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def _base_distributions() -> set[str]:
    """landsafe's base requirements and theirs, recursively (no extras), by installed name."""
    env = {"extra": ""}
    todo, seen = ["landsafe"], set()
    while todo:
        name = todo.pop()
        dist = importlib.metadata.distribution(name)
        key = dist.metadata["Name"].lower().replace("_", "-")
        if key in seen:
            continue
        seen.add(key)
        for line in dist.requires or []:
            req = Requirement(line)
            if req.marker is None or req.marker.evaluate(env):
                todo.append(req.name)
    return seen - {"landsafe"}


def _link_distribution(name: str, site: Path) -> None:
    """Symlink the top-level files and folders of installed distribution ``name`` into site."""
    dist = importlib.metadata.distribution(name)
    root = Path(dist.locate_file(""))
    for top in sorted({Path(f).parts[0] for f in dist.files or []}):
        src = root / top
        if top.startswith("..") or top == "__pycache__" or not src.exists():
            continue  # scripts in bin/, shared data outside site-packages
        dst = site / top
        if not dst.exists():
            dst.symlink_to(src)


@pytest.fixture(scope="module")
def reader_venv(tmp_path_factory):
    """A virtualenv with only the base dependencies and landsafe's source importable."""
    root = tmp_path_factory.mktemp("reader-venv")
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=120)
    python = venv / "bin" / "python"
    site = Path(subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True).stdout.strip())
    dists = _base_distributions()
    assert {"numpy", "openexr", "pyarrow", "rich", "pydantic", "jsonschema"} <= dists
    for name in sorted(dists):
        _link_distribution(name, site)
    _link_distribution("landsafe", site)  # its metadata (version), not its editable finder
    for f in site.glob("__editable__*"):
        f.unlink()
    pkg = site / "landsafe"
    pkg.mkdir()
    for stage in ("terrain", "render", "fusion", "datasets"):
        (pkg / stage).symlink_to(importlib.util.find_spec(f"landsafe.{stage}")
                                 .submodule_search_locations[0])
    assert sysconfig.get_paths()["purelib"] != str(site)
    return python


def _venv_run(python, *args, cwd=None):
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    return subprocess.run([str(python), "-s", *map(str, args)], capture_output=True,
                          text=True, timeout=120, env={**env, "PYTHONNOUSERSITE": "1"},
                          cwd=cwd)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny-reader")
    out = d / "ds"
    build(load_recipe(write_recipe(d)), out, workers=0, renderer=FAKE, show_progress=False)
    return out


def test_a_reader_only_virtualenv_reads_a_dataset_without_mitsuba(reader_venv, tiny_dataset,
                                                                  tmp_path):
    python = reader_venv
    probe = _venv_run(python, "-c", "import importlib.util, json; print(json.dumps("
                      f"[m for m in {HEAVY!r} if importlib.util.find_spec(m)]))")
    assert probe.returncode == 0 and json.loads(probe.stdout) == [], probe.stdout + probe.stderr
    res = _venv_run(python, "-c", "import mitsuba")
    assert res.returncode == 1 and "ModuleNotFoundError: No module named 'mitsuba'" in res.stderr

    script = tmp_path / "read_all.py"
    script.write_text(READ_ALL)
    here = subprocess.run([sys.executable, str(script), str(tiny_dataset)], capture_output=True,
                          text=True, timeout=120, check=True)
    there = _venv_run(python, script, tiny_dataset)
    assert there.returncode == 0, there.stderr
    assert json.loads(there.stdout) == json.loads(here.stdout)
    assert json.loads(there.stdout)["counts"] == 12

    def cli(*args):
        return _venv_run(python, "-m", "landsafe.datasets.cli", *args, cwd=tmp_path)

    info = cli("dataset", "info", tiny_dataset)
    assert info.returncode == 0, info.stderr
    main_info = subprocess.run([sys.executable, "-m", "landsafe.datasets.cli", "dataset", "info",
                                str(tiny_dataset)], capture_output=True, text=True, check=True)
    assert json.loads(info.stdout) == json.loads(main_info.stdout)
    check = cli("dataset", "check", tiny_dataset, "--quiet")
    assert check.returncode == 0 and "12 samples, all sound" in check.stdout, check.stderr
    table = cli("dataset", "table", tiny_dataset, "--out", tmp_path / "cells.parquet")
    assert table.returncode == 2 and table.stderr == (  # observed flags: the onboard extraction
        "landsafe: error: dataset table needs the fusion extra: pip install 'landsafe[fusion]'\n")
    table = cli("dataset", "table", tiny_dataset, "--labels-only",
                "--out", tmp_path / "cells.parquet")
    assert table.returncode == 0, table.stderr
    import pyarrow.parquet as pq

    from landsafe.datasets.table import cell_table
    got = pq.read_table(tmp_path / "cells.parquet").to_pydict()
    want = cell_table(tiny_dataset, features=False, observed=False)
    assert set(got) == set(want) and "observed" not in got
    assert all(list(want[k]) == got[k] for k in ("sample", "row", "col", "safe", "rock"))

    version = cli("--version")
    assert version.returncode == 0 and version.stdout.splitlines() == [
        f"landsafe {importlib.metadata.version('landsafe')}",
        "mitsuba not installed (pip install 'landsafe[render]')",
        "drjit not installed (pip install 'landsafe[render]')"]

    for command, extra, argv in (
            ("render frame", "render", ["--altitude", "500", "--out", tmp_path / "f"]),
            ("dataset build", "render", ["small", "--out", tmp_path / "b"]),
            ("train", "fusion", [tiny_dataset, "--out", tmp_path / "m.json"])):
        res = cli(*command.split(), *argv)
        assert res.returncode == 2, res.stderr
        assert res.stderr == (f"landsafe: error: {command} needs the {extra} extra: "
                              f"pip install 'landsafe[{extra}]'\n"), res.stderr
    assert not (tmp_path / "f").exists() and not (tmp_path / "b").exists()
