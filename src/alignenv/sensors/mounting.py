"""Slave mounting: nominal orientation, true misalignment, lever arm, and slave truth.

Frames: ``m`` master body (x forward, y right wing, z down, origin at the CG,
the master reference point), ``s`` slave case.  The slave is mounted with a
nominal orientation ``C_ms_nominal`` and an unknown true misalignment ``mu``
(a rotation vector in slave axes):

    C_ms_true = C_ms_nominal @ exp([mu x])

(for ``C_ms_nominal = I`` the misalignment is the same vector in master axes).
:class:`MountingBatch` holds N slots' mountings (``C_ms_true`` (N, 3, 3)); :class:`Mounting`
is one slot of it.
``mu`` is what a transfer-alignment estimator must find.  With wing flexure
(:mod:`alignenv.sensors.flexure`) the slave is further rotated by the flexure
angle ``theta_m`` (master axes) at each instant:

    C_ms(t) = exp([theta_m(t) x]) @ C_ms_true.

**Default lever arm** ``r_m = (-1.1, 2.9, 0.4)`` m (slave minus CG, master
axes): a store on the F-16's right mid-wing pylon (weapon station 7).
Derivation from JSBSim's ``aircraft/f16/f16.xml`` (structural frame: x aft,
y right, z up, inches): CG at (-193, 0, -5.1); right wing-tip launcher contact
at (-121.3, 189, 0), i.e. 4.80 m out, 1.82 m aft and 0.13 m above the CG
(half-span of the reference wing 15 ft = 4.57 m).  A mid-wing pylon at 60 % of
the 4.8 m tip distance is y = 2.9 m; the 40 deg swept wing puts it
2.9 / 4.8 * 1.82 = 1.1 m aft of the CG; the store hangs about 0.4 m below the
CG (wing near CG height, pylon plus store radius).  These are
geometric estimates, not F-16 station data.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from alignenv.batching import SingleView
from alignenv.errors import require
from alignenv.nav.kinematics import cross, lever_arm_specific_force
from alignenv.nav.rotations import dcm_from_rotvec_batch, rodrigues_coefficients

from .increments import integrate_increments

Array = NDArray[np.float64]

__all__ = [
    "DEFAULT_LEVER_ARM_M",
    "Mounting",
    "MountingBatch",
    "MountingConfig",
    "lever_arm_specific_force",
    "rotate_back",
    "rotate_back_coefficients",
    "rotate_back_pair",
    "slave_true_increments",
    "slave_truth_samples",
]

#: F-16 right mid-wing pylon relative to the CG, master axes [m] (see module docstring).
DEFAULT_LEVER_ARM_M = (-1.1, 2.9, 0.4)


@dataclass(frozen=True)
class MountingConfig:
    """How the slave is mounted (validated at construction).

    Attributes
    ----------
    C_ms_nominal: (3, 3) nominal slave-to-master DCM (must be a rotation).
    misalignment_sigma: (3,) 1-sigma of the true misalignment per slave axis
        [rad] (default 1 deg each), drawn per episode.
    misalignment: fixed true misalignment rotation vector [rad]; if given, no
        draw is made (``misalignment_sigma`` is ignored).
    lever_arm_m: (3,) slave position relative to the CG, master axes [m].
    """

    C_ms_nominal: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                                                   (0.0, 0.0, 1.0))
    misalignment_sigma: tuple[float, float, float] = (math.radians(1.0),) * 3
    misalignment: tuple[float, float, float] | None = None
    lever_arm_m: tuple[float, float, float] = DEFAULT_LEVER_ARM_M

    def __post_init__(self) -> None:
        C = np.asarray(self.C_ms_nominal, dtype=float)
        require(C.shape == (3, 3) and bool(np.all(np.isfinite(C))), "C_ms_nominal",
                self.C_ms_nominal, "a finite 3x3 matrix")
        require(bool(np.allclose(C.T @ C, np.eye(3), atol=1e-9) and np.linalg.det(C) > 0.0),
                "C_ms_nominal", self.C_ms_nominal, "a proper rotation (C^T C = I, det = +1)")
        s = np.asarray(self.misalignment_sigma, dtype=float)
        require(bool(s.shape == (3,) and np.all(np.isfinite(s)) and np.all(s >= 0)
                     and np.all(s < 0.5)),
                "misalignment_sigma", self.misalignment_sigma, "3 values in [0, 0.5) rad")
        if self.misalignment is not None:
            mu = np.asarray(self.misalignment, dtype=float)
            require(bool(mu.shape == (3,) and np.all(np.isfinite(mu))
                         and np.linalg.norm(mu) < math.pi),
                    "misalignment", self.misalignment, "rotation vector (3,) with |mu| < pi rad")
        r = np.asarray(self.lever_arm_m, dtype=float)
        require(bool(r.shape == (3,) and np.all(np.isfinite(r)) and np.linalg.norm(r) < 100.0),
                "lever_arm_m", self.lever_arm_m, "3 finite values, |r| < 100 m")


class MountingBatch:
    """The mountings of N slots: ``MountingBatch(config, n)``; :meth:`reset` draws per slot.

    Attributes
    ----------
    C_ms_nominal: (3, 3) nominal slave-to-master DCM (the same for every slot).
    C_ms_true: (N, 3, 3) true slave-to-master DCMs, ``C_ms_nominal @ exp([mu x])``.
    misalignment: (N, 3) the true misalignment rotation vectors mu, slave axes [rad].
    lever_arm_m: (3,) slave position relative to the CG, master axes [m].
    """

    def __init__(self, config: MountingConfig, n: int) -> None:
        require(isinstance(config, MountingConfig), "config", config, "MountingConfig")
        require(int(n) == n and n >= 1, "n", n, "an integer >= 1")
        self.config, self.n = config, int(n)
        self.C_ms_nominal = np.asarray(config.C_ms_nominal, dtype=float).copy()
        self.lever_arm_m = np.asarray(config.lever_arm_m, dtype=float).copy()
        self.misalignment = np.zeros((self.n, 3))
        self.C_ms_true = np.broadcast_to(self.C_ms_nominal, (self.n, 3, 3)).copy()

    def reset(self, slots: Sequence[int], rngs: Sequence[np.random.Generator],
              misalignments: Sequence[Array | None] | None = None) -> None:
        """Draw the true misalignment of each slot in *slots* from its Generator (3 normals,
        always consumed): ``mu = misalignment_sigma * z``, unless a fixed misalignment is
        given for the slot (*misalignments*, None or (3,) per slot) or in the config."""
        cfg = self.config
        idx = np.asarray(slots, dtype=np.intp).reshape(-1)
        require(len(rngs) == idx.size, "rngs", len(rngs), f"one Generator per slot ({idx.size})")
        fixed = [None] * idx.size if misalignments is None else list(misalignments)
        require(len(fixed) == idx.size, "misalignments", len(fixed),
                f"None or one entry per slot ({idx.size})")
        sigma = np.asarray(cfg.misalignment_sigma, dtype=float)
        mu = np.empty((idx.size, 3))
        for j, (rng, mu_j) in enumerate(zip(rngs, fixed, strict=True)):
            require(isinstance(rng, np.random.Generator), "rng", rng, "a numpy.random.Generator")
            z = rng.standard_normal(3)
            given = cfg.misalignment if mu_j is None else mu_j
            mu[j] = sigma * z if given is None else np.asarray(given, dtype=float)
        self.misalignment[idx] = mu
        self.C_ms_true[idx] = self.C_ms_nominal @ dcm_from_rotvec_batch(mu)


class Mounting(SingleView):
    """An episode's slave mounting: ``Mounting(config, rng)``; :meth:`reset` redraws.

    One slot of :class:`MountingBatch` (``self.batch``).

    Attributes
    ----------
    C_ms_nominal, C_ms_true: (3, 3) nominal and true slave-to-master DCMs.
    misalignment: (3,) the true misalignment rotation vector, slave axes [rad].
    lever_arm_m: (3,) slave position relative to the CG, master axes [m].
    """

    _BATCH = MountingBatch

    def __init__(self, config: MountingConfig, rng: np.random.Generator) -> None:
        self._attach(MountingBatch(config, 1))
        self.reset(rng)

    def _attach(self, batch: MountingBatch) -> None:
        self.config, self.batch = batch.config, batch

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the episode's true misalignment (3 normals, always consumed)."""
        self.rng = rng
        self.batch.reset([0], [rng])

    # Copies of the batch's slot (callers may keep them across resets).
    @property
    def C_ms_nominal(self) -> Array:
        return self.batch.C_ms_nominal.copy()

    @property
    def C_ms_true(self) -> Array:
        return self.batch.C_ms_true[0].copy()

    @property
    def misalignment(self) -> Array:
        return self.batch.misalignment[0].copy()

    @property
    def lever_arm_m(self) -> Array:
        return self.batch.lever_arm_m.copy()


