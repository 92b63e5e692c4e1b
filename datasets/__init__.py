"""landsafe.datasets: labelled descent datasets (build, check, read, export).

>>> import landsafe.datasets as lds
>>> recipe = lds.load_recipe("small")
>>> lds.build(recipe, "build/datasets/small", workers=2)
>>> ds = lds.open("build/datasets/small")
>>> ds.split("train").tier(3)[0].labels.safe

See ``landsafe dataset --help`` for the command line.
"""

from landsafe.datasets.build import BuildError, BuildReport, build
from landsafe.datasets.check import CheckReport, check_dataset
from landsafe.datasets.plan import SampleTask, plan_samples
from landsafe.datasets.reader import CellLabels, Dataset, OnboardObservation, Sample, TorchView
from landsafe.datasets.reader import open_dataset as open  # noqa: A001
from landsafe.datasets.recipe import Recipe, load_recipe, shipped_recipes
from landsafe.datasets.table import cell_table, write_cell_table
from landsafe.datasets.writer import SampleData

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
]
