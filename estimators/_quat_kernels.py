"""Compiled loops (numba, cached) of the quaternion filters, one per family for its 6- and 9-axis
forms (the magnetometer step runs when a field array is given): Madgwick, Mahony, MEKF.

Conventions: quaternions [w x y z], sensor-to-world (``v_world = q v_sensor q*``); world z up, so
at rest the normalised specific force equals ``R(q)^T e_z``. The building blocks are
:mod:`imusim.estimators._nb`'s. The math of each filter is in its module's docstring
(madgwick.py, mahony.py, mekf.py: each holds its 6- and 9-axis forms).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from ._mag_kernels import DETECTOR_STATE_SIZE, NO_DETECTOR, DetectorParams, detector_init, detector_step
from ._mag_kernels import has_reference
from ._nb import direction, north_in_sensor, normalised_or, qmul, quat_exp, row3_or_zero, rotmat_T, store_quat
from ._nb import store_row, to_world, up_in_sensor

# ---------------------------------------------------------------------------------------------
# Madgwick, IMU and MARG forms

NO_MAG = np.zeros((0, 3))  # the magnetometer argument of a 6-axis form: none
_SQRT_HALF = np.sqrt(0.5)


@nb.njit(cache=True)
def madgwick_marg_state(q0):
    """(4,) state of :func:`madgwick_loop` with a magnetometer, before the first sample, from the
    starting attitude ``q0`` (4,) [w x y z] (ENU): the quaternion in Madgwick's world."""
    c = _SQRT_HALF
    return np.array(qmul(c, 0.0, 0.0, -c, q0[0], q0[1], q0[2], q0[3]))


@nb.njit(cache=True)
def madgwick_loop(dt_s, acc, gyro, mag, beta, state):
    """(N, 4) quaternions (ENU) of a block from the state ``state`` (4,) (updated in place: the
    next block continues from it); see estimators/madgwick.py and, with the magnetometer ``mag``
    (N, 3) (a (0, 3) array for none), estimators/madgwick.py (madgwick_marg).

    Without a magnetometer the state is the ENU quaternion itself (the start ``q0``). With one it
    is kept in Madgwick's world (north on x, west on y, z up; :func:`madgwick_marg_state` before
    the first sample): ``q_nwu = Rz(-90 deg) (x) q_enu``, and every output row turned back (the
    next block starts from the state, not from a row turned again: that would not give it bit
    for bit). His polynomial forms of f and J are used as written: forms that agree on unit
    quaternions differ in the radial part of J^T f, and since J^T f is normalised that part
    changes the step."""
    n = len(dt_s)
    use_mag = mag.shape[0] == n
    out = np.empty((n, 4))
    c = _SQRT_HALF
    w, x, y, z = state[0], state[1], state[2], state[3]
    for k in range(n):
        # rate of change from the gyro: 0.5 q (x) [0, omega]
        dw, dx, dy, dz = qmul(w, x, y, z, 0.0, gyro[k, 0], gyro[k, 1], gyro[k, 2])
        dw *= 0.5
        dx *= 0.5
        dy *= 0.5
        dz *= 0.5
        ax, ay, az, has_acc = direction(acc[k, 0], acc[k, 1], acc[k, 2])
        if has_acc:
            vx, vy, vz = up_in_sensor(w, x, y, z)
            fx, fy, fz = vx - ax, vy - ay, vz - az
            # accelerometer part J_a^T f_a, J_a = d(R^T e_z)/dq
            g0 = -2.0 * y * fx + 2.0 * x * fy
            g1 = 2.0 * z * fx + 2.0 * w * fy - 4.0 * x * fz
            g2 = -2.0 * w * fx + 2.0 * z * fy - 4.0 * y * fz
            g3 = 2.0 * x * fx + 2.0 * y * fy
            mx, my, mz = row3_or_zero(mag, k, use_mag)
            mx, my, mz, has_mag = direction(mx, my, mz)
            if has_mag:
                # reference field b = [b_x, 0, b_z]: the measured one in the world, turned to north
                hx, hy, hz = to_world(w, x, y, z, mx, my, mz)
                bx = np.sqrt(hx * hx + hy * hy)
                bz = hz
                ex = 2.0 * bx * (0.5 - y * y - z * z) + 2.0 * bz * (x * z - w * y) - mx
                ey = 2.0 * bx * (x * y - w * z) + 2.0 * bz * (w * x + y * z) - my
                ez = 2.0 * bx * (w * y + x * z) + 2.0 * bz * (0.5 - x * x - y * y) - mz
                # magnetometer part J_m^T f_m (Madgwick 2010, eq. 32)
                g0 += (-2.0 * bz * y) * ex + (-2.0 * bx * z + 2.0 * bz * x) * ey + (2.0 * bx * y) * ez
                g1 += (
                    (2.0 * bz * z) * ex
                    + (2.0 * bx * y + 2.0 * bz * w) * ey
                    + (2.0 * bx * z - 4.0 * bz * x) * ez
                )
                g2 += (
                    (-4.0 * bx * y - 2.0 * bz * w) * ex
                    + (2.0 * bx * x + 2.0 * bz * z) * ey
                    + (2.0 * bx * w - 4.0 * bz * y) * ez
                )
                g3 += (
                    (-4.0 * bx * z + 2.0 * bz * x) * ex
                    + (-2.0 * bx * w + 2.0 * bz * y) * ey
                    + (2.0 * bx * x) * ez
                )
            gn = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2 + g3 * g3)
            if gn > 0.0:
                dw -= beta * g0 / gn
                dx -= beta * g1 / gn
                dy -= beta * g2 / gn
                dz -= beta * g3 / gn
        dt = dt_s[k]
        w, x, y, z = normalised_or(w + dw * dt, x + dx * dt, y + dy * dt, z + dz * dt, w, x, y, z)
        if use_mag:
            out[k, 0], out[k, 1], out[k, 2], out[k, 3] = qmul(c, 0.0, 0.0, c, w, x, y, z)
        else:
            store_quat(out, k, w, x, y, z)
    state[0], state[1], state[2], state[3] = w, x, y, z
    return out


