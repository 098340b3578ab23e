"""Scoring an attitude estimate against ground truth (docs/conventions.md, "Scoring").

Pure computation: arrays and dataclasses in, a :class:`Score` out; nothing here prints or reads
files.

Metrics
-------
Euler angles (intrinsic Z-X-Y, docs/conventions.md, "Frames and angles"), per angle ``yaw``, ``pitch``, ``roll``:

* error ``d = est - true`` wrapped into (-180, 180] deg by ``atan2(sin d, cos d)``;
* RMSE, max |d|, mean (bias) and standard deviation of ``d`` [deg];
* drift: the least-squares slope of ``d`` against time [deg/s];
* lag: the delay [ms] that maximises the cross-correlation of the estimated and the true angle
  (positive when the estimate trails the truth), refined below one sample by fitting a parabola
  through the peak and its two neighbours; searched within a quarter of the truth's dominant
  period, so a periodic motion cannot alias it, and None (not determinable) when the peak is on
  that bound, weak or not unique.

The Euler rows leave out the samples whose true pitch (Z-X-Y's middle angle) is within
:data:`GIMBAL_LOCK_MARGIN_DEG` of +-90 deg, where yaw and roll lose their meaning; those samples,
their Euler errors and the quaternion errors there are in ``Score.extra["gimbal_lock"]``. An
estimate without quaternion (a per-axis Euler estimator) scored on motion about several axes at
once draws a :class:`PerAxisEulerWarning` (``Score.extra["multi_axis_motion"]``).

Quaternions (BROAD's definitions, Laidig et al. 2021): the error quaternion in the earth frame
``q_e = q_est * conj(q_true)`` (both normalised, ``[w x y z]``) gives

* total error ``2 arccos(min(1, |w_e|))``,
* heading error ``2 arctan(|z_e / w_e|)`` (the rotation about the vertical),
* inclination error ``2 arccos(min(1, sqrt(w_e^2 + z_e^2)))`` (the tilt that remains),

scored as ``sqrt(nanmean(e^2))`` [deg]. An estimator without magnetometer has a free heading: only
its inclination error means something (pass ``heading_free=True``).

Samples scored: truth rows that are finite, inside the truth's ``valid`` mask (BROAD's movement
phase), at least ``settle_s`` after the first sample, and inside ``window_s = (a, b)`` (seconds from
the first sample of the estimate). An angle the estimator does not give is ``None`` in the result
(``null`` in JSON), never NaN.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from imusim.estimators.registry import AttitudeEstimate
from imusim.core.rotations import euler_zxy_from_quat, quat_conjugate, quat_multiply, slerp_quat
from imusim.core.types import GroundTruth

ANGLES = ("yaw", "pitch", "roll")  # column order of every (N, 3) Euler array here


# ---------------------------------------------------------------------------------------------
# Elementary error functions
# ---------------------------------------------------------------------------------------------


def wrap_rad(d: np.ndarray) -> np.ndarray:
    """Wrap angle differences [rad] into (-pi, pi] with ``atan2(sin d, cos d)``; NaN stays NaN."""
    d = np.asarray(d, dtype=np.float64)
    return np.arctan2(np.sin(d), np.cos(d))


def quat_errors_rad(q_est: np.ndarray, q_true: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sample BROAD errors between two attitude series.

    Parameters
    ----------
    q_est, q_true : (N, 4) float
        Quaternions [w x y z], sensor-to-earth; need not be normalised. NaN rows give NaN errors.

    Returns
    -------
    dict with ``total``, ``heading``, ``inclination`` : (N,) float64 [rad], each in [0, pi].
    """
    q_est = np.asarray(q_est, dtype=np.float64)
    q_true = np.asarray(q_true, dtype=np.float64)
    if q_est.shape != q_true.shape or q_est.ndim != 2 or q_est.shape[1] != 4:
        raise ValueError(
            f"q_est and q_true must both have shape (N, 4), got {q_est.shape} and {q_true.shape}"
        )
    with np.errstate(invalid="ignore", divide="ignore"):
        qe = quat_multiply(
            q_est / np.linalg.norm(q_est, axis=1, keepdims=True),
            quat_conjugate(q_true / np.linalg.norm(q_true, axis=1, keepdims=True)),
        )
        w = qe[:, 0]
        z = qe[:, 3]
        total = 2.0 * np.arccos(np.minimum(1.0, np.abs(w)))
        heading = 2.0 * np.arctan(np.abs(z / w))  # |w| = 0 gives arctan(inf) = pi/2 -> pi
        inclination = 2.0 * np.arccos(np.minimum(1.0, np.sqrt(w * w + z * z)))
    return {"total": total, "heading": heading, "inclination": inclination}


