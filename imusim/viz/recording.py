"""A recording's raw channels against time: accelerometer, gyroscope and, where the source has
one, magnetometer, each axis in the sensor frame with its unit."""

from __future__ import annotations

import numpy as np

from imusim.viz.plots import figure, finish_axes, png_bytes

#: lines longer than this are drawn as their min-max envelope per bin: a 10 M-sample recording
#: plots in a second and a single-sample spike still shows (every k-th sample would hide it)
MAX_POINTS = 4000
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")


def _envelope(t_s: np.ndarray, y: np.ndarray, n_bins: int):
    """(t (B,), lo (B, 3), hi (B, 3)): per bin of consecutive samples, the first time and the
    least and largest value of each column."""
    edges = np.linspace(0, len(t_s), n_bins + 1).astype(np.int64)
    starts = edges[:-1]
    return t_s[starts], np.minimum.reduceat(y, starts, axis=0), np.maximum.reduceat(y, starts, axis=0)


def recording_png(stream, *, title: str, window_s: tuple[float, float] | None = None) -> bytes:
    """PNG bytes: one panel per channel the stream carries, acc [m/s^2], gyro [rad/s] and mag
    [uT] (when ``stream.mag_uT`` is set), x, y, z against the time from the first sample [s].

    Parameters
    ----------
    stream : imusim.core.types.ImuStream
    title : str
    window_s : (A, B) or None
        Show only A <= t - t0 <= B [s]; None: the whole recording.

    Raises
    ------
    ValueError
        When the window holds no sample.
    """
    t_rel = np.asarray(stream.t_s, dtype=np.float64) - float(stream.t_s[0])
    keep = slice(None) if window_s is None else (t_rel >= window_s[0]) & (t_rel <= window_s[1])
    t_rel = t_rel[keep]
    if t_rel.size == 0:
        raise ValueError(f"no sample in the window {window_s[0]:g}:{window_s[1]:g} s")
    channels = [
        ("accelerometer", "acc [m/s^2]", stream.acc_m_s2),
        ("gyroscope", "gyro [rad/s]", stream.gyro_rad_s),
    ]
    if stream.mag_uT is not None:
        channels.append(("magnetometer", "mag [uT]", stream.mag_uT))
    fig, axes = figure(len(channels), 1, width=11.0, height=2.6 * len(channels) + 0.6, sharex=True)
    for ax, (name, ylabel, values) in zip(np.atleast_1d(axes), channels, strict=True):
        y = np.asarray(values, dtype=np.float64)[keep]
        if len(t_rel) > MAX_POINTS:
            tb, lo, hi = _envelope(t_rel, y, MAX_POINTS // 2)
            for i, axis in enumerate("xyz"):
                ax.fill_between(tb, lo[:, i], hi[:, i], color=AXIS_COLOURS[i], alpha=0.6, lw=0, label=axis)
            what = f"{name} (min-max per {len(t_rel) // (MAX_POINTS // 2)} samples)"
        else:
            for i, axis in enumerate("xyz"):
                ax.plot(t_rel, y[:, i], color=AXIS_COLOURS[i], lw=0.8, label=axis)
            what = name
        finish_axes(
            ax, xlabel="time from the first sample [s]", ylabel=ylabel, title=what, legend_loc="upper right"
        )
    fig.suptitle(title, fontsize=10)
    return png_bytes(fig)
