"""alignenv.sensors (no gymnasium)."""
