"""The lab report's figures (matplotlib), drawn from the typed results of :mod:`imusim.lab.results`.

Every function takes ``panels``, a list of ``(panel title, result)``, one panel per recording
(the real one and its twin, side by side), and returns PNG bytes. Time axes are seconds after the
recording's first sample, angles degrees. Nothing here computes a metric or writes a file.
"""

from __future__ import annotations

import numpy as np

from imusim.viz.plots import figure, finish_axes, png_bytes, sweep_figure

_LOWPASS_STYLES = {
    "10Hz_correct": ("C1", "-"),
    "3Hz_correct": ("C2", "-"),
    "10Hz_lab": ("C1", ":"),
    "3Hz_lab": ("C2", ":"),
}
_KALMAN_COLORS = ("C3", "C1", "C4", "C5")
_VARIANT_TEXT = {"none": "", "mean": ", mean removed", "linear": ", lab's linear model"}


def _row(panels, height: float):
    """A figure with one column per panel; the axes as a list."""
    fig, axes = figure(1, len(panels), width=6.5 * len(panels), height=height)
    return fig, (list(axes) if len(panels) > 1 else [axes])


def _grid(panels, height: float):
    """A figure of two rows and one column per panel; axes[row, column]."""
    fig, axes = figure(2, len(panels), width=6.5 * len(panels), height=height)
    return fig, np.asarray(axes).reshape(2, len(panels))


def _truth(ax, t, y, label="truth (simulator)"):
    if y is not None:
        ax.plot(t, y, color="k", lw=1.6, ls="--", label=label)


def tilt(panels, number: int) -> bytes:
    """Figures 1 and 2: the accelerometer angle with its plateaus (:class:`TiltFigure`)."""
    fig, axes = _row(panels, 4.6)
    for ax, (title, r) in zip(axes, panels):
        ax.plot(
            r.t_s,
            r.acc_deg,
            color="C0",
            lw=0.8,
            label=f"accelerometer {r.axis} (eq. {1 if r.axis == 'pitch' else 2})",
        )
        _truth(ax, r.t_s, r.truth_deg)
        for p in r.plateaus:
            a, b = p.window_s
            txt = f"plateau {p.acc_deg:.2f} deg"
            if p.truth_deg is not None:
                txt += f" (truth {p.truth_deg:.2f})"
            ax.axvspan(a, b, color="0.85", zorder=0)
            ax.annotate(
                txt,
                ((a + b) / 2, p.acc_deg),
                textcoords="offset points",
                xytext=(0, -14 if p.acc_deg < 0 else 8),
                ha="center",
                fontsize=7,
            )
        finish_axes(
            ax, xlabel="time [s]", ylabel=f"{r.axis} [deg]", title=f"Fig. {number}: {r.axis}, {title}"
        )
    return png_bytes(fig)


def static_noise(panels) -> bytes:
    """Figure 3: the accelerometer angles at rest (:class:`StaticNoise`)."""
    fig, axes = _row(panels, 4.6)
    for ax, (title, r) in zip(axes, panels):
        ax.plot(
            r.t_s,
            r.pitch_series_deg,
            lw=0.6,
            color="C0",
            label=f"acc pitch: {r.pitch_mean_deg:.2f} +- {r.pitch_std_deg:.2f} deg",
        )
        ax.plot(
            r.t_s,
            r.roll_series_deg,
            lw=0.6,
            color="C1",
            label=f"acc roll: {r.roll_mean_deg:.2f} +- {r.roll_std_deg:.2f} deg",
        )
        if r.truth_pitch_series_deg is not None:
            ax.plot(r.t_s, r.truth_pitch_series_deg, "k--", lw=1.4, label="truth pitch and roll (level)")
        finish_axes(
            ax,
            xlabel="time [s]",
            ylabel="angle [deg]",
            title=f"Fig. 3: static noise (mean +- std), {title}",
            legend_loc="center right",
        )
    return png_bytes(fig)


