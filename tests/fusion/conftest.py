"""Onboard-chain tests (features, engines, fusion); helpers: _features_helpers.py (analytic and
rendered frames), _engines_helpers.py (feature grids and contexts spanning the breakpoints)."""
