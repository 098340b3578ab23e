"""What a sweep says beyond its best point: the valley (the best ratio and the range within 5 %
of the minimum), the edge flag, the spread over Monte Carlo runs, the multi-state filters' Q/R
theory (:func:`summarise_sweep`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from imusim.analysis.studies.sweep.theory import steady_state

if TYPE_CHECKING:
    from imusim.analysis.studies.sweep.result import SweepResult

VALLEY_TOLERANCE = 0.05  # a point is "in the valley" when its metric is within 5 % of the minimum
SHARP_FACTOR = 3.0  # a run's minimum is "sharp" when its 5 % range is this many times narrower
_RATIO_RTOL = 1e-9  # grid points whose ratios agree this closely share one valley abscissa


def valley_metric(metric: str) -> bool:
    """True for a metric a valley is read on: a positive error (RMSE, max), not a likelihood or
    a signed mean."""
    return metric.endswith("_rmse") or metric.endswith("_max")


@dataclass(frozen=True)
class MinimumRange:
    """The minimum of a metric along one abscissa (a parameter or a ratio of two).

    Attributes
    ----------
    best, lo, hi : float      the abscissa of the minimum and the ends of the contiguous range
                              whose metric is within ``tolerance`` of the minimum
    best_value : float        the minimum
    tolerance : float
    best_on_edge : bool       the minimum is at the smallest or largest abscissa reached
    range_on_edge : bool      the range reaches an end (it is then a bound, not a range)
    width_decades : float     log10(hi / lo) (positive abscissas), else hi - lo
    n_points : int            grid points within the tolerance
    """

    best: float
    lo: float
    hi: float
    best_value: float
    tolerance: float
    best_on_edge: bool
    range_on_edge: bool
    width_decades: float
    n_points: int

    def to_dict(self) -> dict:
        return asdict(self)


def floor_curve(x, values) -> tuple[np.ndarray, np.ndarray]:
    """The lowest finite value at each distinct abscissa: (sorted abscissas (M,), floor (M,)).

    Abscissas that agree to a relative 1e-9 count as one (the ratios of a log grid scaled in
    both variances agree to rounding)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    v = np.asarray(values, dtype=np.float64).ravel()
    ok = np.isfinite(x) & np.isfinite(v)
    if not ok.any():
        return np.zeros(0), np.zeros(0)
    x, v = x[ok], v[ok]
    order = np.argsort(x, kind="stable")
    x, v = x[order], v[order]
    new = np.ones(len(x), bool)
    new[1:] = np.abs(np.diff(x)) > _RATIO_RTOL * np.maximum(np.abs(x[1:]), 1e-300)
    starts = np.flatnonzero(new)
    return x[starts], np.minimum.reduceat(v, starts)


def valley_abscissa(result: SweepResult) -> np.ndarray | None:
    """The ratio of every grid point (the grid's shape) when :func:`valley` reads the sweep as a
    valley, else None."""
    from imusim import estimators

    names = [a.name for a in result.axes]
    grids = np.meshgrid(*[a.values() for a in result.axes], indexing="ij")
    try:
        spec = estimators.get(result.estimator)
    except KeyError:
        return None
    pnames = {p.name for p in spec.params}
    fixed = {**spec.defaults(), **(result.fixed or {})}
    if len(names) == 2 and all(n.endswith("_var") for n in names):
        num = "gyro_var" if "gyro_var" in names else names[0]
        den = names[1] if names[0] == num else names[0]
        return grids[names.index(num)] / grids[names.index(den)]
    if len(names) == 1 and names[0] in ("gyro_var", "acc_var") and {"gyro_var", "acc_var"} <= pnames:
        other = "acc_var" if names[0] == "gyro_var" else "gyro_var"
        if fixed.get(other) is None or not float(fixed[other]) > 0:
            return None
        g = grids[0] if names[0] == "gyro_var" else float(fixed[other])
        a = grids[0] if names[0] == "acc_var" else float(fixed[other])
        return g / a
    return None