def lowpass(panels) -> bytes:
    """Figure 4: the low-passed accelerometer pitch, whole run and zoom (:class:`LowpassFigure`)."""
    fig, axes = _grid(panels, 8.0)
    for j, (title, r) in enumerate(panels):
        for i, (lo, hi) in enumerate(((0, r.t_s[-1]), (1.0, 6.0))):
            ax = axes[i, j]
            ax.plot(r.t_s, r.raw_deg, color="0.6", lw=0.6, label="accelerometer pitch, unfiltered")
            _truth(ax, r.t_s, r.truth_deg)
            for f in r.filters:
                c, ls = _LOWPASS_STYLES[f.name]
                what = (
                    f"lab's wn: {f.cutoff_hz:g} Hz -> {f.effective_cutoff_hz:.2g} Hz"
                    if f.lab_normalisation
                    else f"correct wn: {f.cutoff_hz:g} Hz"
                )
                ax.plot(r.t_s, f.pitch_deg, color=c, ls=ls, lw=1.2, label=f"{what}, lag {f.lag_ms:.0f} ms")
            ax.set_xlim(lo, hi)
            head = (
                f"Fig. 4: Butterworth low-pass (order 2), {title}"
                if i == 0
                else f"zoom on the nose-down move; lag vs {r.filters[0].lag_reference}"
            )
            finish_axes(ax, xlabel="time [s]", ylabel="pitch [deg]", title=head, legend=(i == 1), fontsize=7)
    return png_bytes(fig)


def gyro_yaw(panels) -> bytes:
    """Figure 5: yaw from the integrated gyro (:class:`GyroYaw`)."""
    fig, axes = _row(panels, 4.6)
    for ax, (title, r) in zip(axes, panels):
        ax.plot(
            r.t_s,
            r.raw_deg,
            color="C0",
            lw=1.0,
            label=f"gyro_z integrated, no bias removed (hold {r.raw_hold_deg:.2f} deg)",
        )
        if r.debiased_deg is not None:
            ax.plot(
                r.t_s,
                r.debiased_deg,
                color="C3",
                lw=1.0,
                label=f"static-file bias removed (hold {r.debiased_hold_deg:.2f}, end "
                f"{r.debiased_end_deg:+.2f} deg)",
            )
        _truth(ax, r.t_s, r.truth_deg, "truth yaw")
        finish_axes(
            ax, xlabel="time [s]", ylabel="yaw [deg]", title=f"Fig. 5: gyro yaw (rectangle rule), {title}"
        )
    return png_bytes(fig)


def drift(panels, number: int, truth_still: tuple[bool, ...]) -> bytes:
    """Figures 6 and 7: the gyro integrated on the static recording (:class:`DriftFigure`).

    ``truth_still``: per panel, whether the board is known to be still (a twin): the zero line is
    then labelled as the truth.
    """
    fig, axes = _row(panels, 4.6)
    symlog = number == 6
    for ax, (title, r), still in zip(axes, panels, truth_still):
        for v in r.variants:
            ls = ":" if v.name == "linear" else "-"
            for i, (ax_name, c) in enumerate(zip("xyz", ("C0", "C1", "C2"))):
                ax.plot(
                    r.t_s,
                    v.angles_deg[:, i],
                    color=c,
                    ls=ls,
                    lw=1.0,
                    label=f"gyro_{ax_name}{_VARIANT_TEXT[v.name]}: end {v.end_deg[i]:+.3f} deg",
                )
        if symlog:
            ax.set_yscale("symlog", linthresh=1.0)
        ax.axhline(0.0, color="k", ls="--", lw=1.2, label="truth (still)" if still else None)
        what = "static drift, no bias removed" if symlog else "static drift with the bias removed"
        finish_axes(
            ax,
            xlabel="time [s]",
            ylabel="integrated angle [deg]" + (" (symlog)" if symlog else ""),
            title=f"Fig. {number}: {what}, {title}",
            fontsize=7,
        )
    return png_bytes(fig)


