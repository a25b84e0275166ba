"""alignenv.estimation (no gymnasium)."""
