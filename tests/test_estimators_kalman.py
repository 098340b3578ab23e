"""1-D Kalman (vectorised) against a real filterpy KalmanFilter loop, the lab's code, the grid
kernel, and the 2-state (angle + bias) filter against filterpy."""

import numpy as np
import pytest
from helpers.estimators_synth import G_M_S2, load_razor, single_axis
from filterpy.kalman import KalmanFilter
from scipy.spatial.transform import Rotation

from imusim import estimators
from imusim.estimators.kalman import kalman1d_grid
from imusim.estimators.tilt import tilt_from_acc


def filterpy_1d(t, rate, z, gyro_var, acc_var, x0, P0):
    """The textbook loop: one filterpy KalmanFilter, predict with the gyro, update with z."""
    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.x = np.array([[x0]])
    kf.P = np.array([[P0]])
    kf.F = np.array([[1.0]])
    kf.H = np.array([[1.0]])
    kf.R = np.array([[acc_var]])
    out = np.empty(len(t))
    prev = t[0]
    for k in range(len(t)):
        dt = t[k] - prev
        prev = t[k]
        kf.predict(u=np.array([[rate[k]]]), B=np.array([[dt]]), Q=np.array([[gyro_var * dt]]))
        kf.update(np.array([[z[k]]]))
        out[k] = kf.x[0, 0]
    return out


def jittery_times(n, seed=0):
    dt = np.random.default_rng(seed).uniform(0.002, 0.018, n)
    dt[50:53] = 0.0  # duplicated timestamps
    dt[300] = 2.5  # a gap
    t = np.concatenate([[0.0], np.cumsum(dt[1:])])
    return t


def noisy_single_axis(t, axis, seed=0):
    rng = np.random.default_rng(seed)
    acc, gyro, ang = single_axis(t, axis)
    return acc + rng.normal(0, 0.3, acc.shape), gyro + 0.01 + rng.normal(0, 0.02, gyro.shape), ang


@pytest.mark.parametrize("gyro_var,acc_var", [(1e-4, 1e-2), (1e-2, 1e-3), (0.0, 0.5)])
def test_kalman_equals_filterpy_loop_synthetic(gyro_var, acc_var):
    t = jittery_times(1500)
    acc, gyro, _ = noisy_single_axis(t, "pitch")
    est = estimators.get("kalman").run(t, acc, gyro, gyro_var=gyro_var, acc_var=acc_var)
    pitch_z, roll_z = tilt_from_acc(acc)
    ref_p = filterpy_1d(t, gyro[:, 0], pitch_z, gyro_var, acc_var, pitch_z[0], acc_var)
    ref_r = filterpy_1d(t, gyro[:, 1], roll_z, gyro_var, acc_var, roll_z[0], acc_var)
    assert np.max(np.abs(est.pitch_rad - ref_p)) < 1e-9
    assert np.max(np.abs(est.roll_rad - ref_r)) < 1e-9


def test_kalman_equals_filterpy_loop_on_real_pitch_recording():
    s = load_razor("pitch55")
    est = estimators.get("kalman").run(
        s.t_s, s.acc_m_s2, s.gyro_rad_s, gyro_var=2e-4, acc_var=3e-3, x0=-0.5, P0=1.0
    )
    pitch_z, _ = tilt_from_acc(s.acc_m_s2)
    ref = filterpy_1d(s.t_s, s.gyro_rad_s[:, 0], pitch_z, 2e-4, 3e-3, -0.5, 1.0)
    assert np.max(np.abs(est.pitch_rad - ref)) < 1e-9


def lab_loop(t, gyro, acc_angle, gyroVar, accVar, estAngle, estVar):
    """The lab's code, line for line (imu_exercise_kalman.py, ts_prev = ts_now on the first line)."""
    out = []
    ts_now = t[0]
    for ts_recv, g, angle in zip(t, gyro, acc_angle):
        ts_prev, ts_now = ts_now, ts_recv
        T = ts_now - ts_prev
        predAngle = estAngle + g * T
        predVar = estVar + gyroVar * T
        K = predVar / (predVar + accVar)
        estAngle = predAngle + K * (angle - predAngle)
        estVar = predVar * (1 - K)
        out.append(estAngle)
    return np.array(out)


def test_kalman_lab_equals_the_labs_loop():
    t = jittery_times(1200, seed=3)
    acc, gyro, _ = noisy_single_axis(t, "roll", seed=3)
    est = estimators.get("kalman_lab").run(
        t, acc, gyro, gyro_var=0.02, acc_var=0.5, est_angle0=-np.pi / 4, est_var0=0.1
    )
    _, roll_z = tilt_from_acc(acc)
    ref = lab_loop(t, gyro[:, 1], roll_z, 0.02, 0.5, -np.pi / 4, 0.1)
    assert np.max(np.abs(est.roll_rad - ref)) < 1e-9


