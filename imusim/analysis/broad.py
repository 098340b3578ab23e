"""Scoring an estimator on BROAD trials the way BROAD does (the trials are read by
:mod:`imusim.formats.broad`): inclination, heading and total RMSE over the ``movement`` samples.

BROAD: Laidig, Caruso, Cereatti, Seel, "BROAD - A Benchmark for Robust Inertial Orientation
Estimation", Data 6(7):72, 2021, doi:10.3390/data6070072; data CC BY 4.0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imusim.analysis.scoring import broad_rmse_deg, quat_errors_rad
from imusim.core.types import GroundTruth, ImuStream


@dataclass
class TrialResult:
    """One trial scored the BROAD way.

    Attributes
    ----------
    trial : str                    file stem
    total_rmse_deg, heading_rmse_deg, inclination_rmse_deg : float or None
        heading and total are None for an estimate whose heading is free (6-axis)
    n_samples : int                movement samples with finite truth
    t_s : (N,) float64             time [s]
    inclination_err_deg : (N,) float64   per-sample inclination error [deg] (NaN where no truth)
    valid : (N,) bool              movement mask
    """

    trial: str
    total_rmse_deg: float | None
    heading_rmse_deg: float | None
    inclination_rmse_deg: float | None
    n_samples: int
    t_s: np.ndarray
    inclination_err_deg: np.ndarray
    valid: np.ndarray

    def to_dict(self) -> dict:
        return {
            "trial": self.trial,
            "inclination_rmse_deg": self.inclination_rmse_deg,
            "total_rmse_deg": self.total_rmse_deg,
            "heading_rmse_deg": self.heading_rmse_deg,
            "n_samples": self.n_samples,
        }


def score_trial(spec, stream: ImuStream, truth: GroundTruth, params: dict | None = None) -> TrialResult:
    """Run the estimator ``spec`` (an :class:`~imusim.estimators.registry.EstimatorSpec`; a 9-axis one gets
    the magnetometer) on a trial and score its quaternion with BROAD's definitions over the
    movement samples."""
    from imusim.analysis.evaluate import run_estimator

    return score_estimate(run_estimator(spec, stream, params), stream, truth)


def score_estimate(est, stream: ImuStream, truth: GroundTruth) -> TrialResult:
    """Score an estimate already made on a trial (:func:`score_trial` without the run). Heading
    and total error only when ``est.heading_meaningful`` (else None: a free heading is no error)."""
    q = est.quaternion()
    errs = quat_errors_rad(q, truth.q_world_sensor)
    r = broad_rmse_deg(q, truth.q_world_sensor, truth.valid, errs=errs)
    inc = np.degrees(errs["inclination"])
    valid = np.ones(len(truth), bool) if truth.valid is None else truth.valid
    has_heading = bool(est.heading_meaningful)
    return TrialResult(
        truth.meta.get("trial", stream.source),
        r["total_rmse_deg"] if has_heading else None,
        r["heading_rmse_deg"] if has_heading else None,
        r["inclination_rmse_deg"],
        r["n_samples"],
        stream.t_s,
        inc,
        valid,
    )


def mean_of(results: list[TrialResult], key: str) -> float | None:
    """Mean of one metric over trials (None if any trial has none)."""
    vals = [getattr(r, key) for r in results]
    if not vals or any(v is None for v in vals):
        return None
    return float(np.mean(vals))
