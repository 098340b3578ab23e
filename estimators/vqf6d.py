r"""VQF-style 6-axis attitude estimator: gyro strapdown, accelerometer low-pass in an almost-inertial
frame, gyro bias estimation in motion and at rest. No magnetometer, so the heading is free.

Source
------
The design follows D. Laidig and T. Seel, "VQF: Highly accurate IMU orientation estimation with bias
estimation and magnetic disturbance rejection", Information Fusion 91:187-204, 2023,
doi:10.1016/j.inffus.2022.10.014 (arXiv:2203.17024), 6D part. This is an own implementation written
from the paper's equations (no code taken from the authors' package); the default parameter values
are the paper's, which also gave the best mean inclination on the BROAD trials here (see
``imu-testbench broad``).

Math
----
Frames: sensor S, an *almost-inertial* frame I, earth E (ENU, z up). The attitude is split in two,

.. math:: q_{ES} = q_{EI} \otimes q_{IS},

1. **Strapdown integration.** :math:`q_{IS}` integrates the bias-corrected rate
   :math:`\omega = \omega_{gyr} - \hat b` exactly over each step:
   :math:`q_{IS} \leftarrow q_{IS} \otimes [\cos(|\omega|\Delta t/2),\ \sin(|\omega|\Delta t/2)\,\omega/|\omega|]`.
   I is "almost" inertial: it only drifts slowly with the remaining gyro error.

2. **Accelerometer low-pass in I.** The specific force rotated into I, :math:`a_I = R(q_{IS})\,a`,
   is filtered with a second-order Butterworth low-pass of cut-off :math:`f_c = \sqrt2/(2\pi\tau_{acc})`.
   Because I does not rotate with the sensor, the filter averages out linear accelerations (and
   tapping shocks) over about :math:`\tau_{acc}` seconds *without* lagging the attitude: rotation is
   carried by the gyro, and the filter only sees the slowly drifting gravity direction.

3. **Inclination correction.** The filtered vector in E, :math:`u = R(q_{EI})\bar a_I/|\cdot|`, is
   turned onto :math:`e_z` by the smallest rotation (axis :math:`u \times e_z`, angle
   :math:`\arccos u_z`), :math:`q_c = [c,\ u_y/(2c),\ -u_x/(2c),\ 0]` with :math:`c = \sqrt{(1+u_z)/2}`,
   and :math:`q_{EI} \leftarrow q_c \otimes q_{EI}`. The correction is complete at each step: the
   smoothing was done by the filter.

4. **Gyro bias in motion.** A bias error :math:`\delta b = b - \hat b` makes I turn at
   :math:`R\,\delta b` in E (R = :math:`R(q_{ES})`), which the inclination correction takes back at
   the rate :math:`\omega_c = 2\,\mathrm{vec}(q_c)/T_s \approx (u_y, -u_x, 0)/T_s`. Passed through the
   same low-pass :math:`\mathcal L`, :math:`-\omega_c \approx \mathcal L(R\,b) - \mathcal L(R\,\hat b)`,
   so with a slowly varying b the measurement
   :math:`y = -\omega_c + \mathcal L(R\hat b) \approx \bar R\, b`, :math:`\bar R = \mathcal L(R)`, is
   linear in b. Its vertical (third) row is not observable from the accelerometer and is replaced by
   the weak pseudo-measurement :math:`0 = (\bar R b)_z`. A 3-state Kalman filter with random-walk
   model estimates b:

   .. math:: P \leftarrow P + V I,\quad K = P H^T (H P H^T + W)^{-1},\quad
             \hat b \leftarrow \hat b + K\,\mathrm{clip}(y - H\hat b),\quad P \leftarrow P - K H P,

   with :math:`H = \bar R`, :math:`W = \mathrm{diag}(w_m, w_m, w_m/f_v)`. The first sample's
   correction is the initial levelling, not a bias effect, and is not used as a measurement.

5. **Gyro bias at rest.** Rest is detected when, for ``rest_min_t_s``, the raw gyro and
   accelerometer stay within ``rest_th_gyr_deg_s`` / ``rest_th_acc_m_s2`` of their low-pass values
   (time constant ``rest_filter_tau_s``) and the low-passed rate itself is below
   ``rest_th_gyr_deg_s``. Then the low-passed gyro is a direct measurement of b (H = I, W = w_r).

Variances. V makes the bias variance grow by (0.1 deg/s)^2 over ``bias_forgetting_time_s``:
:math:`V = (0.1^\circ/s)^2\,T_s/T_f`. A scalar Kalman filter with process noise V and measurement
noise W settles at :math:`P_\infty` solving :math:`P^2 + PV = VW`, so choosing
:math:`W = p^2/V + p` makes the steady-state bias uncertainty :math:`\sqrt p` equal to
``bias_sigma_motion_deg_s`` (in motion) or ``bias_sigma_rest_deg_s`` (at rest). The initial and
largest variance is ``bias_sigma_init_deg_s``^2; innovations and the estimate are clipped to
``bias_clip_deg_s``.

Defaults. The paper's values, except ``bias_clip_deg_s`` and ``rest_th_gyr_deg_s``: 6 deg/s instead
of 2. The testbench showed why: the Razor's ITG-3200 has a turn-on bias of 4.3 deg/s on x (4.9 deg/s
in norm, real static recording), so with 2 deg/s the raw gyro never looks at rest and the bias
estimate stops at the clip; on the razor-profile ``static`` twin the inclination error was
10.2 deg instead of the 4.5 deg the accelerometer's own bias allows. On the four BROAD trials the
change leaves the mean inclination RMSE at 0.590 deg.

Latency. ``latency_s`` (default 0) predicts the output ahead by
:math:`q \otimes \exp((\omega_{gyr} - \hat b)\,\tau_{lat})`, to compensate a sensor's internal
filter delay or a known time offset; it changes the output only, not the filter. It stays 0 by
default: on the BROAD trials here about 2.5 ms would lower the mean inclination RMSE from 0.59 to
0.40 deg (the error during fast rotation follows the rate, as a sub-sample time offset between IMU
and optical reference would), but that is a property of those recordings, and on a stream without
latency (synthetic) a lead only adds error.

The per-sample loop is in :mod:`imusim.estimators._vqf6d_kernel` (numba, cached). Start: identity for both
parts, filters in steady state on the first sample, so the first output is levelled on the first
accelerometer sample and its heading (yaw) is 0.

Blocks. :func:`vqf6d_blocks` gives the same estimate in blocks of rows (``estimate -o`` on a long
record): the kernel takes the filter's whole state (attitude parts, bias and its covariance, the
low-pass and rest-detection states, one array) and leaves it for the next block. What needs the
whole record is computed once, before the first block, from the whole input: the nominal
sampling time (median step) that sets the filter coefficients and the correction rate, and the
gap threshold of the time steps. :func:`vqf6d` is that form run as one block.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.signal import butter

from ._util import check_finite, check_positive, nominal_step_s, optional_vector3, time_step_blocks_s
from .registry import AttitudeEstimate, Param, register, validate_inputs

_BIAS_V_REF_DEG_S = 0.1  # variance growth reference of the random walk [deg/s]

PARAMS = (
    Param(
        "tau_acc_s",
        3.0,
        "s",
        "time constant of the accelerometer low-pass in the almost-inertial "
        "frame (trust in the accelerometer: larger = more gyro)",
    ),
    Param("motion_bias", True, "bool", "estimate the gyro bias during motion"),
    Param("rest_bias", True, "bool", "estimate the gyro bias during detected rest"),
    Param(
        "bias_sigma_init_deg_s",
        0.5,
        "deg/s",
        "standard deviation of the initial bias estimate (also the largest the uncertainty can grow to)",
    ),
    Param(
        "bias_forgetting_time_s",
        100.0,
        "s",
        "time over which the bias variance grows by (0.1 deg/s)^2 (how fast the bias may change)",
    ),
    Param(
        "bias_clip_deg_s",
        6.0,
        "deg/s",
        "largest bias estimate and innovation per axis; must "
        "exceed the gyro's turn-on bias (Razor ITG-3200: 4.3 deg/s on x)",
    ),
    Param("bias_sigma_motion_deg_s", 0.1, "deg/s", "steady-state bias uncertainty reached in motion"),
    Param(
        "bias_vertical_forgetting",
        1e-4,
        "1",
        "weight of the pseudo-measurement 'no bias about the "
        "earth vertical' relative to the motion measurement, in (0, 1]",
    ),
    Param("bias_sigma_rest_deg_s", 0.03, "deg/s", "steady-state bias uncertainty reached at rest"),
    Param("rest_min_t_s", 1.5, "s", "time the rest criteria must hold before rest is detected"),
    Param("rest_filter_tau_s", 0.5, "s", "time constant of the rest detection low-pass filters"),
    Param(
        "rest_th_gyr_deg_s",
        6.0,
        "deg/s",
        "rest threshold on the raw gyro (deviation and "
        "magnitude); must exceed the gyro's bias magnitude or rest is never seen",
    ),
    Param("rest_th_acc_m_s2", 0.5, "m/s^2", "rest threshold on the accelerometer deviation"),
    Param(
        "latency_s",
        0.0,
        "s",
        "sensor latency to compensate: the output is predicted this far ahead "
        "with the bias-corrected gyro (0 = off)",
    ),
)


def butterworth_tau(tau_s: float, ts_s: float, name: str = "tau_s") -> tuple[np.ndarray, np.ndarray]:
    """Second-order Butterworth low-pass for time constant ``tau_s`` [s] at sampling time ``ts_s``
    [s]: cut-off ``sqrt(2) / (2 pi tau)`` Hz. Returns (b, a), each (3,), a[0] = 1; ValueError
    naming ``name`` when the cut-off is not below the Nyquist frequency."""
    fc = math.sqrt(2.0) / (2.0 * math.pi * tau_s)
    nyq = 0.5 / ts_s
    if fc >= 0.99 * nyq:
        raise ValueError(
            f"{name} = {tau_s} s is too short for the sampling time {ts_s} s "
            f"(needs >= {math.sqrt(2.0) / (2.0 * math.pi * 0.99 * nyq):.3g} s)"
        )
    b, a = _butter_lowpass2(fc, 1.0 / ts_s)
    return np.array(b), np.array(a)


@functools.lru_cache(maxsize=64)
def _butter_lowpass2(fc_hz: float, fs_hz: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """scipy's 2nd-order Butterworth low-pass (b, a) as tuples, cached: designing it takes longer
    than filtering a few thousand samples, and the same two filters serve every call."""
    b, a = butter(2, fc_hz, btype="low", fs=fs_hz)
    return tuple(float(x) for x in b), tuple(float(x) for x in a)


@dataclass(frozen=True)
class Vqf6dSetup:
    """A checked vqf6d run before its first block: the validated inputs, the nominal sampling time
    and the kernel's fixed arguments (coefficients and variances), shared with vqf9d.

    Attributes
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s], contiguous float64
    ts_s : float [s], the median step of the whole record (0.01 without two distinct times)
    kernel_args : ``_vqf6d_kernel.KernelParams``, the fixed arguments of ``run_kernel``
    p0 : float [(rad/s)^2], initial bias variance; bias0_rad_s : (3,) initial bias
    latency_s : float [s], the output's prediction ahead (0: none)
    """

    t_s: np.ndarray
    acc_m_s2: np.ndarray
    gyro_rad_s: np.ndarray
    ts_s: float
    kernel_args: tuple
    p0: float
    bias0_rad_s: np.ndarray
    latency_s: float


def setup(
    t_s,
    acc_m_s2,
    gyro_rad_s,
    *,
    tau_acc_s=3.0,
    motion_bias=True,
    rest_bias=True,
    bias_sigma_init_deg_s=0.5,
    bias_forgetting_time_s=100.0,
    bias_clip_deg_s=6.0,
    bias_sigma_motion_deg_s=0.1,
    bias_vertical_forgetting=1e-4,
    bias_sigma_rest_deg_s=0.03,
    rest_min_t_s=1.5,
    rest_filter_tau_s=0.5,
    rest_th_gyr_deg_s=6.0,
    rest_th_acc_m_s2=0.5,
    latency_s=0.0,
    bias0_rad_s=None,
) -> Vqf6dSetup:
    """Check the inputs and parameters of :func:`vqf6d` and compute what needs the whole record
    (the nominal sampling time, hence the filter coefficients); ValueError naming a bad one."""
    t, acc, gyr = validate_inputs(t_s, acc_m_s2, gyro_rad_s)
    tau_acc_s = check_positive("tau_acc_s", tau_acc_s)
    sig_init = check_positive("bias_sigma_init_deg_s", bias_sigma_init_deg_s)
    t_forget = check_positive("bias_forgetting_time_s", bias_forgetting_time_s)
    clip = check_positive("bias_clip_deg_s", bias_clip_deg_s)
    sig_motion = check_positive("bias_sigma_motion_deg_s", bias_sigma_motion_deg_s)
    sig_rest = check_positive("bias_sigma_rest_deg_s", bias_sigma_rest_deg_s)
    f_vert = check_positive("bias_vertical_forgetting", bias_vertical_forgetting)
    if f_vert > 1:
        raise ValueError(f"bias_vertical_forgetting must be in (0, 1], got {f_vert}")
    rest_min_t_s = check_positive("rest_min_t_s", rest_min_t_s, allow_zero=True)
    rest_tau = check_positive("rest_filter_tau_s", rest_filter_tau_s)
    th_gyr = check_positive("rest_th_gyr_deg_s", rest_th_gyr_deg_s)
    th_acc = check_positive("rest_th_acc_m_s2", rest_th_acc_m_s2)
    latency_s = check_finite("latency_s", latency_s)
    if not abs(latency_s) <= 1.0:
        raise ValueError(f"latency_s must be finite and within +-1 s, got {latency_s}")
    bias0 = optional_vector3("bias0_rad_s", bias0_rad_s)

    ts = nominal_step_s(t, default=0.01)  # the whole record's: a block's median would differ
    b_acc, a_acc = butterworth_tau(tau_acc_s, ts, "tau_acc_s") if len(t) else (None, None)
    b_rest, a_rest = butterworth_tau(rest_tau, ts, "rest_filter_tau_s") if len(t) else (None, None)

    d2r = math.pi / 180.0
    v = (_BIAS_V_REF_DEG_S * d2r) ** 2 * ts / t_forget
    p_m = (sig_motion * d2r) ** 2
    p_r = (sig_rest * d2r) ** 2
    w_motion = p_m * p_m / v + p_m
    w_rest = p_r * p_r / v + p_r
    p0 = (sig_init * d2r) ** 2
    from ._vqf6d_kernel import KernelParams

    args = KernelParams(
        ts,
        b_acc,
        a_acc,
        b_rest,
        a_rest,
        bool(motion_bias),
        bool(rest_bias),
        p0,
        v,
        w_motion,
        w_motion / f_vert,
        w_rest,
        clip * d2r,
        rest_min_t_s,
        (th_gyr * d2r) ** 2,
        th_acc**2,
    )
    return Vqf6dSetup(t, np.ascontiguousarray(acc), np.ascontiguousarray(gyr), ts, args, p0, bias0, latency_s)


def run_blocks(run: Vqf6dSetup, block_rows: int | None):
    """The estimate of a :func:`setup` in consecutive blocks of at most ``block_rows`` rows (None:
    one), the kernel's state carried from block to block. Yields (lo, hi, estimate, n_gimbal):
    rows [lo, hi) and how many of them are at gimbal lock (the warning is the caller's to give;
    0 with a latency, where scipy gives it)."""
    from ._vqf6d_kernel import initial_state, run_kernel

    t, acc, gyr = run.t_s, run.acc_m_s2, run.gyro_rad_s
    if len(t) == 0:
        yield (
            0,
            0,
            AttitudeEstimate(
                t,
                np.zeros(0),
                np.zeros(0),
                np.zeros(0),
                np.zeros((0, 4)),
                info={"gyro_bias_rad_s": np.zeros((0, 3)), "rest": np.zeros(0, bool), "heading_free": True},
            ),
            0,
        )
        return
    state = initial_state(run.p0, run.bias0_rad_s)
    for lo, hi, dt in time_step_blocks_s(t, block_rows):  # a gap held (0), like every estimator
        if lo == 0:
            dt[0] = run.ts_s  # the first sample's strapdown step and rest time
        quat, bias, rest, ypr, n_gimbal = run_kernel(dt, acc[lo:hi], gyr[lo:hi], run.kernel_args, state)
        del dt
        if run.latency_s != 0.0:  # predict ahead by the rotation vector (w - b) * latency; output only
            from scipy.spatial.transform import Rotation

            rot = Rotation.from_quat(quat, scalar_first=True)
            rot = rot * Rotation.from_rotvec((gyr[lo:hi] - bias) * run.latency_s)
            quat = rot.as_quat(scalar_first=True)
            ypr = rot.as_euler("ZXY")
            n_gimbal = 0  # (scipy has warned)
        yield (
            lo,
            hi,
            AttitudeEstimate(
                t[lo:hi],
                ypr[:, 0],
                ypr[:, 1],
                ypr[:, 2],
                quat,
                info={"gyro_bias_rad_s": bias, "rest": rest, "heading_free": True},
            ),
            n_gimbal,
        )
        del quat, bias, rest, ypr  # (before the next block: one block's estimate at a time)


def warn_gimbal_lock(stacklevel: int) -> None:
    """scipy's as_euler('ZXY') warning, which the kernels' angles (scipy's) share."""
    warnings.warn(
        "Gimbal lock detected. Setting third angle to zero since it is not possible "
        "to uniquely determine all angles.",
        UserWarning,
        stacklevel=stacklevel + 1,
    )


def vqf6d_blocks(t_s, acc_m_s2, gyro_rad_s, *, block_rows=None, **params):
    """:func:`vqf6d` in consecutive blocks of at most ``block_rows`` rows (None: one), the same
    numbers: the filter's whole state goes from a block's last row into the next. The inputs are
    checked whole and the nominal sampling time taken from the whole record, before the first
    block. Parameters as :func:`vqf6d`; yields AttitudeEstimate blocks, in order."""
    warned = False
    for _lo, _hi, est, n_gimbal in run_blocks(setup(t_s, acc_m_s2, gyro_rad_s, **params), block_rows):
        if n_gimbal and not warned:
            warn_gimbal_lock(stacklevel=2)
            warned = True
        yield est


@register(
    "vqf6d",
    "VQF-style 6-axis filter (Laidig & Seel 2023): strapdown gyro, accelerometer "
    "low-pass in an almost-inertial frame, gyro bias estimation in motion and at rest",
    PARAMS,
    ("yaw", "pitch", "roll", "quaternion"),
    blocks=vqf6d_blocks,
)
def vqf6d(
    t_s,
    acc_m_s2,
    gyro_rad_s,
    *,
    tau_acc_s=3.0,
    motion_bias=True,
    rest_bias=True,
    bias_sigma_init_deg_s=0.5,
    bias_forgetting_time_s=100.0,
    bias_clip_deg_s=6.0,
    bias_sigma_motion_deg_s=0.1,
    bias_vertical_forgetting=1e-4,
    bias_sigma_rest_deg_s=0.03,
    rest_min_t_s=1.5,
    rest_filter_tau_s=0.5,
    rest_th_gyr_deg_s=6.0,
    rest_th_acc_m_s2=0.5,
    latency_s=0.0,
    bias0_rad_s=None,
) -> AttitudeEstimate:
    """Estimate the attitude from gyro and accelerometer (batch form).

    Parameters
    ----------
    t_s : (N,) float
        Sample times [s], non-decreasing. Filter coefficients use the median step; the strapdown
        integration uses each sample's own step.
    acc_m_s2 : (N, 3) float
        Specific force, sensor frame [m/s^2].
    gyro_rad_s : (N, 3) float
        Angular rate, sensor frame [rad/s].
    tau_acc_s, ..., rest_th_acc_m_s2
        See :data:`PARAMS` (units in the names).
    bias0_rad_s : (3,) float or None
        Initial gyro bias estimate [rad/s] (default zero); for the one-step use in tests.

    Returns
    -------
    AttitudeEstimate
        ``q_world_sensor`` (N, 4) [w x y z] sensor-to-earth with the heading free (starts at yaw 0);
        yaw, pitch, roll (N,) [rad] intrinsic Z-X-Y; ``info['gyro_bias_rad_s']`` (N, 3) and
        ``info['rest']`` (N,) bool.
    """
    return next(
        vqf6d_blocks(
            t_s,
            acc_m_s2,
            gyro_rad_s,
            tau_acc_s=tau_acc_s,
            motion_bias=motion_bias,
            rest_bias=rest_bias,
            bias_sigma_init_deg_s=bias_sigma_init_deg_s,
            bias_forgetting_time_s=bias_forgetting_time_s,
            bias_clip_deg_s=bias_clip_deg_s,
            bias_sigma_motion_deg_s=bias_sigma_motion_deg_s,
            bias_vertical_forgetting=bias_vertical_forgetting,
            bias_sigma_rest_deg_s=bias_sigma_rest_deg_s,
            rest_min_t_s=rest_min_t_s,
            rest_filter_tau_s=rest_filter_tau_s,
            rest_th_gyr_deg_s=rest_th_gyr_deg_s,
            rest_th_acc_m_s2=rest_th_acc_m_s2,
            latency_s=latency_s,
            bias0_rad_s=bias0_rad_s,
        )
    )
