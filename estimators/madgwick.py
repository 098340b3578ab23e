"""Madgwick's gradient-descent attitude filter, IMU form (gyro + accelerometer).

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
"""

from __future__ import annotations

from ._quat_common import prepare_inputs, quaternion_estimate
from ._quat_kernels import madgwick_loop
from ._params import Q0
from ._util import check_positive, time_step_blocks_s
from .registry import Param, register


def madgwick_blocks(t_s, acc_m_s2, gyro_rad_s, *, beta=0.033, q0=None, block_rows=None):
    """:func:`madgwick` in consecutive blocks of at most ``block_rows`` rows (None: one), the
    same numbers: the filter's whole state, its quaternion, goes from a block's last row into the
    next. The inputs are checked whole, before the first block."""
    t, acc, gyro, start = prepare_inputs(t_s, acc_m_s2, gyro_rad_s, q0)
    beta = check_positive("beta", beta, allow_zero=True)
    for lo, hi, dt in time_step_blocks_s(t, block_rows):
        q = madgwick_loop(dt, acc[lo:hi], gyro[lo:hi], beta, start)
        start = q[-1].copy()
        yield quaternion_estimate(t[lo:hi], q, beta=beta)
        del q  # (before the next block: one block's estimate at a time)


@register(
    "madgwick",
    "Madgwick gradient-descent filter (IMU form): gyro integration corrected toward the acc direction",
    params=(
        Param(
            "beta", 0.033, "rad/s", "gradient-step gain (Madgwick's IMU value 0.033; BROAD's baseline 0.12)"
        ),
        Q0,
    ),
    outputs=("quaternion",),
    blocks=madgwick_blocks,
)
def madgwick(t_s, acc_m_s2, gyro_rad_s, *, beta=0.033, q0=None):
    """Madgwick IMU attitude.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    beta : float [rad/s], >= 0
    q0 : (4,) [w x y z] or None

    Returns
    -------
    AttitudeEstimate
        ``q_world_sensor`` (N, 4) [w x y z]; Euler angles through ``ypr()``.
    """
    return next(madgwick_blocks(t_s, acc_m_s2, gyro_rad_s, beta=beta, q0=q0))