def kalman(panels) -> bytes:
    """Figure 8: the lab's Kalman code at its four settings (:class:`KalmanFigure`)."""
    fig, axes = _row(panels, 4.6)
    for ax, (title, r) in zip(axes, panels):
        ax.plot(r.t_s, r.acc_deg, color="0.6", lw=0.6, label="accelerometer pitch")
        ax.plot(r.t_s, r.gyro_deg, color="C2", lw=0.9, label="gyro_x integrated (no bias removed)")
        for c, s in zip(_KALMAN_COLORS, r.settings):
            ax.plot(
                r.t_s,
                s.pitch_deg,
                color=c,
                lw=1.1,
                label=f"lab Kalman ({s.gyro_var:g},{s.acc_var:g}): tau {s.tau_s:.2f} s, "
                f"plateau {s.plateau_deg:.1f}",
            )
        _truth(ax, r.t_s, r.truth_deg)
        ax.set_ylim(-105, 20)  # room below the curves for the legend
        finish_axes(
            ax,
            xlabel="time [s]",
            ylabel="pitch [deg]",
            title=f"Fig. 8: the lab's Kalman code at (gyro_var, acc_var), {title}",
            legend=False,
        )
        ax.legend(loc="lower center", ncol=2, fontsize=6.5, framealpha=0.9)
    return png_bytes(fig)


def question(panels) -> bytes:
    """Figure 9: the lab's output against the bias-free and the correct filter, and the plateau
    offset measured against b * tau (:class:`KalmanQuestion`)."""
    fig, axes = _grid(panels, 8.5)
    for j, (title, q) in enumerate(panels):
        ax = axes[0, j]
        ax.plot(q.t_s, q.acc_deg, color="0.6", lw=0.6, label="accelerometer pitch")
        for (gv, av), c, c2 in (((0.01, 1), "C3", "C4"), ((1, 0.1), "C1", "C0")):
            s = q.setting(gv, av)
            ax.plot(q.t_s, s.lab_deg, color=c, lw=1.2, label=f"lab's code ({gv:g},{av:g}): bias left in")
            ax.plot(
                q.t_s,
                s.correct_deg,
                color=c2,
                lw=1.2,
                ls="--",
                label=f"correct ({gv:g},{av:g}): bias out, x0 = acc",
            )
        _truth(ax, q.t_s, q.truth_deg)
        ax.set_xlim(0, min(q.t_s[-1], 12.0))
        ax.set_ylim(-95, 15)  # room below the curves for the legend
        finish_axes(
            ax,
            xlabel="time [s]",
            ylabel="pitch [deg]",
            title=f"Fig. 9a: why the lab's output looked scaled, {title}",
            legend=False,
        )
        ax.legend(loc="lower center", ncol=2, fontsize=6.5, framealpha=0.9)
        ax = axes[1, j]
        tau = np.array([s.tau_s for s in q.settings])
        meas = np.array([s.lab_offset_from_acc_deg for s in q.settings])
        order = np.argsort(tau)
        tt = np.linspace(0, tau.max() * 1.1, 50)
        ax.plot(
            tt,
            np.degrees(q.gyro_x_bias_rad_s * tt),
            "k-",
            lw=1,
            label=f"predicted b * tau, b = {q.gyro_x_bias_rad_s:.4f} rad/s ({q.bias_source})",
        )
        ax.plot(
            tau[order],
            meas[order],
            "o",
            color="C3",
            ms=7,
            label="measured: lab plateau - accelerometer plateau (5.2-7.2 s)",
        )
        for s in q.settings:
            ax.annotate(
                f"({s.gyro_var:g}, {s.acc_var:g})",
                (s.tau_s, s.lab_offset_from_acc_deg),
                textcoords="offset points",
                xytext=(6, -10),
                fontsize=7,
            )
        finish_axes(
            ax,
            xlabel="steady-state time constant tau = T (1 - K) / K [s]",
            ylabel="plateau offset [deg]",
            title="Fig. 9b: the offset is the gyro bias times tau (tau set by the ratio)",
            fontsize=7,
            legend_loc="upper left",
        )
    return png_bytes(fig)


def sweep_shift(shift, lab_points) -> list[bytes]:
    """Figures 10a-d: the variance sweep's heatmap per profile variant (:class:`SweepShift`)."""
    units = {"gyro_var": "rad^2/s", "acc_var": "rad^2"}
    return [
        sweep_figure(
            v.result,
            units=units,
            theory=v.theory,
            lab_points=lab_points,
            title=f"Fig. 10{'abcd'[i]}: pitch RMSE vs truth, twin pitch55, {v.label}",
        )
        for i, v in enumerate(shift)
    ]


__all__ = ["drift", "gyro_yaw", "kalman", "lowpass", "question", "static_noise", "sweep_shift", "tilt"]
