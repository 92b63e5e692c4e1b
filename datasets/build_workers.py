"""The process backends of a build: render shards inline, on a local pool or on Dask.

:func:`render_shard` is the unit of work of every backend: it renders the
samples of one shard with the build's renderer and commits them (or, for
Dask, returns their files as bytes for the client to commit). The runners
:func:`run_inline`, :func:`run_pool` and :func:`run_dask` hand each
per-sample result to the build's tracker (``tracker.add(result)``, see
:mod:`landsafe.datasets.build`), which drives the progress bar and the
failure rule.

A Dask worker renders as a local pool worker does
-------------------------------------------------
Two things made the same shard slower in a ``dask worker`` than in a local
pool process (measured on the 3 x 2-frame recipe of ``landsafe bench``):

* drjit threads. A pool worker renders on ``cores // workers`` drjit threads
  (:func:`render_threads`); a Dask worker process left drjit at one thread per
  core, so ``--nworkers 2`` on 2 cores ran 4 render threads on 2 cores.
* malloc. The Dask nanny starts its worker with ``MALLOC_TRIM_THRESHOLD_=65536``
  (``distributed.nanny.pre-spawn-environ``). Setting it switches off glibc's
  adaptive mmap threshold, so every numpy temporary over 128 KiB is a fresh
  ``mmap`` and is zero-faulted page by page: 8-10x the minor page faults of
  the same render (about 1.0e6 against 1.2e5 for 6 frames) and ~1 s more
  system time per 6 frames.

Each Dask task therefore first calls :func:`_setup_dask_worker` (once per
worker process and plan): it gives the process its share of its host's cores
(a worker's threads over all worker threads on that host, from the
scheduler's list when the build starts; ``LANDSAFE_RENDER_THREADS`` set in the
worker's environment wins, as for the pool) and sets glibc's mmap and trim
thresholds to the ceiling its adaptive rule reaches (32 and 64 MiB).
"""

from __future__ import annotations

import ctypes
import importlib
import multiprocessing as mp
import os
import platform
import queue as queue_mod
import signal
import sys
import threading
import time
import traceback
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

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

__all__ = ["DASK_TIMEOUT_S", "dask_timeout", "render_shard", "render_threads", "run_inline",
           "run_pool", "run_dask"]

# -- worker side ----------------------------------------------------------------

_STATE: dict = {"renderers": {}, "events": None, "parent": None, "dask_setup": None,
                "user_threads": None}

#: glibc's adaptive mmap threshold stops at 32 MiB on 64-bit (DEFAULT_MMAP_THRESHOLD_MAX);
#: it then trims the heap top above twice that.
_MMAP_THRESHOLD = 32 << 20
_TRIM_THRESHOLD = 64 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # mallopt parameters (malloc.h)
_PR_SET_PDEATHSIG = 1  # prctl option (linux/prctl.h)
#: Seconds between two looks at the driver where the kernel cannot signal its death.
_WATCH_S = 0.5


