"""``imu-testbench lab``: the SDU IMU lab reproduced on the real recordings and their twins.

Writes ``OUT/report.html`` (self-contained: every figure embedded), the figures as PNGs,
``OUT/metrics.json`` and the twins (``OUT/twins/``: datasets and their scenario files, which
``score`` and ``sweep`` accept). The lab itself is :func:`imusim.lab.run.run_lab`; see
:mod:`imusim.lab.analyses` for what is computed and why.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from imusim.core.errors import UserError

NAME = "lab"
HELP = "reproduce the SDU IMU lab (figures 1-8, the Kalman question) on the real recordings and their twins"


def add_arguments(p) -> None:
    p.add_argument(
        "--real",
        default=None,
        metavar="DIR",
        help="folder of the four real Razor recordings (default: "
        "$IMU_TESTBENCH_DATA/razor, else ../shared/data/razor); figures without "
        "them show the twins only",
    )
    p.add_argument(
        "-o", "--out", default="lab_report", metavar="DIR", help="output folder (default: ./lab_report)"
    )
    p.add_argument("--profile", default="razor", help="sensor profile of the twins (default razor)")
    p.add_argument(
        "--seed", type=int, default=0, metavar="N", help="seed of the twins' sensor errors (default 0)"
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing report")


def run(args) -> int:
    t0 = time.perf_counter()

    def note(msg):
        print(f"[{time.perf_counter() - t0:5.1f} s] {msg}", file=sys.stderr)

    out = Path(args.out)
    if os.path.lexists(out / "report.html") and not args.force:
        raise UserError("a report exists there; use --force to overwrite", path=out)
    note("loading the lab (simulation, estimators, figures) and checking the compiled kernels")
    from imusim.analysis.studies.montecarlo import dumps
    from imusim.core.atomic import check_replaceable
    from imusim.lab import report
    from imusim.lab.run import run_lab

    check_replaceable(out / "report.html", force=True)  # only a file (or a link to one)
    _warm_up_if_cold(note)
    result = run_lab(
        out, real_dir=args.real, profile=args.profile, seed=args.seed, force=args.force, progress=note
    )
    rep = report.build(result)
    note(f"{len(rep.figures)} figures drawn")
    elapsed = time.perf_counter() - t0
    report.publish(rep, out, dumps(result.metrics(runtime_s=elapsed)).encode(), force=args.force)
    q = result.question.real or result.question.twin
    worst = max(q.settings, key=lambda s: s.tau_s)
    print(
        f"wrote {out}/report.html, metrics.json and {len(rep.figures)} PNGs in {elapsed:.1f} s "
        f"(real recordings: {len(result.real_found)} of 4)"
    )
    print(
        f"Kalman question: plateau offset = gyro bias x tau; at ({worst.gyro_var:g}, "
        f"{worst.acc_var:g}) tau = {worst.tau_s:.2f} s, offset measured "
        f"{worst.lab_offset_from_acc_deg:.2f} deg, predicted {worst.predicted_offset_b_tau_deg:.2f} deg"
    )
    for s in result.sweep_best_point_shift:
        print(
            f"sweep best point, {s.label}: gyro_var/acc_var = {s.best_ratio_per_s:.3g} 1/s "
            f"({s.best_ratio_over_theory:.3g} x theory), pitch RMSE {s.best['pitch_rmse']:.3f} deg"
        )
    return 0


def _warm_up_if_cold(note) -> None:
    """After an install (or a numba upgrade) the lab's first minute would pass in silence,
    compiling: warm every kernel up first, saying so (:mod:`imusim.cli._kernels`)."""
    from imusim.cli._kernels import cached_kernels, estimate_s, is_cold, warm_up

    kernels = cached_kernels()
    cold = [k for k in kernels if is_cold(k)]
    if not cold:
        return
    note(
        f"{len(cold)} of {len(kernels)} kernels not compiled yet: warming up first "
        f"(first run only, ~{estimate_s(cold):.0f} s; 'imu-testbench warmup' does this alone)"
    )
    warm_up(progress=lambda step: note(f"  warm-up: {step}"))
