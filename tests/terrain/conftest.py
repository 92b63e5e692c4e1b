"""Terrain and kernel tests: hand-built terrains, analytic geometry, frames, file I/O.

The real Jacksboro DEM fixtures (``jacksboro``, ``jacksboro_files``) are in
``tests/conftest.py``: the render and dataset tests use them too.
"""
