"""The lab's methods: accelerometer tilt, Butterworth low-pass, gyro integration, complementary.

Real-recording values are the plateaus measured on the SDU course files (docs/conventions.md, "The real recordings");
synthetic checks build exact specific force and body rate from known rotations.
"""

import numpy as np
import pytest
from helpers.estimators_synth import G_M_S2, body_rate_zxy, load_razor, single_axis, trajectory
from scipy import signal
from scipy.spatial.transform import Rotation

from imusim import estimators
from imusim.estimators.gyro import integrate_rate
from imusim.estimators.lowpass import butter_sos
from imusim.estimators.tilt import tilt_from_acc

LAB_ESTIMATORS = ("tilt", "lowpass", "gyro", "complementary")


def plateau_deg(stream, angle_rad, start_s, end_s):
    t_rel = stream.t_s - stream.t_s[0]
    m = (t_rel >= start_s) & (t_rel <= end_s)
    return float(np.degrees(angle_rad[m].mean()))


# ---------------------------------------------------------------------------- registry, inputs


def test_registry_lists_every_estimator_with_documented_params():
    for name in (
        "tilt",
        "lowpass",
        "gyro",
        "kalman",
        "kalman_lab",
        "kalman2",
        "complementary",
        "madgwick",
        "mahony",
        "mekf",
    ):
        spec = estimators.get(name)
        assert spec.summary
        for p in spec.params:
            assert p.unit and p.description, (name, p.name)
        assert spec.func.__doc__ and "Yields" in spec.func.__doc__  # the block form's docstring


@pytest.mark.parametrize(
    "name",
    [
        "tilt",
        "lowpass",
        "gyro",
        "kalman",
        "kalman_lab",
        "kalman2",
        "complementary",
        "madgwick",
        "mahony",
        "mekf",
    ],
)
def test_nan_input_rejected_with_sample_index(name):
    t = np.arange(50) * 0.01
    acc, gyro, _, _ = trajectory(t)
    gyro[17, 1] = np.nan
    with pytest.raises(ValueError, match="sample 17"):
        estimators.get(name).run(t, acc, gyro)


@pytest.mark.parametrize(
    "name",
    [
        "tilt",
        "lowpass",
        "gyro",
        "kalman",
        "kalman_lab",
        "kalman2",
        "complementary",
        "madgwick",
        "mahony",
        "mekf",
    ],
)
def test_finite_output_on_hostile_timing_and_samples(name):
    """dt = 0 (first sample, duplicated stamps), a 5 s gap, saturated samples, pitch +-90 deg, free fall."""
    t = np.arange(400) * 0.01
    t[100:103] = t[100]  # duplicated timestamps
    t[200:] += 5.0  # a gap of seconds
    ypr = np.zeros((400, 3))
    ypr[:, 1] = np.linspace(-np.pi / 2, np.pi / 2, 400)  # through +-90 deg pitch exactly at the ends
    ypr[:, 2] = 0.3
    acc = Rotation.from_euler("ZXY", ypr).inv().apply([0, 0, G_M_S2])
    gyro = body_rate_zxy(ypr, np.gradient(ypr, axis=0) / 0.01)
    acc[300:305] = 156.8  # saturated at 16 g
    gyro[300:305] = 34.9  # saturated at 2000 deg/s
    acc[350] = 0.0  # free fall
    est = estimators.get(name).run(t, acc, gyro)
    for arr in (est.pitch_rad, est.roll_rad, est.yaw_rad, est.q_world_sensor):
        if arr is not None:
            assert np.all(np.isfinite(arr))
    if est.q_world_sensor is not None:
        assert np.allclose(np.linalg.norm(est.q_world_sensor, axis=1), 1.0)


