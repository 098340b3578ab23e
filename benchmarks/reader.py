"""Razor reader: :func:`imusim.formats.razor.read_razor` against a per-line Python parser.

Targets (issue 7): >= 1 M lines/s with checksum verification (the reader always verifies), and
>= 10x a per-line Python parser written the way the course script reads files. That parser,
:func:`course_parse`, is written here: ``for line in open(path)``, ``line.replace('*', ',')
.split(',')``, ``float(csv[0])``, ``int(csv[2..7])``, one tuple per line appended to a list. The
course script checks no checksum; the fair comparison adds one per line (XOR of the characters
between ``$`` and ``*`` against the hex field), so both are reported. The ceiling row is the
plain read of the file's bytes. The Python parser runs on the first lines of the same file and
is scaled per line.
"""

from __future__ import annotations

import functools
import operator
import tempfile
from pathlib import Path

from benchmarks.core import (
    Target,
    benchmark,
    interleaved_median_times,
    make_row,
    median_time,
    require_module,
    speedup,
)
from benchmarks.synthetic import write_razor_file

AREA = "reader"


def course_parse(path, max_lines: int, *, verify_checksum: bool) -> list[tuple]:
    """The course script's parser: (t, ax, ay, az, gx, gy, gz) per line, first ``max_lines``.

    Parameters
    ----------
    path : path of a Razor ``$SFIMU`` file
    max_lines : int
    verify_checksum : bool
        Also compare the XOR of the characters between ``$`` and ``*`` with the hex field
        (ValueError on a mismatch), as the project's reader does.
    """
    out = []
    xor = operator.xor
    with open(path) as f:
        for i, line in enumerate(f):
            if i >= max_lines:
                break
            csv = line.replace("*", ",").split(",")
            ts = float(csv[0])
            ax, ay, az = int(csv[2]), int(csv[3]), int(csv[4])
            gx, gy, gz = int(csv[5]), int(csv[6]), int(csv[7])
            if verify_checksum:
                body = line[line.index("$") + 1 : line.index("*")]
                if functools.reduce(xor, body.encode("ascii"), 0) != int(csv[8], 16):
                    raise ValueError(f"checksum mismatch on line {i + 1}")
            out.append((ts, ax, ay, az, gx, gy, gz))
    return out


def _read_bytes(path) -> int:
    with open(path, "rb") as fh:
        return len(fh.read())


@benchmark(AREA, "Razor reader vs course-style per-line parser")
def bench_reader(quick: bool):
    razor = require_module("imusim.formats.razor")
    n_lines = 200_000 if quick else 1_000_000
    n_python = 100_000 if quick else 200_000
    repeats = 3 if quick else 5
    with tempfile.TemporaryDirectory(prefix="imu-bench-") as d:
        path = Path(d) / "bench.txt"
        _, size = write_razor_file(path, n_lines)
        razor.read_razor(path)  # compile / load the cached scanner, warm the page cache
        # timed in turn (reader, parser, parser + checksum, ...): load changes hit all alike
        (t_read, t_plain, t_cs), (times_read, times_plain, times_cs) = interleaved_median_times(
            [
                lambda: razor.read_razor(path),
                lambda: course_parse(path, n_python, verify_checksum=False),
                lambda: course_parse(path, n_python, verify_checksum=True),
            ],
            repeats,
            warmup=0,
        )
        t_bytes, _ = median_time(lambda: _read_bytes(path), repeats)
        breakdown = _stage_breakdown(razor, path, 3)
    reader = n_lines / t_read
    plain = n_python / t_plain
    with_cs = n_python / t_cs
    ceiling = n_lines / t_bytes
    ns = 1e9 / reader
    limit = f"{ns:.0f} ns/line in read_razor" + (f" ({breakdown})" if breakdown else "")
    common = dict(
        unit="lines/s",
        details={"lines": n_lines, "bytes": size, "read_s": times_read, "breakdown": breakdown},
    )
    note_py = f"Python parser timed on the first {n_python:,} of {n_lines:,} lines, per line"
    return [
        make_row(
            AREA,
            "read_razor, checksums verified",
            value=reader,
            peer="file bytes read (ceiling)",
            peer_value=ceiling,
            ratio=speedup(reader, ceiling),
            ratio_meaning="fraction of ceiling",
            target=Target("value", ">=", 1e6, ">= 1 M lines/s"),
            limited_by=limit,
            note=f"{n_lines:,} lines, {size / 1e6:.0f} MB file",
            **common,
        ),
        make_row(
            AREA,
            "read_razor vs course parser (no checksum)",
            value=reader,
            peer="course per-line parser",
            peer_value=plain,
            ratio=speedup(reader, plain),
            ratio_meaning="speed-up",
            target=Target("ratio", ">=", 10, ">= 10x"),
            limited_by=limit,
            note=note_py,
            **{**common, "details": {**common["details"], "python_s": times_plain}},
        ),
        make_row(
            AREA,
            "read_razor vs course parser + checksum",
            value=reader,
            peer="course parser + checksum",
            peer_value=with_cs,
            ratio=speedup(reader, with_cs),
            ratio_meaning="speed-up",
            target=Target("ratio", ">=", 10, ">= 10x"),
            limited_by=limit,
            note=note_py + "; both verify checksums",
            **{**common, "details": {**common["details"], "python_s": times_cs}},
        ),
    ]


def _stage_breakdown(razor, path, repeats: int) -> str:
    """Where read_razor's time goes: the compiled one-pass line scanner on the file's bytes in
    memory (output arrays allocated once, outside the timing) against the whole public read.

    Uses the module's private scanner if it still has one with the known signature; '' if not
    (the breakdown is a diagnosis, not a target)."""
    import numpy as np

    scan, out_cls = getattr(razor, "_scan_lines", None), getattr(razor, "_Out", None)
    if scan is None or out_cls is None:
        return ""
    try:
        buf = np.frombuffer(Path(path).read_bytes(), dtype=np.uint8)
        out = out_cls(len(buf) // 23 + 2)
        result = {}

        def kernel():
            result["r"] = scan(
                buf,
                0,
                len(buf),
                True,
                -np.inf,
                0,
                0,
                out.t,
                out.counts,
                out.acc,
                out.gyro,
                razor.ACC_M_S2_PER_COUNT,
                razor.GYRO_RAD_S_PER_COUNT,
                np.zeros(16, dtype=np.int64),
                np.zeros(8, dtype=np.int64),
            )

        t_scan, _ = median_time(kernel, repeats)
        t_total, _ = median_time(lambda: razor.read_razor(path), repeats)
        n = int(result["r"][2])  # lines scanned
    except Exception:  # noqa: BLE001 - private API changed: no breakdown
        return ""
    n_bytes = len(buf)
    return (
        f"one-pass scanner _scan_lines {t_scan / n * 1e9:.0f} ns/line = "
        f"{t_scan / n_bytes * 1e9:.2f} ns/byte, {t_scan / t_total:.0%} of the time; the rest "
        "is reading the file into the block buffer and first touches of the output arrays"
    )
