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
* ``landsafe land DATASET_OR_RECIPE --landings N --out DIR``: Monte Carlo landings
  guided by each engine and fusion against the baselines, closed-loop checks,
  landing.json, figures and a report.

The work is imported inside each command, so registering them imports none of the
experiment's dependencies (they are the ``fusion`` extra; ``land`` of a recipe needs
``render``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from landsafe.datasets.dataset_cli import add_ignore_resources, add_set_argument
from landsafe.fusion.names import FEATURE_SETS, FORMS, SCORES
from landsafe.terrain.argtypes import non_negative_int, positive_int

__all__ = ["register"]


def _cmd_train(args) -> int:
    from landsafe.datasets.evaluation.train import train

    summary = train(args.dataset, args.out, feature_sets=args.feature_sets,
                    max_cells=args.max_cells, seed=args.seed, form=args.form,
                    progress=not args.quiet)
    for line in summary["lines"]:
        print(line)
    print(f"wrote {args.out}")
    return 0


def _cmd_evaluate(args) -> int:
    from landsafe.datasets.evaluation.evaluate import evaluate

    res = evaluate(args.dataset, args.model, args.out, faults=not args.no_faults,
                   figures=not args.no_figures, split=args.split, progress=not args.quiet,
                   seed=args.seed, n_boot=args.bootstrap)
    for line in res["lines"]:
        print(line)
    print(f"wrote {Path(args.out) / 'metrics.json'}")
    return 0


def _cmd_report(args) -> int:
    from landsafe.datasets.evaluation.report import format_table, load_metrics, write_report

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
    from landsafe.datasets.evaluation.assess import assess_sample

    for line in assess_sample(args.sample, args.model, top=args.top)["lines"]:
        print(line)
    return 0


def _cmd_land(args) -> int:
    from landsafe.datasets.evaluation.land import is_dataset, land, summary_lines
    from landsafe.datasets.evaluation.landing import LandingPolicy
    from landsafe.datasets.extras import require

    if not is_dataset(args.source):
        require("render", "land RECIPE")  # the recipe is built first
    policy = LandingPolicy(nav_sigma_m=args.nav_sigma, dispersion_sigma_m=args.dispersion,
                           margin_k=args.margin_k, tolerance=args.tolerance)
    res = land(args.source, args.out, model=args.model, scores=args.engine,
               landings=args.landings, split=args.split, policy=policy,
               closed_loop_descents=args.closed_loop, closed_loop_scores=args.closed_loop_engine,
               workers=args.workers, seed=args.seed, figures=not args.no_figures,
               progress=not args.quiet, overrides=args.overrides,
               check_resources=not args.ignore_resources)
    for line in summary_lines(res["summary"]):
        print(line)
    print(f"wrote {res['written']['json']}")
    print(f"report: {Path(res['written']['html']).resolve()}")
    return 0


def _non_negative_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v >= 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"{v} is out of range: expected a finite number >= 0")
    return v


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
    p.set_defaults(func=_cmd_train, needs_extra="fusion")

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
    p.set_defaults(func=_cmd_evaluate, needs_extra="fusion")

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
    p.set_defaults(func=_cmd_report, needs_extra="fusion")

    p = sub.add_parser("assess", help="run the onboard pipeline on one sample",
                       description="Assess one frame: per-engine safety-map summaries and the "
                       "safest landing cells.")
    p.add_argument("sample", help="sample folder (one frame of a dataset)")
    p.add_argument("--model", required=True, help="model JSON from landsafe train")
    p.add_argument("--top", type=positive_int, default=3, help="how many safest cells to list")
    p.set_defaults(func=_cmd_assess, needs_extra="fusion")

    # the scores a landing can be guided by: every onboard score (equal to
    # landsafe.datasets.evaluation.landing.LANDING_SCORES, not imported here: it needs scipy)
    scores = SCORES

    p = sub.add_parser("land", help="Monte Carlo landings guided by each engine and fusion",
                       description="Fly the test descents through the onboard chain: a map "
                       "accumulated over the frames, site selection and divert in every tier; "
                       "N landings with navigation error and touchdown dispersion drawn per "
                       "landing; success = the true footprint at touchdown is safe. Compares "
                       "each engine and fusion with no avoidance, a random reachable site and "
                       "the true map. A recipe is built into OUT/dataset and trained first.")
    p.add_argument("source", help="dataset folder, or a recipe (shipped name or TOML file)")
    add_set_argument(p)
    p.add_argument("--out", required=True, help="results folder (landing.json, figures, report)")
    p.add_argument("--model", default=None,
                   help="model JSON (default: OUT/model.json, trained when missing)")
    p.add_argument("--engine", nargs="+", choices=scores, default=None, metavar="SCORE",
                   help="guiding scores (default: all of " + ", ".join(scores) + ")")
    p.add_argument("--landings", type=positive_int, default=1000,
                   help="landings in all (spread evenly over the descents; default 1000)")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--closed-loop", type=non_negative_int, default=0, metavar="K",
                   help="also fly the first K descents closed loop (rendered after every "
                   "divert) and compare with the Monte Carlo (default 0)")
    p.add_argument("--closed-loop-engine", nargs="+", choices=scores, default=["veto"],
                   metavar="SCORE", help="guiding scores of the closed-loop runs (default veto)")
    p.add_argument("--nav-sigma", type=_non_negative_float, default=None, metavar="M",
                   help="per-axis navigation error at touchdown, m (default: the descent "
                   "spec's at the last frame's altitude)")
    p.add_argument("--dispersion", type=_non_negative_float, default=0.5, metavar="M",
                   help="per-axis touchdown dispersion, m (default 0.5)")
    p.add_argument("--margin-k", type=_non_negative_float, default=2.45,
                   help="site margin in combined sigmas (default 2.45: 95 %% of a 2-D Gaussian)")
    p.add_argument("--tolerance", type=_non_negative_float, nargs=3, default=[0.2, 0.1, 0.05],
                   metavar=("T1", "T2", "T3"),
                   help="per tier: divert to the site nearest the current target among those "
                   "within this much of the best site safety in the envelope (default 0.2 "
                   "0.1 0.05)")
    p.add_argument("--workers", type=non_negative_int, default=2,
                   help="render processes when a recipe is built (default 2)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the draws")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_ignore_resources(p)
    p.set_defaults(func=_cmd_land, needs_extra="fusion")
