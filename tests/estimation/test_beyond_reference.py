"""Issue 5, "Beyond the reference" (fast version of studies/beyond_reference.py).

Wing rock +-20 deg at 0.5 Hz for 30 s, then a 45 deg coordinated turn for
30 s; tactical slave, navigation master, rigid mount, no lever arm; filter
with specific-force and angular-rate matching and slave accelerometer and
gyro bias states.  60 seeds (the study uses 100; see docs/estimation.md,
"Beyond the Lipton reference").  What the study shows and this test asserts,
at the end of the 60 s:

1. The RMS error normal to the best single-match vector is below the
   single-match reference Phi_1 = sqrt(E alpha_m^2 + E alpha_s^2) (eq. 3.6-7)
   of that vector: the filter beats one Lipton vector match in the two axes
   that one match bounds (study: 0.80 +- 0.04 of Phi_1).
2. Its whole-angle RMS is below the composite reference, eq. 2.4-95 (study:
   0.77 +- 0.04).  (The whole angle is *not* below Phi_1: 1.10 +- 0.05 in
   the study; not asserted.)

Sample size: the standard error of the RMS over N seeds is about
0.5 / sqrt(N) of the RMS here (9 % at 30 seeds), so 30 seeds cannot show
claim 1 with the 2-SE margin below: a first version with 30 seeds
(7000..7029) measured 0.91 +- 0.08 and failed it; 60 seeds give 7 %.  The study's
no-bias-state contrast (1.5-2x the mean square) is left to the study.

Measured (``python -m pytest tests/estimation/test_beyond_reference.py -q -s``):
normal / Phi_1 = 0.80 +- 0.05, whole / 2.4-95 = 0.78 +- 0.05, whole / Phi_1 = 1.11 +- 0.07
(+- one standard error; about 21 s on the loaded 2-core box).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from .study_module import load_study

N_SEEDS = 60
SEED0 = 7000


@pytest.fixture(scope="module")
def study():
    return load_study("beyond_reference.py", "beyond_reference")


def _rms_and_se(e2: np.ndarray) -> tuple[float, float]:
    """RMS of squared errors and its standard error (delta method, sd(e^2)/(2 sqrt(N) rms))."""
    m = float(np.mean(e2))
    return math.sqrt(m), float(np.std(e2, ddof=1)) / (2.0 * math.sqrt(e2.size * m))


def test_filter_with_bias_states_beats_single_match_reference(study):
    first, rows = study.record_flight(study.MANEUVERS["rock_turn"][1], 60.0)
    seeds = list(range(SEED0, SEED0 + N_SEEDS))
    res, refs = study.run_case(first, rows, study.FILTERS["bias states"], seeds,
                               with_reference=True)
    assert refs is not None and refs.mode[-1] == "two_vector"
    e = res.err[:, -1]
    phi1, u = float(refs.single[-1]), refs.single_dir[-1]
    composite = float(refs.composite[-1])
    whole2 = np.sum(e * e, axis=1)
    normal, normal_se = _rms_and_se(whole2 - (e @ u) ** 2)
    whole, whole_se = _rms_and_se(whole2)
    print(f"\nnormal/Phi_1 {normal / phi1:.3f} +- {normal_se / phi1:.3f}, whole/2.4-95 "
          f"{whole / composite:.3f} +- {whole_se / composite:.3f}, whole/Phi_1 "
          f"{whole / phi1:.3f} +- {whole_se / phi1:.3f}")
    # Tolerances: the references are deterministic (one flight), so the only sampling
    # error is that of the seeds' RMS, estimated from the seeds themselves (about 7 % of
    # the RMS with 60 seeds).  Claims 1 and 2 are one-sided: the RMS plus 2 standard errors
    # (one-sided 98 %) must stay below the reference.
    assert normal + 2.0 * normal_se < phi1, (normal, normal_se, phi1)
    assert whole + 2.0 * whole_se < composite, (whole, whole_se, composite)