def test_bad_parameters_name_the_parameter():
    t = np.arange(100) * 0.01
    acc, gyro, _, _ = trajectory(t)
    with pytest.raises(ValueError, match="cutoff_hz"):
        estimators.get("lowpass").run(t, acc, gyro, cutoff_hz=80.0)
    with pytest.raises(ValueError, match="mode"):
        estimators.get("lowpass").run(t, acc, gyro, mode="acausal")
    with pytest.raises(ValueError, match="bias_segment_s"):
        estimators.get("gyro").run(t, acc, gyro, bias="segment")
    with pytest.raises(ValueError, match="bias_rad_s"):
        estimators.get("gyro").run(t, acc, gyro, bias="constant", bias_rad_s=[1, 2])
    with pytest.raises(ValueError, match="alpha"):
        estimators.get("complementary").run(t, acc, gyro, alpha=1.5)
    with pytest.raises(ValueError, match="acc_var"):
        estimators.get("kalman").run(t, acc, gyro, acc_var=0.0)
    with pytest.raises(ValueError, match="beta"):
        estimators.get("madgwick").run(t, acc, gyro, beta=-1)
    # regression: non-numeric values (as `-p x0=` gives) used to raise numpy's bare
    # "could not convert string to float" without the parameter's name
    with pytest.raises(ValueError, match="x0"):
        estimators.get("kalman").run(t, acc, gyro, x0="")
    with pytest.raises(ValueError, match="est_angle0"):
        estimators.get("kalman_lab").run(t, acc, gyro, est_angle0="a")
    with pytest.raises(ValueError, match="bias_segment_s"):
        estimators.get("gyro").run(t, acc, gyro, bias="segment", bias_segment_s="0:1")
    with pytest.raises(ValueError, match="q0"):
        estimators.get("mahony").run(t, acc, gyro, q0="a,b")
    with pytest.raises(ValueError, match="latency_s"):
        estimators.get("vqf6d").run(t, acc, gyro, latency_s="soon")


# ---------------------------------------------------------------------------- tilt


def test_tilt_equals_truth_on_exact_specific_force():
    t = np.arange(3000) * 0.01
    acc, _, _, ypr = trajectory(t, amp_rad=(3.0, 1.4, 3.0))  # any yaw, pitch up to 80 deg, roll up to 172
    est = estimators.get("tilt").run(t, acc, np.zeros_like(acc))
    assert np.max(np.abs(est.pitch_rad - ypr[:, 1])) < 1e-6
    assert np.max(np.abs(est.roll_rad - ypr[:, 2])) < 1e-6


def test_synthetic_body_rate_matches_rotation_derivative():
    t = np.linspace(0, 20, 2001)
    _, gyro, q, _ = trajectory(t)
    rot = Rotation.from_quat(q, scalar_first=True)
    h = t[1] - t[0]
    fd = (rot[:-2].inv() * rot[2:]).as_rotvec() / (2 * h)  # R^T dR/dt ~ [omega]x, central difference
    assert np.max(np.abs(fd - gyro[1:-1])) < 1e-3 * np.max(np.abs(gyro))


def test_real_pitch_plateau():
    s = load_razor("pitch55")
    est = estimators.get("tilt").run(s.t_s, s.acc_m_s2, s.gyro_rad_s)
    assert plateau_deg(s, est.pitch_rad, 5.2, 7.2) == pytest.approx(-55.85, abs=0.3)


def test_real_roll_plateaus():
    s = load_razor("roll65")
    est = estimators.get("tilt").run(s.t_s, s.acc_m_s2, s.gyro_rad_s)
    assert plateau_deg(s, est.roll_rad, 3.9, 4.45) == pytest.approx(-64.9, abs=0.5)
    assert plateau_deg(s, est.roll_rad, 12.0, 12.7) == pytest.approx(62.8, abs=0.5)


# ---------------------------------------------------------------------------- low-pass


