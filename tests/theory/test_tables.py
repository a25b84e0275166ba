"""Table 2-3 and the combined tables against Monte Carlo of the instrument model, the worked
numbers of §2.4.2.5 and §2.4.2.2, and input validation.

Instrument model (eq. 2.4-55): reading = a0 + (1 + Delta a1) (V . s), with a0 ~ N(0, sigma_a0^2),
Delta a1 ~ N(0, sigma_da1^2), independent across instruments (eq. 2.4-63).
"""

from __future__ import annotations

import numpy as np
import pytest
from theory_mc import angle_between, assert_agrees, on_cone, unit

from alignenv.theory import direction_error_ms
from alignenv.theory.constants import G0, MRAD
from alignenv.theory.tables import measurement_table, transducer_ms
from alignenv.theory.vector_seeker import (
    orientation_gain_limit,
    pair_direction_ms,
    triad_direction_ms,
    triad_error_vector_ms,
    triad_magnitude_ms,
    triad_magnitude_ratio,
)

N = 200_000
E1, E2, E3 = np.eye(3)
CENTER = np.full(3, 1 / np.sqrt(3))
GENERIC = unit(np.array([0.3, 0.5, 0.81]))
# Lipton's catalogue accelerometer (§2.4.2.5)
SA, B, S = 0.1 * MRAD, 5e-5 * G0, 1e-4


def triad_sim(rng, u, V, sb, ss, asa=0.0):
    """Indicated vector of a triad with biases, scale factors and (optionally) axis cones."""
    axes = [on_cone(rng, np.broadcast_to(e, (N, 3)), np.full(N, asa)) for e in (E1, E2, E3)]
    Vv = V * u
    ind = np.stack([rng.normal(0, sb, N) + (1 + rng.normal(0, ss, N)) * (ax @ Vv)
                    for ax in axes], axis=-1)
    return ind, Vv


@pytest.mark.parametrize("u", [CENTER, E1, GENERIC], ids=["center", "axis", "generic"])
def test_triad_direction_eq_2_4_66(rng, u):
    ind, Vv = triad_sim(rng, u, G0, B, S)
    x = angle_between(ind, np.broadcast_to(Vv, ind.shape)) ** 2
    assert_agrees(x, triad_direction_ms(B, S, G0, np.arccos(u)), "2.4-66")


@pytest.mark.parametrize("u", [CENTER, E1, GENERIC], ids=["center", "axis", "generic"])
def test_triad_magnitude_and_constraint_eqs_2_4_67_to_69(rng, u):
    ind, Vv = triad_sim(rng, u, G0, B, S)
    mag = (np.linalg.norm(ind, axis=-1) - G0) ** 2
    vec = np.sum((ind - Vv) ** 2, axis=-1)
    psi = np.arccos(u)
    assert_agrees(mag, triad_magnitude_ms(B, S, G0, psi), "2.4-67")
    assert_agrees(vec, triad_error_vector_ms(B, S, G0), "2.4-68")
    # 2.4-69 is an identity between the three formulas
    np.testing.assert_allclose(triad_error_vector_ms(B, S, G0),
                               G0 ** 2 * triad_direction_ms(B, S, G0, psi)
                               + triad_magnitude_ms(B, S, G0, psi), rtol=1e-12)


@pytest.mark.parametrize("psi", [0.0, np.pi / 6, np.pi / 4])
def test_pair_in_plane_direction_eq_2_4_71(rng, psi):
    V = G0
    m1 = rng.normal(0, B, N) + (1 + rng.normal(0, S, N)) * V * np.cos(psi)
    m2 = rng.normal(0, B, N) + (1 + rng.normal(0, S, N)) * V * np.sin(psi)
    x = (np.arctan2(m2, m1) - psi) ** 2
    assert_agrees(x, pair_direction_ms(B, S, V, psi), "2.4-71")


def _null_pair_vector(s1, s2, t1, t2):
    """Unit V with V . s1 = t1, V . s2 = t2 on the +(s1 x s2) side (reciprocal basis)."""
    n = unit(np.cross(s1, s2))
    c = np.sum(s1 * s2, axis=-1)
    den = 1 - c * c
    x = (t1 - c * t2) / den
    y = (t2 - c * t1) / den
    inplane = x[:, None] * s1 + y[:, None] * s2
    w = np.sqrt(1 - np.sum(inplane ** 2, axis=-1))
    return inplane + w[:, None] * n


def test_null_pair_eq_2_4_78_exact_nulling(rng):
    """Both instruments null: a0 + a1 (V . s) = 0 exactly; the observer reads V along e1 x e2."""
    V = G0
    t1 = -rng.normal(0, B, N) / ((1 + rng.normal(0, S, N)) * V)
    t2 = -rng.normal(0, B, N) / ((1 + rng.normal(0, S, N)) * V)
    v = _null_pair_vector(np.broadcast_to(E1, (N, 3)), np.broadcast_to(E2, (N, 3)), t1, t2)
    x = angle_between(v, E3) ** 2
    assert_agrees(x, transducer_ms("null", 2, sigma_bias=B, magnitude=V), "2.4-78")


