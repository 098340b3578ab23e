"""What the 9-axis (MARG) filters share: input checks with the magnetometer, the starting attitude
from accelerometer and magnetometer, and the heading algebra in an ENU world (north on y).

Heading convention: for a field vector ``m_world`` (ENU), ``atan2(m_x, m_y)`` is the angle from
north towards east of its horizontal part. A filter whose horizontal field points that far east
of north is turned by ``Rz(+angle)`` (counter-clockwise seen from above) to bring it back to north:
``q <- Rz(angle) (x) q``.
"""

from __future__ import annotations

import numpy as np

from ._util import check_quaternion
from .registry import validate_inputs, validate_mag
from .tilt import initial_quat_from_acc


def heading_of_field_rad(q_world_sensor: np.ndarray, mag: np.ndarray) -> float:
    """Angle [rad] from north towards east of the field ``mag`` (3,) (sensor frame, any unit) seen
    through the attitude ``q_world_sensor`` (4,) [w x y z]; 0 for a field with no horizontal part."""
    from scipy.spatial.transform import Rotation

    # a copy of the (3,) row: scipy's compiled apply refuses a read-only array (inputs are read-only)
    m_world = Rotation.from_quat(q_world_sensor, scalar_first=True).apply(np.array(mag, dtype=np.float64))
    if m_world[0] == 0.0 and m_world[1] == 0.0:
        return 0.0
    return float(np.arctan2(m_world[0], m_world[1]))


def rotate_about_world_z(q_world_sensor: np.ndarray, angle_rad: float) -> np.ndarray:
    """``Rz(angle) (x) q``: the same tilt, heading turned counter-clockwise by ``angle_rad``."""
    c, s = np.cos(0.5 * angle_rad), np.sin(0.5 * angle_rad)
    w, x, y, z = q_world_sensor
    return np.array([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w])


_SEARCH_ROWS = 1 << 16  # rows searched at a time for the first field (no full-size temporary)


def initial_quat_from_acc_mag(acc: np.ndarray, mag: np.ndarray) -> np.ndarray:
    """(4,) starting attitude: the accelerometer tilt of the first sample (yaw 0), turned about world
    z so that the horizontal part of the first non-zero magnetometer sample points north; yaw 0 if
    no sample has a field."""
    q = initial_quat_from_acc(acc)
    for lo in range(0, len(mag), _SEARCH_ROWS):
        nonzero = np.flatnonzero(np.any(mag[lo : lo + _SEARCH_ROWS] != 0.0, axis=1))
        if len(nonzero):
            return rotate_about_world_z(q, heading_of_field_rad(q, mag[lo + nonzero[0]]))
    return q


def prepare_marg_inputs(t_s, acc_m_s2, gyro_rad_s, mag_uT, q0):
    """Validated contiguous (t, acc, gyro, mag) and the starting quaternion (4,) of a 9-axis
    estimator (ValueError without a magnetometer; ``q0`` None: :func:`initial_quat_from_acc_mag`
    of the first samples), without the time steps, for a block form
    that takes them a block at a time (:func:`imusim.estimators._util.time_step_blocks_s`); the
    starting attitude needs the first field of the whole record."""
    t, acc, gyro = validate_inputs(t_s, acc_m_s2, gyro_rad_s)
    mag = validate_mag(mag_uT, len(t))
    if len(t) == 0:
        raise ValueError("t_s: need at least one sample")
    start = initial_quat_from_acc_mag(acc, mag) if q0 is None else check_quaternion("q0", q0)
    return (t, np.ascontiguousarray(acc), np.ascontiguousarray(gyro), mag, np.ascontiguousarray(start))


class LowPassNorm:
    """The norm of a (N, 3) signal low-passed per axis by the filter (b, a) (scipy.signal.lfilter,
    steady state on the first row ``first_row`` (3,)), computed block after block: each call
    takes the next rows (n, 3) and returns their (n,) norms, the filter state carried across, so
    that the blocks give the numbers of one call on the whole signal. For a second-order
    ``b``, ``a`` (a[0] = 1), as the magnetic disturbance detector's gyro low-pass (mekf_marg's,
    and vqf9d's ``GyroNormFilter``)."""

    def __init__(self, b: np.ndarray, a: np.ndarray, first_row: np.ndarray):
        self._b, self._a = b, a
        self._zi = np.array([1.0 - b[0], b[2] - a[2]])[:, None] * np.asarray(first_row)[None, :]

    def norm_of(self, rows: np.ndarray) -> np.ndarray:
        """(n,) norms of the filtered next rows ``rows`` (n, 3) (the unit of ``rows``)."""
        from scipy.signal import lfilter

        y, self._zi = lfilter(self._b, self._a, rows, axis=0, zi=self._zi)
        return np.linalg.norm(y, axis=1)

    __call__ = norm_of
