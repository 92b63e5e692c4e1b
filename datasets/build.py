"""Build a dataset: plan, render shards on workers, commit samples, write the index.

Backends (:mod:`landsafe.datasets.build_workers`)
-------------------------------------------------
``workers=0``
    Render in this process (debugging, tests).
``workers=N``
    A pool of N worker processes (``spawn`` context: Mitsuba/drjit threads do
    not survive a fork). Each worker builds its renderer once and keeps the
    Mitsuba JIT warm over many shards; it is replaced after ``recycle`` shards
    because drjit's JIT state grows (DESIGN.md, upstream issue #1533).
``scheduler="tcp://HOST:PORT"``
    A Dask distributed cluster; each task renders one shard and returns the
    sample files as bytes, which this process commits, so the workers need no
    shared file system. Each worker process renders on its share of its host's
    cores, as a pool worker does (:mod:`~landsafe.datasets.build_workers`); the
    dashboard link is printed when the build starts. Recycle Dask workers with
    ``dask worker --lifetime``.

Whatever the backend, a sample's files depend only on the recipe and its
seeds, so every backend and worker count writes the same bytes.

Resuming
--------
Samples are committed atomically (:func:`~landsafe.datasets.writer.commit_sample`).
A build first verifies the sample folders already present against their
``SHA256SUMS`` and renders only the missing or corrupt ones. ``manifest.jsonl``
and ``README.md`` are rewritten at the end from what is on disk.
A Ctrl-C says how many samples were kept; the summary says when a build
resumed or left samples missing. ``.build.lock`` (empty, never removed: see
``_Lock``) keeps two builds out of one folder.

The output folder
-----------------
A build writes only into a folder that is its own (:func:`_check_out`): one that
does not exist, an empty one, or a landsafe dataset: a folder holding the
marker file ``.landsafe-dataset`` (the first file a build writes; one line, the
recipe hash) or, built before the marker existed, ``recipe.toml`` with
``manifest.jsonl`` or ``samples/``. Any other folder is refused, naming what is
in it, and nothing in it is touched (its ``README.md``, ``manifest.jsonl`` and
``.partial/`` stay as they were). A dataset of another recipe (marker or
``recipe.toml`` of another hash) is refused too. Below the folder no symbolic
link is followed (:mod:`landsafe.terrain.paths`): a link at ``.build.lock``,
``.partial``, ``terrains/<id>``, ``samples/<split>``, a sample folder or a root
file is an error naming it, before anything is rendered.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from landsafe.datasets.build_workers import run_dask, run_inline, run_pool
from landsafe.datasets.card import write_card
from landsafe.datasets.plan import SampleTask, plan_samples, shard_tasks
from landsafe.datasets.recipe import Recipe, load_recipe
from landsafe.datasets.renderer import DEFAULT_RENDERER
from landsafe.datasets.resources import check_build, plan_line
from landsafe.datasets.writer import (
    MANIFEST,
    PARTIAL,
    SUMS,
    BuildError,
    manifest_line,
    sha256_file,
    verify_sample_dir,
)
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.fileio import atomic_write_text
from landsafe.terrain.paths import check_no_symlinks, open_nofollow, safe_file

__all__ = ["BuildReport", "build"]

LOCK = ".build.lock"
#: Marker of a landsafe dataset folder, written first by a build: the recipe hash.
MARKER = ".landsafe-dataset"


# -- driver side ----------------------------------------------------------------

@dataclass
class BuildReport:
    """What a build did."""

    out: Path
    planned: int
    skipped: int = 0
    rendered: int = 0
    failed: list[dict] = field(default_factory=list)
    seconds: float = 0.0
    render_seconds: list[float] = field(default_factory=list)
    finished_at: list[float] = field(default_factory=list)
    tiers: dict = field(default_factory=dict)
    splits: dict = field(default_factory=dict)
    backend: str = ""
    dashboard: str = ""

    @property
    def frames_per_minute(self) -> float:
        return 60.0 * self.rendered / self.seconds if self.seconds > 0 else 0.0

    def steady_frames_per_minute(self, warm: int) -> float:
        """Frames per minute after the first ``warm`` samples finished (JIT warm-up excluded)."""
        t = sorted(self.finished_at)
        if len(t) <= warm or t[-1] <= t[warm - 1 if warm else 0]:
            return float("nan")
        start = t[warm - 1] if warm else t[0]
        return 60.0 * (len(t) - max(warm, 1)) / (t[-1] - start)

    @property
    def complete(self) -> int:
        return self.skipped + self.rendered

    def to_dict(self) -> dict:
        return {
            "out": str(self.out), "planned": self.planned, "skipped": self.skipped,
            "rendered": self.rendered, "failed": len(self.failed), "seconds": self.seconds,
            "frames_per_minute": self.frames_per_minute, "tiers": self.tiers,
            "splits": self.splits, "backend": self.backend,
            **({"dashboard": self.dashboard} if self.dashboard else {}),
        }


class _Lock:
    """Exclusive ``flock`` on ``<out>/.build.lock``: one build per folder at a time.

    The lock file is never unlinked. Unlinking it after unlocking lets a second
    builder that already opened the path lock the old, unlinked inode while a
    third creates a new file at the path and locks that: two builds at once.
    Unlinking while still holding the lock has the same hole (the second
    builder opened the old inode before the unlink and gets its lock right
    after the release), and closing it needs a stat-and-retry loop after every
    lock. A file that stays is simpler and correct: every builder opens and
    locks the same inode. It is empty; builds of one recipe leave the same one.
    """

    def __init__(self, path: Path):
        self.path = path

    def __enter__(self):
        # O_NOFOLLOW: a link planted at the lock's name is refused, not created through
        fd = open_nofollow(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
        self.fh = os.fdopen(fd, "a")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.fh.close()
            raise BuildError(f"{self.path.parent}: another build is writing this folder") from None
        return self

    def __exit__(self, *exc):
        fcntl.flock(self.fh, fcntl.LOCK_UN)
        self.fh.close()  # the file stays: see the class docstring
        return False


def _existing_line(out: Path, task: SampleTask, recipe_hash: str) -> dict | None:
    """Manifest line of an already committed, sound sample of this recipe, else None."""
    folder = out / task.path
    if not (folder / SUMS).exists():
        return None
    if verify_sample_dir(folder):
        return None
    try:
        meta = json.loads((folder / "meta.json").read_text("utf-8"))
    except (OSError, ValueError):
        return None
    if meta.get("recipe_hash") != recipe_hash or meta.get("sample") != task.sample_id:
        return None
    return manifest_line(task, meta, sha256_file(folder / SUMS))


def _check_out(out: Path) -> None:
    """Refuse ``out`` unless a build may write into it (module docstring, "The output folder").

    Accepted: absent; empty (or holding only ``.build.lock``: a build killed at its
    first step); holding :data:`MARKER`; or a dataset built before the marker
    (``recipe.toml`` with ``manifest.jsonl`` or ``samples/``). Whose recipe it holds
    is :func:`_prepare_root`'s check. Reads only: nothing is written into a
    refused folder.
    """
    if not os.path.lexists(out):
        return
    if not out.is_dir():
        raise BuildError(f"{out}: exists and is not a folder: choose another --out")
    names = sorted(p.name for p in out.iterdir())
    if not names or names == [LOCK] or MARKER in names:
        return
    if "recipe.toml" in names and ("manifest.jsonl" in names or "samples" in names):
        return  # built by a landsafe from before the marker: resumed, and marked now
    shown = ", ".join(names[:6]) + (f" and {len(names) - 6} more" if len(names) > 6 else "")
    raise BuildError(f"{out}: not empty and not a landsafe dataset (holds {shown}; no "
                     f"{MARKER}): refusing to write into it or clean it; choose a new or "
                     "empty --out")


def _marker_hash(out: Path) -> str | None:
    """The recipe hash the folder's marker holds (None without a marker)."""
    path = check_no_symlinks(out, MARKER)
    if not path.exists():
        return None
    try:
        return path.read_text("utf-8").strip() or "empty"
    except (OSError, UnicodeDecodeError):
        return "unreadable"