def test_null_single_eq_2_4_73(rng):
    V = G0
    a0, d1 = rng.normal(0, B, N), rng.normal(0, S, N)
    tilt = np.arcsin(-a0 / ((1 + d1) * V))
    assert_agrees(tilt ** 2, transducer_ms("null", 1, sigma_bias=B, magnitude=V), "2.4-73")


def test_full_null_pair_model_matches_cones_total(rng):
    """Biases, scale factors and sensitive-axis cones together (what alignenv's simulation
    does): the total agrees with ``sensitive_axis_model="cones"`` and excludes the published."""
    V = G0
    s1 = on_cone(rng, np.broadcast_to(E1, (N, 3)), np.full(N, SA))
    s2 = on_cone(rng, np.broadcast_to(E2, (N, 3)), np.full(N, SA))
    t1 = -rng.normal(0, B, N) / ((1 + rng.normal(0, S, N)) * V)
    t2 = -rng.normal(0, B, N) / ((1 + rng.normal(0, S, N)) * V)
    x = angle_between(_null_pair_vector(s1, s2, t1, t2), E3) ** 2
    kw = dict(sigma_bias=B, sigma_scale=S, magnitude=V, alpha_sa_ms=SA ** 2)
    assert_agrees(x, direction_error_ms("null", 2, **kw, sensitive_axis_model="cones"), "cones")
    m = x.mean()
    assert abs(m - direction_error_ms("null", 2, **kw)) > 10 * x.std() / np.sqrt(N)


@pytest.mark.parametrize("u", [CENTER, E1], ids=["center", "axis"])
def test_full_triad_model_matches_cones_total(rng, u):
    ind, Vv = triad_sim(rng, u, G0, B, S, asa=SA)
    x = angle_between(ind, np.broadcast_to(Vv, ind.shape)) ** 2
    kw = dict(sigma_bias=B, sigma_scale=S, magnitude=G0, alpha_sa_ms=SA ** 2, psi=np.arccos(u))
    assert_agrees(x, direction_error_ms("magnitude", 3, **kw, sensitive_axis_model="cones"),
                  "triad cones")


# ----------------------------------------------------------------- worked numbers
def test_worked_example_section_2_4_2_5_null_seeking():
    """§2.4.2.5: alpha_sa = 0.1 mr, sigma_a0 = 5e-5 g, sigma_da1 = 1e-4 g/g give
    'alpha_rms = 0.158 mr for null-seeking'."""
    ms = direction_error_ms("null", 2, sigma_bias=B, sigma_scale=S, magnitude=G0,
                            alpha_sa_ms=SA ** 2)
    assert round(np.sqrt(ms) / MRAD, 3) == 0.158


def test_worked_example_section_2_4_2_5_triad():
    """§2.4.2.5: 'alpha_rms = 0.163 mr max, 0.141 mr min for a triad'."""
    kw = dict(sigma_bias=B, sigma_scale=S, magnitude=G0, alpha_sa_ms=SA ** 2)
    mx = direction_error_ms("magnitude", 3, psi=np.arccos(CENTER), **kw)
    mn = direction_error_ms("magnitude", 3, psi=np.arccos(E1), **kw)
    assert round(np.sqrt(mx) / MRAD, 3) == 0.163
    assert round(np.sqrt(mn) / MRAD, 3) == 0.141
    # the extremes are the extremes over all orientations (sampled)
    rng = np.random.default_rng(1)
    u = np.abs(unit(rng.standard_normal((2000, 3))))
    allv = np.sqrt(direction_error_ms("magnitude", 3, psi=np.arccos(u), **kw)) / MRAD
    assert allv.max() <= np.sqrt(mx) / MRAD + 1e-12 and allv.min() >= np.sqrt(mn) / MRAD - 1e-12


def test_worked_example_cone_model_values():
    """The same example with the cone-model Table 2-2 (documented in docs/errata.md)."""
    kw = dict(sigma_bias=B, sigma_scale=S, magnitude=G0, alpha_sa_ms=SA ** 2,
              sensitive_axis_model="cones")
    assert round(np.sqrt(direction_error_ms("null", 2, **kw)) / MRAD, 3) == 0.122
    c = np.sqrt(direction_error_ms("magnitude", 3, psi=np.arccos(CENTER), **kw)) / MRAD
    a = np.sqrt(direction_error_ms("magnitude", 3, psi=np.arccos(E1), **kw)) / MRAD
    assert (round(c, 3), round(a, 3)) == (0.135, 0.122)


def test_orientation_statements_section_2_4_2_2():
    """'at least a 10% reduction of E(alpha_T^2) ... provided sigma_a0/V <= sqrt(3) sigma_da1'
    (triad) and '<= 2.12 sigma_da1' (pair); pair maximum '(sigma_a0/V)^2 + 1/2 sigma_da1^2'."""
    assert round(orientation_gain_limit(2), 2) == 2.12
    s = 1e-4
    for n, psi_max, psi_min in ((3, np.arccos(CENTER), np.arccos(E1)), (2, np.pi / 4, 0.0)):
        f = pair_direction_ms if n == 2 else triad_direction_ms
        b_lim = orientation_gain_limit(n) * s
        for b, more in ((0.9 * b_lim, True), (1.1 * b_lim, False)):
            hi, lo = f(b, s, 1.0, psi_max), f(b, s, 1.0, psi_min)
            assert bool((hi - lo) / hi >= 0.1) is more
    np.testing.assert_allclose(pair_direction_ms(2e-5, s, 1.0, np.pi / 4), 4e-10 + 0.5 * s * s)


