"""Multiplicative (error-state) extended Kalman filter with gyro-bias states: the IMU form, ``mekf``,
and the same filter with a heading-only magnetometer update (9-axis), ``mekf_marg``.

IMU form
--------
Math (F. L. Markley, "Attitude error representations for Kalman filtering", J. Guidance,
Control, and Dynamics 26(2), 2003; J. Sola, "Quaternion kinematics for the error-state Kalman
filter", arXiv:1711.02508, 2017, sections 5-7, local-error convention). Nominal state: the
quaternion q (sensor-to-world, world z up) and the gyro bias b. Error state (filterpy's ``x``):
``x = [dtheta, db]`` (6,), with ``q_true = q (x) Exp(dtheta)`` (dtheta in the sensor frame)
and ``b_true = b + db``. Per sample::

    predict   omega = gyro - b;   q = q (x) Exp(omega dt)
              F = [[R(omega dt)^T, -I dt], [0, I]],   Q = diag(gyro_var dt I, bias_var dt I)
              P = F P F^T + Q
    update    z = acc / |acc|,   h = R(q)^T e_z,   H = [[h]x, 0]   (h(dtheta) ~ h + [h]x dtheta)
              S = H P H^T + R,  R = acc_var * gamma I   (gamma: the guard, below)
              K = P H^T S^-1,   x = K (z - h)
              P = (I - K H) P (I - K H)^T + K R K^T          (Joseph form)
    inject    q = q (x) Exp(dtheta),  b = b + db
    reset     P = G P G^T,  G = blockdiag(I - [dtheta / 2]x, I),  x = 0

Units: gyro_var [rad^2/s] (gyro white-noise density squared), bias_var [rad^2/s^3] (bias random
walk density squared), acc_var [rad^2] (variance of the measured gravity direction, each axis and
sample: noise plus the non-gravity acceleration the filter should ignore).

Specific-force guard (adaptive R). The accelerometer measures gravity only when the sensor does
not accelerate; any other specific force a_n turns the measured direction by up to ``|a_n| / g``.
Its norm shows part of it, ``| |acc| - g | <= |a_n|``, so the guard low-passes the squared relative
deviation ``d^2 = ((|acc| - g) / g)^2`` (first order, time constant ``acc_guard_tau_s``, on each
sample's own dt) and multiplies R by::

    gamma = min(1 + LP(d^2) / acc_guard_tol^2, acc_guard_max).

Here g is the sensor's own reading of gravity, the norm low-passed with the time constant
``acc_guard_ref_tau_s`` (10 s, started at the first sample): a scale error does not look like
motion (the Razor's ADXL345 reads ``|acc|`` = 8.1 m/s^2 at rest, which against 9.81 would hold the
guard at its maximum). At rest (and on exact synthetic data) gamma = 1 and the filter is the
plain MEKF; while the sensor moves, the norm fluctuates and R grows up to ``acc_guard_max`` times,
so sustained accelerations (translation, whose direction error the norm shows only in part: a
horizontal a_n changes it to second order) are smoothed over by the gyro instead of tilting the
attitude. The low-pass is what makes it work: with a per-sample d^2 the guard is off on exactly
the samples of a motion where the norm happens to pass through g. Per-sample forms tried on the
BROAD trials did worse: a capped multiplicative or an additive R = acc_var + k d^2 left the mean
inclination RMSE at 1.4-2.6 deg (acc_var 0.01), and with a larger acc_var (1 rad^2: 0.84 deg
without any guard) every per-sample guard, and every hard gate at ``| |acc| - g | > 0.5-5`` m/s^2,
made it worse (0.89-1.37 deg): on the fast-rotation trial the norm deviates most (centripetal
acceleration) exactly when the gyro (at ~460 deg/s there) needs the accelerometer most. A larger
constant acc_var alone (1 rad^2) reaches the same mean on these trials, but slows the levelling
everywhere, at rest and on exact data, by a factor of 10 (time constant sqrt(acc_var dt /
gyro_var): 0.6 s -> 6 s at 285 Hz); the guard keeps the fast levelling where the sensor is still.
``acc_guard_tol`` = 0 switches the guard off.

Defaults (one set for every trial): acc_guard_tol 0.01, acc_guard_max 100, acc_guard_tau_s 1 s,
acc_guard_ref_tau_s 10 s; the other defaults unchanged. On the four BROAD trials here the mean
inclination RMSE is 0.86 deg (per trial 02/07/10/24: 0.43 / 1.38 / 0.97 / 0.65 deg); without the
guard 2.33 deg (0.65 / 2.55 / 4.98 / 1.13). Neighbouring values (tol 0.005-0.01, max 100-300,
tau 0.5-2 s, reference 3-30 s) give 0.76-0.87 deg.

Why not filterpy: its ``KalmanFilter`` / ``ExtendedKalmanFilter`` keep an additive state updated
as ``x = x + K y``; the MEKF's attitude lives on the unit quaternions, is corrected by a
quaternion product and needs the reset step above, so filterpy's classes would only hold P and
do the matrix algebra; and their per-sample Python calls run at tens of thousands of samples/s,
far from the target (100x ahrs's EKF). The filter is therefore a compiled loop
(:func:`imusim.estimators._quat_kernels.mekf_loop`) that keeps filterpy's names (x, P, F, H, Q, R, K, S).

Without magnetometer the yaw error and the z bias are unobservable from the accelerometer (their
variances only grow); yaw comes from the gyro alone.

With the magnetometer: ``mekf_marg``
------------------------------------
Math. Prediction, accelerometer update and its specific-force guard exactly as in
the IMU form (error state x = [dtheta, db], q_true = q (x) Exp(dtheta), dtheta in the sensor
frame). After the accelerometer update each sample gets a scalar heading update::

    m_w   = R(q) m                                   field in the world (ENU)
    z     = 0,   h = atan2(m_w,x, m_w,y)             heading of its horizontal part, east of north
    H     = [-v^T, 0],   v = R(q)^T e_z              a world-z turn by alpha lowers h by alpha, and
                                                     q (x) Exp(dtheta) turns about world z by v.dtheta
    S     = H P H^T + r,   K = P H^T / S,   r = mag_var (/ scale, below)
    K_att = v (v^T K_att),  K_b = v (v^T K_b)       heading only: the attitude and bias parts of
                                                     the gain projected on the world vertical
    x     = K (z - h);   P = (I - K H) P (I - K H)^T + r K K^T   (Joseph form: right for any gain)
    inject and reset as for the accelerometer.

Only the horizontal direction of the field is used, and the projection keeps even the correlated
part of the gain from tilting the attitude: the magnetometer's dip, and a disturbance that turns
the field out of the horizontal, cannot change pitch and roll; the bias rows are projected too,
since a heading measures only the bias about the vertical (on the BROAD trials keeping the full
bias rows gave 0.05 deg more inclination and heading error). This is the "decoupled" or heading-only
magnetometer update used in aerospace MEKFs (e.g. F. L. Markley, J. L. Crassidis, "Fundamentals
of Spacecraft Attitude Determination and Control", Springer 2014, ch. 6, for the MEKF; the
horizontal projection as in Laidig & Seel 2023, VQF, section 4.4).

Disturbances: the detector of vqf9d (:mod:`imusim.estimators.vqf`) (field norm and dip against an accepted
reference; new-field acceptance during rotation; the same parameters and defaults) decides per
sample; a disturbed field is not used for at most ``mag_max_reject_t_s``, then with r multiplied
by ``mag_reject_factor``. Until a first reference is accepted the field is used (there is nothing
to compare it with; the start is taken from it anyway).

Start: accelerometer tilt with the first field turned to north (or ``q0``).

Examples
--------
Exact signals of a sensor turning on three axes, field of Odense without declination, the start
heading 20 deg wrong: after a minute the heading error is gone, and the tilt never saw the
magnetometer.

>>> import numpy as np, estimators
>>> from scipy.spatial.transform import Rotation
>>> t = np.arange(6000) / 100.0
>>> ypr = np.column_stack([0.8 * np.sin(0.3 * t), 0.5 * np.sin(0.7 * t), 0.4 * np.sin(0.5 * t)])
>>> rot = Rotation.from_euler("ZXY", ypr)
>>> acc = rot.inv().apply([0.0, 0.0, 9.81]); mag = rot.inv().apply([0.0, 17.0, -46.6])
>>> gyro = (rot[:-1].inv() * rot[1:]).as_rotvec() * 100.0   # exact mean rate of each step
>>> gyro = np.vstack([gyro[:1], gyro])
>>> q0 = (Rotation.from_euler("z", 20, degrees=True) * rot[0]).as_quat(scalar_first=True)
>>> est = estimators.get("mekf_marg").run(t, acc, gyro, mag_uT=mag, q0=q0)
>>> err = Rotation.from_quat(est.q_world_sensor, scalar_first=True) * rot.inv()
>>> bool(np.degrees(err[-1].magnitude()) < 0.5), est.heading_meaningful
(True, True)
"""

