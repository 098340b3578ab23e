"""``imu-testbench fit-profile STATIC_FILE [--tilt FILE[@T0-T1,...] ...] -o PROFILE.toml``."""

from __future__ import annotations

import math
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

from imusim.core.atomic import check_replaceable, write_bytes_atomic
from imusim.core.errors import UsageError, UserError
from imusim.sensor.profile import G_SIM_M_S2, ODENSE_INTENSITY_UT, profile_from_dict, profile_to_toml

NAME = "fit-profile"
HELP = (
    "fit a sensor profile (biases, noise, rate, jitter, host delay, accelerometer scale) to Razor recordings"
)
DESCRIPTION = (
    "Fit a sensor profile to a real still Razor recording: turn-on biases, white-noise densities "
    "(rounding accounted for), sample rate, host-timestamp jitter and the host's correlated delay "
    "(wander and buffered-delivery sawtooth); with --tilt, per-axis "
    "accelerometer scale from the plateaus of tilt recordings (gyro-integrated tilt against "
    "accelerometer counts); with --mag, the magnetometer's hard and soft iron, noise and rate "
    "from an ellipsoid fit of a 9-axis Razor AHRS recording of a tumble (written only when the "
    "recording identifies them). Each fitted value is printed with its 1-sigma uncertainty."
)


def add_arguments(p):
    p.add_argument("static_file", help="Razor $SFIMU recording of the board lying still")
    p.add_argument(
        "--tilt",
        action="append",
        default=[],
        metavar="FILE[@T0-T1,...]",
        help="tilt recording (repeatable); optional plateau windows in seconds from "
        "its first sample, else still tilted segments are found automatically",
    )
    p.add_argument(
        "--mag",
        default=None,
        metavar="FILE",
        help="9-axis Razor AHRS #osrt recording (e.g. NAME.9dof.txt) of the board "
        "tumbled through many attitudes: fits the [magnetometer] table",
    )
    p.add_argument(
        "--mag-intensity",
        type=float,
        default=ODENSE_INTENSITY_UT,
        metavar="UT",
        help=f"the local field's intensity [uT] (default the lab's site, Odense, WMM: {ODENSE_INTENSITY_UT})",
    )
    p.add_argument("-o", "--output", required=True, help="profile TOML file to write")
    p.add_argument("--force", action="store_true", help="overwrite the output file")
    p.add_argument("--name", default=None, help="profile name (default: the output file's stem)")
    p.add_argument(
        "--gravity",
        type=float,
        default=G_SIM_M_S2,
        help=f"gravity of the simulated stand [m/s^2] (default {G_SIM_M_S2})",
    )


def run(args) -> int:
    # imported here, not with the module: every command's parser imports this module, and the
    # fits' and readers' imports (scipy, numba) cost most of a second of each start-up
    from imusim.formats.recording import read_recording
    from imusim.analysis.fit_profile import (
        build_profile,
        fit_acc_scale,
        fit_host,
        fit_magnetometer,
        fit_static,
        host_report_lines,
        magnetometer_profile,
        magnetometer_report_lines,
        parse_tilt_arg,
        report_lines,
        tilt_observations,
    )

    if not (math.isfinite(args.gravity) and 5.0 < args.gravity < 15.0):
        raise UsageError(f"--gravity must be a plausible gravity in m/s^2 (5 to 15), got {args.gravity}")
    out = Path(args.output)
    check_replaceable(out, force=args.force)
    static_stream = read_recording(args.static_file).stream
    try:
        static = fit_static(static_stream)
    except ValueError as exc:
        raise UserError(str(exc), path=args.static_file) from None
    # the host's correlated delay (wander, sawtooth), from the still recording's timestamps
    try:
        host = fit_host(static_stream, static)
    except ValueError as exc:
        raise UserError(str(exc), path=args.static_file) from None
    observations = []
    for item in args.tilt:
        try:
            path, windows = parse_tilt_arg(item)
        except ValueError as exc:
            raise UserError(f"--tilt {item}: {exc}") from None
        stream = read_recording(path).stream
        try:
            observations += tilt_observations(stream, windows, name=path.name)
        except ValueError as exc:
            raise UserError(str(exc), path=path) from None
    scale = None
    if args.tilt:
        try:
            scale = fit_acc_scale(static, observations, args.gravity)
        except ValueError as exc:
            raise UserError(str(exc)) from None
    for line in report_lines(static, scale, Path(args.static_file).name, args.gravity):
        print(line)
    for line in host_report_lines(host):
        print(line)
    mag_fit = None
    if args.mag is not None:
        if not (math.isfinite(args.mag_intensity) and 1.0 < args.mag_intensity < 1000.0):
            raise UsageError(
                f"--mag-intensity must be a field intensity in uT (1 to 1000), got {args.mag_intensity}"
            )
        try:
            mag_fit = fit_magnetometer(read_recording(args.mag).stream, args.mag_intensity)
        except ValueError as exc:
            raise UserError(str(exc), path=args.mag) from None
        for line in magnetometer_report_lines(mag_fit, Path(args.mag).name):
            print(line)
    name = args.name or out.stem
    prof, comments = build_profile(static, scale, name=name, g_m_s2=args.gravity, host=host)
    if mag_fit is not None and mag_fit.identified:
        mag_prof, mag_comments = magnetometer_profile(mag_fit)
        prof = replace(prof, magnetometer=mag_prof)
        comments.update(mag_comments)
    cmd = " ".join(
        ["imu-testbench fit-profile", Path(args.static_file).name]
        + [
            f"--tilt {Path(parse_tilt_arg(t)[0]).name}" + (t[t.index("@") :] if "@" in t else "")
            for t in args.tilt
        ]
        + ([f"--mag {Path(args.mag).name}"] if args.mag else [])
        + [f"-o {out.name}"]
    )
    header = (
        f"Sensor profile '{name}', written by `imu-testbench fit-profile`:\n"
        f"  {cmd}\n"
        "Fitted values carry '+-' 1-sigma uncertainties in their comments; 'assumed' values\n"
        "are datasheet/firmware settings the recordings cannot identify (see\n"
        "imusim/analysis/fit_profile.py). Units: see imusim/sensor/profile.py. The static recording is\n"
        "taken as a level board: its mean x/y accelerometer counts are bias."
    )
    text = profile_to_toml(prof, header=header, comments=comments)
    profile_from_dict(tomllib.loads(text), path=out)  # what we write must load back
    write_bytes_atomic(out, text.encode("utf-8"), force=args.force)
    print(f"wrote {out}", file=sys.stderr)
    return 0
