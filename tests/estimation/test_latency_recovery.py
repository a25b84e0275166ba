"""Issue 16, Must show 3: the latency state recovers a fixed 10 ms latency within 1 ms in a
wing rock; without it, the error the latency causes (fast version of studies/latency.py).

Truth: the wing rock +-20 deg, 0.5 Hz (exact increments, the slave's drawn mounting,
biases and white noise as the filter assumes them), perfect master messages at 50 Hz with
the noise of the filter's R, 10 ms latency, receive time tags.  See the study's docstring.

The tolerance of the recovery claim comes from the sample: with the n seeds' error mean m
and standard deviation s, the one-sided 95 % bounds ``s_hi = s sqrt((n - 1) /
chi2_0.05(n - 1))`` and ``|m|_hi = |m| + t_0.95(n - 1) s / sqrt(n)`` give a Gaussian lower
bound on the probability that a seed's latency error is within 1 ms; it must be >= 0.99.
Every seed must also be within 1 ms itself.
"""

from __future__ import annotations

import numpy as np
import pytest

from alignenv.estimation.kalman import chi2_interval

from .study_module import load_study

SEEDS = list(range(16000, 16006))


@pytest.fixture(scope="module")
def study():
    return load_study("latency.py", "latency_study")


@pytest.fixture(scope="module")
def truth(study):
    return study.Truth(10.0)


@pytest.fixture(scope="module")
def va_runs(study, truth):
    """Velocity + attitude matching with and without the latency state, 6 seeds, 10 s."""
    return {on: study.run(truth, SEEDS, study.latency_config(("velocity", "attitude"), on))
            for on in (True, False)}


def test_latency_state_recovers_10_ms_within_1_ms_in_the_wing_rock(study, va_runs):
    r = va_runs[True]
    assert all(f is None for f in r.failed)
    s = study.recovery_stats(r, 10.0)
    print({k: round(v, 5) if isinstance(v, float) else v for k, v in s.items()})
    # every seed within 1 ms at 10 s (measured: max 0.03 ms)
    assert s["inside"] == s["n"], s
    # the sample-size tolerance: P(|dL| < 1 ms) >= 0.99 from the 95 % bounds on the spread
    # and the mean of n = 6 seeds
    assert s["gaussian_p_inside_lo"] >= 0.99, s
    # the filter knows it: 1-sigma well inside the 1 ms, NEES of the latency consistent
    assert s["sigma_mean_ms"] < 1.0 / 3.0, s
    lo, hi = chi2_interval(1, s["n"], 0.99)
    assert lo <= s["nees_latency"] <= hi, s
    # already within 1 ms after 2 s of the wing rock
    k = int(np.argmin(np.abs(r.t - 2.0)))
    assert np.all(np.abs(r.latency[:, k] - study.LATENCY_S) < 1e-3), r.latency[:, k]


def test_without_the_latency_state_the_roll_axis_error_and_the_nees_grow(study, va_runs):
    on, off = va_runs[True], va_runs[False]
    assert all(f is None for f in off.failed)
    a_on, a_off = study.attitude_stats(on, 10.0), study.attitude_stats(off, 10.0)
    d = study.paired_difference(on, off, 10.0)
    an = study.analytic_effect()
    print(a_on, a_off, "off - on [mrad]", 1e3 * d, "analytic peak", an["attitude_peak_rad"])
    # the latency's error: on the roll axis (the wing rock's rate), between a tenth of and
    # the attitude match's own bias L |w| (measured 2.0 mrad RMS against 11 mrad peak);
    # the other axes hardly move (measured 0.03 mrad)
    assert 0.1 * an["attitude_peak_rad"] < d[0] < an["attitude_peak_rad"], d
    assert max(d[1], d[2]) < 0.1 * d[0], d
    assert a_off["rms_x_mrad"] > 2.0 * a_on["rms_x_mrad"], (a_on, a_off)
    # consistent with the state, inconsistent without it (band of the n-seed mean, 99 %)
    lo, hi = chi2_interval(3, len(SEEDS), 0.99)
    assert lo <= a_on["nees_mean"] <= hi, a_on
    assert a_off["nees_max"] > hi, a_off
    assert a_off["nees_mean"] > 1.5 * a_on["nees_mean"], (a_on, a_off)
    # the innovations: consistent with the state (band of all the window's updates),
    # without it the attitude rows carry L w_nm, NIS excess ~ (7.75 / 0.29)^2 = 711 if the
    # filter absorbed none of it (measured ~660)
    assert a_on["nis_lo"] <= a_on["nis_mean"] <= a_on["nis_hi"], a_on
    excess = a_off["nis_mean"] - a_on["nis_mean"]
    assert 0.8 * an["nis_excess_attitude"] < excess < 1.05 * an["nis_excess_attitude"] + 1.0


