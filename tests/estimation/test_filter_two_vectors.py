"""Issue 5, "Two vectors": a maneuver that supplies a second, non-collinear match vector.

The thesis' constant-error world (``lipton1967`` preset for slave and master,
rigid mount, no lever arm, no bias states; as ``flights.lipton_scenario`` in
test_filter_validation.py), the filter run on one recorded f16 flight per
case with fresh sensor errors and mounting per seed.  Over 200 seeds the
whole-angle RMS of the final misalignment error must lie between 0.5 and 1.1
times the composite reference, eq. 2.4-95 (``composite_model="thesis"``), of
a :class:`LiptonReference` fed the same flight with the same kind of vectors
the filter matches.

Measured (``python -m pytest tests/estimation/test_filter_two_vectors.py -q -s``
prints them), ratio = RMS / 2.4-95, +- one standard error of the RMS:

======================================  ========  ========  =============  ===========
case (flight 20 s, matching)            RMS       2.4-95    ratio          cones ratio
======================================  ========  ========  =============  ===========
wing rock +-20 deg 0.5 Hz, rate         0.154 mr  0.202 mr  0.76 +- 0.02   0.88
pull-up / push-over 2.5 / 0.2 g, f      0.447 mr  0.497 mr  0.90 +- 0.04   1.14
speed change +30 m/s, f                 0.192 mr  0.319 mr  0.60 +- 0.02   0.75
======================================  ========  ========  =============  ===========

("cones ratio": against the composite of the per-instrument cone model,
``composite_model="cones"``, for information; 2.4-95 is an upper bound of the
thesis' own construction, docs/errata.md §2.)  The filter is below 2.4-95 in
every case: it matches every interval's vector, not only the best pair.  In
the pull-up it is above the cone-model composite, on the yaw axis (0.41 of
0.45 mrad).  Not because the pair's errors are correlated: TRIAD on the
reference's own pair (3.3 and 10.5 m/s^2, 39 deg apart) with the same
simulated sensors and seeds gives 0.32 mrad, below the cones value 0.40 mrad;
an equal-weight Wahba fit of all 200 intervals gives 0.51 mrad.  The filter
(0.45 mrad) lies between the two: it weighs the intervals by an R that
treats each one's constant bias, axis and scale-factor errors as independent
(its final sigma, 0.10 mrad, is 4.5x too small), so -- most likely -- it
averages the push-overs' low-|f| vectors, whose accelerometer-bias direction
error is large and common to all of them, rather than favouring the best.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from alignenv.estimation.lipton_reference import LiptonReference
from alignenv.scenario import AlignmentRun
from alignenv.sim.maneuvers import PullUpPushOver, SpeedChange

from .flights import lipton_scenario, record, recorded_flight

N_SEEDS = 200
CHUNK = 240  # rows per process_rows call (2 s at the f16's 120 Hz)
DURATION = 20.0  # s of flight per case




def _flight(case: str) -> tuple[np.ndarray, np.ndarray]:
    if case == "wing_rock":
        return record("wing_rock", DURATION)
    if case == "pull_up":
        return recorded_flight(PullUpPushOver(), DURATION)
    return recorded_flight(SpeedChange(30.0), DURATION)


def _monte_carlo(case: str, measurements: tuple[str, ...], seed0: int):
    """Final error rotation vectors over N_SEEDS seeds and the references of the flight."""
    first, rows = _flight(case)
    cfg = lipton_scenario(measurements)
    run = AlignmentRun(cfg)
    rates = "angular_rate" in measurements
    forces = "specific_force" in measurements
    refs = {model: LiptonReference(cfg.master.imu, cfg.slave, use_rates=rates,
                                   use_specific_force=forces, composite_model=model)
            for model in ("thesis", "cones")}
    err = np.empty((N_SEEDS, 3))
    for i in range(N_SEEDS):
        run.reset_sensors(np.random.default_rng(seed0 + i), first)
        for k in range(0, rows.shape[0], CHUNK):
            run.process_rows(rows[k:k + CHUNK])
            if i == 0:  # the match vectors hardly depend on the seed: feed one flight's
                for u in run.updates:
                    for ref in refs.values():
                        ref.update(u.f_m, u.omega_m)
        err[i] = run.misalignment_error_axes
    return err, {m: r.value() for m, r in refs.items()}


@pytest.mark.parametrize(("case", "measurements", "kind", "seed0"), [
    ("wing_rock", ("angular_rate",), "omega", 3000),
    ("pull_up", ("specific_force",), "f", 4000),
    ("speed_change", ("specific_force",), "f", 5000),
])
def test_two_vector_rms_within_composite_reference(case, measurements, kind, seed0):
    """Whole-angle RMS over 200 seeds in [0.5, 1.1] x eq. 2.4-95 (module docstring)."""
    err, ref = _monte_carlo(case, measurements, seed0)
    thesis = ref["thesis"]
    # The flight does supply two non-collinear vectors of the matched kind.
    assert thesis.mode == "two_vector"
    assert all(p.kind == kind for p in thesis.pair)
    assert thesis.angle_between > math.radians(20.0)
    e2 = np.sum(err * err, axis=1)
    rms = math.sqrt(float(np.mean(e2)))
    # Standard error of the RMS (delta method): sd(e^2) / (2 sqrt(N) mean(e^2)).  The
    # squared errors of 200 seeds give 2-4 % here, so the measured ratios (module
    # docstring) sit >= 5 standard errors inside [0.5, 1.1]; the first assert below
    # makes sure the sample is that informative.
    rel_se = float(np.std(e2, ddof=1)) / (2.0 * math.sqrt(N_SEEDS) * float(np.mean(e2)))
    ratio = rms / thesis.whole_angle
    print(f"\n{case}: rms {rms * 1e3:.3f} mrad, 2.4-95 {thesis.whole_angle * 1e3:.3f} mrad, "
          f"ratio {ratio:.3f} +- {ratio * rel_se:.3f}, cones ratio "
          f"{rms / ref['cones'].whole_angle:.3f}, pair "
          f"{[(p.kind, p.index, round(p.magnitude, 3)) for p in thesis.pair]} at "
          f"{math.degrees(thesis.angle_between):.1f} deg, per-axis rms "
          f"{np.sqrt(np.mean(err * err, axis=0)) * 1e3} mrad")
    assert rel_se < 0.05, rel_se
    assert 0.5 <= ratio <= 1.1, (ratio, rms, thesis.whole_angle)