def rms(x: np.ndarray) -> float:
    """sqrt(nanmean(x^2)); NaN when no finite element."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if len(x) else math.nan


# ---------------------------------------------------------------------------------------------
# Time alignment
# ---------------------------------------------------------------------------------------------


def truth_on_times(
    truth: GroundTruth, t_s: np.ndarray, *, offset_s: float = 0.0, max_gap_s: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The truth's attitude and ``valid`` mask on other sample times.

    Identical time bases are used as they are. Otherwise the attitude is interpolated with
    :func:`imusim.core.rotations.slerp_quat` (scipy's ``Slerp``) between the two truth rows around
    each time; a time outside the truth's span, next to a missing (NaN) truth row, or between two
    truth rows more than ``max_gap_s`` apart gets a NaN row; a time is valid only if both
    neighbouring truth rows are.

    Parameters
    ----------
    truth : GroundTruth
    t_s : (M,) float
        Times [s] on the samples' clock.
    offset_s : float
        The truth clock's offset: the truth row stamped ``tau`` describes sample time
        ``tau + offset_s`` [s] (a truth recorded on another clock).
    max_gap_s : float or None
        Largest gap between two truth rows to interpolate across [s]; None: any.

    Returns
    -------
    q_true : (M, 4) float64
        [w x y z] sensor-to-world, NaN rows where unknown.
    valid : (M,) bool
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    tt = truth.t_s if offset_s == 0.0 else truth.t_s + offset_s
    qt = truth.q_world_sensor
    tv = np.ones(len(tt), bool) if truth.valid is None else np.asarray(truth.valid, bool)
    if len(tv) != len(tt):
        raise ValueError(f"truth.valid has {len(tv)} rows, truth.t_s has {len(tt)}")
    if len(tt) == len(t_s) and np.array_equal(tt, t_s):
        return qt.copy(), tv.copy()
    finite = np.all(np.isfinite(qt), axis=1)
    q_out = np.full((len(t_s), 4), np.nan)
    v_out = np.zeros(len(t_s), bool)
    if finite.sum() < 2:
        return q_out, v_out
    right = np.searchsorted(tt, t_s, side="left")
    exact = (right < len(tt)) & (tt[np.minimum(right, len(tt) - 1)] == t_s)
    left = np.where(exact, right, right - 1)
    inside = (left >= 0) & (right < len(tt))
    li = np.clip(left, 0, len(tt) - 1)
    ri = np.clip(right, 0, len(tt) - 1)
    ok = inside & finite[li] & finite[ri]
    if max_gap_s is not None:
        ok &= (tt[ri] - tt[li]) <= max_gap_s
    if ok.any():
        idx = np.flatnonzero(finite)
        same = np.flatnonzero(np.diff(tt[idx]) <= 0)
        if len(same):  # scipy's Slerp would say only "Times must be in strictly increasing order"
            j, k = int(idx[same[0]]), int(idx[same[0] + 1])
            how = "repeats" if tt[k] == tt[j] else "goes backwards"
            raise ValueError(
                f"the truth{f' {truth.source}' if truth.source else ''}: its time {how} at row {k} "
                f"(t = {float(tt[k])!r} s); a truth with one row per time is needed to interpolate "
                "it onto the samples' times"
            )
        q_out[ok] = slerp_quat(tt[idx], qt[idx], t_s[ok])
    v_out[ok] = tv[li[ok]] & tv[ri[ok]]
    return q_out, v_out


def truth_for_scoring(
    truth: GroundTruth, t_s: np.ndarray, *, offset_s: float = 0.0, max_gap_s: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The truth prepared for scoring on the times ``t_s``: what :func:`score` and the sweeps
    (:func:`imusim.analysis.studies.sweep.sweep_stream`) share.

    Returns
    -------
    q_true : (M, 4) float64
        :func:`truth_on_times`' attitude, NaN rows where unknown.
    usable : (M,) bool
        Valid and finite truth rows.
    ypr_true : (M, 3) float64
        True yaw, pitch, roll [rad] (intrinsic Z-X-Y), NaN where the truth is not finite.
    """
    q_true, valid = truth_on_times(truth, t_s, offset_s=offset_s, max_gap_s=max_gap_s)
    finite = np.all(np.isfinite(q_true), axis=1)
    ypr_true = np.full((len(q_true), 3), np.nan)
    ypr_true[finite] = euler_zxy_from_quat(q_true[finite])
    return q_true, valid & finite, ypr_true