# ---------------------------------------------------------------------------------------------
# Mahony (explicit complementary filter, IMU form, with the bias integral)


@nb.njit(cache=True)
def mahony_loop(dt_s, acc, gyro, mag, k_p, k_i, q0, b0):
    """(N, 4) quaternions and (N, 3) bias estimates [rad/s]; see estimators/mahony.py and, with the
    magnetometer mag (N, 3) (a (0, 3) array for none), estimators/mahony.py."""
    n = len(dt_s)
    use_mag = mag.shape[0] == n
    out = np.empty((n, 4))
    bias = np.empty((n, 3))
    w, x, y, z = q0[0], q0[1], q0[2], q0[3]
    bx, by, bz = b0[0], b0[1], b0[2]
    for k in range(n):
        dt = dt_s[k]
        ox, oy, oz = gyro[k, 0] - bx, gyro[k, 1] - by, gyro[k, 2] - bz
        ax, ay, az, has_acc = direction(acc[k, 0], acc[k, 1], acc[k, 2])
        if has_acc:
            vx, vy, vz = up_in_sensor(w, x, y, z)
            # innovation omega_mes = measured x estimated direction, gravity ...
            ex = ay * vz - az * vy
            ey = az * vx - ax * vz
            ez = ax * vy - ay * vx
            mx, my, mz = row3_or_zero(mag, k, use_mag)
            mx, my, mz, has_mag = direction(mx, my, mz)
            if has_mag:
                # ... plus the field, against its reference (horizontal part turned to north)
                hx, hy, hz = to_world(w, x, y, z, mx, my, mz)
                hn = np.sqrt(hx * hx + hy * hy)
                nx, ny, nz = north_in_sensor(w, x, y, z)
                ux, uy, uz = hn * nx + hz * vx, hn * ny + hz * vy, hn * nz + hz * vz
                ux, uy, uz, has_ref = direction(ux, uy, uz)
                if has_ref:
                    ex += my * uz - mz * uy
                    ey += mz * ux - mx * uz
                    ez += mx * uy - my * ux
            bx -= k_i * ex * dt
            by -= k_i * ey * dt
            bz -= k_i * ez * dt
            ox = gyro[k, 0] - bx + k_p * ex
            oy = gyro[k, 1] - by + k_p * ey
            oz = gyro[k, 2] - bz + k_p * ez
        dw, dx, dy, dz = qmul(w, x, y, z, 0.0, ox, oy, oz)
        h = 0.5 * dt
        w, x, y, z = normalised_or(w + dw * h, x + dx * h, y + dy * h, z + dz * h, w, x, y, z)
        store_row(out, bias, k, w, x, y, z, bx, by, bz)
    return out, bias


