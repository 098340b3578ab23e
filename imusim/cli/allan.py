"""``imu-testbench allan FILE [--out DIR] [--json]``: Allan deviation and noise parameters of a
still recording.

Prints, per axis, the white-noise density N, the bias instability B and the rate random walk K
with their uncertainties (:mod:`imusim.analysis.signals.allan`). With ``--out DIR`` writes
``DIR/allan.png`` (the deviations and the -1/2, 0, +1/2 fits), ``DIR/imu.yaml`` (Kalibr's noise
model: continuous-time densities), ``DIR/noise.toml`` (a profile fragment) and
``DIR/allan.json``.
"""

from __future__ import annotations

from imusim.cli._options import add_recording_arguments, recording_options

import os
import sys
from pathlib import Path

from imusim.core.errors import UserError

NAME = "allan"
HELP = "Allan deviation of a still recording: noise density, bias instability, random walk; Kalibr imu.yaml"
OUTPUTS = ("allan.png", "imu.yaml", "noise.toml", "allan.json")


def add_arguments(p) -> None:
    p.add_argument(
        "file",
        help="recording of a still sensor, any supported format (Razor, VectorNav, CSV, EuRoC, "
        "ROS 2 bag, ULog, BROAD), or /dev/stdin for a pipe",
    )
    p.add_argument(
        "-o",
        "--out",
        metavar="DIR",
        default=None,
        help="write allan.png, imu.yaml (Kalibr), noise.toml (profile keys), allan.json",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs in DIR")
    p.add_argument("--skip-bad-lines", action="store_true", help="skip malformed input lines")
    add_recording_arguments(p)


def run(args) -> int:
    from imusim.analysis.signals import allan as al
    from imusim.analysis.studies.montecarlo import dumps
    from imusim.core.atomic import write_bytes_atomic

    out = Path(args.out) if args.out else None
    if out is not None and not args.force:
        existing = [n for n in OUTPUTS if os.path.lexists(out / n)]
        if existing:
            raise UserError(f"exists ({', '.join(existing)}); use --force to overwrite", path=out)
    result = al.allan_of_recording(args.file, skip_bad_lines=args.skip_bad_lines, **recording_options(args))
    doc = {"file": str(args.file), **result.to_dict()}
    if out is not None:
        from imusim.viz.allan import allan_figure

        write_bytes_atomic(
            out / "allan.png", allan_figure(result, title=Path(args.file).name), force=args.force
        )
        write_bytes_atomic(out / "imu.yaml", al.kalibr_imu_yaml(result).encode(), force=args.force)
        write_bytes_atomic(out / "noise.toml", al.profile_fragment(result).encode(), force=args.force)
        write_bytes_atomic(out / "allan.json", dumps(doc).encode(), force=args.force)
    if args.json:
        sys.stdout.write(dumps(doc))
    else:
        print(al.format_fits(result))
    if out is not None:
        print(f"wrote {out}/{', '.join(OUTPUTS)}", file=sys.stderr)
    return 0
