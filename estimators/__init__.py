"""Attitude estimators: pure functions of numpy arrays (no MuJoCo, no file I/O, no project import).

Every estimator is in :data:`REGISTRY` (see :mod:`imusim.estimators.registry`); each module registers its
own, and all modules of this package are imported here.
"""

import importlib as _importlib
import pkgutil as _pkgutil

from .registry import REGISTRY, AttitudeEstimate, EstimatorSpec, Param, estimator, get

for _info in sorted(_pkgutil.iter_modules(__path__), key=lambda i: i.name):
    if not _info.name.startswith("_") and _info.name != "registry":
        _importlib.import_module(f"{__name__}.{_info.name}")

__all__ = ["REGISTRY", "AttitudeEstimate", "EstimatorSpec", "Param", "estimator", "get"]
