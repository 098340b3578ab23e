"""Quaternion filters: Madgwick and Mahony against ahrs 0.4.0, the MEKF against a filterpy-driven
reference, convergence on exact synthetic data, and inclination RMSE on the BROAD trials.

Frames of ahrs 0.4.0, worked out from its source: in the IMU (6D) form both ``Madgwick.updateIMU``
and ``Mahony.updateIMU`` compare the normalised accelerometer with ``R(q)^T [0, 0, 1]``, i.e. q is
sensor-to-world with world z up, as ours. Their names for the world (Madgwick "NED", north on x;
Mahony "east on x") only matter for the magnetometer (MARG) forms. What differs in 6D is the
starting heading: ahrs starts from ``acc2q(acc[0])`` = ``Ry(ey) Rx(ex)`` (x-then-y Euler of the
tilt), we start from ``Rz(0) Rx(pitch) Ry(roll)`` (Z-X-Y, yaw 0). Both tilt the same way, so the
two starts differ by a rotation about world z, ``q_z = q_ours[0] * conj(q_ahrs[0])``. Both update
laws are invariant under a constant world-z rotation on the left (the correction depends on
R^T e_z only, the gyro term is a right product), so ``q_ours[k] = q_z * q_ahrs[k]`` for every k:
that is the exact conversion applied below (and q_z is checked to be a pure z rotation).
ahrs uses its fixed ``Dt`` unless ``dt`` is passed: we pass each step's ``t[k] - t[k-1]``.
"""

import numpy as np
import pytest
from helpers.estimators_synth import G_M_S2, inclination_error_rad, load_razor, trajectory
from filterpy.kalman import KalmanFilter
from scipy.spatial.transform import Rotation

from imusim import estimators

ahrs_filters = pytest.importorskip("ahrs.filters", reason="ahrs (test dependency) not installed")
from ahrs.common.orientation import acc2q  # noqa: E402

QUAT_FILTERS = ("madgwick", "mahony", "mekf")


def run_ahrs(filt, t, acc, gyro):
    q = np.zeros((len(t), 4))
    q[0] = acc2q(acc[0].copy())
    for k in range(1, len(t)):
        q[k] = filt.updateIMU(q[k - 1].copy(), gyro[k], acc[k], dt=t[k] - t[k - 1])
    return q


def ahrs_in_our_frame(q_ours, q_ahrs):
    """Apply the constant world-z rotation between the two starting attitudes (module docstring)."""
    q_z = (
        Rotation.from_quat(q_ours[0], scalar_first=True)
        * Rotation.from_quat(q_ahrs[0], scalar_first=True).inv()
    )
    axis = q_z.as_rotvec()
    assert np.allclose(axis[:2], 0.0, atol=1e-12), "starts must differ by a rotation about world z only"
    q = (q_z * Rotation.from_quat(q_ahrs, scalar_first=True)).as_quat(scalar_first=True)
    return q * np.sign(np.sum(q * q_ours, axis=1))[:, None]


@pytest.mark.parametrize("recording", ["pitch55", "roll65"])
@pytest.mark.parametrize("beta", [0.033, 0.12])
def test_madgwick_equals_ahrs_on_real_recordings(recording, beta):
    s = load_razor(recording)
    ours = estimators.get("madgwick").run(s.t_s, s.acc_m_s2, s.gyro_rad_s, beta=beta).q_world_sensor
    ref = run_ahrs(ahrs_filters.Madgwick(gain=beta), s.t_s, s.acc_m_s2, s.gyro_rad_s)
    assert np.max(np.abs(ours - ahrs_in_our_frame(ours, ref))) < 1e-6


@pytest.mark.parametrize("recording", ["pitch55", "roll65"])
@pytest.mark.parametrize("k_p,k_i", [(1.0, 0.3), (0.74, 0.0012)])
def test_mahony_equals_ahrs_on_real_recordings(recording, k_p, k_i):
    s = load_razor(recording)
    est = estimators.get("mahony").run(s.t_s, s.acc_m_s2, s.gyro_rad_s, k_p=k_p, k_i=k_i)
    filt = ahrs_filters.Mahony(k_P=k_p, k_I=k_i)
    ref = run_ahrs(filt, s.t_s, s.acc_m_s2, s.gyro_rad_s)
    assert np.max(np.abs(est.q_world_sensor - ahrs_in_our_frame(est.q_world_sensor, ref))) < 1e-6
    assert np.allclose(est.info["gyro_bias_rad_s"][-1], filt.b, atol=1e-9)  # bias is sensor-frame


