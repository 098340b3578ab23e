"""What every benchmark area shares: the result row, targets, timing by medians, availability.

A benchmark function takes ``quick`` (bool) and returns a list of :class:`Row`. Functions are
registered with :func:`benchmark` in their area module; :func:`run_registered` runs them one by one,
turning :class:`NotAvailable` into a 'not available yet' row and any other exception into an 'error'
row, so one failing area never hides the others.
"""

from __future__ import annotations

import importlib.util
import os
import statistics
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

MEASURED = "measured"
NOT_AVAILABLE = "not available yet"
PEER_MISSING = "peer not installed"
ERROR = "error"


class NotAvailable(Exception):
    """A project module or command option the benchmark needs does not exist (yet)."""


@dataclass(frozen=True)
class Target:
    """A target from issue 7, evaluated on a row's measured numbers.

    Attributes
    ----------
    on : {'value', 'ratio'}
        Which number of the row the threshold applies to.
    op : {'>=', '<='}
    threshold : float
    text : str
        How the table shows it, e.g. ``'>= 1 M lines/s'``.
    """

    on: str
    op: str
    threshold: float
    text: str

    def __post_init__(self):
        if self.on not in ("value", "ratio"):
            raise ValueError(f"Target.on must be 'value' or 'ratio', got {self.on!r}")
        if self.op not in (">=", "<="):
            raise ValueError(f"Target.op must be '>=' or '<=', got {self.op!r}")

    def met(self, value: float | None, ratio: float | None) -> bool | None:
        """True/False from the measured number; None when that number was not measured."""
        x = value if self.on == "value" else ratio
        if x is None:
            return None
        return x >= self.threshold if self.op == ">=" else x <= self.threshold


@dataclass
class Row:
    """One line of the report.

    Attributes
    ----------
    area, what : str
        The benchmark area and what was measured.
    value : float or None
        The project's number, in ``unit`` (a throughput, a time [s] or a size [MB]).
    unit : str
    peer : str
        What the project is compared with (a peer library or a ceiling); '' for none.
    peer_value : float or None
        The peer's number in the same unit, measured in the same run.
    ratio : float or None
        How the two compare, as the row's ``ratio_meaning`` says (a speed-up, a fraction of the
        ceiling, or a size relative to the baseline).
    ratio_meaning : str
    target : str
        The target's text; '' for an informational row.
    met : bool or None
        Computed by the :class:`Target` from ``value``/``ratio`` (None: not measured, or no target).
    status : str
        'measured', 'not available yet', 'peer not installed' or 'error'.
    limited_by : str
        For a missed target: what limits it.
    note : str
        How it was measured (slices scaled per sample, quick-mode sizes, equality checks ...).
    quick : bool
        Measured at --quick sizes.
    details : dict
        Raw numbers: every repeat's time, sizes, diffs.
    """

    area: str
    what: str
    value: float | None = None
    unit: str = ""
    peer: str = ""
    peer_value: float | None = None
    ratio: float | None = None
    ratio_meaning: str = ""
    target: str = ""
    met: bool | None = None
    status: str = MEASURED
    limited_by: str = ""
    note: str = ""
    quick: bool = False
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


def make_row(
    area: str, what: str, *, target: Target | None = None, extra_ok: bool = True, limited_by: str = "", **kw
) -> Row:
    """A measured :class:`Row` whose ``met`` comes from ``target`` (and ``extra_ok``, a second
    condition such as identical output); ``limited_by`` is kept only when the target is missed."""
    row = Row(area=area, what=what, target=target.text if target else "", **kw)
    if target is not None:
        met = target.met(row.value, row.ratio)
        row.met = None if met is None else bool(met and extra_ok)
    if row.met is False:
        row.limited_by = limited_by
    return row


def speedup(project_value: float | None, peer_value: float | None) -> float | None:
    """project / peer for two throughputs (None if either is missing or the peer is 0)."""
    if project_value is None or peer_value is None or peer_value == 0:
        return None
    return project_value / peer_value


# ------------------------------------------------------------------------------------ timing


def median_time(fn: Callable[[], object], repeats: int, *, warmup: int = 1) -> tuple[float, list[float]]:
    """Median wall time [s] of ``fn()`` over ``repeats`` calls after ``warmup`` untimed calls
    (compilation, caches); returns (median, all times)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def interleaved_median_times(
    fns: list[Callable[[], object]], repeats: int, *, warmup: int = 1
) -> tuple[list[float], list[list[float]]]:
    """Median times [s] of several functions timed in turn (a, b, c, a, b, c, ...), so that a
    change in the machine's load hits all of them alike; returns (medians, times per function)."""
    for _ in range(warmup):
        for fn in fns:
            fn()
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for fn, ts in zip(fns, times):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
    return [statistics.median(ts) for ts in times], times


def paired_median_times(
    fn_a: Callable[[], object], fn_b: Callable[[], object], repeats: int, *, warmup: int = 1
) -> tuple[float, float, dict]:
    """:func:`interleaved_median_times` of two functions: (median_a, median_b,
    {'a_s': times, 'b_s': times})."""
    (ma, mb), (ta, tb) = interleaved_median_times([fn_a, fn_b], repeats, warmup=warmup)
    return ma, mb, {"a_s": ta, "b_s": tb}


def load_average_1min() -> float:
    """The machine's 1-minute load average (NaN where the OS has none): how shared it was."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


# ------------------------------------------------------------------------------- availability


def require_module(name: str):
    """Import and return module ``name``; :class:`NotAvailable` if it does not exist (yet).

    An existing module that fails to import raises its own error (an 'error' row, not a
    'not available yet' one)."""
    try:
        spec = importlib.util.find_spec(name)
    except ModuleNotFoundError:
        spec = None
    if spec is None:
        raise NotAvailable(f"module {name} not found")
    return importlib.import_module(name)


def peer_module(name: str):
    """Import and return peer library ``name``, or None if it is not installed."""
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


# ----------------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class Benchmark:
    area: str
    title: str
    func: Callable[[bool], list[Row]]


REGISTERED: list[Benchmark] = []


def benchmark(area: str, title: str):
    """Decorator: register ``func(quick) -> list[Row]`` under ``area`` with ``title`` (the
    row's name if it cannot run)."""

    def deco(func):
        REGISTERED.append(Benchmark(area, title, func))
        return func

    return deco


def run_one(bench: Benchmark, quick: bool) -> list[Row]:
    """Run one registered benchmark; never raises (failures become rows)."""
    try:
        rows = bench.func(quick)
    except NotAvailable as exc:
        return [Row(area=bench.area, what=bench.title, status=NOT_AVAILABLE, note=str(exc), quick=quick)]
    except Exception as exc:  # noqa: BLE001 - a failing benchmark is reported, not fatal
        return [
            Row(
                area=bench.area,
                what=bench.title,
                status=ERROR,
                note=f"{type(exc).__name__}: {exc}",
                quick=quick,
                details={"traceback": traceback.format_exc()},
            )
        ]
    for r in rows:
        r.quick = quick
    return rows
