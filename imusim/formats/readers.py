"""The text IMU formats (Razor ``$SFIMU``, VectorNav ``$VNQMR``, Razor AHRS ``#osrt``), read once:
the sentence in the first bytes picks the reader. :mod:`imusim.formats.recording` is the door for
every format; this module is its text part.

The file is opened once and read once, front to back: the format is sniffed from a prefix that
is then handed to the reader with the rest of the same handle, so standard input and pipes lose
nothing (``cat rec.txt | imu-testbench estimate /dev/stdin ...``).
"""

from __future__ import annotations

import io
import os

from imusim.core.errors import open_input
from imusim.formats.boundary import reads
from imusim.core.types import ImuStream
from imusim.formats.razor import read_razor_fh
from imusim.formats.razor_ahrs import MARKERS as RAZOR_AHRS_MARKERS
from imusim.formats.razor_ahrs import read_razor_ahrs_bytes
from imusim.formats.vectornav import read_vnqmr_fh

SNIFF_BYTES = 1024


class PrefixedInput(io.RawIOBase):
    """A binary input that first returns ``head`` (bytes already read from ``fh``), then the
    rest of ``fh``: sniffing a format without reading the input twice."""

    def __init__(self, head: bytes, fh):
        super().__init__()
        self._head = memoryview(head)
        self._fh = fh

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        if not len(self._head):
            return self._fh.readinto(b)
        n = min(len(b), len(self._head))
        b[:n] = self._head[:n]
        self._head = self._head[n:]
        if n == len(b):
            return n
        # the rest of this read from the file: a block reader then sees the blocks a direct
        # read of the file gives (the same block boundaries, so the same block-wise sums)
        more = self._fh.readinto(memoryview(b)[n:])
        return n + (more or 0)

    def fileno(self) -> int:
        return self._fh.fileno()


def _read_head(fh, n: int) -> bytes:
    """Up to ``n`` bytes from ``fh`` (fewer only at the end of the input: a pipe may deliver
    them in pieces)."""
    parts, got = [], 0
    while got < n:
        part = fh.read(n - got)
        if not part:
            break
        parts.append(part)
        got += len(part)
    return b"".join(parts)


def sniff_bytes(head: bytes) -> str:
    """'razor', 'vnqmr' or 'razor_ahrs' from the first bytes of a file; 'razor' when nothing
    tells."""
    if b"$VNQMR" in head:
        return "vnqmr"
    if b"$SFIMU" not in head and any(m in head for m in RAZOR_AHRS_MARKERS):
        return "razor_ahrs"
    return "razor"


def sniff_format(path) -> str:
    """:func:`sniff_bytes` of the first kilobyte."""
    with open_input(path, "IMU file") as fh:
        return sniff_bytes(_read_head(fh, SNIFF_BYTES))


def read_text_imu(
    fmt: str, fh, head: bytes, path, *, skip_bad_lines: bool = False, keep_counts: bool = True
) -> ImuStream:
    """Read the text format ``fmt`` from ``fh``, whose first bytes ``head`` were already read."""
    src = PrefixedInput(head, fh)
    if fmt == "vnqmr":
        return read_vnqmr_fh(io.BufferedReader(src), path, skip_bad_lines=skip_bad_lines)
    if fmt == "razor_ahrs":
        # the reader parses the whole text at once: the rest of the same handle, so a pipe works
        return read_razor_ahrs_bytes(head + fh.read(), str(path), skip_bad_lines=skip_bad_lines)
    try:
        size = os.fstat(fh.fileno()).st_size
    except OSError:
        size = 0
    return read_razor_fh(src, path, size=size, skip_bad_lines=skip_bad_lines, keep_counts=keep_counts)


@reads("IMU file")
def read_imu_file(path, *, skip_bad_lines: bool = False, keep_counts: bool = True) -> ImuStream:
    """Read a Razor ``$SFIMU``, VectorNav ``$VNQMR`` or Razor AHRS ``#osrt`` (9-axis) file into an
    :class:`ImuStream`; the input is read once (a pipe or standard input works).
    ``keep_counts=False``: no raw counts (t, acc, gyro only: 56 bytes a sample)."""
    with open_input(path, "IMU file") as fh:
        head = _read_head(fh, SNIFF_BYTES)
        return read_text_imu(
            sniff_bytes(head), fh, head, path, skip_bad_lines=skip_bad_lines, keep_counts=keep_counts
        )
