"""numba kernels of the filter interval (imported only through :func:`alignenv.kernels.load`).

Each kernel is the loop form of a numpy reference that stays in place and is
the default path:

* :func:`lever_dv` -- ``TransferAlignmentFilter._lever_dv``
  (:mod:`alignenv.estimation.filter`);
* :func:`measure` -- the measurement part of ``TransferAlignmentFilter._interval``
  (interval sums, z, the vector-dependent blocks of H, the diagonal R);
* :func:`update_diag` -- :func:`alignenv.estimation.kalman.update_diag` with the fast
  path of :func:`alignenv.estimation.kalman.floor_covariance`; a status tells the
  caller when to fall back to the numpy reference (S not positive definite: the
  whole numpy update, which floors S; the covariance floor not met or non-finite
  entries: numpy's ``floor_covariance`` on the returned Joseph-form P, which
  raises or floors exactly as the reference does).

No ``fastmath``: IEEE arithmetic in a different summation order than numpy's
BLAS/ufunc calls (so agreement to ~1e-15 relative per operation, not bit for bit).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from alignenv.units import G0

OK = 0
S_NOT_PD = 1
FLOOR_NEEDED = 2


@njit(cache=True)
def cross3(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def lever_dv(dth, dt, r, a_prev, has_prev, dth_prev, want_A, dv, A):  # pragma: no cover
    """Lever-arm delta-v of one interval.

    dth (M+1, 3) master angle increments; r (3,) lever arm; a_prev (3,) the last
    acceleration of the previous interval (used when *has_prev*), overwritten
    with this interval's last; dth_prev (3,) the previous interval's last
    increment, overwritten likewise.  Writes dv (M, 3) and, when *want_A*,
    A (3, 3) = d(dv)/dr.
    """
    M = dth.shape[0] - 1
    rx, ry, rz = r[0], r[1], r[2]
    a = np.empty((M, 3))
    sw0 = 0.0
    sw1 = 0.0
    sw2 = 0.0
    wtw = np.zeros((3, 3))
    sww = 0.0
    for k in range(M):
        w0 = dth[k, 0] / dt
        w1 = dth[k, 1] / dt
        w2 = dth[k, 2] / dt
        d0 = (dth[k + 1, 0] / dt - w0) / dt
        d1 = (dth[k + 1, 1] / dt - w1) / dt
        d2 = (dth[k + 1, 2] / dt - w2) / dt
        ww = w0 * w0 + w1 * w1 + w2 * w2
        wr = w0 * rx + w1 * ry + w2 * rz
        c0, c1, c2 = cross3(d0, d1, d2, rx, ry, rz)
        a[k, 0] = c0 + wr * w0 - ww * rx
        a[k, 1] = c1 + wr * w1 - ww * ry
        a[k, 2] = c2 + wr * w2 - ww * rz
        if want_A:
            sw0 += d0
            sw1 += d1
            sw2 += d2
            wk = (w0, w1, w2)
            for i in range(3):
                for j in range(3):
                    wtw[i, j] += wk[i] * wk[j]
            sww += ww
    for k in range(M):
        if k == 0:
            if has_prev:
                b0, b1, b2 = a_prev[0], a_prev[1], a_prev[2]
            else:
                b0, b1, b2 = a[0, 0], a[0, 1], a[0, 2]
            e0, e1, e2 = dth_prev[0], dth_prev[1], dth_prev[2]
        else:
            b0, b1, b2 = a[k - 1, 0], a[k - 1, 1], a[k - 1, 2]
            e0, e1, e2 = dth[k - 1, 0], dth[k - 1, 1], dth[k - 1, 2]
        c0, c1, c2 = cross3(e0, e1, e2, b0, b1, b2)
        f0 = 1.5 * a[k, 0] - 0.5 * (b0 - c0)
        f1 = 1.5 * a[k, 1] - 0.5 * (b1 - c1)
        f2 = 1.5 * a[k, 2] - 0.5 * (b2 - c2)
        g0, g1, g2 = cross3(dth[k, 0], dth[k, 1], dth[k, 2], f0, f1, f2)
        dv[k, 0] = (f0 - 0.5 * g0) * dt
        dv[k, 1] = (f1 - 0.5 * g1) * dt
        dv[k, 2] = (f2 - 0.5 * g2) * dt
    for i in range(3):
        a_prev[i] = a[M - 1, i]
        dth_prev[i] = dth[M - 1, i]
    if want_A:
        s0 = sw0 * dt
        s1 = sw1 * dt
        s2 = sw2 * dt
        A[0, 0] = 0.0
        A[0, 1] = -s2
        A[0, 2] = s1
        A[1, 0] = s2
        A[1, 1] = 0.0
        A[1, 2] = -s0
        A[2, 0] = -s1
        A[2, 1] = s0
        A[2, 2] = 0.0
        for i in range(3):
            for j in range(3):
                A[i, j] += wtw[i, j] * dt
        for i in range(3):
            A[i, i] -= sww * dt


@njit(cache=True)
def _skew_into(H, r0, c0, v0, v1, v2):  # pragma: no cover - compiled
    H[r0, c0] = 0.0
    H[r0, c0 + 1] = -v2
    H[r0, c0 + 2] = v1
    H[r0 + 1, c0] = v2
    H[r0 + 1, c0 + 1] = 0.0
    H[r0 + 1, c0 + 2] = -v0
    H[r0 + 2, c0] = -v1
    H[r0 + 2, c0 + 1] = v0
    H[r0 + 2, c0 + 2] = 0.0


@njit(cache=True)
def _skew_times(H, r0, c0, v0, v1, v2, C):  # pragma: no cover - compiled
    """H[r0:r0+3, c0:c0+3] = [v x] @ C."""
    for j in range(3):
        x0, x1, x2 = C[0, j], C[1, j], C[2, j]
        H[r0, c0 + j] = -v2 * x1 + v1 * x2
        H[r0 + 1, c0 + j] = v2 * x0 - v0 * x2
        H[r0 + 2, c0 + j] = -v1 * x0 + v0 * x1


@njit(cache=True)
def measure(m, s, dv_lever, A, has_A, C_sm, P, R0d, meas, off, T, dt, k_sf, k_rate,
            H, z, Rd, sums_m):  # pragma: no cover - compiled
    """Measurement of one interval: z (n_z,), the vector-dependent blocks of H, Rd (n_z,)
    and sums_m (6,) (sum of dth_m, sum of dv_m over the M samples), written in place.

    m (M+1, 6) master (dth, dv) rows with one look-ahead row; s (M, 6) slave rows;
    dv_lever (M, 3); A (3, 3) used when *has_A*; C_sm (3, 3); P the predicted
    covariance; meas the measurement codes (0 specific force, 1 angular rate);
    off the column offsets of (accel_scale, gyro_scale, flexure, droop) (-1: no block).
    """
    M = s.shape[0]
    for j in range(6):
        sums_m[j] = 0.0
    ss = np.zeros(6)
    for k in range(M):
        for j in range(6):
            sums_m[j] += m[k, j]
            ss[j] += s[k, j]
    o_as, o_gs, o_fl, o_dr = off[0], off[1], off[2], off[3]
    droop = o_dr >= 0
    c = np.empty(M)
    dn = 0.0
    if droop:
        scale = G0 * dt
        for k in range(M):
            c[k] = -m[k, 5] / scale - 1.0
        dn = -m[M, 5] / scale - (-m[0, 5] / scale)
    tr_mu = P[0, 0] + P[1, 1] + P[2, 2]
    second = 0.1 * tr_mu * tr_mu
    for i in range(Rd.shape[0]):
        Rd[i] = R0d[i]
    row = 0
    tmp = np.empty(3)
    for q in range(meas.shape[0]):
        sf = meas[q] == 0
        if sf:
            for i in range(3):
                acc = sums_m[3 + i]
                lev = 0.0
                for k in range(M):
                    lev += dv_lever[k, i]
                tmp[i] = acc + lev
            v0, v1, v2 = ss[3], ss[4], ss[5]
        else:
            for i in range(3):
                tmp[i] = sums_m[i]
            v0, v1, v2 = ss[0], ss[1], ss[2]
        for i in range(3):
            u = C_sm[i, 0] * tmp[0] + C_sm[i, 1] * tmp[1] + C_sm[i, 2] * tmp[2]
            z[row + i] = (v0, v1, v2)[i] - u
        _skew_into(H, row, 0, v0, v1, v2)
        o_sc = o_as if sf else o_gs
        if o_sc >= 0:
            for i in range(3):
                for j in range(3):
                    H[row + i, o_sc + j] = 0.0
            H[row, o_sc] = v0
            H[row + 1, o_sc + 1] = v1
            H[row + 2, o_sc + 2] = v2
        if o_fl >= 0:
            _skew_times(H, row, o_fl, v0, v1, v2, C_sm)
            if not sf:
                for i in range(3):
                    for j in range(3):
                        H[row + i, o_fl + 3 + j] = C_sm[i, j] * T
        if droop:
            # sum_k c_k (dv_m,k + dv_lever,k) (or dth_m,k), then C_sm, skew, @ C_sm
            for i in range(3):
                acc = 0.0
                for k in range(M):
                    if sf:
                        acc += (m[k, 3 + i] + dv_lever[k, i]) * c[k]
                    else:
                        acc += m[k, i] * c[k]
                tmp[i] = acc
            w0 = C_sm[0, 0] * tmp[0] + C_sm[0, 1] * tmp[1] + C_sm[0, 2] * tmp[2]
            w1 = C_sm[1, 0] * tmp[0] + C_sm[1, 1] * tmp[1] + C_sm[1, 2] * tmp[2]
            w2 = C_sm[2, 0] * tmp[0] + C_sm[2, 1] * tmp[1] + C_sm[2, 2] * tmp[2]
            _skew_times(H, row, o_dr, w0, w1, w2, C_sm)
            if not sf:
                for i in range(3):
                    for j in range(3):
                        H[row + i, o_dr + j] += dn * C_sm[i, j]
        if sf and has_A:
            o_la = off[4]
            for i in range(3):
                for j in range(3):
                    H[row + i, o_la + j] = (C_sm[i, 0] * A[0, j] + C_sm[i, 1] * A[1, j]
                                            + C_sm[i, 2] * A[2, j])
        k_u = k_sf if sf else k_rate
        vv = v0 * v0 + v1 * v1 + v2 * v2
        for i in range(3):
            Rd[row + i] += (k_u + second) * vv
        row += 3


@njit(cache=True)
def _cholesky(S, L):  # pragma: no cover - compiled
    """Lower Cholesky factor of S into L; False when S is not positive definite (as potrf)."""
    m = S.shape[0]
    for j in range(m):
        acc = S[j, j]
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        if not acc > 0.0:
            return False
        ljj = math.sqrt(acc)
        L[j, j] = ljj
        for i in range(j + 1, m):
            acc = S[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / ljj
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True)
def floor_ok(P, min_rel_eig):  # pragma: no cover - compiled
    """True when the symmetric P is finite, has a positive diagonal and its correlation
    matrix minus ``min_rel_eig I`` factorizes (the fast path of ``floor_covariance``)."""
    if min_rel_eig <= 0.0:
        return True
    n = P.shape[0]
    tot = 0.0
    for i in range(n):
        for j in range(n):
            tot += P[i, j]
    if not math.isfinite(tot):
        return False
    d = np.empty(n)
    for i in range(n):
        if not P[i, i] > 0.0:
            return False
        d[i] = math.sqrt(P[i, i])
    rho = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            rho[i, j] = P[i, j] / (d[i] * d[j])
        rho[i, i] -= min_rel_eig
    return _cholesky(rho, np.empty((n, n)))


@njit(cache=True)
def update_diag(x, P, z, H, Rd, min_rel_eig):  # pragma: no cover - compiled
    """Joseph-form update with diagonal R; returns (x+, P+, y, S, nis, status).

    status OK: P+ symmetrized and the floor met; S_NOT_PD: nothing valid (use the
    numpy update); FLOOR_NEEDED: P+ is the symmetrized Joseph form, to be passed
    through numpy's ``floor_covariance``.
    """
    m, n = H.shape
    y = np.empty(m)
    for i in range(m):
        acc = 0.0
        for j in range(n):
            acc += H[i, j] * x[j]
        y[i] = z[i] - acc
    HP = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += H[i, k] * P[k, j]
            HP[i, j] = acc
    S = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            acc = 0.0
            for k in range(n):
                acc += HP[i, k] * H[j, k]
            S[i, j] = acc
        S[i, i] += Rd[i]
    for i in range(m):
        for j in range(i):
            v = 0.5 * (S[i, j] + S[j, i])
            S[i, j] = v
            S[j, i] = v
    L = np.zeros((m, m))
    x_new = np.empty(n)
    P_new = np.empty((n, n))
    if not _cholesky(S, L):
        return x_new, P_new, y, S, 0.0, S_NOT_PD
    # X = S^-1 [HP, y] (m, n+1) by the two triangular solves.
    X = np.empty((m, n + 1))
    for c in range(n + 1):
        for i in range(m):
            acc = HP[i, c] if c < n else y[i]
            for k in range(i):
                acc -= L[i, k] * X[k, c]
            X[i, c] = acc / L[i, i]
        for i in range(m - 1, -1, -1):
            acc = X[i, c]
            for k in range(i + 1, m):
                acc -= L[k, i] * X[k, c]
            X[i, c] = acc / L[i, i]
    nis = 0.0
    for i in range(m):
        nis += y[i] * X[i, n]
    # K = X[:, :n].T (n, m)
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += X[i, j] * y[i]
        x_new[j] = x[j] + acc
    Am = np.empty((n, n))  # I - K H
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(m):
                acc += X[k, i] * H[k, j]
            Am[i, j] = -acc
        Am[i, i] += 1.0
    AP = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += Am[i, k] * P[k, j]
            AP[i, j] = acc
    for i in range(n):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += AP[i, k] * Am[j, k]
            kr = 0.0
            for k in range(m):
                kr += X[k, i] * Rd[k] * X[k, j]
            P_new[i, j] = acc + kr
    for i in range(n):
        for j in range(i):
            # Both triangles of the Joseph form are the same sum here (one loop), so the
            # symmetrized value is that sum.
            P_new[j, i] = P_new[i, j]
    status = OK if floor_ok(P_new, min_rel_eig) else FLOOR_NEEDED
    return x_new, P_new, y, S, nis, status


@njit(cache=True)
def rodrigues_ab(th2):  # pragma: no cover - compiled
    """``(sin th / th, (1 - cos th) / th^2)`` for ``th2 = th^2``, with the series of
    ``nav.rotations.rodrigues_coefficients`` below 1e-6 rad."""
    if th2 < 1e-12:
        return (1.0 - th2 / 6.0 + th2 * th2 / 120.0, 0.5 - th2 / 24.0 + th2 * th2 / 720.0)
    th = math.sqrt(th2)
    return math.sin(th) / th, (1.0 - math.cos(th)) / th2


@njit(cache=True)
def error_state_reset(C, x):  # pragma: no cover - compiled
    """``C @ exp([x[:3] x])`` (Rodrigues, the series of ``rodrigues_coefficients`` below
    1e-6 rad) with x[:3] zeroed in place; the filter's ``C_ms_est @ _dcm_from_rotvec``."""
    p0, p1, p2 = x[0], x[1], x[2]
    th2 = p0 * p0 + p1 * p1 + p2 * p2
    a, b = rodrigues_ab(th2)
    D = np.empty((3, 3))
    D[0, 0] = 1.0 + b * (p0 * p0 - th2)
    D[0, 1] = -a * p2 + b * p0 * p1
    D[0, 2] = a * p1 + b * p0 * p2
    D[1, 0] = a * p2 + b * p0 * p1
    D[1, 1] = 1.0 + b * (p1 * p1 - th2)
    D[1, 2] = -a * p0 + b * p1 * p2
    D[2, 0] = -a * p1 + b * p0 * p2
    D[2, 1] = a * p0 + b * p1 * p2
    D[2, 2] = 1.0 + b * (p2 * p2 - th2)
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = C[i, 0] * D[0, j] + C[i, 1] * D[1, j] + C[i, 2] * D[2, j]
    x[0] = 0.0
    x[1] = 0.0
    x[2] = 0.0
    return out


