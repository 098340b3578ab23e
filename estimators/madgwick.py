"""Madgwick's gradient-descent attitude filter: the IMU form (gyro + accelerometer), ``madgwick``, and
the MARG form (gyro + accelerometer + magnetometer), ``madgwick_marg``.

IMU form
--------
Math (S. O. H. Madgwick, "An efficient orientation filter for inertial and inertial/magnetic
sensor arrays", report, University of Bristol, 2010; Madgwick, Harrison, Vaidyanathan, "Estimation
of IMU and MARG orientation using a gradient descent algorithm", IEEE ICORR 2011). With q the
sensor-to-world quaternion [w x y z] (world z up) and a the normalised specific force::

    f(q)    = R(q)^T e_z - a = [2(xz - wy) - a_x, 2(wx + yz) - a_y, 1 - 2(x^2 + y^2) - a_z]
    J(q)    = df/dq = [[-2y, 2z, -2w, 2x], [2x, 2w, 2z, 2y], [0, -4x, -4y, 0]]
    q_dot   = 0.5 q (x) [0, omega]  -  beta * J^T f / |J^T f|
    q[k]    = normalise(q[k-1] + q_dot * dt[k])

beta [rad/s] is the gyro measurement error the gradient step corrects (Madgwick: beta =
sqrt(3/4) * omega_beta); larger beta trusts the accelerometer more. Without magnetometer the
heading is the integrated gyro: yaw starts at 0 and drifts.

Timing: as in Madgwick's code (and ahrs), the correction at sample k is evaluated at q[k-1] with
a[k], one sample apart; on exact data a rotating sensor's estimate therefore leads the truth by up
to one step's rotation, ``|omega| dt`` (0.3 deg at 0.6 rad/s and 100 Hz).

Edge cases: a = 0 (free fall) skips the correction; J^T f = 0 (already aligned) skips it too;
dt = 0 leaves q unchanged; a zero-norm update keeps the previous q. Unlike ahrs 0.4.0, a sample
whose gyro reading is exactly zero still gets the accelerometer correction.

Start: accelerometer tilt of the first sample with yaw 0, or ``q0``. Compiled loop:
:func:`imusim.estimators._quat_kernels.madgwick_loop`.

MARG form
---------
Math (S. O. H. Madgwick, "An efficient orientation filter for inertial and inertial/magnetic
sensor arrays", report, University of Bristol, 2010, section 3.3-3.4 and eqs. 31-34, 45-46). With q
the sensor-to-world quaternion [w x y z] in Madgwick's world (north on x, west on y, z up), a and m
the normalised specific force and field::

    h       = R(q) m,   b = [sqrt(h_x^2 + h_y^2), 0, h_z]      (eqs. 45-46: the measured field in
                                                               the world, turned to north)
    f(q)    = [R(q)^T e_z - a ;  R(q)^T b - m]                 (6,), eq. 31
    J(q)    = df/dq                                            (6, 4), b held fixed, eq. 32
    q_dot   = 0.5 q (x) [0, omega]  -  beta * J^T f / |J^T f|
    q[k]    = normalise(q[k-1] + q_dot * dt[k])

The reference b has no east component, so the magnetometer only pulls the heading towards
magnetic north; since b is recomputed from the measurement on every sample, a field disturbance
also tilts the estimate a little (the gradient step treats the six residuals alike).

World frame: the filter runs in Madgwick's world and each output is turned into the testbench's
ENU world (north on y): ``q_ENU = Rz(90 deg) (x) q_Madgwick``. It is not rewritten in ENU because
the result depends on how f and J are written: R(q) has several polynomial forms that agree on
unit quaternions (``1 - 2(y^2 + z^2)`` or ``w^2 + x^2 - y^2 - z^2``) but whose gradients differ by
a multiple of q, and since J^T f is normalised that radial part changes the step (by ~1e-4 per
sample here). Madgwick's eqs. 31-32 are used as written.

beta [rad/s] as in the IMU form. Timing as there: the correction at sample
k is evaluated at q[k-1].

Edge cases: a = 0 skips the whole correction (as ahrs); m = 0 gives the IMU step; J^T f = 0 skips
the correction; dt = 0 leaves q unchanged. Relation to ahrs 0.4.0 ``Madgwick(..., mag=...)``: equal
(to rounding) on every sample, except that ahrs skips a sample whose gyro reading is exactly zero
(it returns q unchanged, without the accelerometer and magnetometer correction); here such a
sample is corrected like any other.

Start: accelerometer tilt of the first sample, turned so that the first field points north
(:func:`imusim.estimators._marg_common.initial_quat_from_acc_mag`), or ``q0``. Compiled loop:
:func:`imusim.estimators._quat_kernels.madgwick_loop` (shared with the IMU form).

Examples
--------
A level, still sensor with its nose (y axis) pointing east sees north on its -x axis. Started
with the wrong heading (yaw 0, ``q0`` identity), the filter turns it to yaw -90 deg (the nose
90 deg clockwise from north) at up to 2 beta rad/s, then stays within about beta * dt of it:

>>> import numpy as np, estimators
>>> t = np.arange(1000) / 100.0
>>> acc = np.tile([0.0, 0.0, 9.81], (1000, 1)); gyro = np.zeros((1000, 3))
>>> mag = np.tile([-20.0, 0.0, -45.0], (1000, 1))   # uT, sensor frame
>>> est = estimators.get("madgwick_marg").run(t, acc, gyro, mag_uT=mag, beta=0.5, q0=[1, 0, 0, 0])
>>> yaw_deg = np.degrees(est.ypr()[:, 0])
>>> bool(abs(yaw_deg[-1] + 90.0) < 0.5), est.heading_meaningful
(True, True)
"""

