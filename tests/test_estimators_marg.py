"""9-axis (MARG) estimators: Madgwick and Mahony MARG against ahrs 0.4.0, the magnetometer input
through the registry, and (on the BROAD trials) heading against the vqf package's VQF.

Frames of ahrs 0.4.0's MARG forms, from its source: both compare the normalised accelerometer with
``R(q)^T [0, 0, 1]`` (world z up) and build the field reference from the measurement rotated into
the world, ``h = R(q) m``. Mahony's reference is ``[0, |h_xy|, h_z]`` (north on y: ENU, as ours),
Madgwick's ``[|h_xy|, 0, h_z]`` (north on x, so its world is north-west-up). Ours is ENU for both,
so ``q_ours = Rz(90 deg) (x) q_ahrs_madgwick`` and ``q_ours = q_ahrs_mahony`` for every sample when
both start from the same attitude (q0 given to both, converted for Madgwick).
"""

from __future__ import annotations

import doctest

import numpy as np
import pytest
from helpers.estimators_synth import trajectory
from scipy.spatial.transform import Rotation

from imusim import estimators

ahrs_filters = pytest.importorskip("ahrs.filters", reason="ahrs (test dependency) not installed")

FIELD_ENU_UT = np.array([0.9, 17.0, -46.6])  # Odense (docs: the model's magnetic field setting)
R_NWU_TO_ENU = Rotation.from_euler("z", 90, degrees=True)
MARG = ("madgwick_marg", "mahony_marg", "mekf_marg", "vqf9d")
MARG_MODULES = ("madgwick", "mahony", "mekf", "vqf")  # each holds its family's 6- and 9-axis forms


