"""landsafe.datasets.evaluation: the experiment wing (train, evaluate, metrics, report).

The experiment on top of the datasets: fit what the onboard chain learns on
the train and validation splits, run the chain on the test split, score every
engine and fusion against the ground truth, and write the metrics, figures and
report. Unlike the onboard package (:mod:`landsafe.fusion`), this wing reads
the truth: labels, the true pose, the terrain and its hazard catalogue.

Nothing outside this folder imports it except the toolkit-wide front ends,
the root ``landsafe`` command (:mod:`landsafe.datasets.cli`) and the bench
runner (:mod:`landsafe.datasets.bench`).

======================  =================================================
The names below are re-exported here. The two entry points are imported from
their modules, ``from landsafe.datasets.evaluation.train import train`` and
``from landsafe.datasets.evaluation.evaluate import evaluate``: re-exporting them
here would hide the modules of the same name. The names are imported on first use
(:mod:`landsafe.terrain.lazy`), so the command line registers its commands without
importing the experiment's dependencies (scipy, scikit-learn, matplotlib).
"""

from landsafe.terrain.lazy import lazy_namespace

_EXPORTS = {
    "aggregate": "landsafe.datasets.evaluation.aggregate",
    "agreement_stats": "landsafe.datasets.evaluation.aggregate",
    "assess_sample": "landsafe.datasets.evaluation.assess",
    "check_claims": "landsafe.datasets.evaluation.claims",
    "format_table": "landsafe.datasets.evaluation.report",
    "load_metrics": "landsafe.datasets.evaluation.report",
    "write_report": "landsafe.datasets.evaluation.report",
    "FrameResult": "landsafe.datasets.evaluation.results",
    "load_frame": "landsafe.datasets.evaluation.results",
    "save_frame": "landsafe.datasets.evaluation.results",
    "load_calibrators": "landsafe.datasets.evaluation.train",
}
lazy_namespace(__name__, _EXPORTS)

__all__ = [
    "load_calibrators",
    "assess_sample",
    "write_report",
    "load_metrics",
    "format_table",
    "check_claims",
    "aggregate",
    "agreement_stats",
    "FrameResult",
    "save_frame",
    "load_frame",
]
