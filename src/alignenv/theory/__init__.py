"""alignenv.theory (no gymnasium)."""
