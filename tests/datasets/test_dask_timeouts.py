"""A Dask build never waits forever: no scheduler, no worker, or every worker gone.

Each build is a real ``landsafe dataset build --scheduler`` subprocess (the fake
renderer) against a real scheduler (``distributed.LocalCluster``) or a closed
port, with a short timeout (``--dask-timeout`` or ``LANDSAFE_DASK_TIMEOUT``). The
subprocess's own timeout is the hang detector: without these timeouts the first and
the last build never end.
"""

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _datasets_helpers import FAKE, TESTS, TINY_FAKE, write_recipe

distributed = pytest.importorskip("distributed")


def _env(**extra) -> dict:
    return {**os.environ, "PYTHONPATH": TESTS + os.pathsep + os.environ.get("PYTHONPATH", ""),
            **extra}


def _build(recipe: Path, out: Path, scheduler: str, *args, timeout: float = 90.0, env=None):
    cmd = [sys.executable, "-m", "landsafe.datasets.cli", "dataset", "build", str(recipe),
           "--out", str(out), "--scheduler", scheduler, "--renderer", FAKE, *args]
    t0 = time.monotonic()
    res = subprocess.run(cmd, env=env or _env(), capture_output=True, text=True,
                         timeout=timeout)
    return res, time.monotonic() - t0


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_scheduler_without_workers_says_it_waits_then_gives_up(tmp_path):
    recipe = write_recipe(tmp_path)
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=":0") as cl:
        addr = cl.scheduler_address
        res, took = _build(recipe, tmp_path / "ds", addr, timeout=45,
                           env=_env(LANDSAFE_DASK_TIMEOUT="2"))
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert f"waiting for Dask workers at {addr} (0 joined" in res.stdout
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr, res.stderr
    assert res.stderr.startswith(f"landsafe: error: --scheduler {addr}: no Dask worker joined "
                                 "within 2 s")
    assert took < 30
    assert not list((tmp_path / "ds").glob("samples/*/*"))


@pytest.mark.parametrize("how", ["option", "environment"])
def test_an_unreachable_scheduler_is_one_line_naming_it(tmp_path, how):
    recipe = write_recipe(tmp_path)
    addr = f"tcp://127.0.0.1:{_closed_port()}"
    if how == "option":
        res, took = _build(recipe, tmp_path / "ds", addr, "--dask-timeout", "2", "--quiet")
    else:
        res, took = _build(recipe, tmp_path / "ds", addr, "--quiet",
                           env=_env(LANDSAFE_DASK_TIMEOUT="2"))
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr, res.stderr
    assert res.stderr.startswith(f"landsafe: error: --scheduler {addr}: no Dask scheduler "
                                 "answered there within 2 s")
    assert took < 25


def test_workers_that_all_leave_end_the_build_with_the_finished_samples_kept(tmp_path):
    recipe = write_recipe(tmp_path, TINY_FAKE.replace(
        "altitudes_m = [9000.0, 2500.0, 400.0]", "altitudes_m = [9000.0, 5000.0, 2500.0, 400.0]"))
    out = tmp_path / "ds"
    env = _env(LANDSAFE_FAKE_DELAY_S="0.4", LANDSAFE_DASK_TIMEOUT="3")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=":0", env=env) as cl:
        cmd = [sys.executable, "-m", "landsafe.datasets.cli", "dataset", "build", str(recipe),
               "--out", str(out), "--scheduler", cl.scheduler_address, "--renderer", FAKE,
               "--shard-size", "1", "--quiet",
               "--report", str(tmp_path / "report.json")]
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        try:
            deadline = time.monotonic() + 90
            while time.monotonic() < deadline and not list(out.glob("samples/*/*/SHA256SUMS")):
                time.sleep(0.05)
            cl.scale(0)  # every worker leaves mid-build
            stdout, stderr = proc.communicate(timeout=60)
        finally:
            proc.kill()
    kept = sorted(p.parent.name for p in out.glob("samples/*/*/SHA256SUMS"))
    assert proc.returncode == 1, stderr
    assert 1 <= len(kept) < 16
    assert "Traceback" not in stderr
    assert (f"every Dask worker left {cl.scheduler_address} and none joined within 3 s: "
            f"{16 - len(kept)} sample(s) not rendered, {len(kept)} kept in {out}") in stderr
    manifest = [json.loads(x)["sample"] for x in (out / "manifest.jsonl").read_text().splitlines()]
    assert sorted(manifest) == kept
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["rendered"] == len(kept) and report["failed"] == 16 - len(kept)
