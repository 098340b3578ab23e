"""The "why inflate Q" figure: per error source, how inconsistent the white-noise theory's filter
is (mean NEES at the theory's Q and R) and the factor on Q (and on R, where scanned) that makes it
consistent (:func:`imusim.analysis.studies.kalman_theory.inflation_table`'s rows)."""

from __future__ import annotations

import math

import numpy as np

from imusim.viz.plots import figure, finish_axes, png_bytes


def _bar_values(values) -> tuple[np.ndarray, list[str]]:
    """Bar lengths for a log axis (a factor <= 1 is drawn at 1, a missing or infinite one as 0
    length) and the text beside each bar."""
    lengths, notes = [], []
    for v in values:
        if v is None:
            lengths.append(np.nan)
            notes.append("not scanned")
        elif not math.isfinite(v):
            lengths.append(np.nan)
            notes.append("none on the scanned range")
        else:
            lengths.append(max(float(v), 1.0))
            notes.append("1 (consistent)" if v <= 1.0 else f"{v:.3g}")
    return np.asarray(lengths), notes


def inflation_png(rows, *, title: str) -> bytes:
    """PNG bytes of two panels over the rows (one bar per error source, top to bottom in the
    table's order): the pooled mean NEES with the theory's Q and R against the dof [-], and the
    factor on Q (gyro_var, bias_var) and on R (acc_var) giving mean NEES = dof [-], log scales.

    Parameters
    ----------
    rows : sequence of kalman_theory.InflationRow
    title : str
    """
    from matplotlib.ticker import NullFormatter

    n = len(rows)
    fig, (ax_nees, ax_q) = figure(1, 2, width=12.0, height=1.6 + 0.45 * max(n, 5))
    y = np.arange(n)[::-1]
    labels = [r.source for r in rows]

    nees = np.asarray([r.nees_at_theory for r in rows], dtype=np.float64)
    ax_nees.barh(y, nees, color="tab:red", alpha=0.7, label="mean NEES, theory's Q and R")
    dofs = sorted({r.dof for r in rows})
    for d in dofs:
        ax_nees.axvline(d, color="k", ls="--", lw=1, label=f"dof = {d} (consistent)")
    ax_nees.set_xscale("log")
    ax_nees.set_xlim(
        min(float(np.nanmin(nees)), min(dofs)) / 2.0, max(float(np.nanmax(nees)), max(dofs)) * 2.0
    )
    ax_nees.set_yticks(y, labels, fontsize=8)
    finish_axes(
        ax_nees,
        xlabel="pooled mean NEES [-]",
        ylabel="error source (alone, on white noise)",
        legend_loc="lower right",
    )

    q_len, q_note = _bar_values([r.q_factor for r in rows])
    r_len, r_note = _bar_values([r.r_factor for r in rows])
    h = 0.38
    ax_q.barh(y + h / 2, q_len, height=h, color="tab:blue", label="factor on Q (gyro_var, bias_var)")
    ax_q.barh(y - h / 2, r_len, height=h, color="tab:orange", label="factor on R (acc_var), Q of the theory")
    top = np.nanmax(np.concatenate([q_len, r_len, [10.0]]))
    for yi, qn, rn, ql, rl in zip(y, q_note, r_note, q_len, r_len, strict=True):
        ax_q.text(ql if math.isfinite(ql) else 1.0, yi + h / 2, f" {qn}", va="center", fontsize=7)
        if rn != "not scanned":
            ax_q.text(rl if math.isfinite(rl) else 1.0, yi - h / 2, f" {rn}", va="center", fontsize=7)
    ax_q.set_xscale("log")
    ax_q.set_xlim(1.0, top * 30.0)
    ax_q.set_yticks(y, [""] * n)
    for ax in (ax_nees, ax_q):  # an empty row at the bottom: the legends cover no bar
        ax.set_ylim(-1.6, n - 0.5)
        ax.xaxis.set_minor_formatter(NullFormatter())  # decades only: minor labels collide
    finish_axes(ax_q, xlabel="factor for mean NEES = dof [-]", ylabel="", legend_loc="lower right")
    fig.suptitle(title, fontsize=10)
    return png_bytes(fig)
