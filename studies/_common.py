"""Scaffolding shared by the studies: the estimator's validation scenarios.

The named recorded flights, the Lipton scenario, replay and the triad E(alpha^2) are the
library's (:mod:`alignenv.scenario.validation`), the same ones the estimation tests use,
so the studies measure exactly what the tests bound.

Import it from a study run as ``python studies/<name>.py`` (``studies/`` is then
on ``sys.path``): ``from _common import record, lipton_scenario``.
"""

from __future__ import annotations

from alignenv.scenario.validation import (  # noqa: F401  (re-exported for the studies)
    CHUNK,
    SCHEDULES,
    accel_triad_alpha_ms,
    lipton_scenario,
    record,
    recorded_flight,
    replay,
)
