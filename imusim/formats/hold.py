"""A slower sensor's readings put on the IMU's sample times, as the Razor's firmware and the
error model do: each IMU sample carries the latest reading at or before it (sample and hold).

Used for the magnetometer of the formats that store it on its own time stamps (EuRoC's
``mav0/mag0``, a ROS 2 ``sensor_msgs/msg/MagneticField`` topic, PX4's ``vehicle_magnetometer``).
Where the readings are stamped at the IMU samples themselves (the project's own exports), holding
is the identity and the round trip is bit-identical.
"""

from __future__ import annotations

import numpy as np


def hold_on_samples(t_samples: np.ndarray, t_readings: np.ndarray, readings: np.ndarray) -> np.ndarray:
    """The readings held under the samples.

    Parameters
    ----------
    t_samples : (N,) int64 or float64
        IMU sample times, non-decreasing (same clock and unit as ``t_readings``; integer
        nanoseconds or microseconds compare exactly).
    t_readings : (M,) same type
        Reading times, in any order (sorted here, ties kept in file order).
    readings : (M, K) float64

    Returns
    -------
    (N, K) float64
        Row i is the last reading stamped at or before ``t_samples[i]``; rows before the first
        reading are zeros, which the 9-axis estimators read as "no magnetometer sample here"
        (:func:`imusim.estimators.registry.validate_mag`).
    """
    readings = np.asarray(readings, dtype=np.float64)
    order = np.argsort(t_readings, kind="stable")
    t_sorted = np.asarray(t_readings)[order]
    k = np.searchsorted(t_sorted, np.asarray(t_samples), side="right") - 1
    out = np.zeros((len(k), readings.shape[1]))
    have = k >= 0
    out[have] = readings[order][k[have]]
    return out


__all__ = ["hold_on_samples"]
