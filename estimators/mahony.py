"""Mahony's explicit complementary filter with its gyro-bias integral: the IMU form (gyro +
accelerometer), ``mahony``, and the MARG form (gyro + accelerometer + magnetometer),
``mahony_marg``.

IMU form
--------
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

MARG form
---------
Math (R. Mahony, T. Hamel, J.-M. Pflimlin, "Nonlinear complementary filters on the special
orthogonal group", IEEE Trans. Automatic Control 53(5), 2008, the explicit complementary filter
with bias correction for several vector measurements, eqs. (32) and (47)-(48), both weights 1).
With q sensor-to-world (world ENU), a and m the normalised specific force and field::

    v_a       = R(q)^T e_z                                  (predicted gravity direction)
    h         = R(q) m,   v_m = R(q)^T [0, |h_xy|, h_z] / |.|   (predicted field direction, the
                                                            measured one turned to north)
    omega_mes = a x v_a + m x v_m                           (innovation, sensor frame)
    b         = b - k_i * omega_mes * dt                    (bias integral)
    omega     = gyro - b + k_p * omega_mes                  (corrected rate)
    q[k]      = normalise(q[k-1] + 0.5 q[k-1] (x) [0, omega] * dt)

The field reference is built from the measurement itself (its inclination kept, its horizontal part
turned to north), so the magnetometer mainly corrects the heading; the world has north on y, as
ahrs's Mahony. k_p, k_i, timing and the bias order as in the IMU form.

Edge cases: a = 0 skips the whole correction and the bias update (the rate is gyro - b); m = 0
gives the IMU step; dt = 0 leaves q unchanged. Relation to ahrs 0.4.0 ``Mahony(..., mag=...)``:
equal (to rounding) on every sample, except (1) ahrs skips a sample whose gyro reading is exactly
zero (q and b unchanged, no correction), and (2) with a = 0 ahrs integrates the raw gyro without
removing its bias estimate.

Start: accelerometer tilt with the first field turned to north (or ``q0``), bias ``b0`` (default 0).
Compiled loop: :func:`imusim.estimators._quat_kernels.mahony_loop`, the IMU form's.

Examples
--------
A still sensor whose gyro reads a constant bias: the integral learns it (all three axes, the z axis
through the magnetometer, more slowly: only the horizontal field sees the heading) and the
heading returns to north.

>>> import numpy as np, estimators
>>> n = 30000; t = np.arange(n) / 100.0
>>> acc = np.tile([0.0, 0.0, 9.81], (n, 1)); mag = np.tile([0.0, 20.0, -45.0], (n, 1))
>>> gyro = np.tile([0.01, -0.02, 0.03], (n, 1))   # rad/s, a pure bias
>>> est = estimators.get("mahony_marg").run(t, acc, gyro, mag_uT=mag)
>>> np.round(est.info["gyro_bias_rad_s"][-1], 4).tolist()
[0.01, -0.02, 0.03]
>>> round(float(np.degrees(est.ypr()[-1, 0])), 2)
0.0
"""

from __future__ import annotations

import numpy as np

from ._marg_common import prepare_marg_inputs
from ._params import B0, Q0, Q0_MARG
from ._quat_common import prepare_inputs, quaternion_estimate
from ._quat_kernels import mahony_loop
from ._util import check_positive, optional_vector3, time_step_blocks_s
from .registry import AttitudeEstimate, Param, estimator

NO_MAG = np.zeros((0, 3))  # the magnetometer argument of the shared loop: none

# the gains of both forms (the MARG form's direction errors: the acc's and the field's)
GAINS = (
    Param("k_p", 1.0, "1/s", "proportional gain on the direction errors (BROAD's baseline 0.74)"),
    Param("k_i", 0.3, "1/s^2", "integral gain of the bias estimate (BROAD's baseline 0.0012)"),
)


@estimator(
    "mahony",
    "Mahony explicit complementary filter (IMU form) with gyro-bias integral",
    params=(*GAINS, Q0, B0),
    outputs=("quaternion",),
    block_form=True,
    register=True,
)
def mahony(t_s, acc_m_s2, gyro_rad_s, *, k_p, k_i, q0, b0, block_rows):
    """Mahony IMU attitude, in consecutive blocks of at most ``block_rows`` rows (None: one): the
    filter's whole state, quaternion and bias, goes from a block's last row into the next. The
    inputs are checked whole, before the first block.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    k_p : float [1/s] >= 0; k_i : float [1/s^2] >= 0; q0 : (4,) or None; b0 : (3,) [rad/s] or None

    Yields
    ------
    AttitudeEstimate
        ``q_world_sensor`` (rows, 4); ``info['gyro_bias_rad_s']`` (rows, 3), the bias estimate.
    """
    t, acc, gyro, start = prepare_inputs(t_s, acc_m_s2, gyro_rad_s, q0)
    k_p = check_positive("k_p", k_p, allow_zero=True)
    k_i = check_positive("k_i", k_i, allow_zero=True)
    bias0 = optional_vector3("b0", b0)
    for lo, hi, dt in time_step_blocks_s(t, block_rows):
        q, bias = mahony_loop(dt, acc[lo:hi], gyro[lo:hi], NO_MAG, k_p, k_i, start, bias0)
        start, bias0 = q[-1].copy(), bias[-1].copy()
        yield quaternion_estimate(t[lo:hi], q, gyro_bias_rad_s=bias)
        del q, bias  # (before the next block: one block's estimate at a time)


@estimator(
    "mahony_marg",
    "Mahony explicit complementary filter, MARG form (gyro, acc and magnetometer) with gyro-bias integral",
    params=(*GAINS, Q0_MARG, B0),
    outputs=("quaternion",),
    inputs=("gyro", "acc", "mag"),
    block_form=True,
    register=True,
)
def mahony_marg(t_s, acc_m_s2, gyro_rad_s, *, k_p, k_i, q0, b0, mag_uT, block_rows):
    """Mahony MARG attitude and gyro bias, in consecutive blocks of at most ``block_rows`` rows
    (None: one): the filter's whole state, quaternion and bias, goes from a block's last row into
    the next. The inputs are checked whole and the start taken from the whole record's first
    field, before the first block.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    k_p : float [1/s] >= 0; k_i : float [1/s^2] >= 0; q0 : (4,) or None; b0 : (3,) [rad/s] or None
    mag_uT : (N, 3) [uT], sensor frame (only the direction is used); required

    Yields
    ------
    AttitudeEstimate
        ``q_world_sensor`` (rows, 4), heading from magnetic north (``heading_meaningful``);
        ``info['gyro_bias_rad_s']`` (rows, 3).
    """
    k_p = check_positive("k_p", k_p, allow_zero=True)
    k_i = check_positive("k_i", k_i, allow_zero=True)
    bias0 = optional_vector3("b0", b0)
    t, acc, gyro, mag, start = prepare_marg_inputs(t_s, acc_m_s2, gyro_rad_s, mag_uT, q0)
    for lo, hi, dt in time_step_blocks_s(t, block_rows):
        q, bias = mahony_loop(dt, acc[lo:hi], gyro[lo:hi], mag[lo:hi], k_p, k_i, start, bias0)
        start, bias0 = q[-1].copy(), bias[-1].copy()
        yield AttitudeEstimate(
            t_s=t[lo:hi], q_world_sensor=q, info={"gyro_bias_rad_s": bias}, heading_meaningful=True
        )
        del q, bias  # (before the next block: one block's estimate at a time)
