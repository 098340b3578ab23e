"""Summary statistics of a stream, accumulated block by block (bounded memory for any file size)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from imusim.types import ImuStream

CHANNELS = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")


@dataclass
class StreamSummary:
    """Running summary: count, time span, dt list, per-channel moments, integrated gyro angle.

    ``gyro_angle_rad`` is the rectangle-rule integral the course uses
    (``angle += gyro[k] * (t[k] - t[k-1])``, dt = 0 on the first sample), no bias removed.
    """

    samples: int = 0
    t_first: float = np.nan
    t_last: float = np.nan
    _dts: list = field(default_factory=list)
    _n: int = 0
    _mean_si: np.ndarray = field(default_factory=lambda: np.zeros(6))
    _m2_si: np.ndarray = field(default_factory=lambda: np.zeros(6))
    _mean_counts: np.ndarray = field(default_factory=lambda: np.zeros(6))
    _m2_counts: np.ndarray = field(default_factory=lambda: np.zeros(6))
    has_counts: bool = True
    gyro_angle_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @staticmethod
    def _merge(n_a, mean_a, m2_a, block):
        # Chan et al. pairwise update: exact and stable for any block sizes
        n_b = len(block)
        mean_b = block.mean(axis=0)
        m2_b = ((block - mean_b) ** 2).sum(axis=0)
        n = n_a + n_b
        delta = mean_b - mean_a
        mean = mean_a + delta * (n_b / n)
        m2 = m2_a + m2_b + delta**2 * (n_a * n_b / n)
        return mean, m2

    def add(self, s: ImuStream) -> None:
        if len(s) == 0:
            return
        if self.samples == 0:
            self.t_first = float(s.t_s[0])
            dt = np.diff(s.t_s)
            dt_first = np.concatenate([[0.0], dt])
        else:
            dt = np.diff(np.concatenate([[self.t_last], s.t_s]))
            dt_first = dt
        self._dts.append(dt)
        self.gyro_angle_rad += (s.gyro_rad_s * dt_first[:, None]).sum(axis=0)
        si = np.column_stack([s.acc_m_s2, s.gyro_rad_s])
        self._mean_si, self._m2_si = self._merge(self._n, self._mean_si, self._m2_si, si)
        if s.acc_counts is not None and s.gyro_counts is not None and self.has_counts:
            c = np.column_stack([s.acc_counts, s.gyro_counts]).astype(np.float64)
            self._mean_counts, self._m2_counts = self._merge(self._n, self._mean_counts,
                                                             self._m2_counts, c)
        else:
            self.has_counts = False
        self._n += len(s)
        self.samples += len(s)
        self.t_last = float(s.t_s[-1])

    def as_dict(self) -> dict:
        dts = np.concatenate(self._dts) if self._dts else np.zeros(0)
        span = (self.t_last - self.t_first) if self.samples > 1 else 0.0
        ddof = max(self._n - 1, 1)

        def chans(mean, m2):
            return {c: {"mean": float(mean[i]), "std": float(np.sqrt(m2[i] / ddof))}
                    for i, c in enumerate(CHANNELS)}

        out = {
            "samples": self.samples,
            "t_first_s": self.t_first,
            "t_last_s": self.t_last,
            "duration_s": span,
            "rate_hz": (self.samples - 1) / span if span > 0 else 0.0,
            "dt_ms": {
                "median": float(np.median(dts) * 1e3) if len(dts) else None,
                "std": float(np.std(dts) * 1e3) if len(dts) else None,
                "min": float(dts.min() * 1e3) if len(dts) else None,
                "max": float(dts.max() * 1e3) if len(dts) else None,
            },
            "si": chans(self._mean_si, self._m2_si),
            "gyro_integrated_deg": dict(zip("xyz", np.degrees(self.gyro_angle_rad).tolist())),
        }
        out["counts"] = chans(self._mean_counts, self._m2_counts) if self.has_counts else None
        return out
