"""Rotations and the project's Euler convention, in one place.

Quaternions are ``[w, x, y, z]`` (scalar first), sensor-to-world. Euler angles are intrinsic
Z-X-Y, returned and taken as ``(yaw, pitch, roll)``: ``R = Rz(yaw) Rx(pitch) Ry(roll)``, i.e.
``Rotation.from_euler('ZXY', [yaw, pitch, roll])`` (docs/conventions.md, "Frames and angles").
Everything here is a thin, named layer over :class:`scipy.spatial.transform.Rotation` (and its
:class:`~scipy.spatial.transform.Slerp`), so that the sequence and the scalar-first order are
written once. The one exception is :func:`quat_multiply`: the scoring's error quaternion needs a
product that keeps unnormalised and NaN rows as they are (``Rotation`` normalises, and refuses
zero rows).

``estimators/`` does not use this module (estimators import nothing of imusim), and the numba
kernels of :mod:`imusim.sim.controller` keep their compiled quaternion product (scipy cannot be
called from nopython code).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

EULER_SEQ = "ZXY"  # intrinsic; as_euler returns (yaw, pitch, roll)


def rotation_from_quat(q_wxyz) -> Rotation:
    """(N, 4) or (4,) quaternions [w x y z] -> :class:`~scipy.spatial.transform.Rotation`."""
    return Rotation.from_quat(np.asarray(q_wxyz, dtype=np.float64), scalar_first=True)


def quat_from_rotation(rot: Rotation) -> np.ndarray:
    """:class:`~scipy.spatial.transform.Rotation` -> quaternions [w x y z] ((4,) or (N, 4))."""
    return rot.as_quat(scalar_first=True)


def rotation_from_euler_zxy(ypr, degrees: bool = False) -> Rotation:
    """(3,) or (N, 3) [yaw, pitch, roll] (rad, or deg with ``degrees``) -> Rotation (Z-X-Y)."""
    return Rotation.from_euler(EULER_SEQ, ypr, degrees=degrees)


def euler_zxy_from_quat(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions [w x y z] sensor-to-world -> (N, 3) [yaw, pitch, roll] in rad."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    if len(q) == 0:
        return np.zeros((0, 3))
    return rotation_from_quat(q).as_euler(EULER_SEQ)


def quat_from_euler_zxy(yaw_rad, pitch_rad, roll_rad) -> np.ndarray:
    """Yaw, pitch, roll (rad, each (N,)) -> (N, 4) quaternions [w x y z] sensor-to-world."""
    ypr = np.column_stack([np.broadcast_to(yaw_rad, np.shape(pitch_rad)), pitch_rad, roll_rad])
    return quat_from_rotation(rotation_from_euler_zxy(ypr))


def matrix_from_quat(q_wxyz) -> np.ndarray:
    """Quaternion(s) [w x y z] -> rotation matrix ((3, 3) or (N, 3, 3)), sensor-to-world."""
    return rotation_from_quat(q_wxyz).as_matrix()


def quat_from_matrix(R) -> np.ndarray:
    """Rotation matrix ((3, 3) or (N, 3, 3)) -> quaternion(s) [w x y z]."""
    return quat_from_rotation(Rotation.from_matrix(np.asarray(R, dtype=np.float64)))


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of [w x y z] quaternion arrays ((..., 4), broadcasting over rows).

    Not normalised, and NaN rows give NaN rows, unlike ``Rotation.__mul__``.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


_CONJ = np.array([1.0, -1.0, -1.0, -1.0])


def quat_conjugate(q_wxyz: np.ndarray) -> np.ndarray:
    """Conjugate ``[w, -x, -y, -z]`` of (..., 4) quaternions (the inverse of a unit quaternion)."""
    return np.asarray(q_wxyz, dtype=np.float64) * _CONJ


def slerp_quat(t_known_s: np.ndarray, q_known_wxyz: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of an attitude series onto other times.

    Parameters
    ----------
    t_known_s : (N,) float
        Increasing times [s] of the known attitudes, N >= 2.
    q_known_wxyz : (N, 4) float
        Finite quaternions [w x y z] at those times.
    t_s : (M,) float
        Times [s] inside ``[t_known_s[0], t_known_s[-1]]``.

    Returns
    -------
    (M, 4) float64
        Quaternions [w x y z] on ``t_s``, on the shorter arc between neighbouring known rows.
    """
    return quat_from_rotation(Slerp(t_known_s, rotation_from_quat(q_known_wxyz))(t_s))


__all__ = [
    "EULER_SEQ",
    "euler_zxy_from_quat",
    "matrix_from_quat",
    "quat_conjugate",
    "quat_from_euler_zxy",
    "quat_from_matrix",
    "quat_from_rotation",
    "quat_multiply",
    "rotation_from_euler_zxy",
    "rotation_from_quat",
    "slerp_quat",
]
