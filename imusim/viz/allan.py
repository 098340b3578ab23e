"""Figure of an Allan-deviation analysis (:class:`imusim.analysis.signals.allan.AllanResult`)."""

from __future__ import annotations

import numpy as np

from imusim.viz.plots import figure, finish_axes, png_bytes

_COLOURS = {"x": "C0", "y": "C1", "z": "C2"}


def allan_figure(result, title: str | None = None) -> bytes:
    """PNG: gyroscope and accelerometer Allan deviation per axis (points with their 1-sigma
    band), the fitted -1/2 (white noise), 0 (bias instability) and +1/2 (random walk) lines of
    each axis, and the fitted values in the legend."""
    from imusim.analysis.signals.allan import AXES, adev_relative_sigma

    fig, axs = figure(1, 2, width=13, height=5.2)
    taus = np.asarray(result.taus_s)
    rel = adev_relative_sigma(result.n_samples, taus, result.rate_hz)
    fine = np.logspace(np.log10(taus[0]), np.log10(taus[-1]), 100)
    for ax, adev, fits, unit, name in (
        (axs[0], result.gyro_adev_rad_s, result.gyro_fit, "rad/s", "gyroscope"),
        (axs[1], result.acc_adev_m_s2, result.acc_fit, "m/s^2", "accelerometer"),
    ):
        for i, a in enumerate(AXES):
            c = _COLOURS[a]
            y = adev[:, i]
            f = fits[i]
            ax.fill_between(taus, y * (1 - rel), y * (1 + rel), color=c, alpha=0.15, lw=0)
            ax.plot(
                taus,
                y,
                "o",
                ms=3,
                color=c,
                label=f"{a}: N = {f.white_density:.3g} {unit}/sqrt(Hz), "
                f"B = {f.bias_instability:.2g} {unit}, "
                f"K = {f.random_walk:.2g} {unit}/sqrt(s)",
            )
            lines = f.adev_lines(fine)
            ax.plot(fine, lines["model"], "-", color=c, lw=1.0)
            for key, ls in (("white", "--"), ("bias_instability", ":"), ("random_walk", "-.")):
                v = lines[key]
                if np.any(v > 0):
                    ax.plot(fine, v, ls, color=c, lw=0.8, alpha=0.7)
        # a legend entry per line style (the colours are the axes)
        for ls, lab in (
            ("--", "slope -1/2: N / sqrt(tau)"),
            (":", "slope 0: 0.664 B"),
            ("-.", "slope +1/2: K sqrt(tau / 3)"),
            ("-", "sum of the three"),
        ):
            ax.plot([], [], ls, color="0.3", lw=1.0, label=lab)
        ax.set_xscale("log")
        ax.set_yscale("log")
        # the limits from the points with a few clusters at least (the last one has two)
        sure = adev[rel < 0.5]
        finite = sure[np.isfinite(sure) & (sure > 0)]
        if len(finite):
            ax.set_ylim(finite.min() / 3, finite.max() * 3)
        finish_axes(
            ax,
            xlabel="cluster time tau [s]",
            ylabel=f"Allan deviation [{unit}]",
            title=f"{name} ({result.n_samples} samples, {result.duration_s:.0f} s, {result.rate_hz:.2f} Hz)",
            legend_loc="upper right",
            fontsize=7,
        )
    if title:
        fig.suptitle(title, fontsize=10)
    return png_bytes(fig)


__all__ = ["allan_figure"]
