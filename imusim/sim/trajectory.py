"""Smooth reference trajectories: minimum-jerk moves between keyframes and a figure-eight.

A minimum-jerk move from ``x0`` to ``x1`` over ``T`` seconds follows
``x(t) = x0 + (x1 - x0) s(tau)``, ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``, ``tau = t / T``, which has
zero velocity and acceleration at both ends (Flash and Hogan 1985, the profile of a hand-guided
motion). Between keyframes the value moves along this profile; before the first keyframe and
after the last it holds.

Everything here is vectorised over time: the simulator evaluates a whole chunk of physics steps
(or controller ticks) in one call.
"""

from __future__ import annotations

import numpy as np


def min_jerk_unit(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk profile on the unit interval.

    Parameters
    ----------
    tau : (N,) float
        Normalised time; clipped to [0, 1].

    Returns
    -------
    s, ds, dds : (N,) float
        Position in [0, 1] and its first and second derivatives with respect to ``tau``.
    """
    u = np.clip(tau, 0.0, 1.0)
    u2 = u * u
    s = u2 * u * (10.0 - 15.0 * u + 6.0 * u2)
    ds = 30.0 * u2 * (1.0 - u) ** 2
    dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return s, ds, dds


def min_jerk_keyframes(
    t_s: np.ndarray, key_t_s: np.ndarray, key_x: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate a piecewise minimum-jerk path through keyframes.

    Parameters
    ----------
    t_s : (N,) float
        Query times [s].
    key_t_s : (K,) float
        Keyframe times [s], strictly increasing.
    key_x : (K, D) float
        Keyframe values (any unit u).

    Returns
    -------
    x, v, a : (N, D) float
        Value [u], rate [u/s] and second derivative [u/s^2] at ``t_s``.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    key_t_s = np.asarray(key_t_s, dtype=np.float64)
    key_x = np.asarray(key_x, dtype=np.float64)
    if key_x.ndim != 2 or len(key_x) != len(key_t_s) or len(key_t_s) == 0:
        raise ValueError("key_x must have shape (K, D) with K = len(key_t_s) >= 1")
    if np.any(np.diff(key_t_s) <= 0):
        raise ValueError("key_t_s must be strictly increasing")
    n, d = len(t_s), key_x.shape[1]
    x = np.empty((n, d))
    v = np.zeros((n, d))
    a = np.zeros((n, d))
    if len(key_t_s) == 1:
        x[:] = key_x[0]
        return x, v, a
    # segment k runs from key k to key k+1; before the first key: hold key 0 (segment 0, tau 0)
    k = np.clip(np.searchsorted(key_t_s, t_s, side="right") - 1, 0, len(key_t_s) - 2)
    t0, t1 = key_t_s[k], key_t_s[k + 1]
    dur = t1 - t0
    s, ds, dds = min_jerk_unit((t_s - t0) / dur)
    dx = key_x[k + 1] - key_x[k]
    x[:] = key_x[k] + dx * s[:, None]
    v[:] = dx * (ds / dur)[:, None]
    a[:] = dx * (dds / dur**2)[:, None]
    return x, v, a


def _ramp_integral(u: np.ndarray) -> np.ndarray:
    """Integral from 0 to u of the minimum-jerk profile s (u clipped to [0, 1])."""
    u = np.clip(u, 0.0, 1.0)
    return u**4 * (2.5 - 3.0 * u + u * u)


def smooth_phase(
    t_s: np.ndarray, t_start_s: float, t_end_s: float, rate_rad_s: float, ramp_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A phase angle whose rate rises smoothly from 0, holds ``rate_rad_s`` and falls back to 0.

    The rate follows a minimum-jerk ramp up over ``ramp_s`` after ``t_start_s`` and down over the
    last ``ramp_s`` before ``t_end_s``; outside [t_start_s, t_end_s] the phase holds.

    Returns
    -------
    phi, dphi, ddphi : (N,) float
        Phase [rad], rate [rad/s], acceleration [rad/s^2].
    """
    if ramp_s <= 0 or 2 * ramp_s > t_end_s - t_start_s:
        raise ValueError("ramp_s must be in (0, (t_end_s - t_start_s) / 2]")
    t = np.asarray(t_s, dtype=np.float64)
    u_in = (t - t_start_s) / ramp_s
    u_out = (t - (t_end_s - ramp_s)) / ramp_s
    s_in, ds_in, _ = min_jerk_unit(u_in)
    s_out, ds_out, _ = min_jerk_unit(u_out)
    rate_shape = s_in - s_out
    dphi = rate_rad_s * rate_shape
    ddphi = rate_rad_s * (ds_in - ds_out) / ramp_s
    tc = np.clip(t, t_start_s, t_end_s)
    phi = rate_rad_s * (
        ramp_s * _ramp_integral(u_in)
        + np.clip(tc - t_start_s - ramp_s, 0, None)
        - ramp_s * _ramp_integral(u_out)
    )
    return phi, dphi, ddphi


def figure8(
    t_s: np.ndarray, t_start_s: float, t_end_s: float, center_m, half_size_m, period_s: float, ramp_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A horizontal figure-eight (Lissajous 1:2) at constant height.

    ``x = cx + ax sin(phi)``, ``y = cy + ay sin(2 phi)``, (ax, ay) = ``half_size_m``: two lobes
    along x, one on each side of the centre. The phase runs at ``2 pi / period_s`` with a smooth
    start and stop (:func:`smooth_phase`), so position, velocity and acceleration are continuous.

    Returns
    -------
    pos_m, vel_m_s, acc_m_s2 : (N, 3) float
        Reference in the world frame (ENU).
    """
    phi, dphi, ddphi = smooth_phase(t_s, t_start_s, t_end_s, 2 * np.pi / period_s, ramp_s)
    ax, ay = float(half_size_m[0]), float(half_size_m[1])
    c = np.asarray(center_m, dtype=np.float64)
    n = len(phi)
    pos = np.tile(c, (n, 1))
    vel = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    pos[:, 0] += ax * np.sin(phi)
    pos[:, 1] += ay * np.sin(2 * phi)
    vel[:, 0] = ax * np.cos(phi) * dphi
    vel[:, 1] = 2 * ay * np.cos(2 * phi) * dphi
    acc[:, 0] = ax * (np.cos(phi) * ddphi - np.sin(phi) * dphi**2)
    acc[:, 1] = 2 * ay * (np.cos(2 * phi) * ddphi - 2 * np.sin(2 * phi) * dphi**2)
    return pos, vel, acc