@njit(cache=True)
def imu_pair(dth, dv, proj2, const2, w, gain, phi, gm, dt, e, std2, clip, sat2):  # pragma: no cover
    """The arithmetic of ``Imu._measure_pair`` (sensors/imu.py) after its draws: the
    triads' projection and constant, the first-order Gauss-Markov bias by its recursion
    ``b_k = phi b_{k-1} + gain w_k`` (the numpy path unrolls it into a matrix product),
    the white noise, the saturation.  dth, dv (n, 3); proj2 (2, 3, 3); const2 (2, 1, 3);
    w, e (2, n, 3) the draws; gain, phi (2,); gm (2, 3) the Gauss-Markov states,
    overwritten with the last rows; std2, sat2 (2, 1, 1).  Returns y (2, n, 3)."""
    n = dth.shape[0]
    y = np.empty((2, n, 3))
    for t in range(2):
        x = dth if t == 0 else dv
        g = gain[t]
        p = phi[t]
        s = std2[t, 0, 0]
        sat = sat2[t, 0, 0]
        b0, b1, b2 = gm[t, 0], gm[t, 1], gm[t, 2]
        for k in range(n):
            b0 = p * b0 + g * w[t, k, 0]
            b1 = p * b1 + g * w[t, k, 1]
            b2 = p * b2 + g * w[t, k, 2]
            bb = (b0, b1, b2)
            for j in range(3):
                v = (x[k, 0] * proj2[t, 0, j] + x[k, 1] * proj2[t, 1, j]
                     + x[k, 2] * proj2[t, 2, j]) + const2[t, 0, j]
                v += bb[j] * dt
                v += s * e[t, k, j]
                if clip and not math.isnan(v):  # np.maximum/np.minimum keep a NaN
                    v = v if v > -sat else -sat
                    v = v if v < sat else sat
                y[t, k, j] = v
        gm[t, 0] = b0
        gm[t, 1] = b1
        gm[t, 2] = b2
    return y


