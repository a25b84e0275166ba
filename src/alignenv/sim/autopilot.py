"""Maneuver-level autopilot: bank angle, normal load factor and airspeed commands.

The autopilot turns a :class:`Command` into the aircraft's normalized stick,
rudder and throttle inputs.  Loops (all on JSBSim truth, run at
``AutopilotConfig.rate_hz``):

* **roll**: ``p_cmd = k_phi (phi_c - phi) + phi_c_dot`` limited to ``max_roll_rate``;
  ``aileron = k_p_ff p_cmd + k_p (p_cmd - p)``;
* **pitch**: proportional-integral on the normal load factor
  ``n = -f_z / g0`` with pitch-rate damping; in *level* mode
  (``Command.load_factor is None``) the load-factor command is
  ``n_c = cos(theta)/cos(phi) + sat(k_h (h_ref - h) - k_hdot hdot) / g0``, an
  altitude hold that makes a coordinated level turn;
* **yaw**: sideslip and yaw-rate feedback for a coordinated turn;
* **speed**: proportional-integral on true airspeed, or a direct throttle.

Gains are per aircraft (:data:`GAINS`, tuned by step responses, see
``tests/sim/test_autopilot.py`` for the acceptance criteria).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from alignenv.errors import require
from alignenv.sim.aircraft import COL
from alignenv.units import FT, G0


@dataclass(frozen=True)
class Command:
    """An autopilot command.

    Attributes
    ----------
    bank:
        Bank (roll) angle [rad].
    load_factor:
        Normal load factor [g]; ``None`` holds the altitude (level flight or
        a coordinated level turn at the commanded bank).
    airspeed:
        True airspeed [m/s]; ``None`` holds the airspeed of the flight's start.
    throttle:
        Direct throttle in [0, 1]; if given it overrides *airspeed*.
    bank_rate:
        Feed-forward of the bank command's rate [rad/s] (for periodic maneuvers).
    airspeed_offset:
        Added to the airspeed command [m/s] (a speed change relative to the held airspeed).
    load_factor_offset:
        In altitude-hold mode (``load_factor is None``): added to the level-flight load
        factor [g].  While it is non-zero the hold's reference altitude follows the
        aircraft, so the hold resumes from wherever the offset took it.
    """

    bank: float = 0.0
    load_factor: float | None = None
    airspeed: float | None = None
    throttle: float | None = None
    bank_rate: float = 0.0
    airspeed_offset: float = 0.0
    load_factor_offset: float = 0.0


@dataclass(frozen=True)
class AutopilotGains:
    """Loop gains (see the module docstring for the control laws)."""

    k_phi: float  # [1/s] bank error -> roll-rate command
    k_p_ff: float  # [s/rad] roll-rate command feed-forward to aileron
    k_p: float  # [s/rad] roll-rate error -> aileron
    k_n: float  # [1/g] load-factor error -> elevator
    ki_n: float  # [1/(g s)] integral of load-factor error -> elevator
    k_q: float  # [s/rad] pitch-rate damping -> elevator
    k_beta: float  # [1/rad] sideslip -> rudder
    k_r: float  # [s/rad] yaw-rate error -> rudder
    k_v: float  # [s/m] airspeed error -> throttle
    ki_v: float  # [1/m] integral of airspeed error -> throttle
    k_r_ff: float = 0.0  # [s/rad] steady turn rate feed-forward -> rudder
    k_h: float = 0.05  # [1/s^2] altitude error -> vertical acceleration command
    k_hdot: float = 0.6  # [1/s] climb rate -> vertical acceleration command
    max_level_accel: float = 0.4 * G0  # [m/s^2] limit of the altitude hold's correction


#: Tuned gains per aircraft.  f16: JSBSim's F-16 has a fly-by-wire roll-rate
#: and g command system, so the outer loops are light; c172p: direct surfaces.
GAINS: dict[str, AutopilotGains] = {
    "f16": AutopilotGains(k_phi=2.0, k_p_ff=0.32, k_p=0.3, k_n=0.2, ki_n=0.6, k_q=0.0,
                          k_beta=-3.0, k_r=0.0, k_v=0.05, ki_v=0.01, k_r_ff=-100.0),
    "c172p": AutopilotGains(k_phi=2.0, k_p_ff=0.0, k_p=0.8, k_n=0.25, ki_n=0.4, k_q=0.6,
                            k_beta=-3.0, k_r=0.0, k_v=0.05, ki_v=0.01),
}


@dataclass(frozen=True)
class AutopilotConfig:
    """Limits and rate of the autopilot.

    Attributes
    ----------
    max_bank:
        Bank-angle command limit [rad].
    min_load_factor, max_load_factor:
        Load-factor command limits [g].
    max_roll_rate:
        Roll-rate command limit [rad/s].
    rate_hz:
        Autopilot update rate [Hz]; must divide the simulation rate.
    gains:
        Loop gains; ``None`` takes :data:`GAINS` of the aircraft.
    """

    max_bank: float = math.radians(75.0)
    min_load_factor: float = -1.0
    max_load_factor: float = 6.0
    max_roll_rate: float = math.radians(90.0)
    rate_hz: float = 40.0
    gains: AutopilotGains | None = None

    def __post_init__(self) -> None:
        require(0.0 < self.max_bank <= math.radians(85.0), "max_bank", self.max_bank,
                "(0, 85 deg] in rad")
        require(-3.0 <= self.min_load_factor < 1.0, "min_load_factor", self.min_load_factor,
                "[-3, 1) g")
        require(1.0 < self.max_load_factor <= 9.0, "max_load_factor", self.max_load_factor,
                "(1, 9] g")
        require(0.0 < self.max_roll_rate <= math.radians(360.0), "max_roll_rate",
                self.max_roll_rate, "(0, 360 deg/s] in rad/s")
        require(self.rate_hz > 0, "rate_hz", self.rate_hz, "> 0 Hz, dividing the sim rate")

    @classmethod
    def for_aircraft(cls, name: str, **overrides: object) -> AutopilotConfig:
        """Default limits inside *name*'s envelope."""
        base: dict[str, object] = {}
        if name == "c172p":
            base = {"max_bank": math.radians(60.0), "min_load_factor": 0.0,
                    "max_load_factor": 3.0, "max_roll_rate": math.radians(30.0)}
        base.update(overrides)
        return cls(**base)  # type: ignore[arg-type]