def scoring_mask(t_s: np.ndarray, usable: np.ndarray, *, window_s=None, settle_s: float = 0.0):
    """The samples scored: ``usable``, at least ``settle_s`` after the first sample and inside
    ``window_s = (a, b)`` [s from the first sample] (None: everywhere)."""
    t_rel = t_s - t_s[0] if len(t_s) else t_s
    m = np.asarray(usable, bool) & (t_rel >= settle_s)
    if window_s is not None:
        m &= (t_rel >= window_s[0]) & (t_rel <= window_s[1])
    return m


# ---------------------------------------------------------------------------------------------
# Lag and drift
# ---------------------------------------------------------------------------------------------

# Lag search: a correlation peak below this (Pearson r of the demeaned angles) is too weak to
# name a delay; and the resampling grid may hold at most this many points per sample.
LAG_MIN_CORRELATION = 0.5
_LAG_GRID_PER_SAMPLE = 8
# The search is bounded by this fraction of the truth's dominant period: on a periodic motion the
# correlation peaks again one period away, so a wider search can land on a whole period instead
# of the delay (1991.9 ms on a 0.5 Hz sine). Within +- a quarter period a sine's correlation has
# one maximum; a delay longer than that is ambiguous on such a motion and is not named.
LAG_PERIOD_FRACTION = 0.25
# Two correlation maxima closer than this (in Pearson r) and not joined by the main lobe cannot
# be told apart (noise moves r by more): the peak is not unique and the lag not determinable.
LAG_PEAK_UNIQUE_R = 0.01


def dominant_period_s(x: np.ndarray, dt: float) -> float:
    """The period [s] of the strongest non-zero frequency of ``x`` (N,), sampled every ``dt`` [s]
    (demeaned, zero where unused), from its periodogram zero-padded to four times its length;
    ``inf`` for fewer than 4 samples or a flat signal. A step or a trend peaks at the lowest
    frequency, so its period is about the record's length (four times it, at worst)."""
    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    if n < 4 or not np.any(x):
        return math.inf
    power = np.abs(np.fft.rfft(x, 4 * n)) ** 2
    k = 1 + int(np.argmax(power[1:]))
    return 4 * n * dt / k


def _close_gaps(t_s: np.ndarray, max_step_s: float):
    """The time axis with every step longer than ``max_step_s`` shortened to it, and a test
    ``inside_gap(grid) -> bool array`` for grid points strictly inside a shortened step (None if
    there is none): a gap then costs a few grid points, not its length in time."""
    steps = np.diff(t_s)
    long = steps > max_step_s
    if not long.any():
        return t_s, None
    axis = np.concatenate([[t_s[0]], t_s[0] + np.cumsum(np.minimum(steps, max_step_s))])
    lo, hi = axis[:-1][long], axis[1:][long]

    def inside_gap(grid):
        k = np.searchsorted(lo, grid, side="right") - 1
        ok = k >= 0
        out = np.zeros(len(grid), bool)
        out[ok] = (grid[ok] > lo[k[ok]]) & (grid[ok] < hi[k[ok]])
        return out

    return axis, inside_gap


