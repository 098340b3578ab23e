"""The 1-D Kalman filter's theoretical optimum and steady state.

The theoretical optimum (:func:`theoretical_optimum`)
------------------------------------------------------
The filter's model is ``x[k] = x[k-1] + (w_meas[k] - n_g[k]) dt`` and ``z[k] = x[k] + n_a[k]``.
With gyro white noise of density ``N_g`` [rad/s/sqrt(Hz)] (per-sample sigma ``N_g / sqrt(dt)``)
and integer counts of ``LSB_g`` [rad/s] (uniform rounding error, variance ``LSB_g^2 / 12``), the
angle variance grows per step by ``(N_g^2 / dt + LSB_g^2 / 12) dt^2``, i.e. per second by::

    gyro_var = N_g^2 + LSB_g^2 dt / 12                                        [rad^2/s]

(the unit of the estimators' ``gyro_var``: ``Q = gyro_var * dt``). The accelerometer angle at
level: ``pitch = atan2(a_y, sqrt(a_x^2 + a_z^2))`` moves by ``da_y / |f|``, so::

    acc_var = (N_a,y^2 / dt + LSB_a^2 / 12) / |f|^2                             [rad^2]

(roll: the x axis), with ``|f|`` the specific force the file reports at rest (``g`` through the
z axis's gain and turn-on bias, in the file's units). Tilted by ``theta`` the y and z noises mix
(``cos^2 theta sigma_y^2 + sin^2 theta sigma_z^2``); the level value is the one given. Bias,
scale errors and non-gravity acceleration are not white noise: they move the best point away from
this optimum, which is what a sweep on a full profile shows.

Steady state (:func:`steady_state`): with ``r = gyro_var * dt / acc_var`` the predicted variance
solves ``P^2 - r R P - r R^2 = 0``: ``P_pred / R = (r + sqrt(r^2 + 4 r)) / 2``,
``K = P_pred / (P_pred + R)``. The filter is then the first-order low-pass
``x[k] = (1 - K)(x[k-1] + w dt) + K z[k]`` with time constant ``tau = dt (1 - K) / K``: a
constant gyro bias ``b`` leaves a steady error ``b * tau``.
"""

from __future__ import annotations

import math

import numpy as np

from imusim.analysis.studies.sweep.grid import ACC_ANGLE_AXIS, AXIS_CHANNEL


def steady_state(gyro_var, acc_var, dt_s) -> dict:
    """Steady state of the 1-D Kalman filter (see the module docstring); arrays broadcast.

    Parameters
    ----------
    gyro_var : float or array [rad^2/s]; acc_var : float or array [rad^2]; dt_s : float [s]

    Returns
    -------
    dict of float or arrays: ``K`` (gain, 1), ``tau_s`` (time constant [s]), ``cutoff_hz``
    (-3 dB of the equivalent first-order low-pass, ``1 / (2 pi tau)``), ``P_post_rad2`` (posterior
    variance), ``ratio_per_s`` (``gyro_var / acc_var`` [1/s]).
    """
    q = np.asarray(gyro_var, dtype=np.float64) * dt_s
    R = np.asarray(acc_var, dtype=np.float64)
    r = q / R
    p_pred = R * (r + np.sqrt(r * r + 4.0 * r)) / 2.0
    K = p_pred / (p_pred + R)
    with np.errstate(divide="ignore"):
        tau = dt_s * (1.0 - K) / K
    return {
        "K": K,
        "tau_s": tau,
        "cutoff_hz": 1.0 / (2.0 * np.pi * tau),
        "P_post_rad2": (1.0 - K) * p_pred,
        "ratio_per_s": np.asarray(gyro_var) / R,
    }


def theoretical_optimum(
    profile, axis: str = "pitch", *, g_m_s2: float = 9.81, rate_hz: float | None = None
) -> dict:
    """The Kalman variances a sensor profile implies (module docstring, exact for white noise).

    Parameters
    ----------
    profile : imusim.sensor.profile.Profile
    axis : {'pitch', 'roll'}
    g_m_s2 : float
        Gravity of the simulation [m/s^2] (the specific force at rest).
    rate_hz : float or None
        Sample rate [Hz]; None: the profile's nominal rate.

    Returns
    -------
    dict: ``gyro_var_rad2_s``, ``acc_var_rad2``, ``ratio_per_s``, their parts
    (``gyro_white_rad2_s``, ``gyro_quant_rad2_s``, ``acc_white_rad2``, ``acc_quant_rad2``), the
    ``acc_norm_m_s2`` used and the steady-state ``K``, ``tau_s`` and expected RMSE
    ``rmse_deg = sqrt(P_post)``; all plain floats.
    """
    from imusim.sensor.razor_counts import ACC_M_S2_PER_COUNT, GYRO_RAD_S_PER_COUNT

    if axis not in AXIS_CHANNEL:
        raise ValueError(f"axis must be 'pitch' or 'roll', got {axis!r}")
    fs = float(profile.rate_hz if rate_hz is None else rate_hz)
    dt = 1.0 / fs
    gi, ai = AXIS_CHANNEL[axis], ACC_ANGLE_AXIS[axis]
    gyro, acc = profile.gyro, profile.acc
    # densities in the file's units: counts_per_unit * (the course conversion per count)
    g_file = float(gyro.counts_per_unit[gi]) * GYRO_RAD_S_PER_COUNT
    a_file = float(acc.counts_per_unit[ai]) * ACC_M_S2_PER_COUNT
    gyro_white = (float(gyro.noise_density[gi]) * g_file) ** 2
    gyro_quant = GYRO_RAD_S_PER_COUNT**2 / 12.0 * dt if gyro.quantize else 0.0
    # the z reading at rest, in the file's units: gain and turn-on bias of the z axis
    f_norm = (
        (g_m_s2 * (1.0 + float(acc.scale_factor[2])) + float(acc.bias[2]))
        * float(acc.counts_per_unit[2])
        * ACC_M_S2_PER_COUNT
    )
    acc_white = (float(acc.noise_density[ai]) * a_file) ** 2 / dt / f_norm**2
    acc_quant = (ACC_M_S2_PER_COUNT**2 / 12.0) / f_norm**2 if acc.quantize else 0.0
    gv, av = gyro_white + gyro_quant, acc_white + acc_quant
    out = {
        "axis": axis,
        "rate_hz": fs,
        "gyro_var_rad2_s": gv,
        "acc_var_rad2": av,
        "ratio_per_s": gv / av if av > 0 else math.inf,
        "gyro_white_rad2_s": gyro_white,
        "gyro_quant_rad2_s": gyro_quant,
        "acc_white_rad2": acc_white,
        "acc_quant_rad2": acc_quant,
        "acc_norm_m_s2": f_norm,
    }
    if gv > 0 and av > 0:
        ss = steady_state(gv, av, dt)
        out.update(
            K=float(ss["K"]),
            tau_s=float(ss["tau_s"]),
            rmse_deg=math.degrees(math.sqrt(float(ss["P_post_rad2"]))),
        )
    return out
