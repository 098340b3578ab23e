"""The BROAD figure: one trial's inclination error against time, the scored movement phase
shaded (``imu-testbench broad --out DIR``)."""

from __future__ import annotations

import numpy as np

from imusim.viz.plots import figure, finish_axes, png_bytes


def inclination_figure(result, estimator: str) -> bytes:
    """PNG bytes: the inclination error [deg] of ``estimator`` against time [s] on one trial.

    Parameters
    ----------
    result : imusim.analysis.scoring.broad.TrialResult
        The trial's per-sample errors (``t_s`` (N,) [s], ``inclination_err_deg`` (N,) [deg]),
        its movement mask ``valid`` (N,) and its RMSE over the movement samples.
    estimator : str
        Name shown in the legend and the title.
    """
    fig, ax = figure(width=10, height=4)
    t = result.t_s
    ax.plot(t, result.inclination_err_deg, lw=0.7, color="C0", label=f"{estimator}: inclination error")
    mv = result.valid.astype(float)
    edges = np.flatnonzero(np.diff(np.concatenate([[0.0], mv, [0.0]])))
    for k, (a, b) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(
            t[a],
            t[min(b, len(t)) - 1],
            color="0.85",
            zorder=0,
            label="movement phase (scored)" if k == 0 else None,
        )
    if result.inclination_rmse_deg is not None:
        ax.axhline(
            result.inclination_rmse_deg,
            color="C3",
            ls="--",
            lw=1,
            label=f"RMSE over movement = {result.inclination_rmse_deg:.2f} deg",
        )
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(bottom=0)
    finish_axes(
        ax,
        xlabel="time [s]",
        ylabel="inclination error [deg]",
        title=f"BROAD {result.trial}: inclination error of {estimator}",
        legend_loc="upper right",
    )
    fig.text(
        0.99,
        0.01,
        "data: BROAD, Laidig et al. 2021, CC BY 4.0",
        ha="right",
        va="bottom",
        fontsize=6,
        color="0.4",
    )
    return png_bytes(fig)
