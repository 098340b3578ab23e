"""``imu-testbench info FILE``: what is in a recording (Razor, or any supported format)."""

from __future__ import annotations

from imusim.cli._options import add_recording_arguments, recording_options

import json

NAME = "info"
HELP = (
    "summarise a recording in any supported format (Razor $SFIMU, VectorNav, CSV, EuRoC, ROS 2 "
    "bag, ULog, BROAD, Razor AHRS; a generated dataset's NAME.json): samples, rate, timing, "
    "channel statistics, bad lines"
)


def add_arguments(p):
    p.add_argument(
        "file",
        help="any supported recording, a generated dataset's file (NAME.txt, NAME.imu.csv, "
        "NAME.9dof.txt, NAME.json), or /dev/stdin for a pipe",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--skip-bad-lines",
        action="store_true",
        help="skip malformed lines and count them by reason (default: stop at the first)",
    )
    add_recording_arguments(p)


def run(args) -> int:
    # imported here: every command's parser imports this module (numpy, scipy, numba)
    from imusim.analysis.signals.stream_stats import CHANNELS, summarise_file

    info = summarise_file(args.file, args.skip_bad_lines, **recording_options(args)).as_dict()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    dt = info["dt_ms"]
    print(f"file          {info['file']}")
    print(
        f"samples       {info['samples']}   (lines {info['lines']}, bad {info['bad_lines']}"
        + (f": {info['bad_lines_by_reason']}" if info["bad_lines"] else "")
        + ")"
    )
    print(f"duration      {info['duration_s']:.3f} s")
    print(f"mean rate     {info['rate_hz']:.2f} Hz   ((N-1)/span)")
    if dt["median"] is None:
        print("dt [ms]       - (one sample)")
    else:
        print(
            f"dt [ms]       median {dt['median']:.3f}  std {dt['std']:.3f}  "
            f"min {dt['min']:.3f}  max {dt['max']:.3f}"
        )
    print(f"{'channel':8s} {'mean counts':>12s} {'std counts':>11s} {'mean SI':>12s} {'std SI':>11s}  unit")
    for c in CHANNELS:
        unit = "m/s^2" if c.startswith("acc") else "rad/s"
        cnt = info["counts"][c] if info["counts"] else None  # a format of SI values: no counts
        counts = f"{cnt['mean']:12.4f} {cnt['std']:11.4f}" if cnt else f"{'-':>12s} {'-':>11s}"
        si = info["si"][c]
        print(f"{c:8s} {counts} {si['mean']:12.6f} {si['std']:11.6f}  {unit}")
    for c, m in info.get("mag_uT", {}).items():
        print(f"{c:8s} {'-':>12s} {'-':>11s} {m['mean']:12.6f} {m['std']:11.6f}  uT")
    if "mag_uT" in info:
        print(f"magnetometer  {info['mag_samples']} readings")
    g = info["gyro_integrated_deg"]
    print(
        f"gyro integrated to the end, no bias removed [deg]: "
        f"x {g['x']:+.3f}  y {g['y']:+.3f}  z {g['z']:+.3f}"
    )
    return 0