from __future__ import annotations

import numpy as np

from ._quat_common import prepare_inputs
from ._quat_kernels import MekfParams, mekf_initial_state, mekf_loop
from ._marg_common import LowPassNorm, prepare_marg_inputs
from ._params import B0, BIAS_VAR, GYRO_VAR, Q0, Q0_MARG
from ._util import check_positive, nominal_step_s, optional_vector3, time_step_blocks_s
from .registry import AttitudeEstimate, FilterDiagnostics, Param, estimator
from .vqf import DETECTOR_PARAMS, DetectorSettings, butterworth_tau

# the field and gyro-norm arguments of the shared loop when there is no magnetometer
NO_MAG = (np.zeros((0, 3)), np.zeros(0))

PARAMS = (
    GYRO_VAR,
    BIAS_VAR,
    Param(
        "acc_var",
        1e-2,
        "rad^2",
        "variance of the normalised accelerometer direction, per axis "
        "and sample (noise plus the non-gravity acceleration to ignore)",
    ),
    Param(
        "acc_guard_tol",
        0.01,
        "1",
        "specific-force guard: relative deviation of |acc| from g "
        "(low-passed rms) at which R doubles; 0 switches the guard off",
    ),
    Param("acc_guard_max", 100.0, "1", "largest factor by which the guard multiplies acc_var"),
    Param("acc_guard_tau_s", 1.0, "s", "time constant of the guard's low-pass on the deviation"),
    Param(
        "acc_guard_ref_tau_s",
        10.0,
        "s",
        "time constant of the slow mean of |acc| the guard "
        "compares |acc| with (learns the sensor's own reading of g)",
    ),
    Param("P0_att", 1e-2, "rad^2", "initial attitude-error variance, per axis"),
    Param("P0_bias", 1e-4, "rad^2/s^2", "initial bias variance, per axis"),
    Q0,
    B0,
)