def render_threads(processes: int, cpus: int | None = None) -> int:
    """drjit threads of each of ``processes`` render processes sharing ``cpus`` cores."""
    return max(1, (cpus or os.cpu_count() or 1) // max(1, processes))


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


def _driver_alive() -> bool:
    """Whether the build driver that started this pool worker still runs (True off the pool)."""
    return _STATE["parent"] is None or os.getppid() == _STATE["parent"]


def _watch_driver() -> None:
    while True:
        time.sleep(_WATCH_S)
        if not _driver_alive():
            os._exit(1)


def _die_with_driver(driver: int) -> None:
    """Make this pool worker die with the build driver ``driver`` (its pid), however it dies.

    On Linux the kernel sends SIGKILL when the driver exits (``PR_SET_PDEATHSIG``);
    elsewhere a thread looks every :data:`_WATCH_S` seconds. The driver may have
    died before that was armed (a kill while this process was still importing: it
    was then adopted by init or a subreaper), so the parent is compared with the
    driver's pid, passed by the driver, once armed: ``os.getppid()`` read here would
    already be the adopter's and never change.
    """
    _STATE["parent"] = driver
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if not armed:
        threading.Thread(target=_watch_driver, name="landsafe-driver-watch", daemon=True).start()
    if not _driver_alive():
        os._exit(1)  # the driver died before the signal was armed


def _init_worker(events, threads: int, driver: int) -> None:
    _die_with_driver(driver)
    _STATE["events"] = events
    os.environ.setdefault("LANDSAFE_RENDER_THREADS", str(threads))


def _set_render_threads(threads: int) -> None:
    """Render on ``threads`` drjit threads unless the process's own environment says otherwise."""
    if _STATE["user_threads"] is None:  # first call: remember what the user set, if anything
        _STATE["user_threads"] = os.environ.get("LANDSAFE_RENDER_THREADS", "")
    if _STATE["user_threads"]:
        return
    os.environ["LANDSAFE_RENDER_THREADS"] = str(threads)  # read by MitsubaRenderer()
    dr = sys.modules.get("drjit")
    if dr is not None:  # a renderer built by an earlier build in this process
        dr.set_thread_count(threads)


def _adaptive_malloc() -> bool:
    """Undo the nanny's ``MALLOC_TRIM_THRESHOLD_`` (glibc only); True if it was undone."""
    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)
                    and libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))
    except (OSError, AttributeError):
        return False


