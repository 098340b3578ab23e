"""Summary statistics of a stream, accumulated block by block (bounded memory for any file size),
and the summary of a recording that ``imu-testbench info`` prints (:func:`summarise_file`: any
format through the one reader door, a Razor file block by block)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from imusim.core.errors import UserError
from imusim.core.types import ImuStream

CHANNELS = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
MAG_CHANNELS = ("mag_x", "mag_y", "mag_z")


@dataclass
class StreamSummary:
    """Running summary: count, time span, dt list, per-channel moments, integrated gyro angle.

    ``gyro_angle_rad`` is the rectangle-rule integral the course uses
    (``angle += gyro[k] * (t[k] - t[k-1])``, dt = 0 on the first sample), no bias removed.
    """

    samples: int = 0
    t_first: float = np.nan
    t_last: float = np.nan
    # dt statistics in constant memory: a histogram of whole-microsecond steps (Razor timestamps
    # have 6 decimals, so it is exact), rarer long gaps kept apart, running moments
    _dt_hist: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    _dt_long_us: list = field(default_factory=list)
    _dt_n: int = 0
    _dt_mean: float = 0.0
    _dt_m2: float = 0.0
    _dt_min: float = np.inf
    _dt_max: float = -np.inf
    _mean_si: np.ndarray = field(default_factory=lambda: np.zeros(6))
    _m2_si: np.ndarray = field(default_factory=lambda: np.zeros(6))
    _mean_counts: np.ndarray = field(default_factory=lambda: np.zeros(6))
    _m2_counts: np.ndarray = field(default_factory=lambda: np.zeros(6))
    has_counts: bool = True
    # the magnetometer's moments over the rows that hold a reading (a zero row: none)
    mag_samples: int = 0
    _mean_mag: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _m2_mag: np.ndarray = field(default_factory=lambda: np.zeros(3))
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

    _HIST_MAX_US = 1_000_000  # steps up to 1 s in the histogram, longer ones listed

    def _add_dts(self, dt: np.ndarray) -> None:
        if len(dt) == 0:
            return
        dt_us = np.rint(dt * 1e6).astype(np.int64)
        short = dt_us[dt_us < self._HIST_MAX_US]
        self._dt_long_us.extend(dt_us[dt_us >= self._HIST_MAX_US].tolist())
        if len(short):
            h = np.bincount(short, minlength=len(self._dt_hist))
            h[: len(self._dt_hist)] += self._dt_hist
            self._dt_hist = h
        mean, m2 = self._merge(self._dt_n, np.array([self._dt_mean]), np.array([self._dt_m2]), dt[:, None])
        self._dt_mean, self._dt_m2 = float(mean[0]), float(m2[0])
        self._dt_n += len(dt)
        self._dt_min = min(self._dt_min, float(dt.min()))
        self._dt_max = max(self._dt_max, float(dt.max()))

    def _dt_median_s(self) -> float:
        """Exact median of the whole-microsecond steps (numpy's rule for an even count)."""
        long_us = np.sort(np.asarray(self._dt_long_us, dtype=np.int64))
        n = self._dt_n
        cum = np.cumsum(self._dt_hist)

        def kth(k):  # k-th smallest step, 0-based
            if len(cum) and k < cum[-1]:
                return int(np.searchsorted(cum, k, side="right"))
            return int(long_us[k - (int(cum[-1]) if len(cum) else 0)])

        mid = n // 2
        med = kth(mid) if n % 2 else 0.5 * (kth(mid - 1) + kth(mid))
        return med * 1e-6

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
        self._add_dts(dt)
        self.gyro_angle_rad += (s.gyro_rad_s * dt_first[:, None]).sum(axis=0)
        si = np.column_stack([s.acc_m_s2, s.gyro_rad_s])
        self._mean_si, self._m2_si = self._merge(self.samples, self._mean_si, self._m2_si, si)
        if s.acc_counts is not None and s.gyro_counts is not None and self.has_counts:
            c = np.column_stack([s.acc_counts, s.gyro_counts]).astype(np.float64)
            self._mean_counts, self._m2_counts = self._merge(
                self.samples, self._mean_counts, self._m2_counts, c
            )
        else:
            self.has_counts = False
        if s.mag_uT is not None:
            mag = s.mag_uT[np.any(s.mag_uT != 0.0, axis=1)]
            if len(mag):
                self._mean_mag, self._m2_mag = self._merge(
                    self.mag_samples, self._mean_mag, self._m2_mag, mag
                )
                self.mag_samples += len(mag)
        self.samples += len(s)
        self.t_last = float(s.t_s[-1])

    def as_dict(self) -> dict:
        has_dt = self._dt_n > 0
        span = (self.t_last - self.t_first) if self.samples > 1 else 0.0
        ddof = max(self.samples - 1, 1)

        def chans(mean, m2):
            return {
                c: {"mean": float(mean[i]), "std": float(np.sqrt(m2[i] / ddof))}
                for i, c in enumerate(CHANNELS)
            }

        out = {
            "samples": self.samples,
            "t_first_s": self.t_first,
            "t_last_s": self.t_last,
            "duration_s": span,
            "rate_hz": (self.samples - 1) / span if span > 0 else 0.0,
            "dt_ms": {
                "median": self._dt_median_s() * 1e3 if has_dt else None,
                "std": float(np.sqrt(self._dt_m2 / self._dt_n) * 1e3) if has_dt else None,
                "min": self._dt_min * 1e3 if has_dt else None,
                "max": self._dt_max * 1e3 if has_dt else None,
            },
            "si": chans(self._mean_si, self._m2_si),
            "gyro_integrated_deg": dict(zip("xyz", np.degrees(self.gyro_angle_rad).tolist())),
        }
        out["counts"] = chans(self._mean_counts, self._m2_counts) if self.has_counts else None
        if self.mag_samples:
            ddof_mag = max(self.mag_samples - 1, 1)
            out["mag_samples"] = self.mag_samples
            out["mag_uT"] = {
                c: {"mean": float(self._mean_mag[i]), "std": float(np.sqrt(self._m2_mag[i] / ddof_mag))}
                for i, c in enumerate(MAG_CHANNELS)
            }
        return out


@dataclass
class RazorFileSummary:
    """A recording's samples (:class:`StreamSummary`) and its line bookkeeping (a Razor file's;
    other formats: one line a sample, none bad).

    Attributes
    ----------
    file : str
    stream : StreamSummary
        At least one sample.
    lines : int
        Lines read.
    bad_lines : int
        Lines skipped as malformed.
    bad_lines_by_reason : dict[str, int]
    """

    file: str
    stream: StreamSummary
    lines: int
    bad_lines: int
    bad_lines_by_reason: dict

    def as_dict(self) -> dict:
        """``file``, the keys of :meth:`StreamSummary.as_dict`, then the line counts (the JSON of
        ``imu-testbench info --json``)."""
        return {
            "file": self.file,
            **self.stream.as_dict(),
            "lines": self.lines,
            "bad_lines": self.bad_lines,
            "bad_lines_by_reason": dict(self.bad_lines_by_reason),
        }


def summarise_file(path, skip_bad_lines: bool = False, **options) -> RazorFileSummary:
    """Summarise any supported recording, read through the one door
    (:func:`imusim.formats.recording.iter_recording_blocks`: the format sniffed once, a Razor
    ``$SFIMU`` file or pipe block by block in bounded memory, any other format read whole). A
    dataset's ``NAME.json`` or ``NAME.truth.csv`` names its samples file; ``lines`` are the lines
    read where the reader counts them, else the samples; ``counts`` None where the format holds
    no counts. ``**options``: :func:`~imusim.formats.recording.read_recording`'s (``units``,
    ``strict``).

    Raises
    ------
    UserError
        An unsupported file (the message lists the formats), or no valid sample.
    """
    from imusim.formats.recording import BlockStats, iter_recording_blocks

    stats = BlockStats()
    summary = StreamSummary()
    for block in iter_recording_blocks(path, skip_bad_lines=skip_bad_lines, stats=stats, **options):
        summary.add(block)
    bad = stats.bad_lines
    if summary.samples == 0:
        what = "$SFIMU line" if stats.format == "razor" else "sample"
        raise UserError(f"no valid {what} ({sum(bad.values())} bad lines: {bad})", path=stats.path)
    return RazorFileSummary(str(stats.path), summary, stats.lines, sum(bad.values()), bad)