def slave_truth_samples(omega_ib_m: Array, omegadot_ib_m: Array, f_m: Array, C_ms: Array,
                        lever_arm_m: Array, flex_angle_m: Array | None = None,
                        flex_rate_m: Array | None = None) -> tuple[Array, Array]:
    """True angular rate and specific force of the slave, in slave axes, per sample.

    Parameters
    ----------
    omega_ib_m, omegadot_ib_m, f_m: ``(K, 3)`` or ``(N, K, 3)`` master-body truth at the CG.
    C_ms: (3, 3) or (N, 3, 3) true rigid mounting ``C_ms_true``.
    lever_arm_m: (3,) slave position relative to the CG, master axes [m].
    flex_angle_m, flex_rate_m: optional flexure angle and rate at the slave, master axes,
        shaped like *omega_ib_m* (from :class:`alignenv.sensors.flexure.Flexure`).

    Returns
    -------
    (omega_is_s, f_s):
        ``omega_is_s = C_sm(t) (omega_ib_m + theta_dot_m)`` -- the flexure
        rotation rate is taken as ``theta_dot`` (exact to first order in the
        mrad-sized flexure angle); ``f_s = C_sm(t) f_r`` with ``f_r`` the
        rigid-body specific force at the slave (:func:`lever_arm_specific_force`)
        and ``C_sm(t) = C_sm exp(-[theta x])``.
        The translational acceleration of the pylon from wing bending is not
        modelled: the slave sits on the flexure rotation axis.
    """
    w = np.asarray(omega_ib_m, dtype=float)
    f_r = lever_arm_specific_force(f_m, w, omegadot_ib_m, lever_arm_m)
    C = np.asarray(C_ms, dtype=float)
    if flex_angle_m is None:
        require(flex_rate_m is None, "flex_rate_m", "given", "None when flex_angle_m is None")
        return w @ C, f_r @ C  # rows: C_sm @ v == v @ C_ms
    th = np.asarray(flex_angle_m, dtype=float)
    require(th.shape == w.shape, "flex_angle_m.shape", th.shape, f"{w.shape}")
    w_s = w if flex_rate_m is None else w + np.asarray(flex_rate_m, dtype=float)
    return rotate_back_pair(th, rotate_back_coefficients(th), w_s, f_r, C)


