"""The numbers behind the filter's validation tests (tests/estimation/test_filter_validation.py).

The tests assert bounds; this script prints the measured values they check,
with the tests' own scenarios, flights and seeds (:mod:`alignenv.scenario.validation`), for
docs/estimation.md:

* Lipton single vector (straight and level 20 s, 200 seeds): RMS error normal
  to f against sqrt(alpha_m^2 + alpha_s^2) of the cone model (and of the
  thesis' published Table 2-2 beside it), and the RMS about f against the prior;
* consistency (wing rock 60 s, 100 runs): fraction of the update times (all
  599, as the test) at which the average NEES of mu and the average NIS lie in
  their two-sided 95 % chi-square intervals, and the percentiles of both averages;
* robustness (wing rock + turn + S-turn 120 s, unmodelled flexure and a 5 cm
  lever-arm error, 3 seeds): final error, its ratio to the initial error and
  the smallest eigenvalue of P seen.

    python studies/filter_validation_numbers.py        # ~1 min
    python studies/filter_validation_numbers.py lipton  # one part (lipton, consistency, robustness)
"""

from __future__ import annotations

import math
import sys

import numpy as np
from scipy import stats

from alignenv.estimation.filter import FilterConfig
from alignenv.nav.rotations import rotvec_from_dcm
from alignenv.scenario import AlignmentRun, ScenarioConfig
from alignenv.scenario.validation import (
    CHUNK,
    accel_triad_alpha_ms,
    lipton_scenario,
    record,
    replay,
)
from alignenv.sensors import FlexureConfig, MasterInsConfig, tactical
from alignenv.theory import vector_match_ms


def lipton_single_vector() -> None:
    first, rows = record("straight", 20.0)
    cfg = lipton_scenario()
    run = AlignmentRun(cfg)
    perp2, par, sig_par = [], [], []
    f_b = None
    for seed in range(200):
        replay(run, first, rows, seed)
        f_b = run.truth.f_b[-1]
        f_s = run.mounting.C_ms_true.T @ f_b
        u = f_s / np.linalg.norm(f_s)
        e = run.misalignment_error_axes
        par.append(e @ u)
        perp2.append(float(e @ e - (e @ u) ** 2))
        sig_par.append(math.sqrt(u @ run.filter.P_mu @ u))
    assert f_b is not None
    phi = math.sqrt(vector_match_ms(accel_triad_alpha_ms(cfg.slave, f_b),
                                    accel_triad_alpha_ms(cfg.slave, f_b)))
    a_thesis = accel_triad_alpha_ms(cfg.slave, f_b, "thesis")
    phi_thesis = math.sqrt(2.0 * a_thesis)
    rms_perp = math.sqrt(float(np.mean(perp2)))
    rms_par = math.sqrt(float(np.mean(np.square(par))))
    print("Lipton single vector, straight and level 20 s, 200 seeds")
    print(f"  RMS normal to f {rms_perp * 1e3:.4f} mrad; sqrt(am^2+as^2) cones "
          f"{phi * 1e3:.4f} mrad (ratio {rms_perp / phi:.3f}); thesis Table 2-2 "
          f"{phi_thesis * 1e3:.4f} mrad (ratio {rms_perp / phi_thesis:.3f})")
    print(f"  RMS about f {math.degrees(rms_par):.3f} deg (prior 1 deg); filter sigma about f "
          f"min {math.degrees(min(sig_par)):.3f} deg")


def consistency() -> None:
    """As the test: NEES of mu and NIS averaged over 100 runs at every update of the 60 s."""
    first, rows = record("wing_rock", 60.0)
    slave = tactical().only("bias", "noise", "bias_instability")
    master = tactical().only("noise").without("noise").perfect()
    cfg = ScenarioConfig(
        slave=slave, master=MasterInsConfig(imu=master), flexure=FlexureConfig(),
        filter=FilterConfig(states=("accel_bias", "gyro_bias"), slave_model=slave,
                            master_model=master))
    run = AlignmentRun(cfg)
    n_runs = 100
    n_up = (rows.shape[0] - 1) // run.filter.M  # every update of the flight
    nees = np.zeros(n_up)
    nis = np.zeros(n_up)
    for seed in range(n_runs):
        run.reset_sensors(np.random.default_rng(1000 + seed), first)
        k = 0
        for j in range(0, rows.shape[0], CHUNK):
            run.process_rows(rows[j:j + CHUNK])
            for u in run.updates:
                if k < n_up:
                    e = rotvec_from_dcm(u.C_ms_est.T @ run.mounting.C_ms_true)
                    nees[k] += e @ np.linalg.solve(u.P_mu, e)
                    nis[k] += u.nis
                    k += 1
    nees /= n_runs
    nis /= n_runs
    lo, hi = stats.chi2.ppf([0.025, 0.975], 3 * n_runs) / n_runs
    lo_z, hi_z = stats.chi2.ppf([0.025, 0.975], 6 * n_runs) / n_runs
    print(f"Consistency, wing rock 60 s, {n_runs} runs, all {n_up} updates")
    print(f"  NEES(mu) average inside [{lo:.3f}, {hi:.3f}] at "
          f"{np.mean((nees > lo) & (nees < hi)):.3f} of the times; 5/50/95 % "
          f"{np.round(np.percentile(nees, [5, 50, 95]), 3)}; mean {nees.mean():.3f} (dof 3)")
    print(f"  NIS average inside [{lo_z:.3f}, {hi_z:.3f}] at "
          f"{np.mean((nis > lo_z) & (nis < hi_z)):.3f} of the times; 5/50/95 % "
          f"{np.round(np.percentile(nis, [5, 50, 95]), 3)}; mean {nis.mean():.3f} (dof 6)")


def robustness() -> None:
    first, rows = record("rock_turn_sturn", 120.0)
    cfg = ScenarioConfig(flexure=FlexureConfig.flexible(),
                         filter=FilterConfig(lever_arm_m=(-1.05, 2.9, 0.4)))
    run = AlignmentRun(cfg)
    print("Robustness, wing rock + turn + S-turn 120 s, unmodelled flexure, 5 cm lever-arm error")
    for seed in range(3):
        run.reset_sensors(np.random.default_rng(seed), first)
        lam = math.inf
        for j in range(0, rows.shape[0], CHUNK):
            run.process_rows(rows[j:j + CHUNK])
            lam = min(lam, float(np.linalg.eigvalsh(run.filter.P).min()))
        print(f"  seed {seed}: final error {run.misalignment_error * 1e3:.3f} mrad "
              f"({run.misalignment_error / run.initial_error:.4f} of the initial "
              f"{run.initial_error * 1e3:.2f} mrad), filter sigma {run.filter.sigma * 1e3:.3f} "
              f"mrad, min eig P {lam:.2e}")


PARTS = {"lipton": lipton_single_vector, "consistency": consistency,
         "robustness": robustness}

if __name__ == "__main__":
    names = sys.argv[1:] or list(PARTS)
    if any(n not in PARTS for n in names) or "-h" in names or "--help" in names:
        print(__doc__)
        print(f"usage: python studies/filter_validation_numbers.py [{' | '.join(PARTS)} ...]")
        sys.exit(0 if {"-h", "--help"} & set(names) else 2)
    for name in names:
        PARTS[name]()
