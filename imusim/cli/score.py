"""``imu-testbench score FILE --estimator NAME``: an estimator's errors against the ground truth.

``FILE`` is an IMU file or any file of a generated dataset (``NAME.txt``, ``NAME.json``,
``NAME.truth.csv``: the samples are then ``NAME.txt``); the truth is ``NAME.truth.csv`` beside it
unless ``--truth`` names one (:class:`imusim.formats.dataset.DatasetRef`). With ``--runs N`` the dataset is generated again with N seeds (its
scenario and profile from ``NAME.json``) and the mean and standard deviation of every metric over
the runs are reported (:mod:`imusim.analysis.studies.montecarlo`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from imusim.core.errors import UsageError, UserError

from imusim.analysis.scoring.params import parse_params
from imusim.cli._options import (
    add_executor_arguments,
    add_heading_argument,
    add_param_argument,
    add_recording_arguments,
    check_settle,
    executor_from_args,
    parse_window,
    recording_options,
)

NAME = "score"
HELP = "score an estimator on an IMU file against its ground truth (RMSE, max, bias, lag, drift)"


def add_arguments(p) -> None:
    p.add_argument(
        "file",
        help="a recording in any supported format (Razor, VectorNav, CSV, "
        "EuRoC, ROS 2 bag, ULog, BROAD) or a dataset's NAME.json or "
        "NAME.truth.csv",
    )
    p.add_argument(
        "--estimator",
        "-e",
        required=True,
        metavar="NAME",
        help="estimator name (see 'imu-testbench estimators'), or your own as "
        "MODULE:FUNCTION (docs/plugins.md)",
    )
    add_param_argument(p)
    p.add_argument(
        "--theory",
        metavar="PROFILE",
        default=None,
        help="a Kalman-type filter (kalman, kalman_lab, kalman2, mekf) with the Q and R this sensor "
        "profile's noise implies (docs/variances.md); -p still sets a parameter",
    )
    p.add_argument(
        "--truth",
        metavar="TRUTH.csv",
        default=None,
        help="ground-truth CSV (default: the truth the recording carries, else "
        "NAME.truth.csv beside FILE); refused if it belongs to another dataset",
    )
    p.add_argument(
        "--any-truth",
        action="store_true",
        help="score against --truth even if its metadata names another dataset",
    )
    p.add_argument(
        "--window", metavar="A:B", default=None, help="score only A <= t - t0 <= B [s from the first sample]"
    )
    p.add_argument(
        "--settle",
        type=float,
        default=0.0,
        metavar="S",
        help="leave out the first S seconds (filter settling) [s], default 0",
    )
    p.add_argument(
        "--truth-offset",
        type=_offset_value,
        default=0.0,
        metavar="S|auto",
        help="a truth on another clock: its row stamped T describes sample time T + S [s]; "
        "'auto': S estimated from the gyro against the truth's angular rate (always reported)",
    )
    p.add_argument(
        "--max-truth-gap",
        type=float,
        default=None,
        metavar="S",
        help="do not interpolate the truth across gaps longer than S seconds",
    )
    p.add_argument(
        "--heading-free",
        action="store_true",
        help="leave yaw and heading out (a 6-axis estimator's are left out unless --heading)",
    )
    add_heading_argument(p)
    add_recording_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--plot",
        metavar="PNG",
        default=None,
        help="draw estimate and truth per angle, the error over time and its "
        "distribution [deg] into this PNG",
    )
    p.add_argument("--force", action="store_true", help="overwrite the --plot PNG if it exists")
    p.add_argument(
        "--runs",
        type=int,
        default=None,
        metavar="N",
        help="Monte Carlo: generate the dataset again with N seeds (scenario and profile "
        "from FILE's .json) and report mean and std of every metric",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        metavar="N",
        help="with --runs: base seed of the N run seeds (default: the dataset's seed)",
    )
    p.add_argument(
        "--profile", default=None, help="with --runs: sensor profile (default: the one in FILE's .json)"
    )
    add_executor_arguments(p)


def _offset_value(text: str):
    """``--truth-offset``: seconds, or ``auto``."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds or 'auto', got {text!r}") from None


