"""Seeded Monte Carlo validation of the transfer-alignment filter on real JSBSim flights.

Each study flies the f16 once and replays the recorded truth with fresh
sensor errors and mounting per seed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from alignenv.errors import FilterDiverged
from alignenv.estimation.filter import FilterConfig
from alignenv.nav.rotations import rotvec_from_dcm
from alignenv.scenario import AlignmentRun, ScenarioConfig
from alignenv.sensors import FlexureConfig, MasterInsConfig, tactical
from alignenv.theory import vector_match_ms

from .flights import accel_triad_alpha_ms, lipton_scenario, record, replay

G0 = 9.80665




@pytest.fixture(scope="module")
def straight_20s():
    return record("straight", 20.0)


def test_lipton_single_vector(straight_20s):
    """Straight and level, 20 s, specific-force matching: over 200 seeds the RMS error
    perpendicular to f is sqrt(alpha_m^2 + alpha_s^2) (3.6-7) within 10 %, and the
    component about f stays at its prior (the two-vector requirement)."""
    first, rows = straight_20s
    cfg = lipton_scenario()
    run = AlignmentRun(cfg)
    n = 200
    perp2, par = [], []
    f_b = None
    for seed in range(n):
        replay(run, first, rows, seed)
        f_b = run.truth.f_b[-1]
        f_s = run.mounting.C_ms_true.T @ f_b  # the error is in slave axes
        u = f_s / np.linalg.norm(f_s)
        e = run.misalignment_error_axes
        par.append(e @ u)
        perp2.append(float(e @ e - (e @ u) ** 2))
        # The filter itself keeps (within 10 %) the prior about f: JSBSim's level flight
        # turns f by up to 0.46 mrad after the reset, which is all it can learn from.
        P = run.filter.P_mu
        assert math.sqrt(u @ P @ u) > 0.9 * math.radians(1.0)
    alpha_ms = accel_triad_alpha_ms(cfg.slave, f_b)
    phi2 = vector_match_ms(alpha_ms, alpha_ms)
    rms_perp = math.sqrt(np.mean(perp2))
    # 200 two-dof squared errors: the relative standard error of the RMS is about
    # 1/sqrt(2 * 2 * 200) = 3.5 %, so +-10 % is about 3 standard errors.
    assert abs(rms_perp / math.sqrt(phi2) - 1.0) < 0.10, (rms_perp, math.sqrt(phi2))
    # About f: the true misalignment component is untouched, RMS = prior (1 deg);
    # relative standard error 1/sqrt(2 n) = 5 %, tolerance 3 standard errors.
    rms_par = math.sqrt(np.mean(np.square(par)))
    assert abs(rms_par / math.radians(1.0) - 1.0) < 0.15


@pytest.fixture(scope="module")
def wing_rock_60s():
    return record("wing_rock", 60.0)


def test_consistency_nees_nis(wing_rock_60s):
    """Filter model = truth model (white noise, turn-on and Gauss-Markov biases; no axis or
    scale-factor errors, rigid mount): over 100 runs the average NEES of the misalignment
    and the average NIS lie in their two-sided 95 % chi-square intervals at >= 90 % of the
    update times."""
    first, rows = wing_rock_60s
    slave = tactical().only("bias", "noise", "bias_instability")
    master = tactical().only("noise").without("noise").perfect()
    cfg = ScenarioConfig(
        slave=slave, master=MasterInsConfig(imu=master), flexure=FlexureConfig(),
        filter=FilterConfig(states=("accel_bias", "gyro_bias"), slave_model=slave,
                            master_model=master))
    run = AlignmentRun(cfg)
    n_runs, chunk = 100, 240
    n_up = (rows.shape[0] - 1) // run.filter.M  # every update of the flight
    nees = np.zeros(n_up)
    nis = np.zeros(n_up)
    n_z = 6
    for seed in range(n_runs):
        run.reset_sensors(np.random.default_rng(1000 + seed), first)
        k = 0
        for j in range(0, rows.shape[0], chunk):
            run.process_rows(rows[j:j + chunk])
            for u in run.updates:
                if k < n_up:
                    e = rotvec_from_dcm(u.C_ms_est.T @ run.mounting.C_ms_true)
                    nees[k] += e @ np.linalg.solve(u.P_mu, e)
                    nis[k] += u.nis
                    k += 1
    nees /= n_runs
    nis /= n_runs
    lo, hi = (stats.chi2.ppf([0.025, 0.975], 3 * n_runs) / n_runs)
    lo_z, hi_z = (stats.chi2.ppf([0.025, 0.975], n_z * n_runs) / n_runs)
    inside = np.mean((nees > lo) & (nees < hi))
    inside_z = np.mean((nis > lo_z) & (nis < hi_z))
    assert inside >= 0.90, (inside, np.percentile(nees, [5, 50, 95]))
    assert inside_z >= 0.90, (inside_z, np.percentile(nis, [5, 50, 95]))


def test_robust_to_unmodelled_flexure_and_lever_arm_error():
    """Dynamic flexure the filter does not model and a 5 cm lever-arm error: 120 s of
    maneuvering without divergence, covariance positive definite throughout, and the
    estimate far better than the nominal mounting."""
    first, rows = record("rock_turn_sturn", 120.0)
    cfg = ScenarioConfig(flexure=FlexureConfig.flexible(),
                         filter=FilterConfig(lever_arm_m=(-1.05, 2.9, 0.4)))
    run = AlignmentRun(cfg)
    for seed in range(3):
        run.reset_sensors(np.random.default_rng(seed), first)
        for j in range(0, rows.shape[0], 240):
            run.process_rows(rows[j:j + 240])
            assert np.linalg.eigvalsh(run.filter.P).min() > 0.0
        assert run.misalignment_error < 0.2 * run.initial_error
        assert run.misalignment_error < 5e-3


def test_non_finite_measurements_raise_filter_diverged(straight_20s):
    first, rows = straight_20s
    run = AlignmentRun(lipton_scenario())
    run.reset_sensors(np.random.default_rng(0), first)
    run.process_rows(rows[:48])
    bad = np.full((13, 3), np.nan)
    with pytest.raises(FilterDiverged):
        run.filter.add_samples(bad, bad, bad, bad)
