"""The process backends of a build: render shards inline, on a local pool or on Dask.

:func:`render_shard` is the unit of work of every backend: it renders the
samples of one shard with the build's renderer and commits them (or, for
Dask, returns their files as bytes for the client to commit). The runners
:func:`run_inline`, :func:`run_pool` and :func:`run_dask` hand each
per-sample result to the build's tracker (``tracker.add(result)``, see
:mod:`landsafe.datasets.build`), which drives the progress bar and the
failure rule.
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import queue as queue_mod
import time
import traceback
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from landsafe.datasets.plan import SampleTask
from landsafe.datasets.recipe import recipe_from_mapping
from landsafe.datasets.writer import (
    SUMS,
    BuildError,
    commit_sample,
    commit_terrain_files,
    encode_sample,
    manifest_line,
    sha256_bytes,
)

__all__ = ["render_shard", "run_inline", "run_pool", "run_dask"]

# -- worker side ----------------------------------------------------------------

_STATE: dict = {"renderers": {}, "events": None, "parent": None}


def _load_renderer_class(spec: str):
    module, _, attr = spec.partition(":")
    if not attr:
        raise BuildError(f"renderer {spec!r}: expected 'module:attribute'")
    return getattr(importlib.import_module(module), attr)


def _renderer(spec: str, recipe_map: dict):
    recipe = recipe_from_mapping(recipe_map, check_deep=False)
    key = (spec, recipe.hash)
    cache = _STATE["renderers"]
    if key not in cache:
        cache.clear()  # one recipe at a time per process; drop the old one first
        cache[key] = _load_renderer_class(spec)(recipe)
    return cache[key]


def _init_worker(events, threads: int) -> None:
    _STATE["events"] = events
    _STATE["parent"] = os.getppid()
    os.environ.setdefault("LANDSAFE_RENDER_THREADS", str(threads))


def render_shard(tasks: list[dict], recipe_map: dict, renderer: str,
                 out: str | None) -> list[dict]:
    """Render a shard of samples; the unit of work of every backend.

    Parameters
    ----------
    tasks : list of dict
        :meth:`SampleTask.to_dict` of each sample.
    recipe_map : dict
        The recipe as a mapping.
    renderer : str
        ``module:attribute`` of the renderer class.
    out : str or None
        Dataset root to commit samples into; ``None`` returns the files as
        bytes instead (Dask: the client commits them).

    Returns
    -------
    list of dict
        One result per sample: ``sample``, ``ok``, ``seconds`` and either
        ``line`` (manifest record; plus ``files`` / ``terrain_files`` bytes
        when ``out`` is None) or ``error`` with the sample's ``seeds``.
    """
    results = []
    for td in tasks:
        if _STATE["parent"] is not None and os.getppid() != _STATE["parent"]:
            os._exit(1)  # the build process died (killed): stop instead of racing a rerun
        task = SampleTask.from_dict(td)
        t0 = time.perf_counter()
        res: dict = {"sample": task.sample_id, "path": task.path}
        try:
            data = _renderer(renderer, recipe_map).render(task)
            data.meta["renderer"] = renderer  # the card names what really rendered it
            files = encode_sample(data)
            if out is not None:
                commit_terrain_files(out, task.terrain_id, data.terrain_files)
                digest = commit_sample(out, task.path, files)
            else:
                digest = sha256_bytes(files[SUMS])
                res["files"] = files
                res["terrain_files"] = data.terrain_files
            res.update(ok=True, line=manifest_line(task, data.meta, digest))
        except Exception as exc:  # reported per sample; the build goes on
            res.update(ok=False, seeds=task.seeds(),
                       error=f"{type(exc).__name__}: {exc}",
                       traceback=traceback.format_exc(limit=8))
        res["seconds"] = time.perf_counter() - t0
        res["finished_at"] = time.time()
        res["pid"] = os.getpid()
        events = _STATE["events"]
        if events is not None:
            events.put({k: v for k, v in res.items() if k not in ("files", "terrain_files")})
        results.append(res)
    return results


# -- driver side: the backends ----------------------------------------------------

def run_inline(shards, recipe_map, renderer, out, tracker):
    for shard in shards:
        for res in render_shard([t.to_dict() for t in shard], recipe_map, renderer, str(out)):
            tracker.add(res)


def _drain(events, tracker) -> None:
    while True:
        try:
            tracker.add(events.get_nowait())
        except queue_mod.Empty:
            return


def run_pool(shards, recipe_map, renderer, out, tracker, *, workers: int, recycle: int):
    """Render ``shards`` on ``workers`` spawned processes, recycled every ``recycle`` shards.

    Workers are recycled by generations: one executor renders at most
    ``workers * recycle`` shards, then shuts down (its processes exit, taking
    Mitsuba's grown JIT state with them) and a fresh one takes the next
    generation. ``ProcessPoolExecutor(max_tasks_per_child=...)`` is not used:
    on CPython 3.11-3.13 it stops replacing retired workers and deadlocks
    (CPython gh-115634). A shard whose worker died is retried once.
    """
    ctx = mp.get_context("spawn")
    threads = max(1, (os.cpu_count() or 1) // workers)
    pending_shards = list(shards)
    per_generation = max(1, workers * recycle)
    attempts: Counter = Counter()
    events = ctx.Queue()
    while pending_shards:
        generation = pending_shards[:per_generation]
        pending_shards = pending_shards[per_generation:]
        broken: list[list[SampleTask]] = []
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                 initializer=_init_worker, initargs=(events, threads)) as pool:
            futures = {pool.submit(render_shard, [t.to_dict() for t in s], recipe_map,
                                   renderer, str(out)): s for s in generation}
            try:
                while futures:
                    done, _ = wait(list(futures), timeout=0.2, return_when=FIRST_COMPLETED)
                    _drain(events, tracker)
                    for fut in done:
                        shard = futures.pop(fut)
                        try:
                            for res in fut.result():
                                tracker.add(res)
                        except BrokenProcessPool:
                            broken.append(shard)
            except BaseException:
                for fut in futures:
                    fut.cancel()
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.kill()
                raise
        _drain(events, tracker)
        retry = []
        for shard in broken:
            left = [t for t in shard if t.sample_id not in tracker.results]
            attempts[shard[0].sample_id] += 1
            if not left:
                continue
            if attempts[shard[0].sample_id] < 2:
                retry.append(left)
            else:
                for t in left:
                    tracker.add({"sample": t.sample_id, "path": t.path, "ok": False,
                                 "seeds": t.seeds(), "seconds": 0.0,
                                 "error": "worker process died (twice) rendering this shard"})
        pending_shards = retry + pending_shards


def run_dask(shards, recipe_map, renderer, out, tracker, *, scheduler):
    from distributed import Client, as_completed

    client = scheduler if isinstance(scheduler, Client) else Client(scheduler, timeout=30)
    try:
        futures = [client.submit(render_shard, [t.to_dict() for t in s], recipe_map, renderer,
                                 None, pure=False, retries=1) for s in shards]
        by_key = {f.key: s for f, s in zip(futures, shards, strict=True)}
        for fut in as_completed(futures):
            try:
                results = fut.result()
            except Exception as exc:
                results = [{"sample": t.sample_id, "path": t.path, "ok": False,
                            "seeds": t.seeds(), "seconds": 0.0,
                            "error": f"dask task failed: {type(exc).__name__}: {exc}"}
                           for t in by_key[fut.key]]
            for res in results:
                if res["ok"]:
                    commit_terrain_files(out, res["line"]["terrain"], res.pop("terrain_files"))
                    commit_sample(out, res["path"], res.pop("files"))
                tracker.add(res)
    finally:
        if not isinstance(scheduler, Client):
            client.close()
