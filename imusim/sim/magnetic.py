"""Magnetic anomalies placed in the world: point dipoles (a ferrous object, a magnet, a steel beam).

A point dipole of moment ``m`` [A m^2] at ``p`` [m] makes, at a point ``x`` with ``r = x - p``,
``rhat = r / |r|``, the flux density (Jackson, *Classical Electrodynamics*, 3rd ed., eq. 5.56)::

    B(x) = mu0 / (4 pi) * (3 rhat (rhat . m) - m) / |r|^3        [T]

with ``mu0 / (4 pi) = 1e-7 T m / A``. Values here are in microtesla. A magnetised steel object of
about a kilogram has a moment of the order of 1 A m^2: 1 m away it adds up to 0.2 uT, 0.3 m away
up to 7 uT (the Earth's field is about 50 uT).

The field is evaluated in the world frame (ENU) at the IMU's position and rotated into the sensor
frame by :func:`anomaly_field_sensor_uT` with the same row's attitude, so the simulator passes it
on in :class:`~imusim.core.types.PhysicsChunk` next to MuJoCo's own (uniform) ``opt.magnetic``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imusim.core.rotations import rotation_from_quat

#: mu0 / (4 pi) [T m / A] times 1e6 [uT / T]
MU0_OVER_4PI_UT_M_PER_A = 1e-7 * 1e6

#: closer than this [m] to a dipole the point model is meaningless (inside the object)
MIN_DISTANCE_M = 0.05


@dataclass(frozen=True, eq=False)
class Dipole:
    """A magnetic point dipole fixed in the world.

    Attributes
    ----------
    pos_m : (3,) float       position, world ENU [m]
    moment_A_m2 : (3,) float  magnetic moment, world ENU [A m^2]
    """

    pos_m: np.ndarray
    moment_A_m2: np.ndarray

    def as_dict(self) -> dict:
        return {"pos_m": [float(x) for x in self.pos_m], "moment_A_m2": [float(x) for x in self.moment_A_m2]}


def dipole_field_world_uT(points_m: np.ndarray, dipole: Dipole) -> np.ndarray:
    """Flux density of one dipole at ``points_m``.

    Parameters
    ----------
    points_m : (M, 3) float
        Points, world ENU [m].
    dipole : Dipole

    Returns
    -------
    (M, 3) float
        B, world ENU [uT]. Points closer than :data:`MIN_DISTANCE_M` get the field at that
        distance along the same direction (the point model does not hold inside the object).
    """
    r = np.asarray(points_m, dtype=np.float64) - dipole.pos_m
    dist = np.linalg.norm(r, axis=1, keepdims=True)
    safe = np.maximum(dist, MIN_DISTANCE_M)
    rhat = np.where(dist > 0, r / np.where(dist > 0, dist, 1.0), np.array([0.0, 0.0, 1.0]))
    m = dipole.moment_A_m2
    return MU0_OVER_4PI_UT_M_PER_A * (3.0 * rhat * (rhat @ m)[:, None] - m) / safe**3


def anomaly_field_sensor_uT(
    pos_world_m: np.ndarray, q_world_sensor: np.ndarray, dipoles: list[Dipole]
) -> np.ndarray:
    """Sum of the dipoles' fields at the IMU, in the sensor frame.

    Parameters
    ----------
    pos_world_m : (M, 3) float     IMU position, world ENU [m]
    q_world_sensor : (M, 4) float  IMU attitude [w x y z], sensor-to-world
    dipoles : list of Dipole

    Returns
    -------
    (M, 3) float
        Anomaly field, sensor frame [uT] (``R^T B_world``).
    """
    pos = np.asarray(pos_world_m, dtype=np.float64)
    b_world = np.zeros_like(pos)
    for d in dipoles:
        b_world += dipole_field_world_uT(pos, d)
    if len(pos) == 0:
        return b_world
    rot = rotation_from_quat(q_world_sensor)
    return rot.inv().apply(b_world)


__all__ = ["Dipole", "MIN_DISTANCE_M", "anomaly_field_sensor_uT", "dipole_field_world_uT"]
