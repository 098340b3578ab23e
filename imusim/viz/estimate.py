"""Figures of one estimator run: its angles, and against a truth its errors over time and their
distribution (``estimate --plot``, ``score --plot``).

Angles are Z-X-Y Euler angles in degrees (docs/conventions.md); an angle the estimator does not
estimate is left out. Errors are wrapped differences estimate minus truth.
"""

from __future__ import annotations

import numpy as np

from imusim.viz.plots import figure, finish_axes, png_bytes

ANGLES = ("yaw", "pitch", "roll")


def _present(estimate) -> list[int]:
    if estimate.q_world_sensor is not None:
        return [0, 1, 2]
    return [j for j, a in enumerate(ANGLES) if getattr(estimate, f"{a}_rad") is not None]


def estimate_png(estimate, *, title: str) -> bytes:
    """The estimated angles [deg] against time [s] from the first sample."""
    t = np.asarray(estimate.t_s) - estimate.t_s[0]
    ypr = np.degrees(estimate.ypr())
    fig, ax = figure(width=10.0, height=4.0)
    for j in _present(estimate):
        ax.plot(t, ypr[:, j], lw=1.0, label=ANGLES[j])
    finish_axes(ax, xlabel="time since the first sample [s]", ylabel="angle [deg]", title=title)
    return png_bytes(fig)


def evaluation_png(estimate, truth, *, window_s=None, settle_s: float = 0.0, title: str) -> bytes:
    """:func:`score_png` of an estimate against a :class:`~imusim.core.types.GroundTruth`: the
    truth on the estimate's times and the samples :func:`imusim.analysis.scoring.scoring.score` counts
    (``window_s``, ``settle_s`` [s] as for the score)."""
    from imusim.analysis.scoring.scoring import scoring_mask, truth_for_scoring

    q_true, usable, _ = truth_for_scoring(truth, estimate.t_s)
    valid = scoring_mask(estimate.t_s, usable, window_s=window_s, settle_s=settle_s)
    return score_png(estimate, q_true, valid, title=title)


def score_png(estimate, q_true: np.ndarray, valid: np.ndarray, *, title: str) -> bytes:
    """Three rows: estimate and truth per angle [deg]; the error over time [deg]; the error
    histogram [deg] of the scored samples.

    Parameters
    ----------
    estimate : AttitudeEstimate
    q_true : (N, 4) float
        The truth on the estimate's times, [w x y z] sensor-to-world (NaN rows where unknown).
    valid : (N,) bool
        The samples the score counts.
    """
    from imusim.core.rotations import euler_zxy_from_quat

    t = np.asarray(estimate.t_s) - estimate.t_s[0]
    est = np.degrees(estimate.ypr())
    ok = np.all(np.isfinite(q_true), axis=1)
    truth = np.full((len(t), 3), np.nan)
    truth[ok] = np.degrees(euler_zxy_from_quat(q_true[ok]))
    err = np.degrees(np.angle(np.exp(1j * np.radians(est - truth))))
    cols = _present(estimate)
    fig, axes = figure(3, 1, width=10.0, height=9.0)
    for j in cols:
        (line,) = axes[0].plot(t, est[:, j], lw=1.0, label=f"{ANGLES[j]} estimate")
        axes[0].plot(t, truth[:, j], lw=1.0, ls="--", color=line.get_color(), label=f"{ANGLES[j]} truth")
        masked = np.where(valid, err[:, j], np.nan)
        axes[1].plot(t, masked, lw=0.8, label=ANGLES[j])
        e = err[valid, j]
        e = e[np.isfinite(e)]
        if len(e):
            axes[2].hist(
                e,
                bins=60,
                histtype="step",
                lw=1.2,
                label=f"{ANGLES[j]}: RMSE {np.sqrt(np.mean(e**2)):.2f} deg",
            )
    finish_axes(axes[0], xlabel="time since the first sample [s]", ylabel="angle [deg]", title=title)
    finish_axes(
        axes[1],
        xlabel="time since the first sample [s]",
        ylabel="error, estimate - truth [deg]",
        title="error over time (scored samples)",
    )
    finish_axes(
        axes[2], xlabel="error [deg]", ylabel="samples [count]", title="error distribution (scored samples)"
    )
    return png_bytes(fig)


__all__ = ["estimate_png", "score_png"]
