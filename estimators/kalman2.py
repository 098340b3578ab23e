"""2-state Kalman filter per axis: the angle and the gyro bias.

Model (R. Labbe, "Kalman and Bayesian Filters in Python", chapter 6; filterpy's names). Per axis
(pitch: gyro_x, roll: gyro_y), state ``x = [angle, bias]``, the gyro reading u = rate + bias::

    predict   x = F x + B u,   F = [[1, -dt], [0, 1]],   B = [dt, 0]
              P = F P F^T + Q, Q = diag(gyro_var * dt, bias_var * dt)
    update    z = accelerometer angle,  H = [1, 0],  R = acc_var,
              K = P H^T / (H P H^T + R),  x = x + K (z - H x),
              P = (I - K H) P (I - K H)^T + K R K^T (Joseph form, as filterpy)

Units: gyro_var [rad^2/s] (gyro white-noise density squared), bias_var [rad^2/s^3] (bias random-walk
density squared: the bias variance grows by bias_var per second), acc_var [rad^2].

Diagnostics (``AttitudeEstimate.diagnostics``, for NEES and NIS): the innovation
``y = z - (angle_prev + (u - bias_prev) dt)``, its variance ``S = R / (1 - K_angle)`` and the
posterior angle variance ``K_angle R`` (both exact for the optimal gain ``K = P H^T / S``).

As in the 1-D filter, P and K do not depend on the data: the gain sequence (N, 2) is computed once
for both axes, then each axis runs its 2-state time-varying linear recursion (compiled loops in
:mod:`imusim.estimators._linear_kernels`). :func:`kalman2` is its block form: it runs in blocks of rows, the
filter's whole state (P's three numbers, each axis's angle and bias) carried from a block's last
row into the next: the same numbers, bit for bit.
"""

from __future__ import annotations

import numpy as np

from ._linear_kernels import kalman2_gains, kalman2_states
from ._params import ACC_VAR_ANGLE, BIAS_VAR, GYRO_VAR
from ._util import check_positive, time_step_blocks_s
from .kalman import angle_diagnostics
from .registry import AttitudeEstimate, Param, estimator, validate_inputs
from .tilt import tilt_from_acc


@estimator(
    "kalman2",
    "2-state Kalman filter per axis (angle + gyro bias), predict with the gyro, update with the acc angle",
    params=(
        GYRO_VAR,
        BIAS_VAR,
        ACC_VAR_ANGLE,
        Param("P0_bias", 1e-3, "rad^2/s^2", "initial bias variance (initial bias 0)"),
    ),
    outputs=("pitch", "roll"),
    block_form=True,
    register=True,
)
def kalman2(t_s, acc_m_s2, gyro_rad_s, *, gyro_var, bias_var, acc_var, P0_bias, block_rows):
    """Angle + bias Kalman pitch and roll, in consecutive blocks of at most ``block_rows`` rows
    (None: one), every field (angles, ``info``, ``diagnostics``) cut at the same rows. The
    inputs are checked whole, before the first block; the start (each axis's first
    accelerometer angle, bias 0, ``P = diag(acc_var, P0_bias)``) is the first block's.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    gyro_var [rad^2/s], bias_var [rad^2/s^3], acc_var [rad^2], P0_bias [rad^2/s^2]
        The initial angle is the first accelerometer angle with variance acc_var.

    Yields
    ------
    AttitudeEstimate
        ``pitch_rad``, ``roll_rad`` (rows,); ``info['gyro_bias_rad_s']`` (rows, 2): the x and y
        bias estimates; ``info['K']`` (rows, 2) gains; ``diagnostics``: the angle's posterior
        variance and the innovations with their variance (see the module docstring).
    """
    t, acc, gyro = validate_inputs(t_s, acc_m_s2, gyro_rad_s)
    gyro_var = check_positive("gyro_var", gyro_var, allow_zero=True)
    bias_var = check_positive("bias_var", bias_var, allow_zero=True)
    acc_var = check_positive("acc_var", acc_var)
    P0_bias = check_positive("P0_bias", P0_bias, allow_zero=True)
    if len(t) == 0:  # (the start is the first sample's tilt)
        raise ValueError("t_s: need at least one sample")
    P = (acc_var, 0.0, P0_bias)  # (p00, p01, p11) before the block's first sample
    starts = None  # per axis: (angle, bias) before the block's first sample
    # propagate: P grows over a gap (docs/robustness.md)
    for lo, hi, dt in time_step_blocks_s(t, block_rows, hold_gaps=False):
        K, *P = kalman2_gains(dt, gyro_var, bias_var, acc_var, *P)
        zs = tilt_from_acc(acc[lo:hi])
        if starts is None:
            starts = [(float(z[0]), 0.0) for z in zs]
        angles, biases, innov = [], [], []
        for u, z, (a0, b0) in zip((gyro[lo:hi, 0], gyro[lo:hi, 1]), zs, starts):
            a, b = kalman2_states(K, dt, np.ascontiguousarray(u), z, a0, b0)
            angles.append(a)
            biases.append(b)
            a_prev = np.concatenate([[a0], a[:-1]])
            b_prev = np.concatenate([[b0], b[:-1]])
            innov.append(z - (a_prev + (u - b_prev) * dt))
        # with the optimal gain k0 = P_pred / S: S = R / (1 - k0) and the posterior angle variance
        # (Joseph form) (1 - k0)^2 P_pred + k0^2 R = k0 R
        k0 = K[:, 0]
        yield AttitudeEstimate(
            t_s=t[lo:hi],
            pitch_rad=angles[0],
            roll_rad=angles[1],
            info={"gyro_bias_rad_s": np.column_stack(biases), "K": K},
            diagnostics=angle_diagnostics(k0 * acc_var, acc_var / (1.0 - k0), innov),
        )
        starts = [(a[-1], b[-1]) for a, b in zip(angles, biases)]
        del K, k0, angles, biases, innov  # (before the next block: one block's estimate at a time)
