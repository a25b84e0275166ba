"""Property-based checks (hypothesis) of invariances and orderings the thesis states or implies."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from alignenv.theory import composite_misalignment_ms, direction_error_ms, whole_angle
from alignenv.theory.rotations import euler_trace
from alignenv.theory.sensitive_axis import sensitive_axis_ms
from alignenv.theory.tables import ENTRIES
from alignenv.theory.vector_seeker import seeker_mean, seeker_ms

rotvec = st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3)
small = st.floats(1e-7, 1e-2)
angle = st.floats(0.05, np.pi - 0.05)


@settings(max_examples=60, deadline=None)
@given(rotvec, rotvec)
def test_whole_angle_invariant_under_similarity(r, q):
    """2.4-12 to 2.4-15: the trace, hence Phi, is invariant under S R S^-1."""
    R = Rotation.from_rotvec(r).as_matrix()
    Q = Rotation.from_rotvec(q).as_matrix()
    assert abs(whole_angle(Q @ R @ Q.T) - whole_angle(R)) < 1e-9


@settings(max_examples=60, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3))
def test_euler_senses_differ_only_by_the_triple_sine_term(a, b, c):
    """2.4-22 vs 2.4-23."""
    d = euler_trace(a, b, c, "LNM") - euler_trace(a, b, c, "LMN")
    assert abs(d - 2 * np.sin(a) * np.sin(b) * np.sin(c)) < 1e-12


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(ENTRIES), small, st.floats(0, 2 * np.pi),
       st.lists(st.floats(0.01, 1), min_size=3, max_size=3))
def test_published_table_2_2_never_below_cone_model(entry, a, psi2, u):
    method, n = entry
    u = np.asarray(u) / np.linalg.norm(u)
    psi = psi2 if n == 2 else np.arccos(u) if n == 3 else None
    th = sensitive_axis_ms(method, n, a * a, psi)
    co = sensitive_axis_ms(method, n, a * a, psi, model="cones")
    assert co <= th * (1 + 1e-12)
    assert co >= 0.25 * a * a * (1 - 1e-12)


@settings(max_examples=100, deadline=None)
@given(small, small, angle)
def test_composite_orderings(a1, a2, theta):
    """Weighted least squares beats TRIAD; every construction is below the published 2.4-95."""
    m = {k: composite_misalignment_ms(a1 * a1, a2 * a2, theta, model=k)
         for k in ("thesis", "cones", "triad", "optimal")}
    assert m["optimal"] <= m["triad"] * (1 + 1e-12)
    assert max(m["cones"], m["triad"], m["optimal"]) <= m["thesis"] * (1 + 1e-12)


@settings(max_examples=100, deadline=None)
@given(small, small)
def test_seeker_mean_below_rms(aT, aS):
    """Jensen: the mean of alpha (2.4-47) never exceeds its rms (2.4-48)."""
    assert seeker_mean(aT, aS) <= np.sqrt(seeker_ms(aT * aT, aS * aS)) * (1 + 1e-12)
    assert seeker_mean(aT, aS) >= abs(aT - aS) * (1 - 1e-12)


@settings(max_examples=60, deadline=None)
@given(small, st.floats(0, 1e-3), st.floats(0.1, 100.0))
def test_direction_error_scales_with_magnitude(b, s, V):
    """Bias enters as sigma_a0 / V (eqs. 2.4-66, 2.4-78): doubling V and the bias is neutral."""
    kw = dict(sigma_scale=s, psi=np.arccos(np.full(3, 3 ** -0.5)))
    e1 = direction_error_ms("magnitude", 3, sigma_bias=b, magnitude=V, **kw)
    e2 = direction_error_ms("magnitude", 3, sigma_bias=2 * b, magnitude=2 * V, **kw)
    assert abs(e1 - e2) <= 1e-12 * max(e1, 1e-300)