@estimator(
    "mekf",
    "Multiplicative error-state Kalman filter: quaternion + gyro bias, updated with the acc direction",
    params=PARAMS,
    outputs=("quaternion",),
    block_form=True,
    register=True,
)
def mekf(
    t_s,
    acc_m_s2,
    gyro_rad_s,
    *,
    gyro_var,
    bias_var,
    acc_var,
    acc_guard_tol,
    acc_guard_max,
    acc_guard_tau_s,
    acc_guard_ref_tau_s,
    P0_att,
    P0_bias,
    q0,
    b0,
    block_rows,
):
    """MEKF attitude and gyro bias (6-axis), in consecutive blocks of at most ``block_rows`` rows
    (None: one): the filter's whole state (quaternion, bias, P, the guard's slow mean of ``|acc|`` and
    its low-passed deviation; :data:`imusim.estimators._quat_kernels.MEKF_STATE`) goes from a
    block's last row into the next. Computed once from the whole input,
    before the first block: the input checks, the start (the first sample's tilt, or ``q0``)
    and the gap threshold of the time steps. The guard's slow mean starts at the first sample's
    ``|acc|`` inside the loop (a state of 0 means "not started"), so it needs nothing up front.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    gyro_var, bias_var, acc_var, P0_att, P0_bias : float, see the module docstring
    acc_guard_tol, acc_guard_max, acc_guard_tau_s, acc_guard_ref_tau_s : the specific-force guard
    q0 : (4,) or None; b0 : (3,) [rad/s] or None

    Yields
    ------
    AttitudeEstimate
        ``q_world_sensor`` (rows, 4); ``info['gyro_bias_rad_s']`` (rows, 3); ``info['P_diag']``
        (rows, 6), the error-state variances [rad^2, rad^2/s^2]; ``diagnostics``: the
        attitude-error covariance (rows, 3, 3), the innovations (rows, 3) and their covariances
        S (rows, 3, 3).
    """
    t, acc, gyro, start = prepare_inputs(t_s, acc_m_s2, gyro_rad_s, q0)
    args = filter_args(
        gyro_var,
        bias_var,
        acc_var,
        acc_guard_tol,
        acc_guard_max,
        acc_guard_tau_s,
        acc_guard_ref_tau_s,
        P0_att,
        P0_bias,
        b0,
    )
    state = mekf_initial_state(start, args[3], args[4])
    params = MekfParams(*args[:3], *args[5:])
    for lo, hi, dt in time_step_blocks_s(t, block_rows):
        *rows, state = mekf_loop(dt, acc[lo:hi], gyro[lo:hi], *NO_MAG, params, state)
        yield mekf_estimate(t[lo:hi], *rows)
        del rows  # (before the next block: one block's estimate at a time)


