"""Per-agent-step telemetry of an alignment episode: one recorder for every reader.

:class:`Telemetry` keeps, at reset and after every agent step, what the estimator and
the truth say about the flight.  The env (:class:`~alignenv.envs.transfer_align.
TransferAlignEnv`) owns one (``env.telemetry``) and records into it; its readers are

* the env's ``render()`` (:meth:`Telemetry.render_history`: the frame's keys, bank in
  degrees; :func:`alignenv.envs.render.render_frame`),
* the evaluation (:meth:`Telemetry.series`: ``EpisodeResult.series``, the JSON
  ``series`` and the report's plots; :func:`alignenv.evaluation.episodes.run_episode`),
* ``alignenv fly`` and ``--export`` (the ACMI track's custom properties and the
  ``.npz``'s ``estimate_t``, ``misalignment_error``, ``sigma``, ``lipton_reference``
  come from that series; :mod:`alignenv.evaluation.export`).

Series (:data:`SERIES_KEYS`; one value per agent step, the reset first):

=============  ==================================================================
key            value
=============  ==================================================================
t              time since reset [s] (``run.time``)
misalignment   true whole-angle error of the mounting estimate [rad]
sigma          the filter's whole-angle 1-sigma [rad]
lipton         Lipton's analytic reference for the match vectors so far [rad]
north, east    flat-Earth offsets from the start [m]
               (:func:`alignenv.nav.earth.local_north_east`)
altitude       altitude change since reset [m]
bank           the master's roll angle [rad]
load_factor    normal load factor [g]
airspeed       true airspeed [m/s]
=============  ==================================================================

The truth at the agent rate only: the sim-rate truth and the IMU-rate increments are
the export's :class:`~alignenv.evaluation.export.IncrementRecorder` (attached to the
pipeline on request, off by default).  No gymnasium here; the run is read through its
attributes (``time``, ``truth``, ``misalignment_error``, ``filter.sigma``,
``reference``), so this module imports only the Earth model.
"""

from __future__ import annotations

import math
from typing import Any

from alignenv.nav.earth import local_north_east

#: The keys of :meth:`Telemetry.series`, in order.
SERIES_KEYS = ("t", "misalignment", "sigma", "lipton", "north", "east", "altitude", "bank",
               "load_factor", "airspeed")
#: The keys of :meth:`Telemetry.render_history` (``bank`` in degrees there).
RENDER_KEYS = ("t", "misalignment", "sigma", "lipton", "north", "east", "bank",
               "load_factor")


class Telemetry:
    """The per-agent-step series of one episode of an alignment run (see the module docs).

    :meth:`start` at reset (it forgets the previous episode and records the reset),
    :meth:`record` after every agent step.  The estimator's three values can be handed
    in (the env computes them once per step for the reward and ``info`` too); when left
    out they are read from the run.
    """

    def __init__(self) -> None:
        self._s: dict[str, list[float]] | None = None
        self.lat0 = self.lon0 = self.h0 = 0.0

    @property
    def started(self) -> bool:
        return self._s is not None

    def start(self, run: Any, misalignment: float | None = None, sigma: float | None = None,
              lipton: float | None = None) -> None:
        """Begin a new episode at the run's reset state (new lists: series handed out
        before stay as they were) and record it."""
        tb = run.truth
        self.lat0, self.lon0 = float(tb.lat[-1]), float(tb.lon[-1])
        self.h0 = float(tb.alt[-1])
        self._s = {k: [] for k in SERIES_KEYS}
        self.record(run, misalignment, sigma, lipton)

    def record(self, run: Any, misalignment: float | None = None, sigma: float | None = None,
               lipton: float | None = None, *, truth: Any = None,
               time: float | None = None) -> None:
        """Append the run's current state (after an agent step); *truth* (its last row is
        read) and *time*, when given, replace ``run.truth`` and ``run.time`` (the env
        hands in the values it reported: a failed step reports the last good one)."""
        s = self._s
        if s is None:
            raise RuntimeError("Telemetry.record() before start()")
        tb = run.truth if truth is None else truth
        s["t"].append(float(run.time) if time is None else time)
        s["misalignment"].append(float(run.misalignment_error) if misalignment is None
                                 else misalignment)
        s["sigma"].append(float(run.filter.sigma) if sigma is None else sigma)
        s["lipton"].append(float(run.reference.value().whole_angle) if lipton is None
                           else lipton)
        north, east = local_north_east(float(tb.lat[-1]), float(tb.lon[-1]), self.lat0,
                                       self.lon0)
        s["north"].append(north)
        s["east"].append(east)
        s["altitude"].append(float(tb.alt[-1]) - self.h0)
        s["bank"].append(float(tb.euler[-1, 0]))
        s["load_factor"].append(float(tb.load_factor[-1]))
        s["airspeed"].append(float(tb.airspeed[-1]))

    def __len__(self) -> int:
        return len(self._s["t"]) if self._s is not None else 0

    def series(self) -> dict[str, list[float]]:
        """A copy of the series, keyed :data:`SERIES_KEYS` (empty lists before :meth:`start`)."""
        s = self._s or {}
        return {k: list(s.get(k, ())) for k in SERIES_KEYS}

    def render_history(self) -> dict[str, list[float]]:
        """What :func:`alignenv.envs.render.render_frame` draws: :data:`RENDER_KEYS`, the
        bank in degrees ({} before :meth:`start`)."""
        s = self._s
        if s is None:
            return {}
        out = {k: list(s[k]) for k in RENDER_KEYS}
        out["bank"] = [math.degrees(b) for b in s["bank"]]
        return out


__all__ = ["RENDER_KEYS", "SERIES_KEYS", "Telemetry"]
