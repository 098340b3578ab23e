"""Monte Carlo: the same scenario with N seeds, N independent runs, mean and std of each metric.

A run is a pure function of its item (scenario, profile, seed, what to compute), so the results
do not depend on the executor or on the number of workers: the items go through the ordered
``map`` of an :class:`~imusim.core.executors.Executor` the caller opens (none: this process), and
the summary is computed in the order of the seeds. :func:`plan_runs` checks a dataset's twin
(:meth:`imusim.formats.dataset.DatasetRef.twin`) and draws the N seeds with
:func:`imusim.core.executors.seeds_for_runs` (numpy ``SeedSequence`` of the base seed), so run
``i`` always gets the same seed.

The physics of a scenario is deterministic (the seed drives only the sensor errors), so each
process simulates it once and keeps the physics chunks (:func:`imusim.pipeline.memory.physics`);
every run then applies the sensor model with its own seed, formats the samples exactly as
``imu-testbench generate`` writes them in the dataset's format (Razor lines with their line
faults, or the float CSV rows) and reads them back, so a run sees what the file would hold.

Summaries (:func:`summarise`): for every numeric leaf of the per-run dicts, the mean and the
sample standard deviation (``ddof = 1``; None for a single run); a leaf that is None in any run is
None in the summary. :func:`dumps` writes JSON with sorted keys and ``repr`` floats, so equal
results give byte-identical text.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imusim.core import budget
from imusim.core.errors import UsageError, UserError
from imusim.core.executors import Executor, SerialExecutor, seeds_for_runs
from imusim.formats.dataset import DatasetRef, Twin


def simulate(twin: Twin, seed: int):
    """One run of ``twin`` with ``seed``: (ImuStream as read back from its file's bytes,
    GroundTruth), by :func:`imusim.pipeline.memory.simulate` in the twin's format (Razor: bad
    lines from the profile's line faults skipped; csv: the float values, bit-exact), the physics
    simulated once per process for all the seeds."""
    from imusim.pipeline.memory import simulate as simulate_in_memory

    return simulate_in_memory(
        twin.scenario,
        twin.profile,
        seed=int(seed),
        duration_s=twin.duration_s,
        format=twin.read_back,
        cache_physics=True,
    )


# ---------------------------------------------------------------------------------------------
# Summaries and output
# ---------------------------------------------------------------------------------------------


def _leaf_stats(values: list):
    if any(v is None or isinstance(v, bool) for v in values):
        return None, None
    arr = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        return None, None
    mean = float(np.mean(arr))
    std = float(np.std(arr, ddof=1)) if len(arr) > 1 else None
    return mean, std


def summarise(results: list[dict]) -> tuple[dict, dict]:
    """(mean, std) dicts with the structure of ``results[0]`` over its numeric leaves.

    Non-numeric leaves (strings, lists) keep the first run's value in ``mean`` and are None in
    ``std``.
    """
    first = results[0]
    mean, std = {}, {}
    for k, v in first.items():
        vals = [r.get(k) for r in results]
        if isinstance(v, dict):
            mean[k], std[k] = summarise([x if isinstance(x, dict) else {} for x in vals])
        elif isinstance(v, (int, float)) and not isinstance(v, bool) or v is None:
            if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in vals):
                mean[k], std[k] = _leaf_stats(vals)
            else:
                mean[k], std[k] = None, None
        else:
            mean[k], std[k] = v, None
    return mean, std


def dumps(doc) -> str:
    """JSON text with sorted keys, 2-space indent, NaN as null: equal results, equal bytes."""

    def clean(v):
        if isinstance(v, dict):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, np.ndarray):
            return [clean(x) for x in v.tolist()]
        if isinstance(v, (np.floating, float)):
            return None if not math.isfinite(float(v)) else float(v)
        if isinstance(v, np.integer):
            return int(v)
        if isinstance(v, Path):
            return str(v)
        return v

    return json.dumps(clean(doc), indent=2, sort_keys=True, allow_nan=False) + "\n"


def check_runs(runs: int) -> None:
    """``runs`` must be a whole number >= 1 and within the work budget
    (:data:`imusim.core.budget.MAX_RUNS`): a usage error otherwise, before any run is planned."""
    if runs < 1:
        raise UsageError(f"--runs must be >= 1, got {runs}")
    budget.check_runs(runs)


def base_seed(dataset: DatasetRef, seed: int | None = None) -> int:
    """``seed`` if given (>= 0), else the seed recorded in the dataset's metadata (0 if none is
    readable)."""
    if seed is not None:
        if seed < 0:
            raise UserError(f"--seed must be >= 0, got {seed}")
        return int(seed)
    return dataset.recorded_seed()


@dataclass(frozen=True)
class RunPlan:
    """The runs of a dataset's Monte Carlo: what to simulate and the seed of every run.

    Attributes
    ----------
    twin : Twin
        Scenario, profile and duration (:meth:`~imusim.formats.dataset.DatasetRef.twin`).
    base_seed : int
        The seed the run seeds derive from.
    seeds : list[int]
        One seed per run (:func:`imusim.core.executors.seeds_for_runs`).
    """

    twin: Twin
    base_seed: int
    seeds: list

    @property
    def runs(self) -> int:
        return len(self.seeds)


def plan_runs(dataset: DatasetRef, runs: int, *, seed: int | None = None, profile=None) -> RunPlan:
    """Check everything a Monte Carlo of ``dataset`` needs before any run starts.

    Parameters
    ----------
    dataset : DatasetRef
        A generated dataset (its metadata names scenario, profile, seed and duration).
    runs : int
        Number of runs, >= 1.
    seed : int, optional
        Base seed; default the dataset's recorded seed.
    profile : str or Path, optional
        Sensor profile instead of the recorded one.
    """
    check_runs(runs)
    twin = dataset.twin(profile)
    base = base_seed(dataset, seed)
    return RunPlan(twin, base, list(seeds_for_runs(base, runs)))


def _map(executor: Executor | None, fn, items, on_done=None) -> list:
    """``executor.map`` (the caller opens and closes it); None: in this process."""
    return (executor or SerialExecutor()).map(fn, items, on_done=on_done)


# ---------------------------------------------------------------------------------------------
# score --runs
# ---------------------------------------------------------------------------------------------


def score_task(item) -> dict:
    """One Monte Carlo run of ``score``: item = (twin, seed, estimator, params, window, settle,
    heading_free) -> the Score dict. ``estimator`` is an EstimatorSpec or a callable (see
    :func:`imusim.analysis.scoring.evaluate.evaluate`), sent to a worker by value if need be
    (:mod:`imusim.core.executors`)."""
    from imusim.analysis.scoring.evaluate import evaluate

    twin, seed, estimator, params, window, settle_s, heading_free = item
    stream, truth = simulate(twin, seed)
    ev = evaluate(
        estimator, stream, truth, params=params, window_s=window, settle_s=settle_s, heading_free=heading_free
    )
    doc = ev.score.to_dict()
    if ev.consistency is not None:
        doc["consistency"] = ev.consistency
    return doc


def _resolved(estimator):
    """A name resolved here (so a bad one fails before any run starts); objects as they are."""
    from imusim.analysis.scoring.evaluate import get_spec

    return get_spec(estimator) if isinstance(estimator, str) else estimator


def score_runs(
    plan: RunPlan,
    estimator,
    params: dict,
    *,
    window=None,
    settle_s=0.0,
    heading_free=False,
    executor: Executor | None = None,
) -> dict:
    """``score --runs N``: per-run scores of ``estimator``, their mean and std.

    ``estimator``: a name, ``module:function`` reference, EstimatorSpec or callable, as for
    :func:`imusim.analysis.scoring.evaluate.evaluate`; a function of a notebook or of a script's
    ``__main__`` works on a process executor too. ``executor``: where the runs go (opened and
    closed by the caller); None runs them here. The numbers do not depend on the executor.
    """
    est = _resolved(estimator)
    items = [(plan.twin, s, est, params, window, settle_s, heading_free) for s in plan.seeds]
    results = _map(executor, score_task, items)
    mean, std = summarise(results)
    return {
        "runs": plan.runs,
        "base_seed": plan.base_seed,
        "seeds": list(plan.seeds),
        **plan.twin.describe(),
        "mean": mean,
        "std": std,
        "per_run": results,
    }


def score_dataset_runs(
    dataset: DatasetRef,
    estimator,
    params: dict,
    runs: int,
    *,
    seed: int | None = None,
    profile=None,
    window=None,
    settle_s=0.0,
    heading_free=False,
    executor: Executor | None = None,
) -> dict:
    """``imu-testbench score --runs N --json``: :func:`plan_runs` then :func:`score_runs`, the
    document headed by the dataset's file, the estimator's name and its parameters (defaults
    filled in)."""
    from imusim.analysis.scoring.evaluate import get_spec

    spec = get_spec(estimator)
    plan = plan_runs(dataset, runs, seed=seed, profile=profile)
    doc = score_runs(
        plan,
        spec.name,
        params,
        window=window,
        settle_s=settle_s,
        heading_free=heading_free,
        executor=executor,
    )
    return {
        "file": str(dataset.imu_path),
        "estimator": spec.name,
        "params": {**spec.defaults(), **params},
        **doc,
    }


# ---------------------------------------------------------------------------------------------
# sweep --runs
# ---------------------------------------------------------------------------------------------


def sweep_task(item) -> dict:
    """One Monte Carlo run of a sweep: item = (twin, seed, spec, axes, metric, fixed, window,
    settle) -> dict metric -> grid array."""
    from imusim.analysis.studies.sweep.metrics import (
        sweep_stream,
    )  # not the package: its valley imports kalman_theory

    twin, seed, spec, axes, metric, fixed, window, settle_s = item
    stream, truth = simulate(twin, seed)
    return sweep_stream(
        spec, stream, truth, axes, metric=metric, fixed=fixed, window_s=window, settle_s=settle_s
    )


def sweep_runs(
    plan: RunPlan,
    estimator,
    axes,
    *,
    metric: str,
    fixed: dict,
    window=None,
    settle_s=0.0,
    executor: Executor | None = None,
    on_done=None,
    per_run=False,
):
    """Mean and std (ddof = 1) over the runs of every metric grid: (mean dict, std dict or None)
    and, with ``per_run``, the list of each run's dict as a third element.

    ``estimator``: anything :func:`imusim.analysis.scoring.evaluate.get_spec` takes (a user's function
    too, from any session). ``executor``: where the runs go (opened and closed by the caller);
    None runs them here.
    """
    from imusim.analysis.scoring.evaluate import get_spec

    spec = get_spec(estimator)
    items = [(plan.twin, s, spec, axes, metric, fixed, window, settle_s) for s in plan.seeds]
    results = _map(executor, sweep_task, items, on_done=on_done)
    mean = {k: np.mean(np.stack([r[k] for r in results]), axis=0) for k in results[0]}
    std = (
        {k: np.std(np.stack([r[k] for r in results]), axis=0, ddof=1) for k in results[0]}
        if len(results) > 1
        else None
    )
    return (mean, std, results) if per_run else (mean, std)


# ---------------------------------------------------------------------------------------------
# generate --runs
# ---------------------------------------------------------------------------------------------


def generate_task(item) -> dict:
    """One dataset of ``generate --runs``: item = (twin, seed, out_dir, name, force, strict) ->
    metadata (in ``twin.format``; its quantisation warning is :func:`generate_runs`' to give,
    once)."""
    import warnings

    from imusim.pipeline.generate import QuantizationWarning, generate
    from imusim.sim.scenario import load_scenario

    twin, seed, out_dir, name, force, strict = item
    sc = load_scenario(twin.scenario)
    if twin.duration_s is not None:
        sc = sc.with_duration(twin.duration_s)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        return generate(
            sc,
            twin.profile,
            seed=seed,
            out_dir=out_dir,
            name=name,
            force=force,
            format=twin.format,
            strict=strict,
        )


def generate_runs(
    twin: Twin,
    base_seed: int,
    runs: int,
    out_dir,
    *,
    force=False,
    executor: Executor | None = None,
    strict: bool = False,
) -> list[dict]:
    """N datasets ``SCENARIO_run000`` ... in ``out_dir``, one per seed of ``base_seed``, in
    ``twin.format`` (a :class:`~imusim.pipeline.generate.QuantizationWarning` once, here, when
    the Razor format rounds a ``quantize = false`` profile).

    ``executor``: where the runs go (opened and closed by the caller); None runs them here.
    ``strict``: see :func:`imusim.pipeline.generate.generate`. The seeds drive the sensor errors
    only, so every run flies the same flight and gets the same verdict: a strict failure stops
    each run before it publishes.
    """
    from imusim.pipeline.generate import check_work_budget, warn_quantization
    from imusim.sensor.profile import load_profile
    from imusim.sim.scenario import load_scenario

    check_runs(runs)
    profile = load_profile(twin.profile)
    scenario = load_scenario(twin.scenario)
    if twin.duration_s is not None:
        scenario = scenario.with_duration(twin.duration_s)
    check_work_budget(scenario, profile, twin.format, runs)  # all the runs' bytes, before the first
    warn_quantization(profile, twin.format)
    stem = Path(twin.scenario).stem
    seeds = seeds_for_runs(base_seed, runs)
    items = [(twin, s, str(out_dir), f"{stem}_run{i:03d}", force, strict) for i, s in enumerate(seeds)]
    return _map(executor, generate_task, items)
