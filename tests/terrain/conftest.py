"""Terrain and kernel tests: hand-built terrains, analytic geometry, frames, file I/O."""