# ---------------------------------------------------------------------------------------------
# MEKF: error state x = [dtheta (3, sensor frame), dbias (3)], q_true = q (x) Exp(dtheta)


@nb.njit(cache=True, inline="always")
def _matmul(A, B, C, transpose_b):
    """C = A @ B (or A @ B.T) for small dense matrices (no BLAS call per sample)."""
    n, m = A.shape
    p = B.shape[0] if transpose_b else B.shape[1]
    for i in range(n):
        for j in range(p):
            s = 0.0
            for k in range(m):
                s += A[i, k] * (B[j, k] if transpose_b else B[k, j])
            C[i, j] = s


@nb.njit(cache=True, inline="always")
def _inject_reset(P, G, T, dx, w, x, y, z, bx, by, bz):
    """Inject the error state dx into the nominal state and reset it: q = q (x) Exp(dtheta),
    b = b + db, P = G P G^T with G = blockdiag(M, I), M = I - [dtheta / 2]x. Returns the new state.

    With P = [[A, B], [B^T, C]], G P G^T = [[M A M^T, M B], [B^T M^T, C]]: only the attitude rows
    and columns are computed (G and T are scratch 6x6 arrays; G's top-left block holds M)."""
    ew, ex, ey, ez = quat_exp(dx[0], dx[1], dx[2])
    w, x, y, z = qmul(w, x, y, z, ew, ex, ey, ez)
    w, x, y, z = normalised_or(w, x, y, z, 1.0, 0.0, 0.0, 0.0)
    hx, hy, hz = 0.5 * dx[0], 0.5 * dx[1], 0.5 * dx[2]
    G[0, 1] = hz
    G[0, 2] = -hy
    G[1, 0] = -hz
    G[1, 2] = hx
    G[2, 0] = hy
    G[2, 1] = -hx
    for i in range(3):  # T[:3, :] = M P[:3, :]
        for j in range(6):
            T[i, j] = G[i, 0] * P[0, j] + G[i, 1] * P[1, j] + G[i, 2] * P[2, j]
    for i in range(3):
        for j in range(3):  # M A M^T
            P[i, j] = T[i, 0] * G[j, 0] + T[i, 1] * G[j, 1] + T[i, 2] * G[j, 2]
        for j in range(3, 6):  # M B and its transpose
            P[i, j] = T[i, j]
            P[j, i] = T[i, j]
    return w, x, y, z, bx + dx[3], by + dx[4], bz + dx[5]


# The MEKF's whole state between samples, a (1,) array of this record type, so that a record can
# be filtered block after block (each block starting from the state the previous one ended with)
# with the numbers of one run.
MEKF_STATE = np.dtype(
    [
        ("q", np.float64, 4),  # quaternion [w x y z], sensor-to-world
        ("bias", np.float64, 3),  # gyro bias [rad/s]
        ("P", np.float64, (6, 6)),  # error-state covariance [rad^2, rad^2/s, rad^2/s^2]
        # the guard's slow mean of |acc| [m/s^2]; 0: not started (the first sample starts it)
        ("g_ref", np.float64),
        ("d2", np.float64),  # the guard's low-passed squared relative deviation of |acc| [1]
        ("detector", np.float64, DETECTOR_STATE_SIZE),  # the magnetic disturbance detector's state
    ]
)


