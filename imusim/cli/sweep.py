"""``imu-testbench sweep FILE --estimator kalman --grid gyro_var=... --grid acc_var=... --out DIR``.

Writes ``DIR/sweep.csv`` (every grid point, every metric), ``DIR/sweep.png`` (heatmap with the
best point, the lab's four settings and the theoretical optimum) and ``DIR/sweep.json`` (grid,
best point, theory, the metrics at the lab's settings); prints the best point. See
:mod:`imusim.analysis.sweep` for the metrics and the theory.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from imusim.analysis.params import parse_params
from imusim.cli._options import (
    add_executor_arguments,
    add_param_argument,
    check_settle,
    executor_from_args,
    parse_window,
)
from imusim.core.errors import UsageError, UserError, suggest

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
        default="kalman",
        metavar="NAME",
        help="estimator (default kalman; kalman and kalman_lab over gyro_var x acc_var are vectorised)",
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
    p.add_argument("--seed", type=int, default=None, help="with --runs: base seed")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite an existing sweep in DIR")
    add_executor_arguments(p)


def run(args) -> int:
    from tqdm import tqdm

    from imusim.analysis import sweep as sw
    from imusim.analysis.evaluate import get_spec
    from imusim.analysis.montecarlo import dumps
    from imusim.core.atomic import check_replaceable, write_bytes_atomic
    from imusim.formats.dataset import DatasetRef

    spec = get_spec(args.estimator)
    fixed = parse_params(args.param, spec)
    if not 1 <= len(args.grid) <= 2:
        raise UsageError("give one or two --grid NAME=LO:HI:N:log|lin")
    try:
        axes = [sw.parse_grid(g) for g in args.grid]
    except UserError as exc:  # a malformed option value: a usage error
        raise UsageError(str(exc)) from None
    pnames = {p.name: p for p in spec.params}
    for a in axes:
        if a.name not in pnames:
            raise UsageError(
                f"estimator '{spec.name}' has no parameter '{a.name}'"
                f"{suggest(a.name, pnames)}; valid: {', '.join(pnames)}"
            )
        if a.name in fixed:
            raise UsageError(f"'{a.name}' is both swept (--grid) and fixed (-p)")
    if len({a.name for a in axes}) != len(axes):
        raise UsageError("the two --grid axes must be different parameters")
    # the metrics are those of the path the grid takes: the variance kernel or the generic loop
    choices = (
        sw.KALMAN_METRICS if sw.is_variance_grid(spec.name, axes) else sw.GENERIC_METRICS
    ) + sw.CONSISTENCY_METRICS
    if args.metric not in choices:
        raise UsageError(
            f"--metric '{args.metric}' is not one of {', '.join(choices)}{suggest(args.metric, choices)}"
        )
    window = parse_window(args.window)
    check_settle(args.settle)
    out = Path(args.out)
    existing = [n for n in OUTPUTS if os.path.lexists(out / n)]
    if existing and not args.force:
        raise UserError(f"a sweep exists there ({', '.join(existing)}); use --force to overwrite", path=out)
    for n in existing:  # only files (or links to them) are replaced: refuse now, not half-way
        check_replaceable(out / n, force=True)
    npts = int(np.prod([a.n for a in axes]))
    dataset = DatasetRef.beside(args.file)

    if args.runs is not None:
        from imusim.analysis.montecarlo import plan_runs, sweep_runs

        plan = plan_runs(dataset, args.runs, seed=args.seed, profile=args.profile)
        with (
            executor_from_args(args) as executor,
            tqdm(total=args.runs, unit="run", desc="sweep runs", disable=None) as bar,
        ):
            mean, std, per_run = sweep_runs(
                plan,
                spec.name,
                axes,
                metric=args.metric,
                fixed=fixed,
                window=window,
                settle_s=args.settle,
                executor=executor,
                per_run=True,
                on_done=lambda n: bar.update(n - bar.n),
            )
        stream = truth = None
        source = {
            "file": str(dataset.imu_path),
            **plan.twin.describe(),
            "base_seed": plan.base_seed,
            "seeds": list(plan.seeds),
        }
        profile_source = plan.twin.profile
    else:
        from imusim.formats.recording import read_with_truth

        # the likelihood metrics need no truth: a real recording has none
        rec = read_with_truth(args.file, truth=args.truth, required=not args.metric.endswith("_nll"))
        stream, truth = rec.stream, rec.truth
        with tqdm(total=npts, unit="pt", desc="sweep", disable=None) as bar:
            mean = sw.sweep_stream(
                spec,
                stream,
                truth,
                axes,
                metric=args.metric,
                fixed=fixed,
                window_s=window,
                settle_s=args.settle,
                consistency=True,
                progress=lambda n: bar.update(n - bar.n),
            )
        std = per_run = None
        source = {"file": str(dataset.imu_path), "truth": None if truth is None else truth.source}
        profile_source = dataset.profile_source(args.profile, required=False)

    result = sw.SweepResult(spec.name, axes, args.metric, mean, std, runs=args.runs or 1, fixed=fixed)
    best = result.best()
    units = {p.name: p.unit for p in spec.params}
    variance = sw.is_variance_grid(spec.name, axes)
    theory = profile = None
    if profile_source:
        from imusim.sensor.profile import load_profile

        profile = load_profile(profile_source)
    if variance and profile is not None:
        axis = "roll" if args.metric.startswith("roll") else "pitch"
        theory = sw.theoretical_optimum(profile, axis)
    dt_s = (
        float(np.median(np.diff(stream.t_s)))
        if stream is not None and len(stream.t_s) > 1
        else None
        if profile is None
        else 1.0 / profile.rate_hz
    )
    summary = sw.summarise_sweep(result, dt_s=dt_s, per_run=per_run, profile=profile)
    lab = None
    if variance and stream is not None:
        lab = sw.lab_settings_metrics(result, stream, truth, spec, window_s=window, settle_s=args.settle)

    from imusim.viz.plots import sweep_figure

    png = sweep_figure(
        result,
        units=units,
        theory=theory,
        lab_points=sw.LAB_SETTINGS if variance else None,
        summary=summary,
        per_run=per_run,
        title=f"{spec.name} on {dataset.imu_path.name}: {args.metric}"
        + (f" (mean of {result.runs} runs)" if result.runs > 1 else ""),
    )
    header = ",".join(result.column_names(units)) + "\n"
    body = "".join(",".join(f"{v:.9g}" for v in row) + "\n" for row in result.rows())
    doc = {
        "estimator": spec.name,
        "fixed_params": fixed,
        "grid": [a.spec() for a in axes],
        "metric": args.metric,
        "runs": result.runs,
        "source": source,
        "best": best,
        "theory": theory,
        "lab_settings": lab,
        "best_over_theory": None
        if theory is None
        else {
            "gyro_var": best["gyro_var"] / theory["gyro_var_rad2_s"],
            "acc_var": best["acc_var"] / theory["acc_var_rad2"],
            "ratio": (best["gyro_var"] / best["acc_var"]) / theory["ratio_per_s"],
        },
        **summary.to_dict(),
    }
    write_bytes_atomic(out / "sweep.csv", (header + body).encode("ascii"), force=args.force)
    write_bytes_atomic(out / "sweep.png", png, force=args.force)
    write_bytes_atomic(out / "sweep.json", dumps(doc).encode(), force=args.force)

    bp = ", ".join(f"{a.name} = {best[a.name]:.4g} {units.get(a.name, '')}" for a in axes)
    print(
        f"best {args.metric} = {best[args.metric]:.5g} at {bp} ({npts} points"
        + (f", mean of {result.runs} runs" if result.runs > 1 else "")
        + ")"
    )
    if theory is not None:
        r = doc["best_over_theory"]
        print(
            f"theory ({profile.name}, {theory['axis']}): gyro_var = {theory['gyro_var_rad2_s']:.4g} "
            f"rad^2/s, acc_var = {theory['acc_var_rad2']:.4g} rad^2 (ratio "
            f"{theory['ratio_per_s']:.4g} 1/s); best/theory: gyro_var x{r['gyro_var']:.3g}, "
            f"acc_var x{r['acc_var']:.3g}, ratio x{r['ratio']:.3g}"
        )
    for line in summary.lines():
        print(line)
    print(f"wrote {out}/sweep.csv, sweep.png, sweep.json", file=sys.stderr)
    return 0
