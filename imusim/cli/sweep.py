"""``imu-testbench sweep FILE --estimator kalman --grid gyro_var=... --grid acc_var=... --out DIR``.

Writes ``DIR/sweep.csv`` (every grid point, every metric), ``DIR/sweep.png`` (heatmap with the
best point, the lab's four settings and the theoretical optimum) and ``DIR/sweep.json`` (grid,
best point, theory, the metrics at the lab's settings); prints the best point. See
:mod:`imusim.analysis.studies.sweep` for the metrics and the theory.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from imusim.analysis.scoring.params import parse_params
from imusim.cli._options import (
    add_executor_arguments,
    add_param_argument,
    check_settle,
    executor_from_args,
    parse_window,
)
from imusim.core.errors import UserError

NAME = "sweep"
HELP = (
    "sweep estimator parameters over a grid (vectorised for the Kalman variances): heatmap, CSV, best point"
)
OUTPUTS = ("sweep.csv", "sweep.png", "sweep.json")


def add_arguments(p) -> None:
    p.add_argument("file", help="IMU file; its truth NAME.truth.csv beside it (not needed for *_nll)")
    p.add_argument(
        "--estimator",
        "-e",
        required=True,
        metavar="NAME",
        help="estimator name, as for score (kalman and kalman_lab over gyro_var x acc_var are vectorised)",
    )
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="NAME=LO:HI:N:log|lin",
        help="a swept parameter (repeat for the second axis), e.g. gyro_var=1e-6:1e1:25:log",
    )
    add_param_argument(p)
    p.add_argument(
        "--metric",
        default="pitch_rmse",
        help="what the best point minimises (default pitch_rmse): pitch|roll|tilt "
        "_rmse, pitch|roll _max, pitch|roll _mean, pitch|roll|tilt _nll "
        "(innovation likelihood, no truth needed); other estimators: "
        "pitch|roll|tilt|inclination _rmse; Kalman-type filters: nees|nis "
        "_misfit (|log10(mean / dof)|, 0 when consistent), nees|nis, nees|nis "
        "_hits",
    )
    p.add_argument("--truth", default=None, metavar="TRUTH.csv", help="ground truth (default: beside FILE)")
    p.add_argument("--window", default=None, metavar="A:B", help="score only A <= t - t0 <= B [s]")
    p.add_argument("--settle", type=float, default=0.0, metavar="S", help="leave out the first S seconds [s]")
    p.add_argument(
        "--profile",
        default=None,
        help="sensor profile for the theoretical optimum and --runs (default: the "
        "dataset's, from its .json; none for a real recording)",
    )
    p.add_argument(
        "--runs",
        type=int,
        default=None,
        metavar="N",
        help="Monte Carlo: generate the dataset again with N seeds; mean (and std) of "
        "each metric at each point",
    )
    p.add_argument("--seed", type=int, default=None, metavar="N", help="with --runs: base seed")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite an existing sweep in DIR")
    add_executor_arguments(p)


def run(args) -> int:
    from contextlib import nullcontext

    from tqdm import tqdm

    from imusim.analysis.scoring.evaluate import get_spec
    from imusim.analysis.studies.sweep.run import check_request, lab_points, run_sweep
    from imusim.core.atomic import check_replaceable
    from imusim.viz.plots import sweep_figure

    spec = get_spec(args.estimator)
    fixed = parse_params(args.param, spec)
    axes = check_request(spec, args.grid, fixed, args.metric)  # before the output folder is looked at
    window = parse_window(args.window)
    check_settle(args.settle)
    out = Path(args.out)
    existing = [n for n in OUTPUTS if os.path.lexists(out / n)]
    if existing and not args.force:
        raise UserError(f"a sweep exists there ({', '.join(existing)}); use --force to overwrite", path=out)
    for n in existing:  # only files (or links to them) are replaced: refuse now, not half-way
        check_replaceable(out / n, force=True)
    npts = int(np.prod([a.n for a in axes]))
    if args.runs is not None:
        from imusim.analysis.studies.montecarlo import check_runs

        check_runs(args.runs)  # the work budget, before the pool starts
    with (
        executor_from_args(args) if args.runs is not None else nullcontext() as executor,
        tqdm(
            total=args.runs if args.runs is not None else npts,
            unit="run" if args.runs is not None else "pt",
            desc="sweep runs" if args.runs is not None else "sweep",
            disable=None,
        ) as bar,
    ):
        result = run_sweep(
            spec,
            axes,
            file=args.file,
            truth_file=args.truth,
            metric=args.metric,
            params=fixed,
            window_s=window,
            settle_s=args.settle,
            profile=args.profile,
            runs=args.runs,
            seed=args.seed,
            executor=executor,
            progress=lambda n: bar.update(n - bar.n),
        )
    png = sweep_figure(
        result,
        units=result.units,
        theory=result.theory,
        lab_points=lab_points(result),
        summary=result.summary,
        per_run=result.per_run,
        title=f"{result.estimator} on {Path(result.source['file']).name}: {result.metric}"
        + (f" (mean of {result.runs} runs)" if result.runs > 1 else ""),
    )
    result.write(out, force=args.force, extra={"sweep.png": png})
    for line in result.lines():
        print(line)
    print(f"wrote {out}/sweep.csv, sweep.png, sweep.json", file=sys.stderr)
    return 0