def minimum_range(x, values, *, tolerance: float = VALLEY_TOLERANCE) -> MinimumRange | None:
    """:class:`MinimumRange` of ``values`` over the abscissas ``x`` (any order, repeats allowed:
    the smallest value at each abscissa counts, as the floor of a valley seen from its side).

    None when no value is finite.
    """
    xs, floor = floor_curve(x, values)
    if len(xs) == 0:
        return None
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v) & np.isfinite(np.asarray(x, dtype=np.float64).ravel())]
    i = int(np.argmin(floor))
    fmin = float(floor[i])
    limit = fmin + tolerance * abs(fmin)
    a = i
    while a > 0 and floor[a - 1] <= limit:
        a -= 1
    b = i
    while b < len(xs) - 1 and floor[b + 1] <= limit:
        b += 1
    lo, hi = float(xs[a]), float(xs[b])
    width = math.log10(hi / lo) if lo > 0 and hi > 0 else hi - lo
    return MinimumRange(
        best=float(xs[i]),
        lo=lo,
        hi=hi,
        best_value=fmin,
        tolerance=tolerance,
        best_on_edge=len(xs) > 1 and i in (0, len(xs) - 1),
        range_on_edge=len(xs) > 1 and (a == 0 or b == len(xs) - 1),
        width_decades=float(width),
        n_points=int(np.count_nonzero(v <= limit)),
    )


@dataclass(frozen=True)
class Valley:
    """A sweep read as a valley: the best ratio ``numerator / denominator`` and its range.

    Attributes
    ----------
    numerator, denominator : str     parameter names (gyro_var / acc_var for the Kalman filters)
    unit : str                       of the ratio
    ratio : MinimumRange             over the ratio
    tau_s, tau_lo_s, tau_hi_s : float or None
        The 1-D Kalman filter's steady-state time constant ``dt (1 - K) / K`` at the best ratio
        and at the ends of the range (exact for kalman and kalman_lab; for the multi-state
        filters the time constant their angle part would have alone). The range's ends swap:
        a larger ratio is a shorter tau.
    dt_s : float or None             the sample period used for tau
    """

    numerator: str
    denominator: str
    unit: str
    ratio: MinimumRange
    tau_s: float | None = None
    tau_lo_s: float | None = None
    tau_hi_s: float | None = None
    dt_s: float | None = None

    def to_dict(self) -> dict:
        return {
            "numerator": self.numerator,
            "denominator": self.denominator,
            "unit": self.unit,
            **{f"ratio_{k}": v for k, v in self.ratio.to_dict().items()},
            "tau_s": self.tau_s,
            "tau_lo_s": self.tau_lo_s,
            "tau_hi_s": self.tau_hi_s,
            "dt_s": self.dt_s,
        }


def _tau_s(ratio_per_s: float, dt_s: float) -> float:
    return float(steady_state(ratio_per_s, 1.0, dt_s)["tau_s"])


def valley(
    result: SweepResult, *, dt_s: float | None = None, values: dict | None = None, units: dict | None = None
) -> Valley | None:
    """The sweep as a valley over ``gyro_var / acc_var`` (or the ratio of two swept
    variances), or None when the sweep is not one (other parameters, a likelihood metric).

    A 2-D grid over two variances: every point's ratio, the floor of the metric at each ratio.
    A 1-D sweep of ``gyro_var`` or ``acc_var`` of a filter that has both: the ratio with the
    other one's fixed (or default) value. ``values``: the metric grids to read (default: the
    result's means, e.g. one run's grids instead).
    """
    from imusim import estimators

    if not valley_metric(result.metric):
        return None
    vals = np.asarray((values or result.values)[result.metric], dtype=np.float64)
    ratio = valley_abscissa(result)
    if ratio is None:
        return None
    names = [a.name for a in result.axes]
    if len(names) == 2:
        num = "gyro_var" if "gyro_var" in names else names[0]
        den = names[1] if names[0] == num else names[0]
    else:
        num, den = "gyro_var", "acc_var"
    spec = estimators.get(result.estimator)
    mr = minimum_range(ratio, vals)
    if mr is None:
        return None
    u = units or {p.name: p.unit for p in spec.params}
    unit = (
        "1/s"
        if (num, den) == ("gyro_var", "acc_var") and u.get(num) == "rad^2/s" and u.get(den) == "rad^2"
        else f"({u.get(num, '-')})/({u.get(den, '-')})"
    )
    out = Valley(numerator=num, denominator=den, unit=unit, ratio=mr, dt_s=dt_s)
    if dt_s and unit == "1/s" and mr.best > 0:
        from dataclasses import replace

        out = replace(
            out,
            tau_s=_tau_s(mr.best, dt_s),
            tau_lo_s=_tau_s(mr.hi, dt_s),
            tau_hi_s=_tau_s(mr.lo, dt_s) if mr.lo > 0 else math.inf,
        )
    return out