def _prepare_root(out: Path, recipe: Recipe) -> None:
    """Under the lock: check the folder holds this recipe's dataset (or none), then write
    the marker and ``recipe.toml`` and drop the leftovers of a killed build."""
    _check_out(out)
    rec = safe_file(out, "recipe.toml")
    text = recipe.to_toml()
    held = [h for h in (_marker_hash(out),) if h is not None]
    if rec.exists() and rec.read_text("utf-8") != text:
        try:
            held.append(load_recipe(rec).hash)
        except LandsafeError:
            held.append("unreadable")
    old = next((h for h in held if h != recipe.hash), None)
    if old is not None:
        raise BuildError(
            f"{out} holds a dataset of another recipe (hash {old[:12]}, this one "
            f"{recipe.hash[:12]}{', with the --set overrides' if recipe.overrides else ''}"
            "): choose another --out or delete it")
    atomic_write_text(safe_file(out, MARKER), recipe.hash + "\n")
    atomic_write_text(rec, text)
    _remove_partial(out)  # leftovers of a killed build


def _remove_partial(out: Path) -> None:
    """Delete ``out/.partial`` (refusing a link there: rmtree would skip it silently)."""
    shutil.rmtree(check_no_symlinks(out, PARTIAL), ignore_errors=True)


def _check_targets(out: Path, tasks: list[SampleTask]) -> None:
    """Before any work: no link below ``out`` where the build will read or write."""
    for rel in sorted({f"terrains/{t.terrain_id}/catalogue.json" for t in tasks}
                      | {t.path for t in tasks}
                      | {MARKER, "recipe.toml", PARTIAL, MANIFEST, "README.md"}):
        check_no_symlinks(out, rel)


