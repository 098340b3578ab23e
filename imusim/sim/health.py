"""Flight health: how hard the controller had to work to fly a scenario, gathered while it flies.

A flight plan can pass every check of :mod:`imusim.sim.scenario` and still ask for more than the
quadrotor can give (an attitude segment that drifts it far away, then a position hold that must
fly it back at the tilt limit). The IMU data of such a run are physically sound but are not the
flight the scenario describes. At every controller tick the compiled loop
(:mod:`imusim.sim.stepper`) passes the controller's diagnostics (``DIAG_*``, written by
:func:`imusim.sim.controller.control_update`) to :func:`accumulate`, which keeps running totals in
a small float vector (``H_*``): no second pass through the physics, constant memory.

:class:`FlightHealth` is the summary of a run, :class:`HealthLimits` the thresholds it is judged
by (defaults measured on the shipped flight scenarios, docs in ``data/scenarios/README.md``;
a scenario's ``[health]`` table overrides them).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numba
import numpy as np

# Diagnostics of one controller tick (written by controller.control_update).
DIAG_TILT_CLIPPED = 0  # 1.0: the position loop's thrust vector was clipped to the tilt limit
DIAG_MOTOR_AT_LIMIT = 1  # 1.0: some rotor command sits at its min or max thrust
DIAG_POS_ERR_M = 2  # |position reference - position| [m]; -1 where not tracked
DIAG_ATT_ERR_RAD = 3  # angle of q_e = conj(q) q_des [rad], in [0, pi]
DIAG_WIDTH = 4

# Running totals over the ticks of a run (one float vector, updated in place).
H_TICKS = 0  # controller ticks so far
H_TILT_TICKS = 1  # ticks with the tilt clipped
H_MOTOR_TICKS = 2  # ticks with a rotor at a thrust limit
H_SAT_RUN = 3  # current run of saturated ticks (tilt or motor) [ticks]
H_SAT_RUN_MAX = 4  # longest such run [ticks]
H_SAT_RUN_MAX_END = 5  # tick count when that longest run ended (or still ran)
H_POS_TICKS = 6  # ticks with a tracked position
H_POS_ERR_MAX = 7  # [m]
H_POS_ERR_MAX_TICK = 8  # tick index of the largest position error
H_POS_ERR_SQ = 9  # sum of squared position errors [m^2]
H_ATT_ERR_MAX = 10  # [rad]
H_ATT_ERR_MAX_TICK = 11
H_ATT_ERR_SQ = 12  # [rad^2]
HEALTH_WIDTH = 13


def new_accumulator() -> np.ndarray:
    """(HEALTH_WIDTH,) float zeros: the totals before the first tick."""
    return np.zeros(HEALTH_WIDTH)


@numba.njit(cache=True)
def accumulate(h, diag):
    """Add one controller tick's diagnostics ``diag`` (DIAG_WIDTH,) to the totals ``h``."""
    tick = h[H_TICKS]
    tilt = diag[DIAG_TILT_CLIPPED] > 0.5
    motor = diag[DIAG_MOTOR_AT_LIMIT] > 0.5
    if tilt:
        h[H_TILT_TICKS] += 1.0
    if motor:
        h[H_MOTOR_TICKS] += 1.0
    if tilt or motor:
        h[H_SAT_RUN] += 1.0
        if h[H_SAT_RUN] > h[H_SAT_RUN_MAX]:
            h[H_SAT_RUN_MAX] = h[H_SAT_RUN]
            h[H_SAT_RUN_MAX_END] = tick + 1.0
    else:
        h[H_SAT_RUN] = 0.0
    e = diag[DIAG_POS_ERR_M]
    if e >= 0.0:
        h[H_POS_TICKS] += 1.0
        h[H_POS_ERR_SQ] += e * e
        if e > h[H_POS_ERR_MAX]:
            h[H_POS_ERR_MAX] = e
            h[H_POS_ERR_MAX_TICK] = tick
    a = diag[DIAG_ATT_ERR_RAD]
    h[H_ATT_ERR_SQ] += a * a
    if a > h[H_ATT_ERR_MAX]:
        h[H_ATT_ERR_MAX] = a
        h[H_ATT_ERR_MAX_TICK] = tick
    h[H_TICKS] = tick + 1.0


@dataclass(frozen=True)
class HealthLimits:
    """Thresholds a flight is judged by (a run exceeding any of them is flagged).

    Attributes
    ----------
    max_saturated_s : float
        Longest continuous time the controller may be saturated (tilt clipped or a rotor at a
        thrust limit) [s].
    max_position_error_m : float
        Largest position tracking error, in the phases that track a position [m].
    max_attitude_error_rms_deg : float
        RMS attitude tracking error over the whole run [deg].
    """

    # The shipped flight scenarios reach at most 0.104 s (flip, mag_high_throttle), 1.44 m
    # (mag_high_throttle: the drift of its +-35 deg attitude steps, taken back by the hold) and
    # 8.0 deg (mag_high_throttle's steps); the limits leave a margin of 2 to 5 above that.
    max_saturated_s: float = 0.5
    max_position_error_m: float = 3.0
    max_attitude_error_rms_deg: float = 20.0

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class HealthProblem:
    """One statistic beyond its limit: ``name`` (a :class:`FlightHealth` field), its value and the
    limit (in ``unit``), and ``detail``, what it means and when."""

    name: str
    value: float
    limit: float
    unit: str
    detail: str

    def describe(self) -> str:
        return (
            f"{self.name} = {self.value:.3g} {self.unit} > limit {self.limit:g} {self.unit} ({self.detail})"
        )


