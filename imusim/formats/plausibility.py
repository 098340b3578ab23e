"""Plausibility of a recording's units: every recording read through the door
(:func:`imusim.formats.recording.read_recording`) is checked, so a file in g, deg/s or ms read
as SI is said, not scored (docs/conventions.md, "Names and units").

Three checks, each from physics rather than from the files at hand:

* **gravity at rest**: an accelerometer measures specific force; still, its magnitude is g
  (9.81 m/s^2) within the sensor's scale errors (a few per cent; the Razor's axes differ by
  25 %). The rest samples are the windows of :data:`REST_WINDOW_S` whose magnitude varies by
  less than :data:`REST_REL_STD` (without any, all samples: a hand or a UAV cannot hold a mean
  specific force far from g for a whole recording). Outside [g / 2, 2 g] the unit is wrong:
  about 1 means g, about 1000 mg.
* **gyro peaks**: common MEMS gyros end at +-2000 deg/s (ITG-3200, MPU-6000, BMI088) and the
  Razor's 16-bit counts at 32767 / 14.375 = 2279 deg/s = 39.8 rad/s; a hand or a racing
  quadrotor's flip stays below. A rate above :data:`GYRO_MAX_RAD_S` is not an IMU's rad/s: it
  suggests deg/s.
* **gyro against the accelerometer** (for motion too slow for the peak test): while the
  specific force is gravity's reaction, its direction turns in the sensor frame as
  ``d(a/|a|)/dt = -omega x a/|a|``, so over the samples whose magnitude is within
  :data:`GRAVITY_DOMINATED` of the rest value and whose direction turns faster than
  :data:`TILT_RATE_MIN_RAD_S`, the gyro's perpendicular rate and the accelerometer's turn rate
  agree: ratio 1, lowered where a linear acceleration turns the accelerometer's direction
  without a rotation (0.18 on the hand-turned yaw recording, 0.30 on BROAD's translation
  trial), never raised several-fold. Deg/s read as rad/s multiplies it by 180 / pi = 57.3; a
  ratio outside :data:`GYRO_TILT_RATIO_RANGE` suggests deg/s (or, below, rad/s declared as
  deg/s). At least :data:`TILT_MIN_SAMPLES` such samples are needed.
* **time steps**: IMUs sample between a few Hz and a few kHz (MEMS output data rates end near
  32 kHz); a median step outside [:data:`DT_MIN_S`, :data:`DT_MAX_S`] is not seconds: it
  suggests ms, us or ns, whichever brings the rate nearest to :data:`TYPICAL_RATE_HZ`.

A finding is an :class:`ImplausibleUnitsWarning` on stderr naming the file, the likely unit and
the option to give (``--units acc=g``); with ``strict`` it is a :class:`UserError`. A recording
of fewer than :data:`MIN_SAMPLES` samples is not judged.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from imusim.core.errors import UserError
from imusim.core.types import ImuStream
from imusim.formats.units import SI_UNIT, UNITS, UNITS_FROM_OPTION

G_M_S2 = 9.80665
ACC_REST_RANGE_M_S2 = (G_M_S2 / 2, 2 * G_M_S2)
REST_WINDOW_S = 0.5
REST_REL_STD = 0.02  # the Razor's noise at rest is 0.3 % of |a|; motion moves it by far more
GYRO_MAX_RAD_S = 40.0
GRAVITY_DOMINATED = 0.1
TILT_RATE_MIN_RAD_S = 0.3  # over 0.2 s the Razor's accelerometer noise turns its direction by < 0.05 rad/s
TILT_STEP_S = 0.2
TILT_MIN_SAMPLES = 50
GYRO_TILT_RATIO_RANGE = (0.05, 5.0)  # 57.3 x 0.18 = 10 for deg/s, 0.18 / 57.3 = 0.003 for rad/s
DT_MIN_S = 1e-5  # 100 kHz
DT_MAX_S = 0.5  # 2 Hz
TYPICAL_RATE_HZ = 100.0
MIN_SAMPLES = 10


class ImplausibleUnitsWarning(UserWarning):
    """A recording whose values look like another unit than the one they were read in."""


def _raw_units(stream: ImuStream) -> dict[str, str]:
    """The units the values were read in (a CSV's header or option; SI for the other formats)."""
    return {**SI_UNIT, **stream.meta.get("units", {})}


def _suggest(quantity: str, value_si: float, read_in: str, ok) -> str | None:
    """The unit of ``quantity`` that makes ``value_si`` (read in ``read_in``) plausible
    (``ok(value) -> float`` distance, 0 = plausible; the nearest wins), or None."""
    raw = value_si / UNITS[quantity][read_in] if read_in in UNITS[quantity] else value_si
    best, best_d = None, math.inf
    seen = set()
    for unit, scale in UNITS[quantity].items():
        if scale in seen:
            continue
        seen.add(scale)
        d = ok(raw * scale)
        if d < best_d:
            best, best_d = unit, d
    return best if best is not None and best_d < math.inf and best != read_in else None


def _rest_magnitude_m_s2(t_s: np.ndarray, acc: np.ndarray) -> float:
    mag = np.linalg.norm(acc, axis=1)
    dt = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.0
    k = int(round(REST_WINDOW_S / dt)) if DT_MIN_S <= dt <= DT_MAX_S else 50
    k = max(5, min(k, len(mag)))
    n_win = len(mag) // k
    if n_win:
        w = mag[: n_win * k].reshape(n_win, k)
        mean, std = w.mean(axis=1), w.std(axis=1)
        rest = std <= REST_REL_STD * mean
        if rest.any():
            return float(np.median(mean[rest]))
        # no still window (a rotor's vibration shakes every one): the magnitude of each window's
        # mean vector, where the vibration averages out and gravity stays
        means = acc[: n_win * k].reshape(n_win, k, 3).mean(axis=1)
        return float(np.median(np.linalg.norm(means, axis=1)))
    return float(np.median(mag))


def _gyro_over_tilt_rate(t_s: np.ndarray, acc: np.ndarray, gyro: np.ndarray, rest_m_s2: float) -> float:
    """Median |gyro x a_hat| over the median turn rate of a_hat, on the gravity-dominated samples
    that turn (:data:`TILT_RATE_MIN_RAD_S`); NaN with fewer than :data:`TILT_MIN_SAMPLES`. Both
    are means over :data:`TILT_STEP_S` windows (the direction's turn between two consecutive
    windows): a rotor's vibration shakes the accelerometer's direction sample to sample without
    turning it, and would otherwise read as a fast turn the gyro does not see."""
    n = len(t_s)
    dt = float(np.median(np.diff(t_s))) if n > 1 else 0.0
    if not dt > 0 or not rest_m_s2 > 0:
        return math.nan
    k = max(1, int(round(TILT_STEP_S / dt)))
    if n <= 2 * k:
        return math.nan

    def box(x):  # (n - k + 1, ...) means over the k samples from each index on
        c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)])
        return (c[k:] - c[:-k]) / k

    norm = np.linalg.norm(acc, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        a_box = box(acc / norm[:, None])
        a_hat = a_box / np.linalg.norm(a_box, axis=1)[:, None]
        t_mid = box(t_s)
        # the direction's turn from one window to the next, and the gyro over both windows
        turn = np.linalg.norm(a_hat[k:] - a_hat[:-k], axis=1) / (t_mid[k:] - t_mid[:-k])
        w_box = box(gyro)
        w_mean = 0.5 * (w_box[:-k] + w_box[k:])
        perp = np.linalg.norm(np.cross(w_mean, a_hat[:-k]), axis=1)
        n_box = box(norm)
        g_ok = np.abs(n_box / rest_m_s2 - 1) < GRAVITY_DOMINATED
        use = g_ok[:-k] & g_ok[k:] & (turn > TILT_RATE_MIN_RAD_S) & np.isfinite(perp) & np.isfinite(turn)
    if np.count_nonzero(use) < TILT_MIN_SAMPLES:
        return math.nan
    return float(np.median(perp[use]) / np.median(turn[use]))


def _log_distance(lo: float, hi: float, target: float):
    """0 inside [lo, hi] scaled by closeness to ``target``; inf outside."""

    def d(v: float) -> float:
        if not (lo <= v <= hi):
            return math.inf
        return abs(math.log10(v / target)) if v > 0 else math.inf

    return d


def findings(stream: ImuStream) -> list[tuple[str, str, str | None]]:
    """The implausible quantities of ``stream``: (quantity, what was seen, the likely unit or
    None); empty for a plausible recording or one of fewer than :data:`MIN_SAMPLES` samples."""
    n = len(stream)
    if n < MIN_SAMPLES:
        return []
    read_in = _raw_units(stream)
    out = []
    t = np.asarray(stream.t_s, dtype=np.float64)
    steps = np.diff(t)
    dt = float(np.median(steps)) if len(steps) else math.nan
    if math.isfinite(dt) and dt > 0 and not (DT_MIN_S <= dt <= DT_MAX_S):
        likely = _suggest("time", dt, read_in["time"], _log_distance(DT_MIN_S, DT_MAX_S, 1 / TYPICAL_RATE_HZ))
        out.append(("time", f"median time step {dt:.6g} s ({1 / dt:.4g} Hz)", likely))
    acc = np.asarray(stream.acc_m_s2, dtype=np.float64)
    rest = _rest_magnitude_m_s2(t, acc)
    lo, hi = ACC_REST_RANGE_M_S2
    if math.isfinite(rest) and not (lo <= rest <= hi):
        likely = _suggest("acc", rest, read_in["acc"], _log_distance(lo, hi, G_M_S2))
        out.append(("acc", f"|acc| at rest {rest:.4g} m/s^2, gravity is {G_M_S2:.2f}", likely))
    gyro = np.abs(np.asarray(stream.gyro_rad_s, dtype=np.float64))
    peak = float(np.max(gyro)) if gyro.size else 0.0
    if math.isfinite(peak) and peak > GYRO_MAX_RAD_S:
        likely = _suggest("gyro", peak, read_in["gyro"], _log_distance(1e-3, GYRO_MAX_RAD_S, 1.0))
        out.append(
            (
                "gyro",
                f"gyro peak {peak:.4g} rad/s ({math.degrees(peak):.0f} deg/s), beyond any IMU's range",
                likely,
            )
        )
    elif math.isfinite(rest) and rest > 0:
        # on the time base the time check suggests: the two rates are per second
        t_fix = t
        for quantity, _, likely in out:
            if quantity == "time" and likely is not None:
                t_fix = t * (UNITS["time"][likely] / UNITS["time"].get(read_in["time"], 1.0))
        ratio = _gyro_over_tilt_rate(t_fix, acc, np.asarray(stream.gyro_rad_s, dtype=np.float64), rest)
        lo, hi = GYRO_TILT_RATIO_RANGE
        if math.isfinite(ratio) and not (lo <= ratio <= hi):
            likely = _suggest("gyro", ratio, read_in["gyro"], _log_distance(lo, hi, 1.0))
            out.append(
                ("gyro", f"gyro {ratio:.3g} times the rate the accelerometer's direction turns at", likely)
            )
    return out


def message(found, fmt: str, *, strict: bool = False) -> str:
    """One line for :func:`findings`: what was seen, the likely units and the option to give."""
    parts = []
    fixes = []
    for quantity, seen, likely in found:
        parts.append(seen + (f" (likely {likely})" if likely else ""))
        if likely:
            fixes.append(f"{quantity}={likely}")
    text = "units look wrong: " + "; ".join(parts)
    if fmt in UNITS_FROM_OPTION:
        if fixes:
            text += f"; give --units {','.join(fixes)} (or the unit in the header, e.g. 'ax [g]')"
    else:
        text += f"; the {fmt or 'recording'}'s format fixes its units: is the file what it claims to be?"
    if not strict:
        text += "; --strict makes this an error"
    return text


def check_recording(stream: ImuStream, *, fmt: str = "", path=None, strict: bool = False) -> list:
    """Check ``stream``'s units (:func:`findings`): an :class:`ImplausibleUnitsWarning` naming
    ``path``, or with ``strict`` a :class:`UserError`. Returns the findings."""
    found = findings(stream)
    if found:
        if strict:
            raise UserError(message(found, fmt, strict=True), path=path)
        where = f"{path}: " if path is not None else ""
        warnings.warn(ImplausibleUnitsWarning(where + message(found, fmt)), stacklevel=3)
    return found


__all__ = ["ImplausibleUnitsWarning", "check_recording", "findings", "message"]
