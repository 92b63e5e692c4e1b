"""``landsafe dataset``: build, check, inspect and export datasets.

The work is imported inside each command: ``info``, ``check`` and ``table`` run on
the base install (no renderer), ``build`` needs the ``render`` extra.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from landsafe.terrain.argtypes import non_negative_int, positive_int

__all__ = ["register", "add_set_argument", "add_ignore_resources"]


def add_set_argument(p: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE`` (repeatable): the recipe overrides of a command that reads one."""
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE",
                   help="override a recipe key (repeatable): a dotted key into the recipe's "
                   "tables and a TOML value, e.g. --set rig.camera.shape=[256,256] "
                   "--set splits.train=4; validated like the file, recorded in the card")


def add_ignore_resources(p: argparse.ArgumentParser) -> None:
    """``--ignore-resources``: skip the memory and disk estimate checked before any work."""
    p.add_argument("--ignore-resources", action="store_true",
                   help="start even if the estimated memory or disk exceeds what this machine "
                   "has (the estimate is checked before any work)")


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0 < v <= 86400:
        raise argparse.ArgumentTypeError(f"{text}: expected seconds in (0, 86400]")
    return v


def _build(args) -> int:
    from landsafe.datasets.build import build
    from landsafe.datasets.extras import require
    from landsafe.datasets.recipe import load_recipe
    from landsafe.datasets.renderer import DEFAULT_RENDERER
    from landsafe.terrain.fileio import atomic_write_text

    recipe = load_recipe(args.recipe, seed=args.seed, overrides=args.overrides)
    if (args.renderer or DEFAULT_RENDERER) == DEFAULT_RENDERER:
        require("render", "dataset build")  # before any work, not in every worker
    if args.scheduler:
        require("cluster", "dataset build --scheduler")
    out = Path(args.out) if args.out else _default_out(recipe)
    report = build(recipe, out, workers=args.workers, scheduler=args.scheduler,
                   renderer=args.renderer or DEFAULT_RENDERER, shard_size=args.shard_size,
                   recycle=args.recycle, show_progress=not args.quiet,
                   dask_timeout=args.dask_timeout,
                   check_resources=not args.ignore_resources)
    if args.report:
        atomic_write_text(args.report, json.dumps(report.to_dict(), indent=2))
    return 1 if report.failed else 0


def _default_out(recipe) -> Path:
    """``build/datasets/<recipe name>``, refused unless it resolves inside ``build/datasets``.

    The name is a plain name (recipe validation), so only a planted link
    (``build/datasets/<name>`` pointing elsewhere) can send it out.
    """
    from landsafe.terrain.paths import UnsafePathError, is_inside

    base = Path("build") / "datasets"
    out = base / recipe.name
    if not is_inside(out, base) or out.resolve() == base.resolve():
        raise UnsafePathError(f"{out}: the default output folder of recipe {recipe.name!r} "
                              f"resolves outside {base} (to {out.resolve()}): give --out")
    return out


def _check(args) -> int:
    from landsafe.datasets.check import check_dataset

    report = check_dataset(args.dir, progress=not args.quiet)
    for p in report.problems:
        print(p)
    if report.ok:
        print(f"{args.dir}: {report.samples} samples, all sound")
        return 0
    print(f"{args.dir}: {len(report.problems)} problem(s) in {len(report.bad_samples)} "
          f"sample(s) of {report.samples}", file=sys.stderr)
    return 1


def _table(args) -> int:
    from landsafe.datasets.table import write_cell_table

    n = write_cell_table(args.dir, args.out, features=not (args.no_features or args.labels_only),
                         observed=not args.labels_only, show_progress=not args.quiet)
    print(f"wrote {args.out}: {n} cells")
    return 0


def _export(args) -> int:
    from landsafe.datasets.export import export_webdataset

    index = export_webdataset(args.dir, args.out, shard_size=args.shard_size, split=args.split,
                              truth=args.truth, show_progress=not args.quiet)
    shards = sum(len(sp["shards"]) for sp in index["splits"].values())
    print(f"wrote {args.out}: {index['samples']} samples in {shards} shard(s), "
          f"index {Path(args.out) / 'shards.json'}")
    return 0


