"""The sweep's grid: its axes, the metric names and their units, the lab's four settings.

Grid axes
---------
``name=lo:hi:n:log`` (or ``:lin``): ``n`` values from ``lo`` to ``hi`` inclusive, log- or
linearly spaced (:func:`parse_grid`). A sweep has one or two axes; every combination is run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imusim.core.errors import UserError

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
# the consistency of a Kalman-type filter (imusim.analysis.scoring.consistency): mean NEES / NIS, the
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


def is_variance_grid(estimator: str, axes: list) -> bool:
    """True when the sweep can use the vectorised kernel: a Kalman filter over its variances."""
    names = sorted(a.name for a in axes)
    return estimator in VARIANCE_ESTIMATORS and names == ["acc_var", "gyro_var"]