def test_velocity_matching_without_the_latency_state_carries_the_analytic_nis_excess(
        study, truth):
    """Velocity matching alone: the latency's L a_m (peak 36 mm/s against 50 mm/s noise) is
    orthogonal to the attitude's signature over a wing-rock period (a heading or tilt
    error grows the velocity error as the integral of f x psi, 90 deg out of phase with
    a_m), so the attitude hardly moves (measured 0.1 mrad at 10 s); it shows in the
    innovations: NIS excess (L a_rms / sigma_v)^2 = 0.250."""
    cfg = {on: study.latency_config(("velocity",), on) for on in (True, False)}
    runs = {on: study.run(truth, SEEDS, cfg[on]) for on in (True, False)}
    a_on, a_off = (study.attitude_stats(runs[on], 10.0, window=8.0) for on in (True, False))
    an = study.analytic_effect()
    excess = a_off["nis_mean"] - a_on["nis_mean"]
    # the tolerance: the paired NIS difference of the same seeds' innovations; its noise
    # is below that of one window mean, sd sqrt(2 dof / count) (count = all updates)
    sd = (2.0 * 3 / a_on["nis_count"]) ** 0.5
    print(a_on["nis_mean"], a_off["nis_mean"], excess, an["nis_excess_velocity"], sd)
    assert a_on["nis_lo"] <= a_on["nis_mean"] <= a_on["nis_hi"], a_on
    assert abs(excess - an["nis_excess_velocity"]) < 0.1 * an["nis_excess_velocity"] + 3 * sd
    d = study.paired_difference(runs[True], runs[False], 10.0)
    assert np.all(d < 0.3e-3), d


def test_reset_from_the_first_arrived_message(study):
    """The realistic reset: from the first message that arrives (sent at 0, arriving at
    L), so the INS starts w_nm L = 11 mrad off about the roll axis, which NavFilterBatch's
    P0 does not know (psi0 = C dmu0 exactly).  Still within 1 ms at 10 s in every seed
    (measured -0.19 ms, max 0.23 ms), but biased far beyond the filter's 1-sigma
    (0.017 ms); with the study's compensate_reset (INS carried forward by the nominal
    latency, P0's psi-latency correlation) the recovery is as with the exact reset and
    consistent."""
    truth = study.Truth(10.0, start_s=study.LATENCY_S, stale_reset=True)
    cfg = study.latency_config()
    out = {}
    for comp in (False, True):
        r = study.run(truth, SEEDS, cfg, compensated_reset=comp)
        assert all(f is None for f in r.failed)
        out[comp] = s = study.recovery_stats(r, 10.0)
        print(comp, {k: round(v, 4) if isinstance(v, float) else v for k, v in s.items()})
        assert s["inside"] == s["n"] and s["gaussian_p_inside_lo"] >= 0.99, s
    lo, hi = chi2_interval(1, len(SEEDS), 0.99)
    assert lo <= out[True]["nees_latency"] <= hi, out[True]
    assert out[True]["error_rms_ms"] < 0.5 * out[False]["error_rms_ms"], out


@pytest.mark.slow
def test_full_monte_carlo_latency_recovery(study):
    """The study's 50-seed, 60 s Monte Carlo (~4 min): velocity + attitude matching within
    1 ms at 10, 30 and 60 s in every seed; velocity matching alone at 60 s; without the
    latency state the VA roll-axis error grows."""
    stale = study.Truth(60.0, start_s=study.LATENCY_S, stale_reset=True)
    truths = {"exact": study.Truth(60.0), "arrived": stale, "compensated": stale}
    seeds = list(range(16000, 16050))
    runs = {lab: study.run(truths[reset], seeds, study.latency_config(meas, on), lab,
                           compensated_reset=reset == "compensated")
            for lab, meas, on, reset in study.CASES}
    for t in (10.0, 30.0, 60.0):
        s = study.recovery_stats(runs["VA, latency on"], t)
        assert s["inside"] == s["n"] and s["gaussian_p_inside_lo"] >= 0.99, s
        lo, hi = chi2_interval(1, s["n"], 0.99)
        assert lo <= s["nees_latency"] <= hi, s
    s = study.recovery_stats(runs["V, latency on"], 60.0)
    assert s["fraction_inside"] >= 0.9, s
    for t in (10.0, 30.0, 60.0):
        d = study.paired_difference(runs["VA, latency on"], runs["VA, latency off"], t)
        assert d[0] > 0.1 * study.analytic_effect()["attitude_peak_rad"], d
        for lab in ("VA, latency on, first arrived reset",
                    "VA, latency on, first arrived reset compensated"):
            s = study.recovery_stats(runs[lab], t)
            assert s["inside"] == s["n"] and s["gaussian_p_inside_lo"] >= 0.99, (lab, s)
        s = study.recovery_stats(runs["VA, latency on, first arrived reset compensated"], t)
        assert lo <= s["nees_latency"] <= hi, s
