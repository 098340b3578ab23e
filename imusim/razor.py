"""The SparkFun Razor IMU text format of the SDU firmware: ``$SFIMU`` lines.

Every line is ``<t>,$SFIMU,<ax>,<ay>,<az>,<gx>,<gy>,<gz>*<CS>\\r\\n`` (DESIGN.md section 4):

* ``<t>``: host receive time, Unix seconds, 6 decimals;
* ``ax..gz``: signed integer counts;
* ``<CS>``: two hex digits, XOR of every character strictly between ``$`` and ``*``.

Course conversions (parameters here): acc [m/s^2] = counts / 1000 * 4 * 9.82 (4 mg per count, g
taken as 9.82); gyro [rad/s] = counts / 14.375 * pi / 180 (ITG-3200, 14.375 counts per deg/s).

The reader is a compiled byte-level scanner (numba): no Python loop per line, > 1 M lines/s with
checksum verification. It reads in blocks, so a file of any size streams through
:func:`iter_razor_chunks` in bounded memory. Strict by default: the first bad line raises a
:class:`~imusim.errors.FormatError` naming file, line number, reason and the line itself;
``skip_bad_lines=True`` skips bad lines and counts them by reason in ``stream.meta['bad_lines']``.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from imusim.errors import FormatError, UserError, open_input
from imusim.types import ImuStream

ACC_M_S2_PER_COUNT = 4.0 / 1000.0 * 9.82
GYRO_RAD_S_PER_COUNT = math.pi / 180.0 / 14.375

SENTENCE = b"$SFIMU"

# Status codes of the scanner, one per line.
OK = 0
REASONS = {
    1: ("malformed", "malformed line (expected t,$SFIMU,ax,ay,az,gx,gy,gz*CS)"),
    2: ("non_numeric", "non-numeric count field"),
    3: ("checksum", "checksum mismatch"),
    4: ("bad_timestamp", "bad timestamp (expected decimal seconds)"),
    5: ("out_of_range", "count out of range (|count| >= 2^31)"),
    6: ("bad_bytes", "NUL, control or non-ASCII byte in line"),
    7: ("time_backwards", "timestamp goes backwards"),
    8: ("empty_line", "empty line"),
}
_NEEDS_PYTHON_FLOAT = 9  # timestamp with more digits than a double holds exactly: parsed in Python

_BLOCK_BYTES = 32 * 1024 * 1024
_MAX_EXACT_MANTISSA = 2**53


@numba.njit(cache=True, nogil=True)
def _parse_int(buf, i, end):
    """Parse -?[0-9]+ starting at i; returns (value, next_index, status).

    All digits are consumed (leading zeros do not count toward the size); status 5 when the
    magnitude is >= 2^31, 2 when there is no digit.
    """
    neg = False
    if i < end and buf[i] == 45:  # '-'
        neg = True
        i += 1
    start = i
    v = 0
    big = False
    while i < end and 48 <= buf[i] <= 57:
        if not big:
            v = v * 10 + (buf[i] - 48)
            if v >= 2147483648:
                big = True
        i += 1
    if i == start:
        return 0, i, 2
    if big:
        return 0, i, 5
    return (-v if neg else v), i, 0


@numba.njit(cache=True, nogil=True)
def _hexval(c):
    if 48 <= c <= 57:
        return c - 48
    if 65 <= c <= 70:
        return c - 55
    if 97 <= c <= 102:
        return c - 87
    return -1


@numba.njit(cache=True, nogil=True)
def _scan(buf, line_starts, line_ends, prev_t, t_out, counts_out, status_out, aux_out):
    """Scan each line [start, end) of buf (line ending already excluded).

    Returns the last good timestamp, for the backwards check across blocks.
    """
    sentence = np.array([36, 83, 70, 73, 77, 85], dtype=np.uint8)  # $SFIMU
    n = line_starts.shape[0]
    for k in range(n):
        s = line_starts[k]
        e = line_ends[k]
        if e > s and buf[e - 1] == 13:  # CR of CR LF
            e -= 1
        aux_out[k] = -1
        if e == s:
            status_out[k] = 8
            continue
        bad = False
        for j in range(s, e):
            c = buf[j]
            if c < 32 or c > 126:
                bad = True
                break
        if bad:
            status_out[k] = 6
            continue
        # timestamp: [0-9]+(.[0-9]+)?
        i = s
        mant = 0
        ndig = 0
        nfrac = 0
        seen_dot = False
        while i < e and buf[i] != 44:
            c = buf[i]
            if 48 <= c <= 57:
                if ndig < 18:
                    mant = mant * 10 + (c - 48)
                ndig += 1
                if seen_dot:
                    nfrac += 1
            elif c == 46 and not seen_dot and ndig > 0:  # a digit must come before the dot
                seen_dot = True
            else:
                ndig = -1
                break
            i += 1
        if ndig <= 0 or (seen_dot and nfrac == 0):
            status_out[k] = 4
            continue
        if i >= e:
            status_out[k] = 1
            continue
        if ndig > 17 or mant >= 9007199254740992:
            status_out[k] = 9
            t = np.nan
        else:
            t = mant / (10.0 ** nfrac)
        i += 1  # ','
        dollar = i
        if e - i < 7:
            status_out[k] = 1
            continue
        ok = True
        for j in range(6):
            if buf[i + j] != sentence[j]:
                ok = False
                break
        if not ok or buf[i + 6] != 44:
            status_out[k] = 1
            continue
        i += 7
        st = 0
        for f in range(6):
            v, i, st = _parse_int(buf, i, e)
            if st == 2:
                break
            # what ends the field: ',' after the first five, '*' after the sixth
            want = 44 if f < 5 else 42
            other = 42 if f < 5 else 44
            if i < e and buf[i] != want and buf[i] != other:
                st = 2  # junk after the digits: the field is not an integer
                break
            if st == 5:
                break  # a well-formed integer, too large
            if i >= e or buf[i] != want:
                st = 1  # a field missing (early '*' or end) or one too many (',' after the sixth)
                break
            counts_out[k, f] = v
            if f < 5:
                i += 1
        if st != 0:
            status_out[k] = st
            continue
        star = i
        if e - star != 3:
            status_out[k] = 1
            continue
        h1 = _hexval(buf[star + 1])
        h2 = _hexval(buf[star + 2])
        if h1 < 0 or h2 < 0:
            status_out[k] = 3
            continue
        x = 0
        for j in range(dollar + 1, star):
            x ^= buf[j]
        aux_out[k] = x
        if x != h1 * 16 + h2:
            status_out[k] = 3
            continue
        t_out[k] = t
        if status_out[k] == 9:
            continue  # timestamp order is checked in Python for this rare case
        if t < prev_t:
            status_out[k] = 7  # t_out[k] is kept: the slow path redoes the order check
            continue
        status_out[k] = 0
        prev_t = t
    return prev_t


@dataclass
class ReadStats:
    """Line bookkeeping of one read: ``lines`` read, ``good`` kept, ``bad`` counted by reason."""

    lines: int = 0
    good: int = 0
    bad: Counter | None = None

    def __post_init__(self):
        if self.bad is None:
            self.bad = Counter()

    @property
    def bad_total(self) -> int:
        return sum(self.bad.values())


def _open_checked(path: Path):
    return open_input(path, "Razor file")


def _line_text(raw: bytes) -> str:
    return raw.rstrip(b"\r\n").decode("latin-1")


def _iter_blocks(fh, block_bytes: int) -> Iterator[tuple[np.ndarray, bool]]:
    """Yield (buffer ending at a line end or at EOF, is_last)."""
    carry = b""
    while True:
        chunk = fh.read(block_bytes)
        if not chunk:
            if carry:
                yield np.frombuffer(carry, dtype=np.uint8), True
            return
        data = carry + chunk
        cut = data.rfind(b"\n")
        if cut < 0:
            carry = data
            continue
        carry = data[cut + 1:]
        yield np.frombuffer(data[: cut + 1], dtype=np.uint8), False


def iter_razor_chunks(path, *, skip_bad_lines: bool = False,
                      acc_m_s2_per_count: float = ACC_M_S2_PER_COUNT,
                      gyro_rad_s_per_count: float = GYRO_RAD_S_PER_COUNT,
                      block_bytes: int = _BLOCK_BYTES,
                      stats: ReadStats | None = None) -> Iterator[ImuStream]:
    """Stream a Razor file as consecutive :class:`ImuStream` blocks (bounded memory).

    ``stats`` (if given) is filled in as blocks are read. Raises :class:`FormatError` on the first
    bad line unless ``skip_bad_lines``; :class:`UserError` for a missing or empty file.
    """
    path = Path(path)
    stats = stats if stats is not None else ReadStats()
    prev_t = -np.inf
    line_no0 = 0  # lines before this block
    first = True
    with _open_checked(path) as fh:
        for buf, _is_last in _iter_blocks(fh, block_bytes):
            if first:
                first = False
                if buf[:3].tobytes() == b"\xef\xbb\xbf":  # UTF-8 byte-order mark
                    buf = buf[3:]
            nl = np.flatnonzero(buf == 10)
            ends = nl.astype(np.int64)
            if len(buf) and (len(nl) == 0 or nl[-1] != len(buf) - 1):
                ends = np.append(ends, len(buf))  # last line without line ending
            starts = np.empty_like(ends)
            if len(ends):
                starts[0] = 0
                starts[1:] = ends[:-1] + 1
            n = len(ends)
            t = np.empty(n)
            counts = np.empty((n, 6), dtype=np.int64)
            status = np.zeros(n, dtype=np.int8)
            aux = np.empty(n, dtype=np.int64)
            prev_block = prev_t
            prev_t = _scan(buf, starts, ends, prev_t, t, counts, status, aux)
            slow = np.flatnonzero(status == _NEEDS_PYTHON_FLOAT)
            if len(slow):
                prev_t = _fix_long_timestamps(buf, starts, ends, status, t, slow, prev_block)
            bad = np.flatnonzero(status != OK)
            if len(bad):
                if not skip_bad_lines:
                    k = int(bad[0])
                    code = int(status[k])
                    raw = buf[starts[k]:ends[k]].tobytes()
                    reason = REASONS[code][1]
                    if code == 3 and aux[k] >= 0:
                        reason += f" (computed {aux[k]:02X})"
                    raise FormatError(reason, path=path, line=line_no0 + k + 1,
                                      reason_code=REASONS[code][0], text=_line_text(raw))
                codes, cnt = np.unique(status[bad], return_counts=True)
                for c, m in zip(codes, cnt):
                    stats.bad[REASONS[int(c)][0]] += int(m)
                if "first_bad" not in stats.__dict__:
                    k = int(bad[0])
                    stats.__dict__["first_bad"] = (line_no0 + k + 1, REASONS[int(status[k])][1])
            good = status == OK
            stats.lines += n
            stats.good += int(good.sum())
            line_no0 += n
            c = counts[good]
            if len(c) == 0:
                continue
            c32 = c.astype(np.int32)
            yield ImuStream(
                t_s=t[good],
                acc_m_s2=c32[:, :3] * acc_m_s2_per_count,
                gyro_rad_s=c32[:, 3:] * gyro_rad_s_per_count,
                acc_counts=c32[:, :3],
                gyro_counts=c32[:, 3:],
                source=str(path),
                meta={"format": "razor_sfimu"},
            )
    if stats.lines == 0:
        raise UserError("file is empty: no $SFIMU lines", path=path)


def _fix_long_timestamps(buf, starts, ends, status, t, idx, prev_t: float) -> float:
    """Timestamps with more digits than a double holds exactly: parse with Python's float, then
    redo the backwards check for the whole block in order, starting from ``prev_t`` (the last
    good timestamp before the block). Returns the last good timestamp of the block."""
    for k in idx:
        raw = buf[starts[k]:ends[k]].tobytes().split(b",", 1)[0]
        t[k] = float(raw)  # the scanner checked the grammar [0-9]+(.[0-9]+)?
        status[k] = OK if math.isfinite(t[k]) else 4  # e.g. 400 digits: inf
    prev = prev_t
    for k in range(len(status)):
        if status[k] == OK or status[k] == 7:
            if t[k] < prev:
                status[k] = 7
            else:
                status[k] = OK
                prev = t[k]
    return prev


def read_razor(path, *, skip_bad_lines: bool = False,
               acc_m_s2_per_count: float = ACC_M_S2_PER_COUNT,
               gyro_rad_s_per_count: float = GYRO_RAD_S_PER_COUNT,
               block_bytes: int = _BLOCK_BYTES) -> ImuStream:
    """Read a whole Razor ``$SFIMU`` file into one :class:`ImuStream`.

    ``stream.meta['bad_lines']`` maps reason -> count (empty in strict mode, which raises on the
    first bad line instead), ``stream.meta['lines']`` is the number of lines read.
    """
    stats = ReadStats()
    parts = list(iter_razor_chunks(path, skip_bad_lines=skip_bad_lines,
                                   acc_m_s2_per_count=acc_m_s2_per_count,
                                   gyro_rad_s_per_count=gyro_rad_s_per_count,
                                   block_bytes=block_bytes, stats=stats))
    if not parts:
        first = stats.__dict__.get("first_bad")
        detail = f"; first bad line {first[0]}: {first[1]}" if first else ""
        raise UserError(f"no valid $SFIMU line ({stats.bad_total} bad lines: "
                        f"{dict(stats.bad)}){detail}", path=path)
    stream = parts[0] if len(parts) == 1 else _concat(parts)
    stream.meta.update({
        "lines": stats.lines,
        "bad_lines": dict(stats.bad),
        "acc_m_s2_per_count": acc_m_s2_per_count,
        "gyro_rad_s_per_count": gyro_rad_s_per_count,
    })
    return stream


def _concat(parts: list[ImuStream]) -> ImuStream:
    return ImuStream(
        t_s=np.concatenate([p.t_s for p in parts]),
        acc_m_s2=np.concatenate([p.acc_m_s2 for p in parts]),
        gyro_rad_s=np.concatenate([p.gyro_rad_s for p in parts]),
        acc_counts=np.concatenate([p.acc_counts for p in parts]),
        gyro_counts=np.concatenate([p.gyro_counts for p in parts]),
        source=parts[0].source, meta=dict(parts[0].meta),
    )


# ----------------------------------------------------------------------------- writing


def checksum(body: bytes) -> int:
    """XOR of all bytes of ``body`` (the characters strictly between ``$`` and ``*``)."""
    x = 0
    for b in body:
        x ^= b
    return x


def format_lines(t_s, acc_counts, gyro_counts) -> bytes:
    """Format samples as ``$SFIMU`` lines (bytes, CR LF endings).

    Parameters
    ----------
    t_s : (N,) float
        Timestamps [s], >= 0; written with 6 decimals (rounded to the microsecond).
    acc_counts, gyro_counts : (N, 3) integer
        Raw counts.
    """
    t = np.asarray(t_s, dtype=np.float64)
    counts = np.column_stack([np.asarray(acc_counts), np.asarray(gyro_counts)])
    if len(t) == 0:
        return b""
    if not np.all(np.isfinite(t)) or np.any(t < 0):
        raise ValueError("timestamps must be finite and >= 0")
    if counts.shape != (len(t), 6):
        raise ValueError(f"counts must be (N, 3) each, got {counts.shape}")
    if not np.array_equal(counts, np.round(counts)):
        raise ValueError("counts must be integers")
    t_us = np.round(t * 1e6).astype(np.int64)
    sec, usec = np.divmod(t_us, 1_000_000)
    ci = counts.astype(np.int64).tolist()
    bodies = [f"SFIMU,{a},{b},{c},{d},{e},{f}".encode("ascii") for a, b, c, d, e, f in ci]
    lengths = np.fromiter((len(b) for b in bodies), dtype=np.int64, count=len(bodies))
    flat = np.frombuffer(b"".join(bodies), dtype=np.uint8)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    cs = np.bitwise_xor.reduceat(flat, offsets)
    return b"".join(
        b"%d.%06d,$%s*%02X\r\n" % (s, u, body, x)
        for s, u, body, x in zip(sec.tolist(), usec.tolist(), bodies, cs.tolist())
    )


def write_razor(dest, t_s, acc_counts, gyro_counts) -> int:
    """Write (or append to an open binary file) ``$SFIMU`` lines; returns the bytes written.

    ``dest`` is a path (created or truncated: callers guard against overwriting, see
    :mod:`imusim.dataset`) or a binary file object.
    """
    data = format_lines(t_s, acc_counts, gyro_counts)
    if isinstance(dest, (str, os.PathLike)):
        with open(dest, "wb") as fh:
            fh.write(data)
    else:
        dest.write(data)
    return len(data)


def write_stream(dest, stream: ImuStream) -> int:
    """Write an :class:`ImuStream` that carries counts (a synthetic or a read Razor stream)."""
    if stream.acc_counts is None or stream.gyro_counts is None:
        raise ValueError("stream has no integer counts to write")
    return write_razor(dest, stream.t_s, stream.acc_counts, stream.gyro_counts)


def read_razor_bytes(data: bytes, name: str = "<bytes>", **kw) -> ImuStream:
    """Read Razor lines from memory (tests, pipes). Same rules as :func:`read_razor`."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "data.txt"
        p.write_bytes(data)
        try:
            s = read_razor(p, **kw)
        except FormatError as exc:
            err = FormatError(exc.reason, path=name, line=exc.line, reason_code=exc.reason_code)
            err.text = exc.text
            raise err from None
        except UserError as exc:
            raise UserError(exc.reason, path=name, line=exc.line) from None
    s.source = name
    return s


__all__ = [
    "ACC_M_S2_PER_COUNT", "GYRO_RAD_S_PER_COUNT", "REASONS", "ReadStats", "checksum",
    "format_lines", "iter_razor_chunks", "read_razor", "read_razor_bytes", "write_razor",
    "write_stream",
]