@njit(cache=True)
def slave_truth(phi, flex_r, w, wdot, f, r, C):  # pragma: no cover - compiled
    """The slave truth of ``AlignmentRun._slave_samples`` (flexure branch) per row:
    ``f_r = f + wdot x r + w (w . r) - r |w|^2`` (``lever_arm_specific_force``), the
    Rodrigues coefficients of the flexure angles *phi* (``rodrigues_coefficients``, the
    series below 1e-6 rad) and ``(exp([phi x])^T v) @ C`` for ``v = w + flex_r`` and
    ``v = f_r`` (``rotate_back_pair``).  All (K, 3) but r (3,) and C (3, 3).  Returns
    (w_s, f_s, (a, b, th2) of the last row)."""
    K = phi.shape[0]
    rx, ry, rz = r[0], r[1], r[2]
    w_s = np.empty((K, 3))
    f_s = np.empty((K, 3))
    last = np.zeros(3)
    rot = np.empty(3)
    for k in range(K):
        w0, w1, w2 = w[k, 0], w[k, 1], w[k, 2]
        ww = w0 * w0 + w1 * w1 + w2 * w2
        wr = w0 * rx + w1 * ry + w2 * rz
        c0, c1, c2 = cross3(wdot[k, 0], wdot[k, 1], wdot[k, 2], rx, ry, rz)
        fr = (f[k, 0] + c0 + wr * w0 - ww * rx,
              f[k, 1] + c1 + wr * w1 - ww * ry,
              f[k, 2] + c2 + wr * w2 - ww * rz)
        p0, p1, p2 = phi[k, 0], phi[k, 1], phi[k, 2]
        th2 = p0 * p0 + p1 * p1 + p2 * p2
        a, b = rodrigues_ab(th2)
        if k == K - 1:
            last[0] = a
            last[1] = b
            last[2] = th2
        for q in range(2):
            if q == 0:
                v0, v1, v2 = w0 + flex_r[k, 0], w1 + flex_r[k, 1], w2 + flex_r[k, 2]
            else:
                v0, v1, v2 = fr
            pv = p0 * v0 + p1 * v1 + p2 * v2
            x0, x1, x2 = cross3(p0, p1, p2, v0, v1, v2)
            rot[0] = v0 - a * x0 + b * (p0 * pv - v0 * th2)
            rot[1] = v1 - a * x1 + b * (p1 * pv - v1 * th2)
            rot[2] = v2 - a * x2 + b * (p2 * pv - v2 * th2)
            out = w_s if q == 0 else f_s
            for j in range(3):
                out[k, j] = rot[0] * C[0, j] + rot[1] * C[1, j] + rot[2] * C[2, j]
    return w_s, f_s, last


