"""PX4 ULog files as recordings, through pyulog (the PX4 project's own reader).

The stream is the ``sensor_combined`` topic (``timestamp`` [us], ``gyro_rad`` [rad/s],
``accelerometer_m_s2`` [m/s^2]); the truth is ``vehicle_attitude`` (``q`` [w x y z], body FRD to
world NED), the autopilot's own estimate: a reference, not an optical truth.

PX4's frames are FRD (x forward, y right, z down) for the body and NED for the world; the testbench's
are the board frame (x right, y forward, z up) and ENU (docs/conventions.md, "Frames and angles"). Both
changes of frame are the same swap-and-flip ``M = [[0,1,0],[1,0,0],[0,0,-1]]`` (it maps FRD to
right-forward-up and NED to ENU, and ``M = M^T = M^-1``): vectors become ``M v`` and attitudes
``R_enu_sensor = M R_ned_frd M``. The reader applies it, so a level, still vehicle reads +g on z.
"""

from __future__ import annotations

import contextlib
import sys

from collections.abc import Callable

import numpy as np

from imusim.core.errors import UserError
from imusim.core.rotations import matrix_from_quat, quat_from_matrix
from imusim.core.types import GroundTruth, ImuStream
from imusim.formats.boundary import read_later, reads

MAGIC = b"ULog\x01\x12\x35"
M_FRD_TO_SENSOR = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
GAUSS_TO_UT = 100.0


def looks_like_ulog(head: bytes) -> bool:
    return head.startswith(MAGIC)


# the fields read from each topic: (name, number of elements; 0: a scalar)
_FIELDS = {
    "sensor_combined": (("timestamp", 0), ("gyro_rad", 3), ("accelerometer_m_s2", 3)),
    "vehicle_attitude": (("timestamp", 0), ("q", 4)),
}


def _columns(path, topic: str, data: dict) -> dict[str, np.ndarray]:
    """The fields of ``topic`` that the reader needs, as arrays ((N,) or (N, k)); a missing
    field is named with the fields the topic has."""
    out, missing = {}, []
    for name, k in _FIELDS[topic]:
        keys = [name] if k == 0 else [f"{name}[{i}]" for i in range(k)]
        if not all(key in data for key in keys):
            missing.append(name if k == 0 else f"{name}[{k}]")
            continue
        cols = [np.asarray(data[key]) for key in keys]
        out[name] = cols[0] if k == 0 else np.column_stack(cols)
    if missing:
        have = ", ".join(sorted({key.split("[")[0] for key in data})) or "none"
        raise UserError(f"topic {topic} has no field {', '.join(missing)} (its fields: {have})", path=path)
    return out


@reads("PX4 ULog")
def read_ulog(path) -> tuple[ImuStream, GroundTruth | None]:
    """Read ``sensor_combined`` as the stream and ``vehicle_attitude`` as the truth.

    Returns
    -------
    stream : ImuStream
        ``t_s`` [s] (the log's microsecond clock), ``acc_m_s2`` and ``gyro_rad_s`` (N, 3) in the
        sensor frame (right, forward, up); ``mag_uT`` (N, 3) [uT] from ``vehicle_magnetometer``
        (:func:`read_ulog_lazy`).
    truth : GroundTruth or None
        ``q_world_sensor`` [w x y z] sensor-to-ENU on the attitude topic's own times.
    """
    stream, truth = read_ulog_lazy(path)
    return stream, None if truth is None else truth()


