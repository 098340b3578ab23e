"""Per-sample loop of :mod:`estimators.vqf6d`, compiled with numba (private; see that module's
docstring for the math). Arrays in, arrays out; no Python objects inside the loop."""

from __future__ import annotations

import numpy as np
from numba import njit

from estimators._quat_kernels import _qmul, _rotmat_T  # shared quaternion algebra (inlined)


@njit(cache=True)
def _normalise(q):
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] /= n


@njit(cache=True)
def _lp_step(x, state, y, b, a):
    """One step of a 2nd-order IIR filter (direct form II transposed) on every element of x.

    x, y : (M,) input and output; state : (M, 2); b : (3,) numerator; a : (3,) denominator, a[0]=1.
    """
    for i in range(x.shape[0]):
        yi = b[0] * x[i] + state[i, 0]
        state[i, 0] = b[1] * x[i] - a[1] * yi + state[i, 1]
        state[i, 1] = b[2] * x[i] - a[2] * yi
        y[i] = yi


@njit(cache=True)
def _lp_init(x, state, b, a):
    """Set the state so that a constant input x is the filter's steady state (output = x)."""
    for i in range(x.shape[0]):
        state[i, 1] = (b[2] - a[2]) * x[i]
        state[i, 0] = (1.0 - b[0]) * x[i]


