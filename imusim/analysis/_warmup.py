"""Imported by the process pool's forkserver (see :mod:`imusim.core.executors`): imports the generation
pipeline and runs its compiled kernels once on tiny inputs, so every forked worker starts with
them loaded instead of loading numba's cache again in each one (about 2 s per worker here).

The forkserver skips a preload module that raises ImportError without a word, so
tests/test_plugins_parallel.py imports this module to keep it importable."""

import numpy as np

import imusim.analysis.studies.montecarlo  # noqa: F401  (imports the whole generation pipeline)
import imusim.pipeline.generate  # noqa: F401
import imusim.analysis.scoring.evaluate  # noqa: F401  (the estimators and the scoring: score --runs)
import imusim.analysis.studies.sweep  # noqa: F401
import cloudpickle  # noqa: F401  (tasks arrive as cloudpickle blobs)
from imusim.core.fastfmt import format_fixed
from imusim.formats.razor import format_lines, read_razor_bytes
from imusim.sensor.clock import _wander_run, wander_discretisation

format_fixed(np.zeros((1, 2)), [6, 9])
read_razor_bytes(format_lines([1.0], [[1, 2, 3]], [[4, 5, 6]]))
# the host-delay wander of every profile with one (HostDelay.delays_s), with the argument types
# and layouts it gets there; without it each worker loaded it from numba's cache (0.1-0.15 s)
_wander_f, _wander_ell, _ = wander_discretisation(1e-3, 1.0, 0.01)
_wander_run(_wander_f, _wander_ell, np.zeros(2), np.zeros((1, 2)))
