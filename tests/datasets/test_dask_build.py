"""A Dask build renders as a local pool build does, and prints the dashboard link.

Two things made a Dask worker slower than a pool worker on the same shard
(``landsafe.datasets.build_workers``): it rendered on drjit's default thread
count (every core) instead of its share of the cores, and the nanny's
``MALLOC_TRIM_THRESHOLD_`` pinned glibc's mmap threshold, so every numpy
temporary was a fresh mmap. The probe renderer (``_dask_probe.py``) reads both
back from inside the render processes; the truth is the pool's rule
(``cores // workers`` drjit threads) and the page count of one mmap per array.
No timing is asserted (speed is ``landsafe bench``'s ``dask_vs_local``).
"""

import json
import os
import platform
import resource
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest
from _dask_probe import ALLOC_BYTES, ALLOC_REPEATS, PROBE
from _datasets_helpers import FAKE, TESTS, write_recipe

from landsafe.datasets.build import build
from landsafe.datasets.recipe import load_recipe

distributed = pytest.importorskip("distributed")

#: Minor faults of the probe's allocations if every array is a fresh mmap.
FRESH_MMAP_FAULTS = ALLOC_REPEATS * ALLOC_BYTES // resource.getpagesize()
GLIBC = platform.libc_ver()[0] == "glibc"


def probes(root: Path) -> list[dict]:
    return [json.loads(p.read_text())["probe"]
            for p in sorted(root.glob("samples/*/*/meta.json"))]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return load_recipe(write_recipe(tmp_path_factory.mktemp("tiny")))


@pytest.fixture
def worker_env(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", TESTS + os.pathsep + os.environ.get("PYTHONPATH", ""))
    monkeypatch.delenv("LANDSAFE_RENDER_THREADS", raising=False)
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)


@pytest.mark.skipif(not GLIBC, reason="the nanny's malloc setting is a glibc one")
def test_the_fault_probe_sees_a_pinned_mmap_threshold():
    code = ("import sys; sys.path.insert(0, sys.argv[1]); "
            "from _dask_probe import alloc_faults; print(alloc_faults())")
    faults = {}
    for trim in (None, "65536"):
        env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
        if trim:
            env["MALLOC_TRIM_THRESHOLD_"] = trim
        res = subprocess.run([sys.executable, "-c", code, TESTS], env=env, check=True,
                             capture_output=True, text=True)
        faults[trim] = int(res.stdout.split()[-1])
    assert faults[None] < FRESH_MMAP_FAULTS // 4
    assert faults["65536"] > 0.9 * FRESH_MMAP_FAULTS


def test_dask_workers_render_with_the_pool_s_threads_and_malloc(tiny, tmp_path, worker_env):
    cpus = os.cpu_count() or 1
    if cpus < 2:
        pytest.skip("one core: every backend renders on one drjit thread")
    build(tiny, tmp_path / "pool", workers=2, renderer=PROBE, show_progress=False, shard_size=2)
    pool = probes(tmp_path / "pool")
    assert len(pool) == 12 and {p["drjit_threads"] for p in pool} == {cpus // 2}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        nanny_env = client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_"))
        report = build(tiny, tmp_path / "dask", scheduler=cluster.scheduler_address,
                       renderer=PROBE, show_progress=False, shard_size=2)
    assert report.rendered == 12
    dask = probes(tmp_path / "dask")
    assert len(dask) == 12 and {p["drjit_threads"] for p in dask} == {cpus // 2}
    if GLIBC:
        assert set(nanny_env.values()) == {"65536"}  # the setting the fix undoes is really there
        assert max(p["alloc_faults"] for p in pool) < FRESH_MMAP_FAULTS // 4
        assert max(p["alloc_faults"] for p in dask) < FRESH_MMAP_FAULTS // 4


def test_a_user_thread_setting_wins_on_dask_workers(tiny, tmp_path, worker_env, monkeypatch):
    monkeypatch.setenv("LANDSAFE_RENDER_THREADS", "3")  # inherited by the worker processes
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        build(tiny, tmp_path / "d", scheduler=cluster.scheduler_address, renderer=PROBE,
              show_progress=False, shard_size=6)
    assert {p["drjit_threads"] for p in probes(tmp_path / "d")} == {3}


def test_dask_build_prints_the_dashboard_link(tiny, tmp_path, worker_env, capsys):
    pytest.importorskip("bokeh")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address="127.0.0.1:0") as cluster:
        report = build(tiny, tmp_path / "d", scheduler=cluster.scheduler_address,
                       renderer=FAKE, show_progress=True, shard_size=6)
        with urllib.request.urlopen(report.dashboard, timeout=30) as page:  # it is live
            assert page.status == 200 and b"bokeh" in page.read().lower()
        port = cluster.scheduler.http_server.port
    assert report.dashboard == f"http://127.0.0.1:{port}/status"
    assert f"Dask dashboard: {report.dashboard}" in capsys.readouterr().out
    assert report.to_dict()["dashboard"] == report.dashboard


def test_a_scheduler_without_dashboard_gets_no_link(tiny, tmp_path, worker_env, capsys):
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        report = build(tiny, tmp_path / "d", scheduler=cluster.scheduler_address,
                       renderer=FAKE, show_progress=True, shard_size=6)
    out = capsys.readouterr().out
    assert report.rendered == 12 and report.dashboard == ""
    assert "Dask dashboard: none" in out and "/status" not in out
    assert "dashboard" not in report.to_dict()