@dataclass
class _LoopState:
    int_n: float = 0.0
    int_v: float = 0.0
    h_ref: float = 0.0
    v_ref: float = 0.0


@dataclass
class Autopilot:
    """Computes control inputs from a :class:`Command` and the latest raw JSBSim row."""

    aircraft_name: str
    trim: dict[str, float]
    sim_rate_hz: float
    config: AutopilotConfig = field(default_factory=AutopilotConfig)

    def __post_init__(self) -> None:
        ratio = self.sim_rate_hz / self.config.rate_hz
        require(abs(ratio - round(ratio)) < 1e-9 and ratio >= 1, "rate_hz", self.config.rate_hz,
                f"a divisor of the simulation rate {self.sim_rate_hz} Hz")
        self.substeps = int(round(ratio))
        self.dt = 1.0 / self.config.rate_hz
        self.gains = self.config.gains or GAINS.get(self.aircraft_name, GAINS["c172p"])
        self._s = _LoopState()

    def reset(self, row: np.ndarray, trim: dict[str, float] | None = None) -> None:
        """Start a flight from raw row *row* (holds its altitude and airspeed by default)."""
        if trim is not None:
            self.trim = trim
        self._s = _LoopState(h_ref=float(row[COL["geod-alt-ft"]]) * FT,
                             v_ref=float(row[COL["vtrue-fps"]]) * FT)

    def controls(self, cmd: Command, row: np.ndarray) -> tuple[float, float, float, float]:
        """Aileron, elevator, rudder, throttle for command *cmd* at state *row*.

        *row* is a raw JSBSim row (array, or the list of :meth:`Aircraft.run_rows`).
        Advances the loops' integrators (one autopilot interval).
        """
        return self.law(cmd)(row)

    def law(self, cmd: Command) -> Callable[[Sequence[float]], tuple[float, float, float, float]]:
        """The control law for a held command: ``law(cmd)(row)`` is :meth:`controls`.

        :class:`Flight` holds one command over several autopilot intervals; what
        depends only on the command, the gains, the limits and the trim is worked
        out here once, and the returned function (which advances the loops'
        integrators at every call) does the per-interval arithmetic on Python
        floats.  The expressions are those of the control laws in the module
        docstring, term for term in the same order, so the result is the same to
        the bit whichever way it is called.  Limits are conditional expressions:
        ``y = x if x > lo else lo; y if y < hi else hi`` is exactly
        ``min(hi, max(lo, x))`` (NaN and signed zeros included: ``max(a, b)`` is
        ``b if b > a else a``, ``min(a, b)`` is ``b if b < a else a``) without two
        builtin calls.
        Valid until the next :meth:`reset`.
        """
        g, c, s, dt = self.gains, self.config, self._s, self.dt
        trim = self.trim
        trim_a, trim_e = trim["fcs/aileron-cmd-norm"], trim["fcs/elevator-cmd-norm"]
        trim_r = trim["fcs/rudder-cmd-norm"]
        k_phi, k_p_ff, k_p = g.k_phi, g.k_p_ff, g.k_p
        k_n, ki_n, k_q = g.k_n, g.ki_n, g.k_q
        k_beta, k_r, k_r_ff = g.k_beta, g.k_r, g.k_r_ff
        k_h, k_hdot, max_acc = g.k_h, g.k_hdot, g.max_level_accel
        k_v, ki_v = g.k_v, g.ki_v
        max_rr, min_n, max_n = c.max_roll_rate, c.min_load_factor, c.max_load_factor
        bank = min(c.max_bank, max(-c.max_bank, cmd.bank))
        bank_rate = cmd.bank_rate
        level = cmd.load_factor is None
        n_cmd = cmd.load_factor
        n_offset = cmd.load_factor_offset
        follow = n_offset != 0.0
        throttle_cmd = cmd.throttle
        if throttle_cmd is None:
            trim_t = trim["fcs/throttle-cmd-norm"]
            v_c = (s.v_ref if cmd.airspeed is None else cmd.airspeed) + cmd.airspeed_offset
        cos, sin, pi, two_pi = math.cos, math.sin, math.pi, 2.0 * math.pi
        lbf_slug = 4.4482216152605 / 14.593902937206364

        def law(row: Sequence[float]) -> tuple[float, float, float, float]:
            phi = row[_PHI]
            theta = row[_THETA]
            p, q, r = row[_P], row[_Q], row[_R]
            vt = row[_VT] * FT
            beta = row[_BETA]
            h = row[_ALT] * FT
            n = -row[_FZ] / row[_MASS] * lbf_slug / G0

            # Roll (the bank error wrapped to [-pi, pi): (x + pi) % (2 pi) - pi).
            p_cmd = k_phi * ((bank - phi + pi) % two_pi - pi) + bank_rate
            p_cmd = p_cmd if p_cmd > -max_rr else -max_rr
            p_cmd = p_cmd if p_cmd < max_rr else max_rr
            aileron = trim_a + k_p_ff * p_cmd + k_p * (p_cmd - p)

            # Pitch.
            if level:
                hdot = -row[_VD] * FT
                cphi = cos(phi)
                cphi = 0.2 if 0.2 > cphi else cphi  # = max(cphi, 0.2)
                a_v = k_h * (s.h_ref - h) - k_hdot * hdot
                a_v = a_v if a_v > -max_acc else -max_acc
                a_v = a_v if a_v < max_acc else max_acc
                if follow:
                    s.h_ref = h  # the offset flies the path; the hold re-captures afterwards
                    a_v = 0.0
                n_c = cos(theta) / cphi + a_v / G0 + n_offset
            else:
                n_c = n_cmd
            n_c = n_c if n_c > min_n else min_n
            n_c = n_c if n_c < max_n else max_n
            e_n = n_c - n
            int_n = s.int_n + e_n * dt
            int_n = int_n if int_n > -5.0 else -5.0
            s.int_n = int_n = int_n if int_n < 5.0 else 5.0
            elevator = trim_e - (k_n * e_n + ki_n * int_n) + k_q * q

            # Yaw: coordinated turn (zero sideslip, yaw rate of a level turn).
            r_turn = G0 * sin(phi) * cos(theta) / (1.0 if 1.0 > vt else vt)  # max(vt, 1.0)
            rudder = trim_r + k_beta * beta + k_r * (r - r_turn) + k_r_ff * r_turn

            # Speed.
            if throttle_cmd is not None:
                throttle = throttle_cmd
            else:
                e_v = v_c - vt
                int_v = s.int_v + e_v * dt
                int_v = int_v if int_v > -50.0 else -50.0
                s.int_v = int_v = int_v if int_v < 50.0 else 50.0
                throttle = trim_t + k_v * e_v + ki_v * int_v
            return aileron, elevator, rudder, throttle

        return law


_PHI, _THETA = COL["phi-rad"], COL["theta-rad"]
_P, _Q, _R = COL["pi-rad_sec"], COL["qi-rad_sec"], COL["ri-rad_sec"]
_VT, _BETA, _ALT, _VD = COL["vtrue-fps"], COL["beta-rad"], COL["geod-alt-ft"], COL["v-down-fps"]
_FZ, _MASS = COL["fbz-total-lbs"], COL["mass-slugs"]
