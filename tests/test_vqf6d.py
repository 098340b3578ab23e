"""The VQF-style 6-axis estimator: synthetic checks of each part of its design, and its accuracy on
the BROAD trials (skipped when the trials are absent)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imusim import estimators
from imusim.analysis.scoring import broad
from imusim.formats.broad import read_trial
from imusim.analysis.scoring.scoring import broad_rmse_deg, quat_errors_rad

FS = 200.0
G = 9.81

# On the four trials in shared/data/broad, ours and vqf 2.1.2's VQF 6D both give 0.429, 1.023,
# 0.299, 0.607 deg (mean 0.590): the tests compare with vqf run in the test, not with these numbers.


def _rotating_run(duration_s=90.0, bias=(0.0, 0.0, 0.0), lin_acc_world=None, seed=0, noise=True):
    """Sensor turning about all axes; gyro = true rate + bias (+ noise), acc = R^T (g + a_lin)."""
    n = int(duration_s * FS)
    t = np.arange(n) / FS
    w = np.column_stack(
        [0.9 * np.sin(0.31 * t), 0.7 * np.cos(0.23 * t + 0.4), 0.6 * np.sin(0.53 * t + 1.0)]
    )  # rad/s, sensor frame
    rot = [Rotation.identity()]
    for k in range(1, n):  # exact for the piecewise-constant rate used by the filter
        rot.append(rot[-1] * Rotation.from_rotvec(w[k] / FS))
    r = Rotation.concatenate(rot)
    f_world = np.tile([0.0, 0.0, G], (n, 1))
    if lin_acc_world is not None:
        f_world = f_world + lin_acc_world(t)
    acc = r.inv().apply(f_world)
    gyr = w + np.asarray(bias)
    if noise:
        rng = np.random.default_rng(seed)
        acc = acc + rng.normal(0, 0.02, acc.shape)
        gyr = gyr + rng.normal(0, 0.002, gyr.shape)
    return t, acc, gyr, r.as_quat(scalar_first=True)


def _run(t, acc, gyr, **p):
    return estimators.get("vqf6d").run(t, acc, gyr, **p)


def test_registered_with_units_and_defaults():
    spec = estimators.get("vqf6d")
    d = spec.defaults()
    assert d["tau_acc_s"] == 3.0 and d["latency_s"] == 0.0
    assert d["bias_sigma_motion_deg_s"] == 0.1 and d["rest_th_acc_m_s2"] == 0.5
    assert all(p.unit for p in spec.params)
    assert "quaternion" in spec.outputs


def test_still_sensor_is_levelled_and_exact():
    n = 2000
    t = np.arange(n) / FS
    tilt = Rotation.from_euler("ZXY", [0.0, 0.3, -0.2])
    acc = np.tile(tilt.inv().apply([0.0, 0.0, G]), (n, 1))
    est = _run(t, acc, np.zeros((n, 3)))
    inc = np.degrees(
        quat_errors_rad(est.q_world_sensor, np.tile(tilt.as_quat(scalar_first=True), (n, 1)))["inclination"]
    )
    assert inc.max() < 1e-5
    assert np.allclose(est.pitch_rad, 0.3, atol=1e-9) and np.allclose(est.roll_rad, -0.2, atol=1e-9)
    assert np.abs(est.info["gyro_bias_rad_s"]).max() < 1e-12


def test_rest_bias_estimate_converges():
    n = int(30 * FS)
    t = np.arange(n) / FS
    rng = np.random.default_rng(1)
    bias = np.radians([0.5, -0.3, 0.8])  # deg/s -> rad/s
    gyr = bias + rng.normal(0, 0.003, (n, 3))
    acc = np.array([0.0, 0.0, G]) + rng.normal(0, 0.02, (n, 3))
    est = _run(t, acc, gyr)
    assert est.info["rest"][int(5 * FS) :].all()
    err = np.degrees(est.info["gyro_bias_rad_s"][-1] - bias)
    assert np.abs(err).max() < 0.01  # deg/s
    no_bias = _run(t, acc, gyr, rest_bias=False, motion_bias=False)
    assert np.abs(no_bias.info["gyro_bias_rad_s"]).max() == 0.0


def test_motion_bias_estimate_converges_and_removes_drift():
    bias = np.radians([0.6, -0.5, 0.4])
    t, acc, gyr, q_true = _rotating_run(bias=bias)
    est = _run(t, acc, gyr, rest_bias=False)
    # in motion the bias is learned slowly by design (steady-state sigma 0.1 deg/s): from 0.6 deg/s
    # to below 0.2 deg/s on every axis in 90 s (all three axes are observable while turning)
    b_err = np.degrees(est.info["gyro_bias_rad_s"] - bias)
    assert np.abs(b_err[-int(10 * FS) :]).max() < 0.2
    assert np.all(np.abs(b_err[-1]) < 0.35 * np.degrees(np.abs(bias)))
    # without bias estimation the inclination error stays at about bias * tau_acc (1.6 deg here);
    # with it the error shrinks as the bias is learned (measured 0.49 deg over 60-90 s)
    late = t > 60
    inc = broad_rmse_deg(est.q_world_sensor[late], q_true[late])["inclination_rmse_deg"]
    off = _run(t, acc, gyr, rest_bias=False, motion_bias=False)
    inc_off = broad_rmse_deg(off.q_world_sensor[late], q_true[late])["inclination_rmse_deg"]
    assert inc < 0.6 and inc < inc_off / 2.5


def test_linear_acceleration_is_averaged_out_in_the_inertial_frame():
    """Translation (2 m/s^2 horizontal shaking at 0.5 Hz) barely tilts the estimate, because the
    accelerometer is low-passed in the almost-inertial frame; a short tau trusts it too much."""

    def shake(t):
        return np.column_stack(
            [2.0 * np.sin(2 * np.pi * 0.5 * t), 1.5 * np.cos(2 * np.pi * 0.4 * t), np.zeros_like(t)]
        )

    t, acc, gyr, q_true = _rotating_run(duration_s=40, lin_acc_world=shake)
    raw_tilt_deg = np.degrees(np.arctan(2.0 / G))
    inc = broad_rmse_deg(_run(t, acc, gyr).q_world_sensor, q_true, t > 10)["inclination_rmse_deg"]
    inc_short = broad_rmse_deg(_run(t, acc, gyr, tau_acc_s=0.3).q_world_sensor, q_true, t > 10)[
        "inclination_rmse_deg"
    ]
    assert inc < 0.15 * raw_tilt_deg
    assert inc < inc_short / 3


def test_latency_predicts_ahead():
    t, acc, gyr, q_true = _rotating_run(duration_s=20, noise=False)
    lat = 5.0 / FS
    est = _run(t, acc, gyr, latency_s=lat)
    ref = _run(t, acc, gyr)
    # the output predicted 5 samples ahead matches the plain output 5 samples later
    err = np.degrees(quat_errors_rad(est.q_world_sensor[:-5], ref.q_world_sensor[5:])["total"])
    assert np.median(err) < 0.02


def test_bad_parameters_name_themselves():
    t = np.arange(10) / FS
    acc = np.tile([0.0, 0.0, G], (10, 1))
    for name, value in (
        ("tau_acc_s", 0.0),
        ("bias_clip_deg_s", -1.0),
        ("rest_min_t_s", -1.0),
        ("bias_vertical_forgetting", 2.0),
        ("latency_s", float("nan")),
        ("tau_acc_s", 1e-4),
    ):
        with pytest.raises(ValueError, match=name):
            _run(t, acc, np.zeros((10, 3)), **{name: value})
    with pytest.raises(ValueError, match="acc_m_s2"):
        _run(t, acc[:5], np.zeros((10, 3)))
    est = _run(t[:0], acc[:0], np.zeros((0, 3)))
    assert est.q_world_sensor.shape == (0, 4)


def test_broad_mean_inclination(broad_dir):
    """Issue 9's goal: mean inclination RMSE <= 1.0 deg with one common (default) parameter set,
    and every trial equal to the reference implementation (vqf's VQF 6D, same metric) to 0.02 deg.
    The reference is computed here, never typed in from an earlier run."""
    vqf = pytest.importorskip("vqf", reason="vqf (bench extra) is not installed")
    files = sorted(broad_dir.glob("*.mat"))
    names = {f.stem for f in files}
    expected = {
        "02_undisturbed_slow_rotation_B",
        "07_undisturbed_fast_rotation_B",
        "10_undisturbed_slow_translation_A",
        "24_disturbed_tapping_A",
    }
    spec = estimators.get("vqf6d")
    ours, ref = [], []
    for f in files:
        s, tr = read_trial(f)
        ours.append(broad.score_trial(spec, s, tr).inclination_rmse_deg)
        # the reference with our defaults' bias clip and rest threshold (6 deg/s, see vqf6d)
        ref_filter = vqf.VQF(
            1.0 / s.meta["rate_hz"],
            biasClip=spec.defaults()["bias_clip_deg_s"],
            restThGyr=spec.defaults()["rest_th_gyr_deg_s"],
        )
        out = ref_filter.updateBatch(np.ascontiguousarray(s.gyro_rad_s), np.ascontiguousarray(s.acc_m_s2))
        ref.append(broad_rmse_deg(out["quat6D"], tr.q_world_sensor, tr.valid)["inclination_rmse_deg"])
    np.testing.assert_allclose(ours, ref, atol=0.02, err_msg=f"ours {ours} vs vqf {ref}")
    if names == expected:  # the goal is stated for the four trials given
        assert float(np.mean(ours)) <= 1.0, ours
