"""v0 unchanged (issue 15): with the defaults (``estimator="v0"``, ``error_frame="case"``)
every registered id flies the episodes recorded before issue 15 (commit ab7b9b1, by
``scripts/record_v0_reference.py``), and the committed default model ends its episodes
where it did then.

Tolerance: rtol 1e-9 and atol 1e-12, the one ``benchmarks/semantics_check.py`` states for
the batched pipeline's refactors (floating-point reassociation only; the largest
difference measured there is 4.4e-10 absolute).  Observations are float32, compared at
float32 resolution; the model's finals at the float32 policy's (``MODEL_RTOL``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
REF = ROOT / "tests" / "data" / "v0_reference_ab7b9b1.npz"
_spec = importlib.util.spec_from_file_location("record_v0_reference",
                                               ROOT / "scripts" / "record_v0_reference.py")
rec = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rec)


@pytest.fixture(scope="module")
def ref():
    with np.load(REF) as z:
        return dict(z)


@pytest.mark.parametrize("i", range(len(rec.CASES)), ids=[f"{c[0]}-{c[1]}" for c in rec.CASES])
@pytest.mark.parametrize("explicit", [False, True], ids=["defaults", "explicit"])
def test_random_action_episodes_are_the_recorded_ones(ref, i, explicit):
    env_id, seed, kw = rec.CASES[i]
    if explicit:
        kw = {**kw, "estimator": "v0", "error_frame": "case"}
    got = rec.random_episode(env_id, seed, kw)
    for k, v in got.items():
        want = ref[f"case{i}/{k}"]
        assert v.shape == want.shape, k
        if k == "obs":
            np.testing.assert_allclose(v, want, rtol=2e-7, atol=1e-7, err_msg=k)
        else:
            np.testing.assert_allclose(v, want, rtol=1e-9, atol=1e-12, err_msg=k)


#: The model's policy is a float32 torch MLP, and its matrix products take a code path
#: that depends on the CPU (MKL's dispatch): on an AMD EPYC (AVX2) the finals differ from
#: the reference, recorded on another machine, by 6.0e-7 relative, and by 7.6e-7 with
#: ``MKL_CBWR=COMPATIBLE`` (2026-12-17).  A few float32 roundings of the actions, carried
#: through 300 closed-loop steps; the env's own arithmetic is held to 1e-9 above.
MODEL_RTOL = 1e-5


def test_the_default_model_ends_where_it_did(ref):
    pytest.importorskip("stable_baselines3")
    np.testing.assert_allclose(rec.model_finals(), ref["model/final"], rtol=MODEL_RTOL,
                               atol=1e-12)
