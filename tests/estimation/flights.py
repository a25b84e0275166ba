"""Recorded JSBSim flights for the estimation Monte Carlo tests: the library's validation
scenarios (:mod:`alignenv.scenario.validation`), shared with the studies."""

from __future__ import annotations

from alignenv.scenario.validation import (  # noqa: F401  (re-exported for the tests)
    CHUNK,
    SCHEDULES,
    accel_triad_alpha_ms,
    lipton_scenario,
    record,
    recorded_flight,
    replay,
)