def mekf_reference(
    t,
    acc,
    gyro,
    gyro_var,
    bias_var,
    acc_var,
    P0_att,
    P0_bias,
    acc_guard_tol=0.0,
    acc_guard_max=100.0,
    acc_guard_tau_s=1.0,
    acc_guard_ref_tau_s=10.0,
):
    """The same MEKF driven through filterpy's KalmanFilter (error state x = [dtheta, db]), with
    the nominal quaternion in scipy's Rotation; R = acc_var min(1 + LP(d^2) / tol^2, max) I per
    sample, d = (|acc| - g) / g, g = LP(|acc|) (the guard). Slow (Python per sample), for checking
    only."""
    d2 = 0.0
    g = np.linalg.norm(acc[0])
    kf = KalmanFilter(dim_x=6, dim_z=3)
    kf.P = np.diag([P0_att] * 3 + [P0_bias] * 3)
    kf.R = acc_var * np.eye(3)
    pitch, roll = estimators.tilt.tilt_from_acc(acc[0])
    rot = Rotation.from_euler("ZXY", [0.0, pitch, roll])
    b = np.zeros(3)
    out = np.empty((len(t), 4))
    prev = t[0]
    for k in range(len(t)):
        dt = t[k] - prev
        prev = t[k]
        step = Rotation.from_rotvec((gyro[k] - b) * dt)
        rot = rot * step
        kf.F = np.block([[step.as_matrix().T, -dt * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
        kf.Q = np.diag([gyro_var * dt] * 3 + [bias_var * dt] * 3)
        kf.x = np.zeros((6, 1))
        kf.predict()
        v = rot.inv().apply([0.0, 0.0, 1.0])
        vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        kf.H = np.hstack([vx, np.zeros((3, 3))])
        if acc_guard_tol > 0:
            g += (1.0 - np.exp(-dt / acc_guard_ref_tau_s)) * (np.linalg.norm(acc[k]) - g)
            d = (np.linalg.norm(acc[k]) - g) / g
            d2 += (1.0 - np.exp(-dt / acc_guard_tau_s)) * (d * d - d2)
            kf.R = acc_var * min(1.0 + d2 / acc_guard_tol**2, acc_guard_max) * np.eye(3)
        kf.update((acc[k] / np.linalg.norm(acc[k]) - v).reshape(3, 1))  # y = z - h, as x = 0
        dx = kf.x[:, 0]
        rot = rot * Rotation.from_rotvec(dx[:3])
        b = b + dx[3:]
        h = 0.5 * dx[:3]
        G = np.eye(6)
        G[:3, :3] -= np.array([[0, -h[2], h[1]], [h[2], 0, -h[0]], [-h[1], h[0], 0]])
        kf.P = G @ kf.P @ G.T
        out[k] = rot.as_quat(scalar_first=True)
    return out


def test_mekf_equals_filterpy_driven_reference():
    s = load_razor("roll65")
    n = 600
    t, acc, gyro = s.t_s[:n], s.acc_m_s2[:n], s.gyro_rad_s[:n]
    kw = dict(gyro_var=1e-4, bias_var=1e-6, acc_var=1e-2, P0_att=1e-2, P0_bias=1e-4, acc_guard_tol=0.01)
    ours = estimators.get("mekf").run(t, acc, gyro, **kw).q_world_sensor
    ref = mekf_reference(t, acc, gyro, **kw)
    ref *= np.sign(np.sum(ref * ours, axis=1))[:, None]
    assert np.max(np.abs(ours - ref)) < 1e-9


def one_step_bound_rad(gyro, dt):
    """Madgwick and Mahony (as their papers' and ahrs's code) correct q[k-1] toward a[k], one
    sample apart: on exact data their estimate leads the truth by up to one step's rotation."""
    return float(np.max(np.linalg.norm(gyro, axis=1)) * dt)


@pytest.mark.parametrize("name", QUAT_FILTERS)
def test_quaternion_filters_converge_on_exact_data(name):
    dt = 0.01
    t = np.arange(6000) * dt
    acc, _, q_true, _ = trajectory(t)
    _, gyro, _, _ = trajectory(t - dt / 2)  # mid-step rate: integration over (t[k-1], t[k]] exact to O(dt^3)
    tol = {
        "madgwick": 1.1 * one_step_bound_rad(gyro, dt),
        "mahony": 1.1 * one_step_bound_rad(gyro, dt),
        "mekf": np.radians(0.03),
    }[name]
    wrong_start = (
        Rotation.from_quat(q_true[0], scalar_first=True) * Rotation.from_euler("XY", [0.25, -0.2])
    ).as_quat(scalar_first=True)
    assert inclination_error_rad(wrong_start[None], q_true[:1])[0] > np.radians(14)
    est = estimators.get(name).run(t, acc, gyro, q0=wrong_start)
    assert np.max(inclination_error_rad(est.q_world_sensor, q_true)[3000:]) < tol
    start = estimators.get(name).run(t, acc, gyro)
    assert np.max(inclination_error_rad(start.q_world_sensor, q_true)) < tol


def test_pure_gyro_integration_is_exact():
    """beta = 0, k_p = k_i = 0: the filters integrate the gyro alone, heading included."""
    dt = 0.01
    t = np.arange(3000) * dt
    acc, _, q_true, _ = trajectory(t)
    _, gyro, _, _ = trajectory(t - dt / 2)
    for name, kw in (("madgwick", {"beta": 0.0}), ("mahony", {"k_p": 0.0, "k_i": 0.0})):
        q = estimators.get(name).run(t, acc, gyro, q0=q_true[0], **kw).q_world_sensor
        err = Rotation.from_quat(q, scalar_first=True) * Rotation.from_quat(q_true, scalar_first=True).inv()
        assert np.max(err.magnitude()) < 1e-5, name


def test_quaternion_filters_mahony_and_mekf_find_a_gyro_bias():
    t = np.arange(6000) * 0.01
    acc, gyro, q_true, _ = trajectory(t)
    bias = np.array([0.02, -0.015, 0.0])
    # Mahony's fixed gains leave about 0.3 deg while the bias component along gravity changes with
    # the attitude (it is unobservable at any instant); the MEKF's gains adapt and do better.
    for name, kw, tol_deg in (("mahony", {"k_p": 1.0, "k_i": 0.3}, 0.5), ("mekf", {"bias_var": 1e-6}, 0.2)):
        est = estimators.get(name).run(t, acc, gyro + bias, **kw)
        assert np.allclose(est.info["gyro_bias_rad_s"][-1, :2], bias[:2], atol=2e-3), name
        assert np.max(inclination_error_rad(est.q_world_sensor, q_true)[3000:]) < np.radians(tol_deg), name


def test_pitch_90_and_static_level():
    t = np.arange(500) * 0.01
    acc = np.tile([0.0, G_M_S2, 0.0], (500, 1))  # nose straight up: pitch +90 deg
    for name in QUAT_FILTERS:
        est = estimators.get(name).run(t, acc, np.zeros((500, 3)))
        up = Rotation.from_quat(est.q_world_sensor, scalar_first=True).apply([0.0, 1.0, 0.0])
        assert np.allclose(up[:, 2], 1.0, atol=1e-9), name


# ---------------------------------------------------------------------------- BROAD


def broad_trials():
    from imusim.core.paths import broad_data_dir

    d = broad_data_dir()
    files = sorted(d.glob("*.mat")) if d.is_dir() else []
    if not files:
        pytest.skip(f"BROAD trials not found in {d} (set IMU_TESTBENCH_DATA)")
    return files


def load_trial(path):
    import scipy.io

    m = scipy.io.loadmat(path)
    rate = float(np.squeeze(m["sampling_rate"]))
    acc = np.ascontiguousarray(m["imu_acc"], dtype=float)
    gyro = np.ascontiguousarray(m["imu_gyr"], dtype=float)
    return np.arange(len(acc)) / rate, acc, gyro, m["opt_quat"].astype(float), m["movement"][:, 0] == 1, rate


def inclination_rmse_deg(q_est, q_true, movement):
    e = inclination_error_rad(q_est, q_true)[movement]
    return float(np.degrees(np.sqrt(np.nanmean(e**2))))


@pytest.mark.slow
def test_madgwick_matches_ahrs_inclination_rmse_on_broad():
    t, acc, gyro, q_true, movement, rate = load_trial(broad_trials()[0])
    ours = estimators.get("madgwick").run(t, acc, gyro, beta=0.12).q_world_sensor
    ref = ahrs_filters.Madgwick(gyr=gyro, acc=acc, frequency=rate, gain=0.12).Q
    assert inclination_rmse_deg(ours, q_true, movement) == pytest.approx(
        inclination_rmse_deg(ref, q_true, movement), abs=0.3
    )


def test_quaternion_filters_beat_broads_published_means():
    """Mean inclination RMSE over the trials present, below the BROAD paper's means over all 39
    trials (Madgwick beta = 0.12: 2.71 deg; Mahony 0.74 / 0.0012: 3.70 deg). A loose bound: the
    trials kept here are 3 undisturbed and 1 disturbed one."""
    rmse = {"madgwick": [], "mahony": [], "mekf": []}
    params = {"madgwick": {"beta": 0.12}, "mahony": {"k_p": 0.74, "k_i": 0.0012}, "mekf": {"acc_var": 0.1}}
    for path in broad_trials():
        t, acc, gyro, q_true, movement, _ = load_trial(path)
        for name, kw in params.items():
            q = estimators.get(name).run(t, acc, gyro, **kw).q_world_sensor
            rmse[name].append(inclination_rmse_deg(q, q_true, movement))
    assert np.mean(rmse["madgwick"]) < 2.71
    assert np.mean(rmse["mahony"]) < 3.70
    assert np.mean(rmse["mekf"]) < 2.71
