"""``imu-testbench plot FILE [-o PNG] [--window A:B]``: a recording's raw channels over time."""

from __future__ import annotations

import sys
from pathlib import Path

from imusim.cli._options import parse_window
from imusim.core.errors import UsageError

NAME = "plot"
HELP = "plot a recording's raw accelerometer, gyroscope and magnetometer (when present) against time"


def add_arguments(p) -> None:
    p.add_argument(
        "file",
        help="a recording in any supported format (Razor, VectorNav, CSV, EuRoC, ROS 2 bag, ULog, "
        "BROAD) or a dataset's NAME.json",
    )
    p.add_argument(
        "-o", "--out", default=None, metavar="PNG", help="PNG to write (default: ./<name>_raw.png)"
    )
    p.add_argument(
        "--window", metavar="A:B", default=None, help="show only A <= t - t0 <= B [s from the first sample]"
    )
    p.add_argument("--force", action="store_true", help="overwrite the PNG")
    p.add_argument("--skip-bad-lines", action="store_true", help="skip malformed input lines")


def run(args) -> int:
    from imusim.core.atomic import check_replaceable, write_bytes_atomic
    from imusim.formats.recording import read_recording
    from imusim.viz.recording import recording_png

    window = parse_window(args.window)
    src = Path(args.file)
    out = Path(args.out) if args.out else Path(f"{src.name.split('.')[0] or 'recording'}_raw.png")
    if out.suffix.lower() != ".png":
        raise UsageError(f"--out must be a .png file, got {out}")
    check_replaceable(out, force=args.force)
    rec = read_recording(args.file, skip_bad_lines=args.skip_bad_lines, keep_counts=False)
    try:
        png = recording_png(rec.stream, title=f"{src.name} ({rec.format})", window_s=window)
    except ValueError as exc:
        raise UsageError(f"--window: {exc}") from None
    write_bytes_atomic(out, png, force=args.force)
    s = rec.stream
    channels = "acc, gyro" + (", mag" if s.mag_uT is not None else "")
    print(f"wrote {out} ({len(s)} samples, {channels})", file=sys.stderr)
    return 0
