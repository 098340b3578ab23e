"""Rotor vibration: the forces and moments of unbalanced, bladed rotors on the airframe.

Rotor ``i`` (fr, fl, bl, br) has its hub at ``p_i`` (body frame, from the centre of mass), turns
at ``w_i = sqrt(T_i / k_T)`` with ``T_i`` its actual thrust (the actuator's state, which lags the
command) and ``k_T`` the model's ``rotor_thrust_coeff``, in direction ``s_i`` (+1 counter-clockwise
seen from above, the opposite sign of its yaw-reaction gear). Its angle ``th_i`` advances by
``w_i dt`` per physics step. In the body frame (x right, y forward, z up)::

    static imbalance U_i  [kg m]     F = U w^2 (cos(s th + a), sin(s th + a), 0)   at p_i
    dynamic imbalance C_i [kg m^2]   M = C w^2 (cos(s th + b), sin(s th + b), 0)
    blade pass eps_i      [1]        F = (0, 0, eps T cos(B th + g))               at p_i

The wrench about the centre of mass, ``sum F`` and ``sum p_i x F + M``, is rotated into the world
frame with the body's attitude and written to the airframe's ``xfrc_applied`` before each
``mj_step``: MuJoCo integrates the rigid body (and a soft mount), and the IMU's accelerometer and
gyro see the response, lever arm included, on the same rows as everything else.

Band: the excitation reaches ``f_max = max(1, B if blade pass) * w_max / (2 pi)``, ``w_max`` at the
rotors' full thrust. MuJoCo's semi-implicit Euler integrates a rate from an acceleration with the
amplitude gain ``(x/2) / sin(x/2)``, ``x = 2 pi f dt``; :func:`check_band` refuses a timestep
whose gain error at ``f_max`` (or at a soft mount's natural frequency) exceeds
:data:`MAX_INTEGRATION_ERROR`.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.optimize import brentq

from imusim.sim.model import VibrationSettings

#: largest amplitude error of the integrated response the band check accepts (1 %)
MAX_INTEGRATION_ERROR = 0.01

# per-rotor parameter row layout
_PX, _PY, _PZ, _SPIN, _U, _A, _C, _B, _EPS, _G = range(10)
ROTOR_PARAM_WIDTH = 10


def integration_gain(f_hz, dt_s):
    """Amplitude gain of Euler integration of a sinusoid at ``f_hz`` with step ``dt_s`` [1]."""
    half = np.pi * np.asarray(f_hz, dtype=float) * dt_s
    return np.where(half > 0, half / np.sin(np.maximum(half, 1e-300)), 1.0)


def max_cycles_per_step(error: float = MAX_INTEGRATION_ERROR) -> float:
    """Largest ``f dt`` whose integration gain error is at most ``error``."""
    return brentq(lambda fdt: float(integration_gain(fdt, 1.0)) - 1.0 - error, 1e-6, 0.49)


def excitation_hz(vib: VibrationSettings, w_rad_s: float) -> list[tuple[str, float]]:
    """The excitation lines at rotor speed ``w_rad_s`` [rad/s]: (name, frequency [Hz])."""
    f1 = w_rad_s / (2 * np.pi)
    lines = []
    if max(vib.imbalance_g_mm) > 0 or max(vib.dynamic_imbalance_g_mm2) > 0:
        lines.append(("1x", f1))
    if max(vib.blade_pass_ratio) > 0:
        lines.append((f"{vib.blades}x blade pass", vib.blades * f1))
    return lines


def check_band(vib: VibrationSettings, thrust_coeff: float, thrust_max_n: float, dt_s: float) -> float:
    """Highest frequency the run carries [Hz]; raises ValueError if ``dt_s`` cannot carry it.

    Parameters
    ----------
    vib : VibrationSettings
    thrust_coeff : float
        k_T [N/(rad/s)^2].
    thrust_max_n : float
        Largest rotor thrust [N] (the actuators' control range).
    dt_s : float
        Physics timestep [s].
    """
    w_max = math.sqrt(thrust_max_n / thrust_coeff)
    freqs = [f for _, f in excitation_hz(vib, w_max)]
    if vib.soft_mount:
        freqs.append(float(np.max(vib.mount_natural_hz())))
    f_max = max(freqs, default=0.0)
    limit = max_cycles_per_step() / dt_s
    if f_max > limit:
        raise ValueError(
            f"timestep_s {dt_s:g} s integrates at most {limit:.0f} Hz to "
            f"{MAX_INTEGRATION_ERROR:.0%}, the vibration reaches {f_max:.0f} Hz (rotors at full "
            f"thrust {w_max / (2 * np.pi):.0f} Hz); use timestep_s <= "
            f"{max_cycles_per_step() / f_max:.3g}"
        )
    return f_max


def pack_rotor_params(vib: VibrationSettings, pos_body_m: np.ndarray, yaw_coeff_m: np.ndarray) -> np.ndarray:
    """(4, ROTOR_PARAM_WIDTH) float: hub position [m], spin sign, U [kg m], a [rad], C [kg m^2],
    b [rad], eps [1], g [rad] per rotor, for :func:`rotor_wrench`."""
    p = np.zeros((4, ROTOR_PARAM_WIDTH))
    p[:, _PX : _PZ + 1] = pos_body_m
    p[:, _SPIN] = -np.sign(yaw_coeff_m)  # reaction torque -z <=> rotor turns +z
    p[:, _U] = np.asarray(vib.imbalance_g_mm) * 1e-6
    p[:, _A] = np.radians(vib.imbalance_phase_deg)
    p[:, _C] = np.asarray(vib.dynamic_imbalance_g_mm2) * 1e-9
    p[:, _B] = np.radians(vib.dynamic_phase_deg)
    p[:, _EPS] = vib.blade_pass_ratio
    p[:, _G] = np.radians(vib.blade_pass_phase_deg)
    return p


@numba.njit(cache=True, nogil=True)
def rotor_wrench(q, act, theta, rp, thrust_coeff, blades, out):
    """World-frame wrench of the rotor vibration about the airframe's centre of mass.

    Parameters
    ----------
    q : (4,) float
        Airframe attitude [w x y z], body-to-world (``qpos[3:7]``).
    act : (4,) float
        Actual rotor thrusts [N].
    theta : (4,) float
        Rotor angles [rad] (unsigned, advancing with ``w dt``).
    rp : (4, ROTOR_PARAM_WIDTH) float
        :func:`pack_rotor_params`.
    thrust_coeff : float
        k_T [N/(rad/s)^2].
    blades : float
    out : (6,) float
        [force (3) N, torque (3) N m], world frame, written in place.
    """
    fx = fy = fz = tx = ty = tz = 0.0
    for i in range(4):
        thrust = max(act[i], 0.0)
        w2 = thrust / thrust_coeff
        ang = rp[i, _SPIN] * theta[i]
        u = rp[i, _U] * w2
        c = rp[i, _C] * w2
        f0 = u * math.cos(ang + rp[i, _A])
        f1 = u * math.sin(ang + rp[i, _A])
        f2 = rp[i, _EPS] * thrust * math.cos(blades * theta[i] + rp[i, _G])
        px, py, pz = rp[i, _PX], rp[i, _PY], rp[i, _PZ]
        fx += f0
        fy += f1
        fz += f2
        tx += py * f2 - pz * f1 + c * math.cos(ang + rp[i, _B])
        ty += pz * f0 - px * f2 + c * math.sin(ang + rp[i, _B])
        tz += px * f1 - py * f0
    w, x, y, z = q[0], q[1], q[2], q[3]
    for k in range(2):
        vx, vy, vz = (fx, fy, fz) if k == 0 else (tx, ty, tz)
        cx = y * vz - z * vy
        cy = z * vx - x * vz
        cz = x * vy - y * vx
        out[3 * k + 0] = vx + 2.0 * (w * cx + y * cz - z * cy)
        out[3 * k + 1] = vy + 2.0 * (w * cy + z * cx - x * cz)
        out[3 * k + 2] = vz + 2.0 * (w * cz + x * cy - y * cx)


@numba.njit(cache=True, nogil=True)
def advance_rotors(act, theta, thrust_coeff, dt):
    """theta += w dt for each rotor, w = sqrt(T / k_T)."""
    for i in range(4):
        theta[i] += math.sqrt(max(act[i], 0.0) / thrust_coeff) * dt


def rotor_speed_rad_s(thrust_n: np.ndarray, thrust_coeff: float) -> np.ndarray:
    """(..., 4) rotor speeds [rad/s] from actual thrusts [N]: sqrt(T / k_T)."""
    return np.sqrt(np.maximum(thrust_n, 0.0) / thrust_coeff)


__all__ = [
    "MAX_INTEGRATION_ERROR",
    "RotorVibration",
    "advance_rotors",
    "check_band",
    "excitation_hz",
    "integration_gain",
    "lowpass_state",
    "max_cycles_per_step",
    "pack_rotor_params",
    "rotor_speed_rad_s",
    "rotor_wrench",
]


@numba.njit(cache=True, nogil=True)
def lowpass_state(qvel, coef, z, out):
    """One step of a biquad (direct form II transposed) per component of ``qvel[0:6]``.

    ``coef`` = [b0, b1, b2, a1, a2]; ``z`` (6, 2) filter state, updated in place; ``out`` (>= 6,)
    receives the filtered values (the rest of it is left as is).
    """
    b0, b1, b2, a1, a2 = coef[0], coef[1], coef[2], coef[3], coef[4]
    for k in range(6):
        x = qvel[k]
        y = b0 * x + z[k, 0]
        z[k, 0] = b1 * x - a1 * y + z[k, 1]
        z[k, 1] = b2 * x - a2 * y
        out[k] = y


class RotorVibration:
    """The stepping state of the rotor vibration of one run.

    Attributes
    ----------
    body_id : int
        The airframe body whose ``xfrc_applied`` row receives the wrench.
    rotors : (4, ROTOR_PARAM_WIDTH) float
        :func:`pack_rotor_params`.
    theta : (4,) float
        Rotor angles [rad], advanced in place by the stepper.
    thrust_coeff : float
        k_T [N/(rad/s)^2].
    blades : int
    band_hz : float
        Highest excitation frequency of the run [Hz] (:func:`check_band`).
    lp_coef : (5,) float
        The controller's velocity/rate low-pass [b0, b1, b2, a1, a2] at the physics rate.
    lp_state : (6, 2) float
        Its state (None until the first step starts it at steady state on the current qvel).
    """

    def __init__(
        self,
        vib: VibrationSettings,
        body_id: int,
        pos_body_m: np.ndarray,
        yaw_coeff_m: np.ndarray,
        thrust_coeff: float,
        band_hz: float,
        dt_s: float,
    ):
        self.body_id = int(body_id)
        self.rotors = pack_rotor_params(vib, pos_body_m, yaw_coeff_m)
        self.theta = np.zeros(4)
        self.thrust_coeff = float(thrust_coeff)
        self.blades = vib.blades
        self.band_hz = float(band_hz)
        from scipy import signal

        b, a = signal.butter(2, vib.controller_lowpass_hz, fs=1.0 / dt_s)
        self.lp_coef = np.array([b[0], b[1], b[2], a[1], a[2]])
        self.lp_state: np.ndarray | None = None

    def start_lowpass(self, qvel: np.ndarray) -> None:
        """Start the controller's low-pass in steady state on ``qvel[0:6]``."""
        from scipy import signal

        b0, b1, b2, a1, a2 = self.lp_coef
        zi = signal.lfilter_zi([b0, b1, b2], [1.0, a1, a2])
        self.lp_state = np.outer(np.asarray(qvel[:6], dtype=float), zi)
