"""Mahony's explicit complementary filter, IMU form, with its gyro-bias integral.

Math (R. Mahony, T. Hamel, J.-M. Pflimlin, "Nonlinear complementary filters on the special
orthogonal group", IEEE Trans. Automatic Control 53(5), 2008, the explicit complementary filter
with bias correction, eq. (32) / (48)). With q sensor-to-world (world z up), a the normalised
specific force and v = R(q)^T e_z its prediction::

    omega_mes = a x v                               (innovation, sensor frame)
    b         = b - k_i * omega_mes * dt            (bias integral)
    omega     = gyro - b + k_p * omega_mes          (corrected rate)
    q[k]      = normalise(q[k-1] + 0.5 q[k-1] (x) [0, omega] * dt)

k_p [1/s] sets the crossover (about k_p / (2 pi) Hz), k_i [1/s^2] the speed of the bias estimate.
The bias is updated before it is used on the same sample (as ahrs 0.4.0 does). Without
magnetometer the z bias is barely observable and the heading is the integrated gyro.

Timing: the innovation at sample k uses q[k-1] with a[k] (as ahrs), so on exact data a rotating
sensor's estimate leads the truth by up to ``|omega| dt``.

Edge cases: a = 0 skips the correction and the bias update; dt = 0 leaves q unchanged.
Start: accelerometer tilt with yaw 0 (or ``q0``), bias ``b0`` (default 0).
Compiled loop: :func:`imusim.estimators._quat_kernels.mahony_loop`.
"""

from __future__ import annotations

import numpy as np

from ._quat_common import prepare_inputs, quaternion_estimate
from ._quat_kernels import mahony_loop
from ._params import B0, Q0
from ._util import check_positive, optional_vector3, time_step_blocks_s
from .registry import Param, register

NO_MAG = np.zeros((0, 3))  # the magnetometer argument of the shared loop: none


def mahony_blocks(t_s, acc_m_s2, gyro_rad_s, *, k_p=1.0, k_i=0.3, q0=None, b0=None, block_rows=None):
    """:func:`mahony` in consecutive blocks of at most ``block_rows`` rows (None: one), the same
    numbers: the filter's whole state, quaternion and bias, goes from a block's last row into the
    next. The inputs are checked whole, before the first block."""
    t, acc, gyro, start = prepare_inputs(t_s, acc_m_s2, gyro_rad_s, q0)
    k_p = check_positive("k_p", k_p, allow_zero=True)
    k_i = check_positive("k_i", k_i, allow_zero=True)
    bias0 = optional_vector3("b0", b0)
    for lo, hi, dt in time_step_blocks_s(t, block_rows):
        q, bias = mahony_loop(dt, acc[lo:hi], gyro[lo:hi], NO_MAG, k_p, k_i, start, bias0)
        start, bias0 = q[-1].copy(), bias[-1].copy()
        yield quaternion_estimate(t[lo:hi], q, gyro_bias_rad_s=bias)
        del q, bias  # (before the next block: one block's estimate at a time)


@register(
    "mahony",
    "Mahony explicit complementary filter (IMU form) with gyro-bias integral",
    params=(
        Param("k_p", 1.0, "1/s", "proportional gain on the acc-direction error (BROAD's baseline 0.74)"),
        Param("k_i", 0.3, "1/s^2", "integral gain of the bias estimate (BROAD's baseline 0.0012)"),
        Q0,
        B0,
    ),
    outputs=("quaternion",),
    blocks=mahony_blocks,
)
def mahony(t_s, acc_m_s2, gyro_rad_s, *, k_p=1.0, k_i=0.3, q0=None, b0=None):
    """Mahony IMU attitude.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    k_p : float [1/s] >= 0; k_i : float [1/s^2] >= 0; q0 : (4,) or None; b0 : (3,) [rad/s] or None

    Returns
    -------
    AttitudeEstimate
        ``q_world_sensor`` (N, 4); ``info['gyro_bias_rad_s']`` (N, 3), the bias estimate.
    """
    return next(mahony_blocks(t_s, acc_m_s2, gyro_rad_s, k_p=k_p, k_i=k_i, q0=q0, b0=b0))
