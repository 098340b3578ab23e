"""imu-testbench: a physics-simulated IMU testbench.

``import imusim as im`` gives the public API (:mod:`imusim.api`, docs/library.md): simulate a scenario
through a sensor profile, read any supported recording, run and score an estimator (a built-in one
or your own function), sweep its parameters, run a Monte Carlo. The names load on first use, so
importing the package costs nothing.

Not to be confused with the unrelated PyPI package ``imusim`` (an older IMU simulator) that installs a
top-level module of the same name; do not install both into one environment.

Examples
--------
>>> import imusim as im
>>> run = im.simulate("static", "ideal", duration_s=1.0)
>>> float(run.stream.acc_m_s2[:, 2].mean()) > 9.8
True
"""

__version__ = "0.1.0"

# public name -> module that defines it
_API = {
    "Run": "imusim.api",
    "simulate": "imusim.api",
    "generate": "imusim.api",
    "read": "imusim.api",
    "sweep": "imusim.api",
    "monte_carlo": "imusim.api",
    "load_scenario": "imusim.api",
    "load_profile": "imusim.api",
    "evaluate": "imusim.analysis.scoring.evaluate",
    "run_estimator": "imusim.analysis.scoring.evaluate",
    "Evaluation": "imusim.analysis.scoring.evaluate",
    "Score": "imusim.analysis.scoring.scoring",
    "ImuStream": "imusim.core.types",
    "GroundTruth": "imusim.core.types",
    "UserError": "imusim.core.errors",
    "Recording": "imusim.formats.recording",
    "DatasetRef": "imusim.formats.dataset",
    "SweepResult": "imusim.analysis.studies.sweep",
    "AttitudeEstimate": "imusim.estimators.registry",
    "Param": "imusim.estimators.registry",
    "EstimatorSpec": "imusim.estimators.registry",
    "ImuLayer": "imusim.pipeline.imu_layer",
    "attach_imu": "imusim.sim.any_model",
    "QuantizationWarning": "imusim.pipeline.generate",
}

__all__ = ["__version__", *sorted(_API)]


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'imusim' has no attribute '{name}'")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return __all__