def test_triad_versus_single_instrument_eq_2_4_70():
    """Figure 2-20 text: ratio 1 with an instrument on the vector; up to a factor of three
    better at the triad's centre for predominant scale factor error."""
    np.testing.assert_allclose(triad_magnitude_ratio(np.array([0.0, 1.0, 100.0]),
                                                     np.arccos(E1)), 1.0)
    assert triad_magnitude_ratio(1e6, np.arccos(CENTER)) == pytest.approx(1 / 3, rel=1e-6)


def test_triad_axis_case_equals_null_pair():
    """§2.4.2.2: with V along an axis 2.4-66 reduces to 2 (sigma_a0/V)^2 = eq. 2.4-78."""
    assert triad_direction_ms(B, S, G0, np.arccos(E3)) == pytest.approx(
        transducer_ms("null", 2, sigma_bias=B, magnitude=G0), rel=1e-12)


def test_measurement_table_rows():
    rows = measurement_table(sigma_bias=B, sigma_scale=S, magnitude=G0, alpha_sa_ms=SA ** 2,
                             alpha_t_ms=1e-8)
    assert len(rows) == 7
    m1 = [r for r in rows if (r["method"], r["n"]) == ("magnitude", 1)][0]
    assert m1["t"] is None and m1["total_thesis"] is None
    n2 = [r for r in rows if (r["method"], r["n"]) == ("null", 2)][0]
    assert n2["sa_thesis"] == pytest.approx(2 * n2["sa_cones"])


# ----------------------------------------------------------------- validation
@pytest.mark.parametrize(("method", "n", "match"), [
    ("null", 3, "empty entry"), ("angle", 3, "empty entry"),
    ("magnitude", 1, "Indeterminate"), ("magnitude", 4, "n_sensors"), ("sextant", 2, "method"),
])
def test_invalid_table_entries(method, n, match):
    with pytest.raises(ValueError, match=match):
        direction_error_ms(method, n, sigma_bias=B, sigma_scale=S, magnitude=G0,
                           psi=np.arccos(CENTER), alpha_t_ms=1e-8)


def test_invalid_parameters():
    kw = dict(sigma_bias=B, sigma_scale=S, magnitude=G0)
    with pytest.raises(ValueError, match="sigma_bias.*negative"):
        direction_error_ms("null", 2, sigma_bias=-1.0, sigma_scale=S, magnitude=G0)
    with pytest.raises(ValueError, match="alpha_sa_ms.*negative"):
        direction_error_ms("null", 2, **kw, alpha_sa_ms=-1e-8)
    with pytest.raises(ValueError, match="magnitude.*> 0"):
        direction_error_ms("null", 2, sigma_bias=B, sigma_scale=S, magnitude=0.0)
    with pytest.raises(ValueError, match="sum cos"):
        direction_error_ms("magnitude", 3, **kw, psi=np.array([0.1, 0.2, 0.3]))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        direction_error_ms("magnitude", 3, **kw, psi=np.array([0.1, 0.2]))
    with pytest.raises(ValueError, match="psi=None"):
        direction_error_ms("magnitude", 2, **kw)
    with pytest.raises(ValueError, match="alpha_t_ms"):
        direction_error_ms("angle", 2, **kw)
    with pytest.raises(ValueError, match="finite"):
        direction_error_ms("null", 2, sigma_bias=np.nan, sigma_scale=S, magnitude=G0)


def test_vectorized_over_psi():
    u = unit(np.random.default_rng(3).random((5, 3)))
    out = direction_error_ms("magnitude", 3, sigma_bias=B, sigma_scale=S, magnitude=G0,
                             psi=np.arccos(u), alpha_sa_ms=SA ** 2)
    assert out.shape == (5,)
    assert isinstance(direction_error_ms("null", 2, sigma_bias=B, sigma_scale=S, magnitude=G0),
                      float)


def test_eq_2_4_66_fourth_order_terms_stay_below_1_percent():
    """Documented: dropping fourth-order terms in 2.4-66 costs < 1 % even at
    sigma_a0/V = sigma_da1 = 0.1 (triad centre); the bound is 1 % plus 4 standard errors."""
    rng = np.random.default_rng(5)
    n, x = 1_000_000, 0.1
    u = CENTER
    ind = rng.normal(0, x, (n, 3)) + (1 + rng.normal(0, x, (n, 3))) * u
    a2 = angle_between(ind, np.broadcast_to(u, ind.shape)) ** 2
    f = triad_direction_ms(x, x, 1.0, np.arccos(u))
    assert abs(a2.mean() / f - 1) < 0.01 + 4 * a2.std() / np.sqrt(n) / f