class MekfParams(NamedTuple):
    """The fixed arguments of :func:`mekf_loop` (estimators/mekf.py: mekf and mekf_marg); the
    heading-update ones keep their defaults in the 6-axis form."""

    gyro_var: float  # [rad^2/s]
    bias_var: float  # [rad^2/s^3]
    acc_var: float  # [rad^2]
    guard_tol: float  # [1]; 0: no specific-force guard
    guard_max: float  # [1]
    guard_tau_s: float  # [s]
    guard_ref_tau_s: float  # [s]
    mag_var: float = 1.0  # [rad^2]
    mag_rejection: bool = False
    detector: DetectorParams = NO_DETECTOR


def mekf_initial_state(q0: np.ndarray, b0: np.ndarray, P0: np.ndarray) -> np.ndarray:
    """(1,) :data:`MEKF_STATE` before the first sample: quaternion ``q0`` (4,), bias ``b0`` (3,)
    [rad/s], covariance ``P0`` (6, 6); guard not started, detector fresh (no reference field)."""
    state = np.zeros(1, dtype=MEKF_STATE)
    state["q"] = q0
    state["bias"] = b0
    state["P"] = P0
    state["detector"] = detector_init()
    return state


@nb.njit(cache=True)
def mekf_loop(dt_s, acc, gyro, mag, gyr_lp_norm, par, state0):
    """(N, 4) quaternions, (N, 3) biases, (N, 6) covariance diagonals, the consistency
    diagnostics: (N, 3, 3) posterior attitude-error covariance, (N, 3) accelerometer innovations
    and (N, 3, 3) their covariances S (NaN where no update), and the state after the last sample
    (1,) :data:`MEKF_STATE`, from the state ``state0`` before the first (:func:`mekf_initial_state`;
    not modified) with the parameters ``par`` (:class:`MekfParams`); see estimators/mekf.py (the
    specific-force guard) and estimators/mekf.py (mekf_marg; the heading update: mag (N, 3) or (0, 3)
    for none, gyr_lp_norm (N,) [rad/s]). The next block continues exactly from the returned
    state: the scratch matrices below are rewritten before every use."""
    # no history kept (the causal filter); made here, not a module constant, which numba would
    # freeze read-only
    none = (np.zeros((0, 4)), np.zeros((0, 3, 3)), np.zeros((0, 6, 6)), np.zeros((0, 6, 6)))
    return mekf_steps(dt_s, acc, gyro, mag, gyr_lp_norm, par, state0, none, np.zeros(0))