@reads("PX4 ULog")
def read_ulog_lazy(path) -> tuple[ImuStream, Callable[[], GroundTruth] | None]:
    """:func:`read_ulog` with the truth converted and checked only when it is asked for (a
    function returning it; None without ``vehicle_attitude``). A non-finite attitude quaternion
    is a missing truth row (NaN, not scored), one that is not a unit quaternion an error of the
    scoring that asks for it; ``estimate`` and ``info`` never ask.

    The magnetometer: ``vehicle_magnetometer`` (``magnetometer_ga`` [Gauss], body FRD), mapped
    to the sensor frame, x100 to uT, held under the samples (:func:`imusim.formats.hold.hold_on_samples`).
    """
    from imusim.formats.hold import hold_on_samples

    try:
        from pyulog import ULog
    except ImportError:
        raise UserError(
            "reading a PX4 ULog needs pyulog: pip install 'imu-testbench[ulog]'", path=path
        ) from None
    # pyulog raises bare exceptions (struct.error, IndexError, ...) on a damaged file: the
    # boundary (@reads) turns them into one line naming the file
    # and prints its warnings ("File corruption detected") to stdout, which is a command's
    # machine output (--json, CSV): they go to stderr
    with contextlib.redirect_stdout(sys.stderr):
        log = ULog(str(path), ["sensor_combined", "vehicle_attitude", "vehicle_magnetometer"])
    topics = {d.name: d for d in log.data_list if d.multi_id == 0}
    if "sensor_combined" not in topics:
        raise UserError(
            "the log has no sensor_combined topic (topics: "
            f"{', '.join(sorted(d.name for d in log.data_list)) or 'none'})",
            path=path,
        )
    sc = _columns(path, "sensor_combined", topics["sensor_combined"].data)
    t_us = np.asarray(sc["timestamp"], dtype=np.int64)
    gyro_frd = sc["gyro_rad"].astype(np.float64)
    acc_frd = sc["accelerometer_m_s2"].astype(np.float64)
    M = M_FRD_TO_SENSOR
    mag_uT = None
    vm = topics.get("vehicle_magnetometer")
    if vm is not None and "magnetometer_ga[0]" in vm.data:
        mag_frd_ga = np.column_stack([vm.data[f"magnetometer_ga[{i}]"] for i in range(3)]).astype(np.float64)
        tm_us = np.asarray(vm.data["timestamp"], dtype=np.int64)
        mag_uT = hold_on_samples(t_us, tm_us, (mag_frd_ga @ M.T) * GAUSS_TO_UT)
    stream = ImuStream(
        t_us * 1e-6,
        acc_frd @ M.T,
        gyro_frd @ M.T,
        source=str(path),
        meta={"format": "ulog", "t_us": t_us},
        mag_uT=mag_uT,
    )
    for name, arr in (("sensor_combined", np.column_stack([acc_frd, gyro_frd])),):
        bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        if len(bad):
            raise UserError(f"{name} message {bad[0]} has a non-finite value", path=path)
    if len(t_us) > 1 and np.any(np.diff(t_us) < 0):
        raise UserError("sensor_combined timestamps go backwards", path=path)
    if "vehicle_attitude" not in topics:
        return stream, None
    va = topics["vehicle_attitude"].data
    return stream, read_later(path, "PX4 ULog", lambda: _attitude_truth(path, va))


def _attitude_truth(path, va: dict) -> GroundTruth:
    """``vehicle_attitude`` (NED <- FRD) as the truth (ENU <- sensor)."""
    from imusim.formats.quaternions import unit_rows

    q_ned_frd = np.column_stack([va[f"q[{i}]"] for i in range(4)]).astype(np.float64)
    t_us = np.asarray(va["timestamp"], dtype=np.int64)
    _check_stamps(path, t_us)
    t_s = t_us * 1e-6
    q_unit, k, norm = unit_rows(q_ned_frd)
    if k is not None:
        raise UserError(
            f"vehicle_attitude message {k} (t = {t_s[k]:.6f} s): q is not a unit quaternion "
            f"(norm {norm:.6g}): no truth to score against; give --truth",
            path=path,
        )
    M = M_FRD_TO_SENSOR
    finite = np.all(np.isfinite(q_unit), axis=1)
    q = np.full((len(t_s), 4), np.nan)  # a non-finite attitude: a missing row
    if finite.any():
        q[finite] = quat_from_matrix(M @ matrix_from_quat(q_ned_frd[finite]) @ M)
    return GroundTruth(t_s, q, source=f"{path}:vehicle_attitude", meta={"format": "ulog"})


def _check_stamps(path, t_us: np.ndarray) -> None:
    """The truth is interpolated between its stamps: they must increase (two attitudes at one
    time would fail inside scipy's Slerp)."""
    if len(t_us) > 1:
        step = np.diff(t_us)
        if np.any(step <= 0):
            k = int(np.argmax(step <= 0))
            how = "repeats" if step[k] == 0 else "goes backwards"
            raise UserError(
                f"vehicle_attitude message {k + 1}: timestamp {int(t_us[k + 1])} us {how}; a truth "
                "needs increasing timestamps",
                path=path,
            )


__all__ = ["GAUSS_TO_UT", "MAGIC", "M_FRD_TO_SENSOR", "looks_like_ulog", "read_ulog", "read_ulog_lazy"]