def mekf_estimate(
    t_s, q, bias, pdiag, p_att, innov, innov_cov, *, heading_meaningful: bool = False
) -> AttitudeEstimate:
    """The AttitudeEstimate of :func:`imusim.estimators._quat_kernels.mekf_loop`'s rows (its
    outputs in order, without the state), with or without the magnetometer."""
    # consistency diagnostics: the unit-vector measurement has 2 degrees of freedom: y has no
    # component along h (to first order) and S's eigenvalue along h is the accelerometer's R alone
    return AttitudeEstimate(
        t_s=t_s,
        q_world_sensor=q,
        info={"gyro_bias_rad_s": bias, "P_diag": pdiag},
        heading_meaningful=heading_meaningful,
        diagnostics=FilterDiagnostics(
            att_frame="sensor", att_cov=p_att, innovation=innov, innovation_cov=innov_cov, innovation_dof=2
        ),
    )


def filter_args(
    gyro_var,
    bias_var,
    acc_var,
    acc_guard_tol,
    acc_guard_max,
    acc_guard_tau_s,
    acc_guard_ref_tau_s,
    P0_att,
    P0_bias,
    b0,
) -> tuple:
    """The checked parameters as :func:`imusim.estimators._quat_kernels.mekf_loop` takes them, without q0:
    (gyro_var, bias_var, acc_var, b0 (3,), P0 (6, 6), guard_tol, guard_max, guard_tau,
    guard_ref_tau); ValueError naming a bad one. Shared by mekf and mekf_marg."""
    gyro_var = check_positive("gyro_var", gyro_var, allow_zero=True)
    bias_var = check_positive("bias_var", bias_var, allow_zero=True)
    acc_var = check_positive("acc_var", acc_var)
    guard_tol = check_positive("acc_guard_tol", acc_guard_tol, allow_zero=True)
    guard_max = check_positive("acc_guard_max", acc_guard_max)
    if guard_max < 1.0:
        raise ValueError(f"acc_guard_max must be >= 1, got {acc_guard_max!r}")
    guard_tau = check_positive("acc_guard_tau_s", acc_guard_tau_s)
    guard_ref_tau = check_positive("acc_guard_ref_tau_s", acc_guard_ref_tau_s)
    P0 = np.diag(
        [check_positive("P0_att", P0_att, allow_zero=True)] * 3
        + [check_positive("P0_bias", P0_bias, allow_zero=True)] * 3
    )
    bias0 = optional_vector3("b0", b0)
    return gyro_var, bias_var, acc_var, bias0, P0, guard_tol, guard_max, guard_tau, guard_ref_tau


MARG_PARAMS = (
    tuple(Q0_MARG if p.name == "q0" else p for p in PARAMS)
    + (
        Param(
            "mag_var",
            1.0,
            "rad^2",
            "variance of the magnetometer heading, per sample (noise plus the "
            "undetected disturbance); 1 rad^2 at 285 Hz is a time constant of ~6 s",
        ),
        Param(
            "mag_rejection",
            True,
            "bool",
            "detect magnetic disturbances (norm and dip off the "
            "reference) and skip the heading update during them",
        ),
        Param(
            "gyro_filter_tau_s",
            0.5,
            "s",
            "time constant of the gyro low-pass whose norm the "
            "new-field acceptance compares with mag_new_min_gyr_deg_s",
        ),
    )
    + DETECTOR_PARAMS
)


# what the 9-axis forms of the MEKF (mekf_marg, and the smoother's mekf_rts_marg) declare alike
MARG_FORM = {
    "outputs": ("quaternion",),
    "inputs": ("gyro", "acc", "mag"),
    "block_form": True,
    "register": True,
}


