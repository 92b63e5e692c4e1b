"""Dataset build throughput (``make bench``): local workers, and Dask against local.

``build_throughput``
--------------------

Each benchmark builds the same small recipe (:data:`BENCH_RECIPE`: real
terrains, real Mitsuba rendering at reduced image sizes) into a fresh
temporary folder with 1 and then 2 local worker processes, in one run, and
reports

* ``fpm_1``, ``fpm_2``: wall-clock frames per minute of the whole build
  (process start, Mitsuba import and JIT warm-up included);
* ``steady_fpm_1``, ``steady_fpm_2``: frames per minute after each worker's
  first frame (warm-up excluded), from the samples' completion times;
* ``efficiency`` = ``fpm_2 / (2 fpm_1)`` and ``steady_efficiency`` likewise
  (target >= 0.8 on 2 cores).

drjit is pinned to one thread per worker (``LANDSAFE_RENDER_THREADS=1``) in
both runs, so the ratio measures process parallelism; a real build gives
each worker ``cores / workers`` threads, so a 1-worker build is faster than
``fpm_1`` here. On a machine shared with other work the ratio drops with the
cores the others take (``load_average`` is recorded).

``dask_vs_local``
-----------------
Builds :data:`DASK_RECIPE` (3 terrains x 2 frames, 128² camera: the recipe of
the field trial's comparison) with ``N`` local worker processes, then through
a real cluster started for it on this machine (``python -m dask scheduler``
and ``python -m dask worker --nworkers N --nthreads 1`` as subprocesses, as the
README tells a user to start them: profiler off, :data:`WORKER_ENV`), ``repeats``
times each, alternating, and reports the median
frames per minute of each (``fpm_local_N``, ``fpm_dask_N``; whole builds, from
``landsafe dataset build``'s point of view: client connection, worker warm-up
and committing included, cluster start excluded), their ratio
``ratio_N = fpm_dask_N / fpm_local_N`` (target >= 0.9) and whether the two
backends wrote the same bytes. Each Dask build gets a fresh cluster, so both
backends start from cold render processes. The render thread setting is left
as a build leaves it (each process its share of the cores), which is what the
ratio checks. The cluster is stopped (its process groups terminated, then
killed) also when a build fails.

``resource_estimate``
---------------------
Renders each frame of :data:`RESOURCE_RECIPE` (the probe's tiny recipe: one
frame per tier) in a fresh process (:func:`frame_peak`) and reports, per frame,
the measured peak RSS (``ru_maxrss``) beside the estimate of
:mod:`landsafe.datasets.resources`, twice: with the mesh vertex budget (what a
build checks, an upper bound) and with the vertices the frame really meshed
(the model's calibration), and the files' bytes beside the disk estimate.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from landsafe.datasets.build import build
from landsafe.datasets.recipe import recipe_from_mapping
from landsafe.datasets.renderer import DEFAULT_RENDERER

__all__ = ["BENCHMARKS", "BENCH_RECIPE", "DASK_RECIPE", "RESOURCE_RECIPE", "dask_cluster",
           "dask_vs_local", "frame_peak", "resource_estimate", "throughput"]

#: 4 terrains x 4 frames (tiers 1, 2, 3, 3), small images.
BENCH_RECIPE = {
    "name": "bench",
    "seed": 5,
    "splits": {"train": 2, "val": 1, "test": 1},
    "terrain": {"spec": {"extent_m": 4000.0, "rocks": {"field_size_m": 120.0}}},
    "descent": {"per_terrain": 1, "altitudes_m": [9000.0, 3000.0, 600.0, 200.0]},
    "rig": {"camera": {"shape": [128, 128]}},
    "grid": {"cells": 16},
}


def throughput(*, recipe: dict | None = None, renderer: str = DEFAULT_RENDERER,
               workers=(1, 2)) -> dict:
    """Build ``recipe`` once per worker count; frames/min and parallel efficiency."""
    r = recipe_from_mapping(recipe or BENCH_RECIPE)
    out: dict = {"frames": None, "cpu_count": os.cpu_count(), "target_efficiency": 0.8,
                 "load_average_1min": os.getloadavg()[0]}
    old = os.environ.get("LANDSAFE_RENDER_THREADS")
    os.environ["LANDSAFE_RENDER_THREADS"] = "1"
    with tempfile.TemporaryDirectory(prefix="landsafe-bench-") as tmp:
        try:
            _run(r, Path(tmp), renderer, workers, out)
        finally:
            if old is None:
                os.environ.pop("LANDSAFE_RENDER_THREADS", None)
            else:
                os.environ["LANDSAFE_RENDER_THREADS"] = old
    if 1 in workers and 2 in workers:
        out["efficiency"] = out["fpm_2"] / (2.0 * out["fpm_1"])
        out["steady_efficiency"] = out["steady_fpm_2"] / (2.0 * out["steady_fpm_1"])
    return out


def _run(r, tmp: Path, renderer: str, workers, out: dict) -> None:
    for n in workers:
        rep = build(r, tmp / f"w{n}", workers=n, renderer=renderer,
                    show_progress=False, card=False, shard_size=4)
        if rep.failed:
            raise RuntimeError(f"bench build failed: {rep.failed[0]['error']}")
        out["frames"] = rep.rendered
        out[f"seconds_{n}"] = rep.seconds
        out[f"fpm_{n}"] = rep.frames_per_minute
        out[f"steady_fpm_{n}"] = rep.steady_frames_per_minute(n)


#: 3 terrains x 2 frames (tiers 2 and 3), 128² camera: the field trial's Dask comparison.
DASK_RECIPE = {
    "name": "dask-bench",
    "seed": 11,
    "splits": {"train": 1, "val": 1, "test": 1},
    "terrain": {"spec": {"extent_m": 4000.0, "rocks": {"field_size_m": 120.0}}},
    "descent": {"per_terrain": 1, "altitudes_m": [2500.0, 400.0]},
    "rig": {"camera": {"shape": [128, 128]}},
    "grid": {"cells": 16},
}


def _stop(proc: subprocess.Popen, timeout: float = 20.0) -> None:
    """Terminate ``proc``'s own process group (it was started in a new session), then kill it."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        pass
    try:  # the group: nannies and worker processes left behind
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait()