def synthetic_marg(n=3000, rate_hz=100.0, seed=7):
    """A sensor turning on three axes with noisy, biased gyro and noisy acc and magnetometer;
    and a start 10 deg off in heading and 3 deg in tilt, so that both corrections work."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    acc, gyro, q_true, _ = trajectory(t)
    rot = Rotation.from_quat(q_true, scalar_first=True)
    mag = rot.inv().apply(FIELD_ENU_UT)
    acc = acc + rng.normal(0, 0.05, acc.shape)
    gyro = gyro + [0.01, -0.02, 0.015] + rng.normal(0, 0.005, gyro.shape)
    mag = mag + rng.normal(0, 0.3, mag.shape)
    q0 = (Rotation.from_euler("zx", [10, 3], degrees=True) * rot[0]).as_quat(scalar_first=True)
    return t, acc, gyro, mag, q0, q_true


def run_ahrs_marg(filt, t, acc, gyro, mag, q0):
    q = np.zeros((len(t), 4))
    q[0] = q0
    for k in range(1, len(t)):
        q[k] = filt.updateMARG(q[k - 1].copy(), gyro[k], acc[k], mag[k], dt=t[k] - t[k - 1])
    return q


def same_sign(q, ref):
    return q * np.sign(np.sum(q * ref, axis=1))[:, None]


@pytest.mark.parametrize("beta", [0.033, 0.12])
def test_madgwick_marg_equals_ahrs(beta):
    t, acc, gyro, mag, q0, _ = synthetic_marg()
    ours = estimators.get("madgwick_marg").run(t, acc, gyro, mag_uT=mag, beta=beta, q0=q0).q_world_sensor
    q0_nwu = (R_NWU_TO_ENU.inv() * Rotation.from_quat(q0, scalar_first=True)).as_quat(scalar_first=True)
    ref = run_ahrs_marg(ahrs_filters.Madgwick(gain=beta), t, acc, gyro, mag, q0_nwu)
    ref = (R_NWU_TO_ENU * Rotation.from_quat(ref, scalar_first=True)).as_quat(scalar_first=True)
    assert np.max(np.abs(ours - same_sign(ref, ours))) < 1e-6
    assert np.max(np.abs(ours[-1] - ours[0])) > 0.1  # it moved: not two frozen outputs


@pytest.mark.parametrize("k_p,k_i", [(1.0, 0.3), (0.74, 0.0012)])
def test_mahony_marg_equals_ahrs(k_p, k_i):
    t, acc, gyro, mag, q0, _ = synthetic_marg()
    est = estimators.get("mahony_marg").run(t, acc, gyro, mag_uT=mag, k_p=k_p, k_i=k_i, q0=q0)
    filt = ahrs_filters.Mahony(k_P=k_p, k_I=k_i)
    ref = run_ahrs_marg(filt, t, acc, gyro, mag, q0)
    assert np.max(np.abs(est.q_world_sensor - same_sign(ref, est.q_world_sensor))) < 1e-6
    assert np.allclose(est.info["gyro_bias_rad_s"][-1], filt.b, atol=1e-9)


def test_ahrs_skips_zero_gyro_samples_and_we_do_not():
    """The one documented difference: a sample whose gyro is exactly zero."""
    t, acc, gyro, mag, q0, _ = synthetic_marg(n=400)
    gyro[200] = 0.0
    ours = estimators.get("mahony_marg").run(t, acc, gyro, mag_uT=mag, q0=q0).q_world_sensor
    ref = same_sign(run_ahrs_marg(ahrs_filters.Mahony(k_P=1.0, k_I=0.3), t, acc, gyro, mag, q0), ours)
    assert np.max(np.abs(ours[:200] - ref[:200])) < 1e-9
    assert np.max(np.abs(ours[200:] - ref[200:])) > 1e-6


@pytest.mark.parametrize("name", MARG)
def test_nine_axis_without_magnetometer_is_a_clear_error(name):
    spec = estimators.get(name)
    assert spec.uses_mag and "mag" in spec.inputs
    t, acc, gyro, mag, _, _ = synthetic_marg(n=50)
    with pytest.raises(ValueError, match="9-axis estimator: it needs magnetometer samples"):
        spec.run(t, acc, gyro)
    with pytest.raises(ValueError, match=r"mag_uT must have shape \(50, 3\)"):
        spec.run(t, acc, gyro, mag_uT=mag[:10])
    bad = mag.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="mag_uT is not finite at sample 7"):
        spec.run(t, acc, gyro, mag_uT=bad)


@pytest.mark.parametrize("name", MARG)
def test_nine_axis_heading_converges_on_exact_data(name):
    """Exact signals: every 9-axis estimator ends near the true attitude, heading included, in the
    magnetic world: the field's declination atan2(0.9, 17.0) = 3.03 deg east turns the estimate
    by Rz(+3.03 deg) against the (geographic) truth."""
    t = np.arange(6000) / 100.0
    acc, gyro, q_true, _ = trajectory(t)
    rot = Rotation.from_quat(q_true, scalar_first=True)
    mag = rot.inv().apply(FIELD_ENU_UT)
    est = estimators.get(name).run(t, acc, gyro, mag_uT=mag)
    assert est.heading_meaningful
    q_magnetic = Rotation.from_euler("z", np.arctan2(FIELD_ENU_UT[0], FIELD_ENU_UT[1])) * rot
    err = Rotation.from_quat(est.quaternion()[-500:], scalar_first=True) * q_magnetic[-500:].inv()
    assert np.degrees(err.magnitude().max()) < 1.0


def test_six_axis_estimators_ignore_mag_and_say_heading_is_free():
    t, acc, gyro, mag, _, _ = synthetic_marg(n=300)
    spec = estimators.get("mekf")
    assert not spec.uses_mag
    a = spec.run(t, acc, gyro)
    b = spec.run(t, acc, gyro, mag_uT=mag)
    assert np.array_equal(a.q_world_sensor, b.q_world_sensor) and not a.heading_meaningful


@pytest.mark.parametrize("name", MARG_MODULES)
def test_module_examples(name):
    import importlib

    mod = importlib.import_module(f"imusim.estimators.{name}")
    res = doctest.testmod(mod)
    assert res.attempted > 0 and res.failed == 0


def test_mekf_guard_lowers_the_tilt_from_a_translation():
    """Exact signals of a level, slowly turning sensor shaken (2 m/s^2 at 0.5 Hz along world x and
    1 m/s^2 along z, for 20 s): the specific force is R^T (g e_z + a), so the plain MEKF tilts
    towards a; the guard sees the norm fluctuate (by a_z, to first order) and trusts the gyro
    instead. A purely horizontal shake changes the norm only by a^2 / 2g: the guard sees it less."""
    rate = 100.0
    t = np.arange(4000) / rate
    yaw = 0.2 * t  # a slow turn, so that the bias states are excited too
    rot = Rotation.from_euler("z", yaw[:, None])
    a_world = np.zeros((len(t), 3))
    shake = (t > 5) & (t < 25)
    a_world[shake, 0] = 2.0 * np.sin(2 * np.pi * 0.5 * t[shake])
    a_world[shake, 2] = 0.5 * a_world[shake, 0]
    acc = rot.inv().apply(a_world + [0.0, 0.0, 9.81])
    gyro = np.tile([0.0, 0.0, 0.2], (len(t), 1))
    q_true = rot.as_quat(scalar_first=True)
    spec = estimators.get("mekf")
    err = {}
    for label, kw in (("plain", {"acc_guard_tol": 0.0}), ("guard", {})):
        q = spec.run(t, acc, gyro, **kw).q_world_sensor
        e = (
            Rotation.from_quat(q[shake], scalar_first=True)
            * Rotation.from_quat(q_true[shake], scalar_first=True).inv()
        )
        err[label] = np.degrees(np.max(np.arccos(np.clip(e.apply([0, 0, 1.0])[:, 2], -1, 1))))
    assert err["plain"] > 3.0  # the shaking tilts the plain filter (2 m/s^2 is 11.5 deg of direction)
    assert err["guard"] < 0.5 * err["plain"], err


def test_nine_axis_never_output_nan_silently():
    """The hostile conditions of tests/test_validation.py (saturation, dt = 0, a gap, free fall,
    one sample), with a magnetometer; plus zero magnetometer rows (no sample) and a huge field."""
    from test_validation import CONDITIONS, _static

    for name in MARG:
        spec = estimators.get(name)
        for label, cond in CONDITIONS.items():
            t, acc, gyro = cond(*_static())
            mag = np.tile([5.0, 20.0, -40.0], (len(t), 1))
            if len(t) > 100:
                mag[20:40] = 0.0
                mag[60:70] = 3000.0
            est = spec.run(t, acc, gyro, mag_uT=mag)
            assert len(est.t_s) == len(t)
            assert np.all(np.isfinite(est.quaternion())), (name, label)


@pytest.mark.parametrize("name", ["vqf9d", "mekf_marg"])
def test_disturbance_rejection_lowers_heading_error(name):
    """Exact signals of a sensor turning on three axes (so the first reference field is accepted
    after 5 s of rotation); from 40 s to 50 s an iron object adds 30 uT along world x (norm and
    dip off by far more than 10 % / 10 deg). With rejection the heading error during and after
    the disturbance stays small; without, the heading is pulled towards the disturbed field."""
    t = np.arange(8000) / 100.0
    acc, gyro, q_true, _ = trajectory(t, amp_rad=(1.2, 0.6, 0.9), freq_hz=(0.09, 0.11, 0.07))
    rot = Rotation.from_quat(q_true, scalar_first=True)
    field = np.tile([0.0, 17.0, -46.6], (len(t), 1))
    bad = (t >= 40) & (t < 50)
    field[bad, 0] += 30.0
    mag = rot.inv().apply(field)
    heading = {}
    for rejection in (True, False):
        q = estimators.get(name).run(t, acc, gyro, mag_uT=mag, mag_rejection=rejection).quaternion()
        e = (Rotation.from_quat(q, scalar_first=True) * rot.inv()).as_quat(scalar_first=True)
        head = np.degrees(2 * np.arctan(np.abs(e[:, 3] / e[:, 0])))  # BROAD's heading error
        heading[rejection] = np.max(head[(t >= 40) & (t < 60)])
    assert heading[False] > 5.0, heading
    assert heading[True] < 0.3 * heading[False], heading
