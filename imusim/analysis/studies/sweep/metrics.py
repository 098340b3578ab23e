"""The metrics over a sweep's grid for one stream: the compiled kernel for a Kalman filter's
variances, else the estimator run once per grid point; and the metrics at the lab's settings.
"""

from __future__ import annotations

import math

import numpy as np

from imusim.analysis.scoring.scoring import scoring_mask  # the samples a sweep scores: those score() scores
from imusim.analysis.studies.sweep.grid import (
    CONSISTENCY_METRICS,
    GENERIC_METRICS,
    LAB_SETTINGS,
    VARIANCE_ESTIMATORS,
    GridAxis,
    is_variance_grid,
)
from imusim.analysis.studies.sweep.kernel import kalman_grid_metrics
from imusim.core.errors import UserError


def generic_grid_metrics(
    spec,
    stream,
    truth,
    points: list[dict],
    fixed: dict,
    *,
    window_s=None,
    settle_s: float = 0.0,
    progress=None,
    consistency: str | None = None,
) -> dict:
    """:data:`GENERIC_METRICS` for any estimator, one run per point (a loop, not vectorised).

    The numbers of :func:`imusim.analysis.scoring.scoring.score` (``heading_free=True``), with the truth brought
    onto the estimates' times once (again only if an estimate comes on other times) and only the
    RMSEs computed. ``consistency``: also :data:`CONSISTENCY_METRICS` over the same samples
    (the first one left out of NIS): ``"required"`` (a UserError for an estimator without
    diagnostics) or ``"if_any"`` (NaN for one without).
    """
    from imusim.analysis.scoring import scoring
    from imusim.analysis.scoring import consistency as cs
    from imusim.analysis.scoring.evaluate import run_estimator

    prepared = None  # (times, q_true, ypr_true, mask) of the last estimate's times
    out = {
        k: np.full(len(points), np.nan)
        for k in GENERIC_METRICS + (CONSISTENCY_METRICS if consistency else ())
    }
    for i, pt in enumerate(points):
        try:
            est = run_estimator(spec, stream, {**fixed, **pt})
        except UserError as exc:
            raise UserError(f"{exc} (grid point {pt})") from None
        window = scoring.check_scoring_args(window_s, settle_s)  # as score(): ValueError
        t_est = np.asarray(est.t_s, dtype=np.float64)
        if prepared is None or not np.array_equal(t_est, prepared[0]):
            q_true, usable, ypr_true = scoring.truth_for_scoring(truth, t_est)
            prepared = (
                t_est,
                q_true,
                ypr_true,
                scoring.scoring_mask(t_est, usable, window_s=window, settle_s=settle_s),
            )
        _, q_true, ypr_true, mask = prepared
        sc = scoring.heading_free_rmse_deg(est, q_true, ypr_true, mask)
        p, r = sc["pitch"], sc["roll"]
        out["pitch_rmse"][i] = np.nan if p is None else p
        out["roll_rmse"][i] = np.nan if r is None else r
        out["inclination_rmse"][i] = np.nan if sc["inclination"] is None else sc["inclination"]
        if consistency and (cs.has_diagnostics(est) or consistency == "required"):
            if not cs.has_diagnostics(est):
                raise UserError(
                    f"estimator '{spec.name}' gives no covariance: no NEES/NIS "
                    f"metrics (Kalman-type estimators have them)"
                )
            nees, d_dof = cs.nees_samples(est, q_true, ypr_true)
            nis, m_dof = cs.nis_samples(est)
            nis_mask = mask.copy()
            nis_mask[:1] = False  # the first innovation compares the start with itself
            for key, vals_, dof, mk in (("nees", nees, d_dof, mask), ("nis", nis, m_dof, nis_mask)):
                st = cs.chi_square_stat(vals_[mk], dof)
                if st is not None:
                    out[key][i], out[f"{key}_hits"][i] = st.mean, st.hit_rate
                    out[f"{key}_misfit"][i] = abs(math.log10(st.mean / dof)) if st.mean > 0 else math.inf
        if progress is not None:
            progress(i + 1)
    out["tilt_rmse"] = np.sqrt(0.5 * (out["pitch_rmse"] ** 2 + out["roll_rmse"] ** 2))
    return out


