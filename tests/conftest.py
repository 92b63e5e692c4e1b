"""Shared pytest setup. Stage-specific fixtures live in tests/_<stage>_helpers.py."""

import os

import numpy as np
import pytest

# Tests must not depend on the developer's thread settings or a GPU.
os.environ.setdefault("LANDSAFE_VARIANT", "llvm_ad_rgb")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def mi():
    """The mitsuba module with the LLVM variant set (LLVM library located)."""
    from landsafe.render._mitsuba import mitsuba

    return mitsuba()