def _progress(enabled: bool, total: int, done: int):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        ProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from rich.text import Text

    class FramesPerMinute(ProgressColumn):
        def render(self, task):
            elapsed = task.elapsed or 0.0
            rendered = task.completed - done
            rate = 60.0 * rendered / elapsed if elapsed > 0 and rendered > 0 else 0.0
            return Text(f"{rate:6.1f} frames/min")

    progress = Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        FramesPerMinute(), TextColumn("{task.fields[failed]} failed"),
        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
        disable=not enabled, transient=False,
    )
    return progress


class _Tracker:
    """Collects per-sample results, drives the progress bar, enforces the failure rule."""

    def __init__(self, progress, task_id, n_todo: int, abort_after: int):
        self.progress, self.task_id = progress, task_id
        self.results: dict[str, dict] = {}
        self.n_todo = n_todo
        self.abort_after = abort_after

    def add(self, res: dict) -> None:
        if res["sample"] in self.results:
            return
        self.results[res["sample"]] = res
        failed = sum(not r["ok"] for r in self.results.values())
        self.progress.update(self.task_id, advance=1, failed=failed)
        if not res["ok"]:
            self.progress.console.print(
                f"[red]failed[/red] {res['sample']} (frame seed {res['seeds']['frame']['seed']}): "
                f"{res['error']}")
        if failed >= self.abort_after and failed == len(self.results):
            first = next(iter(self.results.values()))
            raise BuildError(
                f"every sample failed ({failed} of {failed}); first: {first['sample']} "
                f"(frame seed {first['seeds']['frame']['seed']}): {first['error']}\n"
                f"{first.get('traceback', '')}".rstrip())


def _render_todo(progress, recipe, tasks, todo, shards, recipe_map, renderer, out,
                 report, *, workers, scheduler, recycle, dask_timeout=None) -> _Tracker:
    """Render the missing samples with the chosen backend; the tracker holds the results."""
    with progress:
        tid = progress.add_task(f"dataset {recipe.name}", total=len(tasks),
                                completed=report.skipped, failed=0)
        tracker = _Tracker(progress, tid, len(todo),
                           abort_after=min(len(todo), max(3, 2 * max(workers, 1))))
        if not todo:
            return tracker
        if scheduler is not None:
            report.dashboard = run_dask(shards, recipe_map, renderer, out, tracker,
                                        scheduler=scheduler, timeout=dask_timeout) or ""
        elif workers <= 0:
            run_inline(shards, recipe_map, renderer, out, tracker)
        else:
            run_pool(shards, recipe_map, renderer, out, tracker,
                      workers=min(workers, len(shards)), recycle=recycle)
            tracker.progress.refresh()
    return tracker


