"""The one call behind ``imu-testbench sweep`` and ``im.sweep``: :func:`run_sweep` checks the
request, runs the grid (on one stream, or on Monte Carlo twins of a dataset) and returns the
:class:`~imusim.analysis.studies.sweep.result.SweepResult` with its theory, valley summary and provenance.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from imusim.analysis.studies.sweep.grid import (
    CONSISTENCY_METRICS,
    GENERIC_METRICS,
    KALMAN_METRICS,
    LAB_SETTINGS,
    GridAxis,
    is_variance_grid,
    parse_grid,
)
from imusim.analysis.studies.sweep.metrics import lab_settings_metrics, sweep_stream
from imusim.analysis.studies.sweep.result import SweepResult
from imusim.analysis.studies.sweep.theory import theoretical_optimum
from imusim.analysis.studies.sweep.valley import summarise_sweep
from imusim.core import budget
from imusim.core.errors import UsageError, UserError, suggest


def check_request(spec, grid, fixed: dict, metric: str) -> list[GridAxis]:
    """The grid's axes, checked against the estimator: one or two distinct parameters of
    ``spec``, none also fixed, and a ``metric`` the grid's path computes (the variance kernel's
    or the generic loop's, and the consistency metrics), and a grid within the work budget
    (:data:`imusim.core.budget.MAX_GRID_POINTS`).

    ``grid``: ``"NAME=LO:HI:N:log|lin"`` strings or :class:`GridAxis`, one or two.

    Raises
    ------
    UsageError
        Naming what is wrong (with the nearest valid name).
    """
    grid = [grid] if isinstance(grid, (str, GridAxis)) else list(grid)
    if not 1 <= len(grid) <= 2:
        raise UsageError("give one or two --grid NAME=LO:HI:N:log|lin")
    try:
        axes = [g if isinstance(g, GridAxis) else parse_grid(g) for g in grid]
    except UserError as exc:  # a malformed grid is a usage error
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
    budget.check_grid_points([a.n for a in axes])  # before any grid array is made
    choices = (KALMAN_METRICS if is_variance_grid(spec.name, axes) else GENERIC_METRICS) + CONSISTENCY_METRICS
    if metric not in choices:
        raise UsageError(f"--metric '{metric}' is not one of {', '.join(choices)}{suggest(metric, choices)}")
    return axes


def run_sweep(
    estimator,
    grid,
    *,
    stream=None,
    truth=None,
    file=None,
    truth_file=None,
    metric: str = "pitch_rmse",
    params: dict | None = None,
    window_s=None,
    settle_s: float = 0.0,
    profile=None,
    runs: int | None = None,
    seed: int | None = None,
    executor=None,
    progress: Callable[[int], None] | None = None,
) -> SweepResult:
    """Sweep one or two parameters of an estimator over a grid, with everything ``sweep.json``
    and ``sweep.csv`` hold.

    Parameters
    ----------
    estimator : str, EstimatorSpec or function
        Anything :func:`imusim.analysis.scoring.evaluate.get_spec` takes.
    grid : str or GridAxis, or a list of one or two
        ``"NAME=LO:HI:N:log|lin"`` (the command line's ``--grid``).
    stream, truth : ImuStream, GroundTruth or None
        The samples in memory (``truth`` may be None for the ``*_nll`` metrics); or else
    file : str or Path
        A recording (read with its truth, ``truth_file`` or ``NAME.truth.csv`` beside it), or with
        ``runs`` a generated dataset whose twin is simulated again with ``runs`` seeds (from
        ``seed``, default the recorded one) and the metrics averaged over them (their std too).
    metric : str
        What the best point minimises (:data:`~imusim.analysis.studies.sweep.grid.KALMAN_METRICS`, ...).
    params : dict
        The estimator's other parameters, fixed.
    window_s : (float, float) or None; settle_s : float
        Score only ``A <= t - t0 <= B`` [s], and not the first ``settle_s`` seconds [s].
    profile : str, Path, Profile or None
        The sensor profile of the theoretical optimum (and of the Monte Carlo twins); None: the
        dataset's where ``file`` has one, else no theory.
    executor : imusim.core.executors.Executor or None
        Where the Monte Carlo runs go (opened and closed by the caller); None: in this process.
    progress : callable(done) or None
        Called with the number of grid points done (one stream) or of runs done (``runs``).

    Returns
    -------
    SweepResult
    """
    from imusim.analysis.scoring.evaluate import get_spec
    from imusim.sensor.profile import Profile, load_profile

    if (stream is None) == (file is None):
        raise ValueError("give either a stream or a file")
    if runs is not None and file is None:
        raise ValueError("Monte Carlo runs (runs=) need a generated dataset's file")
    spec = get_spec(estimator)
    fixed = dict(params or {})
    axes = check_request(spec, grid, fixed, metric)
    per_run = std = None
    if runs is not None:
        from imusim.analysis.studies.montecarlo import plan_runs, sweep_runs
        from imusim.formats.dataset import DatasetRef

        dataset = DatasetRef.beside(file)
        plan = plan_runs(dataset, runs, seed=seed, profile=profile)
        mean, std, per_run = sweep_runs(
            plan,
            spec.name,
            axes,
            metric=metric,
            fixed=fixed,
            window=window_s,
            settle_s=settle_s,
            executor=executor,
            per_run=True,
            on_done=progress,
        )
        stream = truth = None
        source = {
            "file": str(dataset.imu_path),
            **plan.twin.describe(),
            "base_seed": plan.base_seed,
            "seeds": list(plan.seeds),
        }
        profile = plan.twin.profile
    else:
        if file is not None:
            from imusim.formats.dataset import DatasetRef
            from imusim.formats.recording import read_with_truth

            dataset = DatasetRef.beside(file)
            # the likelihood metrics need no truth: a real recording has none
            rec = read_with_truth(file, truth=truth_file, required=not metric.endswith("_nll"))
            stream, truth = rec.stream, rec.truth
            source_file = str(dataset.imu_path)
            profile = dataset.profile_source(profile, required=False)
        else:
            source_file = stream.source
        mean = sweep_stream(
            spec,
            stream,
            truth,
            axes,
            metric=metric,
            fixed=fixed,
            window_s=window_s,
            settle_s=settle_s,
            consistency=True,
            progress=progress,
        )
        source = {"file": source_file, "truth": None if truth is None else truth.source}
    if not isinstance(profile, Profile):
        profile = load_profile(profile) if profile else None

    result = SweepResult(
        spec.name,
        axes,
        metric,
        mean,
        std,
        runs=runs or 1,
        fixed=fixed,
        units={p.name: p.unit for p in spec.params},
        source=source,
        per_run=per_run,
        profile_name=None if profile is None else profile.name,
    )
    variance = is_variance_grid(spec.name, axes)
    if variance and profile is not None:
        result.theory = theoretical_optimum(profile, "roll" if metric.startswith("roll") else "pitch")
    if stream is not None and len(stream.t_s) > 1:
        dt_s = float(np.median(np.diff(stream.t_s)))
    else:
        dt_s = None if profile is None else 1.0 / profile.rate_hz
    result.summary = summarise_sweep(result, dt_s=dt_s, per_run=per_run, profile=profile)
    if variance and stream is not None:
        result.lab_settings = lab_settings_metrics(
            result, stream, truth, spec, window_s=window_s, settle_s=settle_s
        )
    return result


def lab_points(result: SweepResult):
    """The lab's four (gyro_var, acc_var) settings where ``result`` is a variance grid, else None
    (the points a heatmap marks)."""
    return LAB_SETTINGS if is_variance_grid(result.estimator, result.axes) else None
