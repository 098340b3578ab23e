"""Typed results of the lab (:func:`imusim.lab.run.run_lab`): one dataclass per figure and
recording, the Kalman question, the variance sweeps and the twins.

Each result holds the numbers that go to ``metrics.json`` and the series its figure draws. A
field marked :func:`series` is drawn but not written; a field marked :func:`optional` is left
out of ``metrics.json`` when it is None (the truth-based numbers of a real recording);
:func:`metrics_of` turns a result into the JSON document. Angles are in degrees, times in
seconds after the recording's first sample, variances in the units of the lab's Kalman filter
(gyro_var [rad^2/s], acc_var [rad^2]).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


def series(default=None):
    """A field drawn in a figure but not written to metrics.json."""
    return field(default=default, metadata={"json": False}, repr=False, compare=False)


def optional():
    """A number that exists only where the truth does (twins): left out of metrics.json if None."""
    return field(default=None, metadata={"omit_none": True})


def metrics_of(obj):
    """The metrics.json document of a result (dataclasses become dicts, series are left out)."""
    if hasattr(obj, "metrics"):
        return obj.metrics()
    if is_dataclass(obj):
        out = {}
        for f in fields(obj):
            if not f.metadata.get("json", True):
                continue
            v = getattr(obj, f.name)
            if v is None and f.metadata.get("omit_none"):
                continue
            out[f.name] = metrics_of(v)
        return out
    if isinstance(obj, dict):
        return {k: metrics_of(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [metrics_of(v) for v in obj]
    return obj


@dataclass(kw_only=True)
class Pair(Generic[T]):
    """One analysis on the real recording (None where it is missing) and on its twin."""

    real: T | None
    twin: T | None

    def items(self) -> list[tuple[str, T]]:
        """[(kind, result)] of the kinds present, real first."""
        return [(k, v) for k, v in (("real", self.real), ("twin", self.twin)) if v is not None]


# ---------------------------------------------------------------------------------------------
# Figures 1-8
# ---------------------------------------------------------------------------------------------


@dataclass(kw_only=True)
class Plateau:
    """Mean angle over one still window [deg]."""

    window_s: list[float]
    acc_deg: float
    truth_deg: float | None = optional()
    acc_over_truth: float | None = optional()


@dataclass(kw_only=True)
class TiltFigure:
    """Figures 1 (pitch) and 2 (roll): the accelerometer angle and its plateaus."""

    plateaus: list[Plateau]
    axis: str = series("pitch")
    t_s: np.ndarray = series()
    acc_deg: np.ndarray = series()
    truth_deg: np.ndarray | None = series()


@dataclass(kw_only=True)
class StaticNoise:
    """Figure 3: the accelerometer angles at rest, mean and standard deviation [deg]."""

    pitch_mean_deg: float
    pitch_std_deg: float
    roll_mean_deg: float
    roll_std_deg: float
    truth_pitch_deg: float | None = optional()
    truth_roll_deg: float | None = optional()
    t_s: np.ndarray = series()
    pitch_series_deg: np.ndarray = series()
    roll_series_deg: np.ndarray = series()
    truth_pitch_series_deg: np.ndarray | None = series()


@dataclass(kw_only=True)
class LowpassFilter:
    """One Butterworth low-pass of figure 4 (order 2) and its measured lag."""

    name: str
    cutoff_hz: float
    lab_normalisation: bool
    effective_cutoff_hz: float
    group_delay_ms: float
    lag_ms: float
    lag_reference: str
    rmse_vs_truth_deg: float | None = optional()
    pitch_deg: np.ndarray = series()


@dataclass(kw_only=True)
class LowpassFigure:
    """Figure 4: the accelerometer pitch low-passed at 10 and 3 Hz, correct and lab normalisation."""

    filters: list[LowpassFilter]
    t_s: np.ndarray = series()
    raw_deg: np.ndarray = series()
    truth_deg: np.ndarray | None = series()


@dataclass(kw_only=True)
class GyroYaw:
    """Figure 5: yaw from the integrated gyro_z, raw and with the static recording's bias removed."""

    hold_window_s: list[float]
    raw_hold_deg: float
    raw_end_deg: float
    static_bias_z_rad_s: float | None = optional()
    debiased_hold_deg: float | None = optional()
    debiased_end_deg: float | None = optional()
    truth_hold_deg: float | None = optional()
    t_s: np.ndarray = series()
    raw_deg: np.ndarray = series()
    debiased_deg: np.ndarray | None = series()
    truth_deg: np.ndarray | None = series()


