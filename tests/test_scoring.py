"""Scoring: Euler and quaternion errors, wrap-around, lag, drift, windows, masks, interpolation."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imusim.estimators.registry import AttitudeEstimate
from imusim.analysis.scoring.scoring import (
    broad_rmse_deg,
    estimate_lag_s,
    quat_errors_rad,
    score,
    truth_on_times,
    wrap_rad,
)
from imusim.core.types import GroundTruth

FS = 100.0


def _motion(n=3000, fs=FS):
    """Smooth attitude motion: yaw sweeps, pitch and roll oscillate (rad)."""
    t = np.arange(n) / fs
    ypr = np.column_stack([0.8 * np.sin(0.21 * t), 0.4 * np.sin(0.7 * t + 0.3), 0.5 * np.sin(0.5 * t)])
    return t, ypr


def _truth(t, ypr, **kw):
    return GroundTruth(t, Rotation.from_euler("ZXY", ypr).as_quat(scalar_first=True), **kw)


def _est_from_quat(t, q):
    return AttitudeEstimate(t, q_world_sensor=q)


@pytest.mark.parametrize("axis, inc, head", [("x", 2.0, 0.0), ("y", 2.0, 0.0), ("z", 0.0, 2.0)])
def test_earth_frame_offset_splits_into_inclination_and_heading(axis, inc, head):
    t, ypr = _motion()
    truth = _truth(t, ypr)
    offset = Rotation.from_euler(axis, 2.0, degrees=True)
    q_est = (offset * Rotation.from_quat(truth.q_world_sensor, scalar_first=True)).as_quat(scalar_first=True)
    s = score(_est_from_quat(t, q_est), truth)
    # arccos near 1 resolves angles to ~1e-6 deg only
    assert s.inclination_rmse_deg == pytest.approx(inc, abs=1e-5)
    assert s.heading_rmse_deg == pytest.approx(head, abs=1e-5)
    assert s.total_rmse_deg == pytest.approx(2.0, abs=1e-5)
    r = broad_rmse_deg(q_est, truth.q_world_sensor)
    assert r["inclination_rmse_deg"] == pytest.approx(inc, abs=1e-5)
    assert r["heading_rmse_deg"] == pytest.approx(head, abs=1e-5)


def test_quat_errors_ignore_sign_and_norm():
    q = Rotation.from_euler("ZXY", [[0.3, 0.2, -0.1]]).as_quat(scalar_first=True)
    e = quat_errors_rad(-3.0 * q, q)
    assert np.allclose([e["total"][0], e["heading"][0], e["inclination"][0]], 0.0, atol=1e-7)


def test_euler_errors_constant_yaw_offset():
    t, ypr = _motion()
    truth = _truth(t, ypr)
    est = AttitudeEstimate(t, yaw_rad=ypr[:, 0] + np.radians(2.0), pitch_rad=ypr[:, 1], roll_rad=ypr[:, 2])
    s = score(est, truth)
    assert s.rmse_deg["yaw"] == pytest.approx(2.0, abs=1e-9)
    assert s.mean_deg["yaw"] == pytest.approx(2.0, abs=1e-9)
    assert s.max_abs_deg["yaw"] == pytest.approx(2.0, abs=1e-9)
    assert s.std_deg["yaw"] == pytest.approx(0.0, abs=1e-9)
    assert s.rmse_deg["pitch"] == pytest.approx(0.0, abs=1e-9)
    assert s.rmse_deg["roll"] == pytest.approx(0.0, abs=1e-9)
    assert s.heading_rmse_deg == pytest.approx(2.0, abs=1e-6)
    assert s.inclination_rmse_deg == pytest.approx(0.0, abs=1e-6)
    assert s.drift_deg_s["yaw"] == pytest.approx(0.0, abs=1e-9)


def test_wrap_around_180():
    assert wrap_rad(np.radians(359.0)) == pytest.approx(np.radians(-1.0))
    n = 500
    t = np.arange(n) / FS
    yaw_true = np.radians(179.5) + np.radians(1.0) * np.sin(t)  # crosses +180 back and forth
    ypr = np.column_stack([yaw_true, np.zeros(n), np.zeros(n)])
    truth = _truth(t, ypr)
    est_yaw = wrap_rad(yaw_true + np.radians(1.0))  # jumps between +180 and -180
    est = AttitudeEstimate(t, yaw_rad=est_yaw, pitch_rad=np.zeros(n), roll_rad=np.zeros(n))
    s = score(est, truth)
    assert s.rmse_deg["yaw"] == pytest.approx(1.0, abs=1e-9)
    assert s.max_abs_deg["yaw"] == pytest.approx(1.0, abs=1e-9)
    assert s.mean_deg["yaw"] == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("delay_ms", [0.0, 37.0, 120.0, -25.0])
def test_lag_recovered_from_delayed_copy(delay_ms):
    t, ypr = _motion(n=6000)
    d = delay_ms / 1e3
    truth = _truth(t, ypr)
    pitch = 0.4 * np.sin(0.7 * (t - d) + 0.3) + 0.1 * np.sin(3.1 * (t - d))
    truth_p = _truth(
        t, np.column_stack([ypr[:, 0], 0.4 * np.sin(0.7 * t + 0.3) + 0.1 * np.sin(3.1 * t), ypr[:, 2]])
    )
    est = AttitudeEstimate(t, pitch_rad=pitch, roll_rad=truth.roll_rad)
    lag = estimate_lag_s(t, pitch, truth_p.pitch_rad)
    assert lag * 1e3 == pytest.approx(delay_ms, abs=0.5)  # sub-sample (10 ms steps)
    s = score(est, truth_p)
    assert s.lag_angle in ("pitch", "roll")
    assert s.lag_ms_by_angle["pitch"] == pytest.approx(delay_ms, abs=0.5)
    assert s.lag_ms_by_angle["yaw"] is None


def test_drift_slope():
    t, ypr = _motion()
    truth = _truth(t, ypr)
    est = AttitudeEstimate(
        t,
        yaw_rad=ypr[:, 0] + np.radians(0.05) * t,
        pitch_rad=ypr[:, 1],
        roll_rad=ypr[:, 2] - np.radians(0.01) * t,
    )
    s = score(est, truth)
    assert s.drift_deg_s["yaw"] == pytest.approx(0.05, rel=1e-9)
    assert s.drift_deg_s["roll"] == pytest.approx(-0.01, rel=1e-9)
    assert s.drift_deg_s["pitch"] == pytest.approx(0.0, abs=1e-12)


def test_window_and_settling():
    t, ypr = _motion()  # 30 s
    truth = _truth(t, ypr)
    pitch = ypr[:, 1].copy()
    pitch[t < 5.0] += np.radians(10.0)  # start-up transient
    pitch[(t >= 20.0) & (t < 25.0)] += np.radians(1.0)
    est = AttitudeEstimate(t, pitch_rad=pitch, roll_rad=ypr[:, 2])
    assert score(est, truth).max_abs_deg["pitch"] == pytest.approx(10.0)
    s = score(est, truth, settle_s=5.0)
    assert s.max_abs_deg["pitch"] == pytest.approx(1.0)
    assert s.n_samples == np.sum(t >= 5.0)
    w = score(est, truth, settle_s=5.0, window_s=(20.0, 24.99))
    assert w.rmse_deg["pitch"] == pytest.approx(1.0)
    assert w.window_s == [20.0, 24.99]
    with pytest.raises(ValueError, match="window_s"):
        score(est, truth, window_s=(3.0, 1.0))
    with pytest.raises(ValueError, match="settle_s"):
        score(est, truth, settle_s=-1.0)


def test_nan_truth_and_valid_mask_are_skipped():
    t, ypr = _motion()
    q = Rotation.from_euler("ZXY", ypr).as_quat(scalar_first=True)
    q_est = q.copy()
    bad = (t > 10) & (t < 12)
    q_est[bad] = Rotation.from_euler("x", 30, degrees=True).as_quat(scalar_first=True)
    q_true = q.copy()
    q_true[(t > 20) & (t < 21)] = np.nan
    truth = GroundTruth(t, q_true, valid=~bad)
    s = score(_est_from_quat(t, q_est), truth)
    assert s.n_samples == np.sum(~bad & np.isfinite(q_true[:, 0]))
    assert s.total_rmse_deg == pytest.approx(0.0, abs=1e-6)
    assert s.rmse_deg["pitch"] == pytest.approx(0.0, abs=1e-6)
    r = broad_rmse_deg(q_est, q_true, ~bad)
    assert r["inclination_rmse_deg"] == pytest.approx(0.0, abs=1e-6)
    assert r["n_samples"] == s.n_samples


def test_missing_angles_are_none_and_json_clean():
    t, ypr = _motion(n=500)
    truth = _truth(t, ypr)
    est = AttitudeEstimate(t, pitch_rad=ypr[:, 1])
    d = score(est, truth).to_dict()
    text = json.dumps(d, allow_nan=False)  # no NaN anywhere
    assert json.loads(text)["rmse_deg"]["roll"] is None
    assert d["rmse_deg"]["yaw"] is None and d["rmse_deg"]["pitch"] == pytest.approx(0.0, abs=1e-9)
    assert d["inclination_rmse_deg"] is None and d["total_rmse_deg"] is None
    for key in (
        "rmse_deg",
        "max_abs_deg",
        "mean_deg",
        "std_deg",
        "inclination_rmse_deg",
        "heading_rmse_deg",
        "total_rmse_deg",
        "lag_ms",
        "drift_deg_s",
    ):
        assert key in d
    tilt_only = score(AttitudeEstimate(t, pitch_rad=ypr[:, 1], roll_rad=ypr[:, 2]), truth)
    assert tilt_only.inclination_rmse_deg == pytest.approx(0.0, abs=1e-6)  # yaw 0 is only heading
    assert tilt_only.heading_rmse_deg is None


def test_heading_free_drops_yaw_and_heading():
    t, ypr = _motion(n=500)
    truth = _truth(t, ypr)
    q = (
        Rotation.from_euler("z", 40, degrees=True)
        * Rotation.from_quat(truth.q_world_sensor, scalar_first=True)
    ).as_quat(scalar_first=True)
    s = score(_est_from_quat(t, q), truth, heading_free=True)
    assert s.rmse_deg["yaw"] is None and s.heading_rmse_deg is None and s.total_rmse_deg is None
    assert s.inclination_rmse_deg == pytest.approx(0.0, abs=1e-6)


def test_truth_interpolated_with_slerp_onto_other_times():
    # constant-rate rotation about a fixed axis: Slerp is exact for it
    t_true = np.arange(0, 10, 0.02)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    rot = lambda tt: Rotation.from_rotvec(np.outer(0.7 * tt, axis))  # noqa: E731
    q_true = rot(t_true).as_quat(scalar_first=True)
    q_true[100:103] = np.nan  # a gap: estimate times next to it get no truth
    truth = GroundTruth(t_true, q_true)
    t_est = np.arange(0.005, 10.5, 0.01)  # between truth samples, and past the end
    q_i, valid = truth_on_times(truth, t_est)
    inside = valid
    assert not valid[t_est > t_true[-1]].any()
    assert not valid[(t_est > t_true[99]) & (t_est < t_true[103])].any()
    err = np.degrees(quat_errors_rad(q_i[inside], rot(t_est[inside]).as_quat(scalar_first=True))["total"])
    assert err.max() < 1e-5
    s = score(_est_from_quat(t_est, rot(t_est).as_quat(scalar_first=True)), truth)
    assert s.total_rmse_deg == pytest.approx(0.0, abs=1e-5)
    assert s.n_samples == int(valid.sum())


# ------------------------------------------------------------------ a lag that cannot alias


@pytest.mark.parametrize("lag_ms", [0.0, 12.3, 80.0, -150.0, 450.0])
def test_lag_on_a_half_hertz_sine_is_the_planted_one(lag_ms):
    """The issue's case: a 0.5 Hz sine whose correlation peaks again one period (2 s) away; the
    old search (|lag| <= 2 s) answered 1991.9 ms for an estimate 8 ms late."""
    rng = np.random.default_rng(3)
    t = np.arange(0, 12, 0.01)
    truth = np.radians(20) * np.sin(2 * np.pi * 0.5 * t)
    est = np.radians(20) * np.sin(2 * np.pi * 0.5 * (t - lag_ms / 1e3))
    est = est + np.radians(0.37) * rng.standard_normal(len(t))  # the 0.37 deg RMSE
    lag = estimate_lag_s(t, est, truth)
    assert abs(1e3 * lag - lag_ms) < 5.0


def test_lag_beyond_a_quarter_period_is_not_determinable():
    t = np.arange(0, 12, 0.01)
    truth = np.sin(2 * np.pi * 0.5 * t)
    for lag_s in (0.6, 1.0, 1.4):  # 0.3, 0.5 and 0.7 of the period: ambiguous, not named
        assert np.isnan(estimate_lag_s(t, np.sin(2 * np.pi * 0.5 * (t - lag_s)), truth))
    # 0.95 of a period behind is 0.05 of one ahead, the same signal: the short delay is named
    assert estimate_lag_s(t, np.sin(2 * np.pi * 0.5 * (t - 1.9)), truth) == pytest.approx(-0.1, abs=1e-3)


@pytest.mark.parametrize("lag_ms", [0.0, 25.0, -60.0])
def test_lag_on_a_damped_pendulum(lag_ms):
    """A damped pendulum (period 1.4 s, decay 4 s): the old search found -1374.6 ms for 25 ms."""
    t = np.arange(0, 12, 0.01)
    period_s, tau_s = 1.4, 4.0

    def swing(tt):
        return np.radians(40) * np.exp(-tt / tau_s) * np.cos(2 * np.pi * tt / period_s)

    truth = swing(t)
    est = swing(t - lag_ms / 1e3) + np.radians(0.3) * np.random.default_rng(5).standard_normal(len(t))
    assert abs(1e3 * estimate_lag_s(t, est, truth) - lag_ms) < 5.0
    s = score(
        AttitudeEstimate(t, pitch_rad=est, roll_rad=np.zeros(len(t))),
        _truth(t, np.column_stack([0 * t, truth, 0 * t])),
    )
    assert s.lag_angle == "pitch" and abs(s.lag_ms - lag_ms) < 5.0


def test_dominant_period_and_a_non_unique_peak():
    from imusim.analysis.scoring.scoring import _peak_unique, dominant_period_s

    t = np.arange(0, 20, 0.01)
    assert dominant_period_s(np.sin(2 * np.pi * 0.5 * t), 0.01) == pytest.approx(2.0, rel=0.01)
    # two maxima of equal height apart from each other: which delay is meant cannot be said
    r = np.array([0.1, 0.9, 0.95, 0.9, 0.2, 0.9, 0.945, 0.9, 0.1])
    assert not _peak_unique(r, 2)
    r[6] = 0.8
    assert _peak_unique(r, 2)


# ------------------------------------------------------------------ gimbal lock, 3-D motion


def test_euler_rows_leave_out_gimbal_lock_and_report_it_beside():
    """Truth through pitch 90 deg (Z-X-Y's middle angle): yaw and roll lose their meaning there,
    a 1 deg attitude error swings them by tens of degrees while the quaternion error stays 1 deg."""
    n = 2000
    t = np.arange(n) / FS
    ypr = np.column_stack([0.3 * np.sin(0.4 * t), np.radians(95) * np.sin(0.3 * t), 0.2 * np.sin(0.5 * t)])
    q_true = Rotation.from_euler("ZXY", ypr).as_quat(scalar_first=True)
    tilt = Rotation.from_rotvec([np.radians(1.0), 0.0, 0.0])  # 1 deg about world x
    q_est = (tilt * Rotation.from_quat(q_true, scalar_first=True)).as_quat(scalar_first=True)
    s = score(_est_from_quat(t, q_est), GroundTruth(t, q_true))
    lock = s.extra["gimbal_lock"]
    near = np.abs(ypr[:, 1]) > np.radians(80)
    assert lock["samples"] == int(near.sum()) > 0 and lock["margin_deg"] == 10.0
    assert lock["total_rmse_deg"] == pytest.approx(1.0, abs=1e-6)
    assert lock["euler_rmse_deg"]["yaw"] > 5.0  # the parametrisation, not the estimator
    # the Euler rows keep only the samples away from the lock: there 1 deg moves an angle by
    # at most 1 / cos(80 deg) = 5.8 deg
    assert max(s.max_abs_deg.values()) < 1.0 / np.cos(np.radians(80)) + 1e-9
    assert s.n_samples == n and s.total_rmse_deg == pytest.approx(1.0, abs=1e-6)


def test_per_axis_euler_estimate_on_multi_axis_motion_is_warned():
    from imusim.analysis.scoring.scoring import PerAxisEulerWarning

    t, ypr = _motion(n=3000)
    fast = ypr * 4.0  # pitch 1.6 rad at 0.7 rad/s and roll 2 rad at 0.5 rad/s: both > 20 deg/s
    truth = _truth(t, fast)
    est = AttitudeEstimate(t, pitch_rad=fast[:, 1], roll_rad=fast[:, 2])
    with pytest.warns(PerAxisEulerWarning, match="several axes at once"):
        s = score(est, truth)
    assert s.extra["multi_axis_motion"]["is_3d"]
    slow = score(AttitudeEstimate(t, pitch_rad=ypr[:, 1], roll_rad=ypr[:, 2]), _truth(t, ypr))
    assert "multi_axis_motion" not in slow.extra  # at most 16 deg/s per axis: no warning
    # an estimate with a quaternion is never warned about
    assert "multi_axis_motion" not in score(_est_from_quat(t, truth.q_world_sensor), truth).extra


def test_per_axis_euler_is_decided_by_the_registry():
    from imusim.analysis.scoring.scoring import is_per_axis_euler
    from imusim.estimators.registry import REGISTRY

    import imusim.estimators  # noqa: F401  (registers the built-ins)

    per_axis = {name for name, spec in REGISTRY.items() if is_per_axis_euler(spec)}
    assert {"kalman", "kalman_lab", "kalman2", "lowpass", "gyro", "tilt"} <= per_axis
    assert not per_axis & {"madgwick", "mahony", "mekf", "vqf6d", "vqf9d"}


def test_score_text_flags_the_euler_rows_near_gimbal_lock():
    from imusim.cli.score import format_score

    n = 1000
    t = np.arange(n) / FS
    ypr = np.column_stack([0 * t, np.radians(88) * np.ones(n), 0 * t])
    ypr[: n // 2, 1] = np.radians(30)  # half the samples away from the lock
    q_true = Rotation.from_euler("ZXY", ypr).as_quat(scalar_first=True)
    text = format_score(score(_est_from_quat(t, q_true), GroundTruth(t, q_true)).to_dict())
    assert "yaw*" in text and "pitch*" in text and "roll*" in text
    assert f"leave out {n // 2} samples with the true pitch within 10 deg of +-90" in text
    assert "quaternion inclination 0.000  heading 0.000  total 0.000" in text
