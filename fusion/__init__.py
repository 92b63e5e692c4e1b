"""landsafe.fusion."""
