"""Dataset build throughput (``make bench``): frames per minute with 1 and 2 workers.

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
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from landsafe.datasets.build import build
from landsafe.datasets.recipe import recipe_from_mapping
from landsafe.datasets.renderer import DEFAULT_RENDERER

__all__ = ["BENCHMARKS", "BENCH_RECIPE", "throughput"]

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


BENCHMARKS = {"build_throughput": throughput}