@njit(cache=True)
def run_kernel(dt, acc, gyr, ts, b_acc, a_acc, b_rest, a_rest, motion_bias, rest_bias,
               p0, v, w_motion, w_vertical, w_rest, bias_clip, rest_min_t, rest_th_gyr2,
               rest_th_acc2, bias0):
    """The filter over all samples.

    Parameters
    ----------
    dt : (N,) float64      integration step of each sample [s] (t[k] - t[k-1]; dt[0] = ts)
    acc, gyr : (N, 3)      specific force [m/s^2], angular rate [rad/s], sensor frame
    ts : float             nominal sampling time [s] (filter coefficients, correction rate)
    b_acc, a_acc : (3,)    Butterworth coefficients for the accelerometer filter (tau_acc)
    b_rest, a_rest : (3,)  Butterworth coefficients for the rest detection filters
    motion_bias, rest_bias : bool   enable bias estimation in motion / at rest
    p0 : float             initial (and maximum) bias variance [(rad/s)^2]
    v : float              bias process noise per sample [(rad/s)^2]
    w_motion, w_vertical, w_rest : float   measurement variances [(rad/s)^2]
    bias_clip : float      largest bias and innovation per axis [rad/s]
    rest_min_t : float     time the rest criteria must hold [s]
    rest_th_gyr2, rest_th_acc2 : float    squared rest thresholds [(rad/s)^2], [(m/s^2)^2]
    bias0 : (3,)           initial bias estimate [rad/s]

    Returns
    -------
    quat : (N, 4) [w x y z] sensor-to-earth; bias : (N, 3) [rad/s]; rest : (N,) bool
    """
    n = acc.shape[0]
    quat = np.empty((n, 4))
    bias_out = np.empty((n, 3))
    rest_out = np.zeros(n, dtype=np.bool_)
    if n == 0:
        return quat, bias_out, rest_out

    qg = np.array([1.0, 0.0, 0.0, 0.0])      # sensor -> almost-inertial frame I (gyro strapdown)
    qa = np.array([1.0, 0.0, 0.0, 0.0])      # I -> earth E (inclination correction)
    q6 = np.empty(4)
    bias = bias0.copy()
    P = np.eye(3) * p0

    acc_i = np.empty(3)
    acc_lp = np.empty(3)
    acc_lp_state = np.zeros((3, 2))
    rmat_t = np.empty((3, 3))  # R^T, filled by _rotmat_T
    rmat = rmat_t.T  # view: R itself
    rvec = np.empty(9)
    rvec_lp = np.empty(9)
    r_lp_state = np.zeros((9, 2))
    rb = np.empty(3)
    rb_lp = np.empty(3)
    rb_lp_state = np.zeros((3, 2))
    gyr_lp = np.empty(3)
    gyr_lp_state = np.zeros((3, 2))
    accr_lp = np.empty(3)
    accr_lp_state = np.zeros((3, 2))
    H = np.empty((3, 3))
    W = np.empty(3)
    e = np.empty(3)
    rest_time = 0.0
    first = True

    for k in range(n):
        # --- 1. strapdown integration of the bias-corrected rate: qg <- qg * exp(w dt / 2)
        wx = gyr[k, 0] - bias[0]
        wy = gyr[k, 1] - bias[1]
        wz = gyr[k, 2] - bias[2]
        wn = np.sqrt(wx * wx + wy * wy + wz * wz)
        ang = wn * dt[k]
        if ang > 1e-15:
            s = np.sin(0.5 * ang) / wn
            r0, r1, r2, r3 = _qmul(qg[0], qg[1], qg[2], qg[3], np.cos(0.5 * ang), s * wx, s * wy, s * wz)
            qg[0], qg[1], qg[2], qg[3] = r0, r1, r2, r3
            _normalise(qg)

        # --- 2. rest detection on the raw signals (sensor frame)
        if rest_bias:
            if first:
                _lp_init(gyr[k], gyr_lp_state, b_rest, a_rest)
                _lp_init(acc[k], accr_lp_state, b_rest, a_rest)
            _lp_step(gyr[k], gyr_lp_state, gyr_lp, b_rest, a_rest)
            _lp_step(acc[k], accr_lp_state, accr_lp, b_rest, a_rest)
            dg = 0.0
            da = 0.0
            gl = 0.0
            for i in range(3):
                dg += (gyr[k, i] - gyr_lp[i]) ** 2
                da += (acc[k, i] - accr_lp[i]) ** 2
                gl += gyr_lp[i] ** 2
            if dg < rest_th_gyr2 and da < rest_th_acc2 and gl < rest_th_gyr2:
                rest_time += dt[k]
            else:
                rest_time = 0.0
        is_rest = rest_bias and rest_time >= rest_min_t
        rest_out[k] = is_rest

        # --- 3. accelerometer low-pass in the almost-inertial frame I
        _rotmat_T(qg[0], qg[1], qg[2], qg[3], rmat_t)
        for i in range(3):
            acc_i[i] = rmat[i, 0] * acc[k, 0] + rmat[i, 1] * acc[k, 1] + rmat[i, 2] * acc[k, 2]
        if first:
            _lp_init(acc_i, acc_lp_state, b_acc, a_acc)
        _lp_step(acc_i, acc_lp_state, acc_lp, b_acc, a_acc)

        # --- 4. inclination correction: rotate the filtered vector into E, turn it onto +z
        _rotmat_T(qa[0], qa[1], qa[2], qa[3], rmat_t)
        ux = rmat[0, 0] * acc_lp[0] + rmat[0, 1] * acc_lp[1] + rmat[0, 2] * acc_lp[2]
        uy = rmat[1, 0] * acc_lp[0] + rmat[1, 1] * acc_lp[1] + rmat[1, 2] * acc_lp[2]
        uz = rmat[2, 0] * acc_lp[0] + rmat[2, 1] * acc_lp[1] + rmat[2, 2] * acc_lp[2]
        un = np.sqrt(ux * ux + uy * uy + uz * uz)
        if un > 0.0:
            ux /= un
            uy /= un
            uz /= un
            c = np.sqrt(max(0.0, 0.5 * (1.0 + uz)))
            if c > 1e-6:
                cq = (c, 0.5 * uy / c, -0.5 * ux / c, 0.0)
            else:  # pointing straight down: half a turn about x
                cq = (0.0, 1.0, 0.0, 0.0)
            r0, r1, r2, r3 = _qmul(cq[0], cq[1], cq[2], cq[3], qa[0], qa[1], qa[2], qa[3])
            qa[0], qa[1], qa[2], qa[3] = r0, r1, r2, r3
            _normalise(qa)
        else:
            ux = 0.0
            uy = 0.0

        r0, r1, r2, r3 = _qmul(qa[0], qa[1], qa[2], qa[3], qg[0], qg[1], qg[2], qg[3])
        q6[0], q6[1], q6[2], q6[3] = r0, r1, r2, r3
        _normalise(q6)

        # --- 5. gyro bias: Kalman-like update of b (3 states, random walk)
        if motion_bias or rest_bias:
            _rotmat_T(q6[0], q6[1], q6[2], q6[3], rmat_t)  # R: sensor -> earth
            for i in range(3):
                rb[i] = rmat[i, 0] * bias[0] + rmat[i, 1] * bias[1] + rmat[i, 2] * bias[2]
                for j in range(3):
                    rvec[3 * i + j] = rmat[i, j]
            if first:
                _lp_init(rvec, r_lp_state, b_acc, a_acc)
                _lp_init(rb, rb_lp_state, b_acc, a_acc)
            _lp_step(rvec, r_lp_state, rvec_lp, b_acc, a_acc)
            _lp_step(rb, rb_lp_state, rb_lp, b_acc, a_acc)

            have_meas = False
            if is_rest:
                for i in range(3):
                    for j in range(3):
                        H[i, j] = 1.0 if i == j else 0.0
                    e[i] = gyr_lp[i] - bias[i]
                    W[i] = w_rest
                have_meas = True
            elif motion_bias and not first:  # the first correction is the initial levelling
                for i in range(3):
                    for j in range(3):
                        H[i, j] = rvec_lp[3 * i + j]
                hb0 = H[0, 0] * bias[0] + H[0, 1] * bias[1] + H[0, 2] * bias[2]
                hb1 = H[1, 0] * bias[0] + H[1, 1] * bias[1] + H[1, 2] * bias[2]
                hb2 = H[2, 0] * bias[0] + H[2, 1] * bias[1] + H[2, 2] * bias[2]
                # measured R b: the negated correction rate plus the filtered R b_hat
                e[0] = -uy / ts + rb_lp[0] - hb0
                e[1] = ux / ts + rb_lp[1] - hb1
                e[2] = -hb2  # pseudo-measurement: no bias about the earth vertical
                W[0] = w_motion
                W[1] = w_motion
                W[2] = w_vertical
                have_meas = True

            # predict: random walk, variance capped at the initial one
            if P[0, 0] < p0 and P[1, 1] < p0 and P[2, 2] < p0:
                for i in range(3):
                    P[i, i] += v
            if have_meas:
                for i in range(3):
                    e[i] = min(max(e[i], -bias_clip), bias_clip)
                PHt = P @ H.T
                S = H @ PHt
                for i in range(3):
                    S[i, i] += W[i]
                K = PHt @ np.linalg.inv(S)
                for i in range(3):
                    bias[i] += K[i, 0] * e[0] + K[i, 1] * e[1] + K[i, 2] * e[2]
                P = P - K @ (H @ P)
                P = 0.5 * (P + P.T)
                for i in range(3):
                    bias[i] = min(max(bias[i], -bias_clip), bias_clip)

        for i in range(4):
            quat[k, i] = q6[i]
        for i in range(3):
            bias_out[k, i] = bias[i]
        first = False
    return quat, bias_out, rest_out
