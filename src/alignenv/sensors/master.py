"""The master INS: indicated navigation states, its own IMU, and the alignment-error metrics.

Lipton §3.6.1: the master is "assumed perfectly pre-aligned to an independent
reference frame"; any error in the master's *memory* of that frame is
transferred to the slave, and the total slave error is the superposition of
the master's memory error and the master-slave (transfer) misalignment.

The model here: per episode the master carries a constant attitude error
``psi_n`` (rotation vector in NED; level components with sigma
``level_sigma``, heading with ``heading_sigma``) and a constant position
error (NED, sigma ``position_sigma``); its indicated velocity has white noise
of sigma ``velocity_noise_sigma`` per axis on every sample.  The indicated
attitude is

    C_nm_ind = exp(-[psi_n x]) @ C_nm      (~ (I - [psi x]) C_nm, the usual phi-angle form)

so ``psi_n`` is the rotation from the true to the indicated NED frame.  The
master IMU (at the CG, in master axes) is an :class:`~alignenv.sensors.imu.Imu`
with its own error model (navigation grade by default).

Defaults are *assumed* (the thesis gives no numbers): a navigation-grade INS
in flight, level 0.05 mrad (10 arcsec), heading 0.5 mrad (0.03 deg),
velocity noise 0.01 m/s, position 1 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from alignenv.errors import ConfigError, require
from alignenv.nav.earth import radii
from alignenv.nav.rotations import dcm_from_rotvec, whole_angle

from .imu import Imu
from .model import ImuErrorModel
from .presets import navigation

Array = NDArray[np.float64]

__all__ = [
    "MasterIns",
    "MasterInsConfig",
    "mounting_error",
    "total_alignment_error",
    "transfer_alignment_error",
]


@dataclass(frozen=True)
class MasterInsConfig:
    """Master INS error magnitudes (SI) and its IMU model and rate."""

    level_sigma: float = 0.05e-3
    heading_sigma: float = 0.5e-3
    velocity_noise_sigma: float = 0.01
    position_sigma: float = 1.0
    imu: ImuErrorModel = field(default_factory=navigation)
    imu_rate_hz: float = 120.0

    def __post_init__(self) -> None:
        for name, hi, unit in (("level_sigma", 0.1, "rad"), ("heading_sigma", 0.5, "rad"),
                               ("velocity_noise_sigma", 100.0, "m/s"),
                               ("position_sigma", 1e4, "m")):
            v = getattr(self, name)
            require(isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= hi,
                    name, v, f"[0, {hi}] {unit}")
        require(isinstance(self.imu, ImuErrorModel), "imu", self.imu, "an ImuErrorModel")
        require(math.isfinite(self.imu_rate_hz) and self.imu_rate_hz > 0.0, "imu_rate_hz",
                self.imu_rate_hz, "finite > 0 [Hz]")


class MasterIns:
    """The master INS of one episode: ``MasterIns(config, rng)``; :meth:`reset` redraws.

    Attributes
    ----------
    attitude_error_n: (3,) constant memory error psi (NED rotation vector) [rad].
    position_error_n: (3,) constant position error (NED) [m].
    imu: the master's :class:`~alignenv.sensors.imu.Imu`.
    """

    def __init__(self, config: MasterInsConfig | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.config = MasterInsConfig() if config is None else config
        require(isinstance(self.config, MasterInsConfig), "config", self.config,
                "MasterInsConfig")
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng={rng!r} is invalid; allowed: a numpy.random.Generator")
        self.imu = Imu(self.config.imu, rng, self.config.imu_rate_hz)
        self.reset(rng, _imu=False)

    def reset(self, rng: np.random.Generator, _imu: bool = True) -> None:
        """Draw a new episode's memory error (and redraw the IMU's errors)."""
        require(isinstance(rng, np.random.Generator), "rng", rng, "a numpy.random.Generator")
        if _imu:
            self.imu.reset(rng)
        c = self.config
        z = rng.standard_normal(6)
        self.attitude_error_n = np.array([c.level_sigma * z[0], c.level_sigma * z[1],
                                          c.heading_sigma * z[2]])
        self.position_error_n = c.position_sigma * z[3:]
        self._C_ind_n = dcm_from_rotvec(-self.attitude_error_n)  # C_{n_ind n}
        # = np.random.default_rng(seed)
        self._vel_rng = np.random.Generator(np.random.PCG64(rng.integers(0, 2**63)))

    def indicated_attitude(self, C_nm: Array) -> Array:
        """Indicated ``C_nm`` (3, 3) or (K, 3, 3) from the true one."""
        return self._C_ind_n @ np.asarray(C_nm, dtype=float)

    def indicated_velocity(self, v_n: Array) -> Array:
        """Indicated NED velocity (3,) or (K, 3): truth + white noise (fresh draws per call)."""
        v = np.asarray(v_n, dtype=float)
        return v + self.config.velocity_noise_sigma * self._vel_rng.standard_normal(v.shape)

    def indicated_position(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """Indicated geodetic position [rad, rad, m]: truth + the constant NED offset."""
        rm, rn = radii(lat)
        dn, de, dd = self.position_error_n
        return (float(lat + dn / (rm + alt)), float(lon + de / ((rn + alt) * math.cos(lat))),
                float(alt - dd))

    def measure(self, dtheta_true_m: Array, dv_true_m: Array) -> tuple[Array, Array]:
        """The master IMU's increments (N, 3) from the true CG increments in master axes."""
        return self.imu.measure(dtheta_true_m, dv_true_m)


def transfer_alignment_error(C_ns_slave: Array, C_nm_master: Array, C_ms_true: Array) -> float:
    """Whole angle of the slave's attitude relative to the one the master transfers [rad].

    ``Phi = whole_angle(C_ns_slave^T C_nm_master C_ms_true)`` with the
    master's *indicated* ``C_nm_master``: the master-slave misalignment
    (Lipton §3.6.1), blind to the master's own memory error.
    """
    return whole_angle(np.asarray(C_ns_slave).T @ np.asarray(C_nm_master) @ C_ms_true)


def total_alignment_error(C_ns_slave: Array, C_nm_true: Array, C_ms_true: Array) -> float:
    """Whole angle of the slave's attitude relative to the true NED frame [rad].

    ``whole_angle(C_ns_slave^T C_nm_true C_ms_true)``: the superposition of
    the master's memory error and the transfer misalignment (Lipton §3.6.1).
    """
    return whole_angle(np.asarray(C_ns_slave).T @ np.asarray(C_nm_true) @ C_ms_true)


def mounting_error(C_ms_est: Array, C_ms_true: Array) -> float:
    """Whole angle between an estimated and the true mounting [rad].

    Equals :func:`transfer_alignment_error` for ``C_ns_slave = C_nm_master @ C_ms_est``.
    """
    return whole_angle(np.asarray(C_ms_est).T @ np.asarray(C_ms_true))
