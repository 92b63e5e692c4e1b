"""Dataset-layer tests (build, resume, check, read, CLI); helpers: _datasets_helpers.py (a fake
renderer and tiny recipes)."""
