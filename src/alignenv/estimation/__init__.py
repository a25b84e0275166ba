"""alignenv.estimation: what the estimator *assumes* (no gymnasium).

* :mod:`~alignenv.estimation.kalman` -- Kalman primitives as pure functions
  (Van Loan discretization, predict, Joseph-form update with innovation / S /
  NIS, NEES and chi-square intervals);
* :mod:`~alignenv.estimation.closed_form` -- closed-form vector matching
  (azimuth from one horizontal vector, eq. 3.6-4; TRIAD; Wahba by SVD and by
  Davenport's q-method);
* :mod:`~alignenv.estimation.lipton_reference` -- the Lipton (1967) analytic
  misalignment reference along a flight;
* :mod:`~alignenv.estimation.filter` -- the transfer-alignment error-state filter.

Pure estimation: nothing here imports the simulation (JSBSim).  The run that
assembles a flight, the sensors and the filter is :mod:`alignenv.scenario`.

Conventions as in :mod:`alignenv`: SI units, radians, ``C_ab`` maps frame-b
vectors to frame a; the unknown mounting is ``C_ms`` with ``v_m = C_ms @ v_s``.
See ``docs/estimation.md``.
"""

from __future__ import annotations

from .closed_form import (
    azimuth_dcm,
    azimuth_from_channel,
    azimuth_from_horizontal,
    azimuth_rms_error,
    davenport_q,
    triad,
    wahba_loss,
    wahba_svd,
)
from .kalman import (
    UpdateResult,
    chi2_interval,
    floor_covariance,
    nees,
    predict,
    symmetrize,
    update,
    van_loan,
)
from .lipton_reference import (
    LiptonReference,
    LiptonReferenceBatch,
    MatchVector,
    ReferenceValue,
    triad_alpha_coefficients,
)

__all__ = [
    "azimuth_dcm",
    "azimuth_from_channel",
    "azimuth_from_horizontal",
    "azimuth_rms_error",
    "davenport_q",
    "triad",
    "wahba_loss",
    "wahba_svd",
    "UpdateResult",
    "chi2_interval",
    "floor_covariance",
    "nees",
    "predict",
    "symmetrize",
    "update",
    "van_loan",
    "LiptonReference",
    "LiptonReferenceBatch",
    "MatchVector",
    "ReferenceValue",
    "triad_alpha_coefficients",
]
