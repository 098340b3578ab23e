"""Parameter sweeps of an estimator, and the 1-D Kalman filter's theoretical optimum.

Pure computation: arrays in, arrays and dicts out; nothing here prints or plots
(:mod:`imusim.cli.sweep` does, with :func:`imusim.viz.plots.sweep_figure` for the heatmap). One
module per concern:

* :mod:`~imusim.analysis.studies.sweep.grid`: the axes (``name=lo:hi:n:log|lin``), the metric names and
  units, the lab's four settings;
* :mod:`~imusim.analysis.studies.sweep.theory`: the 1-D Kalman filter's theoretical optimum and steady
  state;
* :mod:`~imusim.analysis.studies.sweep.kernel`: the compiled kernel that runs every variance pair of a
  Kalman sweep in one pass;
* :mod:`~imusim.analysis.studies.sweep.metrics`: the metrics over the grid for one stream
  (:func:`sweep_stream`), and at the lab's settings;
* :mod:`~imusim.analysis.studies.sweep.valley`: the valley, the edge flag, the spread over runs;
* :mod:`~imusim.analysis.studies.sweep.result`: :class:`SweepResult`, everything ``sweep.json`` and
  ``sweep.csv`` hold;
* :mod:`~imusim.analysis.studies.sweep.run`: :func:`run_sweep`, the one call that makes it (behind
  ``imu-testbench sweep`` and ``im.sweep``).

The names below are those of the submodules, importable from here too.
"""

from imusim.analysis.studies.sweep.grid import (
    ACC_ANGLE_AXIS,
    AXIS_CHANNEL,
    CONSISTENCY_METRICS,
    GENERIC_METRICS,
    KALMAN_METRICS,
    LAB_SETTINGS,
    METRIC_UNITS,
    SCALES,
    VARIANCE_ESTIMATORS,
    GridAxis,
    is_variance_grid,
    parse_grid,
)
from imusim.analysis.studies.sweep.kernel import kalman_grid_metrics
from imusim.analysis.studies.sweep.metrics import generic_grid_metrics, lab_settings_metrics, sweep_stream
from imusim.analysis.studies.sweep.result import SweepResult
from imusim.analysis.studies.sweep.run import check_request, run_sweep
from imusim.analysis.studies.sweep.theory import steady_state, theoretical_optimum
from imusim.analysis.studies.sweep.valley import (
    SHARP_FACTOR,
    VALLEY_TOLERANCE,
    MinimumRange,
    RunSpread,
    SweepSummary,
    Valley,
    best_on_edge,
    floor_curve,
    minimum_range,
    run_spread,
    summarise_sweep,
    valley,
    valley_abscissa,
    valley_lines,
    valley_metric,
)

__all__ = [
    "ACC_ANGLE_AXIS",
    "AXIS_CHANNEL",
    "CONSISTENCY_METRICS",
    "GENERIC_METRICS",
    "KALMAN_METRICS",
    "LAB_SETTINGS",
    "METRIC_UNITS",
    "SCALES",
    "SHARP_FACTOR",
    "VALLEY_TOLERANCE",
    "VARIANCE_ESTIMATORS",
    "GridAxis",
    "MinimumRange",
    "RunSpread",
    "SweepResult",
    "SweepSummary",
    "Valley",
    "best_on_edge",
    "check_request",
    "floor_curve",
    "generic_grid_metrics",
    "is_variance_grid",
    "kalman_grid_metrics",
    "lab_settings_metrics",
    "minimum_range",
    "parse_grid",
    "run_spread",
    "run_sweep",
    "steady_state",
    "summarise_sweep",
    "sweep_stream",
    "theoretical_optimum",
    "valley",
    "valley_abscissa",
    "valley_lines",
    "valley_metric",
]
