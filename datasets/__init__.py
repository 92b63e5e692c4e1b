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

Every name is imported on first use (:mod:`landsafe.terrain.lazy`): ``import
landsafe.datasets`` loads none of the build, plan or recipe machinery, so the base
package (numpy, OpenEXR, pyarrow) reads datasets without the renderer installed.
"""

from landsafe.terrain.lazy import lazy_namespace

_EXPORTS = {
    "open": "landsafe.datasets.reader",
    "Dataset": "landsafe.datasets.reader",
    "Sample": "landsafe.datasets.reader",
    "OnboardObservation": "landsafe.datasets.reader",
    "CellLabels": "landsafe.datasets.reader",
    "TorchView": "landsafe.datasets.reader",
    "Recipe": "landsafe.datasets.recipe",
    "load_recipe": "landsafe.datasets.recipe",
    "shipped_recipes": "landsafe.datasets.recipe",
    "SampleTask": "landsafe.datasets.plan",
    "plan_samples": "landsafe.datasets.plan",
    "SampleData": "landsafe.datasets.writer",
    "build": "landsafe.datasets.build",
    "BuildReport": "landsafe.datasets.build",
    "BuildError": "landsafe.datasets.writer",
    "check_dataset": "landsafe.datasets.check",
    "CheckReport": "landsafe.datasets.check",
    "cell_table": "landsafe.datasets.table",
    "write_cell_table": "landsafe.datasets.table",
    "export_webdataset": "landsafe.datasets.export",
}
lazy_namespace(__name__, _EXPORTS, rename={"open": "open_dataset"})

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