@estimator(
    "mekf_marg",
    "MEKF (quaternion + gyro bias) with the acc direction and a heading-only magnetometer update "
    "with magnetic disturbance rejection",
    params=MARG_PARAMS,
    **MARG_FORM,
)
def mekf_marg(
    t_s,
    acc_m_s2,
    gyro_rad_s,
    *,
    mag_uT,
    gyro_var,
    bias_var,
    acc_var,
    acc_guard_tol,
    acc_guard_max,
    acc_guard_tau_s,
    acc_guard_ref_tau_s,
    P0_att,
    P0_bias,
    q0,
    b0,
    mag_var,
    mag_rejection,
    gyro_filter_tau_s,
    mag_current_tau_s,
    mag_ref_tau_s,
    mag_norm_th,
    mag_dip_th_deg,
    mag_new_t_s,
    mag_new_first_t_s,
    mag_new_min_gyr_deg_s,
    mag_min_undisturbed_t_s,
    mag_max_reject_t_s,
    mag_reject_factor,
    block_rows,
):
    """MEKF attitude and gyro bias with the magnetometer, in consecutive blocks of at most
    ``block_rows`` rows (None: one): the filter's whole state (as :func:`mekf`'s, plus the
    disturbance detector's) and the state of the gyro low-pass the detector reads go from a
    block's last row into the next. Computed once from the whole input, before the first block:
    the input checks, the start (the first sample's tilt turned to the first non-zero field, or
    ``q0``), the nominal time step (median of the positive steps) that sets the detector's
    filters, the gyro low-pass's start (steady state on the first sample) and the gap threshold
    of the time steps.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    mag_uT : (N, 3) [uT], sensor frame; required. Zero rows mean "no sample" and are skipped.
    gyro_var, ..., b0
        As :func:`mekf`.
    mag_var : float [rad^2]; mag_rejection : bool; gyro_filter_tau_s [s]; mag_* : the detector's
        settings, as vqf9d's (:data:`imusim.estimators.vqf.MAG_PARAMS`).

    Yields
    ------
    AttitudeEstimate
        ``q_world_sensor`` (rows, 4), heading from magnetic north (``heading_meaningful``);
        ``info['gyro_bias_rad_s']`` (rows, 3); ``info['P_diag']`` (rows, 6); ``diagnostics`` as
        :func:`mekf`'s.
    """
    t, acc, gyro, mag, gyr_lp_norm, params, state = marg_setup(
        t_s,
        acc_m_s2,
        gyro_rad_s,
        mag_uT,
        filter_args(
            gyro_var,
            bias_var,
            acc_var,
            acc_guard_tol,
            acc_guard_max,
            acc_guard_tau_s,
            acc_guard_ref_tau_s,
            P0_att,
            P0_bias,
            b0,
        ),
        q0,
        mag_var,
        mag_rejection,
        gyro_filter_tau_s,
        (
            mag_current_tau_s,
            mag_ref_tau_s,
            mag_norm_th,
            mag_dip_th_deg,
            mag_new_t_s,
            mag_new_first_t_s,
            mag_new_min_gyr_deg_s,
            mag_min_undisturbed_t_s,
            mag_max_reject_t_s,
            mag_reject_factor,
        ),
    )
    for lo, hi, dt in time_step_blocks_s(t, block_rows):
        norm = gyr_lp_norm(gyro[lo:hi])
        *rows, state = mekf_loop(dt, acc[lo:hi], gyro[lo:hi], mag[lo:hi], norm, params, state)
        # the full attitude covariance (heading is observed here) and the accelerometer
        # innovations, as in mekf
        yield mekf_estimate(t[lo:hi], *rows, heading_meaningful=True)
        del rows  # (before the next block: one block's estimate at a time)


def marg_setup(
    t_s, acc_m_s2, gyro_rad_s, mag_uT, args, q0, mag_var, mag_rejection, gyro_filter_tau_s, mag_detector
):
    """What :func:`mekf_marg` computes from the whole input before its first block (shared with
    the smoother, estimators/smoother.py): the checked contiguous (t, acc, gyro, mag), the gyro
    low-pass whose norm the detector reads (a :class:`LowPassNorm` at its start), the
    :class:`MekfParams` and the (1,) MEKF_STATE before the first sample. ``args``: of
    :func:`filter_args`; ``mag_detector``: the ten ``mag_*`` detector settings in
    :data:`imusim.estimators.vqf.DETECTOR_PARAMS`' order."""
    r_mag = check_positive("mag_var", mag_var)
    gyr_tau = check_positive("gyro_filter_tau_s", gyro_filter_tau_s)
    detector = DetectorSettings.checked(*mag_detector)
    t, acc, gyro, mag, start = prepare_marg_inputs(t_s, acc_m_s2, gyro_rad_s, mag_uT, q0)
    ts = nominal_step_s(t, default=0.01)
    det, _ = detector.compile(ts, gyro[:0], gyr_tau)  # its settings; the norm: by the caller
    b_g, a_g = butterworth_tau(gyr_tau, ts, "gyro_filter_tau_s")
    gyr_lp_norm = LowPassNorm(b_g, a_g, gyro[0])
    state = mekf_initial_state(start, args[3], args[4])
    params = MekfParams(*args[:3], *args[5:], mag_var=r_mag, mag_rejection=bool(mag_rejection), detector=det)
    return t, acc, gyro, mag, gyr_lp_norm, params, state
