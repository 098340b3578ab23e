"""9-axis text output of the Razor AHRS firmware (ptrbrtz/razor-9dof-ahrs v1.4.2): reader, writer.

What the firmware writes (Arduino/Razor_AHRS/Output.ino, ``output_sensors_text``), in its
``#osrt`` mode (raw sensor data, text), one frame every 20 ms (``OUTPUT__DATA_INTERVAL``), three
lines, each ended by ``Serial.println`` (CR LF)::

    #A-R=<ax>,<ay>,<az>
    #M-R=<mx>,<my>,<mz>
    #G-R=<gx>,<gy>,<gz>

Each value is a float printed by Arduino's ``Serial.print(float)`` (two decimals); in the raw
mode they are the chips' integer register values, so always ``<integer>.00``. Frame and units:

* the firmware's axes are X forward, Y right, Z down (Razor_AHRS.ino, "Axis definition"); the
  sensor frame here is x right, y forward, z up, so X = y, Y = x, Z = -z;
* ``#A``: ADXL345 counts in full resolution (256 LSB/g nominal; the firmware's ``GRAVITY``),
  of the *negated* specific force ("equals gravity, if board not moving"):
  ``(A_X, A_Y, A_Z) = (-a_y, -a_x, a_z)`` in sensor-frame counts;
* ``#M``: HMC5883L counts at the gain the firmware leaves at its power-on default,
  1090 LSB/Gauss (10.9 LSB/uT), of the field: ``(M_X, M_Y, M_Z) = (m_y, m_x, -m_z)``;
  an overflowed axis reads 4096 (the chip's -4096, negated by the firmware);
* ``#G``: ITG-3200 counts (14.375 LSB per deg/s) of the angular rate:
  ``(G_X, G_Y, G_Z) = (g_y, g_x, -g_z)``.

The accelerometer and gyro counts are the same chip counts the SDU firmware's ``$SFIMU`` lines
carry, so this module converts them with the same course conversions
(:data:`~imusim.formats.razor.ACC_M_S2_PER_COUNT`,
:data:`~imusim.formats.razor.GYRO_RAD_S_PER_COUNT`)
and a 9-axis file beside a ``$SFIMU`` file gives identical accelerometer and gyro arrays.

The firmware writes no time. A host logger that prefixes every received line with its receive
time, as the lab's logger does for ``$SFIMU`` (``<t>,`` with six decimals), gives
``<t>,#A-R=...``; the writer here writes that form, with the frame's host time on its three
lines. The reader accepts both: without the prefix, frame k is at ``k * 0.020`` s.

The calibrated modes (``#osct``: ``#A-C=``...) depend on calibration constants compiled into
each board's firmware, and ``#YPR=`` lines are the firmware's own attitude, not sensor data:
the reader rejects both with a message saying so.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from imusim.core.errors import FormatError, UserError, open_input
from imusim.formats.boundary import reads, writes
from imusim.core.types import ImuStream
from imusim.formats.razor import ACC_M_S2_PER_COUNT, GYRO_RAD_S_PER_COUNT

#: HMC5883L default gain 1090 LSB/Gauss, 1 Gauss = 100 uT
MAG_COUNTS_PER_UT = 10.9
#: the firmware's output interval [s] (OUTPUT__DATA_INTERVAL = 20 ms)
FRAME_PERIOD_S = 0.020
#: the overflow value in a ``#M-R`` line (HMC5883L -4096, negated by the firmware)
MAG_OVERFLOW = 4096
MARKERS = (b"#A-R=", b"#A-C=", b"#YPR=")

# sensor frame (x right, y forward, z up) -> firmware (X forward, Y right, Z down): column
# permutation and sign per sensor
_PERM = [1, 0, 2]
_SIGN = {"A": np.array([-1, -1, 1]), "M": np.array([1, 1, -1]), "G": np.array([1, 1, -1])}
_NUM = rb"(-?\d+\.\d\d)"
_LINE = re.compile(rb"^(?:(\d+\.\d{6}),)?#([AMG])-([RC])=" + _NUM + b"," + _NUM + b"," + _NUM + b"$")


def _in_int32(digits: bytes) -> bool:
    """``|int(digits)| < 2^31``, decided from the digits (no int of a 10^6-digit field)."""
    body = digits.lstrip(b"-").lstrip(b"0")
    return len(body) < 10 or (len(body) == 10 and int(body) < 2**31)


def to_firmware_axes(sensor: str, counts_sensor: np.ndarray) -> np.ndarray:
    """(N, 3) sensor-frame counts -> the firmware's (X, Y, Z) values for ``sensor`` 'A'/'M'/'G'."""
    return np.asarray(counts_sensor, dtype=np.int64)[:, _PERM] * _SIGN[sensor]


