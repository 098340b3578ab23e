"""Cascaded quadrotor flight controller, compiled with numba.

Loops, outermost first (all on the true state of the body: position and velocity in the world
frame ENU, attitude quaternion body-to-world, angular rate in the body frame)::

    position PID  -> desired acceleration a = a_ref + Kp e_p + Kd e_v + Ki int(e_p)
                     -> thrust vector f = m (a + g e_z), tilt limited to TILT_MAX
    thrust vector + yaw -> desired attitude R_des = [b_x b_y b_z], b_z = f / |f|,
                     b_x = unit(forward(yaw) x b_z)  (board/body frame: y forward, x right, z up)
    attitude P    -> body rate command w_c = 2 K_att sign(q_e,w) vec(q_e) + q_e w_ff,
                     q_e = conj(q) q_des, limited to RATE_MAX (not in the thrust mode)
    body rate P   -> torque tau = J (K_rate (w_c - w) + wdot_ff) + w x J w
    mixer         -> rotor thrusts solving A u = [T, tau_x, tau_y, tau_z], A from the rotor
                     positions and yaw coefficients; with motor limits: yaw torque is given up
                     first, then the torques are scaled, then the collective is shifted to fit.

Collective thrust T = f . b_z (current body z). Three reference modes (column ``REF_MODE``):

* ``MODE_POSITION`` -- full cascade following pos/vel/acc/yaw references;
* ``MODE_ATTITUDE`` -- attitude from the reference quaternion, altitude held by the z PID,
  T = m (g + a_z) / cos(tilt); horizontal position free (attitude step tests);
* ``MODE_THRUST`` -- attitude quaternion with feed-forward body rate and rate derivative, and a
  given collective thrust (flips: a full turn passes every Euler singularity, quaternions do not
  care).

The controller runs every ``decimation`` physics steps (rate a setting, default 500 Hz) and holds its
rotor commands in between; the rotors themselves lag the commands (first-order, see
``models/quadrotor.xml``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from imusim.sim.health import DIAG_ATT_ERR_RAD, DIAG_MOTOR_AT_LIMIT, DIAG_POS_ERR_M, DIAG_TILT_CLIPPED

# Reference row layout (one row per controller tick).
REF_MODE = 0
REF_POS = slice(1, 4)  # [m] world
REF_VEL = slice(4, 7)  # [m/s] world
REF_ACC = slice(7, 10)  # [m/s^2] world
REF_YAW = 10  # [rad]
REF_YAW_RATE = 11  # [rad/s]
REF_QUAT = slice(12, 16)  # [w x y z] body-to-world
REF_W_FF = slice(16, 19)  # [rad/s] body (desired frame)
REF_WDOT_FF = slice(19, 22)  # [rad/s^2] body (desired frame)
REF_THRUST = 22  # [N] collective, thrust mode
REF_WIDTH = 23

MODE_POSITION = 0
MODE_ATTITUDE = 1
MODE_THRUST = 2

# Parameter vector layout.
P_MASS, P_G = 0, 1
P_J = slice(2, 5)
P_AINV = slice(5, 21)  # 4x4 inverse allocation matrix, row-major
P_TMIN, P_TMAX = 21, 22
P_TILT_MAX, P_DT = 23, 24
P_RATE_MAX = slice(25, 28)
P_KP = slice(28, 31)
P_KD = slice(31, 34)
P_KI = slice(34, 37)
P_IMAX = 37
P_KATT = slice(38, 41)
P_KRATE = slice(41, 44)
P_WIDTH = 44

STATE_WIDTH = 3  # position integrator [m s]
WORK_WIDTH = 64  # scratch floats for one tick (no allocation inside the loop)


@dataclass
class Gains:
    """Controller gains (per axis x, y, z of the world for position; body for attitude and rate).

    Attributes
    ----------
    kp_pos_1_s2, kd_pos_1_s, ki_pos_1_s3 : (3,) float
        Position PID [1/s^2, 1/s, 1/s^3] (acceleration per metre, per m/s, per m s).
    i_max_m_s : float
        Clamp of each position integrator [m s].
    k_att_1_s : (3,) float
        Attitude P gain [rad/s per rad].
    k_rate_1_s : (3,) float
        Body-rate P gain [rad/s^2 per rad/s].
    rate_max_rad_s : (3,) float
        Body-rate command limit in the position and attitude modes [rad/s].
    tilt_max_deg : float
        Largest tilt the position loop may ask for [deg].
    """

    kp_pos_1_s2: tuple = (6.0, 6.0, 8.0)
    kd_pos_1_s: tuple = (4.2, 4.2, 5.0)
    ki_pos_1_s3: tuple = (1.0, 1.0, 2.0)
    i_max_m_s: float = 1.0
    k_att_1_s: tuple = (10.0, 10.0, 5.0)
    k_rate_1_s: tuple = (30.0, 30.0, 15.0)
    rate_max_rad_s: tuple = (5.0, 5.0, 2.0)
    tilt_max_deg: float = 40.0


def allocation_matrix(pos_body_m: np.ndarray, yaw_coeff_m: np.ndarray) -> np.ndarray:
    """(4, 4) matrix A with A @ u = [T, tau_x, tau_y, tau_z] for rotor thrusts u [N].

    Thrust u_i along body z at ``pos_body_m[i]`` = (x, y, z) gives torque (y u_i, -x u_i, 0) plus
    the reaction ``yaw_coeff_m[i] * u_i`` about z.
    """
    pos = np.asarray(pos_body_m, dtype=np.float64)
    return np.vstack([np.ones(len(pos)), pos[:, 1], -pos[:, 0], np.asarray(yaw_coeff_m)])


def pack_params(
    mass_kg: float,
    gravity_m_s2: float,
    inertia_kg_m2,
    pos_body_m,
    yaw_coeff_m,
    thrust_range_n,
    dt_ctrl_s: float,
    gains: Gains,
) -> np.ndarray:
    """All constant controller inputs in one float vector (layout ``P_*``), for the compiled code.

    Parameters
    ----------
    mass_kg : float
    gravity_m_s2 : float
        Magnitude of gravity [m/s^2].
    inertia_kg_m2 : (3,) float
        Principal moments about body x, y, z [kg m^2].
    pos_body_m : (4, 3) float
    yaw_coeff_m : (4,) float
    thrust_range_n : (4, 2) float
        Rotor thrust limits [N] (the tightest common range is used).
    dt_ctrl_s : float
        Controller period [s].
    gains : Gains
    """
    p = np.zeros(P_WIDTH)
    p[P_MASS], p[P_G] = mass_kg, gravity_m_s2
    p[P_J] = inertia_kg_m2
    p[P_AINV] = np.linalg.inv(allocation_matrix(pos_body_m, yaw_coeff_m)).ravel()
    rng = np.asarray(thrust_range_n)
    p[P_TMIN], p[P_TMAX] = rng[:, 0].max(), rng[:, 1].min()
    p[P_TILT_MAX] = np.radians(gains.tilt_max_deg)
    p[P_DT] = dt_ctrl_s
    p[P_RATE_MAX] = gains.rate_max_rad_s
    p[P_KP], p[P_KD], p[P_KI] = gains.kp_pos_1_s2, gains.kd_pos_1_s, gains.ki_pos_1_s3
    p[P_IMAX] = gains.i_max_m_s
    p[P_KATT], p[P_KRATE] = gains.k_att_1_s, gains.k_rate_1_s
    return p


# Hand-written on purpose, not imusim.core.rotations: this runs inside the compiled controller
# loop (nopython mode), where scipy's Rotation cannot be called.
@numba.njit(cache=True, fastmath=False)
def _quat_mul(a, b, out):
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]


@numba.njit(cache=True)
def _rotate(q, v, out):
    """out = R(q) v for a unit quaternion q [w x y z]: v + 2 w (u x v) + 2 u x (u x v)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    cx = y * v[2] - z * v[1]
    cy = z * v[0] - x * v[2]
    cz = x * v[1] - y * v[0]
    out[0] = v[0] + 2.0 * (w * cx + y * cz - z * cy)
    out[1] = v[1] + 2.0 * (w * cy + z * cx - x * cz)
    out[2] = v[2] + 2.0 * (w * cz + x * cy - y * cx)


