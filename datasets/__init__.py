"""landsafe.datasets: labelled descent datasets (build, check, read, export).

>>> import landsafe.datasets as lds
>>> recipe = lds.load_recipe("small")
>>> lds.build(recipe, "build/datasets/small", workers=2)
>>> ds = lds.open("build/datasets/small")
>>> ds.split("train").tier(3)[0].labels.safe

See ``landsafe dataset --help`` for the command line.

The experiment on top of the datasets (train, evaluate, metrics, report,
figures) is its own wing, :mod:`landsafe.datasets.evaluation`, which reads the
truth. Nothing outside it imports it except the two toolkit-wide front ends
that live here: the root ``landsafe`` command (:mod:`landsafe.datasets.cli`)
and the runner of every stage's benchmarks (:mod:`landsafe.datasets.bench`).
"""

from landsafe.datasets.build import BuildReport, build
from landsafe.datasets.check import CheckReport, check_dataset
from landsafe.datasets.export import export_webdataset
from landsafe.datasets.plan import SampleTask, plan_samples
from landsafe.datasets.reader import CellLabels, Dataset, OnboardObservation, Sample, TorchView
from landsafe.datasets.reader import open_dataset as open  # noqa: A001
from landsafe.datasets.recipe import Recipe, load_recipe, shipped_recipes
from landsafe.datasets.table import cell_table, write_cell_table
from landsafe.datasets.writer import BuildError, SampleData

__all__ = [
    "open",
    "Dataset",
    "Sample",
    "OnboardObservation",
    "CellLabels",
    "TorchView",
    "Recipe",
    "load_recipe",
    "shipped_recipes",
    "SampleTask",
    "plan_samples",
    "SampleData",
    "build",
    "BuildReport",
    "BuildError",
    "check_dataset",
    "CheckReport",
    "cell_table",
    "write_cell_table",
    "export_webdataset",
]