def _setup_dask_worker(plan: dict) -> None:
    """Make this Dask worker process render as a local pool worker does (see the module doc).

    ``plan`` maps worker addresses to ``[threads of that worker, threads of all
    workers on its host]``; a worker missing from it (joined later) counts as
    alone on its host.
    """
    from distributed import get_worker

    worker = get_worker()
    key = (worker.address, tuple(sorted((a, tuple(v)) for a, v in plan.items())))
    if _STATE["dask_setup"] == key:
        return
    mine, host_total = plan.get(worker.address) or (worker.state.nthreads, worker.state.nthreads)
    _set_render_threads(max(1, (os.cpu_count() or 1) * int(mine) // max(1, int(host_total))))
    _adaptive_malloc()
    _STATE["dask_setup"] = key


def render_shard(tasks: list[dict], recipe_map: dict, renderer: str,
                 out: str | None, *, dask_plan: dict | None = None) -> list[dict]:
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
    dask_plan : dict, optional
        Set on Dask: each worker's share of its host's cores
        (:func:`_setup_dask_worker`), applied before the first sample.

    Returns
    -------
    list of dict
        One result per sample: ``sample``, ``ok``, ``seconds`` and either
        ``line`` (manifest record; plus ``files`` / ``terrain_files`` bytes
        when ``out`` is None) or ``error`` with the sample's ``seeds``.
    """
    if dask_plan is not None:
        _setup_dask_worker(dask_plan)
    results = []
    for td in tasks:
        if not _driver_alive():
            os._exit(1)  # the build process died (killed): stop instead of racing a rerun
        task = SampleTask.from_dict(td)
        t0 = time.perf_counter()
        res: dict = {"sample": task.sample_id, "path": task.path}
        try:
            data = _renderer(renderer, recipe_map).render(task)
            data.meta["renderer"] = renderer  # the card names what really rendered it
            files = encode_sample(data)
            if out is not None:
                if not _driver_alive():  # never commit outside the driver's lock
                    os._exit(1)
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

    The workers die with this process: each gets this process's pid and, on Linux,
    ``PR_SET_PDEATHSIG`` (SIGKILL when it dies), and looks again before every
    sample and every commit (:func:`_die_with_driver`), so a killed build leaves no
    worker rendering and committing outside its lock. The multiprocessing resource
    tracker exits by itself once the driver and the workers are gone.
    """
    ctx = mp.get_context("spawn")
    threads = render_threads(workers)
    pending_shards = list(shards)
    per_generation = max(1, workers * recycle)
    attempts: Counter = Counter()
    events = ctx.Queue()
    while pending_shards:
        generation = pending_shards[:per_generation]
        pending_shards = pending_shards[per_generation:]
        broken: list[list[SampleTask]] = []
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                 initializer=_init_worker,
                                 initargs=(events, threads, os.getpid())) as pool:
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


def _dask_plan(client) -> dict[str, list[int]]:
    """``{worker address: [its threads, all worker threads on its host]}`` now."""
    workers = client.scheduler_info(n_workers=-1).get("workers", {})
    per_host: Counter = Counter()
    for w in workers.values():
        per_host[w.get("host")] += int(w.get("nthreads", 1))
    return {addr: [int(w.get("nthreads", 1)), per_host[w.get("host")]]
            for addr, w in workers.items()}


def _dashboard(client) -> tuple[str | None, bool]:
    """The scheduler's dashboard link and whether it serves the dashboard (bokeh there)."""
    try:
        link = client.dashboard_link
    except (KeyError, AttributeError, ValueError):
        return None, False
    if not link:
        return None, False
    try:  # the scheduler serves HTTP either way; the bokeh app (/status) only with bokeh there
        live = client.run_on_scheduler(lambda dask_scheduler: bool(getattr(
            getattr(dask_scheduler, "http_application", None), "applications", ())))
    except Exception:  # noqa: BLE001 - cannot tell (e.g. the scheduler refuses pickled code)
        live = True
    return link, bool(live)


#: Seconds a Dask build waits for the scheduler to answer, for a first worker, and with
#: no worker left before it gives up (``--dask-timeout``; ``LANDSAFE_DASK_TIMEOUT``).
DASK_TIMEOUT_S = 60.0
DASK_TIMEOUT_ENV = "LANDSAFE_DASK_TIMEOUT"
#: Seconds between two looks at the scheduler's worker list.
_DASK_POLL_S = 0.25


def dask_timeout(seconds: float | None = None) -> float:
    """``seconds``, else ``$LANDSAFE_DASK_TIMEOUT``, else :data:`DASK_TIMEOUT_S`."""
    if seconds is None:
        text = os.environ.get(DASK_TIMEOUT_ENV, "").strip()
        if not text:
            return DASK_TIMEOUT_S
        try:
            seconds = float(text)
        except ValueError:
            seconds = float("nan")
        where = f"{DASK_TIMEOUT_ENV}={text!r}"
    else:
        where = f"dask_timeout = {seconds!r}"
    if not 0 < seconds <= 86400:  # False for NaN
        raise BuildError(f"{where}: expected seconds in (0, 86400]")
    return float(seconds)


def _dask_address(scheduler) -> str:
    return scheduler if isinstance(scheduler, str) else str(scheduler.scheduler.address)


def _root_cause(exc: BaseException) -> str:
    """The innermost OS error of ``exc``'s chain (``Connection refused``), else ``exc``."""
    why = str(exc)
    while exc is not None:
        if isinstance(exc, OSError) and exc.strerror:
            why = exc.strerror
        exc = exc.__cause__ or exc.__context__
    return why


def _connect(scheduler: str, timeout: float):
    """A Client of the scheduler at ``scheduler``; a BuildError naming it if none answers."""
    from distributed import Client

    try:
        return Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError) as exc:  # refused, unreachable, no answer in time
        raise BuildError(f"--scheduler {scheduler}: no Dask scheduler answered there within "
                         f"{timeout:g} s ({_root_cause(exc)}); check the address or pass a "
                         "longer --dask-timeout") from None
    except ValueError as exc:  # not an address distributed can parse
        raise BuildError(f"--scheduler {scheduler!r}: not a Dask scheduler address ({exc}); "
                         "expected tcp://HOST:PORT") from None


def _running_workers(client) -> int:
    """Workers the scheduler has now in the running state."""
    workers = client.scheduler_info(n_workers=-1).get("workers", {})
    return sum(1 for w in workers.values() if w.get("status", "running") == "running")