def build(recipe: Recipe, out: str | Path, *, workers: int = 2, scheduler=None,
          renderer: str = DEFAULT_RENDERER, shard_size: int = 8, recycle: int = 16,
          show_progress: bool = True, card: bool = True,
          dask_timeout: float | None = None, check_resources: bool = True,
          on_plan: Callable[[list[SampleTask]], None] | None = None) -> BuildReport:
    """Render every missing sample of ``recipe`` into ``out``; write manifest and card.

    Parameters
    ----------
    recipe : Recipe
        The validated recipe.
    out : str or Path
        Dataset root folder (created; resumed if it holds this recipe).
    workers : int, keyword-only
        Local worker processes; 0 renders in this process.
    scheduler : str or distributed.Client, optional
        ``tcp://HOST:PORT`` of a Dask scheduler (or a Client): use Dask instead.
    renderer : str
        ``module:attribute`` of the renderer class (default: Mitsuba).
    shard_size : int
        Frames per task (frames of one descent).
    recycle : int
        Shards a local worker renders before it is replaced.
    show_progress : bool
        Draw the rich progress bar and the summary.
    dask_timeout : float, optional
        Seconds a Dask build waits for the scheduler to answer, for a first worker,
        and with every worker gone, before it gives up (a line says it waits);
        default ``$LANDSAFE_DASK_TIMEOUT`` or 60.
    check_resources : bool
        Before any work, estimate the memory and disk the build needs
        (:mod:`landsafe.datasets.resources`) and refuse it beyond what the machine
        has (False: ``--ignore-resources``). A plan of more than
        :data:`~landsafe.datasets.resources.MAX_PLANNED_SAMPLES` samples is refused
        either way.

    Returns
    -------
    BuildReport

    Raises
    ------
    BuildError
        If every sample fails, or the folder holds another recipe's dataset.
    ResourceError
        If the build needs more memory or disk than the machine has, or plans too many
        samples.
    """
    out = Path(out)
    t_start = time.perf_counter()
    estimate = check_build(recipe, out, workers=workers, scheduler=scheduler,
                           shard_size=shard_size, ignore=not check_resources,
                           modelled=renderer == DEFAULT_RENDERER)
    recipe_map = recipe.to_mapping()
    tasks = plan_samples(recipe)
    if on_plan is not None:
        on_plan(tasks)
    _check_out(out)  # before the lock file is made in it
    out.mkdir(parents=True, exist_ok=True)
    report = BuildReport(out=out, planned=len(tasks))
    with _Lock(out / LOCK):
        _check_targets(out, tasks)  # reads only: a refused folder is left as it was
        _prepare_root(out, recipe)
        lines: dict[str, dict] = {}
        todo: list[SampleTask] = []
        for t in tasks:
            line = _existing_line(out, t, recipe.hash)
            if line is None:
                todo.append(t)
            else:
                lines[t.sample_id] = line
        report.skipped = len(lines)
        shards = shard_tasks(todo, shard_size=shard_size)
        if scheduler is not None:
            report.backend = f"dask {scheduler if isinstance(scheduler, str) else 'client'}"
        elif workers <= 0:
            report.backend = "inline"
        else:
            report.backend = f"{min(workers, max(1, len(shards)))} local worker process(es)"
        progress = _progress(show_progress, len(tasks), report.skipped)
        if show_progress and renderer == DEFAULT_RENDERER:
            progress.console.print(plan_line(estimate, workers=workers, scheduler=scheduler,
                                             shard_size=shard_size),
                                   highlight=False, soft_wrap=True)
        try:
            tracker = _render_todo(progress, recipe, tasks, todo, shards, recipe_map, renderer, out,
                         report, workers=workers, scheduler=scheduler, recycle=recycle,
                         dask_timeout=dask_timeout)
        except KeyboardInterrupt:
            # committed samples survive (atomic renames); the rerun verifies and skips them
            kept = len(list((out / "samples").glob(f"*/*/{SUMS}")))
            print(f"interrupted: {kept} of {len(tasks)} samples kept in {out}; "
                  "rerun the same command to resume", file=sys.stderr, flush=True)
            raise
        for res in tracker.results.values():
            if res["ok"]:
                lines[res["sample"]] = res["line"]
                report.rendered += 1
                report.render_seconds.append(res["seconds"])
                report.finished_at.append(res.get("finished_at", 0.0))
            else:
                report.failed.append(res)
        ordered = [lines[t.sample_id] for t in tasks if t.sample_id in lines]
        atomic_write_text(safe_file(out, MANIFEST), "".join(
            json.dumps(line, sort_keys=True) + "\n" for line in ordered))
        if card:
            write_card(out, recipe=recipe, lines=ordered, planned=len(tasks))
        _remove_partial(out)
    report.seconds = time.perf_counter() - t_start
    report.tiers = dict(sorted(Counter(int(x["tier"]) for x in ordered).items()))
    report.splits = dict(Counter(x["split"] for x in ordered))
    if show_progress:
        _print_summary(report, progress.console)
    return report


def _print_summary(report: BuildReport, console) -> None:
    tiers = ", ".join(f"tier {k}: {v}" for k, v in report.tiers.items())
    splits = ", ".join(f"{k}: {v}" for k, v in report.splits.items())
    console.print(
        f"[bold]{report.out}[/bold]: {report.complete}/{report.planned} samples "
        f"({report.rendered} rendered, {report.skipped} already there, "
        f"{len(report.failed)} failed) in {report.seconds:.1f} s "
        f"({report.frames_per_minute:.1f} frames/min, {report.backend})")
    console.print(f"  {splits}; {tiers}")
    missing = report.planned - report.complete
    if missing:
        console.print(f"  {missing} sample(s) missing: rerun the same command to resume "
                      "(finished samples are kept)", highlight=False)
    elif report.skipped:
        console.print(f"  resumed: {report.skipped} finished sample(s) were kept, only the "
                      "missing ones rendered", highlight=False)
    for res in report.failed:
        console.print(f"  [red]failed[/red] {res['sample']} seeds={json.dumps(res['seeds'])}: "
                      f"{res['error']}")
