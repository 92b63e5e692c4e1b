"""landsafe.terrain."""
