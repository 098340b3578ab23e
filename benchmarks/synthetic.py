"""Inputs the benchmarks run on, made here so that no benchmark depends on data files.

* :func:`imu_arrays` -- a smooth tilting motion with noise at 100 Hz: (t, acc, gyro) arrays and the
  true pitch, roll, in the project's frames (sensor y forward, x right, z up; Euler Z-X-Y).
* :func:`write_razor_file` -- a Razor ``$SFIMU`` file of any size, formatted by
  :func:`imusim.formats.razor.format_lines` in chunks (bounded memory).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

RATE_HZ = 100.0
GRAVITY_M_S2 = 9.81


@dataclass
class ImuArrays:
    """Synthetic IMU samples.

    Attributes
    ----------
    t_s : (N,) [s], uniform at :data:`RATE_HZ`
    acc_m_s2 : (N, 3) specific force, sensor frame [m/s^2]
    gyro_rad_s : (N, 3) angular rate, sensor frame [rad/s]
    pitch_rad, roll_rad : (N,) the true angles [rad]
    """

    t_s: np.ndarray
    acc_m_s2: np.ndarray
    gyro_rad_s: np.ndarray
    pitch_rad: np.ndarray
    roll_rad: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    def head(self, n: int) -> ImuArrays:
        """The first ``n`` samples (contiguous copies)."""
        return ImuArrays(
            *(
                np.ascontiguousarray(a[:n])
                for a in (self.t_s, self.acc_m_s2, self.gyro_rad_s, self.pitch_rad, self.roll_rad)
            )
        )


def imu_arrays(n: int = 60_000, *, seed: int = 7) -> ImuArrays:
    """Pitch and roll sweeping slowly (+-30 deg, periods 10 s and 14 s), yaw still; noise of a
    Razor-like IMU (acc 0.06 m/s^2, gyro 0.02 rad/s per sample) and a small gyro bias."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE_HZ
    w_p, w_r = 2 * np.pi / 10.0, 2 * np.pi / 14.0
    pitch = 0.5 * np.sin(w_p * t)
    roll = 0.5 * np.sin(w_r * t + 1.0)
    pitch_rate = 0.5 * w_p * np.cos(w_p * t)
    roll_rate = 0.5 * w_r * np.cos(w_r * t + 1.0)
    rot = Rotation.from_euler("ZXY", np.column_stack([np.zeros(n), pitch, roll]))
    acc = rot.inv().apply([0.0, 0.0, GRAVITY_M_S2]) + rng.normal(0.0, 0.06, (n, 3))
    # body rate of R = Rz Rx(pitch) Ry(roll): omega = Ry(roll)^T [pitch_rate, 0, 0] + [0, roll_rate, 0]
    gyro = np.column_stack([pitch_rate * np.cos(roll), roll_rate, pitch_rate * np.sin(roll)])
    gyro = gyro + np.array([0.004, -0.003, 0.002]) + rng.normal(0.0, 0.02, (n, 3))
    return ImuArrays(t, np.ascontiguousarray(acc), np.ascontiguousarray(gyro), pitch, roll)


def write_razor_file(
    path,
    n_lines: int | None = None,
    *,
    min_bytes: int | None = None,
    chunk_lines: int = 200_000,
    seed: int = 3,
) -> tuple[int, int]:
    """Write Razor lines at 100 Hz to ``path``: ``n_lines`` of them, or whole chunks until the
    file holds at least ``min_bytes``; returns (lines, bytes) written.

    One chunk of ``chunk_lines`` lines is formatted by :func:`imusim.formats.razor.format_lines`
    (counts like the static recording: means (13, 9, 205 | 62, 34, 1), spread tens of counts);
    every later chunk repeats it with the integer seconds advanced. The seconds are 10 digits
    wide throughout (from 1.0e9 s), so only those digits change and the checksums, which cover
    the characters between ``$`` and ``*``, stay valid. Memory: a few chunks, whatever the size.
    """
    from imusim.formats.razor import format_lines

    if chunk_lines % int(RATE_HZ):
        raise ValueError(f"chunk_lines must be a multiple of {int(RATE_HZ)}, got {chunk_lines}")
    if (n_lines is None) == (min_bytes is None):
        raise ValueError("give exactly one of n_lines and min_bytes")
    rng = np.random.default_rng(seed)
    m = chunk_lines
    if n_lines is not None:
        m = min(chunk_lines, max(int(RATE_HZ), -(-n_lines // int(RATE_HZ)) * int(RATE_HZ)))
    base_s = 1_000_000_000
    mean = np.array([13, 9, 205, 62, 34, 1])
    counts = np.round(mean + rng.normal(0.0, 40.0, (m, 6))).astype(np.int64)
    t = base_s + np.arange(m) / RATE_HZ
    template = np.frombuffer(format_lines(t, counts[:, :3], counts[:, 3:]), dtype=np.uint8)
    starts = np.concatenate([[0], np.flatnonzero(template == 10)[:-1] + 1])
    sec0 = base_s + np.arange(m) // int(RATE_HZ)
    span_s = m // int(RATE_HZ)
    places = 10 ** np.arange(9, -1, -1, dtype=np.int64)
    digit_idx = starts[:, None] + np.arange(10)
    written = lines = 0
    with open(Path(path), "wb") as fh:
        k = 0
        while (n_lines is not None and lines < n_lines) or (min_bytes is not None and written < min_bytes):
            take = m if n_lines is None else min(m, n_lines - lines)
            sec = sec0[:take] + k * span_s
            if sec[-1] >= 10**10:
                raise ValueError("file too long for 10-digit seconds")
            chunk = template.copy()
            chunk[digit_idx[:take]] = (sec[:, None] // places % 10 + 48).astype(np.uint8)
            end = len(chunk) if take == m else starts[take]
            fh.write(memoryview(chunk[:end]))
            written += int(end)
            lines += take
            k += 1
    return lines, written
