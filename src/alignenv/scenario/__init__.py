"""alignenv.scenario: the composition root -- one alignment assembled (no gymnasium).

* :mod:`~alignenv.scenario.config` -- :class:`ScenarioConfig`, everything that
  defines the world of an alignment (aircraft, autopilot, IMU rate, slave and master
  sensors, mounting, flexure) and what the filter assumes;
* :mod:`~alignenv.scenario.run` -- :class:`AlignmentRun`, which builds the flight
  (:mod:`alignenv.sim`), the sensors (:mod:`alignenv.sensors`) and the filter
  (:mod:`alignenv.estimation`) of a :class:`ScenarioConfig` and drives truth ->
  both IMUs -> filter (and the Lipton reference, when given).

The envs, the baselines and the evaluation import this package; ``sim``, ``nav``,
``sensors``, ``theory`` and ``estimation`` do not (``tests/test_layers.py``).
See ``docs/estimation.md``.
"""

from __future__ import annotations

from .config import ScenarioConfig
from .run import AlignmentRun

__all__ = ["AlignmentRun", "ScenarioConfig"]
