"""landsafe.datasets."""
