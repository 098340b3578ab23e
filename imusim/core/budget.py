"""One work budget: the amount of work a request may plan, checked before anything is planned.

A request is refused up front, with the limit named, when it asks for more than these limits
(docs/robustness.md, "Limits"): a count typed with a few too many zeros (``--runs 100000000``, a
``1e10``-point sweep grid) used to build its whole plan in memory and die there, after tens of
seconds, instead of saying no at once.

========================  ======================  ============================================
limit                     value                   counts
========================  ======================  ============================================
:data:`MAX_RUNS`          100 000                 runs of one Monte Carlo study (``generate
                                                  --runs``, ``score --runs``, ``sweep --runs``)
:data:`MAX_GRID_POINTS`   1 000 000               points of one sweep grid (the product of the
                                                  axes' ``N``)
:data:`MAX_SAMPLES`       1e9                     IMU samples of one run (duration x rate)
:data:`MAX_OUTPUT_BYTES`  1e12 (1 TB)             bytes one request writes (all its runs)
========================  ======================  ============================================

The limits sit far above the studies the testbench ships (the lab sweep: 31 x 29 points;
Monte Carlo studies of tens of runs) and below what exhausts a workstation: the seeds of 10^5
runs take 0.75 s to plan (measured on 2 shared cores), 10^8 runs' took tens of seconds and then
the memory.
"""

from __future__ import annotations

import math

from imusim.core.errors import UsageError

#: most runs one Monte Carlo study may have
MAX_RUNS = 100_000
#: most points one sweep grid may have (all axes together)
MAX_GRID_POINTS = 1_000_000
#: most IMU samples one run may write (duration [s] x sample rate [Hz])
MAX_SAMPLES = 1_000_000_000
#: most bytes one request may write [B]
MAX_OUTPUT_BYTES = 1_000_000_000_000


def _count(value) -> str:
    return f"{value:,}" if isinstance(value, int) else f"{value:.4g}"


def _check(value, limit: int, name: str, claim: str, hint: str) -> None:
    # NaN compares false with everything: refused like an excess
    if not value <= limit:
        raise UsageError(
            f"{claim}, more than the work budget allows ({name} = {limit:,}; "
            f"docs/robustness.md, Limits): {hint}"
        )


def check_runs(runs: int, what: str = "--runs") -> int:
    """``runs`` if at most :data:`MAX_RUNS`, else a :class:`UsageError` naming the limit."""
    _check(runs, MAX_RUNS, "MAX_RUNS", f"{what} {_count(runs)}", "split the study into several")
    return runs


def check_grid_points(sizes, what: str = "the sweep grid") -> int:
    """The number of points of a grid whose axes have ``sizes`` points each (their product, an
    exact integer), if at most :data:`MAX_GRID_POINTS`, else a :class:`UsageError` naming the
    limit."""
    sizes = [int(n) for n in sizes]
    points = math.prod(sizes)
    claim = f"{what} has {' x '.join(map(_count, sizes))} = {_count(points)} points"
    _check(points, MAX_GRID_POINTS, "MAX_GRID_POINTS", claim, "use fewer points per axis")
    return points


def check_samples(samples: float, what: str = "the run") -> float:
    """``samples`` (one run's IMU samples) if at most :data:`MAX_SAMPLES`, else a
    :class:`UsageError` naming the limit."""
    claim = f"{what} has {_count(samples)} samples"
    _check(samples, MAX_SAMPLES, "MAX_SAMPLES", claim, "shorten --duration or lower the sample rate")
    return samples


def check_output_bytes(nbytes: float, what: str = "the request") -> float:
    """``nbytes`` (what one request writes, all its runs) if at most :data:`MAX_OUTPUT_BYTES`,
    else a :class:`UsageError` naming the limit."""
    claim = f"{what} would write about {_count(nbytes)} bytes"
    _check(nbytes, MAX_OUTPUT_BYTES, "MAX_OUTPUT_BYTES", claim, "write fewer or shorter runs")
    return nbytes


__all__ = [
    "MAX_GRID_POINTS",
    "MAX_OUTPUT_BYTES",
    "MAX_RUNS",
    "MAX_SAMPLES",
    "check_grid_points",
    "check_output_bytes",
    "check_runs",
    "check_samples",
]
