"""Fixtures of the render tests (real Mitsuba renders, 64-256 px); helpers in _render_helpers.py."""

import pytest


@pytest.fixture(scope="session")
def mi():
    """The mitsuba module with the LLVM variant set (LLVM library located)."""
    from landsafe.render._mitsuba import mitsuba

    return mitsuba()