@numba.njit(cache=True)
def _mat_to_quat(R, q):
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q[0] = 0.25 * s
        q[1] = (R[2, 1] - R[1, 2]) / s
        q[2] = (R[0, 2] - R[2, 0]) / s
        q[3] = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q[0] = (R[2, 1] - R[1, 2]) / s
        q[1] = 0.25 * s
        q[2] = (R[0, 1] + R[1, 0]) / s
        q[3] = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q[0] = (R[0, 2] - R[2, 0]) / s
        q[1] = (R[0, 1] + R[1, 0]) / s
        q[2] = 0.25 * s
        q[3] = (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q[0] = (R[1, 0] - R[0, 1]) / s
        q[1] = (R[0, 2] + R[2, 0]) / s
        q[2] = (R[1, 2] + R[2, 1]) / s
        q[3] = 0.25 * s


@numba.njit(cache=True)
def _attitude_from_thrust(f, yaw, R_des, q_des):
    """Desired attitude: body z along f, body y (nose) as close to heading ``yaw`` as possible."""
    n = np.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    bz0, bz1, bz2 = f[0] / n, f[1] / n, f[2] / n
    fx, fy = -np.sin(yaw), np.cos(yaw)  # level forward direction at this heading
    # b_x = forward x b_z
    bx0 = fy * bz2
    bx1 = -fx * bz2
    bx2 = fx * bz1 - fy * bz0
    m = np.sqrt(bx0 * bx0 + bx1 * bx1 + bx2 * bx2)
    bx0, bx1, bx2 = bx0 / m, bx1 / m, bx2 / m
    # b_y = b_z x b_x
    by0 = bz1 * bx2 - bz2 * bx1
    by1 = bz2 * bx0 - bz0 * bx2
    by2 = bz0 * bx1 - bz1 * bx0
    R_des[0, 0], R_des[1, 0], R_des[2, 0] = bx0, bx1, bx2
    R_des[0, 1], R_des[1, 1], R_des[2, 1] = by0, by1, by2
    R_des[0, 2], R_des[1, 2], R_des[2, 2] = bz0, bz1, bz2
    _mat_to_quat(R_des, q_des)


@numba.njit(cache=True)
def _mix(T, tau, p, u, d):
    """Rotor thrusts for collective T [N] and body torque tau [N m] within the motor limits.

    ``d`` is a (4,) scratch array.
    """
    ainv = p[P_AINV].reshape((4, 4))
    tmin, tmax = p[P_TMIN], p[P_TMAX]
    for use_yaw in (1.0, 0.0):
        for i in range(4):
            d[i] = ainv[i, 1] * tau[0] + ainv[i, 2] * tau[1] + ainv[i, 3] * tau[2] * use_yaw
        if d.max() - d.min() <= tmax - tmin:
            break
    spread = d.max() - d.min()
    if spread > tmax - tmin:
        d *= (tmax - tmin) / spread
    base = T / 4.0
    hi = base + d.max()
    lo = base + d.min()
    if hi > tmax:
        base -= hi - tmax
    elif lo < tmin:
        base += tmin - lo
    for i in range(4):
        u[i] = min(max(base + d[i], tmin), tmax)


@numba.njit(cache=True)
def control_update(qpos, qvel, ref, p, state, u, work, diag):
    """One controller tick: true state + reference row -> rotor thrust commands ``u`` [N].

    Parameters
    ----------
    qpos : (7,) float
        Free joint position: body position [m] world, quaternion [w x y z] body-to-world.
    qvel : (6,) float
        Linear velocity [m/s] world, angular velocity [rad/s] body.
    ref : (REF_WIDTH,) float
        Reference row (layout ``REF_*``).
    p : (P_WIDTH,) float
        Constants from :func:`pack_params`.
    state : (STATE_WIDTH,) float
        Position integrator [m s], updated in place.
    u : (4,) float
        Output rotor thrust commands [N], written in place.
    work : (WORK_WIDTH,) float
        Scratch space, reused from tick to tick.
    diag : (health.DIAG_WIDTH,) float
        Written in place: whether the tilt was clipped and a rotor sits at a thrust limit, the
        position error [m] (-1 outside the position mode) and the attitude error [rad]
        (:mod:`imusim.sim.health`).
    """
    mass, g, dt = p[P_MASS], p[P_G], p[P_DT]
    J = p[P_J]
    q = qpos[3:7]
    w = qvel[3:6]
    R_des = work[9:18].reshape((3, 3))
    bz = work[18:21]  # body z axis in the world frame
    ff_body = work[21:24]
    q_des, qc, qe = work[27:31], work[31:35], work[35:39]
    w_ff, wdot_ff, a = work[39:42], work[42:45], work[45:48]
    f, w_c, Jw, tau = work[48:51], work[51:54], work[54:57], work[57:60]
    d_mix = work[60:64]
    w_ff[:] = 0.0
    wdot_ff[:] = 0.0
    bz[0] = 2.0 * (q[1] * q[3] + q[0] * q[2])
    bz[1] = 2.0 * (q[2] * q[3] - q[0] * q[1])
    bz[2] = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
    mode = int(ref[REF_MODE])
    kp, kd, ki, imax = p[P_KP], p[P_KD], p[P_KI], p[P_IMAX]
    if mode == MODE_POSITION:
        for k in range(3):
            e_p = ref[1 + k] - qpos[k]
            e_v = ref[4 + k] - qvel[k]
            state[k] = min(max(state[k] + e_p * dt, -imax), imax)
            a[k] = ref[7 + k] + kp[k] * e_p + kd[k] * e_v + ki[k] * state[k]
        f[2] = mass * max(a[2] + g, 0.2 * g)  # never command free fall
        f[0] = mass * a[0]
        f[1] = mass * a[1]
        h = np.sqrt(f[0] * f[0] + f[1] * f[1])
        h_max = f[2] * np.tan(p[P_TILT_MAX])
        diag[DIAG_TILT_CLIPPED] = 0.0
        if h > h_max:
            f[0] *= h_max / h
            f[1] *= h_max / h
            diag[DIAG_TILT_CLIPPED] = 1.0
        diag[DIAG_POS_ERR_M] = np.sqrt(
            (ref[1] - qpos[0]) ** 2 + (ref[2] - qpos[1]) ** 2 + (ref[3] - qpos[2]) ** 2
        )
        _attitude_from_thrust(f, ref[REF_YAW], R_des, q_des)
        T = f[0] * bz[0] + f[1] * bz[1] + f[2] * bz[2]
        w_ff[2] = ref[REF_YAW_RATE]
        limit_rate = True
    else:
        diag[DIAG_TILT_CLIPPED] = 0.0
        diag[DIAG_POS_ERR_M] = -1.0  # horizontal position free (attitude) or open loop (flip)
        for k in range(4):
            q_des[k] = ref[12 + k]
        for k in range(3):
            w_ff[k] = ref[16 + k]
            wdot_ff[k] = ref[19 + k]
        if mode == MODE_ATTITUDE:
            e_p = ref[3] - qpos[2]
            e_v = ref[6] - qvel[2]
            state[2] = min(max(state[2] + e_p * dt, -imax), imax)
            az = kp[2] * e_p + kd[2] * e_v + ki[2] * state[2]
            T = mass * (g + az) / max(bz[2], 0.5)
            limit_rate = True
        else:
            T = ref[REF_THRUST]
            limit_rate = False
    # attitude error in the body frame: q_e = conj(q) * q_des
    qc[0], qc[1], qc[2], qc[3] = q[0], -q[1], -q[2], -q[3]
    _quat_mul(qc, q_des, qe)
    sgn = 1.0 if qe[0] >= 0 else -1.0
    qe_vec = np.sqrt(qe[1] * qe[1] + qe[2] * qe[2] + qe[3] * qe[3])
    diag[DIAG_ATT_ERR_RAD] = 2.0 * np.arctan2(qe_vec, abs(qe[0]))
    katt, krate, rmax = p[P_KATT], p[P_KRATE], p[P_RATE_MAX]
    _rotate(qe, w_ff, ff_body)  # desired-frame feed-forward seen in the body frame
    for k in range(3):
        w_c[k] = 2.0 * katt[k] * sgn * qe[1 + k] + ff_body[k]
        if limit_rate:
            w_c[k] = min(max(w_c[k], -rmax[k]), rmax[k])
    for k in range(3):
        Jw[k] = J[k] * w[k]
    tau[0] = w[1] * Jw[2] - w[2] * Jw[1]
    tau[1] = w[2] * Jw[0] - w[0] * Jw[2]
    tau[2] = w[0] * Jw[1] - w[1] * Jw[0]
    _rotate(qe, wdot_ff, ff_body)
    for k in range(3):
        tau[k] += J[k] * (krate[k] * (w_c[k] - w[k]) + ff_body[k])
    _mix(T, tau, p, u, d_mix)
    at_limit = 0.0
    for i in range(4):
        if u[i] <= p[P_TMIN] or u[i] >= p[P_TMAX]:
            at_limit = 1.0
    diag[DIAG_MOTOR_AT_LIMIT] = at_limit
