"""``landsafe bench``: run every stage's benchmarks and write one JSON file.

Each package has a ``bench`` module with ``BENCHMARKS``, a dict from a name to
a zero-argument callable returning a dict of measured numbers (medians in
seconds, ratios, targets). Speed is measured here, never asserted in tests.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import sys
import time
from pathlib import Path

from landsafe.terrain.config import LandsafeError

__all__ = ["register", "run_benchmarks"]

BENCH_MODULES = (
    "landsafe.terrain.bench",
    "landsafe.render.bench",
    "landsafe.fusion.bench",
    "landsafe.fusion.features_bench",
    "landsafe.datasets.dataset_bench",
    "landsafe.datasets.loader_bench",
    "landsafe.datasets.evaluation.landing_bench",
)


def _machine() -> dict:
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def run_benchmarks(only: list[str] | None = None, out: Path | None = None) -> dict:
    from rich.progress import Progress

    from landsafe.terrain.fileio import atomic_write_text

    stages = sorted({m.split(".")[1] for m in BENCH_MODULES})
    unknown = sorted(set(only or ()) - set(stages))
    if unknown:
        raise LandsafeError(
            f"--only {','.join(unknown)}: unknown stage; expected some of {', '.join(stages)}")
    suites = {}
    for modname in BENCH_MODULES:
        stage = modname.split(".")[1]
        suite = modname.rsplit(".", 1)[1]
        if only and stage not in only:
            continue
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:
                raise
            continue
        suites.setdefault(stage, {}).update(
            {(f"{suite}.{k}" if suite != "bench" else k): v for k, v in mod.BENCHMARKS.items()})
    results: dict = {"machine": _machine(), "results": {}}
    total = sum(len(b) for b in suites.values())
    with Progress() as progress:
        task = progress.add_task("benchmarks", total=total)
        for stage, benches in suites.items():
            results["results"][stage] = {}
            for name, fn in benches.items():
                progress.update(task, description=f"{stage}.{name}")
                results["results"][stage][name] = fn()
                progress.advance(task)
                if out is not None:  # keep partial results if a later bench fails
                    atomic_write_text(out, json.dumps(results, indent=2))
    if out is not None:
        atomic_write_text(out, json.dumps(results, indent=2))
    return results


def _cmd(args) -> int:
    only = args.only.split(",") if args.only else None
    res = run_benchmarks(only, Path(args.out))
    for stage, benches in res["results"].items():
        for name, r in benches.items():
            summary = {k: v for k, v in r.items() if not isinstance(v, (list, dict))}
            print(f"{stage}.{name}: " + ", ".join(
                f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                for k, v in summary.items()))
    print(f"wrote {args.out}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run the benchmarks and write JSON",
                       description=__doc__.splitlines()[0])
    p.add_argument("--out", default="build/bench.json", help="JSON file to write")
    p.add_argument("--only", default="",
                   help="comma-separated stages: terrain,render,fusion,datasets")
    p.set_defaults(func=_cmd, needs_extra="all")