def _wait_for_workers(client, address: str, timeout: float, say) -> int:
    """Wait up to ``timeout`` s for a first worker (saying so); BuildError if none joins."""
    n = _running_workers(client)
    if n:
        return n
    say(f"waiting for Dask workers at {address} (0 joined; giving up after {timeout:g} s)")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        time.sleep(_DASK_POLL_S)
        n = _running_workers(client)
        if n:
            return n
    raise BuildError(f"--scheduler {address}: no Dask worker joined within {timeout:g} s; start "
                     f"some (dask worker {address} --nthreads 1) or pass a longer --dask-timeout")


def _failed(tasks, error: str) -> list[dict]:
    return [{"sample": t.sample_id, "path": t.path, "ok": False, "seeds": t.seeds(),
             "seconds": 0.0, "error": error} for t in tasks]


def run_dask(shards, recipe_map, renderer, out, tracker, *, scheduler,
             timeout: float | None = None) -> str | None:
    """Render ``shards`` on a Dask cluster and commit them here; return the dashboard link.

    Never waits forever: the scheduler must answer within ``timeout`` seconds and a
    first worker join within ``timeout`` more (a line says it is waiting); if every
    worker leaves mid-build and none joins within ``timeout``, the shards not rendered
    are reported failed (the finished samples are kept; a rerun resumes). ``timeout``
    None: :func:`dask_timeout` (``$LANDSAFE_DASK_TIMEOUT`` or 60 s).
    """
    from distributed import Client

    timeout = dask_timeout(timeout)
    address = _dask_address(scheduler)
    client = scheduler if isinstance(scheduler, Client) else _connect(scheduler, timeout)
    say = (lambda msg: None) if tracker.progress.disable else (
        lambda msg: tracker.progress.console.print(msg, highlight=False, soft_wrap=True))
    try:
        _wait_for_workers(client, address, timeout, say)
        link, live = _dashboard(client)
        if link:
            say(f"Dask dashboard: {link}" if live else
                "Dask dashboard: none (the scheduler serves none; it needs bokeh where it "
                "runs: pip install 'landsafe[cluster]')")
        plan = _dask_plan(client)
        futures = [client.submit(render_shard, [t.to_dict() for t in s], recipe_map, renderer,
                                 None, dask_plan=plan, pure=False, retries=1) for s in shards]
        by_key = {f.key: s for f, s in zip(futures, shards, strict=True)}
        pending = list(futures)
        alone_since = None  # when the scheduler was last seen with no worker
        next_look = time.monotonic() + 1.0
        while pending:
            done = [f for f in pending if f.done()]
            if not done:
                time.sleep(0.05)
                now = time.monotonic()
                if now < next_look:
                    continue
                next_look = now + 1.0
                if _running_workers(client):
                    alone_since = None
                    continue
                alone_since = alone_since or now
                if now - alone_since < timeout:
                    continue
                client.cancel(pending)
                lost = [t for f in pending for t in by_key[f.key]]
                if any(r["ok"] for r in tracker.results.values()):
                    kept = len(list((Path(out) / "samples").glob(f"*/*/{SUMS}")))
                    print(f"landsafe: every Dask worker left {address} and none joined within "
                          f"{timeout:g} s: {len(lost)} sample(s) not rendered, {kept} kept in "
                          f"{out}; rerun the same command to resume", file=sys.stderr, flush=True)
                for res in _failed(lost, f"no Dask worker at {address} for {timeout:g} s "
                                         "(every worker left)"):
                    tracker.add(res)
                break
            for fut in done:
                pending.remove(fut)
                try:
                    results = fut.result()
                except Exception as exc:
                    results = _failed(by_key[fut.key],
                                      f"dask task failed: {type(exc).__name__}: {exc}")
                for res in results:
                    if res["ok"]:
                        commit_terrain_files(out, res["line"]["terrain"],
                                             res.pop("terrain_files"))
                        commit_sample(out, res["path"], res.pop("files"))
                    tracker.add(res)
        return link if live else None
    finally:
        if not isinstance(scheduler, Client):
            client.close()