def test_lowpass_zero_phase_keeps_a_slow_tilt_and_causal_delay_matches_report():
    t = np.arange(6000) * 0.01
    acc, gyro, ang = single_axis(t, "pitch", amp_rad=0.5, freq_hz=0.05)
    zp = estimators.get("lowpass").run(t, acc, gyro, order=2, cutoff_hz=5.0, mode="zero_phase")
    assert zp.info["delay_s"] == 0.0
    assert np.max(np.abs(zp.pitch_rad[200:-200] - ang[200:-200])) < 1e-4
    c = estimators.get("lowpass").run(t, acc, gyro, order=2, cutoff_hz=2.0, mode="causal")
    d = c.info["delay_s"]
    # Butterworth order 2: group delay at DC = sqrt(2) / (2 pi f_c) for the analog prototype
    assert d == pytest.approx(np.sqrt(2) / (2 * np.pi * 2.0), rel=0.05)
    # the causal output is the truth delayed by d (slow signal): compare with the shifted truth
    shifted = 0.5 * np.sin(2 * np.pi * 0.05 * (t - d))
    assert np.max(np.abs(c.pitch_rad[300:] - shifted[300:])) < 2e-4


def test_lab_normalisation_puts_the_cutoff_4x_too_low():
    rate = 100.0
    sos_lab, wn_lab = butter_sos(2, 8.0, rate, lab_normalisation=True)
    sos_ok, wn_ok = butter_sos(2, 8.0, rate)
    assert wn_ok / wn_lab == pytest.approx(4.0)
    for sos, f_c in ((sos_ok, 8.0), (sos_lab, 2.0)):  # -3 dB where each really is
        _, h = signal.sosfreqz(sos, worN=[f_c], fs=rate)
        assert abs(h[0]) == pytest.approx(1 / np.sqrt(2), rel=1e-6)
    t = np.arange(1000) / rate
    acc, gyro, _ = single_axis(t, "roll")
    est = estimators.get("lowpass").run(t, acc, gyro, cutoff_hz=8.0, lab_normalisation=True)
    assert est.info["effective_cutoff_hz"] == pytest.approx(2.0)


# ---------------------------------------------------------------------------- gyro integration


def test_gyro_rules_on_a_single_axis_rotation():
    t = np.arange(2000) * 0.01
    acc, gyro, ang = single_axis(t, "pitch", amp_rad=0.7, freq_hz=0.2)
    rel = ang - ang[0]
    err = {}
    for rule in ("rectangle", "trapezoid"):
        est = estimators.get("gyro").run(t, acc, gyro, rule=rule)
        err[rule] = np.max(np.abs(est.pitch_rad - rel))
    # rectangle (backward sum): error O(dt) ~ amp * w * dt; trapezoid O(dt^2)
    assert err["rectangle"] < 1.05 * 0.7 * 2 * np.pi * 0.2 * 0.01
    assert err["trapezoid"] < 1e-4 and err["trapezoid"] < err["rectangle"] / 10


def test_gyro_bias_modes_remove_a_known_bias():
    t = np.arange(3000) * 0.01
    acc, gyro, ang = single_axis(t, "roll", amp_rad=0.4, freq_hz=0.1)
    still = t > 20.0
    gyro[still] = 0.0
    acc[still] = acc[still][0]
    b_const = np.array([0.02, -0.01, 0.005])
    b_drift = np.array([1e-4, 2e-4, -3e-4])
    biased = gyro + b_const + np.outer(t, b_drift)
    est = estimators.get("gyro").run(
        t, acc, biased, bias="linear", bias_segment_s=[[20.5, 30.0]], rule="trapezoid"
    )
    assert np.allclose(est.info["bias"]["offset_rad_s"], b_const, atol=1e-9)
    assert np.allclose(est.info["bias"]["slope_rad_s2"], b_drift, atol=1e-11)
    unbiased = estimators.get("gyro").run(t, acc, gyro, rule="trapezoid")
    assert np.max(np.abs(est.roll_rad - unbiased.roll_rad)) < 1e-9
    est = estimators.get("gyro").run(t, acc, gyro + b_const, bias="segment", bias_segment_s=[21, 29])
    assert np.allclose(est.info["bias"]["bias_rad_s"], b_const, atol=1e-12)
    est = estimators.get("gyro").run(t, acc, gyro + b_const, bias="constant", bias_rad_s=b_const)
    base = estimators.get("gyro").run(t, acc, gyro)
    assert np.allclose(est.roll_rad, base.roll_rad, atol=1e-12)


