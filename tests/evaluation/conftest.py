"""Experiment-wing tests (train, evaluate, metrics, report); helpers: _evaluation_helpers.py."""
