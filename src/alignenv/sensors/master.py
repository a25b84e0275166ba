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
with its own error model (navigation grade by default).  :class:`MasterInsBatch` holds N
masters (slots); :class:`MasterIns` is its N = 1 case.

Defaults are *assumed* (the thesis gives no numbers): a navigation-grade INS
in flight, level 0.05 mrad (10 arcsec), heading 0.5 mrad (0.03 deg),
velocity noise 0.01 m/s, position 1 m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from alignenv.batching import SingleView
from alignenv.errors import ConfigError, require
from alignenv.nav.earth import radii
from alignenv.nav.rotations import dcm_from_rotvec_batch, whole_angle

from .imu import Imu, ImuBatch, slot_indices
from .model import ImuErrorModel
from .presets import navigation

Array = NDArray[np.float64]

__all__ = [
    "MasterIns",
    "MasterInsBatch",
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


class MasterInsBatch:
    """The master INS of N slots (episodes): ``MasterInsBatch(config, n)``, then
    :meth:`reset` the slots.

    Attributes
    ----------
    attitude_error_n: (N, 3) constant memory error psi (NED rotation vector) [rad]
        (also ``memory_error``).
    position_error_n: (N, 3) constant position error (NED) [m].
    imu: the masters' :class:`~alignenv.sensors.imu.ImuBatch`.
    """

    def __init__(self, config: MasterInsConfig | None, n: int) -> None:
        self.config = MasterInsConfig() if config is None else config
        require(isinstance(self.config, MasterInsConfig), "config", self.config,
                "MasterInsConfig")
        self.imu = ImuBatch(self.config.imu, n, self.config.imu_rate_hz)
        self.n = self.imu.n
        self.attitude_error_n = np.zeros((self.n, 3))
        self.position_error_n = np.zeros((self.n, 3))
        self._C_ind_n = np.tile(np.eye(3), (self.n, 1, 1))  # C_{n_ind n} per slot
        self._vel_rngs: list[np.random.Generator | None] = [None] * self.n

    @property
    def memory_error(self) -> Array:
        """(N, 3) the master's memory error psi_n [rad] (= ``attitude_error_n``)."""
        return self.attitude_error_n

    def reset(self, slots: Sequence[int], rngs: Sequence[np.random.Generator]) -> None:
        """New episodes in *slots*: each slot's IMU errors, then its memory and position
        errors and its velocity-noise stream, from its Generator in *rngs* only."""
        idx = slot_indices(slots, self.n)
        rngs = list(rngs)
        self.imu.reset(idx, rngs)  # checks the Generators; consumes each one's IMU draws first
        c = self.config
        z = np.array([rng.standard_normal(6) for rng in rngs]).reshape(idx.size, 6)
        for i, rng in zip(idx, rngs, strict=True):
            # = np.random.default_rng(seed)
            self._vel_rngs[i] = np.random.Generator(np.random.PCG64(rng.integers(0, 2**63)))
        sigma = np.array([c.level_sigma, c.level_sigma, c.heading_sigma])
        self.attitude_error_n[idx] = sigma * z[:, :3]
        self.position_error_n[idx] = c.position_sigma * z[:, 3:]
        self._C_ind_n[idx] = dcm_from_rotvec_batch(-self.attitude_error_n[idx])

    def indicated_attitude(self, C_nm: Array) -> Array:
        """Indicated ``C_nm`` (N, 3, 3) or (N, K, 3, 3) from the true one:
        ``exp(-[psi_n x]) @ C_nm``."""
        C = np.asarray(C_nm, dtype=float)
        require(C.ndim >= 3 and C.shape[0] == self.n and C.shape[-2:] == (3, 3),
                "C_nm.shape", C.shape, f"({self.n}, 3, 3) or ({self.n}, K, 3, 3)")
        return self._C_ind_n.reshape((self.n,) + (1,) * (C.ndim - 3) + (3, 3)) @ C

    def indicated_velocity(self, v_n: Array) -> Array:
        """Indicated NED velocity (N, 3) or (N, K, 3): truth + white noise (fresh draws per
        call, each slot's from its own stream)."""
        v = np.asarray(v_n, dtype=float)
        require(v.ndim >= 2 and v.shape[0] == self.n and v.shape[-1] == 3, "v_n.shape",
                v.shape, f"({self.n}, 3) or ({self.n}, K, 3)")
        e = np.empty(v.shape)
        for i, g in enumerate(self._vel_rngs):
            g.standard_normal(out=e[i])  # type: ignore[union-attr]
        return v + self.config.velocity_noise_sigma * e

    def indicated_position(self, lat: Array, lon: Array, alt: Array) -> tuple[Array, Array, Array]:
        """Indicated geodetic positions (N,) [rad, rad, m]: truth + the constant NED offset."""
        lat, lon, alt = (np.asarray(v, dtype=float).reshape(self.n) for v in (lat, lon, alt))
        rm, rn = np.array([radii(float(p)) for p in lat]).T
        dn, de, dd = self.position_error_n.T
        return lat + dn / (rm + alt), lon + de / ((rn + alt) * np.cos(lat)), alt - dd

    def measure(self, dtheta_true_m: Array, dv_true_m: Array) -> tuple[Array, Array]:
        """The master IMUs' increments (N, K, 3) from the true CG increments in master axes."""
        return self.imu.measure(dtheta_true_m, dv_true_m)


class MasterIns(SingleView):
    """The master INS of one episode: ``MasterIns(config, rng)``; :meth:`reset` redraws.
    The N = 1 case of :class:`MasterInsBatch`.

    Attributes
    ----------
    attitude_error_n: (3,) constant memory error psi (NED rotation vector) [rad].
    position_error_n: (3,) constant position error (NED) [m].
    imu: the master's :class:`~alignenv.sensors.imu.Imu`.
    batch: the :class:`MasterInsBatch` of one slot that holds the state.
    """

    _BATCH = MasterInsBatch

    def __init__(self, config: MasterInsConfig | None = None,
                 rng: np.random.Generator | None = None) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng={rng!r} is invalid; allowed: a numpy.random.Generator")
        self._attach(MasterInsBatch(config, 1))
        self.reset(rng)

    def _attach(self, batch: MasterInsBatch) -> None:
        self.batch = batch
        self.config = batch.config
        self.imu = Imu.of_batch(batch.imu)

    def reset(self, rng: np.random.Generator) -> None:
        """Draw a new episode's memory error (and redraw the IMU's errors)."""
        self.batch.reset([0], [rng])

    @property
    def attitude_error_n(self) -> Array:
        return self.batch.attitude_error_n[0].copy()

    @property
    def position_error_n(self) -> Array:
        return self.batch.position_error_n[0].copy()

    def indicated_attitude(self, C_nm: Array) -> Array:
        """Indicated ``C_nm`` (3, 3) or (K, 3, 3) from the true one."""
        return self.batch.indicated_attitude(np.asarray(C_nm, dtype=float)[None])[0]

    def indicated_velocity(self, v_n: Array) -> Array:
        """Indicated NED velocity (3,) or (K, 3): truth + white noise (fresh draws per call)."""
        return self.batch.indicated_velocity(np.asarray(v_n, dtype=float)[None])[0]

    def indicated_position(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """Indicated geodetic position [rad, rad, m]: truth + the constant NED offset."""
        la, lo, al = self.batch.indicated_position(lat, lon, alt)
        return float(la[0]), float(lo[0]), float(al[0])

    def measure(self, dtheta_true_m: Array, dv_true_m: Array) -> tuple[Array, Array]:
        """The master IMU's increments (K, 3) from the true CG increments in master axes."""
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