@nb.njit(cache=True)
def mekf_steps(dt_s, acc, gyro, mag, gyr_lp_norm, par, state0, history, guard_factor):
    """:func:`mekf_loop`, also keeping in ``history`` what a smoother's backward pass needs of
    each sample k, when its arrays have N rows (nothing kept when they have 0): ``(q_pred (N,
    4), rt (N, 3, 3), p_pred (N, 6, 6), p_filt (N, 6, 6))``, the predicted quaternion before the
    updates, the attitude block R(omega dt)^T of the transition F from sample k - 1 (its bias
    block is -dt I, dt = ``dt_s[k]``), the predicted and the filtered (after every update and
    reset) error-state covariances. The numbers of the filter are the same either way.
    ``guard_factor`` (N,) [1], when given (else (0,)), is the factor on acc_var of each sample in
    place of the specific-force guard's own (the smoother's guard that also looks ahead)."""
    gyro_var, bias_var, acc_var = par.gyro_var, par.bias_var, par.acc_var
    guard_tol, guard_max = par.guard_tol, par.guard_max
    guard_tau, guard_ref_tau = par.guard_tau_s, par.guard_ref_tau_s
    mag_var, mag_rejection, det_params = par.mag_var, par.mag_rejection, par.detector
    s0 = state0[0]
    n = len(dt_s)
    use_mag = mag.shape[0] == n and n > 0
    st = s0.detector.copy()
    Km = np.empty(6)
    d2 = s0.d2
    g_ref = s0.g_ref
    out = np.empty((n, 4))
    bias = np.empty((n, 3))
    pdiag = np.empty((n, 6))
    p_att = np.empty((n, 3, 3))
    innov = np.full((n, 3), np.nan)
    innov_cov = np.full((n, 3, 3), np.nan)
    w, x, y, z = s0.q[0], s0.q[1], s0.q[2], s0.q[3]
    bx, by, bz = s0.bias[0], s0.bias[1], s0.bias[2]
    P = s0.P.copy()
    F = np.zeros((6, 6))  # constant part: [[., 0], [0, I]]; per sample the Rt block and -dt
    for i in range(3):
        F[i + 3, i + 3] = 1.0
    G = np.eye(6)  # reset Jacobian; per update only its skew block
    T = np.empty((6, 6))
    H = np.zeros((3, 6))
    PHt = np.empty((6, 3))
    S = np.empty((3, 3))
    Si = np.empty((3, 3))
    K = np.empty((6, 3))
    A = np.empty((6, 6))
    Rt = np.empty((3, 3))
    dx = np.empty(6)
    q_pred, rt_hist, p_pred, p_filt = history
    keep = q_pred.shape[0] == n
    given_guard = guard_factor.shape[0] == n
    for k in range(n):
        dt = dt_s[k]
        # ---- predict: nominal state, then P = F P F^T + Q
        rx = (gyro[k, 0] - bx) * dt
        ry = (gyro[k, 1] - by) * dt
        rz = (gyro[k, 2] - bz) * dt
        ew, ex, ey, ez = quat_exp(rx, ry, rz)
        w, x, y, z = qmul(w, x, y, z, ew, ex, ey, ez)
        w, x, y, z = normalised_or(w, x, y, z, 1.0, 0.0, 0.0, 0.0)
        rotmat_T(ew, ex, ey, ez, Rt)  # d(dtheta)/d(dtheta) = R(omega dt)^T
        for i in range(3):
            for j in range(3):
                F[i, j] = Rt[i, j]
            F[i, i + 3] = -dt
        _matmul(F, P, T, False)
        _matmul(T, F, P, True)
        for i in range(3):
            P[i, i] += gyro_var * dt
            P[i + 3, i + 3] += bias_var * dt
        if keep:
            store_quat(q_pred, k, w, x, y, z)
            rt_hist[k] = Rt
            p_pred[k] = P
        # ---- update with the accelerometer direction
        ax, ay, az = acc[k, 0], acc[k, 1], acc[k, 2]
        an = np.sqrt(ax * ax + ay * ay + az * az)
        if an > 0.0:
            vx, vy, vz = up_in_sensor(w, x, y, z)
            # h(dtheta) = Exp(dtheta)^T v ~ v + [v]x dtheta  ->  H = [[v]x, 0]
            H[0, 0] = 0.0
            H[0, 1] = -vz
            H[0, 2] = vy
            H[1, 0] = vz
            H[1, 1] = 0.0
            H[1, 2] = -vx
            H[2, 0] = -vy
            H[2, 1] = vx
            H[2, 2] = 0.0
            _matmul(P, H, PHt, True)
            _matmul(H, PHt, S, False)
            # guard against specific force that is not gravity: R grows with the norm's deviation
            # (low-passed squared deviation of the norm from its own slow mean: the sensor moves)
            r_acc = acc_var
            if given_guard:
                r_acc = acc_var * guard_factor[k]
            elif guard_tol > 0.0:
                if g_ref == 0.0:
                    g_ref = an
                g_ref += (1.0 - np.exp(-dt / guard_ref_tau)) * (an - g_ref)
                dev = (an - g_ref) / g_ref
                d2 += (1.0 - np.exp(-dt / guard_tau)) * (dev * dev - d2)
                r_acc = acc_var * min(1.0 + d2 / (guard_tol * guard_tol), guard_max)
            for i in range(3):
                S[i, i] += r_acc
            # S^-1 by cofactors (S is symmetric positive definite)
            c00 = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
            c01 = S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]
            c02 = S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]
            det = S[0, 0] * c00 + S[0, 1] * c01 + S[0, 2] * c02
            Si[0, 0] = c00 / det
            Si[1, 0] = c01 / det
            Si[2, 0] = c02 / det
            Si[0, 1] = (S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]) / det
            Si[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) / det
            Si[2, 1] = (S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]) / det
            Si[0, 2] = (S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]) / det
            Si[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) / det
            Si[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) / det
            _matmul(PHt, Si, K, False)
            y0 = ax / an - vx
            y1 = ay / an - vy
            y2 = az / an - vz
            innov[k, 0] = y0
            innov[k, 1] = y1
            innov[k, 2] = y2
            innov_cov[k] = S
            for i in range(6):
                dx[i] = K[i, 0] * y0 + K[i, 1] * y1 + K[i, 2] * y2
            # Joseph form: P = (I - K H) P (I - K H)^T + K R K^T
            for i in range(6):
                for j in range(6):
                    s = 1.0 if i == j else 0.0
                    for m in range(3):
                        s -= K[i, m] * H[m, j]
                    A[i, j] = s
            _matmul(A, P, T, False)
            _matmul(T, A, P, True)
            for i in range(6):
                for j in range(6):
                    P[i, j] += r_acc * (K[i, 0] * K[j, 0] + K[i, 1] * K[j, 1] + K[i, 2] * K[j, 2])
            w, x, y, z, bx, by, bz = _inject_reset(P, G, T, dx, w, x, y, z, bx, by, bz)
        # ---- heading update with the magnetometer (mekf_marg)
        if use_mag and (mag[k, 0] != 0.0 or mag[k, 1] != 0.0 or mag[k, 2] != 0.0):
            mx, my, mz = to_world(w, x, y, z, mag[k, 0], mag[k, 1], mag[k, 2])
            scale = 1.0
            if mag_rejection:
                scale, _ = detector_step(st, det_params, mx, my, mz, gyr_lp_norm[k], dt)
                if not has_reference(st):  # nothing to compare with yet: use the field
                    scale = 1.0
            if scale > 0.0 and (mx != 0.0 or my != 0.0):
                vx, vy, vz = up_in_sensor(w, x, y, z)
                # h(dtheta) = heading of the field - v . dtheta, z = 0  ->  H = [-v^T, 0]
                r_mag = mag_var / scale
                for i in range(6):
                    PHt[i, 0] = -(P[i, 0] * vx + P[i, 1] * vy + P[i, 2] * vz)
                s_mag = -(vx * PHt[0, 0] + vy * PHt[1, 0] + vz * PHt[2, 0]) + r_mag
                for i in range(6):
                    Km[i] = PHt[i, 0] / s_mag
                # heading only: the attitude and bias parts of the gain projected on the world vertical
                kv = Km[0] * vx + Km[1] * vy + Km[2] * vz
                Km[0], Km[1], Km[2] = kv * vx, kv * vy, kv * vz
                kb = Km[3] * vx + Km[4] * vy + Km[5] * vz
                Km[3], Km[4], Km[5] = kb * vx, kb * vy, kb * vz
                innov_mag = -np.arctan2(mx, my)
                for i in range(6):
                    dx[i] = Km[i] * innov_mag
                # Joseph form (valid for the projected, suboptimal gain), rank one: with u = P H^T and
                # c = H P H^T, (I - K H) P (I - K H)^T + r K K^T = P - K u^T - u K^T + (c + r) K K^T
                c_r = s_mag  # c + r
                for i in range(6):
                    for j in range(6):
                        P[i, j] += -Km[i] * PHt[j, 0] - PHt[i, 0] * Km[j] + c_r * Km[i] * Km[j]
                w, x, y, z, bx, by, bz = _inject_reset(P, G, T, dx, w, x, y, z, bx, by, bz)
        # keep P symmetric against rounding
        for i in range(6):
            for j in range(i + 1, 6):
                s = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = s
                P[j, i] = s
        store_row(out, bias, k, w, x, y, z, bx, by, bz)
        for i in range(6):
            pdiag[k, i] = P[i, i]
        p_att[k] = P[:3, :3]
        if keep:
            p_filt[k] = P
    state = np.empty(1, dtype=state0.dtype)
    s1 = state[0]
    s1.q[0], s1.q[1], s1.q[2], s1.q[3] = w, x, y, z
    s1.bias[0], s1.bias[1], s1.bias[2] = bx, by, bz
    s1.P[:] = P
    s1.g_ref = g_ref
    s1.d2 = d2
    s1.detector[:] = st
    return out, bias, pdiag, p_att, innov, innov_cov, state
