"""``imu-testbench spectrum FILE``: vibration spectrum, rotor harmonics and vibration metrics."""

from __future__ import annotations

from imusim.cli._options import add_recording_arguments, recording_options

import json
from pathlib import Path

from imusim.cli._options import add_hidden_alias

NAME = "spectrum"
HELP = "Welch PSD per axis, rotor-harmonic peaks, vibration level and clip counts of an IMU file"


def add_arguments(p):
    p.add_argument(
        "file",
        help="recording in any supported format (a dataset's file adds rotor speeds and the range "
        "from NAME.json)",
    )
    plot = p.add_argument("--plot", metavar="PNG", help="write the PSD (and spectrogram) figure here")
    add_hidden_alias(p, plot, "--out")  # the spelling before docs/cli.md's vocabulary
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--force", action="store_true", help="overwrite the --plot PNG")
    p.add_argument("--skip-bad-lines", action="store_true", help="skip malformed lines")
    add_recording_arguments(p)


def run(args) -> int:
    from imusim.analysis.signals.spectrum import analyse_recording
    from imusim.core.atomic import check_replaceable, write_bytes_atomic

    if args.plot:  # before the work: an existing (or non-replaceable) output is refused now
        check_replaceable(args.plot, force=args.force)
    spec = analyse_recording(args.file, skip_bad_lines=args.skip_bad_lines, **recording_options(args))
    if args.plot:
        from imusim.viz.spectrum import spectrum_png

        write_bytes_atomic(args.plot, spectrum_png(spec, Path(args.file).name), force=args.force)
    doc = {"file": str(args.file), **spec.as_dict()}
    if args.plot:
        doc["figure"] = str(args.plot)
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print(f"file        {args.file}")
    print(
        f"samples     {spec.n_samples} at {spec.rate_hz:.2f} Hz, {spec.duration_s:.1f} s; "
        f"Welch resolution {doc['resolution_hz']:.3f} Hz"
    )
    if spec.rotor_hz is not None:
        print("rotors      " + ", ".join(f"{f:.2f}" for f in spec.rotor_hz) + " Hz (median)")
        for line in spec.rotor_lines:
            print(
                f"  {line.k}x {line.rotor} {line.f_hz:8.2f} Hz -> acc {line.folded_hz['acc']:6.2f} Hz, "
                f"gyro {line.folded_hz['gyro']:6.2f} Hz in this stream"
            )
    print("peaks       channel   f [Hz]    amplitude")
    for p in spec.peaks:
        unit = "m/s^2" if p.channel.startswith("acc") else "rad/s"
        print(f"            {p.channel:7s} {p.f_hz:8.2f}  {p.amplitude:10.4g} {unit:5s}  {p.label}")
    v, vm = spec.vibe_m_s2, spec.vibe_max_m_s2
    print(
        f"vibration   ArduPilot VIBE [m/s^2] mean x {v[0]:.3f} y {v[1]:.3f} z {v[2]:.3f}; "
        f"max x {vm[0]:.3f} y {vm[1]:.3f} z {vm[2]:.3f} (< 15 good, > 30 bad)"
    )
    if spec.clip_samples is not None:
        print(f"clipping    output samples at full scale: {spec.clip_samples}")
    if spec.clip_internal is not None:
        print(f"            internal samples clipped by the chip: {spec.clip_internal}")
    if args.plot:
        print(f"figure      {args.plot}")
    return 0
