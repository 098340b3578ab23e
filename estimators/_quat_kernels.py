"""Compiled loops (numba, cached) of the quaternion filters: Madgwick, Mahony (6- and 9-axis), MEKF
(6- and 9-axis).

Conventions: quaternions [w x y z], sensor-to-world (``v_world = q v_sensor q*``); world z up, so
at rest the normalised specific force equals ``R(q)^T e_z``. The attitude algebra outside these
loops uses scipy's Rotation; inside, it is written out because a per-sample Python call would be
1000x slower. The math of each filter is in its module's docstring (madgwick.py, mahony.py,
mekf.py).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ._mag_kernels import STATE_SIZE as DETECTOR_STATE_SIZE
from ._mag_kernels import _north_in_sensor, _to_world, detector_init, detector_step, has_reference

# ---------------------------------------------------------------------------------------------
# quaternion helpers (inlined into the loops)


@nb.njit(cache=True, inline="always")
def _qmul(aw, ax, ay, az, bw, bx, by, bz):
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@nb.njit(cache=True, inline="always")
def _gravity_in_sensor(w, x, y, z):
    """R(q)^T e_z: the world's up direction in the sensor frame (q unit)."""
    return 2.0 * (x * z - w * y), 2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)


@nb.njit(cache=True, inline="always")
def _normalised_or(w, x, y, z, pw, px, py, pz):
    """(w, x, y, z) / norm, or the fallback p if the norm is 0 or not finite."""
    n = np.sqrt(w * w + x * x + y * y + z * z)
    if n > 0.0 and np.isfinite(n):
        return w / n, x / n, y / n, z / n
    return pw, px, py, pz


@nb.njit(cache=True, inline="always")
def _quat_exp(rx, ry, rz):
    """Unit quaternion of the rotation vector r [rad] (exact; series near 0)."""
    th = np.sqrt(rx * rx + ry * ry + rz * rz)
    if th < 1e-8:
        s = 0.5 - th * th / 48.0
        return np.cos(0.5 * th), s * rx, s * ry, s * rz
    s = np.sin(0.5 * th) / th
    return np.cos(0.5 * th), s * rx, s * ry, s * rz


@nb.njit(cache=True, inline="always")
def _store_row(out, bias, k, w, x, y, z, bx, by, bz):
    """Write sample k's quaternion and bias estimate."""
    out[k, 0] = w
    out[k, 1] = x
    out[k, 2] = y
    out[k, 3] = z
    bias[k, 0] = bx
    bias[k, 1] = by
    bias[k, 2] = bz


# ---------------------------------------------------------------------------------------------
# Madgwick (IMU form)