def rotate_back_coefficients(phi: Array) -> tuple[Array, Array, Array]:
    """The Rodrigues coefficients ``sin(t)/t``, ``(1 - cos t)/t^2``
    (:func:`~alignenv.nav.rotations.rodrigues_coefficients`) and ``t^2`` per row of
    *phi* (..., 3), each as a (..., 1) column, for :func:`rotate_back`."""
    th2 = (phi * phi).sum(axis=-1)
    a, b = rodrigues_coefficients(th2)
    return a[..., None], b[..., None], th2[..., None]


def rotate_back(phi: Array, coef: tuple[Array, Array, Array], v: Array, C: Array) -> Array:
    """``C^T exp(-[phi x]) v`` row-wise (as rows: ``(exp([phi x])^T v) @ C``) for rotation
    vectors *phi* (..., K, 3), vectors *v* broadcasting against them and *C* (3, 3) or
    (N, 3, 3); by Rodrigues on the vectors, no (K, 3, 3) matrices::

        exp(-[phi x]) v = v - a phi x v + b phi x (phi x v)
                        = v - a phi x v + b (phi (phi . v) - v |phi|^2)

    with ``(a, b, |phi|^2)`` = *coef* from :func:`rotate_back_coefficients`.
    """
    a, b, th2 = coef
    pv = (phi * v).sum(axis=-1)[..., None]
    return (v - a * cross(phi, v) + b * (phi * pv - v * th2)) @ C


def rotate_back_pair(phi: Array, coef: tuple[Array, Array, Array], v1: Array, v2: Array,
                     C: Array) -> tuple[Array, Array]:
    """:func:`rotate_back` of two batches *v1*, *v2* (shaped like *phi*) sharing the
    rotation vectors *phi*, in one stacked pass."""
    v = np.empty((2,) + np.shape(v1))
    v[0], v[1] = v1, v2
    out = rotate_back(phi, coef, v, C)
    return out[0], out[1]


def slave_true_increments(omega_ib_m: Array, omegadot_ib_m: Array, f_m: Array, dt_sim: float,
                          substeps: int, mounting: Mounting,
                          flex_angle_m: Array | None = None,
                          flex_rate_m: Array | None = None) -> tuple[Array, Array]:
    """Slave-frame true increments ``(N, 3)`` from ``(N*substeps+1, 3)`` master truth samples.

    :func:`slave_truth_samples` followed by
    :func:`~alignenv.sensors.increments.integrate_increments`.
    """
    w_s, f_s = slave_truth_samples(omega_ib_m, omegadot_ib_m, f_m, mounting.C_ms_true,
                                   mounting.lever_arm_m, flex_angle_m, flex_rate_m)
    return integrate_increments(w_s, f_s, dt_sim, substeps)
