"""landsafe.datasets.evaluation: the experiment wing (train, evaluate, metrics, report).

The experiment on top of the datasets: fit what the onboard chain learns on
the train and validation splits, run the chain on the test split, score every
engine and fusion against the ground truth, and write the metrics, figures and
report. Unlike the onboard package (:mod:`landsafe.fusion`), this wing reads
the truth: labels, the true pose, the terrain and its hazard catalogue.

Nothing outside this folder imports it except the toolkit-wide front ends,
the root ``landsafe`` command (:mod:`landsafe.datasets.cli`) and the bench
runner (:mod:`landsafe.datasets.bench`).

==================  ========================================================
module              what it holds
==================  ========================================================
``train``           :func:`train` (``landsafe train``), :func:`load_calibrators`
``assess``          :func:`assess_sample` (``landsafe assess``)
``evaluate``        :func:`evaluate` (``landsafe evaluate``)
``results``         :class:`FrameResult`, the stored frames and ``metrics.json``
``aggregate``       metrics per engine and tier, site success, sensor agreement
``faults``          failed and degraded sensors, and what they change
``truth_scores``    registration error, crater and rock detectors vs the catalogue
``landing_targets`` true safety around a recipe's planned touchdown targets
``metrics``         the scoring functions (ROC-AUC, false-safe rate, calibration...)
``claims``          the paper's qualitative claims checked with numbers
``report``          :func:`write_report` (``landsafe report``): HTML and Markdown
``figures``         the figures themselves (matplotlib, terrain relief in Mitsuba)
``figure_set``      which frames the figures show and what they are drawn on
``cli``             the ``train``, ``evaluate``, ``report`` and ``assess`` commands
==================  ========================================================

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
