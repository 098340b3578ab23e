"""Plot a ground-truth attitude: Z-X-Y Euler angles and the quaternion against time.

Euler angles (yaw, pitch, roll, degrees) are what people read; they jump by 360 deg where an
angle wraps and misbehave near pitch +-90 deg (a flip passes both), so a second panel shows the
quaternion, which stays continuous. Drawn by ``imu-testbench plot-truth`` (:mod:`imusim.cli.plot_truth`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imusim.core.types import GroundTruth
from imusim.viz.plots import figure, finish_axes, png_bytes

MIN_ANGLE_SPAN_DEG = 2.0  # an attitude flat to rounding error is drawn flat, not as noise


def truth_for_source(source: str) -> tuple[GroundTruth, str]:
    """The truth to plot for ``source`` and a title.

    Parameters
    ----------
    source : str
        A dataset (its ``NAME.txt``, ``NAME.json`` or ``NAME.truth.csv``: the truth file is read)
        or a scenario (a shipped name or a ``.toml``: simulated noise-free, in memory).

    Returns
    -------
    truth : GroundTruth
    title : str
    """
    from imusim.formats.dataset import DATASET_SUFFIXES, DatasetRef, read_truth_csv

    p = Path(source)
    if p.name.endswith(DATASET_SUFFIXES):
        ref = DatasetRef.open(p)
        return read_truth_csv(ref.truth_path), f"{ref.truth_path.name}: true attitude"
    from imusim.pipeline.memory import simulate
    from imusim.sim.scenario import load_scenario

    sc = load_scenario(source)
    _, truth = simulate(sc)
    return truth, f"{sc.name}: {sc.description}"


def truth_png(
    truth: GroundTruth,
    title: str = "",
    time_s: np.ndarray | None = None,
    t_range_s: tuple[float, float] | None = None,
) -> bytes:
    """A PNG of the truth attitude: Euler angles [deg] and quaternion against time [s].

    Parameters
    ----------
    truth : GroundTruth
        N rows of attitude.
    title : str
        Figure title (default the truth's source).
    time_s : (N,) float, optional
        Time axis [s]; default ``truth.t_sample_s`` if present, else ``truth.t_s`` from its
        first value.
    t_range_s : (float, float), optional
        Show only this time window [s] (a zoom, e.g. on a flip).

    Returns
    -------
    bytes
        The PNG.
    """
    if time_s is None:
        time_s = truth.t_sample_s if truth.t_sample_s is not None else truth.t_s - truth.t_s[0]
    ypr_deg = np.degrees(truth.ypr_rad)
    q = truth.q_world_sensor
    if t_range_s is not None:
        sel = (time_s >= t_range_s[0]) & (time_s <= t_range_s[1])
        time_s, ypr_deg, q = time_s[sel], ypr_deg[sel], q[sel]
    fig, (ax1, ax2) = figure(2, 1, width=9, height=6, sharex=True)
    for k, (name, color) in enumerate(zip(("yaw", "pitch", "roll"), ("C2", "C0", "C3"))):
        ax1.plot(time_s, ypr_deg[:, k], color=color, lw=1.2, label=name)
    lo, hi = float(np.nanmin(ypr_deg, initial=0.0)), float(np.nanmax(ypr_deg, initial=0.0))
    if hi - lo < MIN_ANGLE_SPAN_DEG:
        mid = 0.5 * (hi + lo)
        ax1.set_ylim(mid - MIN_ANGLE_SPAN_DEG / 2, mid + MIN_ANGLE_SPAN_DEG / 2)
    finish_axes(ax1, xlabel="time [s]", ylabel="angle [deg] (Z-X-Y)")
    for k, name in enumerate("wxyz"):
        ax2.plot(time_s, q[:, k], lw=1.0, label=f"q{name}")
    ax2.set_ylim(-1.05, 1.05)
    finish_axes(ax2, xlabel="time [s]", ylabel="quaternion [-] (q = -q)")
    ax2.legend(loc="best", fontsize=8, ncol=4)
    fig.suptitle(title or truth.source)
    return png_bytes(fig)


__all__ = ["truth_for_source", "truth_png"]
