"""Issue 16, Must show 3: the v1 filter's latency state recovers a fixed link latency.

"The latency state recovers a fixed latency (e.g. 10 ms) within 1 ms in a wing rock; with
the latency state off, the error it causes is shown."

Truth (:mod:`alignenv.estimation.profiles`): the wing rock +-20 deg at 0.5 Hz (WGS-84
dynamics, heading held, 200 m/s, 45 deg N), exact IMU increments at 100 Hz.  The slave is
the body rotated by a mounting drawn per seed from the filter's 1 deg prior (rigid, no
lever arm, slave axes ``x_s = C_sm x_b``); its increments carry the errors the filter
assumes (``y = x + b dt + N sqrt(dt) w``: constant biases drawn with the filter's lumped
prior ``sqrt(sigma_b^2 + sigma_GM^2)`` of the tactical model, ARW / VRW white noise).  The
master is perfect; its messages (velocity, attitude ``C_nm = C_nb``) are sent at 50 Hz,
arrive after a fixed latency L = 10 ms and are tagged at their arrival (``time_tag =
"receive"``: tag = s + L, the latency unknown to the slave); each carries the white noise
the filter's R assumes (0.05 m/s per axis, 1 arcmin per axis).  The initial velocity
error is drawn from the filter's 0.1 m/s prior.  A seed fixes every draw (mounting,
biases, noise streams), so the four filters below see the same truth per seed.

Filters (:class:`alignenv.estimation.nav_filter.NavFilterBatch`, 100 Hz, covariance
propagated at 50 Hz):

* ``VA, latency on``: velocity + attitude matching; states attitude, velocity, accel and
  gyro bias, mounting, latency; ``nominal_latency_s = 11.5 ms`` (v1's, the middle of the
  3-20 ms link) with a 5 ms prior, so the state starts 1.5 ms off;
* ``V, latency on``: velocity matching alone (no mounting state: unobservable without
  attitude matching), the same latency state;
* ``VA / V, latency off``: the same without the latency state and ``nominal_latency_s =
  0``: the filter takes every message as valid at its tag, 10 ms too late;
* ``VA, latency on, first arrived reset``: reset from the first message that *arrives*
  (sent at 0, in at L; :class:`Truth` ``stale_reset``) instead of at once from the exact
  t = 0 one (as :meth:`ProfileBatch.drive`); ``... compensated``: the same with
  ``NavFilterBatch.reset(..., rate_n0=, accel_n0=)`` (the master's NED rate and
  acceleration at the message: the INS carried forward by the nominal latency, P0's
  latency correlations).

What a 10 ms latency does to a message (first order, docs/estimation.md): the attitude
match sees ``w_nm L`` -- the master's NED rate, here the roll rate ``A 2 pi f cos(2 pi f
t)``, peak 1.097 rad/s: 11.0 mrad for 10 ms (5.5 mrad for 5 ms, issue 16) against 0.29 mrad
of message noise; the velocity match sees ``a_m L`` -- the lateral acceleration ``g
tan(phi)``, peak 3.57 m/s^2: 35.7 mm/s for 10 ms against 50 mm/s of noise.

Reported at 10 / 30 / 60 s over the seeds: the latency estimate (mean, error mean and RMS,
the fraction within 1 ms, the filter's mean 1-sigma, the NEES of the latency state), the
case-frame attitude error ``e_s = rotvec(C_ns_hat^T C_ns_true)`` (RMS level ``|e_xy|`` and
heading ``e_z``, slave axes) with and without the latency state, and its NEES (3 dof,
``error_covariance("case")``).  The statistical claim: with n seeds all within 1 ms, the
one-sided 95 % Clopper-Pearson lower bound on the probability of a seed being within 1 ms
is ``0.05^(1/n)``; from the sample's mean and RMS, the upper 95 % chi-square bound on the
error's spread ``s_hi = s sqrt((n - 1) / chi2_0.05(n - 1))`` with the mean's 95 % bound
gives the Gaussian probability ``P(|dL| < 1 ms)`` at least ``Phi((1 - |m|_hi) / s_hi) -
Phi((-1 - |m|_hi) / s_hi)`` (ms).

    python studies/latency.py reports/latency                 # 50 seeds, 60 s, ~1.5 min
    python studies/latency.py reports/latency --seeds 8 --duration 30

Writes ``latency.md`` (the tables), ``latency.json`` and ``latency.png`` to the results
directory.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

from alignenv.estimation.kalman import chi2_interval, nees
from alignenv.estimation.nav_filter import NavFilterBatch, NavFilterConfig
from alignenv.estimation.profiles import Profile, ProfileConfig
from alignenv.nav.rotations import dcm_from_rotvec_batch, rotvec_from_dcm_batch
from alignenv.progress import progress_bar
from alignenv.sensors import tactical
from alignenv.sensors.link import LinkMessages
from alignenv.units import G0

Array = np.ndarray

#: The wing rock of issue 16 / anchors.md: +-20 deg at 0.5 Hz (WGS-84 dynamics).
WING_ROCK = ProfileConfig.wing_rock(20.0, 0.5)
LATENCY_S = 0.010
MESSAGE_HZ = 50.0
IMU_HZ = 100.0
NOMINAL_LATENCY_S = 0.0115  # NavFilterConfig.v1()'s
TIMES_S = (10.0, 30.0, 60.0)
TOLERANCE_S = 0.001
#: (label, measurements, latency state, reset): reset "exact" from the message sent at the
#: filter's clock 0 (as ProfileBatch.drive), "arrived" from the first message that arrives
#: (L old), "compensated" the same with the reset's rate_n0 / accel_n0 (NavFilterBatch.reset)
CASES = (
    ("VA, latency on", ("velocity", "attitude"), True, "exact"),
    ("V, latency on", ("velocity",), True, "exact"),
    ("VA, latency off", ("velocity", "attitude"), False, "exact"),
    ("V, latency off", ("velocity",), False, "exact"),
    ("VA, latency on, first arrived reset", ("velocity", "attitude"), True, "arrived"),
    ("VA, latency on, first arrived reset compensated", ("velocity", "attitude"), True,
     "compensated"),
)


def latency_config(measurements=("velocity", "attitude"), latency_state: bool = True,
                   **overrides) -> NavFilterConfig:
    """The filter of this study: attitude, velocity, biases (+ mounting with attitude
    matching, + latency), tactical slave, perfect master (no master error in P0)."""
    states = ["attitude", "velocity", "accel_bias", "gyro_bias"]
    if "attitude" in measurements:
        states.append("mounting")
    if latency_state:
        states.append("latency")
    kw: dict = dict(states=tuple(states), measurements=tuple(measurements),
                    imu_rate_hz=IMU_HZ, max_propagation_s=0.02,
                    nominal_latency_s=NOMINAL_LATENCY_S if latency_state else 0.0,
                    latency_sigma=0.005, master_attitude_sigma=(0.0, 0.0, 0.0),
                    master_velocity_sigma=0.0, slave_model=tactical())
    kw.update(overrides)
    return NavFilterConfig(**kw)


def analytic_effect(profile: ProfileConfig = WING_ROCK, latency_s: float = LATENCY_S,
                    cfg: NavFilterConfig | None = None) -> dict[str, float]:
    """The first-order size of an uncompensated latency L in the residuals of the wing
    rock ``phi = A sin(2 pi f t)``: the attitude match sees ``L w_nm`` (the roll rate
    ``A 2 pi f cos(2 pi f t)``), the velocity match ``L a_m`` (``g tan(phi)``, lateral);
    peaks, RMS over a period, and the NIS excess ``mean(b^2) / sigma^2`` they add if the
    filter absorbed none of it (R of *cfg*, default the study's) [rad, m/s]."""
    cfg = cfg or latency_config()
    A, f = profile.bank_rad, profile.frequency_hz
    th = np.linspace(0.0, 2.0 * math.pi, 100001)[:-1]
    w_peak = A * 2.0 * math.pi * f
    a_ms = float(np.mean((G0 * np.tan(A * np.sin(th))) ** 2))  # mean square over a period
    a_peak = G0 * math.tan(A)
    att_rms = latency_s * w_peak / math.sqrt(2.0)
    vel_rms = latency_s * math.sqrt(a_ms)
    return {"roll_rate_peak_rad_s": w_peak, "accel_peak_mps2": a_peak,
            "accel_rms_mps2": math.sqrt(a_ms),
            "attitude_peak_rad": latency_s * w_peak, "attitude_rms_rad": att_rms,
            "velocity_peak_mps": latency_s * a_peak, "velocity_rms_mps": vel_rms,
            "attitude_peak_5ms_rad": 0.005 * w_peak,
            "nis_excess_attitude": (att_rms / cfg.attitude_noise) ** 2,
            "nis_excess_velocity": (vel_rms / cfg.velocity_noise) ** 2}


@dataclass
class Draws:
    """Per-seed truth draws (leading axis N)."""

    C_ms: Array  # (N, 3, 3) true mounting (slave to master = body)
    b_g: Array  # (N, 3)
    b_a: Array  # (N, 3)
    w_g: Array  # (N, K, 3) standard normal ARW stream
    w_a: Array  # (N, K, 3)
    e_v0: Array  # (N, 3) initial velocity error [m/s]
    n_v: Array  # (N, M, 3) velocity message noise [m/s]
    n_a: Array  # (N, M, 3) attitude message noise [rad]


def draw(seeds, cfg: NavFilterConfig, K: int, M: int) -> Draws:
    """Every slot's truth from its own seed (in a fixed order: independent of N)."""
    g, a = cfg.slave_model.gyro, cfg.slave_model.accel
    sg = math.hypot(g.bias_sigma, g.bias_instability_sigma)
    sa = math.hypot(a.bias_sigma, a.bias_instability_sigma)
    out: dict[str, list] = {k: [] for k in Draws.__dataclass_fields__}
    for s in seeds:
        rng = np.random.default_rng(s)
        out["C_ms"].append(dcm_from_rotvec_batch(rng.normal(0.0, cfg.prior_mounting_sigma)))
        out["b_g"].append(rng.normal(0.0, sg, 3))
        out["b_a"].append(rng.normal(0.0, sa, 3))
        out["e_v0"].append(rng.normal(0.0, cfg.prior_velocity_sigma, 3))
        out["w_g"].append(rng.standard_normal((K, 3)))
        out["w_a"].append(rng.standard_normal((K, 3)))
        out["n_v"].append(rng.normal(0.0, 0.05, (M, 3)))
        out["n_a"].append(rng.normal(0.0, math.radians(1.0 / 60.0), (M, 3)))
    return Draws(**{k: np.stack(v) for k, v in out.items()})


@dataclass
class Run:
    """One filter over the seeds, recorded at the step ends ``t`` (T,)."""

    label: str
    t: Array
    latency: Array | None  # (N, T) estimate [s]
    latency_sigma: Array | None  # (N, T) [s]
    e_case: Array = field(repr=False)  # (N, T, 3) case-frame error [rad]
    P_case: Array = field(repr=False)  # (N, T, 3, 3)
    dv: Array = field(repr=False)  # (N, T, 3) velocity error v_hat - v_true (NED) [m/s]
    nis_sum: Array = field(repr=False)  # (N, T) sum of the NIS of the step's updates
    nis_count: Array = field(repr=False)  # (N, T) number of the step's updates
    dof: int = 3  # rows per update
    failed: list = field(default_factory=list)


class Truth:
    """The wing rock's exact increments and the messages of the whole run (computed once;
    every slot flies the same profile), on the filter's clock ``t = t_profile - start_s``.

    ``stale_reset=False`` (as :meth:`ProfileBatch.drive`): the filter is reset at once from
    the master's message sent at ``start_s``, i.e. from the exact attitude and velocity at
    its clock's 0 -- an idealisation the filter's P0 relies on (``psi0 = C_ns0 dmu0``
    exactly: the first attitude message measures ``w_nm L`` alone).  ``stale_reset=True``:
    the filter is reset from the first message that *arrives*, sent at ``start_s - L``
    (must be >= 0 and on the send grid), so the INS starts ``w_nm L`` off (11 mrad about
    the roll axis at the wing rock's peak rate) and P0 does not know it."""

    def __init__(self, duration_s: float, profile: ProfileConfig = WING_ROCK,
                 latency_s: float = LATENCY_S, message_hz: float = MESSAGE_HZ,
                 imu_hz: float = IMU_HZ, start_s: float = 0.0,
                 stale_reset: bool = False) -> None:
        self.profile = Profile(profile)
        self.latency_s = latency_s
        self.start_s = start_s
        self.dt = 1.0 / imu_hz
        k0 = int(round(start_s * imu_hz))
        t, self.dth, self.dv = self.profile.increments(imu_hz, start_s + duration_s)
        self.t = t[k0:] - start_s
        self.dth, self.dv = self.dth[k0:], self.dv[k0:]
        s_reset = start_s - latency_s if stale_reset else start_s
        if stale_reset:
            k = s_reset * message_hz
            assert s_reset >= -1e-9 and abs(k - round(k)) < 1e-6, "reset message off the grid"
        # the messages sent after the reset message, received by the end (filter's clock)
        m = self.profile.messages(message_hz, start_s + float(self.t[-1]),
                                  latency_s=latency_s, time_tag="receive",
                                  sent_after=s_reset)
        self.msg = LinkMessages(count=np.array([len(m)]),
                                receive_time=(m.receive_time - start_s)[None],
                                time_tag=(m.time_tag - start_s)[None],
                                send_time=(m.send_time - start_s)[None],
                                values={k: v[None] for k, v in m.values.items()})
        tr0 = self.profile.sample(np.array([max(s_reset, 0.0)]))
        self.reset_attitude, self.reset_velocity = tr0.C_nb[0], tr0.v_n[0]
        self.reset_position = tr0.position[0]
        # the master's NED rate (relative to n) and acceleration at the reset message
        self.reset_rate_n = tr0.C_nb[0] @ tr0.omega_nb_b[0]
        self.reset_accel_n = self.profile.acceleration(np.array([max(s_reset, 0.0)]))[0]
        self.M = len(m)

    def sample(self, t: float):
        """The truth at the filter's time *t*."""
        return self.profile.sample(np.array([t + self.start_s]))


def run(truth: Truth, seeds, cfg: NavFilterConfig, label: str = "", chunk: int = 5,
        bar=None, compensated_reset: bool = False) -> Run:
    """The filter *cfg* on every seed along *truth*, recorded every *chunk* samples
    (*compensated_reset*: the reset with the master's rate and acceleration,
    :meth:`NavFilterBatch.reset`)."""
    N, K, dt = len(seeds), truth.t.size, truth.dt
    d = draw(seeds, cfg, K, truth.M)
    g, a = cfg.slave_model.gyro, cfg.slave_model.accel
    # slave increments: x_s = C_sm x_b (+ bias dt + white noise)
    dth = np.einsum("nji,kj->nki", d.C_ms, truth.dth) + d.b_g[:, None] * dt \
        + g.noise_density * math.sqrt(dt) * d.w_g
    dv = np.einsum("nji,kj->nki", d.C_ms, truth.dv) + d.b_a[:, None] * dt \
        + a.noise_density * math.sqrt(dt) * d.w_a
    m = truth.msg
    vel = m["velocity"] + d.n_v
    att = dcm_from_rotvec_batch(d.n_a) @ m["attitude"]
    nf = NavFilterBatch(cfg, np.eye(3), N)
    p0 = truth.reset_position
    # the compensated reset: the filter's own (NavFilterBatch.reset with the master's NED
    # rate and acceleration at the message, here the truth's)
    comp = dict(rate_n0=np.repeat(truth.reset_rate_n[None], N, 0),
                accel_n0=np.repeat(truth.reset_accel_n[None], N, 0)) if compensated_reset else {}
    nf.reset(range(N), np.repeat(truth.reset_attitude[None], N, 0),
             truth.reset_velocity[None] + d.e_v0, np.full(N, p0[0]), np.full(N, p0[1]),
             np.full(N, p0[2]), **comp)
    has_L = "latency" in nf.blocks
    ts, lat, lsig, e_case, P_case, dvs, nis = [], [], [], [], [], [], []
    for j in range(0, K, chunk):
        tt = truth.t[j:j + chunk]
        t_from = truth.t[j - 1] if j else -math.inf
        rt = m.receive_time[0]
        cols = np.flatnonzero((rt > t_from + 1e-9) & (rt <= tt[-1] + 1e-9))
        Mc = cols.size
        msgs = LinkMessages(count=np.full(N, Mc, dtype=np.intp),
                            receive_time=np.tile(m.receive_time[0, cols], (N, 1)),
                            time_tag=np.tile(m.time_tag[0, cols], (N, 1)),
                            send_time=np.tile(m.send_time[0, cols], (N, 1)),
                            values={"velocity": vel[:, cols], "attitude": att[:, cols]})
        ups = nf.step(np.tile(tt, (N, 1)), dth[:, j:j + chunk], dv[:, j:j + chunk], msgs)
        s_nis, c_nis = np.zeros(N), np.zeros(N)
        for u in ups:
            np.add.at(s_nis, u.slots, u.nis)
            np.add.at(c_nis, u.slots, 1.0)
        nis.append((s_nis, c_nis))
        tru = truth.sample(float(tt[-1]))
        C_true = tru.C_nb[0][None] @ d.C_ms
        dvs.append(nf.velocity - tru.v_n[0][None])
        ts.append(float(tt[-1]))
        e_case.append(rotvec_from_dcm_batch(np.swapaxes(nf.attitude, 1, 2) @ C_true))
        P_case.append(nf.error_covariance("case"))
        if has_L:
            lat.append(nf.latency.copy())
            s = nf.blocks["latency"].start
            lsig.append(np.sqrt(nf.P[:, s, s]))
        if bar is not None:
            bar.update(1)
    return Run(label, np.array(ts), np.stack(lat, 1) if has_L else None,
               np.stack(lsig, 1) if has_L else None, np.stack(e_case, 1),
               np.stack(P_case, 1), np.stack(dvs, 1),
               np.stack([a for a, _ in nis], 1), np.stack([c for _, c in nis], 1),
               3 * len(cfg.measurements), nf.failed)


# ----------------------------------------------------------------------------- statistics
def recovery_stats(r: Run, t: float, latency_s: float = LATENCY_S,
                   tol: float = TOLERANCE_S) -> dict[str, float]:
    """The latency estimate at time *t* over the seeds (see the module docstring)."""
    k = int(np.argmin(np.abs(r.t - t)))
    est = r.latency[:, k]
    err = est - latency_s
    n = err.size
    mean, rms = float(err.mean()), float(np.sqrt(np.mean(err**2)))
    sd = float(err.std(ddof=1)) if n > 1 else float("nan")
    inside = int(np.sum(np.abs(err) < tol))
    # one-sided 95 % bounds: the spread (chi-square) and |mean| (Student t)
    sd_hi = sd * math.sqrt((n - 1) / stats.chi2.ppf(0.05, n - 1))
    m_hi = abs(mean) + float(stats.t.ppf(0.95, n - 1)) * sd / math.sqrt(n)
    p_lo = float(stats.norm.cdf((tol - m_hi) / sd_hi) - stats.norm.cdf((-tol - m_hi) / sd_hi))
    sig = r.latency_sigma[:, k]
    ne = (err / sig) ** 2
    lo, hi = chi2_interval(1, n, 0.95)
    return {"t_s": float(r.t[k]), "n": n, "estimate_mean_ms": 1e3 * float(est.mean()),
            "error_mean_ms": 1e3 * mean, "error_rms_ms": 1e3 * rms,
            "error_sd_ms": 1e3 * sd, "max_abs_error_ms": 1e3 * float(np.abs(err).max()),
            "inside": inside, "fraction_inside": inside / n,
            "clopper_pearson_lo": float(stats.beta.ppf(0.05, inside, n - inside + 1))
            if inside > 0 else 0.0,
            "gaussian_p_inside_lo": p_lo, "sd_hi_ms": 1e3 * sd_hi, "mean_hi_ms": 1e3 * m_hi,
            "sigma_mean_ms": 1e3 * float(sig.mean()), "nees_latency": float(ne.mean()),
            "nees_lo": lo, "nees_hi": hi}


def attitude_stats(r: Run, t: float, window: float = 2.0) -> dict[str, float]:
    """Case-frame error over the window ``(t - window, t]`` (one wing-rock period: the
    latency's effect oscillates with the roll rate, a snapshot at one phase is not its
    size): RMS over seeds and times per slave axis (x the roll axis, y, z the heading),
    the filter's 1-sigma (RMS over seeds and times), and the seed-mean NEES (3 dof) as
    the window's mean and maximum; the band is the 95 % interval of one seed-mean."""
    k = (r.t > t - window + 1e-9) & (r.t <= t + 1e-9)
    e, P = r.e_case[:, k], r.P_case[:, k]
    n = e.shape[0]
    lo, hi = chi2_interval(3, n, 0.95)
    ne = nees(e, P).mean(0)
    rms = 1e3 * np.sqrt(np.mean(e**2, axis=(0, 1)))
    sig = 1e3 * np.sqrt(np.mean(np.diagonal(P, axis1=-2, axis2=-1), axis=(0, 1)))
    dvw = r.dv[:, k]
    # consistent innovations are white: the window's mean NIS over all updates of all
    # seeds is chi-square(dof * count) / count
    cnt = int(r.nis_count[:, k].sum())
    nis_lo, nis_hi = chi2_interval(r.dof, cnt, 0.95)
    return {"t_s": float(r.t[k][-1]), "window_s": window,
            "dv_rms_ned_mmps": (1e3 * np.sqrt(np.mean(dvw**2, axis=(0, 1)))).tolist(),
            "nis_mean": float(r.nis_sum[:, k].sum() / cnt), "nis_dof": r.dof,
            "nis_count": cnt,
            "nis_lo": nis_lo, "nis_hi": nis_hi,
            "rms_x_mrad": float(rms[0]), "rms_y_mrad": float(rms[1]),
            "rms_z_mrad": float(rms[2]), "sigma_x_mrad": float(sig[0]),
            "sigma_y_mrad": float(sig[1]), "sigma_z_mrad": float(sig[2]),
            "nees_mean": float(ne.mean()), "nees_max": float(ne.max()),
            "nees_lo": lo, "nees_hi": hi}


def paired_difference(on: Run, off: Run, t: float, window: float = 2.0) -> Array:
    """RMS (3,) [rad] over the seeds and the window of ``e_off - e_on``, the same seeds'
    case-frame errors without and with the latency state: the error the latency causes."""
    k = (on.t > t - window + 1e-9) & (on.t <= t + 1e-9)
    d = off.e_case[:, k] - on.e_case[:, k]
    return np.sqrt(np.mean(d**2, axis=(0, 1)))


def paired_velocity_difference(on: Run, off: Run, t: float, window: float = 2.0) -> Array:
    """As :func:`paired_difference` for the velocity error (NED, (3,)) [m/s]."""
    k = (on.t > t - window + 1e-9) & (on.t <= t + 1e-9)
    d = off.dv[:, k] - on.dv[:, k]
    return np.sqrt(np.mean(d**2, axis=(0, 1)))


def time_to_tolerance(r: Run, latency_s: float = LATENCY_S, tol: float = TOLERANCE_S
                      ) -> tuple[float, Array]:
    """The first record time from which every seed stays within *tol* to the end (inf if
    none), and the fraction of seeds within *tol* at each record time (T,)."""
    inside = np.abs(r.latency - latency_s) < tol
    frac = inside.mean(0)
    ok = np.flatnonzero(~inside.all(0))
    if ok.size == 0:
        return float(r.t[0]), frac
    if ok[-1] == r.t.size - 1:
        return math.inf, frac
    return float(r.t[ok[-1] + 1]), frac


def rms_curves(r: Run) -> tuple[Array, Array, Array]:
    """Over the seeds vs time: RMS case-frame error per slave axis (T, 3) and the filter's
    1-sigma (T, 3) [rad], the mean NEES (T,)."""
    e, P = r.e_case, r.P_case
    return (np.sqrt(np.mean(e**2, 0)),
            np.sqrt(np.mean(np.diagonal(P, axis1=-2, axis2=-1), 0)), nees(e, P).mean(0))


# ----------------------------------------------------------------------------- output
def _rows(runs: dict[str, Run], times, row) -> list[str]:
    """A markdown table's rows: ``row(label, run, t)`` for every run and every time in
    *times* the run reached."""
    return [row(lab, r, t) for lab, r in runs.items() for t in times if t <= r.t[-1] + 1e-9]


def _off_minus_on(runs: dict[str, Run], lab: str, r: Run, t: float, paired) -> Array | None:
    """``paired(on, off, t)`` of a "latency off" run *r* and its "latency on" twin in
    *runs* (None: not an off run, or no twin)."""
    kind, state = lab.split(", ")[:2]
    on = f"{kind}, latency on"
    return paired(runs[on], r, t) if state == "latency off" and on in runs else None


def tables(runs: dict[str, Run], times=TIMES_S) -> str:
    def latency_row(lab: str, r: Run, t: float) -> str:
        s = recovery_stats(r, t)
        return (f"| {lab} | {s['t_s']:g} | {s['estimate_mean_ms']:.3f} | "
                f"{s['error_mean_ms']:+.3f} | {s['error_rms_ms']:.3f} | "
                f"{s['max_abs_error_ms']:.3f} | {s['inside']}/{s['n']} | "
                f"{s['clopper_pearson_lo']:.3f} | {s['gaussian_p_inside_lo']:.4f} | "
                f"{s['sigma_mean_ms']:.3f} | {s['nees_latency']:.2f} "
                f"[{s['nees_lo']:.2f}, {s['nees_hi']:.2f}] |")

    def attitude_row(lab: str, r: Run, t: float) -> str:
        s = attitude_stats(r, t)
        d = _off_minus_on(runs, lab, r, t, paired_difference)
        diff = "" if d is None else " / ".join(f"{1e3 * x:.3f}" for x in d)
        return (f"| {lab} | {s['t_s']:g} | {s['rms_x_mrad']:.3f} / {s['rms_y_mrad']:.3f} / "
                f"{s['rms_z_mrad']:.3f} | {s['sigma_x_mrad']:.3f} / {s['sigma_y_mrad']:.3f}"
                f" / {s['sigma_z_mrad']:.3f} | {s['nees_mean']:.2f} / {s['nees_max']:.2f} "
                f"[{s['nees_lo']:.2f}, {s['nees_hi']:.2f}] | {diff} |")

    def velocity_row(lab: str, r: Run, t: float) -> str:
        s = attitude_stats(r, t)
        d = _off_minus_on(runs, lab, r, t, paired_velocity_difference)
        diff = "" if d is None else " / ".join(f"{1e3 * x:.2f}" for x in d)
        v = s["dv_rms_ned_mmps"]
        return (f"| {lab} | {s['t_s']:g} | {v[0]:.2f} / {v[1]:.2f} / {v[2]:.2f} | "
                f"{diff} | {s['nis_mean']:.3f} ({s['nis_dof']}, "
                f"[{s['nis_lo']:.3f}, {s['nis_hi']:.3f}]) |")

    n = next(iter(runs.values())).e_case.shape[0]
    lines = [f"## Latency estimate (truth {1e3 * LATENCY_S:g} ms, {n} seeds)\n",
             "| filter | t [s] | estimate mean [ms] | error mean [ms] | error RMS [ms] | "
             "max abs error [ms] | within 1 ms | 95 % lower bound, Clopper-Pearson | "
             "95 % lower bound, Gaussian | filter 1-sigma mean [ms] | NEES latency "
             "(95 % band) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += _rows({lab: r for lab, r in runs.items() if r.latency is not None}, times,
                   latency_row)
    lines.append("")
    for lab, r in runs.items():
        if r.latency is not None:
            t1, frac = time_to_tolerance(r)
            since = (f"from t = {t1:g} s to the end" if math.isfinite(t1)
                     else "not yet at the end")
            lines.append(f"* {lab}: every seed within 1 ms {since} "
                         f"(records every {r.t[1] - r.t[0]:g} s); fraction within 1 ms at "
                         + ", ".join(f"{t:g} s: {frac[np.argmin(np.abs(r.t - t))]:.2f}"
                                     for t in (1.0, 2.0, 5.0, 10.0, 20.0, 30.0, 60.0)
                                     if t <= r.t[-1] + 1e-9))
    lines += ["", "## Case-frame attitude error, with and without the latency state\n",
              "Over the 2 s (one wing-rock period) before t: RMS over seeds and times per "
              "slave axis (x roll axis, y, z heading) and the filter's 1-sigma; the "
              "seed-mean NEES (3 dof) over the window (mean / max; 95 % band of one "
              "seed-mean); 'off - on': RMS of the paired difference of the same seeds' "
              "errors, the error the latency causes.\n",
              "| filter | t [s] | RMS x / y / z [mrad] | 1-sigma x / y / z [mrad] | "
              "NEES mean / max (95 % band) | off - on x / y / z [mrad] |",
              "|---|---|---|---|---|---|"]
    lines += _rows(runs, times, attitude_row)
    lines += ["", "## Velocity error and innovations\n",
              "Over the same windows: RMS of the INS velocity error `v_hat - v_true` "
              "(N / E / D), the paired off - on difference, the mean NIS of every update "
              "of every seed in the window (95 % band: chi-square of dof x count).\n",
              "| filter | t [s] | dv RMS N / E / D [mm/s] | off - on N / E / D [mm/s] | "
              "NIS mean (dof, 95 % band) |", "|---|---|---|---|---|"]
    lines += _rows(runs, times, velocity_row)
    an = analytic_effect()
    lines += ["", "## Analytic size of a 10 ms latency (first order, peaks of the wing rock)\n",
              f"* attitude match: `L A 2 pi f` = {1e3 * an['attitude_peak_rad']:.2f} mrad "
              f"(RMS {1e3 * an['attitude_rms_rad']:.2f}; 5 ms: "
              f"{1e3 * an['attitude_peak_5ms_rad']:.2f} mrad) at the roll rate's peak "
              f"{an['roll_rate_peak_rad_s']:.3f} rad/s; message noise 0.29 mrad",
              f"* velocity match: `L g tan A` = {1e3 * an['velocity_peak_mps']:.1f} mm/s at "
              f"{an['accel_peak_mps2']:.2f} m/s^2 (RMS {1e3 * an['velocity_rms_mps']:.1f}); "
              f"message noise 50 mm/s",
              f"* NIS excess if the filter absorbed none of it: attitude rows "
              f"{an['nis_excess_attitude']:.0f}, velocity rows "
              f"{an['nis_excess_velocity']:.3f} (`mean(b^2) / sigma^2`)"]
    return "\n".join(lines) + "\n"


def plot(path: Path, runs: dict[str, Run]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(9, 14), sharex=True)
    colors = {"VA": "C0", "V": "C1"}
    for lab, r in runs.items():
        kind = lab.split(",")[0]
        stale = "arrived" in lab
        c = ("C4" if "compensated" in lab else "C2") if stale else colors[kind]
        if r.latency is not None:
            m = 1e3 * r.latency.mean(0)
            s = 1e3 * r.latency_sigma.mean(0)
            for i in range(min(r.latency.shape[0], 20)):
                ax[0].plot(r.t, 1e3 * r.latency[i], color=c, lw=0.3, alpha=0.4)
            ax[0].plot(r.t, m, color=c, lw=1.5, label=f"{lab}: mean over seeds")
            ax[0].fill_between(r.t, m - s, m + s, color=c, alpha=0.2,
                               label=f"{lab}: +- filter 1-sigma")
        rms, sig, ne = rms_curves(r)
        on = "on" in lab
        if stale:
            ax[3].semilogy(r.t, ne, color=c, ls=":", lw=1.2, label=lab)
            continue
        a = ax[1] if kind == "VA" else ax[2]
        for j, (nm, cc) in enumerate((("x (roll axis)", "C3"), ("z (heading)", "C2"))):
            jj = 0 if j == 0 else 2
            a.semilogy(r.t, 1e3 * rms[:, jj], color=cc, ls="-" if on else "--", lw=0.9,
                       label=f"{lab}: {nm} RMS")
            if on:
                a.semilogy(r.t, 1e3 * sig[:, jj], color=cc, ls=":", lw=1.2,
                           label=f"{lab}: {nm} filter 1-sigma")
        ax[3].semilogy(r.t, ne, color=c, ls="-" if on else "--", lw=0.9, label=lab)
    ax[0].axhline(1e3 * LATENCY_S, color="k", lw=0.8)
    ax[0].axhspan(1e3 * (LATENCY_S - TOLERANCE_S), 1e3 * (LATENCY_S + TOLERANCE_S),
                  color="g", alpha=0.1, label="truth +- 1 ms")
    ax[0].set_ylabel("latency estimate [ms]")
    ax[0].set_ylim(4, 18)
    ax[0].legend(fontsize=7)
    for a, kind in ((ax[1], "velocity + attitude"), (ax[2], "velocity")):
        a.set_ylabel(f"case-frame error [mrad]\n{kind} matching")
        a.set_ylim(0.01, 30)
        a.legend(fontsize=7, ncol=2)
    n = next(iter(runs.values())).e_case.shape[0]
    lo, hi = chi2_interval(3, n, 0.95)
    ax[3].axhspan(lo, hi, color="g", alpha=0.15, label=f"95 % band (3 dof, {n} seeds)")
    ax[3].set_ylabel("seed-mean NEES, case frame")
    ax[3].set_xlabel("t [s]")
    ax[3].legend(fontsize=7)
    fig.suptitle(f"Wing rock +-20 deg 0.5 Hz, latency {1e3 * LATENCY_S:g} ms, "
                 f"50 Hz receive-tagged messages, {n} seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def sweep(latencies_s, seeds, duration_s: float, bar=None, times=TIMES_S) -> str:
    """The latency state (VA and V, exact reset) across fixed latencies of the v1 link's
    range: a markdown table of the recovery statistics."""
    lines = [f"## Across the v1 link's latencies ({len(seeds)} seeds, prior 11.5 +- 5 ms)\n",
             "| latency [ms] | filter | t [s] | error mean [ms] | error RMS [ms] | "
             "max abs [ms] | within 1 ms | filter 1-sigma [ms] | NEES latency |",
             "|---|---|---|---|---|---|---|---|---|"]
    for L in latencies_s:
        truth = Truth(duration_s, latency_s=L)
        for lab, meas in (("VA", ("velocity", "attitude")), ("V", ("velocity",))):
            r = run(truth, seeds, latency_config(meas, True), lab, 5, bar)

            def row(lab: str, r: Run, t: float, L: float = L) -> str:
                st = recovery_stats(r, t, latency_s=L)
                return (f"| {1e3 * L:g} | {lab} | {st['t_s']:g} | "
                        f"{st['error_mean_ms']:+.3f} | {st['error_rms_ms']:.3f} | "
                        f"{st['max_abs_error_ms']:.3f} | {st['inside']}/{st['n']} | "
                        f"{st['sigma_mean_ms']:.3f} | {st['nees_latency']:.2f} |")

            lines += _rows({lab: r}, times, row)
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", type=Path, help="results directory")
    p.add_argument("--seeds", type=int, default=50, help="number of seeds")
    p.add_argument("--seed0", type=int, default=16000, help="first seed")
    p.add_argument("--duration", type=float, default=60.0, help="[s]")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--sweep", type=float, nargs="*", default=None, metavar="MS",
                   help="also the recovery at these fixed latencies [ms] (e.g. 3 10 20), "
                   "with --sweep-seeds seeds")
    p.add_argument("--sweep-seeds", type=int, default=20)
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    seeds = list(range(args.seed0, args.seed0 + args.seeds))
    # the stale reset: from the message sent at 0 that arrives at L (the clock starts there)
    stale = Truth(args.duration, start_s=LATENCY_S, stale_reset=True)
    truths = {"exact": Truth(args.duration), "arrived": stale, "compensated": stale}
    chunk = 5
    steps = int(math.ceil(truths["exact"].t.size / chunk))
    runs: dict[str, Run] = {}
    with progress_bar(total=steps * len(CASES), desc="latency MC", unit="step",
                      disable=args.no_progress) as bar:
        for lab, meas, on, reset in CASES:
            runs[lab] = run(truths[reset], seeds, latency_config(meas, on), lab, chunk, bar,
                            compensated_reset=reset == "compensated")
    sweep_text = ""
    if args.sweep:
        steps = int(math.ceil(truths["exact"].t.size / chunk))
        with progress_bar(total=steps * 2 * len(args.sweep), desc="latency sweep",
                          unit="step", disable=args.no_progress) as bar:
            sweep_text = "\n" + sweep([1e-3 * x for x in args.sweep],
                                       seeds[:args.sweep_seeds], args.duration, bar)
    elapsed = time.perf_counter() - t0
    cmd = "python studies/latency.py " + " ".join(sys.argv[1:] if argv is None else argv)
    text = (f"# Latency recovery in the wing rock (issue 16, Must show 3)\n\n`{cmd.strip()}` "
            f"({elapsed:.0f} s; seeds {seeds[0]}..{seeds[-1]})\n\n{tables(runs)}")
    failed = {lab: sum(f is not None for f in r.failed) for lab, r in runs.items()}
    text += sweep_text + f"\nfailed slots: {failed}\n"
    (args.out / "latency.md").write_text(text)
    times = [t for t in TIMES_S if t <= args.duration + 1e-9]
    (args.out / "latency.json").write_text(json.dumps({
        "command": cmd.strip(), "seeds": seeds, "analytic": analytic_effect(),
        "recovery": {lab: [recovery_stats(r, t) for t in times]
                     for lab, r in runs.items() if r.latency is not None},
        "attitude": {lab: [attitude_stats(r, t) for t in times] for lab, r in runs.items()},
        "failed": failed,
    }, indent=1))
    plot(args.out / "latency.png", runs)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
