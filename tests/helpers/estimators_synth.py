"""Exact IMU signals from known rotations, for the estimator tests (not a test module).

Attitude ``R(t) = Rz(yaw) Rx(pitch) Ry(roll)`` (scipy ``from_euler('ZXY')``, docs/conventions.md, "Frames and angles");
specific force ``f = R^T [0, 0, g]`` (the IMU does not translate); body rate from the derivative of
the rotation, for intrinsic Z-X-Y: ``omega = Ry(roll)^T Rx(pitch)^T [0, 0, yaw'] +
Ry(roll)^T [pitch', 0, 0] + [0, roll', 0]`` (checked against a finite difference in the tests).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

G_M_S2 = 9.81


def body_rate_zxy(ypr: np.ndarray, ypr_dot: np.ndarray) -> np.ndarray:
    """(N, 3) body angular rate [rad/s] of the Z-X-Y Euler trajectory ``ypr`` with rates ``ypr_dot``."""
    n = len(ypr)
    rx_T = Rotation.from_euler("X", ypr[:, 1:2]).inv()
    ry_T = Rotation.from_euler("Y", ypr[:, 2:3]).inv()
    z = np.zeros(n)
    return (
        ry_T.apply(rx_T.apply(np.column_stack([z, z, ypr_dot[:, 0]])))
        + ry_T.apply(np.column_stack([ypr_dot[:, 1], z, z]))
        + np.column_stack([z, ypr_dot[:, 2], z])
    )


def trajectory(t_s: np.ndarray, amp_rad=(0.8, 0.6, 0.9), freq_hz=(0.05, 0.11, 0.07), phase=(0.3, 0.0, 1.0)):
    """Smooth sinusoidal yaw, pitch, roll: returns (acc_m_s2, gyro_rad_s, q_world_sensor, ypr_rad)."""
    w = 2 * np.pi * np.asarray(freq_hz)
    arg = np.outer(t_s, w) + np.asarray(phase)
    ypr = np.asarray(amp_rad) * np.sin(arg)
    ypr_dot = np.asarray(amp_rad) * w * np.cos(arg)
    rot = Rotation.from_euler("ZXY", ypr)
    acc = rot.inv().apply([0.0, 0.0, G_M_S2])
    gyro = body_rate_zxy(ypr, ypr_dot)
    return acc, gyro, rot.as_quat(scalar_first=True), ypr


def single_axis(t_s: np.ndarray, axis: str, amp_rad=0.7, freq_hz=0.1):
    """Rotation about one sensor axis ('pitch' = x, 'roll' = y): (acc, gyro, angle_rad)."""
    n = len(t_s)
    ang = amp_rad * np.sin(2 * np.pi * freq_hz * t_s)
    rate = amp_rad * 2 * np.pi * freq_hz * np.cos(2 * np.pi * freq_hz * t_s)
    ypr = np.zeros((n, 3))
    ypr_dot = np.zeros((n, 3))
    col = {"pitch": 1, "roll": 2}[axis]
    ypr[:, col] = ang
    ypr_dot[:, col] = rate
    acc = Rotation.from_euler("ZXY", ypr).inv().apply([0.0, 0.0, G_M_S2])
    return acc, body_rate_zxy(ypr, ypr_dot), ang


def inclination_error_rad(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """BROAD's inclination error (docs/conventions.md, "Scoring"): q_e = q_est * conj(q_true),
    2 arccos(min(1, sqrt(w_e^2 + z_e^2))); NaN where the truth is NaN."""
    ok = np.all(np.isfinite(q_true), axis=1)
    out = np.full(len(q_est), np.nan)
    e = (
        Rotation.from_quat(q_est[ok], scalar_first=True)
        * Rotation.from_quat(q_true[ok], scalar_first=True).inv()
    ).as_quat(scalar_first=True)
    out[ok] = 2 * np.arccos(np.minimum(1.0, np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2)))
    return out


def load_razor(name: str):
    """ImuStream of a real recording via imusim.formats.razor, or pytest.skip with the reason."""
    import pytest

    from imusim.core.paths import REAL_RAZOR_FILES, razor_data_dir

    path = razor_data_dir() / REAL_RAZOR_FILES[name]
    if not path.is_file():
        pytest.skip(f"real Razor recording {path} not found (set IMU_TESTBENCH_DATA)")
    from imusim.formats.razor import read_razor

    return read_razor(path)