def best_on_edge(result: SweepResult) -> list[str]:
    """Names of the axes on whose first or last value the best point lies (axes of one value
    excepted): a minimum there may lie outside the grid."""
    idx = result.best()["index"]
    return [a.name for a, i in zip(result.axes, idx) if a.n > 1 and i in (0, a.n - 1)]


@dataclass(frozen=True)
class RunSpread:
    """How the best point moves from run to run (``sweep --runs``).

    Attributes
    ----------
    abscissa : str                     what is minimised over: the ratio or the swept parameter
    per_run : list of MinimumRange     one per run, in the order of the seeds
    mean : MinimumRange                of the mean curve
    best_log10_std : float or None     standard deviation of log10(per-run best) [decades]
    sharp_runs : list of int           runs whose 5 % range is SHARP_FACTOR times narrower than
                                       the mean curve's (a lucky minimum)
    """

    abscissa: str
    per_run: list
    mean: MinimumRange
    best_log10_std: float | None
    sharp_runs: list

    def to_dict(self) -> dict:
        return {
            "abscissa": self.abscissa,
            "per_run": [m.to_dict() for m in self.per_run],
            "mean": self.mean.to_dict(),
            "best_log10_std": self.best_log10_std,
            "sharp_runs": list(self.sharp_runs),
            "sharp_factor": SHARP_FACTOR,
        }


def run_spread(result: SweepResult, per_run: list[dict], *, dt_s: float | None = None) -> RunSpread | None:
    """:class:`RunSpread` of a Monte Carlo sweep from each run's metric grids.

    The abscissa: the valley's ratio (:func:`valley`), else the single swept parameter of a 1-D
    sweep; None for a 2-D sweep that is not a valley.
    """
    mean_valley = valley(result, dt_s=dt_s)
    if mean_valley is not None:
        per = [valley(result, dt_s=dt_s, values=r).ratio for r in per_run]
        mean = mean_valley.ratio
        name = f"{mean_valley.numerator}/{mean_valley.denominator}"
    elif len(result.axes) == 1:
        x = result.axes[0].values()
        per = [minimum_range(x, r[result.metric]) for r in per_run]
        mean = minimum_range(x, result.values[result.metric])
        name = result.axes[0].name
    else:
        return None
    if mean is None or any(p is None for p in per):
        return None
    bests = np.array([p.best for p in per])
    spread = float(np.std(np.log10(bests), ddof=1)) if len(per) > 1 and np.all(bests > 0) else None
    sharp = [i for i, p in enumerate(per) if p.width_decades * SHARP_FACTOR < mean.width_decades]
    return RunSpread(abscissa=name, per_run=per, mean=mean, best_log10_std=spread, sharp_runs=sharp)


def _sharp_line(mr: MinimumRange) -> list[str]:
    if mr.n_points > 1 or mr.best_on_edge:
        return []
    return [
        f"WARNING: a sharp minimum (one grid point within {100 * mr.tolerance:.0f} %): errors "
        "may cancel there by luck (a bias against a scale error); check it with --runs on a "
        "profile that draws them per run (bias_sigma), and tune on the mean"
    ]


