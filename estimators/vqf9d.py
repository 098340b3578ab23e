r"""VQF-style 9-axis attitude estimator: the 6-axis filter of :mod:`imusim.estimators.vqf6d` plus a heading
correction from the magnetometer with magnetic disturbance detection and rejection.

Source
------
D. Laidig and T. Seel, "VQF: Highly accurate IMU orientation estimation with bias estimation and
magnetic disturbance rejection", Information Fusion 91:187-204, 2023,
doi:10.1016/j.inffus.2022.10.014 (arXiv:2203.17024), section 4.4 (magnetometer update) and 4.5
(magnetic disturbance rejection). An own implementation written from the paper; the vqf package
(``vqf.PyVQF``) was read to understand the rules, no code was taken. The default values are the
paper's.

Math
----
Frames as in :mod:`imusim.estimators.vqf6d`: sensor S, almost-inertial I, a 6-axis earth frame
:math:`E_i` whose heading is arbitrary, and the earth frame E (ENU, north on y). The attitude is

.. math:: q_{ES} = q_z(\delta) \otimes q_{E_iS}, \qquad q_z(\delta) = [\cos\tfrac\delta2, 0, 0, \sin\tfrac\delta2],

with :math:`q_{E_iS}` the 6-axis output (inclination and gyro bias come from gyro and
accelerometer only) and a single heading offset :math:`\delta`, so the magnetometer cannot tilt
the attitude.

1. **Disagreement.** The field in :math:`E_i`, :math:`m_{E_i} = R(q_{E_iS})\,m`, has the heading
   :math:`\psi = \mathrm{atan2}(m_x, m_y)` (from north towards east). The heading error of the
   current offset is :math:`e = \mathrm{wrap}(\psi - \delta)`.

2. **Heading filter.** :math:`\delta \leftarrow \mathrm{wrap}(\delta + k\,e)` with the first-order
   gain :math:`k = 1 - \exp(-T_s/\tau_{mag})`. For the first :math:`\tau_{mag}` seconds
   :math:`k \ge 1/N` (N = magnetometer samples so far), which makes :math:`\delta` the average of
   the first disagreements: the initial heading is found at once, without waiting for the slow
   filter.

3. **Disturbance detection.** The field's norm :math:`|m|` and dip
   :math:`\theta = -\arcsin(m_{E_i,z}/|m|)` are low-passed (2nd-order Butterworth,
   ``mag_current_tau_s``). The field is *undisturbed* when both agree with an accepted reference,
   :math:`||m| - n_{ref}| < \epsilon_n\, n_{ref}` and :math:`|\theta - \theta_{ref}| < \epsilon_\theta`,
   for at least ``mag_min_undisturbed_t_s``; while undisturbed the reference follows the
   measurement with the time constant ``mag_ref_tau_s``. A nearby iron object or a motor current
   changes the norm and (mostly) the dip, which a pure heading change cannot do.

4. **New field acceptance.** A candidate reference tracks the measurement the same way and is
   restarted when the measurement leaves it. If the candidate stays consistent for ``mag_new_t_s``
   of rotation (low-passed gyro norm at least ``mag_new_min_gyr_deg_s``, so the field is seen from
   several directions and is therefore fixed in the earth, not carried with the sensor), it
   becomes the reference: the magnetic environment has changed for good. The first reference is
   accepted after ``mag_new_first_t_s``.

5. **Rejection.** While disturbed, :math:`k = 0` (the gyro carries the heading) for at most
   ``mag_max_reject_t_s``; after that :math:`k/f` (f = ``mag_reject_factor``), so the heading does
   not stay wrong forever if the "disturbance" is the new normal. Undisturbed time pays the
   rejection time back at the rate f.

Speed: the heading loop is :func:`imusim.estimators._vqf9d_kernel.heading_kernel` (numba), a second pass
after the 6-axis kernel, block by block. Blocks (:func:`vqf9d_blocks`, ``estimate -o`` on a long
record): both kernels take their whole state and leave it for the next block, and so does the
gyro low-pass of step 4; the nominal sampling time (the whole record's median step, which sets
the filter coefficients and gains) is taken once before the first block. :func:`vqf9d` is that
form run as one block. Start: the 6-axis start (levelled on the first accelerometer sample) and
:math:`\delta` from the first magnetometer sample, then the average of the first ones (step 2).

Compared with the vqf package (2.1, read to understand the rules): the same structure and
defaults; time counters advance by each sample's own dt, and the (norm, dip) filter starts in
steady state on the first sample instead of averaging its first ``mag_current_tau_s``. One choice
differs: the rejection timer starts at 0, so until a first reference is accepted (after 5 s of
rotation) the field is not used beyond the initial averaging of step 2: an unverified field does
not steer the heading. The package starts the timer at its maximum, i.e. it uses the unverified
field at half gain. On the four BROAD trials here the mean heading RMSE is 1.45 deg (per trial
1.30 / 1.37 / 1.69 / 1.43), the package's VQF 1.48 deg; started like the package, this filter
gives 1.31 / 1.43 / 1.77 / 1.42 (mean 1.49), within 0.01 deg of the package on every trial.
Inclination: 0.59 deg for both (docs/estimators_9axis.md).

Examples
--------
A still, level sensor whose nose points 30 deg east of magnetic north (yaw -30 deg). The heading
is found from the first samples. A still sensor never sees the field from several directions, so
here the first reference is accepted without rotation (``mag_new_min_gyr_deg_s=0``, after 5 s).
Then a magnet near the board turns the measured field by 40 deg and doubles it for 5 s: detected
and rejected, the heading stays; without rejection it is pulled towards the magnet.

>>> import numpy as np, estimators
>>> from scipy.spatial.transform import Rotation
>>> n = 3000; t = np.arange(n) / 100.0
>>> acc = np.tile([0.0, 0.0, 9.81], (n, 1)); gyro = np.zeros((n, 3))
>>> mag = np.tile(Rotation.from_euler("z", -30, degrees=True).inv().apply([0.0, 17.0, -46.6]), (n, 1))
>>> mag[1500:2000] = 2.0 * Rotation.from_euler("z", 40, degrees=True).apply(mag[1500:2000])
>>> vqf9d = estimators.get("vqf9d")
>>> est = vqf9d.run(t, acc, gyro, mag_uT=mag, mag_new_min_gyr_deg_s=0.0)
>>> np.round(np.degrees(est.yaw_rad[[100, 1999, 2999]]), 1).tolist()   # the low-pass lets ~0.1 deg in
[-30.0, -30.1, -30.0]
>>> est.info["mag_disturbed"][[1400, 1600]].tolist(), est.heading_meaningful
([False, True], True)
>>> off = vqf9d.run(t, acc, gyro, mag_uT=mag, mag_rejection=False)
>>> round(float(np.degrees(off.yaw_rad[1999])), 1)
-47.0
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from . import vqf6d as _vqf6d
from ._marg_common import LowPassNorm
from ._util import check_positive
from .registry import AttitudeEstimate, Param, register, validate_mag

MAG_PARAMS = (
    Param(
        "tau_mag_s",
        9.0,
        "s",
        "time constant of the heading correction from the magnetometer "
        "(trust in the magnetometer: larger = more gyro)",
    ),
    Param(
        "mag_rejection",
        True,
        "bool",
        "detect magnetic disturbances (norm and dip off the "
        "reference) and stop the heading correction during them",
    ),
    Param("mag_current_tau_s", 0.05, "s", "time constant of the low-pass on the field's norm and dip"),
    Param("mag_ref_tau_s", 20.0, "s", "time constant with which the accepted reference follows the field"),
    Param(
        "mag_norm_th", 0.1, "1", "relative deviation of the norm from the reference that counts as disturbed"
    ),
    Param("mag_dip_th_deg", 10.0, "deg", "deviation of the dip from the reference that counts as disturbed"),
    Param("mag_new_t_s", 20.0, "s", "rotation time after which a consistent new field is accepted"),
    Param("mag_new_first_t_s", 5.0, "s", "the same for the first reference"),
    Param("mag_new_min_gyr_deg_s", 20.0, "deg/s", "rotation rate needed for that time to count"),
    Param(
        "mag_min_undisturbed_t_s",
        0.5,
        "s",
        "time the field must agree with the reference before it is used again",
    ),
    Param(
        "mag_max_reject_t_s",
        60.0,
        "s",
        "longest full rejection; then the gain is divided by mag_reject_factor",
    ),
    Param(
        "mag_reject_factor",
        2.0,
        "1",
        "gain divisor after the longest rejection, and the rate at "
        "which undisturbed time pays rejection time back",
    ),
)
SIX_AXIS_PARAMS = tuple(p for p in _vqf6d.PARAMS if p.name != "latency_s")
DETECTOR_PARAMS = tuple(p for p in MAG_PARAMS if p.name != "tau_mag_s")  # shared with mekf_marg


@dataclass(frozen=True)
class DetectorSettings:
    """The disturbance detector's settings (steps 3-5 of the module docstring), checked; units as
    in :data:`MAG_PARAMS`, angles in rad."""

    current_tau_s: float
    ref_tau_s: float
    norm_th: float
    dip_th_rad: float
    new_t_s: float
    new_first_t_s: float
    new_min_gyr_rad_s: float
    min_undisturbed_t_s: float
    max_reject_t_s: float
    reject_factor: float

    @classmethod
    def checked(
        cls,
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
    ) -> "DetectorSettings":
        """From the parameters of :data:`DETECTOR_PARAMS`; ValueError naming a bad one."""
        return cls(
            check_positive("mag_current_tau_s", mag_current_tau_s),
            check_positive("mag_ref_tau_s", mag_ref_tau_s),
            check_positive("mag_norm_th", mag_norm_th),
            math.radians(check_positive("mag_dip_th_deg", mag_dip_th_deg)),
            check_positive("mag_new_t_s", mag_new_t_s, allow_zero=True),
            check_positive("mag_new_first_t_s", mag_new_first_t_s, allow_zero=True),
            math.radians(check_positive("mag_new_min_gyr_deg_s", mag_new_min_gyr_deg_s, allow_zero=True)),
            check_positive("mag_min_undisturbed_t_s", mag_min_undisturbed_t_s, allow_zero=True),
            check_positive("mag_max_reject_t_s", mag_max_reject_t_s, allow_zero=True),
            check_positive("mag_reject_factor", mag_reject_factor),
        )

    def compile(self, ts_s: float, gyro_rad_s, gyro_filter_tau_s: float) -> tuple[tuple, np.ndarray]:
        """The compiled loops' inputs at sampling time ``ts_s`` [s]: the settings (DetectorParams)
        of :func:`imusim.estimators._mag_kernels.detector_step`, and the norm (N,) [rad/s] of the raw gyro
        low-passed with ``gyro_filter_tau_s`` (2nd-order Butterworth, steady state on the first
        sample) that the new-field acceptance needs."""
        gyr = np.asarray(gyro_rad_s, dtype=np.float64)
        if len(gyr) == 0:
            return self.kernel_params(ts_s), np.zeros(0)
        gyro_filter = GyroNormFilter.started(ts_s, gyro_filter_tau_s, gyr[0])
        return self.kernel_params(ts_s), gyro_filter.norm_of(gyr)

    def kernel_params(self, ts_s: float) -> tuple:
        """The settings (``_mag_kernels.DetectorParams``) of
        :func:`imusim.estimators._mag_kernels.detector_step` at sampling time ``ts_s`` [s]."""
        from ._mag_kernels import detector_params

        b_nd, a_nd = _vqf6d.butterworth_tau(self.current_tau_s, ts_s, "mag_current_tau_s")
        return detector_params(
            b_nd,
            a_nd,
            1.0 - math.exp(-ts_s / self.ref_tau_s),
            self.norm_th,
            self.dip_th_rad,
            self.min_undisturbed_t_s,
            self.new_t_s,
            self.new_first_t_s,
            self.new_min_gyr_rad_s,
            self.max_reject_t_s,
            self.reject_factor,
        )


class GyroNormFilter(LowPassNorm):
    """The raw gyro low-passed (2nd-order Butterworth, steady state on the first sample) for the
    new-field acceptance, a block at a time (its ``norm_of``): its state goes from one block into
    the next, so the blocks' norms are the whole record's."""

    @classmethod
    def started(cls, ts_s: float, tau_s: float, gyro0_rad_s: np.ndarray) -> "GyroNormFilter":
        """The filter at sampling time ``ts_s`` [s] with time constant ``tau_s`` [s] (ValueError
        when too short), in steady state on the first sample ``gyro0_rad_s`` (3,) [rad/s]."""
        b, a = _vqf6d.butterworth_tau(tau_s, ts_s, "rest_filter_tau_s")
        return cls(b, a, gyro0_rad_s)


def vqf9d_blocks(
    t_s,
    acc_m_s2,
    gyro_rad_s,
    *,
    mag_uT=None,
    block_rows=None,
    tau_mag_s=9.0,
    mag_rejection=True,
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
    **six_axis,
):
    """:func:`vqf9d` in consecutive blocks of at most ``block_rows`` rows (None: one), the same
    numbers: the 6-axis filter's state and the heading loop's (offset, initial averaging,
    disturbance detector) and the gyro low-pass of the new-field acceptance go from a block's
    last row into the next. The inputs are checked whole and the nominal sampling time (median
    step, which sets every filter coefficient and gain) taken from the whole record, before the
    first block. Parameters as :func:`vqf9d`; yields AttitudeEstimate blocks, in order."""
    tau_mag = check_positive("tau_mag_s", tau_mag_s)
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
    run = _vqf6d.setup(t_s, acc_m_s2, gyro_rad_s, **six_axis)
    t = run.t_s
    mag = validate_mag(mag_uT, len(t))
    if len(t) == 0:
        yield AttitudeEstimate(
            t,
            np.zeros(0),
            np.zeros(0),
            np.zeros(0),
            np.zeros((0, 4)),
            info={
                "gyro_bias_rad_s": np.zeros((0, 3)),
                "rest": np.zeros(0, bool),
                "heading_free": True,
                "delta_rad": np.zeros(0),
                "q6d": np.zeros((0, 4)),
                "mag_disturbed": np.zeros(0, bool),
            },
            heading_meaningful=True,
        )
        return
    from ._vqf9d_kernel import HeadingParams, heading_kernel, initial_state

    ts = run.ts_s
    det = detector.kernel_params(ts)
    gyro_filter = GyroNormFilter.started(ts, six_axis.get("rest_filter_tau_s", 0.5), run.gyro_rad_s[0])
    k_mag = 1.0 - math.exp(-ts / tau_mag)
    params = HeadingParams(ts, k_mag, tau_mag, det, bool(mag_rejection))
    state = initial_state(bool(mag_rejection))
    warned = False
    six_axis_blocks = _vqf6d.run_blocks(run, block_rows)
    while True:
        with warnings.catch_warnings():  # the 6-axis angles are not ours: only 9-axis ones warn
            warnings.simplefilter("ignore", UserWarning)
            item = next(six_axis_blocks, None)
        if item is None:
            break
        lo, hi, six, _n = item
        dt = np.empty(hi - lo)  # each sample's own step, no gap held (the counters' time)
        if lo == 0:
            dt[0] = ts
            np.subtract(t[1:hi], t[: hi - 1], out=dt[1:])
        else:
            np.subtract(t[lo:hi], t[lo - 1 : hi - 1], out=dt)
        quat, delta, disturbed, ypr, n_gimbal = heading_kernel(
            six.q_world_sensor,
            mag[lo:hi],
            gyro_filter.norm_of(run.gyro_rad_s[lo:hi]),
            dt,
            params,
            state,
        )
        del dt
        if n_gimbal and not warned:
            _vqf6d.warn_gimbal_lock(stacklevel=2)
            warned = True
        info = {
            "gyro_bias_rad_s": six.info["gyro_bias_rad_s"],
            "rest": six.info["rest"],
            "delta_rad": delta,
            "mag_disturbed": disturbed,
            "q6d": six.q_world_sensor,
        }
        yield AttitudeEstimate(
            six.t_s, ypr[:, 0], ypr[:, 1], ypr[:, 2], quat, info=info, heading_meaningful=True
        )
        del six, quat, delta, disturbed, ypr, info  # (one block's estimate at a time)


@register(
    "vqf9d",
    "VQF-style 9-axis filter (Laidig & Seel 2023): vqf6d plus a heading-only "
    "magnetometer correction with magnetic disturbance detection and rejection",
    SIX_AXIS_PARAMS + MAG_PARAMS,
    ("yaw", "pitch", "roll", "quaternion"),
    inputs=("gyro", "acc", "mag"),
    blocks=vqf9d_blocks,
)
def vqf9d(
    t_s,
    acc_m_s2,
    gyro_rad_s,
    *,
    mag_uT=None,
    tau_mag_s=9.0,
    mag_rejection=True,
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
    **six_axis,
) -> AttitudeEstimate:
    """Estimate the attitude from gyro, accelerometer and magnetometer (batch form).

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s], sensor frame
    mag_uT : (N, 3) [uT], sensor frame; required. Zero rows mean "no sample" and are skipped.
    tau_mag_s, ..., mag_reject_factor
        See :data:`MAG_PARAMS` (units in the names).
    **six_axis
        The parameters of :func:`imusim.estimators.vqf6d.vqf6d` except ``latency_s``.

    Returns
    -------
    AttitudeEstimate
        ``q_world_sensor`` (N, 4) [w x y z] sensor-to-earth (ENU, magnetic north on y),
        ``heading_meaningful``; yaw, pitch, roll (N,) [rad]; ``info``: ``gyro_bias_rad_s`` (N, 3),
        ``rest`` (N,) bool, ``delta_rad`` (N,) heading offset of the 6-axis frame,
        ``mag_disturbed`` (N,) bool, ``q6d`` (N, 4) the 6-axis attitude.
    """
    return next(
        vqf9d_blocks(
            t_s,
            acc_m_s2,
            gyro_rad_s,
            mag_uT=mag_uT,
            tau_mag_s=tau_mag_s,
            mag_rejection=mag_rejection,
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
            **six_axis,
        )
    )
