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
here would hide the modules of the same name.
"""

from landsafe.datasets.evaluation.aggregate import aggregate, agreement_stats
from landsafe.datasets.evaluation.assess import assess_sample
from landsafe.datasets.evaluation.claims import check_claims
from landsafe.datasets.evaluation.report import format_table, load_metrics, write_report
from landsafe.datasets.evaluation.results import FrameResult, load_frame, save_frame
from landsafe.datasets.evaluation.train import load_calibrators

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