#: How the README says to start render workers: Dask's statistical profiler off (it samples
#: every worker thread's stack every 10 ms; measured here at ~2 % of a core per rendering worker).
WORKER_ENV = {"DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"}


@contextmanager
def dask_cluster(workers: int, folder: Path, *, threads: int = 1, timeout: float = 90.0):
    """A real Dask scheduler and ``dask worker --nworkers workers`` on this machine.

    The workers are started as the README recommends for rendering (:data:`WORKER_ENV`).

    Yields the scheduler address once every worker has joined; stops both on exit.
    Logs go to ``folder/scheduler.log`` and ``folder/workers.log``.
    """
    from distributed import Client

    folder.mkdir(parents=True, exist_ok=True)
    sched_file = folder / "scheduler.json"
    py = [sys.executable, "-m", "dask"]
    procs: list[subprocess.Popen] = []
    try:
        with open(folder / "scheduler.log", "wb") as log:
            procs.append(subprocess.Popen(
                [*py, "scheduler", "--host", "127.0.0.1", "--port", "0",
                 "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sched_file)],
                stdout=log, stderr=subprocess.STDOUT, start_new_session=True, cwd=folder))
        t0 = time.monotonic()
        while not sched_file.exists():
            if procs[0].poll() is not None or time.monotonic() - t0 > timeout:
                raise RuntimeError(f"dask scheduler did not start (see {folder / 'scheduler.log'})")
            time.sleep(0.1)
        time.sleep(0.2)  # the file is written whole, but give the reader a clean copy
        address = json.loads(sched_file.read_text())["address"]
        with open(folder / "workers.log", "wb") as log:
            procs.append(subprocess.Popen(
                [*py, "worker", address, "--nworkers", str(workers), "--nthreads", str(threads),
                 "--local-directory", str(folder / "workers")],
                stdout=log, stderr=subprocess.STDOUT, start_new_session=True, cwd=folder,
                env={**os.environ, **WORKER_ENV}))
        with Client(address, timeout=timeout) as client:
            client.wait_for_workers(workers, timeout=timeout)
        yield address
    finally:
        for proc in reversed(procs):
            _stop(proc)


def _tree_digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.name.startswith("."):
            h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def dask_vs_local(*, recipe: dict | None = None, renderer: str = DEFAULT_RENDERER,
                  workers=None, repeats: int = 3) -> dict:
    """Frames per minute of the same build locally and on a real Dask cluster, and the ratio.

    ``workers``: worker counts to compare (default 1 and, on 2+ cores, 2); for
    each, ``N`` local processes against ``N`` Dask worker processes of one thread.
    """
    try:
        import distributed  # noqa: F401
    except ImportError:
        return {"skipped": "distributed is not installed (pip install 'landsafe[cluster]')"}
    r = recipe_from_mapping(recipe or DASK_RECIPE)
    cpus = os.cpu_count() or 1
    workers = tuple(workers or ((1, 2) if cpus >= 2 else (1,)))
    out: dict = {"frames": None, "cpu_count": cpus, "repeats": repeats, "target_ratio": 0.9,
                 "workers": list(workers), "load_average_1min_start": os.getloadavg()[0],
                 "identical": True, "runs": []}
    with tempfile.TemporaryDirectory(prefix="landsafe-dask-bench-") as tmp:
        tmp = Path(tmp)
        for n in workers:
            fpm: dict[str, list[float]] = {"local": [], "dask": []}
            for i in range(repeats):
                for backend in ("local", "dask"):
                    dest = tmp / f"{backend}-{n}-{i}"
                    load = os.getloadavg()[0]
                    if backend == "local":
                        rep = build(r, dest, workers=n, renderer=renderer, show_progress=False,
                                    card=False, shard_size=2)
                    else:
                        with dask_cluster(n, tmp / f"cluster-{n}-{i}") as address:
                            rep = build(r, dest, scheduler=address, renderer=renderer,
                                        show_progress=False, card=False, shard_size=2)
                    if rep.failed:
                        raise RuntimeError(f"bench build failed: {rep.failed[0]['error']}")
                    out["frames"] = rep.rendered
                    fpm[backend].append(rep.frames_per_minute)
                    out["runs"].append({"workers": n, "backend": backend, "seconds": rep.seconds,
                                        "fpm": rep.frames_per_minute, "load_average_1min": load})
                digests = {_tree_digest(tmp / f"{b}-{n}-{i}") for b in ("local", "dask")}
                out["identical"] = out["identical"] and len(digests) == 1
            out[f"fpm_local_{n}"] = statistics.median(fpm["local"])
            out[f"fpm_dask_{n}"] = statistics.median(fpm["dask"])
            out[f"ratio_{n}"] = out[f"fpm_dask_{n}"] / out[f"fpm_local_{n}"]
    out["load_average_1min_end"] = os.getloadavg()[0]
    return out


#: The probe's tiny recipe (64^2 camera, 32^2 lidar, a cheap radar), one terrain: a frame
#: per tier.
RESOURCE_RECIPE = {
    "name": "resources", "seed": 7, "splits": {"train": 1, "val": 0, "test": 0},
    "terrain": {"spec": {"extent_m": 3000.0, "rocks": {"field_size_m": 100.0}}},
    "descent": {"per_terrain": 1, "altitudes_m": [9000.0, 2500.0, 400.0]},
    "rig": {"camera": {"shape": [64, 64], "spp": 1}, "lidar": {"shape": [32, 32]},
            "radar": {"subrays": 8, "n_bins": 64}},
    "grid": {"cells": 16},
}

_FRAME_PEAK = r"""
import json, resource, sys
from landsafe.datasets.plan import plan_samples


def peak_rss():
    # VmHWM: this process's own peak. ru_maxrss is not: Linux keeps it across exec, so a
    # child started by vfork/exec from a large parent (a test process) reports the parent's.
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

from landsafe.datasets.recipe import recipe_from_mapping
from landsafe.datasets.renderer import MitsubaRenderer
from landsafe.datasets.writer import encode_sample
recipe = recipe_from_mapping(json.loads(sys.argv[1]))
task = plan_samples(recipe)[int(sys.argv[2])]
data = MitsubaRenderer(recipe).render(task)
files = encode_sample(data)
print(json.dumps({
    "peak_rss": peak_rss(),
    "vertices": data.meta["truth"]["render"]["vertices"], "active": data.meta["active"],
    "layer_bytes": sum(a.nbytes for c in data.layers.values() for a in c.values()),
    "disk": sum(len(b) for b in files.values())}))
"""


def frame_peak(recipe: dict, index: int, *, timeout: float = 600.0) -> dict:
    """Render sample ``index`` of ``recipe`` in a fresh process: its peak RSS (bytes), mesh
    vertices, active sensors, in-memory layer bytes and file bytes."""
    res = subprocess.run([sys.executable, "-c", _FRAME_PEAK, json.dumps(recipe), str(index)],
                         capture_output=True, text=True, timeout=timeout, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def resource_estimate(*, recipe: dict | None = None) -> dict:
    """Measured peak memory and file bytes of each frame of ``recipe`` against the estimate."""
    from landsafe.datasets.plan import plan_samples
    from landsafe.datasets.recipe import sensor_rig
    from landsafe.datasets.resources import estimate_recipe, frame_estimate

    mapping = recipe or RESOURCE_RECIPE
    r = recipe_from_mapping(mapping)
    est = estimate_recipe(r)
    out: dict = {"frames": []}
    for i, task in enumerate(plan_samples(r)):
        got = frame_peak(mapping, i)
        budget = next(f for f in est.frames if set(f.active) == set(got["active"]))
        meshed = frame_estimate(sensor_rig(r), budget.active, cells=r.grid.cells,
                                vertex_budget=got["vertices"], rocks=est.rocks,
                                z_depth=r.output.z_depth)
        out["frames"].append({
            "sample": task.sample_id, "tier": task.tier, "vertices": got["vertices"],
            "peak_rss_mib": got["peak_rss"] / 2**20,
            "estimate_mib": budget.memory / 2**20,
            "estimate_at_vertices_mib": meshed.memory / 2**20,
            "ratio": budget.memory / got["peak_rss"],
            "ratio_at_vertices": meshed.memory / got["peak_rss"],
            "disk": got["disk"], "disk_estimate": budget.disk,
            "disk_ratio": got["disk"] / budget.disk})
    return out


BENCHMARKS = {"build_throughput": throughput, "dask_vs_local": dask_vs_local,
              "resource_estimate": resource_estimate}
