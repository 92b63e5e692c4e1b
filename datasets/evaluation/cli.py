"""``landsafe train``, ``evaluate``, ``report`` and ``assess``.

* ``landsafe train DATASET --out MODEL.json``: features on the training split,
  per-tier naive-Bayes models, the learned decision fusion and isotonic
  calibrators on the validation split, one JSON model file.
* ``landsafe evaluate DATASET --model MODEL.json --out RESULTS/``: the onboard
  pipeline of every feature set of the model on every test frame; metrics.json
  (headline per feature set, label set, tier and score), per-frame grids, figures.
* ``landsafe report RESULTS/ [--print-table] [--labels pose|terrain]``: report.html
  (self-contained) and report.md; ``--print-table`` prints the headline table
  (tier x score x feature set), where an engine is at or below chance, the claims
  and the paths.
* ``landsafe assess SAMPLE_DIR --model MODEL.json``: one frame through the
  onboard pipeline; per-engine map summaries and the safest cells.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from landsafe.datasets.evaluation.assess import assess_sample
from landsafe.datasets.evaluation.evaluate import evaluate
from landsafe.datasets.evaluation.report import format_table, load_metrics, write_report
from landsafe.datasets.evaluation.train import train
from landsafe.fusion.names import FEATURE_SETS, FORMS
from landsafe.terrain.argtypes import non_negative_int, positive_int

__all__ = ["register"]


def _cmd_train(args) -> int:
    summary = train(args.dataset, args.out, feature_sets=args.feature_sets,
                    max_cells=args.max_cells, seed=args.seed, form=args.form,
                    progress=not args.quiet)
    for line in summary["lines"]:
        print(line)
    print(f"wrote {args.out}")
    return 0


def _cmd_evaluate(args) -> int:
    res = evaluate(args.dataset, args.model, args.out, faults=not args.no_faults,
                   figures=not args.no_figures, split=args.split, progress=not args.quiet,
                   seed=args.seed, n_boot=args.bootstrap)
    for line in res["lines"]:
        print(line)
    print(f"wrote {Path(args.out) / 'metrics.json'}")
    return 0


def _cmd_report(args) -> int:
    metrics = load_metrics(args.results)
    res = write_report(args.results, metrics=metrics)
    if args.print_table:
        print(format_table(metrics, label_set=args.labels))
        print()
        for c in res["claims"]:
            print(f"[{c['verdict']}] {c['claim']}")
        print()
    print(f"report: {res['html'].resolve()}")
    print(f"summary: {res['markdown'].resolve()}")
    if res["missing"]:
        print(f"missing figures: {', '.join(res['missing'])}")
    return 0


def _cmd_assess(args) -> int:
    for line in assess_sample(args.sample, args.model, top=args.top)["lines"]:
        print(line)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``train``, ``evaluate``, ``report`` and ``assess`` to the ``landsafe`` parser."""
    p = sub.add_parser("train", help="fit the Bayes engines, learned fusion and calibrators",
                       description="Extract features on the training split, fit one naive-Bayes "
                       "model per tier; fit the learned decision fusion and isotonic "
                       "calibrators on the validation split; write one JSON model file.")
    p.add_argument("dataset", help="dataset folder (landsafe dataset build)")
    p.add_argument("--out", required=True, help="model JSON file to write")
    p.add_argument("--max-cells", type=positive_int, default=200_000,
                   help="at most this many training cells per tier (random subsample)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the subsampling")
    p.add_argument("--feature-sets", nargs="+", choices=tuple(FEATURE_SETS), default=None,
                   metavar="SET", help="train only these feature sets (default: all of "
                   + ", ".join(FEATURE_SETS) + ")")
    p.add_argument("--form", choices=FORMS, default=None,
                   help="fuzzy and evidential engine form: veto (default: the sensors that "
                   "resolve a hazard decide it) or printed (Eq. 9 and Dempster over sensors, "
                   "Table 7-8 certainty, as in the paper; the paper feature set only, the others "
                   "keep the veto form)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("evaluate", help="score every engine and fusion on the test split",
                       description="Run the onboard pipeline on every test frame and write "
                       "metrics.json, per-frame score grids (npz) and figures.")
    p.add_argument("dataset", help="dataset folder")
    p.add_argument("--model", required=True, help="model JSON from landsafe train")
    p.add_argument("--out", required=True, help="results folder")
    p.add_argument("--split", default="test", choices=("train", "val", "test"),
                   help="split to evaluate (default test)")
    p.add_argument("--no-faults", action="store_true", help="skip the sensor-fault runs")
    p.add_argument("--bootstrap", type=positive_int, default=2000,
                   help="resamples of the bootstrap over test terrains (default 2000)")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="seed of the bootstrap and the sensor degradation noise")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("report", help="write the HTML and Markdown report of an evaluation",
                       description="Write RESULTS/report.html (figures embedded) and "
                       "RESULTS/report.md from RESULTS/metrics.json.")
    p.add_argument("results", help="results folder of landsafe evaluate")
    p.add_argument("--print-table", action="store_true",
                   help="also print the headline table (tier x score x feature set: AUC "
                   "[95%% CI], pooled, assessable AUC, false-safe and safe kept at the "
                   "operating point), the chance findings and the claims")
    p.add_argument("--labels", default="pose", choices=("pose", "terrain"),
                   help="label set of the printed table: pose-consistent (default) or "
                   "terrain-fixed")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("assess", help="run the onboard pipeline on one sample",
                       description="Assess one frame: per-engine safety-map summaries and the "
                       "safest landing cells.")
    p.add_argument("sample", help="sample folder (one frame of a dataset)")
    p.add_argument("--model", required=True, help="model JSON from landsafe train")
    p.add_argument("--top", type=positive_int, default=3, help="how many safest cells to list")
    p.set_defaults(func=_cmd_assess)
