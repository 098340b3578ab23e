"""BROAD trials as recordings: the IMU stream and the optical truth of one trial file (scoring them
the way BROAD does is :mod:`imusim.analysis.scoring.broad`).

BROAD (Laidig, Caruso, Cereatti, Seel, "BROAD - A Benchmark for Robust Inertial Orientation
Estimation", Data 6(7):72, 2021, doi:10.3390/data6070072; data CC BY 4.0) gives real IMU
recordings with optical ground truth. Each trial is a MATLAB 5 file with

* ``imu_gyr`` (N, 3) rad/s, ``imu_acc`` (N, 3) m/s^2 (specific force), ``imu_mag`` (N, 3) uT,
  all in the IMU's sensor frame;
* ``opt_quat`` (N, 4) [w x y z], sensor-to-earth, earth frame ENU, NaN where markers were lost;
* ``opt_pos`` (N, 3) m, ``sampling_rate`` (1, 1) Hz (285.714), ``movement`` (N, 1) uint8 (the
  samples that are scored), ``info`` (text).

The magnetometer and the optical truth share one earth frame: rotated by ``opt_quat``, ``imu_mag``
points north along +y with a dip of 68-70 deg and a norm of 44 uT on the four trials given here
(heading of the horizontal field within 1.3 deg of +y on average; Berlin's field: dip 68 deg,
about 50 uT outdoors), so a 9-axis estimator's heading is scored against ``opt_quat`` without any
heading alignment (the vqf package's VQF reaches the published heading errors that way).

The files are not part of the project: they are found through :func:`imusim.core.paths.broad_data_dir`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imusim.core.errors import UserError
from imusim.core.types import GroundTruth, ImuStream
from imusim.formats.boundary import reads

_REQUIRED = ("imu_gyr", "imu_acc", "opt_quat", "sampling_rate", "movement")


def list_trials(directory: str | Path) -> list[Path]:
    """The trial files (``*.mat``, sorted by name) in ``directory``.

    Raises
    ------
    UserError
        If the folder does not exist or holds no .mat file.
    """
    d = Path(directory)
    if not d.is_dir():
        raise UserError(
            "BROAD folder not found (give DIR, or set IMU_TESTBENCH_DATA to the folder holding broad/)",
            path=d,
        )
    files = sorted(p for p in d.glob("*.mat") if p.is_file())
    if not files:
        raise UserError("no BROAD trial (*.mat) in this folder", path=d)
    return files


def _what_it_is(a) -> str:
    """'a cell array', 'a struct', 'text', ...: what a MATLAB variable holds instead of numbers."""
    if not isinstance(a, np.ndarray):
        return type(a).__name__
    if a.dtype.names is not None:
        return "a struct"
    return {"O": "a cell array", "U": "text", "S": "text", "c": "complex numbers"}.get(
        a.dtype.kind, str(a.dtype)
    )


def _numeric(m: dict, name: str, path: Path) -> np.ndarray:
    """Variable ``name`` of the trial as float64, refused unless it is a real numeric array
    (a cell, a struct or text in its place is named)."""
    a = m[name]
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "biuf":
        raise UserError(f"{name} is {_what_it_is(a)}, not a numeric array", path=path)
    return a.astype(np.float64, copy=False)


@reads("BROAD trial")
def read_trial(path: str | Path) -> tuple[ImuStream, GroundTruth]:
    """Read one BROAD trial.

    Parameters
    ----------
    path : str or Path
        A trial's .mat file.

    Returns
    -------
    stream : ImuStream
        ``t_s`` (N,) = arange(N) / sampling_rate [s]; ``acc_m_s2`` = ``imu_acc``; ``gyro_rad_s`` =
        ``imu_gyr``; ``mag_uT`` = ``imu_mag`` (None if the file has none); ``meta`` holds
        ``format`` ('broad'), ``trial`` (file stem), ``rate_hz`` and ``info``.
    truth : GroundTruth
        ``q_world_sensor`` = ``opt_quat`` [w x y z] ENU with its NaN rows kept as missing, ``valid``
        = ``movement == 1``; ``meta['pos_m']`` = ``opt_pos`` (N, 3) [m].

    Raises
    ------
    UserError
        Unreadable file, missing variables, or arrays of the wrong shape.
    """
    import scipy.io

    path = Path(path)
    if not path.is_file():
        raise UserError("file not found", path=path)
    # scipy raises several types for a damaged file (MatReadError, ValueError, OSError...):
    # the boundary (@reads) names the file
    m = scipy.io.loadmat(str(path))
    missing = [k for k in _REQUIRED if k not in m]
    if missing:
        raise UserError(f"not a BROAD trial: missing {', '.join(missing)}", path=path)
    gyr = _numeric(m, "imu_gyr", path)
    acc = _numeric(m, "imu_acc", path)
    quat = _numeric(m, "opt_quat", path)
    movement = _numeric(m, "movement", path).reshape(-1)
    rate = _numeric(m, "sampling_rate", path).reshape(-1)
    if len(rate) != 1:
        raise UserError(f"sampling_rate holds {len(rate)} values, expected 1", path=path)
    fs = float(rate[0])
    n = len(gyr)
    mag = _numeric(m, "imu_mag", path) if "imu_mag" in m else None
    arrays = [("imu_gyr", gyr, 3), ("imu_acc", acc, 3), ("opt_quat", quat, 4)]
    if mag is not None:
        arrays.append(("imu_mag", mag, 3))
    for name, arr, cols in arrays:
        if arr.ndim != 2 or arr.shape != (n, cols):
            raise UserError(f"{name} has shape {arr.shape}, expected ({n}, {cols})", path=path)
    if len(movement) != n:
        raise UserError(f"movement has {len(movement)} samples, imu_gyr has {n}", path=path)
    if not (np.isfinite(fs) and fs > 0):
        raise UserError(f"sampling_rate must be a positive number, got {fs}", path=path)
    t = np.arange(n) / fs
    info = m.get("info")
    info_text = str(np.asarray(info).reshape(-1)[0]) if info is not None and np.size(info) else ""
    meta = {"format": "broad", "trial": path.stem, "rate_hz": fs, "info": info_text}
    stream = ImuStream(t, acc, gyr, source=str(path), meta=meta, mag_uT=mag)
    tmeta = {"trial": path.stem}
    if "opt_pos" in m:
        tmeta["pos_m"] = _numeric(m, "opt_pos", path)
    truth = GroundTruth(t.copy(), quat, valid=movement == 1, source=str(path), meta=tmeta)
    return stream, truth


__all__ = ["list_trials", "read_trial"]