def estimate_lag_s(
    t_s: np.ndarray, est: np.ndarray, true: np.ndarray, mask: np.ndarray | None = None, max_lag_s: float = 2.0
) -> float:
    """Delay of ``est`` behind ``true`` [s] by cross-correlation, sub-sample by a parabola.

    Both signals are brought onto a uniform grid (the median step of ``t_s``), their means over the
    used samples removed, and unused samples (outside ``mask`` or non-finite) set to 0 so they do
    not contribute. The result maximises the normalised correlation of ``est(t)`` and
    ``true(t - lag)`` over |lag| <= ``max_lag_s``, at most a third of the record and at most
    :data:`LAG_PERIOD_FRACTION` of the truth's dominant period (:func:`dominant_period_s`), so a
    periodic motion cannot alias the lag to a whole period; it is positive when the estimate
    trails the truth.

    Parameters
    ----------
    t_s : (N,) float           sample times [s], increasing
    est, true : (N,) float     the two signals (any unit; angles should be unwrapped)
    mask : (N,) bool or None   samples to use; None means all finite ones
    max_lag_s : float          largest delay searched [s], > 0

    Returns
    -------
    float
        Lag [s]; NaN (not determinable) when fewer than 3 usable samples, a flat signal, the
        correlation peak on the search bound, weaker than :data:`LAG_MIN_CORRELATION` or not
        unique (another maximum within :data:`LAG_PEAK_UNIQUE_R` of it).
        Gaps in time (steps longer than the search bound) are closed up to the bound and left
        out, so the grid spans the samples, not the time.
    """
    if not max_lag_s > 0:
        raise ValueError(f"max_lag_s must be > 0, got {max_lag_s}")
    t_s = np.asarray(t_s, dtype=np.float64)
    est = np.asarray(est, dtype=np.float64)
    true = np.asarray(true, dtype=np.float64)
    use = np.isfinite(est) & np.isfinite(true)
    if mask is not None:
        use &= np.asarray(mask, bool)
    if use.sum() < 3 or len(t_s) < 3:
        return math.nan
    dt = float(np.median(np.diff(t_s)))
    if not dt > 0:
        return math.nan
    uniform = np.allclose(np.diff(t_s), dt, rtol=1e-3, atol=1e-9)
    if not uniform:  # resample onto a uniform grid
        k_lag = int(round(max_lag_s / dt))
        t_grid_axis, inside_gap = _close_gaps(t_s, (k_lag + 2) * dt)
        span = t_grid_axis[-1] - t_grid_axis[0]
        if span / dt > _LAG_GRID_PER_SAMPLE * len(t_s) + 4 * (k_lag + 2):
            return math.nan  # far more grid than samples: no memory for a meaningless grid
        grid = np.arange(t_grid_axis[0], t_grid_axis[-1] + 0.5 * dt, dt)
        fill_e = np.interp(grid, t_grid_axis[use], est[use])
        fill_t = np.interp(grid, t_grid_axis[use], true[use])
        use_g = np.interp(grid, t_grid_axis, use.astype(float)) > 0.999
        if inside_gap is not None:
            use_g &= ~inside_gap(grid)
        est, true, use = fill_e, fill_t, use_g
    e = np.where(use, est - est[use].mean(), 0.0)
    g = np.where(use, true - true[use].mean(), 0.0)
    if not (np.any(e) and np.any(g)):
        return math.nan
    from scipy.signal import correlate

    n = len(e)
    bound_s = min(max_lag_s, LAG_PERIOD_FRACTION * dominant_period_s(g, dt))
    k_max = max(1, min((n - 1) // 3, int(round(bound_s / dt))))
    # Pearson correlation per lag L over a fixed interior window I = [k_max, n - k_max):
    # r(L) = sum_I e[i] g[i-L] / sqrt(sum_I e[i]^2 * sum_I g[i-L]^2); the fixed window and the
    # normalisation keep the edges of a finite record from pulling the peak.
    e_in = e[k_max : n - k_max]
    xc = correlate(g, e_in, mode="valid", method="fft")  # xc[m] = sum_j g[j+m] e_in[j], L = k_max - m
    g2 = np.concatenate([[0.0], np.cumsum(g * g)])
    m = np.arange(len(xc))
    energy_g = g2[m + len(e_in)] - g2[m]
    with np.errstate(invalid="ignore", divide="ignore"):
        r = xc / np.sqrt(energy_g * float(np.dot(e_in, e_in)))
    r = np.where(np.isfinite(r), r, -np.inf)
    seg = r[::-1]  # seg[i] has lag L = i - k_max
    lags = np.arange(-k_max, k_max + 1)
    i = int(np.argmax(seg))
    if not np.isfinite(seg[i]):
        return math.nan
    if (i == 0 or i == len(seg) - 1) or seg[i] < LAG_MIN_CORRELATION:
        # the peak on the search bound, or weak: no delay to speak of (e.g. the error is a bias
        # or a drift, not a delay) -- not determinable
        return math.nan
    if not _peak_unique(seg, i):
        return math.nan
    frac = 0.0
    if 0 < i < len(seg) - 1 and np.isfinite(seg[i - 1]) and np.isfinite(seg[i + 1]):
        y0, y1, y2 = seg[i - 1], seg[i], seg[i + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0:
            frac = 0.5 * (y0 - y2) / den
    return float((lags[i] + frac) * dt)


def _peak_unique(r: np.ndarray, i: int) -> bool:
    """True when every lag whose correlation comes within :data:`LAG_PEAK_UNIQUE_R` of the peak
    ``r[i]`` lies in the one run of such lags around ``i`` (the main lobe)."""
    near = r >= r[i] - LAG_PEAK_UNIQUE_R
    lo = i
    while lo > 0 and near[lo - 1]:
        lo -= 1
    hi = i
    while hi < len(r) - 1 and near[hi + 1]:
        hi += 1
    return int(near.sum()) == hi - lo + 1


def drift_slope(t_s: np.ndarray, err: np.ndarray) -> float:
    """Least-squares slope of ``err`` against ``t_s`` (err units per s); NaN for < 2 samples."""
    ok = np.isfinite(err) & np.isfinite(t_s)
    if ok.sum() < 2:
        return math.nan
    t = t_s[ok] - t_s[ok].mean()
    den = float(np.dot(t, t))
    return float(np.dot(t, err[ok] - err[ok].mean()) / den) if den > 0 else math.nan


# ---------------------------------------------------------------------------------------------
# Where Euler angles stop meaning something
# ---------------------------------------------------------------------------------------------

# Z-X-Y's middle angle is pitch (docs/conventions.md, "Frames and angles"): at pitch +-90 deg yaw
# and roll turn about the same axis and only their sum (or difference) is defined. Within
# 90 - margin of it, an attitude error e moves yaw and roll by up to e / cos(pitch): 5.8 e at
# 80 deg, 11.5 e at 85 deg, so beyond 80 deg the Euler rows measure the parametrisation more
# than the estimator. Those samples are left out of the Euler rows (the quaternion errors,
# which have no singularity, keep them) and reported beside them.
GIMBAL_LOCK_MARGIN_DEG = 10.0

# A per-axis Euler estimator (outputs angles, no quaternion: it filters each angle with its own
# gyro axis) assumes d(pitch)/dt = gyro_x and d(roll)/dt = gyro_y, true only while one axis
# turns at a time; with rotation about two axes at once the coupling terms (e.g. gyro_z sin(roll)
# in d(pitch)/dt) add an error that is the parametrisation's, not the filter's. "Two axes at
# once": the truth's body rate above MULTI_AXIS_RATE_DEG_S on at least two axes -- 20 deg/s for
# one second is a 20 deg turn, so coupling errors reach degrees, these estimators' own scale
# on single-axis motion -- in at least MULTI_AXIS_FRACTION of the scored samples. The rates are
# taken over MULTI_AXIS_STEP_S so that an optical truth's jitter is not differentiated.
MULTI_AXIS_RATE_DEG_S = 20.0
MULTI_AXIS_FRACTION = 0.10
MULTI_AXIS_STEP_S = 0.05


class PerAxisEulerWarning(UserWarning):
    """A per-axis Euler estimator scored on motion about several axes at once."""


def is_per_axis_euler(spec) -> bool:
    """True for an estimator whose declared outputs (the registry's ``outputs``) are Euler
    angles without a quaternion: it filters each angle on its own."""
    return "quaternion" not in tuple(spec.outputs)


def near_gimbal_lock(ypr_true: np.ndarray, margin_deg: float = GIMBAL_LOCK_MARGIN_DEG) -> np.ndarray:
    """(M,) bool: true pitch (``ypr_true[:, 1]`` [rad]) within ``margin_deg`` of +-90 deg."""
    with np.errstate(invalid="ignore"):
        return np.abs(ypr_true[:, 1]) > np.radians(90.0 - margin_deg)


def body_rates_rad_s(t_s: np.ndarray, q_world_sensor: np.ndarray, step_s: float = MULTI_AXIS_STEP_S):
    """The truth's angular rate in the sensor frame [rad/s], (M, 3), from the rotation between
    each row and the row about ``step_s`` later (the last rows repeat the last rate); NaN where
    either row is not finite. ``t_s`` (M,) [s], increasing."""
    from imusim.core.rotations import rotation_from_quat

    t_s = np.asarray(t_s, dtype=np.float64)
    q = np.asarray(q_world_sensor, dtype=np.float64)
    m = len(t_s)
    out = np.full((m, 3), np.nan)
    if m < 2:
        return out
    dt = float(np.median(np.diff(t_s)))
    k = max(1, int(round(step_s / dt))) if dt > 0 else 1
    if k >= m:
        k = m - 1
    a, b = q[:-k], q[k:]
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    span = t_s[k:] - t_s[:-k]
    ok &= span > 0
    rates = np.full((m - k, 3), np.nan)
    if ok.any():
        rel = rotation_from_quat(a[ok]).inv() * rotation_from_quat(b[ok])  # in the sensor frame
        rates[ok] = rel.as_rotvec() / span[ok, None]
    out[: m - k] = rates
    out[m - k :] = rates[-1]
    return out


def multi_axis_motion(t_s, q_true, mask) -> dict:
    """How much of the scored motion (``mask`` (M,) bool) turns about several sensor axes at once
    (:data:`MULTI_AXIS_RATE_DEG_S`): ``{"fraction", "rate_deg_s", "is_3d"}``."""
    rates = np.degrees(np.abs(body_rates_rad_s(t_s, q_true)))
    with np.errstate(invalid="ignore"):
        several = (rates > MULTI_AXIS_RATE_DEG_S).sum(axis=1) >= 2
    n = int(np.count_nonzero(mask))
    frac = float(np.count_nonzero(several & mask)) / n if n else 0.0
    return {"fraction": frac, "rate_deg_s": MULTI_AXIS_RATE_DEG_S, "is_3d": frac >= MULTI_AXIS_FRACTION}


def per_axis_motion_message(name: str, motion: dict) -> str:
    """The warning for a per-axis Euler estimator ``name`` on 3-D motion (:func:`multi_axis_motion`)."""
    return (
        f"{name} filters each Euler angle on its own (no quaternion), but the truth turns about "
        f"several axes at once ({100 * motion['fraction']:.0f}% of the scored samples with two "
        f"body rates above {motion['rate_deg_s']:g} deg/s): its errors include the axes' coupling, "
        "not only the filter's; an estimator with a quaternion output suits this motion "
        "(see 'imu-testbench estimators')"
    )


# ---------------------------------------------------------------------------------------------
# The score
# ---------------------------------------------------------------------------------------------


def _none_if_nan(x):
    if x is None:
        return None
    x = float(x)
    return None if not math.isfinite(x) else x


@dataclass
class Score:
    """Everything :func:`score` measures; ``to_dict()`` gives plain JSON-ready values.

    Attributes
    ----------
    n_samples : int
        Samples scored (after mask, settling and window).
    rmse_deg, max_abs_deg, mean_deg, std_deg : dict {"yaw", "pitch", "roll": float or None}
        Wrapped Euler-angle errors [deg].
    inclination_rmse_deg, heading_rmse_deg, total_rmse_deg : float or None
        BROAD's quaternion errors [deg].
    lag_ms : float or None
        Lag [ms] of the dominant angle (``lag_angle``: the estimated angle whose truth varies
        most), positive when the estimate trails.
    lag_ms_by_angle : dict
        Lag [ms] per estimated angle.
    drift_deg_s : dict
        Slope of each angle's wrapped error over time [deg/s].
    window_s : [a, b] or None, settle_s : float
        The scoring window [s from the first sample] and the settling time left out [s].
    time_offset : dict or None
        The truth's time offset estimated from the gyro, with its uncertainty and how much of
        the error it explains (:func:`imusim.analysis.scoring.time_offset.alignment_report`); set
        by :func:`imusim.analysis.scoring.evaluate.evaluate`, which has the gyro; None here.
    extra : dict
        ``truth_alignment`` (an interpolated truth), ``gimbal_lock`` (the samples the Euler
        rows leave out near pitch +-90 deg, with their Euler and quaternion RMSE [deg]),
        ``multi_axis_motion`` (a per-axis Euler estimate on motion about several axes), where
        they apply.
    """

    n_samples: int
    rmse_deg: dict
    max_abs_deg: dict
    mean_deg: dict
    std_deg: dict
    inclination_rmse_deg: float | None
    heading_rmse_deg: float | None
    total_rmse_deg: float | None
    lag_ms: float | None
    lag_angle: str | None
    lag_ms_by_angle: dict
    drift_deg_s: dict
    window_s: list | None = None
    settle_s: float = 0.0
    extra: dict = field(default_factory=dict)
    time_offset: dict | None = None

    def to_dict(self) -> dict:
        """Plain dict (floats, None, lists); NaN never appears."""

        def clean(v):
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            if isinstance(v, (float, np.floating)):
                return _none_if_nan(v)
            if isinstance(v, np.integer):
                return int(v)
            return v

        return clean(asdict(self))


def estimated_angles(estimate: AttitudeEstimate) -> tuple[str, ...]:
    """The Euler angles an estimate gives: all three with a quaternion, else its non-None ones."""
    if estimate.q_world_sensor is not None:
        return ANGLES
    return tuple(a for a in ANGLES if getattr(estimate, f"{a}_rad") is not None)


def score(
    estimate: AttitudeEstimate,
    truth: GroundTruth,
    *,
    window_s: tuple[float, float] | None = None,
    settle_s: float = 0.0,
    heading_free: bool = False,
    max_lag_s: float = 2.0,
    truth_offset_s: float = 0.0,
    max_truth_gap_s: float | None = None,
) -> Score:
    """Score an estimate against the truth.

    Parameters
    ----------
    estimate : AttitudeEstimate
        Euler angles and/or quaternion on ``estimate.t_s`` (N,) [s].
    truth : GroundTruth
        On the same clock; interpolated onto ``estimate.t_s`` if the times differ.
    window_s : (a, b) or None
        Score only ``a <= t - t[0] <= b`` [s], ``t[0]`` the estimate's first time; None: all.
    settle_s : float
        Leave out the first ``settle_s`` seconds (``t - t[0] < settle_s``), >= 0.
    heading_free : bool
        The estimator has no heading reference (6-axis): yaw and heading metrics become None
        (total too, as it contains the heading). The commands decide it by one rule,
        :func:`imusim.analysis.scoring.broad.scores_heading`.
    max_lag_s : float
        Largest delay searched by the lag estimate [s] (a quarter of the truth's dominant
        period bounds it too: :func:`estimate_lag_s`).
    truth_offset_s, max_truth_gap_s : float
        A truth on another clock or rate (:func:`truth_on_times`); when the truth is interpolated,
        ``Score.extra["truth_alignment"]`` reports how.

    Returns
    -------
    Score
    """
    window = check_scoring_args(window_s, settle_s)
    t = np.asarray(estimate.t_s, dtype=np.float64)
    n = len(t)
    q_true, usable, ypr_true = truth_for_scoring(truth, t, offset_s=truth_offset_s, max_gap_s=max_truth_gap_s)
    mask = scoring_mask(t, usable, window_s=window, settle_s=settle_s)
    extra = {}
    if truth_offset_s != 0.0 or not (len(truth.t_s) == n and np.array_equal(truth.t_s, t)):
        gaps = np.diff(truth.t_s)
        extra["truth_alignment"] = {
            "interpolated": True,
            "method": "slerp",
            "offset_s": float(truth_offset_s),
            "max_gap_s": max_truth_gap_s,
            "largest_truth_gap_s": float(gaps.max()) if len(gaps) else None,
            "samples_without_truth": int(n - usable.sum()),
        }

    angles = _scored_angles(estimate, heading_free)
    ypr_est = estimate.ypr()
    near_lock = mask & near_gimbal_lock(ypr_true)
    euler_mask = mask & ~near_lock  # the Euler rows' samples

    rmse, mx, mean, std, drift, lag = ({a_: None for a_ in ANGLES} for _ in range(6))
    for j, name in enumerate(ANGLES):
        if name not in angles:
            continue
        d, d_deg = _angle_errors(ypr_est, ypr_true, euler_mask, j)
        if len(d_deg):
            rmse[name] = _rmse_deg(d_deg)
            mx[name] = float(np.max(np.abs(d_deg)))
            mean[name] = float(np.mean(d_deg))
            std[name] = float(np.std(d_deg))
        drift[name] = _none_if_nan(drift_slope(t[euler_mask], np.degrees(d)))
        # unwrap both angles over the finite samples before correlating (yaw crosses +-180)
        lag[name] = _none_if_nan(
            1e3
            * estimate_lag_s(
                t, _unwrap_nan(ypr_est[:, j]), _unwrap_nan(ypr_true[:, j]), euler_mask, max_lag_s
            )
        )

    # dominant angle: the estimated one whose truth varies most over the scored samples
    lag_angle = None
    best = -1.0
    for j, name in enumerate(ANGLES):
        if name in angles and lag[name] is not None:
            s = float(np.nanstd(_unwrap_nan(ypr_true[:, j])[euler_mask])) if euler_mask.any() else 0.0
            if s > best:
                best, lag_angle = s, name

    has_tilt = "pitch" in angles and "roll" in angles
    has_all = has_tilt and "yaw" in angles
    inc = head = tot = None
    errs = None
    if has_tilt and n:
        errs = quat_errors_rad(estimate.quaternion(), q_true)
        inc = _quat_rmse_deg(errs, "inclination", mask)
        if has_all:
            head = _quat_rmse_deg(errs, "heading", mask)
            tot = _quat_rmse_deg(errs, "total", mask)
    if near_lock.any():
        extra["gimbal_lock"] = _near_lock_report(angles, ypr_est, ypr_true, near_lock, errs, has_all)
    if estimate.q_world_sensor is None and n:
        motion = multi_axis_motion(t, q_true, mask)
        if motion["is_3d"]:
            import warnings

            extra["multi_axis_motion"] = motion
            what = "the estimator"
            warnings.warn(PerAxisEulerWarning(per_axis_motion_message(what, motion)), stacklevel=2)
    return Score(
        n_samples=int(mask.sum()),
        rmse_deg=rmse,
        max_abs_deg=mx,
        mean_deg=mean,
        std_deg=std,
        inclination_rmse_deg=inc,
        heading_rmse_deg=head,
        total_rmse_deg=tot,
        lag_ms=None if lag_angle is None else lag[lag_angle],
        lag_angle=lag_angle,
        lag_ms_by_angle=lag,
        drift_deg_s=drift,
        window_s=None if window is None else list(window),
        settle_s=float(settle_s),
        extra=extra,
    )


def check_scoring_args(window_s, settle_s: float):
    """:func:`score`'s checks of ``settle_s`` and ``window_s``; the window as floats (or None)."""
    if settle_s < 0 or not math.isfinite(settle_s):
        raise ValueError(f"settle_s must be finite and >= 0, got {settle_s}")
    if window_s is None:
        return None
    a, b = (float(window_s[0]), float(window_s[1]))
    if not (math.isfinite(a) and math.isfinite(b) and a < b):
        raise ValueError(f"window_s must be (a, b) with a < b, got {window_s}")
    return a, b


def _scored_angles(estimate: AttitudeEstimate, heading_free: bool) -> tuple[str, ...]:
    angles = estimated_angles(estimate)
    return tuple(x for x in angles if x != "yaw") if heading_free else angles


def _near_lock_report(angles, ypr_est, ypr_true, near_lock, errs, has_all: bool) -> dict:
    """What the Euler rows leave out near gimbal lock: the samples, their Euler RMSE and, beside
    it, the quaternion errors there [deg]."""
    euler = {}
    for j, name in enumerate(ANGLES):
        if name in angles:
            _, d_deg = _angle_errors(ypr_est, ypr_true, near_lock, j)
            euler[name] = _rmse_deg(d_deg) if len(d_deg) else None
    quat = {f"{k}_rmse_deg": None for k in ("inclination", "heading", "total")}
    if errs is not None:
        for k in ("inclination", "heading", "total") if has_all else ("inclination",):
            quat[f"{k}_rmse_deg"] = _quat_rmse_deg(errs, k, near_lock)
    return {
        "margin_deg": GIMBAL_LOCK_MARGIN_DEG,
        "samples": int(near_lock.sum()),
        "euler_rmse_deg": euler,
        **quat,
    }


def _angle_errors(ypr_est, ypr_true, mask, j: int):
    """Wrapped error of Euler angle ``j`` over the masked samples: (d [rad], its finite part
    [deg])."""
    d = wrap_rad(ypr_est[mask, j] - ypr_true[mask, j])
    return d, np.degrees(d[np.isfinite(d)])


def _rmse_deg(d_deg) -> float | None:
    return _none_if_nan(np.sqrt(np.mean(d_deg**2)))


def _quat_rmse_deg(errs: dict, kind: str, mask) -> float | None:
    return _none_if_nan(np.degrees(rms(errs[kind][mask])))


def heading_free_rmse_deg(estimate: AttitudeEstimate, q_true, ypr_true, mask) -> dict:
    """Only the tilt RMSEs [deg] of :func:`score` with ``heading_free=True`` (``rmse_deg`` of
    pitch and roll, ``inclination_rmse_deg``; None where :func:`score` gives None), for a truth
    already prepared on ``estimate.t_s`` (:func:`truth_for_scoring`, :func:`scoring_mask`).
    Same expressions as :func:`score`: equal numbers, without the lag, drift and other statistics.
    """
    angles = _scored_angles(estimate, True)
    ypr_est = estimate.ypr()
    out = {"pitch": None, "roll": None, "inclination": None}
    euler_mask = mask & ~near_gimbal_lock(ypr_true)
    for j, name in enumerate(ANGLES):
        if name in angles and name in out:
            _, d_deg = _angle_errors(ypr_est, ypr_true, euler_mask, j)
            if len(d_deg):
                out[name] = _rmse_deg(d_deg)
    if "pitch" in angles and "roll" in angles and len(estimate.t_s):
        out["inclination"] = _quat_rmse_deg(
            quat_errors_rad(estimate.quaternion(), q_true), "inclination", mask
        )
    return out


def _unwrap_nan(x: np.ndarray) -> np.ndarray:
    """np.unwrap over the finite elements, NaN elsewhere."""
    out = np.full(len(x), np.nan)
    ok = np.isfinite(x)
    if ok.any():
        out[ok] = np.unwrap(x[ok])
    return out


def broad_rmse_deg(
    q_est: np.ndarray, q_true: np.ndarray, valid: np.ndarray | None = None, *, errs: dict | None = None
) -> dict:
    """BROAD's three RMSE [deg] over the valid samples (NaN truth rows skipped).

    Parameters
    ----------
    q_est, q_true : (N, 4) float    [w x y z] sensor-to-earth
    valid : (N,) bool or None       samples to score (the movement mask); None: all
    errs : dict or None             ``quat_errors_rad(q_est, q_true)`` if already computed

    Returns
    -------
    dict ``total_rmse_deg``, ``heading_rmse_deg``, ``inclination_rmse_deg`` (float or None) and
    ``n_samples`` (int).
    """
    if errs is None:
        errs = quat_errors_rad(q_est, q_true)
    m = np.all(np.isfinite(np.asarray(q_true, dtype=np.float64)), axis=1)
    if valid is not None:
        valid = np.asarray(valid, bool)
        if valid.shape != m.shape:
            raise ValueError(f"valid must have shape {m.shape}, got {valid.shape}")
        m &= valid
    out = {
        f"{k}_rmse_deg": _none_if_nan(np.degrees(rms(errs[k][m])))
        for k in ("total", "heading", "inclination")
    }
    out["n_samples"] = int(m.sum())
    return out