@nb.njit(cache=True)
def madgwick_loop(dt_s, acc, gyro, beta, q0):
    """(N, 4) quaternions; see estimators/madgwick.py."""
    n = len(dt_s)
    out = np.empty((n, 4))
    w, x, y, z = q0[0], q0[1], q0[2], q0[3]
    for k in range(n):
        gx, gy, gz = gyro[k, 0], gyro[k, 1], gyro[k, 2]
        # rate of change from the gyro: 0.5 q (x) [0, omega]
        dw, dx, dy, dz = _qmul(w, x, y, z, 0.0, gx, gy, gz)
        dw *= 0.5
        dx *= 0.5
        dy *= 0.5
        dz *= 0.5
        ax, ay, az = acc[k, 0], acc[k, 1], acc[k, 2]
        an = np.sqrt(ax * ax + ay * ay + az * az)
        if an > 0.0:
            vx, vy, vz = _gravity_in_sensor(w, x, y, z)
            fx = vx - ax / an
            fy = vy - ay / an
            fz = vz - az / an
            # gradient J^T f of 0.5 |f|^2, J = d(R^T e_z)/dq
            g0 = -2.0 * y * fx + 2.0 * x * fy
            g1 = 2.0 * z * fx + 2.0 * w * fy - 4.0 * x * fz
            g2 = -2.0 * w * fx + 2.0 * z * fy - 4.0 * y * fz
            g3 = 2.0 * x * fx + 2.0 * y * fy
            gn = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2 + g3 * g3)
            if gn > 0.0:
                dw -= beta * g0 / gn
                dx -= beta * g1 / gn
                dy -= beta * g2 / gn
                dz -= beta * g3 / gn
        dt = dt_s[k]
        w, x, y, z = _normalised_or(w + dw * dt, x + dx * dt, y + dy * dt, z + dz * dt, w, x, y, z)
        out[k, 0] = w
        out[k, 1] = x
        out[k, 2] = y
        out[k, 3] = z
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
        ax, ay, az = acc[k, 0], acc[k, 1], acc[k, 2]
        an = np.sqrt(ax * ax + ay * ay + az * az)
        if an > 0.0:
            ax /= an
            ay /= an
            az /= an
            vx, vy, vz = _gravity_in_sensor(w, x, y, z)
            # innovation omega_mes = measured x estimated direction, gravity ...
            ex = ay * vz - az * vy
            ey = az * vx - ax * vz
            ez = ax * vy - ay * vx
            mx, my, mz = (mag[k, 0], mag[k, 1], mag[k, 2]) if use_mag else (0.0, 0.0, 0.0)
            mn = np.sqrt(mx * mx + my * my + mz * mz)
            if mn > 0.0:
                mx /= mn
                my /= mn
                mz /= mn
                # ... plus the field, against its reference (horizontal part turned to north)
                hx, hy, hz = _to_world(w, x, y, z, mx, my, mz)
                hn = np.sqrt(hx * hx + hy * hy)
                nx, ny, nz = _north_in_sensor(w, x, y, z)
                ux, uy, uz = hn * nx + hz * vx, hn * ny + hz * vy, hn * nz + hz * vz
                un = np.sqrt(ux * ux + uy * uy + uz * uz)
                if un > 0.0:
                    ux /= un
                    uy /= un
                    uz /= un
                    ex += my * uz - mz * uy
                    ey += mz * ux - mx * uz
                    ez += mx * uy - my * ux
            bx -= k_i * ex * dt
            by -= k_i * ey * dt
            bz -= k_i * ez * dt
            ox = gyro[k, 0] - bx + k_p * ex
            oy = gyro[k, 1] - by + k_p * ey
            oz = gyro[k, 2] - bz + k_p * ez
        dw, dx, dy, dz = _qmul(w, x, y, z, 0.0, ox, oy, oz)
        h = 0.5 * dt
        w, x, y, z = _normalised_or(w + dw * h, x + dx * h, y + dy * h, z + dz * h, w, x, y, z)
        _store_row(out, bias, k, w, x, y, z, bx, by, bz)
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
def _rotmat_T(w, x, y, z, M):
    """M = R(q)^T (3x3) for a unit quaternion."""
    M[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    M[1, 0] = 2.0 * (x * y - w * z)
    M[2, 0] = 2.0 * (x * z + w * y)
    M[0, 1] = 2.0 * (x * y + w * z)
    M[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    M[2, 1] = 2.0 * (y * z - w * x)
    M[0, 2] = 2.0 * (x * z - w * y)
    M[1, 2] = 2.0 * (w * x + y * z)
    M[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@nb.njit(cache=True, inline="always")
def _inject_reset(P, G, T, dx, w, x, y, z, bx, by, bz):
    """Inject the error state dx into the nominal state and reset it: q = q (x) Exp(dtheta),
    b = b + db, P = G P G^T with G = blockdiag(M, I), M = I - [dtheta / 2]x. Returns the new state.

    With P = [[A, B], [B^T, C]], G P G^T = [[M A M^T, M B], [B^T M^T, C]]: only the attitude rows
    and columns are computed (G and T are scratch 6x6 arrays; G's top-left block holds M)."""
    ew, ex, ey, ez = _quat_exp(dx[0], dx[1], dx[2])
    w, x, y, z = _qmul(w, x, y, z, ew, ex, ey, ez)
    w, x, y, z = _normalised_or(w, x, y, z, 1.0, 0.0, 0.0, 0.0)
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


# The MEKF's whole state between samples, a flat (MEKF_STATE_SIZE,) float64 array, so that a
# record can be filtered block after block (each block starting from the state the previous one
# ended with) with the numbers of one run: index -> meaning.
MEKF_Q = slice(0, 4)  # quaternion [w x y z], sensor-to-world
MEKF_BIAS = slice(4, 7)  # gyro bias [rad/s]
MEKF_P = slice(7, 43)  # error-state covariance (6, 6), row-major [rad^2, rad^2/s, rad^2/s^2]
MEKF_G_REF = 43  # the guard's slow mean of |acc| [m/s^2]; 0: not started (the first sample starts it)
MEKF_D2 = 44  # the guard's low-passed squared relative deviation of |acc| [1]
MEKF_DET = slice(45, 45 + DETECTOR_STATE_SIZE)  # the magnetic disturbance detector's state
MEKF_STATE_SIZE = 45 + DETECTOR_STATE_SIZE


def mekf_initial_state(q0: np.ndarray, b0: np.ndarray, P0: np.ndarray) -> np.ndarray:
    """(MEKF_STATE_SIZE,) state before the first sample: quaternion ``q0`` (4,), bias ``b0`` (3,)
    [rad/s], covariance ``P0`` (6, 6); guard not started, detector fresh (no reference field)."""
    state = np.zeros(MEKF_STATE_SIZE)
    state[MEKF_Q] = q0
    state[MEKF_BIAS] = b0
    state[MEKF_P] = np.asarray(P0, dtype=np.float64).reshape(36)
    state[MEKF_DET] = detector_init()
    return state


@nb.njit(cache=True)
def mekf_loop(
    dt_s,
    acc,
    gyro,
    gyro_var,
    bias_var,
    acc_var,
    state0,
    guard_tol,
    guard_max,
    guard_tau,
    guard_ref_tau,
    mag,
    gyr_lp_norm,
    mag_var,
    det_params,
    mag_rejection,
):
    """(N, 4) quaternions, (N, 3) biases, (N, 6) covariance diagonals, the consistency
    diagnostics: (N, 3, 3) posterior attitude-error covariance, (N, 3) accelerometer innovations
    and (N, 3, 3) their covariances S (NaN where no update), and the state after the last sample
    (MEKF_STATE_SIZE,), from the state ``state0`` before the first (:func:`mekf_initial_state`;
    not modified); see estimators/mekf.py
    (the specific-force guard: guard_tol, guard_max, guard_tau [s], guard_ref_tau [s]) and estimators/mekf.py (mekf_marg) (the
    heading update: mag (N, 3) or (0, 3) for none, gyr_lp_norm (N,), mag_var [rad^2],
    det_params, mag_rejection). The next block continues exactly from the returned state: the
    scratch matrices below are rewritten before every use."""
    n = len(dt_s)
    use_mag = mag.shape[0] == n and n > 0
    st = state0[45 : 45 + DETECTOR_STATE_SIZE].copy()
    Km = np.empty(6)
    d2 = state0[MEKF_D2]
    g_ref = state0[MEKF_G_REF]
    out = np.empty((n, 4))
    bias = np.empty((n, 3))
    pdiag = np.empty((n, 6))
    p_att = np.empty((n, 3, 3))
    innov = np.full((n, 3), np.nan)
    innov_cov = np.full((n, 3, 3), np.nan)
    w, x, y, z = state0[0], state0[1], state0[2], state0[3]
    bx, by, bz = state0[4], state0[5], state0[6]
    P = state0[7:43].copy().reshape((6, 6))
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
    for k in range(n):
        dt = dt_s[k]
        # ---- predict: nominal state, then P = F P F^T + Q
        rx = (gyro[k, 0] - bx) * dt
        ry = (gyro[k, 1] - by) * dt
        rz = (gyro[k, 2] - bz) * dt
        ew, ex, ey, ez = _quat_exp(rx, ry, rz)
        w, x, y, z = _qmul(w, x, y, z, ew, ex, ey, ez)
        w, x, y, z = _normalised_or(w, x, y, z, 1.0, 0.0, 0.0, 0.0)
        _rotmat_T(ew, ex, ey, ez, Rt)  # d(dtheta)/d(dtheta) = R(omega dt)^T
        for i in range(3):
            for j in range(3):
                F[i, j] = Rt[i, j]
            F[i, i + 3] = -dt
        _matmul(F, P, T, False)
        _matmul(T, F, P, True)
        for i in range(3):
            P[i, i] += gyro_var * dt
            P[i + 3, i + 3] += bias_var * dt
        # ---- update with the accelerometer direction
        ax, ay, az = acc[k, 0], acc[k, 1], acc[k, 2]
        an = np.sqrt(ax * ax + ay * ay + az * az)
        if an > 0.0:
            vx, vy, vz = _gravity_in_sensor(w, x, y, z)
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
            if guard_tol > 0.0:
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
            mx, my, mz = _to_world(w, x, y, z, mag[k, 0], mag[k, 1], mag[k, 2])
            scale = 1.0
            if mag_rejection:
                scale, _ = detector_step(st, det_params, mx, my, mz, gyr_lp_norm[k], dt)
                if not has_reference(st):  # nothing to compare with yet: use the field
                    scale = 1.0
            if scale > 0.0 and (mx != 0.0 or my != 0.0):
                vx, vy, vz = _gravity_in_sensor(w, x, y, z)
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
        _store_row(out, bias, k, w, x, y, z, bx, by, bz)
        for i in range(6):
            pdiag[k, i] = P[i, i]
        p_att[k] = P[:3, :3]
    state = np.empty(MEKF_STATE_SIZE)
    state[0], state[1], state[2], state[3] = w, x, y, z
    state[4], state[5], state[6] = bx, by, bz
    state[7:43] = P.reshape(36)
    state[MEKF_G_REF] = g_ref
    state[MEKF_D2] = d2
    state[45 : 45 + DETECTOR_STATE_SIZE] = st
    return out, bias, pdiag, p_att, innov, innov_cov, state
