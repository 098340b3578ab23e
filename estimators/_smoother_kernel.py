"""Compiled backward pass (numba, cached) of the MEKF smoother (estimators/smoother.py): the
Rauch-Tung-Striebel recursion on the MEKF's error state x = [dtheta (3, sensor frame), db (3)],
q_true = q (x) Exp(dtheta), over the history that
:func:`imusim.estimators._quat_kernels.mekf_steps` keeps of its forward pass.

Conventions as in :mod:`imusim.estimators._quat_kernels`: quaternions [w x y z], sensor-to-world.
The building blocks are :mod:`imusim.estimators._nb`'s.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ._nb import normalised_or, qmul, quat_exp, store_row

# a pivot of the covariance's Cholesky factor at or below this fraction of its diagonal entry is
# taken as zero: that direction is known exactly (e.g. bias_var = P0_bias = 0) and gets no gain
_PIVOT_RTOL = 1e-13


@nb.njit(cache=True, inline="always")
def _quat_log(w, x, y, z):
    """Rotation vector [rad] of the unit quaternion [w x y z] (the shorter way round: w >= 0)."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = np.sqrt(x * x + y * y + z * z)
    if s < 1e-8:
        f = 2.0 / w  # 2 atan2(s, w) / s -> 2 / w, error O(s^2) below 1e-16
    else:
        f = 2.0 * np.arctan2(s, w) / s
    return f * x, f * y, f * z


