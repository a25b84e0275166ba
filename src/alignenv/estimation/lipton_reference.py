"""The Lipton (1967) reference along a flight: the thesis' analytic transfer-alignment error
for the match vectors a flight has supplied so far (no gymnasium).

:class:`LiptonReferenceBatch` is fed, once per filter interval and for every
slot (aircraft) that completed an interval, the master-frame mean specific
force and angular rate, and answers "what misalignment does Lipton's theory
predict for a vector match with these vectors and these two IMUs?".  It is
the yardstick a policy's maneuvers (and the Kalman filter's result) are
judged against.  :class:`LiptonReference` is the same computation for one
flight (a batch of one slot).

Per vector (§3.6.5, Tables 2-2 / 2-3)
-------------------------------------
Each IMU is a triad of magnitude-measuring instruments (Table 2-2/2-3 column
"magnitude measurement", 3 sensors).  For a vector V of magnitude |V| and
unit direction u, the mean-square direction error of one triad is, eq. 2.4-49,

    E alpha^2 = E alpha_SA^2 (Table 2-2) + E alpha_T^2 (Table 2-3, eq. 2.4-66)
              = c0 + c1 / |V|^2 + c2 sum_i cos^4 psi_i,   cos psi_i = u . e_i,

with the triad's accelerometer errors for the specific force and its gyro
errors for the angular rate (bias sigma in the vector's units, scale factor,
sensitive-axis rms; Gauss-Markov bias instability added to the bias in
quadrature unless ``include_bias_instability=False``; white noise is not
part of the thesis' model and is left out).  The direction is taken relative
to each triad's own axes: u in master axes for the master,
``C_ms_nominal^T u`` for the slave.  The three coefficients are obtained once,
at construction, from :func:`alignenv.theory.direction_error_ms` (one call
with the bias alone gives c1; two calls without it, on an axis and at the
triad's centre, give c0 and c2), so the theory layer stays the single source
of the formulas while each update costs microseconds; the tests check the
affine form against direct calls at random directions and magnitudes.

The vector-match misalignment of one vector is eq. 3.6-7,
``E Phi^2 = E alpha_m^2 + E alpha_s^2``, and with a residual base-motion angle
(uncompensated flexure, lever-arm residual) eq. 2.4-99,
``E gamma^2 = E Phi^2 + E beta^2`` (``beta_ms``; "a simple substitution of
gamma for alpha is rigorously correct", §2.4.4).

Vectors whose magnitude is below ``min_rate`` (angular rate, default
1 deg/s) or ``min_specific_force`` (default 1 m/s^2) are skipped: Earth rate
(7.3e-5 rad/s) and the rate jitter of straight and level flight are not match
vectors -- the gyro bias term ``(sigma/|omega|)^2`` of such a vector makes its
alpha meaningless, and counting them would turn straight and level flight into
a spurious two-vector match.

Two vectors (§2.4.3)
--------------------
The composite of two vector matches at angle theta is
:func:`alignenv.theory.composite_misalignment_ms`, by default the published
eq. 2.4-95 ``1/2 (gamma_1^2 + gamma_2^2)(1 + csc^2 theta)`` (``composite_model``
may select the thesis' other constructions: "cones", "triad", "optimal").
theta is the acute angle between the two vectors' lines: a vector and its
opposite constrain the same two degrees of freedom, and every composite
model depends on theta through sin^2 / cos^2 only.

Pair-selection rule (documented; incremental, O(pool) per update)
-----------------------------------------------------------------
"Best-conditioned" is taken literally as the smallest composite: the
reference is the minimum, over the configurations the flight has offered,
of the whole-angle mean square

* the prior alone: ``tr P0``;
* one vector k: ``gamma_k^2 + u_k^T P0 u_k`` (the two degrees of freedom
  normal to u_k from 3.6-7, the rotation about u_k left at the prior -- the
  thesis' two-vector requirement);
* two vectors (i, j): the composite above.

To keep this cheap the accepted vectors are kept in a fixed pool of
``pool_size`` (default 64) direction bins -- a Fibonacci set of axes on the
half sphere whose covering radius is 14 deg for 64 bins -- and each bin holds
the best (smallest gamma^2) vector seen in it.  A new vector is paired with
the (at most pool_size) bin holders before it is binned; pairs whose lower
bound ``b (gamma_i^2 + gamma_j^2)`` (csc^2 theta >= 1: b = 1 for "thesis",
3/4 for "cones", 1/2 for "triad" and "optimal") cannot beat the current
reference are dropped (they could not win), the rest are screened with the
composite's closed form, and the winner's value is taken from
:func:`alignenv.theory.composite_misalignment_ms`.  Consequences:

* the value never increases as vectors are added (each update can only lower
  the minimum);
* it equals the exact minimum over all pairs whenever the earlier vector of
  the optimal pair still holds its bin when the later one arrives (always,
  for example, when the two are the best of their bins); otherwise a vector
  of the same bin (within 2 x 14 deg) with a smaller gamma^2 stood in, and
  the value can be slightly higher (conservative), never lower;
* the cost per update is one pass over pool_size entries per slot,
  independent of the flight's length.

Per-axis values
---------------
Per-axis values come from a 3x3 covariance ``P`` in master axes whose trace
is the reported whole-angle mean square, ``whole_angle = sqrt(tr P)`` (the
filter's ``sqrt(trace P_mumu)``; the batch reports the square root of the
minimum above, which P's trace equals by construction), ``per_axis =
sqrt(diag P)``:

* prior: ``P = P0 = diag(prior_sigma^2)``;
* one vector u: ``P = gamma^2/2 (I - u u^T) + (u^T P0 u) u u^T`` (the cone
  error of 3.6-5 is isotropic about u: half of E Phi^2 on each normal axis);
* two vectors: the shape of the least-squares combination of the two
  matches (information ``sum_k 2/gamma_k^2 (I - u_k u_k^T)``), written in the
  pair's frame (e1 = u1, e2 in the plane, n the normal, c = cos theta,
  s = sin theta):
  ``P_e1e1 = (g2 + c^2 g1) / (2 s^2)``, ``P_e1e2 = g1 c / (2 s)``,
  ``P_e2e2 = g1 / 2``, ``P_nn = g1 g2 / (2 (g1 + g2))`` (g = gamma^2), then
  scaled so that its trace equals the composite model's value (for
  ``"optimal"`` the scale is exactly 1; for the published 2.4-95, an upper
  bound, it is larger).

:meth:`ReferenceValue.split` resolves P along any axis (for example the
specific force): ``along = sqrt(a^T P a)``, ``perpendicular = sqrt(tr P - a^T P a)``.

Batch
-----
Every per-slot quantity has a leading axis of length N: the pool is an
(N, pool_size, 9) array of vector records (direction, magnitude, alpha_m^2,
alpha_s^2, gamma^2, kind, update index; an empty bin has gamma^2 = inf), the
best configuration an (N, 2, 9) array with its mean square (N,).  One update
offers the specific forces of all the slots given, then their angular rates
(in that order: the rate of an interval may pair with that interval's force),
each offer one pass of array operations over (S, pool_size) with masks for
the slots whose vector is skipped, whose pair does not beat their reference,
or whose bin keeps its holder.  A slot's results depend only on the vectors
it was given, never on N, its index or the other slots.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from alignenv.batching import SingleView
from alignenv.errors import ConfigError, require
from alignenv.sensors.model import ImuErrorModel, TriadErrors
from alignenv.theory import composite_misalignment_ms, direction_error_ms
from alignenv.theory.composite import COMPOSITE_MODELS

Array = NDArray[np.float64]

__all__ = ["LiptonReference", "LiptonReferenceBatch", "MatchVector", "ReferenceValue",
           "triad_alpha_coefficients", "fibonacci_axes"]

_DEG = math.pi / 180.0

# A vector record (a bin's holder, a member of the best pair): one row of _NREC floats.
_DIR = slice(0, 3)  # unit direction, master axes
_MAG, _AM, _AS, _G, _KIND, _IDX = 3, 4, 5, 6, 7, 8  # |V|, E alpha_m^2, E alpha_s^2, gamma^2,
_NREC = 9                                           # kind (index into _KINDS), update index
_KINDS = ("f", "omega")
# Lines closer than this (1 - |cos theta|) make no pair: theta must lie strictly in (0, pi).
_PARALLEL = 1e-12
_SLOT0 = np.zeros(1, dtype=np.intp)  # the slot of a single reference
#: the reason recorded in ``failed`` for a slot given a non-finite vector
NON_FINITE_INPUT = "non_finite_input"


def fibonacci_axes(n: int) -> Array:
    """*n* nearly uniform axes (unit vectors with z > 0) on the half sphere: the upper half
    of a 2n-point Fibonacci sphere.  (n, 3)."""
    i = np.arange(2 * n) + 0.5
    z = 1.0 - 2.0 * i / (2 * n)
    r = np.sqrt(1.0 - z * z)
    th = math.pi * (1.0 + math.sqrt(5.0)) * i
    pts = np.stack([r * np.cos(th), r * np.sin(th), z], axis=1)
    return pts[z > 0.0]


def triad_alpha_coefficients(triad: TriadErrors, *, sensitive_axis_model: str = "cones",
                             include_bias_instability: bool = True) -> tuple[float, float, float]:
    """(c0, c1, c2) of a triad: ``E alpha^2 = c0 + c1 / |V|^2 + c2 sum_i cos^4 psi_i``.

    Tables 2-2 + 2-3 (eq. 2.4-49, "magnitude", 3 sensors; eq. 2.4-66 for the
    transducer part) evaluated by :func:`alignenv.theory.direction_error_ms`:
    c1 from the bias alone at |V| = 1, c0 + c2 on a sensitive axis
    (sum cos^4 = 1) and c0 + c2/3 at the triad's centre, both without bias.
    The bias sigma is ``sqrt(bias_sigma^2 + bias_instability_sigma^2)`` when
    *include_bias_instability*.  Units: rad^2, with |V| in the triad's units.
    """
    b = triad.bias_sigma
    if include_bias_instability:
        b = math.hypot(b, triad.bias_instability_sigma)
    axis = np.array([0.0, math.pi / 2, math.pi / 2])
    centre = np.full(3, math.acos(1.0 / math.sqrt(3.0)))
    c1 = float(direction_error_ms("magnitude", 3, sigma_bias=b, sigma_scale=0.0, magnitude=1.0,
                                  alpha_sa_ms=0.0, psi=axis))

    def no_bias(psi: Array) -> float:
        return float(direction_error_ms("magnitude", 3, sigma_bias=0.0,
                                        sigma_scale=triad.scale_factor_sigma, magnitude=1.0,
                                        alpha_sa_ms=triad.axis_rms ** 2, psi=psi,
                                        sensitive_axis_model=sensitive_axis_model))

    f_axis, f_centre = no_bias(axis), no_bias(centre)
    c2 = (f_axis - f_centre) / (1.0 - 1.0 / 3.0)
    return f_axis - c2, c1, c2


@dataclass(frozen=True)
class MatchVector:
    """One accepted match vector.

    kind: ``"f"`` (specific force, accelerometers) or ``"omega"`` (angular
    rate, gyros); index: the update (0-based) that supplied it; direction:
    unit vector in master axes; magnitude [m/s^2 or rad/s]; alpha_m_ms,
    alpha_s_ms: master / slave E alpha^2 (Tables 2-2 + 2-3) [rad^2];
    gamma_ms: ``alpha_m_ms + alpha_s_ms + beta_ms`` (eqs. 3.6-7, 2.4-99) [rad^2].
    """

    kind: str
    index: int
    direction: Array
    magnitude: float
    alpha_m_ms: float
    alpha_s_ms: float
    gamma_ms: float

    @classmethod
    def from_record(cls, rec: Array) -> MatchVector:
        """The vector stored in one record row of the batch."""
        return cls(_KINDS[int(rec[_KIND])], int(rec[_IDX]), rec[_DIR].copy(),
                   float(rec[_MAG]), float(rec[_AM]), float(rec[_AS]), float(rec[_G]))


@dataclass(frozen=True)
class ReferenceValue:
    """The Lipton reference after the vectors seen so far.

    whole_angle: ``sqrt(tr covariance)`` [rad]; per_axis: ``sqrt(diag covariance)``
    in master axes [rad]; covariance: (3, 3) [rad^2] (see the module
    docstring); mode: ``"prior"``, ``"one_vector"`` or ``"two_vector"``;
    pair: the vectors used (0, 1 or 2 :class:`MatchVector`; for the
    ``"triad"`` composite the first is the primary); angle_between: acute
    angle between the pair's lines [rad] (nan unless two vectors);
    alpha_m, alpha_s, gamma: rms per vector of the pair [rad];
    unbounded_axis: for one vector, its direction (the rotation about it is
    the prior's); n_vectors: accepted vectors so far; n_skipped: vectors
    below the magnitude thresholds.
    """

    whole_angle: float
    per_axis: Array
    covariance: Array
    mode: str
    pair: tuple[MatchVector, ...]
    angle_between: float
    alpha_m: Array
    alpha_s: Array
    gamma: Array
    unbounded_axis: Array | None
    n_vectors: int
    n_skipped: int

    def split(self, axis: ArrayLike) -> tuple[float, float]:
        """(along, perpendicular) rms of the reference about *axis* (master axes) [rad].

        ``along = sqrt(a^T P a)``, ``perpendicular = sqrt(tr P - a^T P a)``, a = unit axis.
        """
        a = np.asarray(axis, dtype=float)
        a = a / np.linalg.norm(a)
        al = float(a @ self.covariance @ a)
        return math.sqrt(max(al, 0.0)), math.sqrt(max(float(np.trace(self.covariance)) - al, 0.0))


class LiptonReferenceBatch:
    """Lipton's analytic vector-match misalignment along N flights (see the module docstring).

    Parameters
    ----------
    master_model, slave_model : the two IMUs' error models
        (:class:`alignenv.sensors.ImuErrorModel`; the accelerometer triad
        serves specific-force vectors, the gyro triad angular rates).
    n : number of slots (flights).
    sensitive_axis_model : "cones" (default; the per-instrument cone model the
        simulation uses) or "thesis" (Table 2-2 as published); see docs/errata.md.
    prior_sigma : (3,) 1-sigma of the misalignment per master axis before any
        match [rad] (default 1 deg each, the mounting's default draw).
    beta_ms : E beta^2 of the residual base-motion angle per vector (uncompensated
        flexure, lever-arm residual), eq. 2.4-99 [rad^2]; 0 = none.
    use_rates : include angular-rate vectors ("any angular velocity vector", §3.6.2).
    use_specific_force : include specific-force vectors.
    composite_model : composite for two vectors, one of
        ``alignenv.theory.composite.COMPOSITE_MODELS`` (default "thesis", eq. 2.4-95).
    min_rate : angular-rate magnitude below which a vector is skipped [rad/s].
    min_specific_force : specific-force magnitude below which a vector is skipped [m/s^2].
    C_ms_nominal : (3, 3) nominal slave-to-master DCM, for the vectors' directions
        relative to the slave triad (default identity).
    include_bias_instability : add the Gauss-Markov bias sigma to the bias in quadrature.
    pool_size : number of direction bins of the candidate pool (>= 3).

    Attributes
    ----------
    whole_angle : (N,) the reference whole angle per slot [rad] (the value the env reports).
    n_updates, n_vectors, n_skipped : (N,) counters per slot.
    failed : per slot None or :data:`NON_FINITE_INPUT` (a slot given a non-finite vector
        keeps its state from before that update and is not updated again until reset).
    """

    def __init__(self, master_model: ImuErrorModel, slave_model: ImuErrorModel, n: int, *,
                 sensitive_axis_model: str = "cones",
                 prior_sigma: ArrayLike = (_DEG, _DEG, _DEG), beta_ms: float = 0.0,
                 use_rates: bool = True, use_specific_force: bool = True,
                 composite_model: str = "thesis", min_rate: float = _DEG,
                 min_specific_force: float = 1.0, C_ms_nominal: ArrayLike | None = None,
                 include_bias_instability: bool = True, pool_size: int = 64) -> None:
        require(isinstance(master_model, ImuErrorModel), "master_model", master_model,
                "an ImuErrorModel")
        require(isinstance(slave_model, ImuErrorModel), "slave_model", slave_model,
                "an ImuErrorModel")
        require(int(n) == n and n >= 1, "n", n, "integer >= 1")
        require(sensitive_axis_model in ("cones", "thesis"), "sensitive_axis_model",
                sensitive_axis_model, "'cones' or 'thesis'")
        require(composite_model in COMPOSITE_MODELS, "composite_model", composite_model,
                f"one of {COMPOSITE_MODELS}")
        ps = np.asarray(prior_sigma, dtype=float)
        require(ps.shape == (3,) and bool(np.all(np.isfinite(ps))) and bool(np.all(ps > 0)),
                "prior_sigma", prior_sigma, "(3,) finite > 0 [rad] per master axis")
        require(math.isfinite(beta_ms) and beta_ms >= 0.0, "beta_ms", beta_ms,
                "finite >= 0 [rad^2]")
        require(math.isfinite(min_rate) and min_rate > 0.0, "min_rate", min_rate,
                "finite > 0 [rad/s]")
        require(math.isfinite(min_specific_force) and min_specific_force > 0.0,
                "min_specific_force", min_specific_force, "finite > 0 [m/s^2]")
        require(use_rates or use_specific_force, "use_rates/use_specific_force",
                (use_rates, use_specific_force), "at least one True")
        require(int(pool_size) == pool_size and pool_size >= 3, "pool_size", pool_size,
                "integer >= 3")
        C = np.eye(3) if C_ms_nominal is None else np.asarray(C_ms_nominal, dtype=float)
        require(C.shape == (3, 3) and bool(np.allclose(C.T @ C, np.eye(3), atol=1e-9))
                and float(np.linalg.det(C)) > 0, "C_ms_nominal", C_ms_nominal,
                "a (3, 3) rotation matrix")
        self.n = int(n)
        self.master_model, self.slave_model = master_model, slave_model
        self.sensitive_axis_model = sensitive_axis_model
        self.composite_model = composite_model
        self.prior_sigma = ps
        self.P0 = np.diag(ps * ps)
        self.beta_ms = float(beta_ms)
        self.use_rates, self.use_specific_force = bool(use_rates), bool(use_specific_force)
        self.min_rate, self.min_specific_force = float(min_rate), float(min_specific_force)
        self.C_sm = C.T.copy()

        def coef(t: TriadErrors) -> tuple[float, float, float]:
            return triad_alpha_coefficients(t, sensitive_axis_model=sensitive_axis_model,
                                            include_bias_instability=include_bias_instability)

        # (2, 2, 3): per kind ("f", "omega"), rows master / slave triad, columns (c0, c1, c2)
        self._coef = np.array([[coef(master_model.accel), coef(slave_model.accel)],
                               [coef(master_model.gyro), coef(slave_model.gyro)]])
        # the kinds in use (indices into _KINDS, offered in this order) and their thresholds
        self._kinds = np.flatnonzero([self.use_specific_force, self.use_rates])
        self._vmin = np.array([self.min_specific_force, self.min_rate])[self._kinds]
        # every composite of two vectors is at least this times g_1 + g_2 (csc^2 theta >= 1)
        self._pair_bound = {"thesis": 1.0, "cones": 0.75}.get(composite_model, 0.5)
        self._coef_in_use = self._coef[self._kinds, None]  # (k, 1, 2, 3), broadcast over S
        # (3, 6): a master-axes vector times this gives it in master, then in slave triad axes
        self._to_triads = np.hstack([np.eye(3), self.C_sm.T])
        self._axes = fibonacci_axes(int(pool_size))
        K = self._axes.shape[0]
        self._pool = np.empty((self.n, K, _NREC))  # each bin's best vector
        self._best = np.empty((self.n, 2, _NREC))  # the best configuration's vectors ...
        self._n_best = np.zeros(self.n, dtype=np.intp)  # ... of which this many are used
        self._best_ms = np.empty(self.n)  # its whole-angle mean square [rad^2]
        self._best_theta = np.empty(self.n)  # acute angle of its pair [rad] (nan otherwise)
        self.n_updates = np.zeros(self.n, dtype=np.int64)
        self.n_vectors = np.zeros(self.n, dtype=np.int64)
        self.failed: list[str | None] = [None] * self.n
        self._values: list[ReferenceValue | None] = [None] * self.n  # value(i), built lazily
        self.reset(range(self.n))

    # ------------------------------------------------------------- state
    def _slots(self, slots: Sequence[int] | NDArray[np.integer]) -> NDArray[np.intp]:
        s = np.asarray(slots, dtype=np.intp).reshape(-1)
        listed = s.tolist()
        if listed and (min(listed) < 0 or max(listed) >= self.n
                       or len(set(listed)) != len(listed)):
            raise ConfigError(f"slots={listed} is invalid; allowed: distinct indices "
                              f"in [0, {self.n})")
        return s

    def reset(self, slots: Sequence[int] | NDArray[np.integer]) -> None:
        """Forget every vector of *slots* (new flights); the other slots are untouched."""
        s = self._slots(slots)
        self._pool[s] = 0.0
        self._pool[s, :, _G] = np.inf  # an empty bin
        self._best[s] = np.nan
        self._n_best[s] = 0
        self._best_ms[s] = np.trace(self.P0)  # the prior alone
        self._best_theta[s] = np.nan
        self.n_updates[s] = self.n_vectors[s] = 0
        for i in s.tolist():
            self.failed[i] = None
            self._values[i] = None

    # ------------------------------------------------------------- per vector
    def alpha_ms(self, kind: str, v_m: ArrayLike) -> tuple[Array, Array]:
        """(E alpha_m^2, E alpha_s^2) of vectors in master axes [rad^2], Tables 2-2 + 2-3.

        kind: "f" or "omega"; *v_m*: (..., 3) non-zero; the direction relative to the
        slave triad is ``C_ms_nominal^T v_m``.  Returns two arrays of shape (...).
        """
        require(kind in _KINDS, "kind", kind, "'f' or 'omega'")
        v = np.asarray(v_m, dtype=float)
        require(v.shape[-1:] == (3,), "v_m", v_m, "(..., 3) vectors")
        V = np.linalg.norm(v, axis=-1)
        require(bool(np.all(V > 0.0)), "v_m", v_m, "non-zero vectors")
        a = self._alpha(self._coef[_KINDS.index(kind)], v / V[..., None], V)
        return a[..., 0], a[..., 1]

    def _alpha(self, coef: Array, u: Array, V: Array) -> Array:
        """(..., 2): E alpha^2 of the master and the slave triad for unit vectors u (..., 3) in
        master axes of magnitudes V (...), with the coefficients *coef* (..., 2, 3) of their
        kinds: eq. 2.4-49 in its affine form ``c0 + c1 / |V|^2 + c2 sum_i cos^4 psi_i``."""
        cos = (u @ self._to_triads).reshape(u.shape[:-1] + (2, 3))  # u . e_i, both triads
        cos2 = cos * cos
        return (coef[..., 0] + coef[..., 1] / (V * V)[..., None]
                + coef[..., 2] * (cos2 * cos2).sum(axis=-1))

    def update(self, slots: Sequence[int] | NDArray[np.integer], f_m: ArrayLike,
               omega_m: ArrayLike) -> None:
        """Offer one filter interval's master-frame mean specific force [m/s^2] and angular
        rate [rad/s] of each of *slots*: (S,) distinct slot indices, f_m and omega_m (S, 3).
        Vectors below the magnitude thresholds are skipped; a slot given a non-finite
        vector is marked failed (see ``failed``)."""
        s = self._slots(slots)
        try:
            v = np.array([f_m, omega_m], dtype=float)  # (2, S, 3): specific forces, rates
        except ValueError:  # ragged
            v = np.empty(0)
        if v.shape != (2, s.size, 3):
            raise ConfigError(f"f_m and omega_m must be (S, 3) = ({s.size}, 3) arrays of "
                              "finite vectors")
        if not np.isfinite(v).all() or any(self.failed):
            live = np.isfinite(v).all(axis=(0, 2))
            for i in s[~live].tolist():
                self.failed[i] = NON_FINITE_INPUT
            live &= np.array([self.failed[i] is None for i in s.tolist()], dtype=bool)
            s, v = s[live], v[:, live]
        if self._kinds.size < 2:
            v = v[self._kinds]  # (k, S, 3): the kinds in use
        index = self.n_updates[s]
        self.n_updates[s] = index + 1
        # what does not depend on the state, for both kinds at once
        V = np.sqrt((v * v).sum(axis=-1))  # (k, S)
        accepted = V >= self._vmin[:, None]
        self.n_vectors[s] += accepted.sum(axis=0)
        rec = np.empty(V.shape + (_NREC,))  # (k, S, 9)
        u = rec[..., _DIR]
        np.divide(v, np.maximum(V, self._vmin[:, None])[..., None], out=u)  # skipped: unused
        alpha = self._alpha(self._coef_in_use, u, V)  # (k, S, 2)
        rec[..., _MAG] = V
        rec[..., _AM:_AS + 1] = alpha
        rec[..., _G] = alpha.sum(axis=-1) + self.beta_ms  # eq. 3.6-7, beta eq. 2.4-99
        rec[..., _KIND] = self._kinds[:, None]
        rec[..., _IDX] = index
        # one vector: 3.6-7 normal to u, the rotation about u stays at the prior
        one = rec[..., _G] + ((u @ self.P0) * u).sum(axis=-1)
        bins = np.abs(u @ self._axes.T).argmax(axis=-1)  # the nearest bin axis, (k, S)
        # then, in order (the rate may pair with the same interval's force), each kind
        for j in range(self._kinds.size):
            a = accepted[j]
            if a.all():
                self._offer(s, rec[j], one[j], bins[j])
            elif a.any():
                self._offer(s[a], rec[j, a], one[j, a], bins[j, a])

    @property
    def n_skipped(self) -> NDArray[np.int64]:
        """(N,) vectors skipped below the magnitude thresholds (every update offers one vector
        of each kind in use)."""
        return self._kinds.size * self.n_updates - self.n_vectors

    def _offer(self, slots: NDArray[np.intp], rec: Array, one: Array, bins: NDArray[np.intp]
               ) -> None:
        """One accepted vector per slot (records *rec* (S, 9), one-vector mean squares *one*,
        nearest bins *bins*): the one-vector candidate, the pairs with the slot's bin holders,
        then the binning."""
        self._set_best(slots, one < self._best_ms[slots], one, rec, None, np.nan)
        self._pair_with_pool(slots, rec)
        # bin the new vector; the bin keeps its best (smallest gamma^2) vector
        keep = rec[:, _G] < self._pool[slots, bins, _G]
        if keep.any():
            self._pool[slots[keep], bins[keep]] = rec[keep]

    def _pair_with_pool(self, slots: NDArray[np.intp], rec: Array) -> None:
        """Pair each slot's new vector (records *rec*, (S, 9)) with its bin holders: drop the
        pairs whose lower bound b (g_i + g_j) (module docstring) cannot beat the slot's
        reference, screen the rest with the composite's closed form, and take the winner's
        value from alignenv.theory (the reported number comes from the theory layer)."""
        g = rec[:, _G]
        best = self._best_ms[slots]
        g_pool = self._pool[slots, :, _G]  # (S, K), inf in empty bins
        cand = self._pair_bound * (g_pool + g[:, None]) < best[:, None]
        if not cand.any():
            return
        c = np.abs(self._pool[slots, :, _DIR] @ rec[:, _DIR, None])[..., 0]  # |cos theta|
        cand &= c < 1.0 - _PARALLEL  # (anti)parallel lines make no pair
        if not cand.any():
            return
        comp, new_first = _composite_screen(self.composite_model, np.where(cand, g_pool, 0.0),
                                            g[:, None], np.where(cand, c, 0.0))
        comp = np.where(cand, comp, np.inf)
        k = comp.argmin(axis=1)
        win = np.flatnonzero(comp[np.arange(slots.size), k] < best)
        if win.size == 0:
            return
        k = k[win]
        theta = np.arccos(c[win, k])
        nf = new_first[win, k]
        g_new, g_old = g[win], g_pool[win, k]
        val = np.reshape(composite_misalignment_ms(np.where(nf, g_new, g_old),
                                                   np.where(nf, g_old, g_new), theta,
                                                   model=self.composite_model), -1)
        new, old = rec[win], self._pool[slots[win], k]
        first = np.where(nf[:, None], new, old)
        second = np.where(nf[:, None], old, new)
        self._set_best(slots[win], val < best[win], val, first, second, theta)

    def _set_best(self, slots: NDArray[np.intp], where: NDArray[np.bool_], ms: Array,
                  first: Array, second: Array | None, theta: Array | float) -> None:
        """The new best configuration of ``slots[where]``: mean square, vector records, angle."""
        if not where.any():
            return
        s = slots[where]
        self._best_ms[s] = ms[where]
        self._best[s, 0] = first[where]
        self._best[s, 1] = np.nan if second is None else second[where]
        self._n_best[s] = 1 if second is None else 2
        self._best_theta[s] = theta[where] if isinstance(theta, np.ndarray) else theta
        for i in s.tolist():
            self._values[i] = None

    # ------------------------------------------------------------- result
    @property
    def whole_angle(self) -> Array:
        """(N,) the reference whole angle per slot, sqrt of its mean square [rad]."""
        return np.sqrt(self._best_ms)

    def value(self, i: int) -> ReferenceValue:
        """The reference of slot *i* after the vectors it has seen (the covariance is rebuilt
        only when the slot's best configuration changes)."""
        v = self._values[i]
        n_vectors = int(self.n_vectors[i])
        n_skipped = self._kinds.size * int(self.n_updates[i]) - n_vectors
        if v is not None:
            if v.n_vectors != n_vectors or v.n_skipped != n_skipped:
                v = dataclasses.replace(v, n_vectors=n_vectors, n_skipped=n_skipped)
                self._values[i] = v
            return v
        recs = self._best[i, :self._n_best[i]]
        pair = tuple(MatchVector.from_record(r) for r in recs)
        axis = None
        if len(pair) == 0:
            P, mode = self.P0.copy(), "prior"
        elif len(pair) == 1:
            u = recs[0, _DIR]
            uu = np.outer(u, u)
            P = 0.5 * recs[0, _G] * (np.eye(3) - uu) + (u @ self.P0 @ u) * uu
            mode, axis = "one_vector", u.copy()
        else:
            P = _pair_covariance(recs[0], recs[1], self._best_ms[i])
            mode = "two_vector"
        P = 0.5 * (P + P.T)
        v = ReferenceValue(
            whole_angle=math.sqrt(self._best_ms[i]),
            per_axis=np.sqrt(np.clip(np.diag(P), 0.0, None)),
            covariance=P, mode=mode, pair=pair,
            angle_between=float(self._best_theta[i]),
            alpha_m=np.sqrt(recs[:, _AM]), alpha_s=np.sqrt(recs[:, _AS]),
            gamma=np.sqrt(recs[:, _G]),
            unbounded_axis=axis, n_vectors=n_vectors, n_skipped=n_skipped,
        )
        self._values[i] = v
        return v


def _pair_covariance(r1: Array, r2: Array, composite_ms: float) -> Array:
    """Least-squares shape of two matches (records r1, r2), scaled to trace = composite
    (module docstring, "Per-axis values")."""
    e1, d2 = r1[_DIR], r2[_DIR]
    c = float(e1 @ d2)
    if c < 0.0:  # the line, not the arrow
        c, d2 = -c, -d2
    e2 = d2 - c * e1
    s = float(np.linalg.norm(e2))
    e2 = e2 / s
    E = np.column_stack([e1, e2, np.cross(e1, e2)])  # the pair's frame (e1, e2, n)
    g1, g2 = float(r1[_G]), float(r2[_G])
    p_nn = 0.5 * g1 * g2 / (g1 + g2) if g1 + g2 > 0 else 0.0
    M = np.array([[(g2 + c * c * g1) / (2.0 * s * s), g1 * c / (2.0 * s), 0.0],
                  [g1 * c / (2.0 * s), 0.5 * g1, 0.0],
                  [0.0, 0.0, p_nn]])
    tr = float(np.trace(M))
    scale = composite_ms / tr if tr > 0 else 0.0
    return scale * (E @ M @ E.T)


def _composite_screen(model: str, g_old: Array, g_new: Array, c: Array
                      ) -> tuple[Array, NDArray[np.bool_]]:
    """Composite mean squares of new vectors (gamma^2 = g_new) with pool members (g_old) at
    |cos theta| = c (broadcast), for choosing the candidate pair; the closed forms of
    :func:`alignenv.theory.composite_misalignment_ms` (eq. 2.4-95 and the thesis' other
    constructions) without its validation.  Returns (values, new-vector-first): the order
    matters only for "triad" (the primary first), where the better order is taken."""
    csc2 = 1.0 / (1.0 - c * c)
    total = g_old + g_new
    if model == "thesis":
        comp = 0.5 * total * (1.0 + csc2)
    elif model == "cones":
        comp = 0.5 * total * (1.0 + 0.5 * csc2)
    elif model == "triad":
        old_first = g_old + 0.5 * (g_new + g_old * c * c) * csc2
        new_first = g_new + 0.5 * (g_old + g_new * c * c) * csc2
        return np.minimum(old_first, new_first), new_first < old_first
    else:  # "optimal"
        harmonic = np.where(total > 0, g_old * g_new / np.where(total > 0, total, 1.0), 0.0)
        comp = 0.5 * total * csc2 + 0.5 * harmonic
    return comp, np.zeros(comp.shape, dtype=bool)


class LiptonReference(SingleView):
    """Lipton's analytic vector-match misalignment along one flight: a
    :class:`LiptonReferenceBatch` of one slot (same options, see there and the module
    docstring).  ``batch`` is the underlying batch."""

    #: options read through from the batch
    _OPTIONS = ("master_model", "slave_model", "sensitive_axis_model", "composite_model",
                "prior_sigma", "P0", "beta_ms", "use_rates", "use_specific_force", "min_rate",
                "min_specific_force", "C_sm")

    _BATCH = LiptonReferenceBatch

    def __init__(self, master_model: ImuErrorModel, slave_model: ImuErrorModel,
                 **options: Any) -> None:
        self.batch = LiptonReferenceBatch(master_model, slave_model, 1, **options)

    def __getattr__(self, name: str) -> Any:
        if name in LiptonReference._OPTIONS:
            return getattr(self.batch, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def n_updates(self) -> int:
        return int(self.batch.n_updates[0])

    @property
    def n_vectors(self) -> int:
        return int(self.batch.n_vectors[0])

    @property
    def n_skipped(self) -> int:
        return int(self.batch.n_skipped[0])

    @property
    def whole_angle(self) -> float:
        """The reference whole angle [rad] (= ``value().whole_angle``)."""
        return float(self.batch.whole_angle[0])

    def reset(self) -> None:
        """Forget every vector (a new flight)."""
        self.batch.reset([0])

    def alpha_ms(self, kind: str, v_m: ArrayLike) -> tuple[float, float]:
        """(E alpha_m^2, E alpha_s^2) of one vector in master axes [rad^2], Tables 2-2 + 2-3.

        kind: "f" or "omega"; the direction relative to the slave triad is
        ``C_ms_nominal^T v_m``.
        """
        v = np.asarray(v_m, dtype=float)
        require(v.shape == (3,), "v_m", v_m, "a (3,) vector")
        am, as_ = self.batch.alpha_ms(kind, v)
        return float(am), float(as_)

    def update(self, f_m: ArrayLike, omega_m: ArrayLike) -> None:
        """Offer one filter interval's master-frame mean specific force [m/s^2] and angular
        rate [rad/s], (3,) each.  Vectors below the magnitude thresholds are skipped;
        a non-finite or mis-shaped vector raises ConfigError (the state is left as it was)."""
        self.batch.update(_SLOT0, np.asarray(f_m, dtype=float)[None],
                          np.asarray(omega_m, dtype=float)[None])
        if self.batch.failed[0] is not None:
            self.batch.failed[0] = None  # the batch left the slot as it was: carry on
            raise ConfigError(f"f_m {f_m!r} and omega_m {omega_m!r} must be finite (3,) vectors")

    def value(self) -> ReferenceValue:
        """The reference after the vectors seen so far."""
        return self.batch.value(0)
