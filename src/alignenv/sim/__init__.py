"""alignenv.sim (no gymnasium)."""