@dataclass(kw_only=True)
class DriftVariant:
    """The gyro integrated on the static recording, one way of treating its bias.

    ``angles_deg`` (N, 3): the integrated x, y, z rates [deg]; ``end_deg`` and ``maxabs_deg``: its
    last value and largest magnitude per axis.
    """

    name: str  # "none", "mean" or "linear"
    end_deg: tuple[float, float, float]
    maxabs_deg: tuple[float, float, float]
    angles_deg: np.ndarray = series()


@dataclass(kw_only=True)
class DriftFigure:
    """Figures 6 (no bias removed) and 7 (mean, and the lab's linear model, removed)."""

    variants: list[DriftVariant]
    bias_rad_s: list[float] | None = None  # the static recording's mean rate (figure 6 only)
    t_s: np.ndarray = series()

    def metrics(self) -> dict:
        # metrics.json keeps the flat keys of the first release (``none_end_x_deg`` ...)
        out = {}
        for v in self.variants:
            for i, ax in enumerate("xyz"):
                out[f"{v.name}_end_{ax}_deg"] = v.end_deg[i]
                out[f"{v.name}_maxabs_{ax}_deg"] = v.maxabs_deg[i]
        if self.bias_rad_s is not None:
            out["bias_rad_s"] = self.bias_rad_s
        return out


@dataclass(kw_only=True)
class KalmanSetting:
    """The lab's Kalman code at one (gyro_var, acc_var): steady gain, time constant, plateau."""

    gyro_var: float
    acc_var: float
    K: float
    tau_s: float
    plateau_deg: float
    rmse_vs_truth_deg: float | None = optional()
    pitch_deg: np.ndarray = series()


@dataclass(kw_only=True)
class KalmanFigure:
    """Figure 8: the lab's Kalman code at its four settings."""

    settings: list[KalmanSetting]
    acc_plateau_deg: float
    t_s: np.ndarray = series()
    acc_deg: np.ndarray = series()
    gyro_deg: np.ndarray = series()
    truth_deg: np.ndarray | None = series()


# ---------------------------------------------------------------------------------------------
# The open question, the sweeps, the twins
# ---------------------------------------------------------------------------------------------


@dataclass(kw_only=True)
class QuestionSetting:
    """One lab setting examined for the question (see :func:`imusim.lab.analyses.kalman_question`)."""

    gyro_var: float
    acc_var: float
    ratio_per_s: float
    K: float
    tau_s: float
    cutoff_hz: float
    lab_plateau_deg: float
    lab_offset_from_acc_deg: float
    predicted_offset_b_tau_deg: float
    lab_plateau_over_acc: float
    debiased_plateau_deg: float
    correct_plateau_deg: float
    start_error_deg: float
    start_settle_s: float
    same_ratio_10x_smaller_maxdiff_deg: float
    accumulated_gyroVarAcc_maxdiff_from_acc_deg: float
    lab_rmse_vs_truth_deg: float | None = optional()
    debiased_rmse_vs_truth_deg: float | None = optional()
    correct_rmse_vs_truth_deg: float | None = optional()
    lab_deg: np.ndarray = series()
    lab_nobias_deg: np.ndarray = series()
    correct_deg: np.ndarray = series()
    same_ratio_deg: np.ndarray = series()