def theory_params(estimator: str, profile: str, explicit: dict) -> dict:
    """The white-noise theory's Q, R and start for ``estimator`` from ``profile``
    (:func:`imusim.analysis.studies.kalman_theory.recommend`, at the profile's rate), under the
    explicit ``-p`` values; printed on stderr so a --json stdout stays one object."""
    from imusim.analysis.studies.kalman_theory import THEORY_ESTIMATORS, recommend
    from imusim.sensor.profile import load_profile

    if estimator not in THEORY_ESTIMATORS:
        raise UsageError(
            f"--theory needs a Kalman-type filter ({', '.join(THEORY_ESTIMATORS)}), not '{estimator}'"
        )
    prof = load_profile(profile)
    theory = recommend(prof, estimator).params
    shown = ", ".join(f"{k}={v:.4g}" for k, v in theory.items() if k not in explicit)
    print(f"theory of profile {prof.name} at {prof.rate_hz:g} Hz: {shown}", file=sys.stderr)
    return {**theory, **explicit}


def _fmt(x, spec=".3f") -> str:
    return "-" if x is None else format(x, spec)


def format_score(doc: dict, std: dict | None = None) -> str:
    """Plain-text table of one score dict (``std``: a matching dict of standard deviations)."""

    def cell(key, angle, spec=".3f"):
        v = doc[key][angle] if angle else doc[key]
        s = None if std is None else (std[key][angle] if angle else std[key])
        txt = _fmt(v, spec)
        return txt if s is None else f"{txt} +- {_fmt(s, spec)}"

    w = 22 if std is not None else 10
    lines = [
        f"{'angle':6s} {'RMSE [deg]':>{w}} {'max [deg]':>{w}} {'mean [deg]':>{w}} "
        f"{'std [deg]':>{w}} {'drift [deg/s]':>{w}} {'lag [ms]':>{w}}"
    ]
    lock = (doc.get("extra") or {}).get("gimbal_lock")
    for a in ("yaw", "pitch", "roll"):
        if doc["rmse_deg"][a] is None:
            continue
        label = f"{a}*" if lock else a
        lines.append(
            f"{label:6s} {cell('rmse_deg', a):>{w}} {cell('max_abs_deg', a):>{w}} "
            f"{cell('mean_deg', a):>{w}} {cell('std_deg', a):>{w}} "
            f"{cell('drift_deg_s', a, '.5f'):>{w}} {cell('lag_ms_by_angle', a, '.1f'):>{w}}"
        )
    if lock:
        lines.append(_gimbal_lock_line(lock))
    lines.append(
        f"quaternion RMSE [deg]: inclination {cell('inclination_rmse_deg', None)}  "
        f"heading {cell('heading_rmse_deg', None)}  total {cell('total_rmse_deg', None)}"
    )
    lag = cell("lag_ms", None, ".1f") if doc["lag_ms"] is not None else "not determinable"
    n = doc["n_samples"]
    scored = (
        f"samples scored: {n}"
        if std is None or float(n).is_integer()
        else f"samples scored per run (mean): {n:.2f}"
    )
    lines.append(f"lag [ms] ({doc['lag_angle']}): {lag}   {scored}")
    return "\n".join(lines)


def _gimbal_lock_line(lock: dict) -> str:
    """The flag under the Euler rows: the samples they leave out near gimbal lock and, beside
    the Euler errors there, the quaternion errors (which have no singularity)."""
    euler = "  ".join(f"{a} {_fmt(v)}" for a, v in lock["euler_rmse_deg"].items())
    quat = "  ".join(
        f"{k} {_fmt(lock[f'{k}_rmse_deg'])}"
        for k in ("inclination", "heading", "total")
        if lock.get(f"{k}_rmse_deg") is not None
    )
    samples = lock["samples"]
    return (
        f"* Euler rows leave out {samples} samples{'' if isinstance(samples, int) else ' (mean)'} "
        f"with the true pitch within {lock['margin_deg']:g} deg of +-90 (gimbal lock); there, "
        f"RMSE [deg]: Euler {euler}; quaternion {quat or '-'}"
    )


