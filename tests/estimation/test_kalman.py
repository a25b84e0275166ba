"""Kalman primitives: Van Loan against closed forms and quadrature, exact posteriors, the
Joseph update's innovation / S / NIS, consistency statistics, and 10^5 ill-conditioned
updates that must keep P symmetric positive definite."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from scipy.stats import chi2

from alignenv.errors import ConfigError, FilterDiverged
from alignenv.estimation.kalman import (
    chi2_interval,
    floor_covariance,
    floor_covariance_batch,
    nees,
    predict,
    update,
    update_batch,
    van_loan,
)

# expm (Pade 13 with scaling and squaring) is accurate to a few ulps times the
# norm of its argument; the matrices below have norms <= 10, so 1e-12 relative
# leaves a margin of ~1e3 over rounding.
RTOL_EXACT = 1e-12


def _spd(rng: np.random.Generator, n: int, cond: float = 10.0) -> np.ndarray:
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    lam = np.geomspace(1.0, cond, n)
    return (Q * lam) @ Q.T


# ----------------------------------------------------------------- Van Loan
@pytest.mark.parametrize("dt", [0.01, 0.1, 1.0, 3.0])
def test_van_loan_constant_velocity_closed_form(dt: float) -> None:
    """White acceleration of PSD q on a constant-velocity model:
    Phi = [[1, dt], [0, 1]], Qd = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]."""
    q = 0.7
    F = np.array([[0.0, 1.0], [0.0, 0.0]])
    G = np.array([[0.0], [1.0]])
    Phi, Qd = van_loan(F, G, [[q]], dt)
    np.testing.assert_allclose(Phi, [[1.0, dt], [0.0, 1.0]], rtol=RTOL_EXACT, atol=1e-15)
    expected = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    np.testing.assert_allclose(Qd, expected, rtol=RTOL_EXACT)


@pytest.mark.parametrize("dt, tau", [(0.1, 100.0), (0.1, 0.5), (2.0, 1.0)])
def test_van_loan_first_order_gauss_markov(dt: float, tau: float) -> None:
    """dx = -x/tau dt + dw, PSD 2 sigma^2 / tau: Phi = e^(-dt/tau), Qd = sigma^2 (1 - e^(-2dt/tau))
    (the stationary variance sigma^2 is preserved)."""
    sigma = 3e-4
    Phi, Qd = van_loan([[-1.0 / tau]], None, [[2 * sigma ** 2 / tau]], dt)
    np.testing.assert_allclose(Phi, [[np.exp(-dt / tau)]], rtol=RTOL_EXACT)
    np.testing.assert_allclose(Qd, [[sigma ** 2 * -np.expm1(-2 * dt / tau)]], rtol=1e-10)


def test_van_loan_against_quadrature() -> None:
    """A random stable 4-state model with a 2-input G: Qd = int_0^dt e^(Fs) G Q G^T e^(F^T s) ds
    by adaptive quadrature (tolerance 1e-13 relative), Phi = expm(F dt)."""
    rng = np.random.default_rng(4)
    F = rng.standard_normal((4, 4)) - 2.0 * np.eye(4)
    G = rng.standard_normal((4, 2))
    Q = _spd(rng, 2)
    dt = 0.3
    Phi, Qd = van_loan(F, G, Q, dt)

    def integrand(s: float) -> np.ndarray:
        E = scipy.linalg.expm(F * s)
        return E @ G @ Q @ G.T @ E.T

    ref, _ = scipy.integrate.quad_vec(integrand, 0.0, dt, epsrel=1e-13)
    np.testing.assert_allclose(Phi, scipy.linalg.expm(F * dt), rtol=1e-12)
    np.testing.assert_allclose(Qd, ref, rtol=1e-9, atol=1e-14 * np.abs(ref).max())
    assert np.array_equal(Qd, Qd.T)


def test_van_loan_validation() -> None:
    with pytest.raises(ConfigError, match="dt"):
        van_loan(np.eye(2), None, np.eye(2), 0.0)
    with pytest.raises(ConfigError, match="Q has shape"):
        van_loan(np.eye(2), np.ones((2, 1)), np.eye(2), 0.1)


# ----------------------------------------------------------------- predict / update
def test_predict_is_the_definition() -> None:
    rng = np.random.default_rng(1)
    P, Qd = _spd(rng, 5), 0.01 * _spd(rng, 5)
    Phi, x = rng.standard_normal((5, 5)), rng.standard_normal(5)
    x1, P1 = predict(x, P, Phi, Qd)
    np.testing.assert_allclose(x1, Phi @ x, rtol=1e-14)
    np.testing.assert_allclose(P1, Phi @ P @ Phi.T + Qd, rtol=1e-12)
    assert np.array_equal(P1, P1.T)


def test_scalar_update_exact_posterior() -> None:
    """x ~ N(m0, p0), z = x + v, v ~ N(0, r): mean m0 + p0 (z - m0)/(p0 + r),
    variance p0 r / (p0 + r); innovation z - m0, S = p0 + r, NIS (z - m0)^2 / (p0 + r)."""
    m0, p0, r, z = 1.5, 4.0, 0.25, 2.7
    res = update(np.array([m0]), np.array([[p0]]), [z], [[1.0]], [[r]])
    assert res.x[0] == pytest.approx(m0 + p0 * (z - m0) / (p0 + r), rel=1e-15)
    assert res.P[0, 0] == pytest.approx(p0 * r / (p0 + r), rel=1e-14)
    assert res.innovation[0] == pytest.approx(z - m0, rel=1e-15)
    assert res.S[0, 0] == pytest.approx(p0 + r, rel=1e-15)
    assert res.nis == pytest.approx((z - m0) ** 2 / (p0 + r), rel=1e-14)


def test_sequential_updates_equal_batch_information_form() -> None:
    """Linear Gaussian model: updating with k measurements one after another gives the batch
    posterior P^-1 = P0^-1 + sum H_k^T R_k^-1 H_k, x = P (P0^-1 x0 + sum H_k^T R_k^-1 z_k)."""
    rng = np.random.default_rng(2)
    n = 6
    x0, P0 = rng.standard_normal(n), _spd(rng, n, cond=100.0)
    info = np.linalg.solve(P0, np.eye(n))
    vec = np.linalg.solve(P0, x0)
    x, P = x0, P0
    for k in range(8):
        m = 1 + k % 3
        H = rng.standard_normal((m, n))
        R = _spd(rng, m, cond=5.0) * 0.1
        z = rng.standard_normal(m)
        x, P = update(x, P, z, H, R)[:2]
        info += H.T @ np.linalg.solve(R, H)
        vec += H.T @ np.linalg.solve(R, z)
    P_batch = np.linalg.solve(info, np.eye(n))
    np.testing.assert_allclose(P, P_batch, rtol=1e-9, atol=1e-12 * np.abs(P_batch).max())
    np.testing.assert_allclose(x, P_batch @ vec, rtol=1e-9, atol=1e-12)


def test_update_innovation_S_nis_and_diagonal_R() -> None:
    """innovation = z - H x, S = H P H^T + R, NIS = y^T S^-1 y (checked with a direct solve);
    a (m,) R means diag(R); the Joseph form equals (I - K H) P at the optimal gain."""
    rng = np.random.default_rng(3)
    n, m = 7, 3
    x, P = rng.standard_normal(n), _spd(rng, n)
    H, z = rng.standard_normal((m, n)), rng.standard_normal(m)
    r = np.array([0.1, 0.2, 0.3])
    res = update(x, P, z, H, r)
    S = H @ P @ H.T + np.diag(r)
    y = z - H @ x
    np.testing.assert_allclose(res.innovation, y, rtol=1e-14)
    np.testing.assert_allclose(res.S, S, rtol=1e-14)
    assert res.nis == pytest.approx(float(y @ np.linalg.solve(S, y)), rel=1e-12)
    K = np.linalg.solve(S, H @ P).T
    np.testing.assert_allclose(res.P, (np.eye(n) - K @ H) @ P, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(res.x, x + K @ y, rtol=1e-12)
    assert np.array_equal(res.P, res.P.T)
    with pytest.raises(ConfigError, match="R has shape"):
        update(x, P, z, H, np.eye(2))


def test_nis_is_chi_square_for_a_consistent_model() -> None:
    """Draw x_true ~ N(x, P), z = H x_true + v: the NIS is chi-square(m).  The mean over N = 4000
    draws must lie in the two-sided 99.9 % interval of the average of N chi-square(m) values
    (a correct NIS fails with probability 1e-3; the test is seeded)."""
    rng = np.random.default_rng(5)
    n, m, N = 5, 3, 4000
    x, P = rng.standard_normal(n), _spd(rng, n)
    H = rng.standard_normal((m, n))
    R = _spd(rng, m) * 0.5
    Lp, Lr = np.linalg.cholesky(P), np.linalg.cholesky(R)
    vals = np.empty(N)
    for k in range(N):
        z = H @ (x + Lp @ rng.standard_normal(n)) + Lr @ rng.standard_normal(m)
        vals[k] = update(x, P, z, H, R).nis
    lo, hi = chi2_interval(m, N, level=0.999)
    assert lo <= vals.mean() <= hi
    # and a wrong S (R halved, so S too small) is caught by the same interval
    R_wrong = 0.5 * R
    bad = np.array([update(x, P, H @ (x + Lp @ rng.standard_normal(n))
                           + Lr @ rng.standard_normal(m), H, R_wrong).nis for _ in range(N)])
    assert bad.mean() > hi


# ----------------------------------------------------------------- NEES / chi-square
def test_nees_and_chi2_interval() -> None:
    rng = np.random.default_rng(6)
    n = 4
    P = _spd(rng, n, cond=1e3)
    e = rng.standard_normal(n)
    assert nees(e, P) == pytest.approx(float(e @ np.linalg.solve(P, e)), rel=1e-12)
    E = rng.standard_normal((10, n))
    np.testing.assert_allclose(nees(E, P), [nees(v, P) for v in E], rtol=1e-13)
    Ps = np.stack([_spd(rng, n) for _ in range(10)])
    np.testing.assert_allclose(nees(E, Ps), [nees(v, Q) for v, Q in zip(E, Ps, strict=True)],
                               rtol=1e-13)
    # chi-square quantiles: one run of dof 1 at 95 %, and the average over runs narrows
    lo, hi = chi2_interval(1, 1, 0.95)
    assert (lo, hi) == pytest.approx((chi2.ppf(0.025, 1), chi2.ppf(0.975, 1)), rel=1e-12)
    lo100, hi100 = chi2_interval(3, 100)
    assert lo100 < 3.0 < hi100 and hi100 - lo100 < 1.0
    # errors drawn from N(0, P): the mean NEES over 2000 draws in the 99.9 % interval
    draws = (np.linalg.cholesky(P) @ rng.standard_normal((n, 2000))).T
    lo, hi = chi2_interval(n, 2000, 0.999)
    assert lo <= nees(draws, P).mean() <= hi
    for bad in ((0, 1), (1, 0)):
        with pytest.raises(ConfigError):
            chi2_interval(*bad)


# ----------------------------------------------------------------- positive definiteness
def test_floor_is_unit_invariant_and_raises_only_small_eigenvalues() -> None:
    """A correlation matrix with eigenvalue 1e-15 is lifted to the floor; rescaling the states
    (D P D) commutes with the floor; a well-conditioned P is returned unchanged."""
    rng = np.random.default_rng(7)
    n = 5
    Qm, _ = np.linalg.qr(rng.standard_normal((n, n)))
    rho = (Qm * np.array([1e-15, 0.5, 1.0, 1.5, 2.0])) @ Qm.T
    d = np.sqrt(np.diag(rho))
    rho = rho / np.outer(d, d)
    D = np.diag([1e-8, 1.0, 1e3, 1e-4, 10.0])
    P = D @ rho @ D
    Pf = floor_covariance(P, 1e-12)
    Df = np.sqrt(np.diag(Pf))
    lam = np.linalg.eigvalsh(Pf / np.outer(Df, Df))
    assert lam.min() >= 1e-12
    np.testing.assert_allclose(Pf, D @ floor_covariance(rho, 1e-12) @ D, rtol=1e-10)
    P_ok = _spd(rng, n)
    P_ok = 0.5 * (P_ok + P_ok.T)
    assert np.array_equal(floor_covariance(P_ok), P_ok)
    for bad in (np.full((2, 2), np.nan), np.array([[1.0, np.nan], [np.nan, 1.0]]),
                np.array([[np.inf, 0.0], [0.0, 1.0]])):
        with pytest.raises(FilterDiverged):
            floor_covariance(bad)
    with pytest.raises(FilterDiverged):
        update(np.zeros(2), np.eye(2), [np.nan], [[1.0, 0.0]], [1.0])


def test_ill_conditioned_updates_keep_P_symmetric_positive_definite() -> None:
    """10^5 updates of an 8-state model (4 constant-velocity pairs, process noise every 10th
    step): each update has 3 rows, two of them nearly collinear (they differ by 1e-7), and R
    drawn log-uniformly over 1e-12 .. 1e6 per row.  After every update P must be exactly
    symmetric, pass a Cholesky factorisation and have a positive smallest eigenvalue.  The run
    must actually be ill-conditioned (correlation condition number above 1e8 at some step),
    otherwise the test would prove nothing.  Runtime about 5 s (2-core box)."""
    rng = np.random.default_rng(8)
    n, m, N = 8, 3, 100_000
    Fb = np.array([[0.0, 1.0], [0.0, 0.0]])
    F = scipy.linalg.block_diag(*[Fb] * 4)
    G = np.zeros((n, 4))
    G[1::2] = np.eye(4)
    Phi, Qd = van_loan(F, G, np.diag([1e-2, 1.0, 1e2, 1e-4]), 1.0)
    x, P = np.zeros(n), np.diag(np.geomspace(1e-6, 1e6, n))
    h1 = rng.standard_normal((N, n))
    h2 = h1 + 1e-7 * rng.standard_normal((N, n))
    h3 = rng.standard_normal((N, n))
    Hs = np.stack([h1, h2, h3], axis=1)
    Rs = 10.0 ** rng.uniform(-12.0, 6.0, (N, m))
    zs = rng.standard_normal((N, m))
    Ps = np.empty((N, n, n))
    nis = np.empty(N)
    all_symmetric = True
    for k in range(N):
        if k % 10 == 0:
            x, P = predict(x, P, Phi, Qd)
        res = update(x, P, zs[k], Hs[k], Rs[k])
        x, P = res.x, res.P
        all_symmetric &= bool(np.array_equal(P, P.T))
        Ps[k] = P
        nis[k] = res.nis
    assert all_symmetric
    np.linalg.cholesky(Ps)  # raises LinAlgError if any P is not positive definite
    assert np.linalg.eigvalsh(Ps).min(axis=1).min() > 0.0
    assert np.isfinite(nis).all() and (nis >= 0).all()
    d = np.sqrt(np.einsum("kii->ki", Ps))
    lam = np.linalg.eigvalsh(Ps / (d[:, :, None] * d[:, None, :]))
    assert (lam[:, -1] / lam[:, 0]).max() > 1e8


# ----------------------------------------------------------------- batches
def test_update_batch_is_update_per_slot_and_isolates_a_failure() -> None:
    """Slot i of update_batch equals update() of slot i (diagonal and full R); a slot with a
    NaN measurement is marked non_finite and the others are unchanged; floor_covariance_batch
    floors only the slots that need it."""
    rng = np.random.default_rng(11)
    N, n, m = 5, 6, 3
    P = np.stack([_spd(rng, n, 1e3) for _ in range(N)])
    x, z = rng.standard_normal((N, n)), rng.standard_normal((N, m))
    H = rng.standard_normal((N, m, n))
    H[2, 1] = H[2, 0] * (1 + 1e-9)  # nearly collinear rows, tiny R: S is floored
    Rd = rng.uniform(0.1, 1.0, (N, m))
    Rd[2] = 1e-30
    for R in (Rd, np.stack([np.diag(r) for r in Rd])):
        res = update_batch(x, P, z, H, R)
        assert res.failed.tolist() == [None] * N
        for i in range(N):
            one = update(x[i], P[i], z[i], H[i], R[i])
            np.testing.assert_allclose(res.x[i], one.x, rtol=1e-13, atol=1e-15)
            np.testing.assert_allclose(res.P[i], one.P, rtol=1e-13, atol=1e-15)
            np.testing.assert_allclose(res.nis[i], one.nis, rtol=1e-13)
    zb = z.copy()
    zb[3, 1] = np.nan
    bad = update_batch(x, P, zb, H, Rd)
    assert bad.failed.tolist() == [None, None, None, "non_finite", None]
    ok = [0, 1, 2, 4]
    np.testing.assert_array_equal(bad.P[ok], update_batch(x, P, z, H, Rd).P[ok])
    Pb = P.copy()
    Pb[1, 0, 0] = np.inf
    Qm, _ = np.linalg.qr(rng.standard_normal((n, n)))
    Pb[4] = (Qm * np.geomspace(1e-16, 1.0, n)) @ Qm.T  # below the floor
    Pf, failed = floor_covariance_batch(Pb)
    assert failed.tolist() == [None, "non_finite", None, None, None]
    for i in (0, 2, 3, 4):
        np.testing.assert_array_equal(Pf[i], floor_covariance(Pb[i]))
    assert np.linalg.eigvalsh(Pf[4]).min() > 0.0
