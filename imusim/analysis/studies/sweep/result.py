"""A finished sweep, :class:`SweepResult`: the grid, every metric, and what ``imu-testbench
sweep`` writes beside them (the theory, the valley summary, the provenance); ``to_json()`` and
``to_csv()`` are the bytes of ``sweep.json`` and ``sweep.csv``. :func:`imusim.analysis.studies.sweep.run.run_sweep`
makes one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from imusim.analysis.studies.sweep.grid import METRIC_UNITS
from imusim.core.errors import UserError

if TYPE_CHECKING:
    from pathlib import Path

    from imusim.analysis.studies.sweep.valley import SweepSummary


@dataclass
class SweepResult:
    """A finished sweep.

    Attributes
    ----------
    estimator : str
    axes : list[GridAxis]           one or two
    metric : str                     the metric the best point minimises
    values : dict name -> (n1[, n2]) arrays of every metric (mean over runs)
    std : dict or None               the same shapes: standard deviation over Monte Carlo runs
    runs : int
    fixed : dict                     the other estimator parameters
    units : dict or None             parameter name -> unit (the estimator's ``Param.unit``)
    source : dict or None            provenance: the file, its truth, or the twin and the seeds
    theory : dict or None            :func:`~imusim.analysis.studies.sweep.theory.theoretical_optimum`
                                     (a variance grid with a known profile)
    lab_settings : list or None      the metrics at the lab's four settings (a variance grid on
                                     one stream)
    summary : SweepSummary or None   the valley, the edge flag, the spread over runs
    per_run : list or None           each Monte Carlo run's metric grids
    profile_name : str or None       the sensor profile the theory is of
    """

    estimator: str
    axes: list
    metric: str
    values: dict
    std: dict | None = None
    runs: int = 1
    fixed: dict | None = None
    units: dict | None = None
    source: dict | None = None
    theory: dict | None = None
    lab_settings: list | None = None
    summary: SweepSummary | None = None
    per_run: list | None = None
    profile_name: str | None = None

    def best(self) -> dict:
        """The grid point with the smallest finite ``metric``: ``{axis: value, ..., metric: v}``."""
        v = np.asarray(self.values[self.metric], dtype=np.float64)
        if not np.any(np.isfinite(v)):
            raise UserError(f"metric '{self.metric}' is not finite anywhere on the grid (is a truth needed?)")
        idx = np.unravel_index(int(np.nanargmin(v)), v.shape)
        out = {ax.name: float(ax.values()[i]) for ax, i in zip(self.axes, idx)}
        out["index"] = [int(i) for i in idx]
        out[self.metric] = float(v[idx])
        for k, arr in self.values.items():
            if k != self.metric and np.isfinite(arr[idx]):
                out[k] = float(arr[idx])
        return out

    def rows(self):
        """Yield one tuple per grid point: axis values then every metric (sorted names)."""
        names = sorted(self.values)
        grids = np.meshgrid(*[a.values() for a in self.axes], indexing="ij")
        flat = [g.ravel() for g in grids]
        cols = [self.values[k].ravel() for k in names]
        if self.std is not None:
            cols += [self.std[k].ravel() for k in names]
        for i in range(flat[0].size):
            yield tuple(f[i] for f in flat) + tuple(c[i] for c in cols)

    def column_names(self, units: dict) -> list[str]:
        """CSV header matching :meth:`rows`: ``gyro_var_rad2_s``, ..., ``pitch_rmse_deg``, ..."""

        def unit_tag(u: str) -> str:
            return "" if u == "1" else u.replace("^", "").replace("/", "_").replace(" ", "")

        head = [
            f"{a.name}_{unit_tag(units[a.name])}" if units.get(a.name) not in (None, "", "-") else a.name
            for a in self.axes
        ]
        met = [
            f"{k}_{unit_tag(METRIC_UNITS.get(k.rsplit('_', 1)[-1], ''))}".rstrip("_")
            for k in sorted(self.values)
        ]
        if self.std is not None:
            met += [f"{m}_std" for m in met]
        return head + met

    def best_over_theory(self) -> dict | None:
        """The best point over the theory's: ``gyro_var``, ``acc_var`` and their ``ratio`` (1);
        None without a theory."""
        if self.theory is None:
            return None
        best = self.best()
        return {
            "gyro_var": best["gyro_var"] / self.theory["gyro_var_rad2_s"],
            "acc_var": best["acc_var"] / self.theory["acc_var_rad2"],
            "ratio": (best["gyro_var"] / best["acc_var"]) / self.theory["ratio_per_s"],
        }

    def to_dict(self) -> dict:
        """The document of ``sweep.json``: estimator, fixed parameters, grid, metric, runs,
        source, best point, theory, the metrics at the lab's settings, best over theory and the
        summary's fields (``valley``, ``minimum``, ``best_on_edge``, ``runs_spread``,
        ``theory_qr``)."""
        summary = {} if self.summary is None else self.summary.to_dict()
        return {
            "estimator": self.estimator,
            "fixed_params": self.fixed,
            "grid": [a.spec() for a in self.axes],
            "metric": self.metric,
            "runs": self.runs,
            "source": self.source,
            "best": self.best(),
            "theory": self.theory,
            "lab_settings": self.lab_settings,
            "best_over_theory": self.best_over_theory(),
            **summary,
        }

    def to_json(self) -> str:
        """``sweep.json``: :meth:`to_dict` as sorted, indented JSON (NaN as null)."""
        from imusim.analysis.studies.montecarlo import dumps

        return dumps(self.to_dict())

    def to_csv(self) -> str:
        """``sweep.csv``: :meth:`column_names` then one line per grid point (:meth:`rows`), 9
        significant digits."""
        header = ",".join(self.column_names(self.units or {})) + "\n"
        return header + "".join(",".join(f"{v:.9g}" for v in row) + "\n" for row in self.rows())

    def write(self, folder, *, force: bool = False, extra: dict | None = None) -> list[Path]:
        """Write ``sweep.csv``, the ``extra`` files (name -> bytes, e.g. ``{"sweep.png": png}``)
        and ``sweep.json`` into ``folder`` as one set (:class:`imusim.core.atomic.FileSet`):
        all published, ``sweep.json`` last, or, on any failure, an old sweep left whole; an
        existing file is replaced only with ``force``. Returns the paths, in that order."""
        from pathlib import Path

        from imusim.core.atomic import FileSet

        folder = Path(folder)
        files = {"sweep.csv": self.to_csv().encode("ascii"), **(extra or {})}
        files["sweep.json"] = self.to_json().encode()
        with FileSet(force=force) as fileset:
            for name, data in files.items():
                fileset.stage(folder / name).write(data)
            return fileset.commit()

    def lines(self) -> list[str]:
        """What ``imu-testbench sweep`` prints: the best point, the theory and the summary."""
        best = self.best()
        units = self.units or {}
        npts = int(np.prod([a.n for a in self.axes]))
        bp = ", ".join(f"{a.name} = {best[a.name]:.4g} {units.get(a.name, '')}" for a in self.axes)
        out = [
            f"best {self.metric} = {best[self.metric]:.5g} at {bp} ({npts} points"
            + (f", mean of {self.runs} runs" if self.runs > 1 else "")
            + ")"
        ]
        if self.theory is not None:
            th, r = self.theory, self.best_over_theory()
            out.append(
                f"theory ({self.profile_name}, {th['axis']}): gyro_var = {th['gyro_var_rad2_s']:.4g} "
                f"rad^2/s, acc_var = {th['acc_var_rad2']:.4g} rad^2 (ratio "
                f"{th['ratio_per_s']:.4g} 1/s); best/theory: gyro_var x{r['gyro_var']:.3g}, "
                f"acc_var x{r['acc_var']:.3g}, ratio x{r['ratio']:.3g}"
            )
        if self.summary is not None:
            out += self.summary.lines()
        return out