def run(args) -> int:
    from imusim.analysis.scoring.evaluate import evaluate, get_spec
    from imusim.analysis.scoring.time_offset import format_time_offset
    from imusim.formats.dataset import DatasetRef

    from imusim.analysis.scoring.broad import scores_heading

    spec = get_spec(args.estimator)
    params = parse_params(args.param, spec)
    if args.theory is not None:
        params = theory_params(spec.name, args.theory, params)
    heading_free = not scores_heading(spec, heading=args.heading, heading_free=args.heading_free)
    reading = recording_options(args)
    window = parse_window(args.window)
    check_settle(args.settle)
    dataset = DatasetRef.beside(args.file)
    if args.runs is not None:
        from imusim.analysis.studies import montecarlo

        montecarlo.check_runs(args.runs)  # the work budget, before the pool starts
        with executor_from_args(args) as executor:
            doc = montecarlo.score_dataset_runs(
                dataset,
                spec,
                params,
                args.runs,
                seed=args.seed,
                profile=args.profile,
                window=window,
                settle_s=args.settle,
                heading_free=heading_free,
                executor=executor,
            )
        if args.json:
            sys.stdout.write(montecarlo.dumps(doc))
        else:
            print(
                f"{spec.name} on {dataset.imu_path}: {doc['runs']} runs (scenario {doc['scenario']}, "
                f"profile {doc['profile']}, base seed {doc['base_seed']}): mean +- std over runs"
            )
            print(format_score(doc["mean"], doc["std"]))
            _print_offset_over_runs(doc)
            _print_consistency(doc["mean"])
        return 0

    from imusim.formats.recording import read_with_truth

    if args.plot and os.path.lexists(args.plot) and not args.force:
        raise UserError("exists; use --force to overwrite", path=args.plot)
    rec = read_with_truth(args.file, truth=args.truth, any_truth=args.any_truth, **reading)
    for name in ("truth_offset", "max_truth_gap"):
        value = getattr(args, name)
        if value is not None and value != "auto" and not math.isfinite(value):
            raise UsageError(f"--{name.replace('_', '-')} must be a finite number of seconds")
    if args.max_truth_gap is not None and args.max_truth_gap <= 0:
        raise UsageError("--max-truth-gap must be positive")
    result = evaluate(
        spec,
        rec.stream,
        rec.truth,
        params=params,
        window_s=window,
        settle_s=args.settle,
        heading_free=heading_free,
        truth_offset_s=args.truth_offset,
        max_truth_gap_s=args.max_truth_gap,
        path=dataset.imu_path,
    )
    if args.json:
        print(json.dumps(result.to_dict(), indent=2, default=str))
    else:
        print(f"{spec.name} on {dataset.imu_path} (truth {rec.truth.source})")
        print(format_score(result.score.to_dict()))
        if result.score.time_offset is not None:
            print(format_time_offset(result.score.time_offset))
        _print_consistency(result.to_dict())
    if args.plot:
        from imusim.core.atomic import write_bytes_atomic
        from imusim.viz.estimate import evaluation_png

        png = evaluation_png(
            result.estimate,
            rec.truth,
            window_s=window,
            settle_s=args.settle,
            title=f"{spec.name} on {dataset.imu_path.name}",
        )
        write_bytes_atomic(args.plot, png, force=args.force)
        print(f"wrote {args.plot}", file=sys.stderr if args.json else sys.stdout)
    return 0


def _print_consistency(doc: dict) -> None:
    from imusim.analysis.scoring.consistency import format_consistency

    if doc.get("consistency"):
        print(format_consistency(doc["consistency"]))


def _print_offset_over_runs(doc: dict) -> None:
    mean = (doc["mean"].get("time_offset") or {}).get("offset_ms")
    std = (doc["std"].get("time_offset") or {}).get("offset_ms")
    if mean is not None:
        print(f"truth offset [ms] (gyro vs the truth's rate): {mean:+.3f} +- {_fmt(std)} over runs")
