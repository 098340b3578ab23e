"""Complementary filter per axis: high-pass the gyro-integrated angle, low-pass the accelerometer's.

Math (W. Higgins, "A comparison of complementary and Kalman filtering", IEEE Trans. Aerospace
and Electronic Systems AES-11(3), 1975; the usual discrete form)::

    theta[k] = alpha * (theta[k-1] + u[k] * dt[k]) + (1 - alpha) * z[k]

with u the gyro rate of the axis (pitch: gyro_x, roll: gyro_y), z the accelerometer angle
(:func:`imusim.estimators.tilt.tilt_from_acc`), ``theta[-1] = z[0]``. With a constant ``alpha`` it is a
first-order IIR filter, run with ``scipy.signal.lfilter``. Given a time constant ``tau_s``,
``alpha[k] = tau / (tau + dt[k])`` follows the actual time steps (a crossover at
1 / (2 pi tau) Hz whatever the jitter; dt = 0 gives alpha = 1, a step that changes nothing), run
as a time-varying first-order recursion.
"""

from __future__ import annotations

from ._linear_kernels import first_order
from ._util import check_positive, time_step_blocks_s
from .registry import AttitudeEstimate, Param, estimator, validate_inputs
from .tilt import tilt_from_acc


@estimator(
    "complementary",
    "Complementary filter per axis: alpha*(theta + gyro*dt) + (1-alpha)*acc angle",
    params=(
        Param("alpha", 0.98, "-", "gyro weight per sample, 0 <= alpha <= 1 (used when tau_s is None)"),
        Param("tau_s", None, "s", "time constant; if given, alpha[k] = tau/(tau + dt[k])"),
    ),
    outputs=("pitch", "roll"),
    block_form=True,
    register=True,
)
def complementary(t_s, acc_m_s2, gyro_rad_s, *, alpha, tau_s, block_rows):
    """Complementary-filter pitch and roll in consecutive blocks of at most ``block_rows`` rows
    (None: one). The filter's whole state, the last pitch and roll, goes from a block's last row
    into the next as its ``theta[-1]``. Computed once from the whole input, before the first
    block: the input checks, the start (the first sample's tilt) and the gap threshold of the
    time steps.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    alpha : float in [0, 1]; tau_s : float [s] or None

    Yields
    ------
    AttitudeEstimate
        ``pitch_rad``, ``roll_rad`` (rows,); ``info['alpha']`` (scalar or (rows,)).
    """
    t, acc, gyro = validate_inputs(t_s, acc_m_s2, gyro_rad_s)
    if len(t) == 0:  # (the start is the first sample's tilt)
        raise ValueError("t_s: need at least one sample")
    if tau_s is None:
        a = check_positive("alpha", alpha, allow_zero=True)
        if a > 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {alpha!r}")
    else:
        tau = check_positive("tau_s", tau_s)
    theta = None  # pitch, roll before the block's first sample; the first block: its first tilt
    for lo, hi, dt in time_step_blocks_s(t, block_rows):
        if tau_s is not None:
            a = tau / (tau + dt)
        tilts = tilt_from_acc(acc[lo:hi])
        if theta is None:
            theta = [float(z[0]) for z in tilts]
        out = [
            first_order(a, a * (u * dt) + (1.0 - a) * z, x0)
            for u, z, x0 in zip((gyro[lo:hi, 0], gyro[lo:hi, 1]), tilts, theta)
        ]
        theta = [float(x[-1]) for x in out]
        yield AttitudeEstimate(t_s=t[lo:hi], pitch_rad=out[0], roll_rad=out[1], info={"alpha": a})
        del out, tilts  # (before the next block: one block's estimate at a time)