def sweep_stream(
    spec,
    stream,
    truth,
    axes: list,
    *,
    metric: str,
    fixed: dict | None = None,
    window_s=None,
    settle_s: float = 0.0,
    progress=None,
    consistency: bool | None = None,
) -> dict:
    """All metrics over the grid for one stream: dict name -> array of the grid's shape.

    ``truth`` may be None for the ``*_nll`` metrics of the Kalman sweep. ``consistency``: also
    the :data:`CONSISTENCY_METRICS` (None: when ``metric`` is one of them; True: whenever the
    estimator has diagnostics).
    """
    fixed = dict(fixed or {})
    want = metric in CONSISTENCY_METRICS if consistency is None else bool(consistency)
    shape = tuple(a.n for a in axes)
    grids = np.meshgrid(*[a.values() for a in axes], indexing="ij")
    t = stream.t_s
    ypr, mask = _truth_and_mask(stream, truth, window_s=window_s, settle_s=settle_s)
    if is_variance_grid(spec.name, axes):
        by_name = {a.name: g.ravel() for a, g in zip(axes, grids)}
        x0, P0 = _kalman_start(spec, fixed)
        vals = kalman_grid_metrics(
            t,
            stream.acc_m_s2,
            stream.gyro_rad_s,
            by_name["gyro_var"],
            by_name["acc_var"],
            truth_ypr_rad=ypr,
            mask=mask,
            x0=x0,
            P0=P0,
            progress=progress,
            consistency=want,
        )
    else:
        if truth is None:
            raise UserError(f"sweeping '{spec.name}' needs a ground truth")
        points = [{a.name: float(g.ravel()[i]) for a, g in zip(axes, grids)} for i in range(grids[0].size)]
        mode = None if not want else ("required" if metric in CONSISTENCY_METRICS else "if_any")
        vals = generic_grid_metrics(
            spec,
            stream,
            truth,
            points,
            fixed,
            window_s=window_s,
            settle_s=settle_s,
            progress=progress,
            consistency=mode,
        )
    _check_metric(metric, vals, spec)
    # metrics that need a truth are NaN everywhere without one: leave them out
    return {k: v.reshape(shape) for k, v in vals.items() if k == metric or np.any(np.isfinite(v))}


def _truth_and_mask(stream, truth, *, window_s=None, settle_s: float = 0.0):
    """(true yaw/pitch/roll [rad] on the stream's times or None without a truth, scored samples);
    UserError when no sample is left."""
    from imusim.analysis.scoring.scoring import truth_for_scoring

    t = stream.t_s
    if truth is not None:
        _, valid, ypr = truth_for_scoring(truth, t)
    else:
        ypr, valid = None, np.ones(len(t), bool)
    mask = scoring_mask(t, valid, window_s=window_s, settle_s=settle_s)
    if not mask.any():
        raise UserError("no sample left to score (check --window and --settle)")
    return ypr, mask


def _kalman_start(spec, fixed: dict):
    """(x0, P0) of :func:`kalman_grid_metrics` for the estimator's fixed parameters."""
    if spec.name == "kalman_lab":
        return (
            float(fixed.get("est_angle0", spec.defaults()["est_angle0"])),
            float(fixed.get("est_var0", spec.defaults()["est_var0"])),
        )
    return fixed.get("x0"), fixed.get("P0")


def _check_metric(metric: str, vals: dict, spec) -> None:
    if metric not in vals:
        raise UserError(
            f"metric '{metric}' is not computed for '{spec.name}'; choose one of {', '.join(sorted(vals))}"
        )


def lab_settings_metrics(result, stream, truth, spec, *, window_s=None, settle_s: float = 0.0) -> list[dict]:
    """The sweep's metrics at the lab's four settings (computed exactly, not read off the grid):
    one :func:`kalman_grid_metrics` call for the four pairs (each pair's numbers are those of a
    call with that pair alone).

    ``result``: the finished :class:`~imusim.analysis.studies.sweep.result.SweepResult` (its
    metric and fixed parameters; not imported here, so that the Monte Carlo runs, which import
    this module, do not reach the valley summary and through it the Kalman theory).
    """
    if spec.name not in VARIANCE_ESTIMATORS:  # not a variance sweep: one grid point per setting
        out = []
        for qi, ri in LAB_SETTINGS:
            ax = [GridAxis("gyro_var", qi, qi, 1, "lin"), GridAxis("acc_var", ri, ri, 1, "lin")]
            vals = sweep_stream(
                spec,
                stream,
                truth,
                ax,
                metric=result.metric,
                fixed=result.fixed,
                window_s=window_s,
                settle_s=settle_s,
            )
            out.append(
                {
                    "gyro_var": float(qi),
                    "acc_var": float(ri),
                    **{k: float(v.ravel()[0]) for k, v in vals.items() if np.isfinite(v.ravel()[0])},
                }
            )
        return out
    fixed = dict(result.fixed or {})
    ypr, mask = _truth_and_mask(stream, truth, window_s=window_s, settle_s=settle_s)
    x0, P0 = _kalman_start(spec, fixed)
    q = np.array([qi for qi, _ in LAB_SETTINGS], dtype=np.float64)
    r = np.array([ri for _, ri in LAB_SETTINGS], dtype=np.float64)
    vals = kalman_grid_metrics(
        stream.t_s,
        stream.acc_m_s2,
        stream.gyro_rad_s,
        q,
        r,
        truth_ypr_rad=ypr,
        mask=mask,
        x0=x0,
        P0=P0,
        consistency=result.metric in CONSISTENCY_METRICS,
    )
    _check_metric(result.metric, vals, spec)
    return [
        {
            "gyro_var": float(qi),
            "acc_var": float(ri),
            **{k: float(v[i]) for k, v in vals.items() if np.isfinite(v[i])},
        }
        for i, (qi, ri) in enumerate(LAB_SETTINGS)
    ]
