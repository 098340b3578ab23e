"""Gyro integration: relative angles from the angular rate, with bias removal (the lab's method).

Math. Each axis is integrated on its own, as the course does (exact for a rotation about one
fixed sensor axis, an approximation otherwise): pitch from gyro_x, roll from gyro_y, yaw from
gyro_z, all starting at 0 (relative angles).

* ``rule='rectangle'`` (the course): ``theta[k] = theta[k-1] + w[k] * dt[k]`` with ``dt[0] = 0``,
  i.e. ``cumsum(w * dt)``; the rate of the *current* sample times the step that ended at it.
* ``rule='trapezoid'``: ``theta[k] = theta[k-1] + (w[k] + w[k-1]) / 2 * dt[k]``.

Bias removal, ``w <- w - b(t)`` before integration:

* ``'none'``;
* ``'segment'``: b = mean of the rate over the still segment(s) ``bias_segment_s``;
* ``'constant'``: b = ``bias_rad_s``, three numbers, e.g. the mean of a separate static recording;
* ``'linear'``: the lab's linear bias model (its equation 4), ``b(t) = a + b1 * t`` per axis,
  fitted by least squares (``numpy.polyfit``, degree 1) on the samples inside ``bias_segment_s``.
  With one still segment the slope is the drift seen within it; give two still segments (start and
  end of the recording) to pin the drift across the motion.

``bias_segment_s`` is ``[start, end]`` or a list of such pairs, in seconds from the first timestamp;
time in the linear model is also measured from the first timestamp. The bias is fitted on the
whole record before the first block of :func:`gyro` (its block form), which then continues the integral
from each block's last angles (and rate, for the trapezoid): the one-run numbers bit for bit.

Source: the SDU course's IMU exercise (K. Jensen); the numerical rules are standard (rectangle =
forward-Euler sum, trapezoid rule).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._util import as_float_array, check_choice, check_vector3, time_step_blocks_s
from .registry import AttitudeEstimate, Param, estimator, validate_inputs

RULES = ("rectangle", "trapezoid")
BIAS_MODES = ("none", "segment", "constant", "linear")


def segment_mask(t_rel_s: np.ndarray, bias_segment_s) -> np.ndarray:
    """(N,) bool: samples with ``start <= t_rel_s <= end`` for any ``[start, end]`` pair given."""
    seg = as_float_array("bias_segment_s", bias_segment_s)
    if seg.shape == (2,):
        seg = seg[None, :]
    if seg.ndim != 2 or seg.shape[1] != 2 or not np.all(np.isfinite(seg)) or np.any(seg[:, 1] < seg[:, 0]):
        raise ValueError(
            f"bias_segment_s must be [start, end] or a list of such pairs (s, end >= start), "
            f"got {bias_segment_s!r}"
        )
    mask = np.zeros(len(t_rel_s), dtype=bool)
    for start, end in seg:
        mask |= (t_rel_s >= start) & (t_rel_s <= end)
    if mask.sum() < 2:
        raise ValueError(f"bias_segment_s {bias_segment_s!r} holds fewer than 2 samples")
    return mask


@dataclass(frozen=True)
class GyroBias:
    """The bias to subtract, ``b(t) = offset_rad_s + slope_rad_s2 * t_rel`` per axis.

    Attributes
    ----------
    offset_rad_s : (3,) float64 [rad/s]
    slope_rad_s2 : (3,) float64 [rad/s^2] or None (a constant bias)
    info : dict
        Its description for the estimate's ``info['bias']``.
    """

    offset_rad_s: np.ndarray
    slope_rad_s2: np.ndarray | None
    info: dict

    def at(self, t_rel_s: np.ndarray) -> np.ndarray:
        """(n, 3) bias [rad/s] at the times ``t_rel_s`` (n,) [s] from the first timestamp."""
        if self.slope_rad_s2 is None:
            return np.broadcast_to(self.offset_rad_s, (len(t_rel_s), 3))
        return self.offset_rad_s + np.outer(t_rel_s, self.slope_rad_s2)


def gyro_bias(t_s, gyro_rad_s, bias, bias_segment_s, bias_rad_s) -> GyroBias:
    """The bias model of ``bias`` (see the module docstring), fitted on the whole record."""
    check_choice("bias", bias, BIAS_MODES)
    if bias == "none":
        return GyroBias(np.zeros(3), None, {"mode": "none"})
    if bias == "constant":
        if bias_rad_s is None:
            raise ValueError("bias_rad_s must be given (3 numbers, rad/s) when bias='constant'")
        b = check_vector3("bias_rad_s", bias_rad_s)
        return GyroBias(b, None, {"mode": "constant", "bias_rad_s": b})
    if bias_segment_s is None:
        raise ValueError(f"bias_segment_s must be given ([start, end] s) when bias='{bias}'")
    t_rel = t_s - t_s[0]
    mask = segment_mask(t_rel, bias_segment_s)
    if bias == "segment":
        b = gyro_rad_s[mask].mean(axis=0)
        return GyroBias(b, None, {"mode": "segment", "bias_rad_s": b})
    slope, offset = np.polyfit(t_rel[mask], gyro_rad_s[mask], 1)  # each (3,)
    return GyroBias(offset, slope, {"mode": "linear", "offset_rad_s": offset, "slope_rad_s2": slope})


def integrate_rate(rate: np.ndarray, dt_s: np.ndarray, rule: str = "rectangle", *, before=None) -> np.ndarray:
    """Cumulative integral of ``rate`` (N, ...) over the steps ``dt_s`` (N,), ``dt_s[0] = 0``.

    ``before``: ``(angle, rate)`` of the row before a block (its last integral and rate, each of
    a row's shape), so that a block continues the integral exactly (``dt_s[0]`` then the step
    from that row); None: the start, at 0.
    """
    check_choice("rule", rule, RULES)
    dt = dt_s.reshape((-1,) + (1,) * (rate.ndim - 1))
    if rule == "rectangle":
        inc = rate * dt
    else:
        inc = np.zeros_like(rate)
        inc[1:] = 0.5 * (rate[1:] + rate[:-1]) * dt[1:]
        if before is not None:
            inc[0] = 0.5 * (rate[0] + before[1]) * dt[0]
    if before is not None:
        inc[0] = before[0] + inc[0]  # (the sum in the one-run order: angle[k-1] + inc[k])
    return np.cumsum(inc, axis=0)


@estimator(
    "gyro",
    "Per-axis gyro integration (rectangle as the course, or trapezoid) with bias removal",
    params=(
        Param(
            "rule",
            "rectangle",
            "-",
            "rectangle: sum of w[k] dt[k], dt[0] = 0 (the course); trapezoid",
            choices=RULES,
        ),
        Param(
            "bias",
            "none",
            "-",
            "none | segment: mean over bias_segment_s | constant: bias_rad_s | "
            "linear: lab's eq. 4, a + b t fitted on bias_segment_s",
            choices=BIAS_MODES,
        ),
        Param(
            "bias_segment_s",
            None,
            "s",
            "still segment [start, end] (or list of pairs) from the first timestamp",
        ),
        Param("bias_rad_s", None, "rad/s", "given constant bias, 3 numbers (e.g. a static recording's mean)"),
    ),
    outputs=("yaw", "pitch", "roll"),
    block_form=True,
    register=True,
)
def gyro(t_s, acc_m_s2, gyro_rad_s, *, rule, bias, bias_segment_s, bias_rad_s, block_rows):
    """Relative yaw, pitch, roll [rad] integrated from gyro_z, gyro_x, gyro_y, in consecutive
    blocks of at most ``block_rows`` rows (None: one): each block continues the integral from the
    last angles and rate of the one before. Taken from the whole record before the first block:
    the bias fit (``segment``, ``linear``) and the gap threshold of the time steps.

    Parameters
    ----------
    t_s : (N,) float [s]; acc_m_s2 : (N, 3) (unused); gyro_rad_s : (N, 3) float [rad/s]
    rule, bias, bias_segment_s, bias_rad_s
        See the module docstring.

    Yields
    ------
    AttitudeEstimate
        ``yaw_rad``, ``pitch_rad``, ``roll_rad`` (rows,), 0 on the first sample; ``info['bias']``.
    """
    t, _, w = validate_inputs(t_s, acc_m_s2, gyro_rad_s)
    check_choice("rule", rule, RULES)
    model = gyro_bias(t, w, bias, bias_segment_s, bias_rad_s)
    t0 = t[:1]  # (the linear bias's time origin, the first timestamp; none in an empty record)
    before = None
    for lo, hi, dt in time_step_blocks_s(t, block_rows):
        rate = w[lo:hi] - model.at(t[lo:hi] - t0)
        angles = integrate_rate(rate, dt, rule, before=before)
        yield AttitudeEstimate(
            t_s=t[lo:hi],
            yaw_rad=angles[:, 2],
            pitch_rad=angles[:, 0],
            roll_rad=angles[:, 1],
            info={"bias": model.info, "rule": rule},
        )
        if hi > lo:  # (an empty record is one empty block)
            before = (angles[-1].copy(), rate[-1].copy())
        del rate, angles  # (before the next block: one block's estimate at a time)