def _info(args) -> int:
    from landsafe.datasets.reader import open_dataset
    from landsafe.datasets.resources import estimate_recipe

    ds = open_dataset(args.dir)
    counts = ds.counts()
    info = {
        "samples": len(ds),
        "terrains": {s: len(ds.split(s).terrains) for s in ("train", "val", "test")},
        "per_split_tier": {f"{s}/tier{t}": n for (s, t), n in counts.items()},
        "recipe": ds.recipe.name,
        "recipe_hash": ds.recipe.hash,
        "seed": ds.recipe.seed,
        "estimate": estimate_recipe(ds.recipe).to_dict(),
    }
    print(json.dumps(info, indent=2))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``landsafe dataset {build,check,table,export,info}``."""
    p = sub.add_parser("dataset", help="build, check and export labelled descent datasets",
                       description=__doc__)
    dsub = p.add_subparsers(dest="dataset_command", metavar="ACTION")
    dsub.required = True

    b = dsub.add_parser("build", help="render a dataset from a recipe (resumable)",
                        description="Render every missing sample of RECIPE into --out; "
                        "rerun to resume after a crash or Ctrl-C.")
    b.add_argument("recipe",
                   help="recipe TOML path or a shipped recipe name (small, paper, landing)")
    b.add_argument("--out", help="dataset folder (default build/datasets/<recipe name>)")
    b.add_argument("--workers", type=non_negative_int, default=2,
                   help="local worker processes (0: render in this process; default 2)")
    b.add_argument("--scheduler", default=None,
                   help="tcp://HOST:PORT of a Dask scheduler: render there instead")
    b.add_argument("--dask-timeout", type=_seconds, default=None, metavar="SECONDS",
                   help="with --scheduler: give up when the scheduler does not answer, no "
                   "worker joins, or every worker has left, for this long (default "
                   "$LANDSAFE_DASK_TIMEOUT or 60)")
    b.add_argument("--seed", type=non_negative_int, default=None,
                   help="override the recipe's root seed")
    add_set_argument(b)
    b.add_argument("--shard-size", type=positive_int, default=8, help="frames per task (default 8)")
    b.add_argument("--recycle", type=positive_int, default=16,
                   help="shards a local worker renders before it is replaced (default 16)")
    b.add_argument("--renderer", default=None,
                   help="module:Class of the per-sample renderer (default: Mitsuba)")
    b.add_argument("--report", default=None, help="write the build summary as JSON here")
    add_ignore_resources(b)
    b.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    b.set_defaults(func=_build, needs_extra="render")

    c = dsub.add_parser("check", help="verify every sample against the manifest",
                        description="Exit 1 and name each bad file if anything is wrong; "
                        "exit 2 if DIR is not a dataset folder.")
    c.add_argument("dir")
    c.add_argument("--quiet", action="store_true")
    c.set_defaults(func=_check)

    t = dsub.add_parser("table", help="export the per-cell table (parquet, csv or npz)",
                        description="One row per safety cell of every sample: the labels of "
                        "both label sets (masks and continuous truths), the onboard observed "
                        "flags and the onboard features of both feature sets (feat_<set>_<name>),"
                        " with units, recipe hash and schema version as file metadata.")
    t.add_argument("dir", help="dataset folder")
    t.add_argument("--out", required=True,
                   help="output .parquet, .csv (metadata in <file>.csv.json) or .npz file")
    t.add_argument("--no-features", action="store_true",
                   help="leave out the feat_* columns (the slow part: ~0.1-0.5 s per frame)")
    t.add_argument("--labels-only", action="store_true",
                   help="the labels and continuous truths alone: no feat_* and no observed* "
                        "columns (no onboard extraction, so the base install suffices)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=_table)

    e = dsub.add_parser("export", help="export as streaming shards (WebDataset tars)",
                        description="Write the dataset as WebDataset tar shards "
                        "<recipe>-<split>-NNNNNN.tar plus an index shards.json, readable by "
                        "the webdataset library and by Hugging Face datasets "
                        "(load_dataset('webdataset', data_files=...)).")
    e.add_argument("dir", help="dataset folder")
    e.add_argument("--format", choices=("webdataset",), default="webdataset",
                   help="shard format (default webdataset)")
    e.add_argument("--out", required=True, help="folder for the shards and shards.json")
    e.add_argument("--shard-size", type=positive_int, default=64,
                   help="samples per shard (default 64)")
    e.add_argument("--split", default=None, help="export only this split (default: all)")
    e.add_argument("--truth", action="store_true",
                   help="add the truth arrays (true XYZ, true range, hazard masks)")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=_export)

    i = dsub.add_parser("info", help="counts per split and tier, recipe and seed")
    i.add_argument("dir")
    i.set_defaults(func=_info)
