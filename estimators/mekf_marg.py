"""The MEKF of :mod:`imusim.estimators.mekf` with a heading-only magnetometer update (9-axis).

Math. Prediction, accelerometer update and its specific-force guard exactly as in
estimators/mekf.py (error state x = [dtheta, db], q_true = q (x) Exp(dtheta), dtheta in the sensor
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

Disturbances: the detector of estimators/vqf9d.py (field norm and dip against an accepted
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

from ._marg_common import LowPassNorm, prepare_marg_inputs
from ._params import Q0_MARG
from ._quat_kernels import mekf_initial_state, mekf_loop
from ._util import check_positive, nominal_step_s, time_step_blocks_s
from .mekf import PARAMS as MEKF_PARAMS, filter_args, mekf_estimate
from .registry import Param, register
from .vqf6d import butterworth_tau
from .vqf9d import DETECTOR_PARAMS, DetectorSettings

PARAMS = (
    tuple(Q0_MARG if p.name == "q0" else p for p in MEKF_PARAMS)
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


def mekf_marg_blocks(
    t_s,
    acc_m_s2,
    gyro_rad_s,
    *,
    mag_uT=None,
    gyro_var=1e-4,
    bias_var=1e-8,
    acc_var=1e-2,
    acc_guard_tol=0.01,
    acc_guard_max=100.0,
    acc_guard_tau_s=1.0,
    acc_guard_ref_tau_s=10.0,
    P0_att=1e-2,
    P0_bias=1e-4,
    q0=None,
    b0=None,
    mag_var=1.0,
    mag_rejection=True,
    gyro_filter_tau_s=0.5,
    mag_current_tau_s=0.05,
    mag_ref_tau_s=20.0,
    mag_norm_th=0.1,
    mag_dip_th_deg=10.0,
    mag_new_t_s=20.0,
    mag_new_first_t_s=5.0,
    mag_new_min_gyr_deg_s=20.0,
    mag_min_undisturbed_t_s=0.5,
    mag_max_reject_t_s=60.0,
    mag_reject_factor=2.0,
    block_rows=None,
):
    """:func:`mekf_marg` in consecutive blocks of at most ``block_rows`` rows (None: one), the
    same numbers: the filter's whole state (as :func:`imusim.estimators.mekf.mekf_blocks`, plus
    the disturbance detector's) and the state of the gyro low-pass the detector reads go from a
    block's last row into the next. Computed once from the whole input, before the first block:
    the input checks, the start (the first sample's tilt turned to the first non-zero field, or
    ``q0``), the nominal time step (median of the positive steps) that sets the detector's
    filters, the gyro low-pass's start (steady state on the first sample) and the gap threshold
    of the time steps."""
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
    r_mag = check_positive("mag_var", mag_var)
    gyr_tau = check_positive("gyro_filter_tau_s", gyro_filter_tau_s)
    detector = DetectorSettings.checked(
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
    )
    t, acc, gyro, mag, start = prepare_marg_inputs(t_s, acc_m_s2, gyro_rad_s, mag_uT, q0)
    ts = nominal_step_s(t, default=0.01)
    det, _ = detector.compile(ts, gyro[:0], gyr_tau)  # its parameter vector; the norm: below
    b_g, a_g = butterworth_tau(gyr_tau, ts, "gyro_filter_tau_s")
    gyr_lp_norm = LowPassNorm(b_g, a_g, gyro[0])
    state = mekf_initial_state(start, args[3], args[4])
    for lo, hi, dt in time_step_blocks_s(t, block_rows):
        *rows, state = mekf_loop(
            dt,
            acc[lo:hi],
            gyro[lo:hi],
            *args[:3],
            state,
            *args[5:],
            mag[lo:hi],
            gyr_lp_norm(gyro[lo:hi]),
            r_mag,
            det,
            bool(mag_rejection),
        )
        # the full attitude covariance (heading is observed here) and the accelerometer
        # innovations, as in mekf
        yield mekf_estimate(t[lo:hi], *rows, heading_meaningful=True)
        del rows  # (before the next block: one block's estimate at a time)


@register(
    "mekf_marg",
    "MEKF (quaternion + gyro bias) with the acc direction and a heading-only magnetometer update "
    "with magnetic disturbance rejection",
    params=PARAMS,
    outputs=("quaternion",),
    inputs=("gyro", "acc", "mag"),
    blocks=mekf_marg_blocks,
)
def mekf_marg(
    t_s,
    acc_m_s2,
    gyro_rad_s,
    *,
    mag_uT=None,
    gyro_var=1e-4,
    bias_var=1e-8,
    acc_var=1e-2,
    acc_guard_tol=0.01,
    acc_guard_max=100.0,
    acc_guard_tau_s=1.0,
    acc_guard_ref_tau_s=10.0,
    P0_att=1e-2,
    P0_bias=1e-4,
    q0=None,
    b0=None,
    mag_var=1.0,
    mag_rejection=True,
    gyro_filter_tau_s=0.5,
    mag_current_tau_s=0.05,
    mag_ref_tau_s=20.0,
    mag_norm_th=0.1,
    mag_dip_th_deg=10.0,
    mag_new_t_s=20.0,
    mag_new_first_t_s=5.0,
    mag_new_min_gyr_deg_s=20.0,
    mag_min_undisturbed_t_s=0.5,
    mag_max_reject_t_s=60.0,
    mag_reject_factor=2.0,
):
    """MEKF attitude and gyro bias with the magnetometer.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    mag_uT : (N, 3) [uT], sensor frame; required. Zero rows mean "no sample" and are skipped.
    gyro_var, ..., b0
        As :func:`imusim.estimators.mekf.mekf`.
    mag_var : float [rad^2]; mag_rejection : bool; gyro_filter_tau_s [s]; mag_* : the detector's
        settings, as :func:`imusim.estimators.vqf9d.vqf9d`.

    Returns
    -------
    AttitudeEstimate
        ``q_world_sensor`` (N, 4), heading from magnetic north (``heading_meaningful``);
        ``info['gyro_bias_rad_s']`` (N, 3); ``info['P_diag']`` (N, 6); ``diagnostics`` as
        :func:`imusim.estimators.mekf.mekf`'s.
    """
    return next(
        mekf_marg_blocks(
            t_s,
            acc_m_s2,
            gyro_rad_s,
            mag_uT=mag_uT,
            gyro_var=gyro_var,
            bias_var=bias_var,
            acc_var=acc_var,
            acc_guard_tol=acc_guard_tol,
            acc_guard_max=acc_guard_max,
            acc_guard_tau_s=acc_guard_tau_s,
            acc_guard_ref_tau_s=acc_guard_ref_tau_s,
            P0_att=P0_att,
            P0_bias=P0_bias,
            q0=q0,
            b0=b0,
            mag_var=mag_var,
            mag_rejection=mag_rejection,
            gyro_filter_tau_s=gyro_filter_tau_s,
            mag_current_tau_s=mag_current_tau_s,
            mag_ref_tau_s=mag_ref_tau_s,
            mag_norm_th=mag_norm_th,
            mag_dip_th_deg=mag_dip_th_deg,
            mag_new_t_s=mag_new_t_s,
            mag_new_first_t_s=mag_new_first_t_s,
            mag_new_min_gyr_deg_s=mag_new_min_gyr_deg_s,
            mag_min_undisturbed_t_s=mag_min_undisturbed_t_s,
            mag_max_reject_t_s=mag_max_reject_t_s,
            mag_reject_factor=mag_reject_factor,
        )
    )
