"""Variance sweep: 10 000 (gyro_var, acc_var) pairs of the 1-D Kalman filter over 60 000 samples.

Target (issue 7): <= 10 s. Timed on :func:`imusim.estimators.kalman.kalman1d_grid` in its statistics
mode (RMSE, max and mean error of each pair against the true pitch, no (G, N) output), on a
100 x 100 log-spaced grid. The comparison is the same filter one pair per call (what a loop over
the registry's ``kalman`` would do), timed on a few pairs and scaled per pair. ``--quick`` sweeps
fewer pairs and projects the time to 10 000 pairs (marked in the row).
"""

from __future__ import annotations

import numpy as np

from benchmarks.core import Target, benchmark, make_row, median_time, require_module
from benchmarks.synthetic import imu_arrays

AREA = "sweep"
N_SAMPLES = 60_000
N_PAIRS = 10_000


def variance_grid(n_side: int) -> tuple[np.ndarray, np.ndarray]:
    """(n_side**2,) gyro_var [rad^2/s] in 1e-7..1e-1 and acc_var [rad^2] in 1e-5..1, all pairs."""
    gv, av = np.meshgrid(np.logspace(-7, -1, n_side), np.logspace(-5, 0, n_side))
    return gv.ravel(), av.ravel()


@benchmark(AREA, "1-D Kalman variance sweep")
def bench_sweep(quick: bool):
    k1 = require_module("imusim.estimators.kalman")
    from imusim.estimators.tilt import tilt_from_acc

    d = imu_arrays(N_SAMPLES)
    pitch_z, _ = tilt_from_acc(d.acc_m_s2)
    u = np.ascontiguousarray(d.gyro_rad_s[:, 0])
    n_side = 20 if quick else 100
    gv, av = variance_grid(n_side)
    repeats = 1 if quick else 3

    result = {}

    def sweep():
        result["stats"] = k1.kalman1d_grid(d.t_s, u, pitch_z, gv, av, truth_rad=d.pitch_rad)

    k1.kalman1d_grid(d.t_s[:10], u[:10], pitch_z[:10], gv[:4], av[:4], truth_rad=d.pitch_rad[:10])
    t_grid, times = median_time(sweep, repeats, warmup=0)
    stats = result["stats"]
    n_single = 10 if quick else 40

    def singles():
        for g in range(n_single):
            k1.kalman1d_grid(d.t_s, u, pitch_z, gv[g : g + 1], av[g : g + 1], truth_rad=d.pitch_rad)

    t_single, single_times = median_time(singles, repeats)
    projected = t_grid * N_PAIRS / len(gv)
    projected_single = t_single * N_PAIRS / n_single
    best = int(np.nanargmin(stats[:, 0]))
    try:
        import numba

        threads = numba.get_num_threads()
    except Exception:  # noqa: BLE001
        threads = None
    note = (
        f"{len(gv):,} pairs x {N_SAMPLES:,} samples, statistics mode, {threads} numba threads; "
        f"one-pair calls timed on {n_single} pairs, scaled"
    )
    if len(gv) != N_PAIRS:
        note += f"; quick: time projected from {len(gv):,} to {N_PAIRS:,} pairs"
    ns_per = t_grid / (len(gv) * N_SAMPLES) * 1e9
    return [
        make_row(
            AREA,
            f"{N_PAIRS:,} pairs x {N_SAMPLES:,} samples",
            value=projected,
            unit="s",
            peer="same filter, one pair per call",
            peer_value=projected_single,
            ratio=projected_single / projected if projected > 0 else None,
            ratio_meaning="speed-up",
            target=Target("value", "<=", 10.0, "<= 10 s"),
            limited_by=f"{ns_per:.2f} ns per pair-sample on {threads} threads",
            note=note,
            details={
                "times_s": times,
                "single_times_s": single_times,
                "pairs": len(gv),
                "best_pair": {
                    "gyro_var": float(gv[best]),
                    "acc_var": float(av[best]),
                    "rmse_rad": float(stats[best, 0]),
                },
            },
        )
    ]


@benchmark(AREA, "sweep command's metrics (no target)")
def bench_sweep_metrics(quick: bool):
    """:func:`imusim.analysis.studies.sweep.kalman_grid_metrics`, what ``imu-testbench sweep`` runs: pitch and roll,
    RMSE/max/mean against the truth and the innovation likelihood, timed on fewer pairs and
    projected to 10 000 (information: the target is on the kernel above)."""
    sw = require_module("imusim.analysis.studies.sweep")
    d = imu_arrays(N_SAMPLES)
    truth = np.column_stack([np.zeros(len(d)), d.pitch_rad, d.roll_rad])
    gv, av = variance_grid(10 if quick else 24)
    sw.kalman_grid_metrics(
        d.t_s[:20], d.acc_m_s2[:20], d.gyro_rad_s[:20], gv[:4], av[:4], truth_ypr_rad=truth[:20]
    )
    t, times = median_time(
        lambda: sw.kalman_grid_metrics(d.t_s, d.acc_m_s2, d.gyro_rad_s, gv, av, truth_ypr_rad=truth),
        1 if quick else 2,
        warmup=0,
    )
    return [
        make_row(
            AREA,
            f"kalman_grid_metrics {N_PAIRS:,} pairs (projected)",
            value=t * N_PAIRS / len(gv),
            unit="s",
            note=(
                f"imusim.analysis.studies.sweep.kalman_grid_metrics on {len(gv):,} pairs x {N_SAMPLES:,} "
                "samples, both axes, error statistics and innovation likelihood; "
                f"time projected to {N_PAIRS:,} pairs"
            ),
            details={"times_s": times, "pairs": len(gv)},
        )
    ]
