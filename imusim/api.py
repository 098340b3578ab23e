"""The public Python API: the few calls behind ``import imusim as im``.

Each call is a thin, stable front to the stage packages (docs/library.md has the whole tour):

=======================  ========================================================================
call                     what it returns
=======================  ========================================================================
``load_scenario``        a validated :class:`~imusim.sim.scenario.Scenario` (shipped name or TOML)
``load_profile``         a sensor :class:`~imusim.sensor.profile.Profile` (name or TOML)
``simulate``             a :class:`Run` in memory: the IMU stream and its ground truth
``generate``             a dataset written to disk, as a :class:`~imusim.formats.dataset.DatasetRef`
``read``                 any supported recording (and its truth) as a
                         :class:`~imusim.formats.recording.Recording`
``evaluate``             an estimator (registered, or your own function) run and scored:
                         :class:`~imusim.analysis.scoring.evaluate.Evaluation`
``sweep``                a parameter sweep: :class:`~imusim.analysis.studies.sweep.SweepResult`
``monte_carlo``          the mean and spread of every metric over seeds (a dict, as
                         ``score --runs --json``)
=======================  ========================================================================

Everything is a dataclass of numpy arrays in the project's frames and units
(docs/conventions.md).

Examples
--------
>>> import imusim as im
>>> run = im.simulate("pitch55", "razor", seed=1, duration_s=3.0)
>>> len(run.stream) == len(run.truth)
True
>>> ev = im.evaluate("madgwick", run.stream, run.truth)
>>> ev.score.rmse_deg["pitch"] < 20.0
True
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from imusim.analysis.scoring.evaluate import EstimatorLike, evaluate, run_estimator  # noqa: F401
from imusim.core.types import GroundTruth, ImuStream


@dataclass
class Run:
    """A simulated run held in memory.

    Attributes
    ----------
    stream : ImuStream
        The samples as the sensor delivers them (host timestamps, counts and SI values).
    truth : GroundTruth
        The true attitude, rates and biases on the same rows.
    """

    stream: ImuStream
    truth: GroundTruth


def load_scenario(scenario, duration_s: float | None = None):
    """A scenario by shipped name (``'pitch55'``) or TOML path, optionally with another duration
    [s]; a :class:`~imusim.sim.scenario.Scenario` passes through."""
    from imusim.sim.scenario import Scenario
    from imusim.sim.scenario import load_scenario as _load

    sc = scenario if isinstance(scenario, Scenario) else _load(scenario)
    return sc if duration_s is None else sc.with_duration(duration_s)


def load_profile(profile):
    """A sensor profile by shipped name (``'ideal'``, ``'razor'``) or TOML path."""
    from imusim.sensor.profile import load_profile as _load

    return _load(profile)


def simulate(scenario, profile="ideal", *, seed: int = 0, duration_s: float | None = None) -> Run:
    """Simulate a scenario through the sensor profile, in memory (for runs of minutes, not hours).

    Parameters
    ----------
    scenario : str, Path or Scenario
    profile : str, Path or Profile
    seed : int
        Seed of every random draw of the error model; the physics is deterministic.
    duration_s : float, optional
        Simulated time [s] (default: the scenario's).
    """
    from imusim.pipeline.memory import simulate as simulate_in_memory

    stream, truth = simulate_in_memory(load_scenario(scenario), profile, seed=seed, duration_s=duration_s)
    return Run(stream, truth)


def generate(
    scenario,
    profile="ideal",
    *,
    seed: int = 0,
    out_dir="out",
    duration_s: float | None = None,
    force: bool = False,
    strict: bool = False,
    format: str = "razor",
):
    """Simulate and write ``OUT/NAME.txt`` (Razor; ``format="csv"``: ``NAME.imu.csv``, the float
    values), ``NAME.truth.csv`` and ``NAME.json``, exactly as ``imu-testbench generate`` does;
    returns the dataset's :class:`~imusim.formats.dataset.DatasetRef`. A flight's health is in
    its ``meta["flight_health"]``; ``strict`` raises a UserError for one beyond its limits and
    writes nothing. A profile with ``quantize = false`` written as Razor warns
    (:class:`~imusim.pipeline.generate.QuantizationWarning`, through :mod:`warnings`): the file
    holds integer counts."""
    from imusim.formats.dataset import DatasetRef, samples_path
    from imusim.pipeline.generate import generate as _generate

    sc = load_scenario(scenario, duration_s)
    _generate(sc, profile, seed=seed, out_dir=out_dir, force=force, strict=strict, format=format)
    return DatasetRef.open(samples_path(Path(out_dir), sc.name, format))


def read(path, *, truth=None, any_truth: bool = False, **options):
    """Any supported recording with its truth where one is known (the format's own, ``truth``,
    or a generated dataset's ``NAME.truth.csv``); see :func:`imusim.formats.recording.read_with_truth`.
    """
    from imusim.formats.recording import read_with_truth

    return read_with_truth(path, truth=truth, any_truth=any_truth, required=False, **options)


def sweep(
    estimator: EstimatorLike,
    stream: ImuStream,
    truth: GroundTruth | None,
    grid,
    *,
    metric: str = "pitch_rmse",
    params: dict | None = None,
    window_s=None,
    settle_s: float = 0.0,
    profile=None,
):
    """Sweep one or two parameters of a registered estimator over a grid.

    Parameters
    ----------
    grid : list of str
        ``"NAME=LO:HI:N:log"`` or ``":lin"``, one or two (the command line's ``--grid``).
    metric : str
        The metric the best point minimises (``pitch_rmse``, ``inclination_rmse``, ...).
    profile : str, Path, Profile or None
        The sensor profile whose theoretical optimum a Kalman variance sweep is compared with.

    Returns
    -------
    SweepResult
        What ``imu-testbench sweep`` writes: ``.best()``, ``.values``, ``.theory``,
        ``.summary``, ``.to_json()``, ``.to_csv()`` (:mod:`imusim.analysis.studies.sweep.run`).
    """
    from imusim.analysis.studies.sweep.run import run_sweep

    return run_sweep(
        estimator,
        grid,
        stream=stream,
        truth=truth,
        metric=metric,
        params=params,
        window_s=window_s,
        settle_s=settle_s,
        profile=profile,
    )


def monte_carlo(
    dataset,
    estimator: str,
    *,
    runs: int,
    params: dict | None = None,
    seed: int | None = None,
    jobs: int = 1,
    window_s=None,
    settle_s: float = 0.0,
    heading_free: bool = False,
) -> dict:
    """Generate a dataset again with ``runs`` seeds and score ``estimator`` on every run.

    Parameters
    ----------
    dataset : str or Path
        Any file of a generated dataset (its metadata names scenario, profile and seed).
    jobs : int
        Worker processes; the numbers do not depend on it.

    Returns
    -------
    dict
        ``mean``, ``std`` and ``per_run`` of every metric, with the seeds (``score --runs --json``).
    """
    from imusim.analysis.studies import montecarlo
    from imusim.core.executors import make_executor
    from imusim.formats.dataset import DatasetRef

    plan = montecarlo.plan_runs(DatasetRef.beside(dataset), runs, seed=seed)
    with make_executor("process", jobs=jobs) as executor:
        return montecarlo.score_runs(
            plan,
            estimator,
            dict(params or {}),
            window=window_s,
            settle_s=settle_s,
            heading_free=heading_free,
            executor=executor,
        )


__all__ = [
    "Run",
    "evaluate",
    "generate",
    "load_profile",
    "load_scenario",
    "monte_carlo",
    "read",
    "run_estimator",
    "simulate",
    "sweep",
]