def test_real_static_drift_without_bias_removal():
    s = load_razor("static")
    est = estimators.get("gyro").run(s.t_s, s.acc_m_s2, s.gyro_rad_s, rule="rectangle", bias="none")
    assert np.degrees(est.yaw_rad[-1]) == pytest.approx(2.670, abs=0.01)
    # the same as the course's loop: sum of gyro_z * (ts_now - ts_prev), ts_prev = ts_now on line 1
    course = 0.0
    ts_now = s.t_s[0]
    for ts, gz in zip(s.t_s, s.gyro_rad_s[:, 2]):
        ts_prev, ts_now = ts_now, ts
        course += gz * (ts_now - ts_prev)
    assert est.yaw_rad[-1] == pytest.approx(course, abs=1e-12)


def test_real_yaw_hold_with_static_bias_removed():
    static = load_razor("static")
    s = load_razor("yaw90")
    bias = static.gyro_rad_s.mean(axis=0)
    est = estimators.get("gyro").run(
        s.t_s, s.acc_m_s2, s.gyro_rad_s, rule="rectangle", bias="constant", bias_rad_s=bias
    )
    assert plateau_deg(s, est.yaw_rad, 6.6, 8.7) == pytest.approx(-90.31, abs=0.3)


def test_integrate_rate_trapezoid_is_exact_for_linear_rate():
    t = np.sort(np.random.default_rng(1).uniform(0, 10, 500))
    dt = np.diff(t, prepend=t[0])
    rate = 0.3 + 0.2 * t
    got = integrate_rate(rate, dt, "trapezoid")
    exact = 0.3 * (t - t[0]) + 0.1 * (t**2 - t[0] ** 2)
    assert np.allclose(got, exact, atol=1e-12)


# ---------------------------------------------------------------------------- complementary


@pytest.mark.parametrize("kw", [{"alpha": 0.98}, {"tau_s": 0.5}])
def test_complementary_converges_on_exact_data(kw):
    t = np.arange(3000) * 0.01
    acc, gyro, ang = single_axis(t, "pitch", amp_rad=0.6, freq_hz=0.1)
    est = estimators.get("complementary").run(t, acc, gyro, **kw)
    # rectangle-rule integration error only (O(dt) per step, damped by the accelerometer)
    assert np.max(np.abs(est.pitch_rad - ang)) < 0.6 * 2 * np.pi * 0.1 * 0.01
    # from a wrong start it converges to the truth within a few time constants
    acc2 = acc.copy()
    acc2[0] = Rotation.from_euler("X", 0.5).inv().apply([0, 0, G_M_S2])
    est = estimators.get("complementary").run(t, acc2, gyro, **kw)
    assert np.max(np.abs(est.pitch_rad[600:] - ang[600:])) < 5e-3


def test_complementary_lfilter_equals_direct_loop():
    t = np.cumsum(np.random.default_rng(2).uniform(0.005, 0.015, 800))
    acc, gyro, _ = single_axis(t, "roll")
    a = 0.95
    est = estimators.get("complementary").run(t, acc, gyro, alpha=a)
    _, roll_z = tilt_from_acc(acc)
    x, prev, ref = roll_z[0], t[0], []
    for tk, u, z in zip(t, gyro[:, 1], roll_z):
        x = a * (x + u * (tk - prev)) + (1 - a) * z
        prev = tk
        ref.append(x)
    assert np.allclose(est.roll_rad, ref, atol=1e-12)
