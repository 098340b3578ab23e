"""The compiled grid kernel: every (gyro_var, acc_var) pair of a Kalman sweep in one pass.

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
"""

from __future__ import annotations

from collections.abc import Callable

import numba as nb
import numpy as np

from imusim.analysis.studies.sweep.grid import AXIS_CHANNEL, CONSISTENCY_METRICS, KALMAN_METRICS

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
        from imusim.analysis.scoring.consistency import chi2_band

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
