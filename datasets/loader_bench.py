"""Reading throughput of the PyTorch view (``make bench``): samples per second.

On one dataset folder, with the page cache warm (one pass first), it reports

* ``numpy_sps``: a plain python loop over ``ds.torch_view()`` (one process,
  no torch), and ``numpy_truth_sps`` the same with ``truth=True``;
* if torch is importable, ``dataloader_sps_w0`` and ``dataloader_sps_w2``:
  a ``torch.utils.data.DataLoader`` (batch 4, default collate, 0 and 2
  workers, worker start included), and ``dataloader_truth_sps_w2``;
  ``dataloader_sps_w0_1thread`` is the 0-worker loader with torch held to one
  intra-op thread (``torch_threads`` is the default): the default collate
  stacks in the calling process, and on a machine whose cores are busy
  torch's thread pool makes that stacking far slower (DataLoader workers
  run one thread each already). Without torch ``torch`` says "torch not
  installed" and those are left out.

Each figure is the median over ``repeats`` whole passes (samples / seconds).
The folder is ``$LANDSAFE_BENCH_DATASET``, else ``build/datasets/small`` if
it exists (``make dataset``), else a 4-frame dataset (tiers 1, 2, 3, 3, 256²
camera) rendered into a temporary folder first. Run it on a folder of your
own with ``python -m landsafe.datasets.loader_bench DIR``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from landsafe.terrain.config import LandsafeError

__all__ = ["BENCHMARKS", "LOADER_RECIPE", "loader_throughput"]

#: The dataset rendered when no folder is given or found: one descent over every tier.
LOADER_RECIPE = {
    "name": "loader-bench",
    "seed": 11,
    "splits": {"train": 1, "val": 0, "test": 0},
    "terrain": {"spec": {"extent_m": 4000.0, "rocks": {"field_size_m": 120.0}}},
    "descent": {"altitudes_m": [9000.0, 2500.0, 600.0, 200.0]},
    "rig": {"camera": {"shape": [256, 256]}},
    "grid": {"cells": 16},
}
DEFAULT_DATASET = Path("build/datasets/small")


def _passes(fn, n: int, repeats: int) -> float:
    """Median samples per second of ``repeats`` calls of ``fn`` (each reads ``n`` samples)."""
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        rates.append(n / (time.perf_counter() - t))
    return statistics.median(rates)


def _numpy_loop(view) -> None:
    for i in range(len(view)):
        view[i]


def _measure(root: Path, *, batch_size: int, workers, repeats: int) -> dict:
    import landsafe.datasets as lds

    ds = lds.open(root)
    view, truth_view = ds.torch_view(), ds.torch_view(truth=True)
    n = len(view)
    first = view[0]
    tiers = sorted(int(r["tier"]) for r in ds.records)
    out: dict = {"dataset": str(root), "samples": n,
                 "tiers": {str(t): tiers.count(t) for t in sorted(set(tiers))},
                 "keys": len(view.keys), "truth_keys": len(truth_view.keys),
                 "item_mb": round(sum(getattr(v, "nbytes", 0) for v in first.values()) / 1e6, 3),
                 "batch_size": batch_size, "repeats": repeats,
                 "load_average_1min": os.getloadavg()[0]}
    _numpy_loop(truth_view)  # warm the page cache with every file
    out["numpy_sps"] = _passes(lambda: _numpy_loop(view), n, repeats)
    out["numpy_truth_sps"] = _passes(lambda: _numpy_loop(truth_view), n, repeats)
    out["numpy_ms_per_sample"] = 1e3 / out["numpy_sps"]
    try:
        import torch
        from torch.utils.data import DataLoader
    except ImportError:
        out["torch"] = "torch not installed"
        return out
    out["torch"] = torch.__version__

    def epoch(v, w):
        for _ in DataLoader(v, batch_size=batch_size, num_workers=w):
            pass

    out["torch_threads"] = torch.get_num_threads()
    for w in workers:
        out[f"dataloader_sps_w{w}"] = _passes(lambda w=w: epoch(view, w), n, repeats)
    if 0 in workers:  # collate in this process: torch's intra-op threads stack the batch
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            out["dataloader_sps_w0_1thread"] = _passes(lambda: epoch(view, 0), n, repeats)
        finally:
            torch.set_num_threads(threads)
    w = max(workers)
    out[f"dataloader_truth_sps_w{w}"] = _passes(lambda: epoch(truth_view, w), n, repeats)
    return out


def loader_throughput(root: str | Path | None = None, *, batch_size: int = 4,
                      workers=(0, 2), repeats: int = 3) -> dict:
    """Samples per second of the PyTorch view on ``root`` (see the module docstring)."""
    root = root or os.environ.get("LANDSAFE_BENCH_DATASET")
    if root is None and (DEFAULT_DATASET / "manifest.jsonl").exists():
        root = DEFAULT_DATASET
    if root is not None:
        return _measure(Path(root), batch_size=batch_size, workers=workers, repeats=repeats)
    from landsafe.datasets.build import build
    from landsafe.datasets.recipe import recipe_from_mapping

    with tempfile.TemporaryDirectory(prefix="landsafe-loader-bench-") as tmp:
        rep = build(recipe_from_mapping(LOADER_RECIPE), Path(tmp) / "ds", workers=1,
                    show_progress=False, card=False)
        if rep.failed:
            raise RuntimeError(f"loader bench build failed: {rep.failed[0]['error']}")
        out = _measure(Path(tmp) / "ds", batch_size=batch_size, workers=workers,
                       repeats=repeats)
    out["dataset"] = f"rendered: {LOADER_RECIPE['name']} recipe (temporary)"
    return out


BENCHMARKS = {"loader_throughput": loader_throughput}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m landsafe.datasets.loader_bench",
                                description=__doc__.splitlines()[0])
    p.add_argument("dataset", nargs="?", help="dataset folder (default: see the module doc)")
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    try:
        res = loader_throughput(args.dataset, batch_size=args.batch_size, repeats=args.repeats)
    except LandsafeError as exc:
        print(f"landsafe: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