@nb.njit(cache=True)
def _solve_spd(A, B, L, X):
    """X <- A^-1 B for a symmetric positive semi-definite A (6, 6) and B (6, 6), by Cholesky
    (L: scratch (6, 6)); a direction with a zero pivot (no variance) gets zero rows in X."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for m in range(j):
            s -= L[j, m] * L[j, m]
        if s <= _PIVOT_RTOL * abs(A[j, j]) or s <= 0.0:
            L[j, j] = 0.0
            for i in range(j + 1, n):
                L[i, j] = 0.0
            continue
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for m in range(j):
                s -= L[i, m] * L[j, m]
            L[i, j] = s / d
    for c in range(B.shape[1]):  # forward, then back substitution, column by column
        for i in range(n):
            s = B[i, c]
            for m in range(i):
                s -= L[i, m] * X[m, c]
            X[i, c] = s / L[i, i] if L[i, i] > 0.0 else 0.0
        for i in range(n - 1, -1, -1):
            s = X[i, c]
            for m in range(i + 1, n):
                s -= L[m, i] * X[m, c]
            X[i, c] = s / L[i, i] if L[i, i] > 0.0 else 0.0


@nb.njit(cache=True)
def rts_backward(dt_s, q_filt, b_filt, q_pred, rt, p_pred, p_filt):
    """The smoothed quaternions (N, 4), biases (N, 3) [rad/s] and error-state covariances
    (N, 6, 6) of a forward MEKF pass: its filtered quaternions ``q_filt`` (N, 4) and biases
    ``b_filt`` (N, 3), and its history (:func:`imusim.estimators._quat_kernels.mekf_steps`):
    ``q_pred`` (N, 4), ``rt`` (N, 3, 3), ``p_pred`` and ``p_filt`` (N, 6, 6); ``dt_s`` (N,) [s] the
    time steps it ran with (``dt_s[k]`` from sample k - 1 to k).

    For k = N - 2 down to 0, with F the transition from k to k + 1, [[rt[k+1], -dt I], [0, I]]:

        C     = P_f[k] F^T P_p[k+1]^-1                       (Rauch, Tung, Striebel 1965)
        x_p   = [Log(q_p[k+1]^-1 (x) q_s[k+1]), b_s[k+1] - b_f[k]]
                the smoothed state at k + 1 as an error of the prediction made from k
        x_s   = C x_p,   q_s[k] = q_f[k] (x) Exp(dtheta_s),   b_s[k] = b_f[k] + db_s
        P_s[k] = P_f[k] + C (P_s[k+1] - P_p[k+1]) C^T

    The filtered error at k has mean zero about q_f[k] (the forward pass injected and reset it),
    so the smoothed mean is C x_p alone; the reset Jacobian of the injection here (I -
    [dtheta_s / 2]x, dtheta_s well below a degree) is left out of P_s."""
    n = len(dt_s)
    q_s = np.empty((n, 4))
    b_s = np.empty((n, 3))
    p_s = np.empty((n, 6, 6))
    if n == 0:
        return q_s, b_s, p_s
    q_s[n - 1] = q_filt[n - 1]
    b_s[n - 1] = b_filt[n - 1]
    p_s[n - 1] = p_filt[n - 1]
    FP = np.empty((6, 6))  # F P_f[k]
    X = np.empty((6, 6))  # P_p[k+1]^-1 F P_f[k] = C^T
    L = np.empty((6, 6))
    D = np.empty((6, 6))
    T = np.empty((6, 6))
    xp = np.empty(6)
    dx = np.empty(6)
    for k in range(n - 2, -1, -1):
        dt = dt_s[k + 1]
        R = rt[k + 1]
        Pf = p_filt[k]
        for i in range(3):  # F P = [[R A - dt B^T, R B - dt C], [B^T, C]] with P = [[A, B], [B^T, C]]
            for j in range(6):
                s = R[i, 0] * Pf[0, j] + R[i, 1] * Pf[1, j] + R[i, 2] * Pf[2, j]
                FP[i, j] = s - dt * Pf[i + 3, j]
                FP[i + 3, j] = Pf[i + 3, j]
        _solve_spd(p_pred[k + 1], FP, L, X)
        # the smoothed state at k + 1 as an error of the prediction from k
        pw, px, py, pz = q_pred[k + 1, 0], q_pred[k + 1, 1], q_pred[k + 1, 2], q_pred[k + 1, 3]
        ew, ex, ey, ez = qmul(pw, -px, -py, -pz, q_s[k + 1, 0], q_s[k + 1, 1], q_s[k + 1, 2], q_s[k + 1, 3])
        xp[0], xp[1], xp[2] = _quat_log(ew, ex, ey, ez)
        for i in range(3):
            xp[i + 3] = b_s[k + 1, i] - b_filt[k, i]
        for i in range(6):
            s = 0.0
            for m in range(6):
                s += X[m, i] * xp[m]
            dx[i] = s
        ew, ex, ey, ez = quat_exp(dx[0], dx[1], dx[2])
        w, x, y, z = qmul(q_filt[k, 0], q_filt[k, 1], q_filt[k, 2], q_filt[k, 3], ew, ex, ey, ez)
        w, x, y, z = normalised_or(w, x, y, z, q_filt[k, 0], q_filt[k, 1], q_filt[k, 2], q_filt[k, 3])
        store_row(q_s, b_s, k, w, x, y, z, b_filt[k, 0] + dx[3], b_filt[k, 1] + dx[4], b_filt[k, 2] + dx[5])
        # P_s[k] = P_f[k] + C D C^T, D = P_s[k+1] - P_p[k+1], C = X^T
        for i in range(6):
            for j in range(6):
                D[i, j] = p_s[k + 1, i, j] - p_pred[k + 1, i, j]
        for i in range(6):  # T = D X
            for j in range(6):
                s = 0.0
                for m in range(6):
                    s += D[i, m] * X[m, j]
                T[i, j] = s
        for i in range(6):
            for j in range(i, 6):
                s = Pf[i, j]
                for m in range(6):
                    s += X[m, i] * T[m, j]
                p_s[k, i, j] = s
                p_s[k, j, i] = s
    return q_s, b_s, p_s


@nb.njit(cache=True)
def _low_pass_both_ways(dt_s, x, has, tau_s, start_first):
    """First-order low-pass (time constant ``tau_s`` [s], each sample's own step) of x (N,) run
    forward and then backward over the forward output (zero phase); samples where ``has`` is
    False keep the state. ``start_first``: the forward pass starts at its first valid sample
    (else at 0)."""
    n = len(x)
    y = np.empty(n)
    s = 0.0
    started = not start_first
    for k in range(n):
        if has[k]:
            if not started:
                s = x[k]
                started = True
            s += (1.0 - np.exp(-dt_s[k] / tau_s)) * (x[k] - s)
        y[k] = s
    for k in range(n - 2, -1, -1):
        # backward: the step from k + 1 to k is dt_s[k + 1]
        if has[k]:
            s += (1.0 - np.exp(-dt_s[k + 1] / tau_s)) * (y[k] - s)
            y[k] = s
        else:
            y[k] = s
    return y


@nb.njit(cache=True)
def two_sided_guard(dt_s, acc, guard_tol, guard_max, guard_tau_s, guard_ref_tau_s):
    """(N,) factor [1] on acc_var per sample: the MEKF's specific-force guard (estimators/mekf.py)
    with both of its low-passes run forward and backward, so that R grows before a motion as
    well as after it. ``acc`` (N, 3) [m/s^2]; factor 1 where |acc| is 0 (no update there)."""
    n = len(dt_s)
    an = np.empty(n)
    has = np.empty(n, dtype=np.bool_)
    for k in range(n):
        an[k] = np.sqrt(acc[k, 0] ** 2 + acc[k, 1] ** 2 + acc[k, 2] ** 2)
        has[k] = an[k] > 0.0
    g_ref = _low_pass_both_ways(dt_s, an, has, guard_ref_tau_s, True)
    dev2 = np.zeros(n)
    for k in range(n):
        if has[k]:
            dev2[k] = ((an[k] - g_ref[k]) / g_ref[k]) ** 2
    d2 = _low_pass_both_ways(dt_s, dev2, has, guard_tau_s, False)
    out = np.ones(n)
    for k in range(n):
        out[k] = min(1.0 + d2[k] / (guard_tol * guard_tol), guard_max)
    return out