def valley_lines(
    v: Valley | None,
    spread: RunSpread | None,
    edge: list[str],
    curve: MinimumRange | None = None,
    axis: str | None = None,
) -> list[str]:
    """Text lines of the valley (or of a 1-D ``curve``'s minimum over ``axis``), the edge flag
    and the run spread (for the ``sweep`` command)."""
    out = []
    if curve is not None and v is None:
        out.append(
            f"minimum: best {axis} = {curve.best:.4g}, within "
            f"{100 * curve.tolerance:.0f} % of the minimum ({curve.best_value:.4g}) for "
            f"{curve.lo:.4g} .. {curve.hi:.4g} ({curve.n_points} grid points)"
        )
        out += _sharp_line(curve)
    if v is not None:
        r = v.ratio
        line = (
            f"valley: best {v.numerator}/{v.denominator} = {r.best:.4g} {v.unit}, within "
            f"{100 * r.tolerance:.0f} % of the minimum ({r.best_value:.4g}) for "
            f"{r.lo:.4g} .. {r.hi:.4g} {v.unit} ({r.n_points} grid points)"
        )
        if v.tau_s is not None:
            line += f"; time constant tau = {v.tau_s:.4g} s ({v.tau_lo_s:.4g} .. {v.tau_hi_s:.4g} s)"
        out.append(line)
        out += _sharp_line(r)
        if r.best_on_edge:
            out.append(
                "WARNING: the best ratio is at the edge of the ratios the grid reaches: "
                "the minimum may lie outside it; widen the grid"
            )
        elif r.range_on_edge:
            out.append("note: the 5 % range reaches the edge of the grid's ratios: that end is a bound")
    if edge and v is None:
        out.append(
            f"WARNING: the best point is on the grid's edge ({', '.join(edge)}): the "
            "minimum may lie outside the grid"
        )
    if spread is not None:
        bests = ", ".join(f"{p.best:.3g}" for p in spread.per_run)
        line = f"runs: best {spread.abscissa} per run {bests}"
        if spread.best_log10_std is not None:
            line += f" (spread {spread.best_log10_std:.2f} decades)"
        out.append(line)
        for i in spread.sharp_runs:
            p = spread.per_run[i]
            out.append(
                f"WARNING: run {i}'s minimum ({p.best_value:.4g} at {p.best:.3g}) is much "
                f"sharper than the mean curve's ({p.width_decades:.2f} against "
                f"{spread.mean.width_decades:.2f} decades within 5 %): a minimum one run "
                "finds by luck; tune on the mean"
            )
    return out


@dataclass(frozen=True)
class SweepSummary:
    """What a sweep says beyond its best point: the valley, the edge flag, the spread over
    runs and the multi-state filters' Q/R theory (:func:`summarise_sweep`)."""

    valley: Valley | None
    best_on_edge: list
    spread: RunSpread | None
    theory_qr: dict | None
    curve: MinimumRange | None = None  # a 1-D sweep that is not a valley: its minimum
    axis: str | None = None

    def to_dict(self) -> dict:
        return {
            "valley": None if self.valley is None else self.valley.to_dict(),
            "minimum": None if self.curve is None else self.curve.to_dict(),
            "best_on_edge": list(self.best_on_edge),
            "runs_spread": None if self.spread is None else self.spread.to_dict(),
            "theory_qr": self.theory_qr,
        }

    def lines(self) -> list[str]:
        out = valley_lines(self.valley, self.spread, self.best_on_edge, self.curve, self.axis)
        if self.theory_qr is not None:
            p = self.theory_qr["params"]
            u = self.theory_qr["units"]
            out.append(
                f"theory ({self.theory_qr['estimator']}, {self.theory_qr['discretisation']}): "
                + ", ".join(f"{k} = {v:.4g} {u[k]}" for k, v in p.items())
            )
        return out


def summarise_sweep(
    result: SweepResult, *, dt_s: float | None, per_run: list | None = None, profile=None
) -> SweepSummary:
    """:class:`SweepSummary` of a finished sweep; ``per_run``: each run's metric grids (Monte
    Carlo); ``profile``: the sensor profile for the kalman2 / mekf theory (None: none)."""
    from imusim.analysis.studies.kalman_theory import recommend

    theory = None
    if profile is not None and result.estimator in ("kalman2", "mekf"):
        theory = recommend(profile, result.estimator).to_dict()
    spread = run_spread(result, per_run, dt_s=dt_s) if per_run and len(per_run) > 1 else None
    v = valley(result, dt_s=dt_s)
    curve = None
    if v is None and len(result.axes) == 1 and valley_metric(result.metric):
        curve = minimum_range(result.axes[0].values(), result.values[result.metric])
    return SweepSummary(
        valley=v,
        best_on_edge=best_on_edge(result),
        spread=spread,
        theory_qr=theory,
        curve=curve,
        axis=result.axes[0].name if len(result.axes) == 1 else None,
    )
