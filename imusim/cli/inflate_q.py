"""``imu-testbench inflate-q -e mekf [--profile P] [--plot PNG] [--json]``: the "why inflate Q" table.

For each error effect the profile sets, alone on white noise, Monte Carlo runs of a stand
scenario and the factor on the white-noise theory's Q that makes the filter consistent (mean
NEES = dof); then rotor vibration on two flights
(:func:`imusim.analysis.studies.kalman_theory.inflation_table`). Effects the profile does not set
(:func:`~imusim.analysis.studies.kalman_theory.profile_sources`: no misalignment, ``quantize =
false``, ...) get no row.
"""

from __future__ import annotations

import dataclasses
import sys

from imusim.core.errors import UsageError

NAME = "inflate-q"
HELP = "why inflate Q: the factor on the theory's Q that makes a Kalman filter consistent, per error effect"
ESTIMATORS = ("kalman2", "mekf")


def add_arguments(p) -> None:
    p.add_argument(
        "--profile",
        default="razor",
        metavar="NAME|FILE",
        help="sensor profile (default razor), or a TOML file",
    )
    p.add_argument(
        "-e",
        "--estimator",
        required=True,
        choices=ESTIMATORS,
        metavar="NAME",
        help="the filter whose NEES is scanned: kalman2 or mekf",
    )
    p.add_argument(
        "--scenario", default="roll65", help="stand scenario of the error-source rows (default roll65)"
    )
    p.add_argument(
        "--duration", type=float, default=None, metavar="S", help="cut the stand runs to S seconds"
    )
    p.add_argument("--runs", type=int, default=8, metavar="N", help="seeds per row (default 8)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="the first of the seeds (default 0)")
    p.add_argument(
        "--no-vibration",
        action="store_true",
        help="leave out the rotor-vibration rows (their 16 kHz flights are most of the time)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PNG", default=None, help="draw the NEES and the factors into this PNG")
    p.add_argument("--force", action="store_true", help="overwrite the --plot PNG")


def run(args) -> int:
    from imusim.analysis.studies import kalman_theory as kt
    from imusim.analysis.studies.montecarlo import dumps
    from imusim.core.atomic import check_replaceable, write_bytes_atomic
    from imusim.sensor.profile import load_profile

    if args.runs < 1:
        raise UsageError(f"--runs must be >= 1, got {args.runs}")
    if args.duration is not None and not 1.0 <= args.duration <= 600.0:
        raise UsageError(f"--duration must be in [1, 600] s, got {args.duration}")
    if args.plot:
        check_replaceable(args.plot, force=args.force)
    prof = load_profile(args.profile)
    sources = kt.profile_sources(prof)
    left_out = [s for s in kt.ERROR_SOURCES if s not in sources]
    rows = kt.inflation_table(
        prof,
        estimator=args.estimator,
        scenario=args.scenario,
        duration_s=args.duration,
        runs=args.runs,
        base_seed=args.seed,
        sources=("white noise", *sources),
        vibration=() if args.no_vibration else kt.VIBRATION_CASES,
    )
    title = f"why inflate Q: {args.estimator}, profile {prof.name}, {args.runs} seeds per row"
    if args.plot:
        from imusim.viz.inflation import inflation_png

        write_bytes_atomic(args.plot, inflation_png(rows, title=title), force=args.force)
    if args.json:
        doc = {
            "profile": prof.name,
            "estimator": args.estimator,
            "runs": args.runs,
            "base_seed": args.seed,
            "left_out": left_out,
            "rows": [dataclasses.asdict(r) for r in rows],
            "cells": kt.inflation_cells(rows),
        }
        sys.stdout.write(dumps(doc))
    else:
        print(title)
        print(kt.format_inflation(rows))
        if left_out:
            print(f"no row for what the profile does not set: {', '.join(left_out)}")
    if args.plot:
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0
