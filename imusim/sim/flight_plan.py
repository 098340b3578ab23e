"""Turn a flight scenario's segments into controller reference rows (layout ``controller.REF_*``).

Positions in a scenario are those of the quadrotor's centre of mass in the world frame (ENU). The
flight starts resting on the floor: the plan's floor height is the settled height of the centre of
mass (``z_rest_m``), so "hold" before take-off and the start of the first move sit on the floor.
After the last segment the final reference holds.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from imusim.sim import controller as ctl
from imusim.sim.scenario import Scenario
from imusim.sim.trajectory import figure8, min_jerk_keyframes
from imusim.core.rotations import quat_from_rotation, rotation_from_euler_zxy

_FLIP_AXIS = {"roll": np.array([0.0, 1.0, 0.0]), "pitch": np.array([1.0, 0.0, 0.0])}


class FlightPlan:
    """Reference generator for one flight scenario.

    Parameters
    ----------
    scenario : Scenario
        A validated flight scenario.
    z_rest_m : float
        Height of the centre of mass when resting on the floor [m].
    mass_kg, gravity_m_s2 : float
        For the collective thrust of the flip's open-loop phases.
    """

    def __init__(self, scenario: Scenario, z_rest_m: float, mass_kg: float, gravity_m_s2: float):
        if scenario.kind != "flight":
            raise ValueError(f"scenario must be a flight scenario, got kind {scenario.kind!r}")
        self.scenario = scenario
        self.weight_n = mass_kg * gravity_m_s2
        self._starts = []  # (start position, start yaw) of each segment
        pos = np.array([*scenario.start_xy_m, z_rest_m])
        yaw = scenario.start_yaw_rad
        for seg in scenario.segments:
            self._starts.append((pos.copy(), yaw))
            if seg.type == "move":
                pos, yaw = seg.pos_m.copy(), seg.yaw_rad

    def reference(self, t_s: np.ndarray) -> np.ndarray:
        """Reference rows at controller tick times.

        Parameters
        ----------
        t_s : (N,) float
            Tick times [s], increasing.

        Returns
        -------
        (N, REF_WIDTH) float
        """
        t_s = np.asarray(t_s, dtype=np.float64)
        out = np.zeros((len(t_s), ctl.REF_WIDTH))
        out[:, ctl.REF_QUAT] = [1.0, 0.0, 0.0, 0.0]
        segs = self.scenario.segments
        for i, seg in enumerate(segs):
            last = i == len(segs) - 1
            sel = (t_s >= seg.t_start_s) & ((t_s < seg.t_end_s) | last)
            if i == 0:
                sel |= t_s < seg.t_start_s
            if np.any(sel):
                out[sel] = self._segment(i, t_s[sel])
        return out

    def _segment(self, i: int, t: np.ndarray) -> np.ndarray:
        seg = self.scenario.segments[i]
        pos0, yaw0 = self._starts[i]
        rows = np.zeros((len(t), ctl.REF_WIDTH))
        rows[:, ctl.REF_QUAT] = [1.0, 0.0, 0.0, 0.0]
        rows[:, ctl.REF_MODE] = ctl.MODE_POSITION
        rows[:, ctl.REF_POS] = pos0
        rows[:, ctl.REF_YAW] = yaw0
        if seg.type == "move":
            keys_t = [seg.t_start_s, seg.t_end_s]
            keys = np.array([[*pos0, yaw0], [*seg.pos_m, seg.yaw_rad]])
            x, v, a = min_jerk_keyframes(t, keys_t, keys)
            rows[:, ctl.REF_POS], rows[:, ctl.REF_VEL], rows[:, ctl.REF_ACC] = x[:, :3], v[:, :3], a[:, :3]
            rows[:, ctl.REF_YAW], rows[:, ctl.REF_YAW_RATE] = x[:, 3], v[:, 3]
        elif seg.type == "figure8":
            p, v, a = figure8(t, seg.t_start_s, seg.t_end_s, pos0, seg.half_size_m, seg.period_s, seg.ramp_s)
            rows[:, ctl.REF_POS], rows[:, ctl.REF_VEL], rows[:, ctl.REF_ACC] = p, v, a
        elif seg.type == "attitude":
            rows[:, ctl.REF_MODE] = ctl.MODE_ATTITUDE
            q = rotation_from_euler_zxy([yaw0, seg.pitch_rad, seg.roll_rad])
            rows[:, ctl.REF_QUAT] = quat_from_rotation(q)
        elif seg.type == "flip":
            self._flip(seg, t, yaw0, rows)
        return rows

    def _flip(self, seg, t: np.ndarray, yaw0: float, rows: np.ndarray) -> None:
        """Punch up level, turn a full circle about the body axis, then hold position again."""
        t_flip0 = seg.t_start_s + seg.punch_s
        t_flip1 = t_flip0 + seg.flip_s
        punch = t < t_flip0
        turn = (t >= t_flip0) & (t < t_flip1)
        q_level = Rotation.from_euler("z", yaw0)
        rows[punch | turn, ctl.REF_MODE] = ctl.MODE_THRUST
        rows[punch, ctl.REF_QUAT] = quat_from_rotation(q_level)
        rows[punch, ctl.REF_THRUST] = seg.punch_thrust_g * self.weight_n
        if np.any(turn):
            th, dth, ddth = min_jerk_keyframes(
                t[turn], [t_flip0, t_flip1], np.array([[0.0], [seg.angle_rad]])
            )
            axis = _FLIP_AXIS[seg.axis]
            q = q_level * Rotation.from_rotvec(th * axis)
            rows[turn, ctl.REF_QUAT] = quat_from_rotation(q)
            rows[turn, ctl.REF_W_FF] = dth * axis
            rows[turn, ctl.REF_WDOT_FF] = ddth * axis
            rows[turn, ctl.REF_THRUST] = seg.flip_thrust_g * self.weight_n