from __future__ import annotations

from ._marg_common import prepare_marg_inputs
from ._params import Q0, Q0_MARG
from ._quat_common import prepare_inputs, quaternion_estimate
from ._quat_kernels import NO_MAG, madgwick_loop, madgwick_marg_state
from ._util import check_positive, time_step_blocks_s
from .registry import AttitudeEstimate, Param, estimator


@estimator(
    "madgwick",
    "Madgwick gradient-descent filter (IMU form): gyro integration corrected toward the acc direction",
    params=(
        Param(
            "beta", 0.033, "rad/s", "gradient-step gain (Madgwick's IMU value 0.033; BROAD's baseline 0.12)"
        ),
        Q0,
    ),
    outputs=("quaternion",),
    block_form=True,
    register=True,
)
def madgwick(t_s, acc_m_s2, gyro_rad_s, *, beta, q0, block_rows):
    """Madgwick IMU attitude, in consecutive blocks of at most ``block_rows`` rows (None: one):
    the filter's whole state, its quaternion, goes from a block's last row into the next. The
    inputs are checked whole, before the first block.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    beta : float [rad/s], >= 0
    q0 : (4,) [w x y z] or None

    Yields
    ------
    AttitudeEstimate
        ``q_world_sensor`` (rows, 4) [w x y z]; Euler angles through ``ypr()``.
    """
    t, acc, gyro, start = prepare_inputs(t_s, acc_m_s2, gyro_rad_s, q0)
    beta = check_positive("beta", beta, allow_zero=True)
    state = start.copy()
    for lo, hi, dt in time_step_blocks_s(t, block_rows):
        q = madgwick_loop(dt, acc[lo:hi], gyro[lo:hi], NO_MAG, beta, state)
        yield quaternion_estimate(t[lo:hi], q, beta=beta)
        del q  # (before the next block: one block's estimate at a time)


@estimator(
    "madgwick_marg",
    "Madgwick gradient-descent filter, MARG form (gyro, acc and magnetometer): heading to magnetic north",
    params=(
        Param("beta", 0.033, "rad/s", "gradient-step gain (Madgwick's value 0.033; BROAD's baseline 0.12)"),
        Q0_MARG,
    ),
    outputs=("quaternion",),
    inputs=("gyro", "acc", "mag"),
    block_form=True,
    register=True,
)
def madgwick_marg(t_s, acc_m_s2, gyro_rad_s, *, beta, q0, mag_uT, block_rows):
    """Madgwick MARG attitude, in consecutive blocks of at most ``block_rows`` rows (None: one):
    the filter's whole state, its quaternion in Madgwick's world, goes from a block's last row
    into the next. The inputs are checked whole and the start taken from the whole record's
    first field, before the first block.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    beta : float [rad/s], >= 0
    q0 : (4,) [w x y z] or None
    mag_uT : (N, 3) [uT], sensor frame (any unit works: only the direction is used); required

    Yields
    ------
    AttitudeEstimate
        ``q_world_sensor`` (rows, 4) [w x y z], heading from magnetic north
        (``heading_meaningful``).
    """
    beta = check_positive("beta", beta, allow_zero=True)
    t, acc, gyro, mag, start = prepare_marg_inputs(t_s, acc_m_s2, gyro_rad_s, mag_uT, q0)
    state = madgwick_marg_state(start)
    for lo, hi, dt in time_step_blocks_s(t, block_rows):
        q = madgwick_loop(dt, acc[lo:hi], gyro[lo:hi], mag[lo:hi], beta, state)
        yield AttitudeEstimate(t_s=t[lo:hi], q_world_sensor=q, info={"beta": beta}, heading_meaningful=True)
        del q  # (before the next block: one block's estimate at a time)