@dataclass(frozen=True)
class FlightHealth:
    """Controller saturation and tracking error of one flight, at the controller rate.

    Attributes
    ----------
    ticks : int
        Controller ticks of the run (one every 1 / controller rate, from t = 0).
    tilt_clipped_s : float
        Total time the position loop's tilt was clipped at the limit ``tilt_max_deg`` [s].
    motor_at_limit_s : float
        Total time some rotor command sat at its min or max thrust [s].
    longest_saturated_s : float
        Longest continuous interval with either of the two [s].
    longest_saturated_end_s : float
        When that interval ended [s] (0 if there was none).
    position_error_max_m, position_error_rms_m : float
        Largest and RMS distance between the position reference and the centre of mass, over
        the ticks that track a position (not the attitude and flip phases) [m].
    position_error_max_t_s : float
    attitude_error_max_deg, attitude_error_rms_deg : float
        Largest and RMS angle between the controller's desired attitude and the attitude [deg].
    attitude_error_max_t_s : float
    tilt_max_deg : float
        The controller's tilt limit [deg].
    """

    ticks: int
    tilt_clipped_s: float
    motor_at_limit_s: float
    longest_saturated_s: float
    longest_saturated_end_s: float
    position_error_max_m: float
    position_error_rms_m: float
    position_error_max_t_s: float
    attitude_error_max_deg: float
    attitude_error_rms_deg: float
    attitude_error_max_t_s: float
    tilt_max_deg: float

    @classmethod
    def from_totals(cls, h: np.ndarray, dt_ctrl_s: float, tilt_max_deg: float) -> "FlightHealth":
        """Summary of the totals ``h`` (HEALTH_WIDTH,) of ticks ``dt_ctrl_s`` [s] apart."""
        n = max(h[H_TICKS], 1.0)
        n_pos = max(h[H_POS_TICKS], 1.0)
        return cls(
            ticks=int(h[H_TICKS]),
            tilt_clipped_s=float(h[H_TILT_TICKS] * dt_ctrl_s),
            motor_at_limit_s=float(h[H_MOTOR_TICKS] * dt_ctrl_s),
            longest_saturated_s=float(h[H_SAT_RUN_MAX] * dt_ctrl_s),
            longest_saturated_end_s=float(h[H_SAT_RUN_MAX_END] * dt_ctrl_s),
            position_error_max_m=float(h[H_POS_ERR_MAX]),
            position_error_rms_m=float(math.sqrt(h[H_POS_ERR_SQ] / n_pos)),
            position_error_max_t_s=float(h[H_POS_ERR_MAX_TICK] * dt_ctrl_s),
            attitude_error_max_deg=float(math.degrees(h[H_ATT_ERR_MAX])),
            attitude_error_rms_deg=float(math.degrees(math.sqrt(h[H_ATT_ERR_SQ] / n))),
            attitude_error_max_t_s=float(h[H_ATT_ERR_MAX_TICK] * dt_ctrl_s),
            tilt_max_deg=float(tilt_max_deg),
        )

    def problems(self, limits: HealthLimits) -> list[HealthProblem]:
        """The statistics beyond ``limits``, in a fixed order (empty: a healthy flight)."""
        out = []
        if self.longest_saturated_s > limits.max_saturated_s:
            t1 = self.longest_saturated_end_s
            out.append(
                HealthProblem(
                    "longest_saturated_s",
                    self.longest_saturated_s,
                    limits.max_saturated_s,
                    "s",
                    f"tilt at its {self.tilt_max_deg:g} deg limit or a rotor at a thrust limit without "
                    f"a break, t = {t1 - self.longest_saturated_s:.2f} to {t1:.2f} s",
                )
            )
        if self.position_error_max_m > limits.max_position_error_m:
            out.append(
                HealthProblem(
                    "position_error_max_m",
                    self.position_error_max_m,
                    limits.max_position_error_m,
                    "m",
                    f"distance from the planned position at t = {self.position_error_max_t_s:.2f} s",
                )
            )
        if self.attitude_error_rms_deg > limits.max_attitude_error_rms_deg:
            out.append(
                HealthProblem(
                    "attitude_error_rms_deg",
                    self.attitude_error_rms_deg,
                    limits.max_attitude_error_rms_deg,
                    "deg",
                    "RMS angle from the controller's desired attitude over the run",
                )
            )
        return out

    def as_dict(self, limits: HealthLimits) -> dict:
        """The metadata block: the statistics, the limits, ``ok`` and the problems' texts."""
        found = self.problems(limits)
        return {
            **asdict(self),
            "limits": limits.as_dict(),
            "ok": not found,
            "problems": [p.describe() for p in found],
        }
