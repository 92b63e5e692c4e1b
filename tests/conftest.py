"""Shared pytest setup for every package's tests.

Tests are laid out by package (``tests/<package>/``), each folder with its own
``conftest.py`` for that stage's fixtures and plain helper modules
(``_<stage>_helpers.py``) for hand-built inputs. The helper folders are put on
``sys.path`` here so a helper can be imported by name from any folder (the
evaluation tests reuse the fusion helpers' analytic frames, for example).
"""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

# Tests must not depend on the developer's thread settings or a GPU.
os.environ.setdefault("LANDSAFE_VARIANT", "llvm_ad_rgb")

_HERE = Path(__file__).resolve().parent
for _folder in sorted(p for p in _HERE.iterdir() if p.is_dir() and not p.name.startswith(".")):
    if str(_folder) not in sys.path and any(_folder.glob("_*_helpers.py")):
        sys.path.insert(0, str(_folder))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