@njit(cache=True)
def paired_increments(omega_a, f_a, omega_b, f_b, dt, m, st):  # pragma: no cover - compiled
    """``alignenv.nav.kinematics.paired_increments`` of two integrators with the same dt
    and substeps *m*: st (2, 4, 3) their states (omega_prev, f_prev2, f_prev, dth_prev),
    overwritten with the new ones.  Returns dth, dv (2, N / m, 3)."""
    n = omega_a.shape[0]
    nout = n // m
    dth_o = np.zeros((2, nout, 3))
    dv_o = np.zeros((2, nout, 3))
    for t in range(2):
        om = omega_a if t == 0 else omega_b
        f = f_a if t == 0 else f_b
        w0, w1, w2 = st[t, 0, 0], st[t, 0, 1], st[t, 0, 2]  # rate at the step's start
        fb0, fb1, fb2 = st[t, 1, 0], st[t, 1, 1], st[t, 1, 2]  # f before the step's start
        fs0, fs1, fs2 = st[t, 2, 0], st[t, 2, 1], st[t, 2, 2]  # f at the step's start
        e0, e1, e2 = st[t, 3, 0], st[t, 3, 1], st[t, 3, 2]  # previous dth
        for j in range(n):
            d0, d1, d2 = w0 * dt, w1 * dt, w2 * dt
            c0, c1, c2 = cross3(e0, e1, e2, fb0, fb1, fb2)
            F0 = 1.5 * fs0 - 0.5 * (fb0 - c0)
            F1 = 1.5 * fs1 - 0.5 * (fb1 - c1)
            F2 = 1.5 * fs2 - 0.5 * (fb2 - c2)
            g0, g1, g2 = cross3(d0, d1, d2, F0, F1, F2)
            q = j // m
            dth_o[t, q, 0] += d0
            dth_o[t, q, 1] += d1
            dth_o[t, q, 2] += d2
            dv_o[t, q, 0] += (F0 - 0.5 * g0) * dt
            dv_o[t, q, 1] += (F1 - 0.5 * g1) * dt
            dv_o[t, q, 2] += (F2 - 0.5 * g2) * dt
            e0, e1, e2 = d0, d1, d2
            fb0, fb1, fb2 = fs0, fs1, fs2
            fs0, fs1, fs2 = f[j, 0], f[j, 1], f[j, 2]
            w0, w1, w2 = om[j, 0], om[j, 1], om[j, 2]
        st[t, 0, 0], st[t, 0, 1], st[t, 0, 2] = w0, w1, w2
        st[t, 1, 0], st[t, 1, 1], st[t, 1, 2] = fb0, fb1, fb2
        st[t, 2, 0], st[t, 2, 1], st[t, 2, 2] = fs0, fs1, fs2
        st[t, 3, 0], st[t, 3, 1], st[t, 3, 2] = e0, e1, e2
    return dth_o, dv_o
