"""Statistics of a stream's host timestamps: the slow wander and the interval distribution.

``residual`` is the timestamps minus the least-squares straight line through them (index ->
time); ``wander`` is that residual low-passed at :data:`WANDER_CUTOFF_HZ` (2nd-order Butterworth,
forward and backward: no phase shift), its range the slow +-5 ms of the real recordings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from imusim.analysis.signals.host_delay_fit import line_residual_s

WANDER_CUTOFF_HZ = 0.2
DT_PERCENTILES = (5, 25, 50, 75, 95)


@dataclass(frozen=True)
class TimestampStats:
    """Timestamp statistics of one stream [s].

    Attributes
    ----------
    residual_std_s : float          std of the residual about the best straight line
    residual_min_s, residual_max_s : float
    wander_min_s, wander_max_s : float   the residual low-passed at 0.2 Hz
    dt_percentiles_s : (5,) float   interval percentiles 5 / 25 / 50 / 75 / 95
    dt_mean_s : float
    """

    residual_std_s: float
    residual_min_s: float
    residual_max_s: float
    wander_min_s: float
    wander_max_s: float
    dt_percentiles_s: np.ndarray
    dt_mean_s: float

    @property
    def wander_range_s(self) -> float:
        """Peak-to-peak of the 0.2 Hz wander [s]."""
        return self.wander_max_s - self.wander_min_s


def wander_s(t_s: np.ndarray) -> np.ndarray:
    """(N,) the line residual low-passed at :data:`WANDER_CUTOFF_HZ` [s]."""
    t = np.asarray(t_s, dtype=np.float64)
    res = line_residual_s(t)
    rate = (len(t) - 1) / float(t[-1] - t[0])
    b, a = signal.butter(2, WANDER_CUTOFF_HZ / (0.5 * rate))
    return signal.filtfilt(b, a, res)


def timestamp_stats(t_s: np.ndarray) -> TimestampStats:
    """:class:`TimestampStats` of timestamps ``t_s`` (N,) [s], N >= 16."""
    t = np.asarray(t_s, dtype=np.float64)
    if len(t) < 16:
        raise ValueError(f"too few timestamps for their statistics ({len(t)})")
    res = line_residual_s(t)
    w = wander_s(t)
    dt = np.diff(t)
    return TimestampStats(
        residual_std_s=float(np.std(res)),
        residual_min_s=float(res.min()),
        residual_max_s=float(res.max()),
        wander_min_s=float(w.min()),
        wander_max_s=float(w.max()),
        dt_percentiles_s=np.percentile(dt, DT_PERCENTILES),
        dt_mean_s=float(dt.mean()),
    )


__all__ = ["DT_PERCENTILES", "TimestampStats", "WANDER_CUTOFF_HZ", "timestamp_stats", "wander_s"]