@dataclass(kw_only=True)
class KalmanQuestion:
    """Why the lab's Kalman output looked "scaled by the ratio of the variances" (figure 9)."""

    gyro_x_bias_rad_s: float
    bias_source: str
    dt_s: float
    acc_plateau_deg: float
    truth_plateau_deg: float | None
    settings: list[QuestionSetting]
    acc_rmse_vs_truth_deg: float | None
    t_s: np.ndarray = series()
    acc_deg: np.ndarray = series()
    truth_deg: np.ndarray | None = series()

    def setting(self, gyro_var: float, acc_var: float) -> QuestionSetting:
        return next(s for s in self.settings if (s.gyro_var, s.acc_var) == (gyro_var, acc_var))


@dataclass(kw_only=True)
class SweepShift:
    """The Kalman variance sweep on the pitch twin under one profile variant (figure 10)."""

    label: str
    profile: str
    theory: dict  # :func:`imusim.analysis.studies.sweep.theoretical_optimum`
    gyro_bias_x_rad_s: float
    acc_plateau_error_deg: float
    peak_rate_deg_s: float
    rect_rule_error_deg: float
    best: dict  # the best grid point: gyro_var, acc_var and the metric
    best_ratio_per_s: float
    best_ratio_over_theory: float
    best_tau_s: float
    theory_tau_s: float
    result: object = series()  # the whole grid, :class:`imusim.analysis.studies.sweep.SweepResult`


@dataclass(kw_only=True)
class MappedKeyframe:
    """A twin keyframe angle: what the recording's accelerometer showed, and the true angle that
    makes the profile's accelerometer show it."""

    t_s: float
    axis: str
    acc_deg: float
    true_deg: float


@dataclass(kw_only=True)
class TwinsInfo:
    profile: str
    seed: int
    keyframes_mapped: dict[str, list[MappedKeyframe]]
    # {key: scenario}: a shipped scenario's name (razor_pitch55_twin), else the file written
    # beside the datasets (twins/pitch55.toml)
    scenarios: dict[str, str]


@dataclass(kw_only=True)
class LabResult:
    """Everything the lab computed; :meth:`metrics` is the document of ``metrics.json``."""

    fig1: Pair[TiltFigure]
    fig2: Pair[TiltFigure]
    fig3: Pair[StaticNoise]
    fig4: Pair[LowpassFigure]
    fig5: Pair[GyroYaw]
    fig6: Pair[DriftFigure]
    fig7: Pair[DriftFigure]
    fig8: Pair[KalmanFigure]
    question: Pair[KalmanQuestion]
    twins: TwinsInfo
    real_dir: str
    real_found: list[str]
    sweep_best_point_shift: list[SweepShift]
    real_missing: list[str] = series(())  # recordings not found in real_dir
    # the static twin against the static recording (None without the recording)
    twin_versus_real: object = series(None)  # imusim.analysis.studies.twin_compare.TwinComparison
    twin_static_t_s: object = series(None)
    real_static_t_s: object = series(None)
    # "why inflate Q": one row per error source (imusim.analysis.studies.kalman_theory.InflationRow)
    q_inflation: list = series(())

    def metrics(self, runtime_s: float | None = None) -> dict:
        """The metrics.json document (``runtime_s``: the wall time of the whole run, if given)."""
        out = {}
        for f in fields(self):
            if f.metadata.get("json", True):
                out[f.name] = metrics_of(getattr(self, f.name))
        if self.twin_versus_real is not None:
            cmp = self.twin_versus_real
            out["twin_versus_real"] = {
                "passed": bool(cmp.passed),
                "tests": [
                    {
                        "statistic": t.statistic,
                        "unit": t.unit,
                        "real": t.real,
                        "twin": t.twin,
                        "test": t.test,
                        "p_value": t.p_value,
                        "band": None if t.band is None else list(t.band),
                        "passed": bool(t.passed),
                        "gating": bool(t.gating),
                    }
                    for t in cmp.tests
                ],
            }
        if self.q_inflation:
            out["q_inflation"] = [metrics_of(r) for r in self.q_inflation]
        if runtime_s is not None:
            out["runtime_s"] = runtime_s
        return out
