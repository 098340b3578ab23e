"""Parameter sweeps of an estimator, and the 1-D Kalman filter's theoretical optimum.

Pure computation: arrays in, arrays and dicts out; nothing here prints, plots or writes files
(:mod:`imusim.cli.sweep` does, with :mod:`imusim.lab.report` for the heatmap).

Grid axes
---------
``name=lo:hi:n:log`` (or ``:lin``): ``n`` values from ``lo`` to ``hi`` inclusive, log- or
linearly spaced (:func:`parse_grid`). A sweep has one or two axes; every combination is run.

The vectorised Kalman sweep
---------------------------
For ``kalman`` and ``kalman_lab`` over ``gyro_var`` x ``acc_var`` the whole grid goes through
:func:`imusim.estimators.kalman.kalman1d_grid` (compiled, parallel over the pairs), per axis: pitch
(gyro_x, accelerometer pitch) and roll (gyro_y, accelerometer roll). Metrics per pair:

* ``pitch_rmse``, ``roll_rmse`` [deg] against the truth, ``tilt_rmse = sqrt((p^2 + r^2) / 2)``;
  ``*_max`` and ``*_mean`` [deg] too;
* ``pitch_nll``, ``roll_nll``, ``tilt_nll``: the mean negative log-likelihood of the filter's
  innovations, ``0.5 * mean(log(2 pi S[k]) + y[k]^2 / S[k])`` [nats per sample], with
  ``y = z - x_pred`` and ``S = P_pred + acc_var``. It needs no truth, so it also works on real
  recordings; minimising it is the maximum-likelihood estimate of the two variances.

Why two kinds of metric: with the default start ``P0 = acc_var`` the filter is exactly invariant
under ``(gyro_var, acc_var) -> (c gyro_var, c acc_var)`` (the Riccati recursion scales by c, the
gain ``K`` does not change), so its *output*, and every error against the truth, depends on the
ratio ``gyro_var / acc_var`` alone: an RMSE sweep has a valley along a line of constant ratio and
cannot tell the two variances apart. The innovation likelihood sees the predicted innovation
variance ``S``, which scales with c, and so pins both.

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
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numba as nb
import numpy as np

from imusim.core.errors import UserError
from imusim.analysis.scoring import scoring_mask  # the samples a sweep scores: those score() scores

SCALES = ("log", "lin")
VARIANCE_ESTIMATORS = ("kalman", "kalman_lab")
AXIS_CHANNEL = {"pitch": 0, "roll": 1}  # gyro_x drives pitch, gyro_y drives roll
ACC_ANGLE_AXIS = {"pitch": 1, "roll": 0}  # the accelerometer axis whose noise moves the angle
LAB_SETTINGS = ((1.0, 1.0), (0.1, 1.0), (1.0, 0.1), (0.01, 1.0))  # the lab's (gyro_var, acc_var)
KALMAN_METRICS = tuple(
    f"{a}_{s}"
    for a in ("pitch", "roll", "tilt")
    for s in ("rmse", "max", "mean", "nll")
    if not (a == "tilt" and s in ("max", "mean"))
)
GENERIC_METRICS = ("pitch_rmse", "roll_rmse", "tilt_rmse", "inclination_rmse")
# the consistency of a Kalman-type filter (imusim.analysis.consistency): mean NEES / NIS, the
# fraction of samples in the per-sample 95 % band, and |log10(mean / dof)| (0 when consistent)
CONSISTENCY_METRICS = ("nees", "nees_hits", "nees_misfit", "nis", "nis_hits", "nis_misfit")
METRIC_UNITS = {
    "rmse": "deg",
    "max": "deg",
    "mean": "deg",
    "nll": "nats/sample",
    "nees": "1",
    "nis": "1",
    "hits": "1",
    "misfit": "decades",
}


# ---------------------------------------------------------------------------------------------
# Grid axes
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GridAxis:
    """One swept parameter: ``n`` values from ``lo`` to ``hi``, log- or linearly spaced."""

    name: str
    lo: float
    hi: float
    n: int
    scale: str = "log"

    def values(self) -> np.ndarray:
        """(n,) float64 grid values."""
        if self.scale == "log":
            return np.logspace(math.log10(self.lo), math.log10(self.hi), self.n)
        return np.linspace(self.lo, self.hi, self.n)

    def spec(self) -> str:
        return f"{self.name}={self.lo:g}:{self.hi:g}:{self.n}:{self.scale}"


def parse_grid(text: str) -> GridAxis:
    """``'name=lo:hi:n:log'`` (scale ``log`` or ``lin``, default ``log``) -> :class:`GridAxis`.

    Raises
    ------
    UserError
        Naming what is wrong: the form, a non-number, n < 1, lo > hi, a log axis not > 0.
    """
    name, sep, rest = text.partition("=")
    name = name.strip()
    parts = rest.split(":")
    form = "--grid NAME=LO:HI:N:log|lin"
    if not sep or not name or len(parts) not in (3, 4):
        raise UserError(f"{form} expected, got {text!r}")
    scale = parts[3].strip().lower() if len(parts) == 4 else "log"
    if scale not in SCALES:
        raise UserError(f"grid '{name}': scale must be log or lin, got {parts[3]!r}")
    try:
        lo, hi = float(parts[0]), float(parts[1])
        n = int(parts[2])
    except ValueError:
        raise UserError(
            f"grid '{name}': LO and HI must be numbers and N a whole number, got {rest!r}"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise UserError(f"grid '{name}': need finite LO <= HI, got {lo:g}:{hi:g}")
    if n < 1 or (n == 1 and lo != hi):
        raise UserError(f"grid '{name}': N must be >= 1 (1 only when LO == HI), got {n}")
    if scale == "log" and lo <= 0:
        raise UserError(f"grid '{name}': a log axis needs LO > 0, got {lo:g}")
    return GridAxis(name, lo, hi, n, scale)


# ---------------------------------------------------------------------------------------------
# Kalman theory
# ---------------------------------------------------------------------------------------------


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


_NOT_WHITE = (
    "bias",
    "bias_sigma",
    "bias_random_walk",
    "bias_instability",
    "scale_factor",
    "misalignment",
    "bandwidth_hz",
    "noise_bandwidth_hz",
    "counts_min",
)
_CLOCK_EFFECTS = (
    "clock_error_ppm",
    "clock_error_ppm_sigma",
    "random_phase",
    "delay_spread_s",
    "stall_rate",
    "stall_mean_s",
    "min_gap_s",
    "drop_line_rate",
    "corrupt_line_rate",
    "host_delay",
)


def white_noise_only(profile, keep: tuple[str, ...] = ()):
    """A copy of ``profile`` with every effect off but the white noise (and the integer counts of
    the file format): the case :func:`theoretical_optimum` is exact for.

    ``keep`` names effects to leave on, as ``"gyroscope.bias"`` or ``"accelerometer.scale_factor"``
    (to see what each one does to the best point).
    """
    effects = [f"{table}.{key}" for table in ("accelerometer", "gyroscope") for key in _NOT_WHITE]
    effects += ["gyroscope.g_sensitivity"] + [f"clock.{k}" for k in _CLOCK_EFFECTS]
    from dataclasses import replace

    out = profile.switch_off(*[e for e in effects if e not in keep])
    return replace(
        out,
        name=f"{profile.name}-white" + "".join(f"+{k}" for k in keep),
        description=f"{profile.name} with every effect off except white noise"
        + (f" and {', '.join(keep)}" if keep else ""),
    )


# ---------------------------------------------------------------------------------------------
# The vectorised Kalman sweep
# ---------------------------------------------------------------------------------------------

_NLL_LANES = 16  # pairs side by side per prange iteration (as estimators._linear_kernels)


@nb.njit(cache=True, parallel=True)
def _innovation_nll_axes(dt_s, u_dt, z, x0, gyro_var, acc_var, P0, mask, want, truth, truth_mask, band):
    """Mean innovation negative log-likelihood per axis and pair, (A, G) (same arithmetic as
    kalman), for A axes sharing the time steps, the variances and P0: ``u_dt``, ``z`` (A, N),
    ``x0`` (A,); and, with ``want``, the consistency of each pair (4, G): mean NIS, NIS hit rate
    (over ``mask`` after the first sample), mean NEES against ``truth`` (A, N) and NEES hit
    rate (over ``truth_mask``), each the sum over the A axes (A dof), ``band`` = (NIS lo, hi,
    NEES lo, hi) the per-sample 95 % band.

    The variance recursion (P, S = P + R, K) does not depend on the data, so it and log(S) are
    computed once for all axes. _NLL_LANES pairs run side by side (their serial chains overlap;
    the filter step vectorises), each with exactly the arithmetic of one pair and one axis at a
    time: bit-identical results.
    """
    A = u_dt.shape[0]
    G = len(gyro_var)
    n = len(dt_s)
    out = np.empty((A, G))
    cons = np.full((4, G), np.nan)
    log2pi = np.log(2.0 * np.pi)
    c = 0
    c_nees = 0
    for k in range(1, n):
        if mask[k]:
            c += 1
    for k in range(n):
        if truth_mask[k]:
            c_nees += 1
    L = min(_NLL_LANES, max(G, 1))  # (fewer pairs: no spare lanes)
    q0 = 5 + 3 * A  # consistency rows: nis sum, nis hits, nees sum, nees hits
    for b in nb.prange((G + L - 1) // L):
        # rows: 0 P, 1 gyro_var, 2 acc_var, 3 S, 4 K; per axis a: 5+3a x, 6+3a sum, 7+3a y^2/S
        st = np.zeros((q0 + 4, L))
        for j in range(L):
            g = min(b * L + j, G - 1)  # a last, partial block repeats its last pair
            st[0, j] = P0[g]
            st[1, j] = gyro_var[g]
            st[2, j] = acc_var[g]
            for a in range(A):
                st[5 + 3 * a, j] = x0[a]
        for k in range(n):
            dtk = dt_s[k]
            for j in range(L):
                R = st[2, j]
                P = st[0, j] + st[1, j] * dtk
                S = P + R
                K = P / S
                st[3, j] = S
                st[4, j] = K
                st[0, j] = (1.0 - K) * (1.0 - K) * P + K * K * R
            for a in range(A):
                uk = u_dt[a, k]
                zk = z[a, k]
                r = 5 + 3 * a
                for j in range(L):
                    xp = st[r, j] + uk
                    y = zk - xp
                    st[r + 2, j] = y * y / st[3, j]
                    st[r, j] = xp + st[4, j] * y
            if mask[k] and k > 0:
                for j in range(L):
                    lg = np.log(st[3, j])
                    for a in range(A):
                        st[6 + 3 * a, j] += log2pi + lg + st[7 + 3 * a, j]
                if want:
                    for j in range(L):
                        nis = 0.0
                        for a in range(A):
                            nis += st[7 + 3 * a, j]
                        st[q0, j] += nis
                        if band[0] <= nis <= band[1]:
                            st[q0 + 1, j] += 1.0
            if want and truth_mask[k]:
                for j in range(L):
                    nees = 0.0
                    for a in range(A):
                        e = st[5 + 3 * a, j] - truth[a, k]
                        nees += e * e / st[0, j]
                    st[q0 + 2, j] += nees
                    if band[2] <= nees <= band[3]:
                        st[q0 + 3, j] += 1.0
        for j in range(min(L, G - b * L)):
            for a in range(A):
                out[a, b * L + j] = 0.5 * st[6 + 3 * a, j] / c if c > 0 else np.nan
            if want and c > 0:
                cons[0, b * L + j] = st[q0, j] / c
                cons[1, b * L + j] = st[q0 + 1, j] / c
            if want and c_nees > 0:
                cons[2, b * L + j] = st[q0 + 2, j] / c_nees
                cons[3, b * L + j] = st[q0 + 3, j] / c_nees
    return out, cons


def kalman_grid_metrics(
    t_s,
    acc_m_s2,
    gyro_rad_s,
    gyro_vars,
    acc_vars,
    *,
    truth_ypr_rad=None,
    mask=None,
    x0=None,
    P0=None,
    chunk: int = 256,
    progress: Callable[[int], None] | None = None,
    consistency: bool = False,
) -> dict:
    """Every :data:`KALMAN_METRICS` entry for G (gyro_var, acc_var) pairs.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    gyro_vars, acc_vars : (G,) [rad^2/s], [rad^2]
    truth_ypr_rad : (N, 3) [rad] or None
        True yaw, pitch, roll; None: only the ``*_nll`` metrics (no truth needed).
    mask : (N,) bool or None
        Scored samples (None: all).
    x0 : float [rad] or None; P0 : float [rad^2] or None
        As the ``kalman`` estimator (None: first accelerometer angle; each pair's acc_var).
    chunk : int
        Pairs per kernel call (the progress callback gets the pairs done after each).
    consistency : bool
        Also :data:`CONSISTENCY_METRICS` (pitch and roll together: 2 dof; NEES NaN without
        truth).

    Returns
    -------
    dict name -> (G,) float64: ``*_rmse``, ``*_max``, ``*_mean`` [deg] (NaN without truth),
    ``*_nll`` [nats/sample] (and the consistency metrics).
    """
    from imusim.estimators._util import time_steps_s
    from imusim.estimators.kalman import kalman1d_grid
    from imusim.estimators.tilt import tilt_from_acc

    t = np.asarray(t_s, dtype=np.float64)
    q_all = np.asarray(gyro_vars, dtype=np.float64)
    r_all = np.asarray(acc_vars, dtype=np.float64)
    G = len(q_all)
    n = len(t)
    m = np.ones(n, bool) if mask is None else np.asarray(mask, bool)
    pitch_z, roll_z = tilt_from_acc(np.asarray(acc_m_s2, dtype=np.float64))
    zs = {"pitch": np.ascontiguousarray(pitch_z), "roll": np.ascontiguousarray(roll_z)}
    dt = time_steps_s(t)
    us = {
        axis: np.ascontiguousarray(gyro_rad_s[:, ch], dtype=np.float64) for axis, ch in AXIS_CHANNEL.items()
    }
    u_dt = np.stack([us[axis] * dt for axis in AXIS_CHANNEL])
    z_axes = np.stack([zs[axis] for axis in AXIS_CHANNEL])
    starts = np.array([float(zs[axis][0]) if x0 is None else float(x0) for axis in AXIS_CHANNEL])
    out = {k: np.full(G, np.nan) for k in KALMAN_METRICS + (CONSISTENCY_METRICS if consistency else ())}
    if truth_ypr_rad is not None:
        truth_axes = np.ascontiguousarray(
            np.stack([truth_ypr_rad[:, 1 + (axis == "roll")] for axis in AXIS_CHANNEL])
        )
        truth_mask = m & np.all(np.isfinite(truth_axes), axis=0)
    else:
        truth_axes = np.zeros((len(AXIS_CHANNEL), n))
        truth_mask = np.zeros(n, bool)
    band = np.zeros(4)
    if consistency:
        from imusim.analysis.consistency import chi2_band

        band[:2] = chi2_band(len(AXIS_CHANNEL))  # NIS: pitch and roll innovations
        band[2:] = chi2_band(len(AXIS_CHANNEL))  # NEES: pitch and roll errors
    done = 0
    for lo in range(0, G, max(1, chunk)):
        sl = slice(lo, min(G, lo + chunk))
        q, r = q_all[sl], r_all[sl]
        p0 = r.copy() if P0 is None else np.full(len(r), float(P0))
        for axis in AXIS_CHANNEL:
            if truth_ypr_rad is not None:
                st = kalman1d_grid(
                    t,
                    us[axis],
                    zs[axis],
                    q,
                    r,
                    x0=x0,
                    P0=p0,
                    truth_rad=truth_ypr_rad[:, 1 + (axis == "roll")],
                    mask=m,
                )
                out[f"{axis}_rmse"][sl] = np.degrees(st[:, 0])
                out[f"{axis}_max"][sl] = np.degrees(st[:, 1])
                out[f"{axis}_mean"][sl] = np.degrees(st[:, 2])
        # both axes in one call: they share the variance recursion and its log(S)
        nll, cons = _innovation_nll_axes(
            dt, u_dt, z_axes, starts, q, r, p0, m, consistency, truth_axes, truth_mask, band
        )
        for i, axis in enumerate(AXIS_CHANNEL):
            out[f"{axis}_nll"][sl] = nll[i]
        if consistency:
            for i, key in enumerate(("nis", "nis_hits", "nees", "nees_hits")):
                out[key][sl] = cons[i]
        done = sl.stop
        if progress is not None:
            progress(done)
    out["tilt_rmse"] = np.sqrt(0.5 * (out["pitch_rmse"] ** 2 + out["roll_rmse"] ** 2))
    out["tilt_nll"] = 0.5 * (out["pitch_nll"] + out["roll_nll"])
    if consistency:
        _misfits(out, len(AXIS_CHANNEL))
    return out


def _misfits(out: dict, dof: int) -> None:
    """``nees_misfit``, ``nis_misfit`` = |log10(mean / dof)| from ``nees``, ``nis``."""
    for key in ("nees", "nis"):
        with np.errstate(divide="ignore", invalid="ignore"):
            out[f"{key}_misfit"] = np.abs(np.log10(out[key] / dof))


def generic_grid_metrics(
    spec,
    stream,
    truth,
    points: list[dict],
    fixed: dict,
    *,
    window_s=None,
    settle_s: float = 0.0,
    progress=None,
    consistency: str | None = None,
) -> dict:
    """:data:`GENERIC_METRICS` for any estimator, one run per point (a loop, not vectorised).

    The numbers of :func:`imusim.analysis.scoring.score` (``heading_free=True``), with the truth brought
    onto the estimates' times once (again only if an estimate comes on other times) and only the
    RMSEs computed. ``consistency``: also :data:`CONSISTENCY_METRICS` over the same samples
    (the first one left out of NIS): ``"required"`` (a UserError for an estimator without
    diagnostics) or ``"if_any"`` (NaN for one without).
    """
    from imusim.analysis import scoring
    from imusim.analysis import consistency as cs
    from imusim.analysis.evaluate import run_estimator

    prepared = None  # (times, q_true, ypr_true, mask) of the last estimate's times
    out = {
        k: np.full(len(points), np.nan)
        for k in GENERIC_METRICS + (CONSISTENCY_METRICS if consistency else ())
    }
    for i, pt in enumerate(points):
        try:
            est = run_estimator(spec, stream, {**fixed, **pt})
        except UserError as exc:
            raise UserError(f"{exc} (grid point {pt})") from None
        window = scoring.check_scoring_args(window_s, settle_s)  # as score(): ValueError
        t_est = np.asarray(est.t_s, dtype=np.float64)
        if prepared is None or not np.array_equal(t_est, prepared[0]):
            q_true, usable, ypr_true = scoring.truth_for_scoring(truth, t_est)
            prepared = (
                t_est,
                q_true,
                ypr_true,
                scoring.scoring_mask(t_est, usable, window_s=window, settle_s=settle_s),
            )
        _, q_true, ypr_true, mask = prepared
        sc = scoring.heading_free_rmse_deg(est, q_true, ypr_true, mask)
        p, r = sc["pitch"], sc["roll"]
        out["pitch_rmse"][i] = np.nan if p is None else p
        out["roll_rmse"][i] = np.nan if r is None else r
        out["inclination_rmse"][i] = np.nan if sc["inclination"] is None else sc["inclination"]
        if consistency and (cs.has_diagnostics(est) or consistency == "required"):
            if not cs.has_diagnostics(est):
                raise UserError(
                    f"estimator '{spec.name}' gives no covariance: no NEES/NIS "
                    f"metrics (Kalman-type estimators have them)"
                )
            nees, d_dof = cs.nees_samples(est, q_true, ypr_true)
            nis, m_dof = cs.nis_samples(est)
            nis_mask = mask.copy()
            nis_mask[:1] = False  # the first innovation compares the start with itself
            for key, vals_, dof, mk in (("nees", nees, d_dof, mask), ("nis", nis, m_dof, nis_mask)):
                st = cs.chi_square_stat(vals_[mk], dof)
                if st is not None:
                    out[key][i], out[f"{key}_hits"][i] = st.mean, st.hit_rate
                    out[f"{key}_misfit"][i] = abs(math.log10(st.mean / dof)) if st.mean > 0 else math.inf
        if progress is not None:
            progress(i + 1)
    out["tilt_rmse"] = np.sqrt(0.5 * (out["pitch_rmse"] ** 2 + out["roll_rmse"] ** 2))
    return out


@dataclass
class SweepResult:
    """A finished sweep.

    Attributes
    ----------
    estimator : str
    axes : list[GridAxis]           one or two
    metric : str                     the metric the best point minimises
    values : dict name -> (n1[, n2]) arrays of every metric (mean over runs)
    std : dict or None               the same shapes: standard deviation over Monte Carlo runs
    runs : int
    fixed : dict                     the other estimator parameters
    """

    estimator: str
    axes: list
    metric: str
    values: dict
    std: dict | None = None
    runs: int = 1
    fixed: dict | None = None

    def best(self) -> dict:
        """The grid point with the smallest finite ``metric``: ``{axis: value, ..., metric: v}``."""
        v = np.asarray(self.values[self.metric], dtype=np.float64)
        if not np.any(np.isfinite(v)):
            raise UserError(f"metric '{self.metric}' is not finite anywhere on the grid (is a truth needed?)")
        idx = np.unravel_index(int(np.nanargmin(v)), v.shape)
        out = {ax.name: float(ax.values()[i]) for ax, i in zip(self.axes, idx)}
        out["index"] = [int(i) for i in idx]
        out[self.metric] = float(v[idx])
        for k, arr in self.values.items():
            if k != self.metric and np.isfinite(arr[idx]):
                out[k] = float(arr[idx])
        return out

    def rows(self):
        """Yield one tuple per grid point: axis values then every metric (sorted names)."""
        names = sorted(self.values)
        grids = np.meshgrid(*[a.values() for a in self.axes], indexing="ij")
        flat = [g.ravel() for g in grids]
        cols = [self.values[k].ravel() for k in names]
        if self.std is not None:
            cols += [self.std[k].ravel() for k in names]
        for i in range(flat[0].size):
            yield tuple(f[i] for f in flat) + tuple(c[i] for c in cols)

    def column_names(self, units: dict) -> list[str]:
        """CSV header matching :meth:`rows`: ``gyro_var_rad2_s``, ..., ``pitch_rmse_deg``, ..."""

        def unit_tag(u: str) -> str:
            return "" if u == "1" else u.replace("^", "").replace("/", "_").replace(" ", "")

        head = [
            f"{a.name}_{unit_tag(units[a.name])}" if units.get(a.name) not in (None, "", "-") else a.name
            for a in self.axes
        ]
        met = [
            f"{k}_{unit_tag(METRIC_UNITS.get(k.rsplit('_', 1)[-1], ''))}".rstrip("_")
            for k in sorted(self.values)
        ]
        if self.std is not None:
            met += [f"{m}_std" for m in met]
        return head + met


def is_variance_grid(estimator: str, axes: list) -> bool:
    """True when the sweep can use the vectorised kernel: a Kalman filter over its variances."""
    names = sorted(a.name for a in axes)
    return estimator in VARIANCE_ESTIMATORS and names == ["acc_var", "gyro_var"]


def sweep_stream(
    spec,
    stream,
    truth,
    axes: list,
    *,
    metric: str,
    fixed: dict | None = None,
    window_s=None,
    settle_s: float = 0.0,
    progress=None,
    consistency: bool | None = None,
) -> dict:
    """All metrics over the grid for one stream: dict name -> array of the grid's shape.

    ``truth`` may be None for the ``*_nll`` metrics of the Kalman sweep. ``consistency``: also
    the :data:`CONSISTENCY_METRICS` (None: when ``metric`` is one of them; True: whenever the
    estimator has diagnostics).
    """
    fixed = dict(fixed or {})
    want = metric in CONSISTENCY_METRICS if consistency is None else bool(consistency)
    shape = tuple(a.n for a in axes)
    grids = np.meshgrid(*[a.values() for a in axes], indexing="ij")
    t = stream.t_s
    ypr, mask = _truth_and_mask(stream, truth, window_s=window_s, settle_s=settle_s)
    if is_variance_grid(spec.name, axes):
        by_name = {a.name: g.ravel() for a, g in zip(axes, grids)}
        x0, P0 = _kalman_start(spec, fixed)
        vals = kalman_grid_metrics(
            t,
            stream.acc_m_s2,
            stream.gyro_rad_s,
            by_name["gyro_var"],
            by_name["acc_var"],
            truth_ypr_rad=ypr,
            mask=mask,
            x0=x0,
            P0=P0,
            progress=progress,
            consistency=want,
        )
    else:
        if truth is None:
            raise UserError(f"sweeping '{spec.name}' needs a ground truth")
        points = [{a.name: float(g.ravel()[i]) for a, g in zip(axes, grids)} for i in range(grids[0].size)]
        mode = None if not want else ("required" if metric in CONSISTENCY_METRICS else "if_any")
        vals = generic_grid_metrics(
            spec,
            stream,
            truth,
            points,
            fixed,
            window_s=window_s,
            settle_s=settle_s,
            progress=progress,
            consistency=mode,
        )
    _check_metric(metric, vals, spec)
    # metrics that need a truth are NaN everywhere without one: leave them out
    return {k: v.reshape(shape) for k, v in vals.items() if k == metric or np.any(np.isfinite(v))}


def _truth_and_mask(stream, truth, *, window_s=None, settle_s: float = 0.0):
    """(true yaw/pitch/roll [rad] on the stream's times or None without a truth, scored samples);
    UserError when no sample is left."""
    from imusim.analysis.scoring import truth_for_scoring

    t = stream.t_s
    if truth is not None:
        _, valid, ypr = truth_for_scoring(truth, t)
    else:
        ypr, valid = None, np.ones(len(t), bool)
    mask = scoring_mask(t, valid, window_s=window_s, settle_s=settle_s)
    if not mask.any():
        raise UserError("no sample left to score (check --window and --settle)")
    return ypr, mask


def _kalman_start(spec, fixed: dict):
    """(x0, P0) of :func:`kalman_grid_metrics` for the estimator's fixed parameters."""
    if spec.name == "kalman_lab":
        return (
            float(fixed.get("est_angle0", spec.defaults()["est_angle0"])),
            float(fixed.get("est_var0", spec.defaults()["est_var0"])),
        )
    return fixed.get("x0"), fixed.get("P0")


def _check_metric(metric: str, vals: dict, spec) -> None:
    if metric not in vals:
        raise UserError(
            f"metric '{metric}' is not computed for '{spec.name}'; choose one of {', '.join(sorted(vals))}"
        )


def lab_settings_metrics(
    result: SweepResult, stream, truth, spec, *, window_s=None, settle_s: float = 0.0
) -> list[dict]:
    """The sweep's metrics at the lab's four settings (computed exactly, not read off the grid):
    one :func:`kalman_grid_metrics` call for the four pairs (each pair's numbers are those of a
    call with that pair alone)."""
    if spec.name not in VARIANCE_ESTIMATORS:  # not a variance sweep: one grid point per setting
        out = []
        for qi, ri in LAB_SETTINGS:
            ax = [GridAxis("gyro_var", qi, qi, 1, "lin"), GridAxis("acc_var", ri, ri, 1, "lin")]
            vals = sweep_stream(
                spec,
                stream,
                truth,
                ax,
                metric=result.metric,
                fixed=result.fixed,
                window_s=window_s,
                settle_s=settle_s,
            )
            out.append(
                {
                    "gyro_var": float(qi),
                    "acc_var": float(ri),
                    **{k: float(v.ravel()[0]) for k, v in vals.items() if np.isfinite(v.ravel()[0])},
                }
            )
        return out
    fixed = dict(result.fixed or {})
    ypr, mask = _truth_and_mask(stream, truth, window_s=window_s, settle_s=settle_s)
    x0, P0 = _kalman_start(spec, fixed)
    q = np.array([qi for qi, _ in LAB_SETTINGS], dtype=np.float64)
    r = np.array([ri for _, ri in LAB_SETTINGS], dtype=np.float64)
    vals = kalman_grid_metrics(
        stream.t_s,
        stream.acc_m_s2,
        stream.gyro_rad_s,
        q,
        r,
        truth_ypr_rad=ypr,
        mask=mask,
        x0=x0,
        P0=P0,
        consistency=result.metric in CONSISTENCY_METRICS,
    )
    _check_metric(result.metric, vals, spec)
    return [
        {
            "gyro_var": float(qi),
            "acc_var": float(ri),
            **{k: float(v[i]) for k, v in vals.items() if np.isfinite(v[i])},
        }
        for i, (qi, ri) in enumerate(LAB_SETTINGS)
    ]


# ---------------------------------------------------------------------------------------------
# Valleys: the best ratio and the range within 5 % of the minimum
# ---------------------------------------------------------------------------------------------

VALLEY_TOLERANCE = 0.05  # a point is "in the valley" when its metric is within 5 % of the minimum
SHARP_FACTOR = 3.0  # a run's minimum is "sharp" when its 5 % range is this many times narrower
_RATIO_RTOL = 1e-9  # grid points whose ratios agree this closely share one valley abscissa


def valley_metric(metric: str) -> bool:
    """True for a metric a valley is read on: a positive error (RMSE, max), not a likelihood or
    a signed mean."""
    return metric.endswith("_rmse") or metric.endswith("_max")


@dataclass(frozen=True)
class MinimumRange:
    """The minimum of a metric along one abscissa (a parameter or a ratio of two).

    Attributes
    ----------
    best, lo, hi : float      the abscissa of the minimum and the ends of the contiguous range
                              whose metric is within ``tolerance`` of the minimum
    best_value : float        the minimum
    tolerance : float
    best_on_edge : bool       the minimum is at the smallest or largest abscissa reached
    range_on_edge : bool      the range reaches an end (it is then a bound, not a range)
    width_decades : float     log10(hi / lo) (positive abscissas), else hi - lo
    n_points : int            grid points within the tolerance
    """

    best: float
    lo: float
    hi: float
    best_value: float
    tolerance: float
    best_on_edge: bool
    range_on_edge: bool
    width_decades: float
    n_points: int

    def to_dict(self) -> dict:
        return asdict(self)


def floor_curve(x, values) -> tuple[np.ndarray, np.ndarray]:
    """The lowest finite value at each distinct abscissa: (sorted abscissas (M,), floor (M,)).

    Abscissas that agree to a relative 1e-9 count as one (the ratios of a log grid scaled in
    both variances agree to rounding)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    v = np.asarray(values, dtype=np.float64).ravel()
    ok = np.isfinite(x) & np.isfinite(v)
    if not ok.any():
        return np.zeros(0), np.zeros(0)
    x, v = x[ok], v[ok]
    order = np.argsort(x, kind="stable")
    x, v = x[order], v[order]
    new = np.ones(len(x), bool)
    new[1:] = np.abs(np.diff(x)) > _RATIO_RTOL * np.maximum(np.abs(x[1:]), 1e-300)
    starts = np.flatnonzero(new)
    return x[starts], np.minimum.reduceat(v, starts)


def valley_abscissa(result: SweepResult) -> np.ndarray | None:
    """The ratio of every grid point (the grid's shape) when :func:`valley` reads the sweep as a
    valley, else None."""
    from imusim import estimators

    names = [a.name for a in result.axes]
    grids = np.meshgrid(*[a.values() for a in result.axes], indexing="ij")
    try:
        spec = estimators.get(result.estimator)
    except KeyError:
        return None
    pnames = {p.name for p in spec.params}
    fixed = {**spec.defaults(), **(result.fixed or {})}
    if len(names) == 2 and all(n.endswith("_var") for n in names):
        num = "gyro_var" if "gyro_var" in names else names[0]
        den = names[1] if names[0] == num else names[0]
        return grids[names.index(num)] / grids[names.index(den)]
    if len(names) == 1 and names[0] in ("gyro_var", "acc_var") and {"gyro_var", "acc_var"} <= pnames:
        other = "acc_var" if names[0] == "gyro_var" else "gyro_var"
        if fixed.get(other) is None or not float(fixed[other]) > 0:
            return None
        g = grids[0] if names[0] == "gyro_var" else float(fixed[other])
        a = grids[0] if names[0] == "acc_var" else float(fixed[other])
        return g / a
    return None


def minimum_range(x, values, *, tolerance: float = VALLEY_TOLERANCE) -> MinimumRange | None:
    """:class:`MinimumRange` of ``values`` over the abscissas ``x`` (any order, repeats allowed:
    the smallest value at each abscissa counts, as the floor of a valley seen from its side).

    None when no value is finite.
    """
    xs, floor = floor_curve(x, values)
    if len(xs) == 0:
        return None
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v) & np.isfinite(np.asarray(x, dtype=np.float64).ravel())]
    i = int(np.argmin(floor))
    fmin = float(floor[i])
    limit = fmin + tolerance * abs(fmin)
    a = i
    while a > 0 and floor[a - 1] <= limit:
        a -= 1
    b = i
    while b < len(xs) - 1 and floor[b + 1] <= limit:
        b += 1
    lo, hi = float(xs[a]), float(xs[b])
    width = math.log10(hi / lo) if lo > 0 and hi > 0 else hi - lo
    return MinimumRange(
        best=float(xs[i]),
        lo=lo,
        hi=hi,
        best_value=fmin,
        tolerance=tolerance,
        best_on_edge=len(xs) > 1 and i in (0, len(xs) - 1),
        range_on_edge=len(xs) > 1 and (a == 0 or b == len(xs) - 1),
        width_decades=float(width),
        n_points=int(np.count_nonzero(v <= limit)),
    )


@dataclass(frozen=True)
class Valley:
    """A sweep read as a valley: the best ratio ``numerator / denominator`` and its range.

    Attributes
    ----------
    numerator, denominator : str     parameter names (gyro_var / acc_var for the Kalman filters)
    unit : str                       of the ratio
    ratio : MinimumRange             over the ratio
    tau_s, tau_lo_s, tau_hi_s : float or None
        The 1-D Kalman filter's steady-state time constant ``dt (1 - K) / K`` at the best ratio
        and at the ends of the range (exact for kalman and kalman_lab; for the multi-state
        filters the time constant their angle part would have alone). The range's ends swap:
        a larger ratio is a shorter tau.
    dt_s : float or None             the sample period used for tau
    """

    numerator: str
    denominator: str
    unit: str
    ratio: MinimumRange
    tau_s: float | None = None
    tau_lo_s: float | None = None
    tau_hi_s: float | None = None
    dt_s: float | None = None

    def to_dict(self) -> dict:
        return {
            "numerator": self.numerator,
            "denominator": self.denominator,
            "unit": self.unit,
            **{f"ratio_{k}": v for k, v in self.ratio.to_dict().items()},
            "tau_s": self.tau_s,
            "tau_lo_s": self.tau_lo_s,
            "tau_hi_s": self.tau_hi_s,
            "dt_s": self.dt_s,
        }


def _tau_s(ratio_per_s: float, dt_s: float) -> float:
    return float(steady_state(ratio_per_s, 1.0, dt_s)["tau_s"])


def valley(
    result: SweepResult, *, dt_s: float | None = None, values: dict | None = None, units: dict | None = None
) -> Valley | None:
    """The sweep as a valley over ``gyro_var / acc_var`` (or the ratio of two swept
    variances), or None when the sweep is not one (other parameters, a likelihood metric).

    A 2-D grid over two variances: every point's ratio, the floor of the metric at each ratio.
    A 1-D sweep of ``gyro_var`` or ``acc_var`` of a filter that has both: the ratio with the
    other one's fixed (or default) value. ``values``: the metric grids to read (default: the
    result's means, e.g. one run's grids instead).
    """
    from imusim import estimators

    if not valley_metric(result.metric):
        return None
    vals = np.asarray((values or result.values)[result.metric], dtype=np.float64)
    ratio = valley_abscissa(result)
    if ratio is None:
        return None
    names = [a.name for a in result.axes]
    if len(names) == 2:
        num = "gyro_var" if "gyro_var" in names else names[0]
        den = names[1] if names[0] == num else names[0]
    else:
        num, den = "gyro_var", "acc_var"
    spec = estimators.get(result.estimator)
    mr = minimum_range(ratio, vals)
    if mr is None:
        return None
    u = units or {p.name: p.unit for p in spec.params}
    unit = (
        "1/s"
        if (num, den) == ("gyro_var", "acc_var") and u.get(num) == "rad^2/s" and u.get(den) == "rad^2"
        else f"({u.get(num, '-')})/({u.get(den, '-')})"
    )
    out = Valley(numerator=num, denominator=den, unit=unit, ratio=mr, dt_s=dt_s)
    if dt_s and unit == "1/s" and mr.best > 0:
        from dataclasses import replace

        out = replace(
            out,
            tau_s=_tau_s(mr.best, dt_s),
            tau_lo_s=_tau_s(mr.hi, dt_s),
            tau_hi_s=_tau_s(mr.lo, dt_s) if mr.lo > 0 else math.inf,
        )
    return out


def best_on_edge(result: SweepResult) -> list[str]:
    """Names of the axes on whose first or last value the best point lies (axes of one value
    excepted): a minimum there may lie outside the grid."""
    idx = result.best()["index"]
    return [a.name for a, i in zip(result.axes, idx) if a.n > 1 and i in (0, a.n - 1)]


@dataclass(frozen=True)
class RunSpread:
    """How the best point moves from run to run (``sweep --runs``).

    Attributes
    ----------
    abscissa : str                     what is minimised over: the ratio or the swept parameter
    per_run : list of MinimumRange     one per run, in the order of the seeds
    mean : MinimumRange                of the mean curve
    best_log10_std : float or None     standard deviation of log10(per-run best) [decades]
    sharp_runs : list of int           runs whose 5 % range is SHARP_FACTOR times narrower than
                                       the mean curve's (a lucky minimum)
    """

    abscissa: str
    per_run: list
    mean: MinimumRange
    best_log10_std: float | None
    sharp_runs: list

    def to_dict(self) -> dict:
        return {
            "abscissa": self.abscissa,
            "per_run": [m.to_dict() for m in self.per_run],
            "mean": self.mean.to_dict(),
            "best_log10_std": self.best_log10_std,
            "sharp_runs": list(self.sharp_runs),
            "sharp_factor": SHARP_FACTOR,
        }


def run_spread(result: SweepResult, per_run: list[dict], *, dt_s: float | None = None) -> RunSpread | None:
    """:class:`RunSpread` of a Monte Carlo sweep from each run's metric grids.

    The abscissa: the valley's ratio (:func:`valley`), else the single swept parameter of a 1-D
    sweep; None for a 2-D sweep that is not a valley.
    """
    mean_valley = valley(result, dt_s=dt_s)
    if mean_valley is not None:
        per = [valley(result, dt_s=dt_s, values=r).ratio for r in per_run]
        mean = mean_valley.ratio
        name = f"{mean_valley.numerator}/{mean_valley.denominator}"
    elif len(result.axes) == 1:
        x = result.axes[0].values()
        per = [minimum_range(x, r[result.metric]) for r in per_run]
        mean = minimum_range(x, result.values[result.metric])
        name = result.axes[0].name
    else:
        return None
    if mean is None or any(p is None for p in per):
        return None
    bests = np.array([p.best for p in per])
    spread = float(np.std(np.log10(bests), ddof=1)) if len(per) > 1 and np.all(bests > 0) else None
    sharp = [i for i, p in enumerate(per) if p.width_decades * SHARP_FACTOR < mean.width_decades]
    return RunSpread(abscissa=name, per_run=per, mean=mean, best_log10_std=spread, sharp_runs=sharp)


def _sharp_line(mr: MinimumRange) -> list[str]:
    if mr.n_points > 1 or mr.best_on_edge:
        return []
    return [
        f"WARNING: a sharp minimum (one grid point within {100 * mr.tolerance:.0f} %): errors "
        "may cancel there by luck (a bias against a scale error); check it with --runs on a "
        "profile that draws them per run (bias_sigma), and tune on the mean"
    ]


def valley_lines(
    v: Valley | None,
    spread: RunSpread | None,
    edge: list[str],
    curve: MinimumRange | None = None,
    axis: str | None = None,
) -> list[str]:
    """Text lines of the valley (or of a 1-D ``curve``'s minimum over ``axis``), the edge flag
    and the run spread (for the ``sweep`` command)."""
    out = []
    if curve is not None and v is None:
        out.append(
            f"minimum: best {axis} = {curve.best:.4g}, within "
            f"{100 * curve.tolerance:.0f} % of the minimum ({curve.best_value:.4g}) for "
            f"{curve.lo:.4g} .. {curve.hi:.4g} ({curve.n_points} grid points)"
        )
        out += _sharp_line(curve)
    if v is not None:
        r = v.ratio
        line = (
            f"valley: best {v.numerator}/{v.denominator} = {r.best:.4g} {v.unit}, within "
            f"{100 * r.tolerance:.0f} % of the minimum ({r.best_value:.4g}) for "
            f"{r.lo:.4g} .. {r.hi:.4g} {v.unit} ({r.n_points} grid points)"
        )
        if v.tau_s is not None:
            line += f"; time constant tau = {v.tau_s:.4g} s ({v.tau_lo_s:.4g} .. {v.tau_hi_s:.4g} s)"
        out.append(line)
        out += _sharp_line(r)
        if r.best_on_edge:
            out.append(
                "WARNING: the best ratio is at the edge of the ratios the grid reaches: "
                "the minimum may lie outside it; widen the grid"
            )
        elif r.range_on_edge:
            out.append("note: the 5 % range reaches the edge of the grid's ratios: that end is a bound")
    if edge and v is None:
        out.append(
            f"WARNING: the best point is on the grid's edge ({', '.join(edge)}): the "
            "minimum may lie outside the grid"
        )
    if spread is not None:
        bests = ", ".join(f"{p.best:.3g}" for p in spread.per_run)
        line = f"runs: best {spread.abscissa} per run {bests}"
        if spread.best_log10_std is not None:
            line += f" (spread {spread.best_log10_std:.2f} decades)"
        out.append(line)
        for i in spread.sharp_runs:
            p = spread.per_run[i]
            out.append(
                f"WARNING: run {i}'s minimum ({p.best_value:.4g} at {p.best:.3g}) is much "
                f"sharper than the mean curve's ({p.width_decades:.2f} against "
                f"{spread.mean.width_decades:.2f} decades within 5 %): a minimum one run "
                "finds by luck; tune on the mean"
            )
    return out


@dataclass(frozen=True)
class SweepSummary:
    """What a sweep says beyond its best point: the valley, the edge flag, the spread over
    runs and the multi-state filters' Q/R theory (:func:`summarise_sweep`)."""

    valley: Valley | None
    best_on_edge: list
    spread: RunSpread | None
    theory_qr: dict | None
    curve: MinimumRange | None = None  # a 1-D sweep that is not a valley: its minimum
    axis: str | None = None

    def to_dict(self) -> dict:
        return {
            "valley": None if self.valley is None else self.valley.to_dict(),
            "minimum": None if self.curve is None else self.curve.to_dict(),
            "best_on_edge": list(self.best_on_edge),
            "runs_spread": None if self.spread is None else self.spread.to_dict(),
            "theory_qr": self.theory_qr,
        }

    def lines(self) -> list[str]:
        out = valley_lines(self.valley, self.spread, self.best_on_edge, self.curve, self.axis)
        if self.theory_qr is not None:
            p = self.theory_qr["params"]
            u = self.theory_qr["units"]
            out.append(
                f"theory ({self.theory_qr['estimator']}, {self.theory_qr['discretisation']}): "
                + ", ".join(f"{k} = {v:.4g} {u[k]}" for k, v in p.items())
            )
        return out


def summarise_sweep(
    result: SweepResult, *, dt_s: float | None, per_run: list | None = None, profile=None
) -> SweepSummary:
    """:class:`SweepSummary` of a finished sweep; ``per_run``: each run's metric grids (Monte
    Carlo); ``profile``: the sensor profile for the kalman2 / mekf theory (None: none)."""
    from imusim.analysis.kalman_theory import recommend

    theory = None
    if profile is not None and result.estimator in ("kalman2", "mekf"):
        theory = recommend(profile, result.estimator).to_dict()
    spread = run_spread(result, per_run, dt_s=dt_s) if per_run and len(per_run) > 1 else None
    v = valley(result, dt_s=dt_s)
    curve = None
    if v is None and len(result.axes) == 1 and valley_metric(result.metric):
        curve = minimum_range(result.axes[0].values(), result.values[result.metric])
    return SweepSummary(
        valley=v,
        best_on_edge=best_on_edge(result),
        spread=spread,
        theory_qr=theory,
        curve=curve,
        axis=result.axes[0].name if len(result.axes) == 1 else None,
    )