def from_firmware_axes(sensor: str, values: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_firmware_axes` (the map is its own inverse up to the signs)."""
    return (np.asarray(values, dtype=np.int64) * _SIGN[sensor])[:, _PERM]


def format_frames(t_us: np.ndarray | None, acc_counts, mag_counts, gyro_counts) -> bytes:
    """Razor AHRS ``#osrt`` frames (bytes, CR LF), optionally prefixed with host times.

    Parameters
    ----------
    t_us : (N,) int64 or None
        Host receive time of each frame [Unix microseconds]; None: no prefix (the firmware's bytes).
    acc_counts, mag_counts, gyro_counts : (N, 3) integer
        Sensor-frame counts (ADXL345, HMC5883L, ITG-3200).
    """
    a = to_firmware_axes("A", acc_counts).tolist()
    m = to_firmware_axes("M", mag_counts).tolist()
    g = to_firmware_axes("G", gyro_counts).tolist()
    if t_us is None:
        prefixes = [b""] * len(a)
    else:
        sec, usec = np.divmod(np.asarray(t_us, dtype=np.int64), 1_000_000)
        prefixes = [b"%d.%06d," % (s, u) for s, u in zip(sec.tolist(), usec.tolist())]
    out = []
    for p, (ax, ay, az), (mx, my, mz), (gx, gy, gz) in zip(prefixes, a, m, g):
        out.append(
            b"%s#A-R=%d.00,%d.00,%d.00\r\n%s#M-R=%d.00,%d.00,%d.00\r\n"
            b"%s#G-R=%d.00,%d.00,%d.00\r\n" % (p, ax, ay, az, p, mx, my, mz, p, gx, gy, gz)
        )
    return b"".join(out)


def stream_frames(stream: ImuStream) -> bytes:
    """The 9-axis frames of a synthetic stream (``meta['mag_counts']``; host times from
    ``meta['t_us']`` or ``t_s``)."""
    if "mag_counts" not in stream.meta:
        raise ValueError("the stream has no magnetometer counts (profile without [magnetometer])")
    t_us = stream.meta.get("t_us")
    if t_us is None:
        t_us = np.round(np.asarray(stream.t_s) * 1e6).astype(np.int64)
    return format_frames(t_us, stream.acc_counts, stream.meta["mag_counts"], stream.gyro_counts)


@reads("Razor AHRS file")
def read_razor_ahrs(
    path, *, skip_bad_lines: bool = False, mag_counts_per_uT: float = MAG_COUNTS_PER_UT
) -> ImuStream:
    """Read a Razor AHRS ``#osrt`` text recording (with or without host-time prefixes).

    Parameters
    ----------
    path : str or Path
    skip_bad_lines : bool
        Drop malformed lines and incomplete frames (counted by reason in ``meta['bad_lines']``) instead of
        raising.
    mag_counts_per_uT : float
        HMC5883L gain [LSB/uT] (default the firmware's 1090 LSB/Gauss).

    Returns
    -------
    ImuStream
        ``acc_counts``, ``gyro_counts`` and ``meta['mag_counts']`` in the sensor frame;
        ``mag_uT`` with NaN on overflowed axes (``meta['mag_overflows']`` counts them).

    Raises
    ------
    FormatError
        A malformed line or a frame out of order (file and line named), unless skipped.
    UserError
        Calibrated (``#A-C=``) or angle (``#YPR=``) output, or no frame at all.
    """
    with open_input(path, "Razor AHRS file") as fh:
        data = fh.read()
    return read_razor_ahrs_bytes(
        data, str(path), skip_bad_lines=skip_bad_lines, mag_counts_per_uT=mag_counts_per_uT
    )


@reads("Razor AHRS file", "name")
def read_razor_ahrs_bytes(
    data: bytes,
    name: str = "<bytes>",
    *,
    skip_bad_lines: bool = False,
    mag_counts_per_uT: float = MAG_COUNTS_PER_UT,
) -> ImuStream:
    """:func:`read_razor_ahrs` on bytes in memory; errors name ``name``."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    frames_t, vals = [], {"A": [], "M": [], "G": []}
    pending: list = []
    bad: dict[str, int] = {}  # reason -> lines skipped, like the other text readers'
    timed = None
    for no, raw in enumerate(data.split(b"\n"), start=1):
        line = raw.rstrip(b"\r")
        if not line:
            continue
        if b"#YPR=" in line:
            raise UserError(
                "angle output (#YPR=, the firmware's own attitude), not sensor data: "
                "record with the firmware's #osrt mode",
                path=name,
                line=no,
            )
        mt = _LINE.match(line)
        if mt and mt.group(3) == b"C":
            raise UserError(
                "calibrated output (#osct): its units depend on the calibration "
                "constants compiled into that board's firmware; record the raw "
                "#osrt mode instead",
                path=name,
                line=no,
            )
        expected = "AMG"[len(pending)]
        problem = None
        if mt is None:
            problem = ("not a Razor AHRS #osrt line", "malformed")
        elif mt.group(2).decode() != expected:
            problem = (f"expected a #{expected}-R= line here (frames are #A, #M, #G)", "order")
        elif any(not v.endswith(b".00") for v in mt.group(4, 5, 6)):
            problem = ("raw values must be whole counts (x.00)", "non_integer")
        elif not all(_in_int32(v[:-3]) for v in mt.group(4, 5, 6)):  # as the $SFIMU reader
            problem = ("a count beyond the 32-bit range", "out_of_range")
        elif timed is not None and (mt.group(1) is not None) != timed:
            problem = ("lines with and without host times mixed", "malformed")
        elif pending and mt.group(1) != pending[0][0]:
            problem = ("the three lines of a frame must carry the same host time", "malformed")
        if problem is not None:
            if not skip_bad_lines:
                raise FormatError(
                    problem[0],
                    path=name,
                    line=no,
                    reason_code=problem[1],
                    text=line.decode("ascii", errors="replace"),
                )
            bad[problem[1]] = bad.get(problem[1], 0) + 1
            if pending:  # the good lines of the frame it broke go too
                bad["incomplete_frame"] = bad.get("incomplete_frame", 0) + len(pending)
            pending = []
            continue
        timed = mt.group(1) is not None
        pending.append((mt.group(1), mt.group(2).decode(), [int(v[:-3]) for v in mt.group(4, 5, 6)]))
        if len(pending) == 3:
            frames_t.append(pending[0][0])
            for _, sensor, v in pending:
                vals[sensor].append(v)
            pending = []
    if pending:
        if not skip_bad_lines:
            raise FormatError("the file ends inside a frame", path=name, reason_code="truncated")
        bad["truncated"] = bad.get("truncated", 0) + len(pending)
    n = len(frames_t)
    if n == 0:
        raise UserError("no complete Razor AHRS #osrt frame (#A-R=, #M-R=, #G-R= lines)", path=name)
    if timed:
        t_s = np.array([float(t) for t in frames_t])
        if np.any(np.diff(t_s) < 0):
            bad_i = int(np.argmax(np.diff(t_s) < 0)) + 1
            raise UserError(f"host time goes backwards at frame {bad_i + 1}", path=name)
    else:
        t_s = np.arange(n) * FRAME_PERIOD_S
    acc = from_firmware_axes("A", np.array(vals["A"]).reshape(n, 3))
    gyro = from_firmware_axes("G", np.array(vals["G"]).reshape(n, 3))
    mag_fw = np.array(vals["M"]).reshape(n, 3)
    mag = from_firmware_axes("M", mag_fw)
    mag_uT = mag / mag_counts_per_uT
    over = (mag_fw == MAG_OVERFLOW)[:, _PERM]  # in the sensor frame's column order
    mag_uT[over] = np.nan
    meta = {
        "format": "razor_ahrs_osrt",
        "mag_counts": mag,
        "mag_counts_per_uT": mag_counts_per_uT,
        "mag_overflows": int(over.sum()),
        "bad_lines": bad,
        "host_times": bool(timed),
        "acc_m_s2_per_count": ACC_M_S2_PER_COUNT,
        "gyro_rad_s_per_count": GYRO_RAD_S_PER_COUNT,
    }
    if timed:
        meta["t_us"] = np.array([int(t.replace(b".", b"")) for t in frames_t], dtype=np.int64)
    return ImuStream(
        t_s=t_s,
        acc_m_s2=acc * ACC_M_S2_PER_COUNT,
        gyro_rad_s=gyro * GYRO_RAD_S_PER_COUNT,
        acc_counts=acc,
        gyro_counts=gyro,
        source=str(name),
        meta=meta,
        mag_uT=mag_uT,
    )


@writes("Razor AHRS file")
def write_razor_ahrs(path, stream: ImuStream, *, force: bool = False) -> None:
    """Write a stream with magnetometer counts as a host-timed ``#osrt`` file, atomically."""
    from imusim.core.atomic import write_bytes_atomic

    write_bytes_atomic(Path(path), stream_frames(stream), force=force)


__all__ = [
    "FRAME_PERIOD_S",
    "MAG_COUNTS_PER_UT",
    "MAG_OVERFLOW",
    "MARKERS",
    "format_frames",
    "from_firmware_axes",
    "read_razor_ahrs",
    "read_razor_ahrs_bytes",
    "stream_frames",
    "to_firmware_axes",
    "write_razor_ahrs",
]
