"""``imu-testbench broad``: score an estimator on the BROAD trials with BROAD's definitions."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from imusim.analysis.scoring.params import parse_params
from imusim.cli._options import add_heading_argument, add_param_argument
from imusim.core.errors import UserError

NAME = "broad"
HELP = "score an estimator on real BROAD trials (optical ground truth)"
DESCRIPTION = (
    "Run an estimator on every BROAD trial (*.mat) in DIR and score it as BROAD does: total, heading "
    "and inclination RMSE [deg] over the movement samples (error quaternion q_est * conj(q_true)). "
    "A 9-axis estimator gets the trials' magnetometer; a 6-axis one has a free heading, so only its "
    "inclination is scored (heading and total show as '-') unless --heading is given, the rule of "
    "'score' too. "
    "Data: Laidig et al., BROAD, Data 6(7):72, 2021 (CC BY 4.0)."
)


def add_arguments(parser) -> None:
    parser.add_argument(
        "dir",
        nargs="?",
        default=None,
        metavar="DIR",
        help="folder of BROAD .mat trials (default: $IMU_TESTBENCH_DATA/broad, else ../shared/data/broad)",
    )
    parser.add_argument(
        "--estimator",
        "-e",
        required=True,
        metavar="NAME",
        help="estimator name (see 'imu-testbench estimators'), or your own as "
        "MODULE:FUNCTION (docs/plugins.md)",
    )
    add_param_argument(parser)
    add_heading_argument(parser)
    parser.add_argument("--json", action="store_true", help="print JSON instead of the table")
    parser.add_argument(
        "-o",
        "--out",
        metavar="DIR",
        default=None,
        help="write one PNG per trial (inclination error vs time) into DIR",
    )


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.3f}"


def _fmt_offset(doc) -> str:
    """A trial's truth offset as ``+4.131 +- 0.030`` [ms], '-' when not determinable."""
    if doc is None or not doc["determinable"]:
        return "-"
    return f"{doc['offset_ms']:+.3f} +- {doc['std_ms']:.3f}"


def _fmt_aligned(doc) -> str:
    """The RMSE with the offset applied [deg] and the share of the mean square it explains."""
    err = None if doc is None else doc.get("error")
    if err is None:
        return "-"
    return f"{err['aligned_deg']:.3f} ({100 * err['explained']:+.1f} %)"


def format_table(name: str, params: dict, results, means: dict, offsets: dict | None = None) -> str:
    """The stdout table (plain text); ``offsets``: :meth:`BroadRun.offset_spread`."""
    width = max([len("mean")] + [len(r.trial) for r in results])
    head = (
        f"{'trial':<{width}}  {'incl [deg]':>10}  {'head [deg]':>10}  {'total [deg]':>11}  {'samples':>7}"
        f"  {'truth offset [ms]':>17}  {'aligned [deg]':>17}"
    )
    lines = [
        f"estimator {name}"
        + (f" ({', '.join(f'{k}={v}' for k, v in params.items())})" if params else " (defaults)"),
        head,
        "-" * len(head),
    ]
    for r in results:
        lines.append(
            f"{r.trial:<{width}}  {_fmt(r.inclination_rmse_deg):>10}  "
            f"{_fmt(r.heading_rmse_deg):>10}  {_fmt(r.total_rmse_deg):>11}  {r.n_samples:>7}"
            f"  {_fmt_offset(r.time_offset):>17}  {_fmt_aligned(r.time_offset):>17}"
        )
    lines.append("-" * len(head))
    lines.append(
        f"{'mean':<{width}}  {_fmt(means['inclination_rmse_deg']):>10}  "
        f"{_fmt(means['heading_rmse_deg']):>10}  {_fmt(means['total_rmse_deg']):>11}"
    )
    lines.append(
        "RMSE over the movement samples (BROAD's definitions); heading and total only for "
        "estimators with a magnetometer or with --heading ('-': the heading is free)."
    )
    if offsets is not None and offsets["n_trials"]:
        spread = "" if offsets["std_ms"] is None else f", std {offsets['std_ms']:.3f}"
        lines.append(
            f"truth offset over {offsets['n_trials']} trials [ms]: mean {offsets['mean_ms']:+.3f}{spread} "
            f"(range {offsets['min_ms']:+.3f}..{offsets['max_ms']:+.3f}); gyro vs the truth's angular "
            "rate, positive: the IMU runs behind the truth. 'aligned': the RMSE (total, else "
            "inclination) with the truth shifted by it, and the share of its mean square it explains."
        )
    return "\n".join(lines)


def run(args) -> int:
    from imusim.analysis.scoring.broad import score_folder
    from imusim.analysis.scoring.evaluate import get_spec
    from imusim.core.atomic import write_bytes_atomic
    from imusim.viz.broad import inclination_figure

    spec = get_spec(args.estimator)
    params = parse_params(args.param, spec)
    out_dir = None
    if args.out:
        out_dir = Path(args.out)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create output folder ({exc.strerror})", path=out_dir) from None

    def write_figure(res) -> None:  # as each trial is scored; an existing figure is replaced
        png = inclination_figure(res, spec.name)
        write_bytes_atomic(out_dir / f"{res.trial}_inclination.png", png, force=True)

    run = score_folder(
        spec, args.dir, params, on_trial=None if out_dir is None else write_figure, heading=args.heading
    )
    if args.json:
        doc = run.to_dict()
        if out_dir is not None:
            doc["plots"] = [str(out_dir / f"{r.trial}_inclination.png") for r in run.trials]
        json.dump(doc, sys.stdout, indent=2)
        print()
    else:
        print(format_table(spec.name, params, run.trials, run.means(), run.offset_spread()))
        if out_dir is not None:
            print(f"plots: {out_dir}/<trial>_inclination.png ({len(run.trials)} files)")
    return 0
