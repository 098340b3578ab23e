"""Per-sample loop of :mod:`imusim.estimators.vqf` (vqf6d), compiled with numba (private; see that module's
docstring for the math). Arrays in, arrays out; no Python objects inside the loop."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ._nb import normalised, qmul, rotmat_T, store_euler, store_row


# 2nd-order IIR low-pass filters (direct form II transposed) on a group of independent elements:
# input x, output y, states s0 and s1, all (M,); numerator (b0, b1, b2), denominator (1, a1, a2)
# passed as scalars so that they stay in registers.


@njit(cache=True, inline="always")
def _lp(x, s0, s1, y, b0, b1, b2, a1, a2):
    """One step of every element."""
    for i in range(x.shape[0]):
        yi = b0 * x[i] + s0[i]
        s0[i] = b1 * x[i] - a1 * yi + s1[i]
        s1[i] = b2 * x[i] - a2 * yi
        y[i] = yi


@njit(cache=True, inline="always")
def _lp_init(x, s0, s1, b0, b2, a2):
    """States for which a constant input x is the steady state (output = x)."""
    for i in range(x.shape[0]):
        s1[i] = (b2 - a2) * x[i]
        s0[i] = (1.0 - b0) * x[i]


# --- 3x3 linear algebra of the bias update, written out on scalars: no allocation and no
# BLAS/LAPACK call per sample (which made the loop 7x slower than vqf's C++).


@njit(cache=True, inline="always")
def _dot3(a0, a1, a2, b0, b1, b2):
    return a0 * b0 + a1 * b1 + a2 * b2


@njit(cache=True, inline="always")
def _inv3(s00, s01, s02, s10, s11, s12, s20, s21, s22):
    """Inverse of a nonsingular 3x3 matrix (row-major 9-tuple in and out) by its adjugate; S here
    is H P H^T + W, symmetric positive definite and well conditioned (W > 0)."""
    c00 = s11 * s22 - s12 * s21
    c01 = s12 * s20 - s10 * s22
    c02 = s10 * s21 - s11 * s20
    r = 1.0 / (s00 * c00 + s01 * c01 + s02 * c02)
    return (
        c00 * r,
        (s02 * s21 - s01 * s22) * r,
        (s01 * s12 - s02 * s11) * r,
        c01 * r,
        (s00 * s22 - s02 * s20) * r,
        (s02 * s10 - s00 * s12) * r,
        c02 * r,
        (s01 * s20 - s00 * s21) * r,
        (s00 * s11 - s01 * s10) * r,
    )


@njit(cache=True, inline="always")
def _rows_bt(a0, a1, a2, b):
    """The row (a0, a1, a2) times b^T, b a 3x3 row-major 9-tuple."""
    return (
        _dot3(a0, a1, a2, b[0], b[1], b[2]),
        _dot3(a0, a1, a2, b[3], b[4], b[5]),
        _dot3(a0, a1, a2, b[6], b[7], b[8]),
    )


@njit(cache=True, inline="always")
def _mm_bt(a, b):
    """a @ b^T for 3x3 matrices as row-major 9-tuples."""
    return _rows_bt(a[0], a[1], a[2], b) + _rows_bt(a[3], a[4], a[5], b) + _rows_bt(a[6], a[7], a[8], b)


@njit(cache=True, inline="always")
def _mm(a, b):
    """a @ b for 3x3 matrices as row-major 9-tuples."""
    return _mm_bt(a, (b[0], b[3], b[6], b[1], b[4], b[7], b[2], b[5], b[8]))


@njit(cache=True, inline="always")
def _kalman_update(P, h, w0, w1, w2, e0, e1, e2, b0, b1, b2):
    """Measurement update of the 3-state bias filter b with H (row-major 9-tuple h),
    W = diag(w), innovation e: S = H P H^T + W, K = P H^T S^-1; returns b + K e and sets
    P <- sym(P - K H P) in place.

    P must be exactly symmetric (it is: the update ends by symmetrising it), so H P = (P H^T)^T
    bit for bit and is not computed a second time."""
    p = (P[0, 0], P[0, 1], P[0, 2], P[1, 0], P[1, 1], P[1, 2], P[2, 0], P[2, 1], P[2, 2])
    g = _mm_bt(p, h)  # P H^T
    s = _mm(h, g)
    x = _inv3(s[0] + w0, s[1], s[2], s[3], s[4] + w1, s[5], s[6], s[7], s[8] + w2)
    k = _mm(g, x)  # K
    b0 += k[0] * e0 + k[1] * e1 + k[2] * e2
    b1 += k[3] * e0 + k[4] * e1 + k[5] * e2
    b2 += k[6] * e0 + k[7] * e1 + k[8] * e2
    khp = _mm_bt(k, g)  # K (H P)
    for i in range(3):
        for j in range(i, 3):
            tij = p[3 * i + j] - khp[3 * i + j]
            tji = p[3 * j + i] - khp[3 * j + i]
            P[i, j] = P[j, i] = 0.5 * (tij + tji)
    return b0, b1, b2


@njit(cache=True, inline="always")
def _clip(x, lim):
    return min(max(x, -lim), lim)


# The filter's whole state, a (1,) array of this record type: run_kernel takes it in and leaves it
# after its last sample, so the next block continues exactly.
STATE = np.dtype(
    [
        ("q_is", np.float64, 4),  # sensor -> almost-inertial frame I (gyro strapdown) [w x y z]
        ("q_ei", np.float64, 4),  # I -> earth E (inclination correction) [w x y z]
        ("bias", np.float64, 3),  # gyro bias estimate [rad/s]
        ("gyr_lp", np.float64, 3),  # low-passed gyro of the rest detection [rad/s]
        ("rest_t", np.float64),  # time the rest criteria have held [s]
        ("first", np.bool_),  # before the first sample (filters not yet started)
        ("rest_s", np.float64, (2, 6)),  # rest low-pass states (s0, s1) of gyro and acc
        ("acc_s", np.float64, (2, 3)),  # states of the low-pass of the acc in I
        ("r_s", np.float64, (2, 12)),  # states of the low-pass of R (row-major) and R b_hat
        ("P", np.float64, (3, 3)),  # bias covariance [(rad/s)^2]
    ]
)


class KernelParams(NamedTuple):
    """The fixed arguments of :func:`run_kernel` (computed by ``vqf6d.setup``)."""

    ts: float  # nominal sampling time [s] (filter coefficients, correction rate)
    b_acc: np.ndarray  # (3,) Butterworth numerator of the accelerometer filter (tau_acc)
    a_acc: np.ndarray  # (3,) its denominator, a[0] = 1
    b_rest: np.ndarray  # (3,) the same for the rest detection filters
    a_rest: np.ndarray
    motion_bias: bool  # estimate the bias in motion
    rest_bias: bool  # estimate the bias at rest
    p0: float  # initial (and maximum) bias variance [(rad/s)^2]
    v: float  # bias process noise per sample [(rad/s)^2]
    w_motion: float  # measurement variances [(rad/s)^2]
    w_vertical: float
    w_rest: float
    bias_clip: float  # largest bias and innovation per axis [rad/s]
    rest_min_t: float  # time the rest criteria must hold [s]
    rest_th_gyr2: float  # squared rest thresholds [(rad/s)^2]
    rest_th_acc2: float  # [(m/s^2)^2]


def initial_state(p0: float, bias0: np.ndarray) -> np.ndarray:
    """(1,) :data:`STATE` before the first sample: identity attitude parts, bias ``bias0`` (3,)
    [rad/s], P = p0 I [(rad/s)^2], the filters to be started on the first sample."""
    st = np.zeros(1, dtype=STATE)
    st["q_is"][0, 0] = st["q_ei"][0, 0] = 1.0
    st["bias"] = bias0
    st["first"] = True
    st["P"] = np.eye(3) * p0
    return st


@njit(cache=True, error_model="numpy")
def run_kernel(dt, acc, gyr, par, state):
    """The filter over a block of samples, from the state ``state`` (updated in place).

    Parameters
    ----------
    dt : (N,) float64      integration step of each sample [s] (t[k] - t[k-1]; ts on the first
                           sample of the record)
    acc, gyr : (N, 3)      specific force [m/s^2], angular rate [rad/s], sensor frame
    par : KernelParams     the fixed arguments (coefficients, switches, variances, thresholds)
    state : (1,) STATE     the filter's state (:func:`initial_state` before the first sample);
                           left as it is after the block's last sample

    Returns
    -------
    quat : (N, 4) [w x y z] sensor-to-earth; bias : (N, 3) [rad/s]; rest : (N,) bool;
    ypr : (N, 3) yaw, pitch, roll [rad] of quat (intrinsic Z-X-Y, as scipy's as_euler);
    n_gimbal : int, samples at gimbal lock (roll set to 0 there)
    """
    n = acc.shape[0]
    quat = np.empty((n, 4))
    bias_out = np.empty((n, 3))
    rest_out = np.zeros(n, dtype=np.bool_)
    ypr = np.empty((n, 3))
    n_gimbal = 0

    ts, motion_bias, rest_bias, p0, v = par.ts, par.motion_bias, par.rest_bias, par.p0, par.v
    w_motion, w_vertical, w_rest, bias_clip = par.w_motion, par.w_vertical, par.w_rest, par.bias_clip
    rest_min_t, rest_th_gyr2, rest_th_acc2 = par.rest_min_t, par.rest_th_gyr2, par.rest_th_acc2
    b_acc, a_acc, b_rest, a_rest = par.b_acc, par.a_acc, par.b_rest, par.a_rest
    ba0, ba1, ba2, aa1, aa2 = b_acc[0], b_acc[1], b_acc[2], a_acc[1], a_acc[2]
    br0, br1, br2, ar1, ar2 = b_rest[0], b_rest[1], b_rest[2], a_rest[1], a_rest[2]
    rec = state[0]
    # filter groups, each x, s0, s1, y: the raw gyro and acc for rest detection (rest filter); the
    # acc in I; R row-major and R b_hat (tau_acc filter). The s0, s1 are views of the state.
    rx, rs0, rs1, ry = np.empty(6), rec.rest_s[0], rec.rest_s[1], np.empty(6)
    ix, is0, is1, iy = np.empty(3), rec.acc_s[0], rec.acc_s[1], np.empty(3)
    hx, hs0, hs1, hy = np.empty(12), rec.r_s[0], rec.r_s[1], np.empty(12)
    rt = np.empty((3, 3))  # R^T, filled by rotmat_T
    hrt = hx[:9].reshape((3, 3)).T  # R^T whose R is hx[:9] row-major
    P = rec.P

    # sensor -> almost-inertial frame I (gyro strapdown); I -> earth E (inclination correction)
    qg0, qg1, qg2, qg3 = rec.q_is[0], rec.q_is[1], rec.q_is[2], rec.q_is[3]
    qa0, qa1, qa2, qa3 = rec.q_ei[0], rec.q_ei[1], rec.q_ei[2], rec.q_ei[3]
    b0, b1, b2 = rec.bias[0], rec.bias[1], rec.bias[2]
    g0, g1, g2 = rec.gyr_lp[0], rec.gyr_lp[1], rec.gyr_lp[2]  # low-passed gyro (rest detection)
    rest_time = rec.rest_t
    first = rec.first

    for k in range(n):
        # --- 1. strapdown integration of the bias-corrected rate: qg <- qg * exp(w dt / 2)
        wx = gyr[k, 0] - b0
        wy = gyr[k, 1] - b1
        wz = gyr[k, 2] - b2
        wn = np.sqrt(wx * wx + wy * wy + wz * wz)
        ang = wn * dt[k]
        if ang > 1e-15:
            s = np.sin(0.5 * ang) / wn
            qg0, qg1, qg2, qg3 = normalised(
                qmul(qg0, qg1, qg2, qg3, np.cos(0.5 * ang), s * wx, s * wy, s * wz)
            )

        # --- 2. rest detection on the raw signals (sensor frame)
        if rest_bias:
            for i in range(3):
                rx[i] = gyr[k, i]
                rx[3 + i] = acc[k, i]
            if first:
                _lp_init(rx, rs0, rs1, br0, br2, ar2)
            _lp(rx, rs0, rs1, ry, br0, br1, br2, ar1, ar2)
            g0, g1, g2 = ry[0], ry[1], ry[2]
            dg = (rx[0] - g0) ** 2 + (rx[1] - g1) ** 2 + (rx[2] - g2) ** 2
            da = (rx[3] - ry[3]) ** 2 + (rx[4] - ry[4]) ** 2 + (rx[5] - ry[5]) ** 2
            gl = g0**2 + g1**2 + g2**2
            if dg < rest_th_gyr2 and da < rest_th_acc2 and gl < rest_th_gyr2:
                rest_time += dt[k]
            else:
                rest_time = 0.0
        is_rest = rest_bias and rest_time >= rest_min_t
        rest_out[k] = is_rest

        # --- 3. accelerometer low-pass in the almost-inertial frame I
        rotmat_T(qg0, qg1, qg2, qg3, rt)
        ax, ay, az = acc[k, 0], acc[k, 1], acc[k, 2]
        ix[0] = rt[0, 0] * ax + rt[1, 0] * ay + rt[2, 0] * az
        ix[1] = rt[0, 1] * ax + rt[1, 1] * ay + rt[2, 1] * az
        ix[2] = rt[0, 2] * ax + rt[1, 2] * ay + rt[2, 2] * az
        if first:
            _lp_init(ix, is0, is1, ba0, ba2, aa2)
        _lp(ix, is0, is1, iy, ba0, ba1, ba2, aa1, aa2)
        f0, f1, f2 = iy[0], iy[1], iy[2]

        # --- 4. inclination correction: rotate the filtered vector into E, turn it onto +z
        rotmat_T(qa0, qa1, qa2, qa3, rt)
        ux = rt[0, 0] * f0 + rt[1, 0] * f1 + rt[2, 0] * f2
        uy = rt[0, 1] * f0 + rt[1, 1] * f1 + rt[2, 1] * f2
        uz = rt[0, 2] * f0 + rt[1, 2] * f1 + rt[2, 2] * f2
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
            qa0, qa1, qa2, qa3 = normalised(qmul(cq[0], cq[1], cq[2], cq[3], qa0, qa1, qa2, qa3))
        else:
            ux = 0.0
            uy = 0.0

        q0, q1, q2, q3 = normalised(qmul(qa0, qa1, qa2, qa3, qg0, qg1, qg2, qg3))

        # --- 5. gyro bias: Kalman-like update of b (3 states, random walk)
        if motion_bias or rest_bias:
            rotmat_T(q0, q1, q2, q3, hrt)  # R: sensor -> earth, into hx[:9]
            for i in range(3):
                hx[9 + i] = hx[3 * i] * b0 + hx[3 * i + 1] * b1 + hx[3 * i + 2] * b2
            if first:
                _lp_init(hx, hs0, hs1, ba0, ba2, aa2)
            _lp(hx, hs0, hs1, hy, ba0, ba1, ba2, aa1, aa2)
            # R low-passed: H of the motion measurement
            h00, h01, h02, h10, h11, h12 = hy[0], hy[1], hy[2], hy[3], hy[4], hy[5]
            h20, h21, h22, rbl0, rbl1 = hy[6], hy[7], hy[8], hy[9], hy[10]

            # predict: random walk, variance capped at the initial one
            if P[0, 0] < p0 and P[1, 1] < p0 and P[2, 2] < p0:
                for i in range(3):
                    P[i, i] += v
            if is_rest:  # H = I: the low-passed gyro measures b
                b0, b1, b2 = _kalman_update(
                    P,
                    (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
                    w_rest,
                    w_rest,
                    w_rest,
                    _clip(g0 - b0, bias_clip),
                    _clip(g1 - b1, bias_clip),
                    _clip(g2 - b2, bias_clip),
                    b0,
                    b1,
                    b2,
                )
                b0, b1, b2 = _clip(b0, bias_clip), _clip(b1, bias_clip), _clip(b2, bias_clip)
            elif motion_bias and not first:  # the first correction is the initial levelling
                hb0 = h00 * b0 + h01 * b1 + h02 * b2
                hb1 = h10 * b0 + h11 * b1 + h12 * b2
                hb2 = h20 * b0 + h21 * b1 + h22 * b2
                # measured R b: the negated correction rate plus the filtered R b_hat; the
                # vertical is a pseudo-measurement: no bias about the earth vertical
                b0, b1, b2 = _kalman_update(
                    P,
                    (h00, h01, h02, h10, h11, h12, h20, h21, h22),
                    w_motion,
                    w_motion,
                    w_vertical,
                    _clip(-uy / ts + rbl0 - hb0, bias_clip),
                    _clip(ux / ts + rbl1 - hb1, bias_clip),
                    _clip(-hb2, bias_clip),
                    b0,
                    b1,
                    b2,
                )
                b0, b1, b2 = _clip(b0, bias_clip), _clip(b1, bias_clip), _clip(b2, bias_clip)

        store_row(quat, bias_out, k, q0, q1, q2, q3, b0, b1, b2)
        n_gimbal += store_euler(ypr, k, q0, q1, q2, q3)
        first = False
    rec.q_is[0], rec.q_is[1], rec.q_is[2], rec.q_is[3] = qg0, qg1, qg2, qg3
    rec.q_ei[0], rec.q_ei[1], rec.q_ei[2], rec.q_ei[3] = qa0, qa1, qa2, qa3
    rec.bias[0], rec.bias[1], rec.bias[2] = b0, b1, b2
    rec.gyr_lp[0], rec.gyr_lp[1], rec.gyr_lp[2] = g0, g1, g2
    rec.rest_t = rest_time
    rec.first = first
    return quat, bias_out, rest_out, ypr, n_gimbal