@pytest.mark.slow
def test_grid_full_and_stats_equal_single_pair_kalman():
    t = jittery_times(3000, seed=4)
    acc, gyro, ang = noisy_single_axis(t, "pitch", seed=4)
    pitch_z, _ = tilt_from_acc(acc)
    q = np.array([0.0, 1e-5, 1e-4, 1e-3, 1e-1])
    r = np.array([1e-3, 1e-2, 1e-1, 1.0, 1e-2])
    full = kalman1d_grid(t, gyro[:, 0], pitch_z, q, r)
    assert full.shape == (5, len(t))
    for g in range(5):
        single = estimators.get("kalman").run(t, acc, gyro, gyro_var=q[g], acc_var=r[g]).pitch_rad
        assert np.max(np.abs(full[g] - single)) < 1e-12
    mask = np.zeros(len(t), dtype=bool)
    mask[500:2500] = True
    truth = ang.copy()
    truth[~mask] = np.nan  # outside the mask the truth may be missing
    stats = kalman1d_grid(t, gyro[:, 0], pitch_z, q, r, truth_rad=truth, mask=mask)
    err = full[:, mask] - ang[mask]
    assert np.allclose(stats[:, 0], np.sqrt(np.mean(err**2, axis=1)), rtol=1e-12, atol=1e-15)
    assert np.allclose(stats[:, 1], np.max(np.abs(err), axis=1), rtol=1e-12, atol=1e-15)
    assert np.allclose(stats[:, 2], np.mean(err, axis=1), rtol=1e-10, atol=1e-14)


def test_grid_rejects_bad_shapes():
    t = np.arange(10) * 0.01
    with pytest.raises(ValueError, match="gyro_var and acc_var"):
        kalman1d_grid(t, np.zeros(10), np.zeros(10), [1e-4, 1e-3], [1e-2])
    with pytest.raises(ValueError, match="acc_angle_rad"):
        kalman1d_grid(t, np.zeros(10), np.zeros(9), [1e-4], [1e-2])


def test_kalman_converges_from_a_wrong_start_on_exact_data():
    t = np.arange(3000) * 0.01
    acc, gyro, ang = single_axis(t, "roll", amp_rad=0.6)
    est = estimators.get("kalman").run(t, acc, gyro, gyro_var=1e-4, acc_var=1e-2, x0=0.8, P0=1e-2)
    assert abs(est.roll_rad[0] - ang[0]) > 0.1
    # exact data: the remaining error is the rectangle rule's O(dt) term, damped by the update
    assert np.max(np.abs(est.roll_rad[1000:] - ang[1000:])) < 5e-3


def filterpy_2state(t, rate, z, gyro_var, bias_var, acc_var, P0_bias):
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.x = np.array([[z[0]], [0.0]])
    kf.P = np.diag([acc_var, P0_bias])
    kf.H = np.array([[1.0, 0.0]])
    kf.R = np.array([[acc_var]])
    out = np.empty((len(t), 2))
    prev = t[0]
    for k in range(len(t)):
        dt = t[k] - prev
        prev = t[k]
        kf.predict(
            u=np.array([[rate[k]]]),
            B=np.array([[dt], [0.0]]),
            F=np.array([[1.0, -dt], [0.0, 1.0]]),
            Q=np.diag([gyro_var * dt, bias_var * dt]),
        )
        kf.update(np.array([[z[k]]]))
        out[k] = kf.x[:, 0]
    return out


def test_kalman2_equals_filterpy_and_finds_the_bias():
    t = jittery_times(4000, seed=5)
    acc, gyro, _ = noisy_single_axis(t, "pitch", seed=5)  # gyro bias 0.01 rad/s on every axis
    est = estimators.get("kalman2").run(
        t, acc, gyro, gyro_var=1e-4, bias_var=1e-7, acc_var=1e-2, P0_bias=1e-3
    )
    pitch_z, _ = tilt_from_acc(acc)
    ref = filterpy_2state(t, gyro[:, 0], pitch_z, 1e-4, 1e-7, 1e-2, 1e-3)
    assert np.max(np.abs(est.pitch_rad - ref[:, 0])) < 1e-9
    assert np.max(np.abs(est.info["gyro_bias_rad_s"][:, 0] - ref[:, 1])) < 1e-9
    assert est.info["gyro_bias_rad_s"][-1, 0] == pytest.approx(0.01, abs=0.003)


def test_kalman2_converges_on_exact_biased_data():
    t = np.arange(6000) * 0.01
    acc, gyro, ang = single_axis(t, "pitch", amp_rad=0.5)
    acc[0] = Rotation.from_euler("X", 0.9).inv().apply([0, 0, G_M_S2])  # a wrong first sample
    est = estimators.get("kalman2").run(t, acc, gyro + 0.02, bias_var=1e-6)
    assert np.max(np.abs(est.pitch_rad[3000:] - ang[3000:])) < 5e-3
    assert est.info["gyro_bias_rad_s"][-1, 0] == pytest.approx(0.02, abs=2e-3)
