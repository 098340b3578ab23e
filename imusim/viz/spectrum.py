"""Figure of :func:`imusim.analysis.signals.spectrum.analyse`: PSD per axis, rotor lines, spectrogram."""

from __future__ import annotations

import numpy as np

from imusim.analysis.signals.spectrum import Spectrum
from imusim.viz.plots import figure, finish_axes, png_bytes

_COLOURS = {"x": "tab:red", "y": "tab:green", "z": "tab:blue"}


def spectrum_png(spec: Spectrum, title: str) -> bytes:
    """PNG: accelerometer PSD [(m/s^2)^2/Hz] and gyro PSD [(rad/s)^2/Hz] against frequency [Hz],
    log scale, with the folded rotor harmonics marked and the peaks labelled; below, the
    accelerometer spectrogram (norm of the three axes) when the analysis has one."""
    rows = 3 if spec.spectrogram is not None else 2
    fig, axes = figure(rows, 1, width=10.0, height=3.4 * rows)
    for ax, kind, unit in ((axes[0], "acc", "(m/s^2)^2/Hz"), (axes[1], "gyro", "(rad/s)^2/Hz")):
        for a in "xyz":
            ax.semilogy(
                spec.freqs_hz,
                np.maximum(spec.psd[f"{kind}_{a}"], 1e-30),
                color=_COLOURS[a],
                lw=0.9,
                label=f"{kind} {a}",
            )
        marked: list[float] = []
        for line in spec.rotor_lines:  # one mark per folded place (rotors within 1 Hz)
            f = line.folded_hz[kind]
            if any(abs(m - f) < 1.0 for m in marked):
                continue
            marked.append(f)
            ax.axvline(f, color="0.4", ls=":", lw=0.8)
            ax.text(
                f,
                0.02,
                f" {line.k}x",
                transform=ax.get_xaxis_transform(),
                fontsize=7,
                va="bottom",
                color="0.3",
            )
        for p in spec.peaks:
            if p.channel.startswith(kind) and p.label:
                y = spec.psd[p.channel][np.argmin(abs(spec.freqs_hz - p.f_hz))]
                ax.annotate(
                    " ".join(p.label.split(" ")[:2]),
                    (p.f_hz, y),
                    fontsize=7,
                    xytext=(3, 3),
                    textcoords="offset points",
                    color=_COLOURS[p.channel[-1]],
                )
        ax.set_xlim(0, spec.freqs_hz[-1])
        what = "accelerometer" if kind == "acc" else "gyroscope"
        rot = (
            ""
            if spec.rotor_hz is None
            else f"; rotors {', '.join(f'{f:.1f}' for f in spec.rotor_hz)} Hz (dotted: kx folded)"
        )
        finish_axes(
            ax,
            xlabel="frequency [Hz]",
            ylabel=f"PSD [{unit}]",
            title=f"{title}: {what} Welch PSD{rot}",
            legend_loc="lower left",
        )
    if spec.spectrogram is not None:
        t, f, sxx = spec.spectrogram
        ax = axes[2]
        total = np.maximum(sxx.sum(axis=0), 1e-12)
        mesh = ax.pcolormesh(t, f, 10 * np.log10(total), shading="auto", cmap="viridis")
        cb = fig.colorbar(mesh, ax=ax)
        cb.set_label("acc PSD, x+y+z [dB re 1 (m/s^2)^2/Hz]")
        finish_axes(
            ax,
            xlabel="time [s]",
            ylabel="frequency [Hz]",
            title="accelerometer spectrogram (1 s Hann windows)",
            legend=False,
        )
    return png_bytes(fig)


__all__ = ["spectrum_png"]
